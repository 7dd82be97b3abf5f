"""The paper's science in one process: batch simulator, experiments, reports, calibration.

Imports only the pure core (no network, no views): `simulate(cfg, observer=...)` hands
each step to any observer (foresight.core.scene), and the CLI plugs a recorder or a live view in.
The constant-density scale bench and experiment (issue 11) live here too (`scale.py`,
`scale_experiment.py`).
"""
