"""Fleet operations: launch, supervise and watch a distributed run; fault plans; bench fleet.

`launch.launch(cfg, LaunchOptions(...))` starts a router, the world and one process per
robot (`supervise.Fleet` ends each by PID on every exit path) and returns the summary;
`attach.attach(...)` watches a fleet started elsewhere (compose) and writes its run
directory; `faults` parses fault plans; `bench` times a fleet against a bare barrier.
"""
