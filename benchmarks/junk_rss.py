"""RSS of the world and the router before and after bursts of malformed messages (issue 9).

    python benchmarks/junk_rss.py [N]   # N junk messages (default 10,000) at ticks 20, 150, 280

A lockstep fleet (4 robots, 400 ticks); at each burst tick, N puts of ~28 KB junk on move,
ready, move/<junk> and pose keys through the run's router; RSS (MiB, psutil) of the world and
the router before and after each burst and near the end. Numbers, not a test.
The fleet runs without auth (`auth=False`): the junk comes from a session of its own, which
the router would refuse otherwise; with auth, only a robot's own keys could carry it."""
import sys
import tempfile
from pathlib import Path

import psutil
import zenoh

from foresight import wire
from foresight.bus import BusConfig
from foresight.core.params import Config
from orchestrator.fleet.launch import LaunchOptions, launch

N_JUNK = int(sys.argv[1]) if len(sys.argv) > 1 else 10_000
cfg = Config().replace(run__runs=1, obstacles__count=2, run__seed=3, run__method="naive", run__robots=4, run__steps=400)
run = "junkrss"
state = {"pids": None, "s": None, "rss": {}}

def rss(tag):
    state["rss"][tag] = {n: round(psutil.Process(state["pids"][n]).memory_info().rss / 2**20, 1) for n in ("world", "router")}

def progress(info):
    if info["event"] == "started":
        state["pids"] = info["pids"]
        state["s"] = zenoh.open(BusConfig(mode="client", connect=(info["router"],)).zenoh_config())
        return
    t = info["tick"]
    if info["final"]:
        return
    if t in (20, 150, 280) and f"before{t}" not in state["rss"]:
        rss(f"before{t}")
        s, junk = state["s"], b"\xc1 not msgpack" * 2000
        for k in range(N_JUNK):
            kind = k % 4
            key = (wire.move_key(run, k % wire.MAX_ID) if kind == 0 else wire.ready_key(run, k % wire.MAX_ID) if kind == 1
                   else f"swarm/{run}/move/junk{k}" if kind == 2 else f"swarm/{run}/pose/{k}/{-k}/{k}")
            s.put(key, junk)
        rss(f"after_send{t}")
    elif t in (390,) and f"t{t}" not in state["rss"]:
        rss(f"t{t}")

with tempfile.TemporaryDirectory() as d:
    summary = launch(cfg, LaunchOptions(out_root=Path(d), run_id=run, auth=False), progress=progress)
    state["s"].close()
print({"junk": N_JUNK, "malformed_world": summary["malformed"]["world"], **state["rss"]})
