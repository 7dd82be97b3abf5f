"""One protocol for every experiment: plan it, run it, report it.

An `Experiment` says what runs (its variants at the paper's size and a quick size; its
`planner` may derive them from the base config or the size, as the sensitivity rows and the
scale protocol do) and, through its `Report`, how it reports (its table rows, their markdown,
its figure, which files). `Experiment.run` is the one way any experiment runs: it takes the
provenance before the work and returns an `ExperimentResult` that carries its experiment,
its provenance and its size, and writes its own report (`ExperimentResult.write`: the one
writer, the same for a Python caller and for `foresight experiment`).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from foresight.core.errors import ForesightError
from foresight.core.params import Config
from foresight.core.provenance import provenance
from foresight.core.seeds import seeds_record

from .batch import BatchResult
from .variants import Variant, run_variants

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FILES", "Experiment", "ExperimentResult", "Plan", "Report", "paper_size", "record", "sized",
           "write_events", "write_runs"]

Rows = list[dict[str, Any]]
Progress = Callable[[int, int], None]

# artifact -> file name, in the order they are written; a Report picks its own
FILES: dict[str, str] = {"table_md": "table.md", "table_csv": "table.csv", "runs_csv": "collisions.csv",
                         "events": "events.csv", "potential": "potential.npz", "provenance": "provenance.json"}


@dataclass(frozen=True)
class Plan:
    """One run of an experiment, sized: the base config, the variants, runs and steps per
    variant (a variant's own `runs` wins), what the experiment records besides (`meta`,
    into its provenance) and one line that says what will run."""

    base: Config
    variants: tuple[Variant, ...]
    runs: int
    steps: int
    description: str
    meta: Mapping[str, Any] = field(default_factory=dict)


def sized(value: int | None, default: int, what: str) -> int:
    """`value` (runs or steps asked for), or `default` when None; at least 1."""
    if value is None:
        return default
    if value < 1:
        raise ForesightError(f"{what} {value}: give at least 1")
    return value


def paper_size(exp: Experiment, cfg: Config, runs: int | None, steps: int | None, quick: bool) -> Plan:
    """The experiment's own variants at the paper's size, or the quick size; `runs` and
    `steps` override either."""
    runs = sized(runs, exp.quick_runs if quick else exp.runs, "runs")
    steps = sized(steps, exp.quick_steps if quick else exp.steps, "steps")
    return Plan(cfg, exp.variants, runs, steps, f"{exp.title}: {len(exp.variants)} variants x R={runs} x T={steps}")


def record(res: ExperimentResult) -> dict[str, Any]:
    """provenance.json: the provenance taken before the work, the experiment, its wall time,
    what it records besides (meta), every variant's config and the seeds."""
    return {**res.provenance, "experiment": res.experiment.name, "seconds": res.seconds, **res.meta,
            "configs": {label: c.to_dict() for label, c in res.configs.items()},
            "seeds": seeds_record(res.seed)}


def write_runs(res: ExperimentResult, path: Path) -> None:
    """collisions.csv: the collisions of every run of every variant (label, run, collisions)."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["label", "run", "collisions"])
        for v in res.variants:
            r = res.results[v.label]
            for rid, c in zip(r.run_ids, r.collisions, strict=True):
                w.writerow([v.label, int(rid), int(c)])


def write_events(res: ExperimentResult, path: Path) -> None:
    """events.csv: every collision of every run of every variant (label, run, step, robot, obstacle)."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["label", "run", "step", "robot", "obstacle"])
        for v in res.variants:
            for e in res.results[v.label].events:
                w.writerow([v.label, *map(int, e)])


def _write_potential(res: ExperimentResult, path: Path) -> None:
    """potential.npz: every variant's sampled potentials (v<i>_<name>) and sample steps (v<i>_steps)."""
    arrays: dict[str, Any] = {}
    for i, v in enumerate(res.variants):
        r = res.results[v.label]
        arrays[f"v{i}_steps"] = r.metric_steps
        for k, a in r.potential.items():
            arrays[f"v{i}_{k}"] = a
    np.savez_compressed(path, labels=np.array([v.label for v in res.variants]), **arrays)


def _write_table_csv(rows: Rows, path: Path) -> None:
    with path.open("w", newline="") as f:
        keys = list(dict.fromkeys(k for r in rows for k in r))  # first appearance: same order every run
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


