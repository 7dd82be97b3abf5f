"""Foresight: robot swarms that avoid moving obstacles by predicting where they are going.

The public Python face: every name below is ``foresight.<name>``. What lives above this
package (the batch simulator, the fleet launcher, the views) is imported lazily on first
use (PEP 562), so ``import foresight`` stays light (no numpy, Zenoh, asyncio or matplotlib
until a name needs them) and an agent process that only needs the math never pays for
the launcher. docs/api.md walks through a notebook session.

    >>> import foresight
    >>> cfg = foresight.Config().replace(run__robots=10, run__steps=20, run__runs=2)
    >>> result = foresight.simulate(cfg)
    >>> result.collisions.shape
    (2,)

Units throughout: lengths in arena units (the paper's octagon has circumradius 18), time in
steps (a fleet's tick is one step); n robots, m obstacles, R runs, T steps.

Configuration (``foresight.core.params``)
    ``Config``: the calibrated paper set-up, frozen; ``Config().replace(run__robots=20,
    prediction__tau_factor=5)`` is the command line's ``--set run.robots=20 ...``.
    ``load_config(path=None, **overrides)``: a TOML file (missing keys keep their
    defaults). ``ConfigError``: an unknown key or bad value, naming both.
    ``ForesightError``: the base of every error of Foresight's own.

The batch simulator, in one process (``orchestrator.sim``)
    ``simulate(cfg, run_ids=None, progress=None, trajectory_hook=None, observer=None)``
    -> ``BatchResult``: ``collisions`` (R,), ``events`` (E, 4) rows (run, step, robot,
    obstacle), ``metric_steps`` (S,), ``potential`` {"V", "V_sensed", ...: (R, S)},
    ``final_positions`` (R, n, 2), ``seconds``. ``observer(step, state)`` sees a
    ``StepState`` per step 0..T: ``robots`` (R, n, 2), ``obstacles`` (R, m, 2),
    ``collisions`` (C, 3), ``potential`` (R,) or None, ``predictions`` (method "pred").

Experiments, each through one protocol (``orchestrator.sim.experiments``)
    ``run_experiment(name, cfg=None, *, runs=None, steps=None, seed=2012, workers=1,
    quick=False, progress=None)`` -> ``ExperimentResult``: ``experiment``, ``provenance``
    (taken before the work), ``configs`` and ``results`` {label: BatchResult},
    ``rows()``, ``table()``, ``figure()`` and ``write(out_dir)``: the files
    ``foresight experiment NAME`` writes. ``EXPERIMENTS``: name (fig5 ... fig8,
    sensitivity, scale, beyond/speed ...) -> ``Experiment``; the paper's size by default.

A fleet, one OS process per robot over Zenoh on 127.0.0.1 (``orchestrator.fleet``)
    ``launch(cfg, LaunchOptions(...))`` -> the summary dict; the run's files are in
    ``summary["run_dir"]`` (``runs/<run-id>/`` under ``LaunchOptions.out_root``).
    ``attach("tcp/HOST:PORT", AttachOptions(run=run_id, out=out_dir))``: record a fleet
    started elsewhere (``AttachOptions``: ``foresight attach``'s options, the same defaults).

Reading a run (``foresight.rundir``, ``orchestrator.view``)
    ``RunDir(path)``: a run directory's files (``read_summary``, ``read_world``,
    ``read_events``, ``read_trajectory`` -> {"robots": (T + 1, n, 2), ...}).
    ``replay_run(path)`` -> (Config, iterator of ``StepState``), a lockstep run replayed
    exactly.

Recordings: MCAP files Foxglove opens (``orchestrator.view``)
    ``McapRecorder(path, cfg)``: an observer of ``simulate`` that writes one.
    ``record_run(run_dir, out)``: one made from a fleet's run directory.
    ``load_recording(source)`` -> ``Recording`` (``steps``, ``robots[f]`` (n, 2),
    ``obstacles[f]`` (m, 2), ``traces[f]`` (P, k, 2), ``weights[f]``, ``events``, ``V``).
    ``render(source, "run.mp4")`` (.mp4 / .gif), ``snapshot(source, "frame.png")``.

Subpackages: ``foresight.core`` (the pure math and data), ``foresight.wire`` (every key
and payload of the network protocol), ``foresight.bus`` (the only code that imports Zenoh).
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from foresight.core.errors import ForesightError
from foresight.core.params import Config, ConfigError, load_config

try:
    __version__: str = version("foresight")
except PackageNotFoundError:  # a source tree on sys.path without an install
    __version__ = "0+unknown"

# name -> "module" that defines it under that name, or "module:name" where it is called
# something else there; imported on first attribute access
_LAZY: dict[str, str] = {
    "BatchResult": "orchestrator.sim.result",
    "simulate": "orchestrator.sim.batch",
    "run_experiment": "orchestrator.sim.experiments",
    "ExperimentResult": "orchestrator.sim.protocol",
    "EXPERIMENTS": "orchestrator.sim.experiments",
    "StepState": "foresight.core.scene",
    "LaunchOptions": "orchestrator.fleet.launch",
    "launch": "orchestrator.fleet.launch",
    "attach": "orchestrator.fleet.attach",
    "AttachOptions": "foresight.core.nodeopts",
    "RunDir": "foresight.rundir",
    "replay_run": "orchestrator.view.replay",
    "record_run": "orchestrator.view.replay",
    "McapRecorder": "orchestrator.view.record",
    "Recording": "orchestrator.view.render",
    "load_recording": "orchestrator.view.render:load",
    "render": "orchestrator.view.render",
    "snapshot": "orchestrator.view.render",
}

if TYPE_CHECKING:  # for type checkers and IDEs: the same names, eagerly
    from foresight.core.nodeopts import AttachOptions
    from foresight.core.scene import StepState
    from foresight.rundir import RunDir
    from orchestrator.fleet.attach import attach
    from orchestrator.fleet.launch import LaunchOptions, launch
    from orchestrator.sim.batch import simulate
    from orchestrator.sim.experiments import EXPERIMENTS, run_experiment
    from orchestrator.sim.protocol import ExperimentResult
    from orchestrator.sim.result import BatchResult
    from orchestrator.view.record import McapRecorder
    from orchestrator.view.render import Recording, render, snapshot
    from orchestrator.view.render import load as load_recording
    from orchestrator.view.replay import record_run, replay_run

__all__ = [
    "EXPERIMENTS",
    "AttachOptions",
    "BatchResult",
    "Config",
    "ConfigError",
    "ExperimentResult",
    "ForesightError",
    "LaunchOptions",
    "McapRecorder",
    "Recording",
    "RunDir",
    "StepState",
    "__version__",
    "attach",
    "launch",
    "load_config",
    "load_recording",
    "record_run",
    "render",
    "replay_run",
    "run_experiment",
    "simulate",
    "snapshot",
]


def __getattr__(name: str) -> Any:
    """The lazy names: import the module that defines `name` on first use, then keep it."""
    try:
        module, _, attr = _LAZY[name].partition(":")
    except KeyError:
        raise AttributeError(f"module 'foresight' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr or name)
    globals()[name] = value  # once: later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
