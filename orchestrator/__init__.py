"""The orchestrator: everything that runs above one node.

Rooms (each with an import contract, checked by import-linter in CI):

- `orchestrator.sim`: the paper's science in one process: the batch simulator,
  experiments (Figs. 5-8), reports, figures, calibration, sensitivity, `bench sim`.
  Imports only the pure core.
- `orchestrator.fleet`: the distributed runtime's operations: launch and supervise a
  fleet of OS processes, attach to one started elsewhere, fault plans, `bench fleet`.
- `orchestrator.view`: seeing a run: MCAP recordings, the replay of a run directory,
  rendering, the live Foxglove view. Never imports sim or fleet.
- `orchestrator.cli`: the `foresight` command; the only place that parses arguments.
"""