@dataclass(frozen=True)
class Report:
    """The kind-specific half of an experiment's report; ExperimentResult.write does the rest.

    rows(res): one dict per table row (table.csv); markdown(res, rows): table.md;
    printed(res, rows): what `foresight experiment` prints (default: the markdown);
    plot(res, rows): the figure, saved as `figure` (none without either); files: which
    artifacts of FILES it writes, under which names; runs_csv: how collisions.csv is laid
    out; provenance: the record written as the provenance file.
    """

    rows: Callable[[ExperimentResult], Rows]
    markdown: Callable[[ExperimentResult, Rows], str]
    printed: Callable[[ExperimentResult, Rows], str] | None = None
    plot: Callable[[ExperimentResult, Rows], Figure] | None = None
    figure: str | None = None
    files: Mapping[str, str] = field(default_factory=lambda: dict(FILES))
    runs_csv: Callable[[ExperimentResult, Path], None] = write_runs
    provenance: Callable[[ExperimentResult], dict[str, Any]] = record


Planner = Callable[["Experiment", Config, "int | None", "int | None", bool], Plan]


@dataclass(frozen=True)
class Experiment:
    """One experiment: its variants (at the default config), the paper's size (runs x
    steps per variant) and a quick one, how it is sized (`planner`) and how it reports."""

    name: str
    title: str
    variants: tuple[Variant, ...]
    runs: int  # the paper's R
    steps: int  # the paper's T
    quick_runs: int
    quick_steps: int
    report: Report
    xname: str | None = None  # swept quantity (Figs. 6-8)
    xlabel: str | None = None
    fixed: str = ""
    planner: Planner = paper_size

    def plan(self, cfg: Config | None = None, *, runs: int | None = None, steps: int | None = None,
             quick: bool = False) -> Plan:
        """What `run` would run: the variants, their size and a line that says so."""
        return self.planner(self, Config() if cfg is None else cfg, runs, steps, quick)

    def run(self, cfg: Config | None = None, *, runs: int | None = None, steps: int | None = None,
            seed: int = 2012, workers: int = 1, quick: bool = False,
            progress: Progress | None = None) -> ExperimentResult:
        """Run every variant (common random numbers: one base seed) and return the result,
        which carries this experiment and the provenance taken before the work."""
        plan = self.plan(cfg, runs=runs, steps=steps, quick=quick)
        if workers < 1:
            raise ForesightError(f"workers {workers}: give at least 1")
        prov = provenance(workers=workers)  # before the work: records the code that ran
        done = run_variants(plan.variants, plan.base, plan.runs, plan.steps, seed, workers, progress=progress)
        return ExperimentResult(self, done.variants, done.configs, done.results, done.seconds, prov,
                                plan.runs, plan.steps, seed, dict(plan.meta))


@dataclass
class ExperimentResult:
    """An experiment's outcome: every variant's config and batch result, the experiment
    itself, the provenance taken before the work, the size and seed it ran at; it writes
    its own report (`write`)."""

    experiment: Experiment
    variants: list[Variant]
    configs: dict[str, Config]
    results: dict[str, BatchResult]
    seconds: float
    provenance: dict[str, Any]
    runs: int
    steps: int
    seed: int
    meta: dict[str, Any] = field(default_factory=dict)

    def rows(self) -> Rows:
        """The table's rows (what table.csv holds)."""
        return self.experiment.report.rows(self)

    def table(self) -> str:
        """The table as `foresight experiment` prints it."""
        rep = self.experiment.report
        rows = self.rows()
        return (rep.printed or rep.markdown)(self, rows)

    def figure(self) -> Figure | None:
        """The experiment's figure as a matplotlib Figure (None if it has none); close it
        (matplotlib.pyplot.close) when done."""
        plot = self.experiment.report.plot
        return None if plot is None else plot(self, self.rows())

    def write(self, out: Path | str) -> dict[str, Path]:
        """Write the report under `out` (created): the tables, the raw data, the provenance
        and the figure, as the experiment's Report lists them. Returns artifact -> path."""
        rep = self.experiment.report
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        rows = self.rows()
        writers: dict[str, Callable[[Path], Any]] = {
            "table_md": lambda p: p.write_text(rep.markdown(self, rows)),
            "table_csv": lambda p: _write_table_csv(rows, p),
            "runs_csv": lambda p: rep.runs_csv(self, p),
            "events": lambda p: write_events(self, p),
            "potential": lambda p: _write_potential(self, p),
            "provenance": lambda p: p.write_text(json.dumps(rep.provenance(self), indent=2, default=str)),
        }
        files = {}
        for key, name in rep.files.items():
            files[key] = out / name
            writers[key](files[key])
        if rep.plot is not None and rep.figure is not None:
            files["figure"] = out / rep.figure
            fig = rep.plot(self, rows)
            fig.savefig(files["figure"], dpi=130)
            import matplotlib.pyplot as plt  # loaded already: the plot made the figure

            plt.close(fig)
        return files
