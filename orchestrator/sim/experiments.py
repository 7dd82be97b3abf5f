"""Every experiment by name, and `run_experiment`: the paper's Figs. 5-8, the sensitivity
table, the constant-density scale experiment and the parts of `experiment beyond`
(beyond/speed, beyond/fig5, beyond/delay, beyond/ablation).

    >>> from orchestrator.sim.experiments import run_experiment
    >>> res = run_experiment("fig8", runs=2, steps=50)      # doctest: +SKIP
    >>> res.experiment.title, res.write("results/fig8-small")  # doctest: +SKIP

Each runs through the one protocol (orchestrator/sim/protocol.py: Experiment.run, then
ExperimentResult.write), the same for a Python caller and for `foresight experiment`.
"""

from __future__ import annotations

import dataclasses

from foresight.core.errors import ForesightError
from foresight.core.params import Config

from .beyond import PARTS
from .protocol import Experiment, ExperimentResult, Progress
from .report import FIG5_REPORT, sweep_report
from .scale_experiment import scale_experiment
from .sensitivity import SENSITIVITY
from .variants import Variant, run_variants

__all__ = ["EXPERIMENTS", "Experiment", "ExperimentResult", "Experiments", "Variant", "run_experiment",
           "run_variants"]


class Experiments(dict[str, Experiment]):
    """Every experiment by name: fig5 ... fig8 (the paper's figures), sensitivity, scale
    (collisions against n at constant density) and beyond/speed, beyond/fig5, beyond/delay,
    beyond/ablation (docs/beyond.md). Each value is an Experiment: its variants, the paper's
    size and a quick one, and how it reports."""


def _baselines(x: float | None = None, extra: tuple = ()) -> list[Variant]:
    return [Variant("Voro", "voro", extra, x, "voro"), Variant("Naiv", "naive", extra, x, "naive")]


def _poly(eta: float, x: float | None = None, extra: tuple = ()) -> Variant:
    return Variant(f"poly eta={eta:g}", "pred",
                   (("prediction.scaling", "poly"), ("prediction.eta", eta), *extra), x, "poly")


def _exp(alpha: float) -> Variant:
    return Variant(f"exp alpha={alpha:g}", "pred",
                   (("prediction.scaling", "exp"), ("prediction.alpha", alpha)), None, "exp")


def _sweep(name: str, title: str, key: str, values, xname: str, xlabel: str, fixed: str) -> Experiment:
    variants = []
    for v in values:
        extra = ((key, v),)
        for var in [*_baselines(v, extra), _poly(0.8, v, extra)]:
            variants.append(dataclasses.replace(var, label=f"{var.label} {xname}={v:g}"))
    return Experiment(name, title, tuple(variants), runs=50, steps=1000, quick_runs=4, quick_steps=300,
                      report=sweep_report(name), xname=xname, xlabel=xlabel, fixed=fixed)


EXPERIMENTS = Experiments({
    "fig5": Experiment(
        "fig5", "Effect of the scaling function (Fig. 5)",
        tuple(_baselines() + [_exp(a) for a in (0.4, 0.6, 0.8)]
              + [_poly(e) for e in (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)]),
        runs=20, steps=5000, quick_runs=4, quick_steps=500, report=FIG5_REPORT, fixed="n=80, m=3"),
    "fig6": _sweep("fig6", "Number of robots (Fig. 6)", "run.robots", (40, 60, 80, 100, 120), "n",
                   "number of robots n", "m=3, eta=0.8"),
    "fig7": _sweep("fig7", "Number of obstacles (Fig. 7)", "obstacles.count", (1, 2, 3, 4, 5), "m",
                   "number of obstacles m", "n=80, eta=0.8"),
    "fig8": _sweep("fig8", "Obstacle speed (Fig. 8)", "obstacles.speed_ratio", (1.5, 3.0, 4.5), "speed",
                   "obstacle speed / robot speed", "n=80, m=3, eta=0.8"),
    "sensitivity": SENSITIVITY,
    "scale": scale_experiment(),
    **{exp.name: exp for exp in PARTS.values()},
})


def run_experiment(name: str | Experiment, cfg: Config | None = None, *, runs: int | None = None,
                   steps: int | None = None, seed: int = 2012, workers: int = 1, quick: bool = False,
                   progress: Progress | None = None) -> ExperimentResult:
    """Run an experiment (a name of EXPERIMENTS, or an Experiment) on `cfg` (default: the
    calibrated defaults) at the paper's size, or the quick one; `runs` / `steps` override
    either. progress(done, total) in run-steps. The result carries the experiment and its
    provenance; `result.write(out_dir)` writes the tables, raw data, figure and provenance.
    """
    if isinstance(name, str):
        try:
            exp = EXPERIMENTS[name]
        except KeyError:
            raise ForesightError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}") from None
    else:
        exp = name
    return exp.run(cfg, runs=runs, steps=steps, seed=seed, workers=workers, quick=quick, progress=progress)
