"""The paper's science in one process: batch simulator, experiments, reports, calibration.

Imports only the pure core (no network, no views): `simulate(cfg, observer=...)` hands
each step to any observer (foresight.core.scene), and the CLI plugs a recorder or a live view in.
Every experiment runs through one protocol (protocol.py: Experiment.run returns an
ExperimentResult that writes its own report; experiments.py names them all and offers
run_experiment) on the variants engine (variants.py). The benches' work lives here too
(bench.py: bench sim; scale.py: bench scale), their arguments in orchestrator/cli.
"""
