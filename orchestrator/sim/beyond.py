"""`foresight experiment beyond`: the evasive layer (methods "safe", "bound") and sensing
delay, measured with the paper's protocols (not in the paper; docs/beyond.md).

Parts, each a list of variants run with common random numbers (one base seed):
- speed: the Fig. 8 protocol (n=80, m=3, T=1000, R=50, seed 2012; obstacle speed 1.5x,
  3x, 4.5x) for Naiv, the paper's method (poly eta=0.8), "safe" and "bound". Naiv and the
  paper's method are the very runs of Fig. 8 (same labels, same seeds).
- fig5: the Fig. 5 settings (n=80, m=3, T=5000, R=20) for the paper's method and "safe".
- ablation: "safe" at 4.5x (T=1000, R=10, runs 0-9 of the speed part) with one knob changed at a time
  (records, trace, reflection, horizon, margin and its growth, headings, envelope).
- delay: every robot senses the world d steps late (d = 0, 1, 2, 4) at speed 3x (T=1000,
  R=20; at 1.5x the paper's method collides too rarely to compare), for Naiv, the paper's
  method and "safe", each with and without delay compensation (Naiv without only), "safe"
  with compensation and first_sight = "disc", and "bound" (the true future of what was
  sensed late).
"""

from __future__ import annotations

from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from .protocol import FILES, Experiment, ExperimentResult, Report
from .variants import Variant

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["PARTS", "markdown", "part_rows"]

_POLY = (("prediction.scaling", "poly"), ("prediction.eta", 0.8))
# The ablation and delay parts were made with the layer's first default margin, 1.2; they
# keep it, so that they reproduce their tables in docs/results/beyond/ (the default is now 1.6).
_M12 = (("safety.margin", 1.2),)
SPEEDS = (1.5, 3.0, 4.5)
DELAYS = (0, 1, 2, 4)


def _speed_variants() -> tuple[Variant, ...]:
    out = []
    for v in SPEEDS:
        sp = (("obstacles.speed_ratio", v),)
        out += [Variant(f"Naiv speed={v:g}", "naive", sp, v, "naive"),
                Variant(f"poly eta=0.8 speed={v:g}", "pred", (*_POLY, *sp), v, "poly"),
                Variant(f"safe speed={v:g}", "safe", (*_POLY, *sp), v, "safe"),
                Variant(f"bound speed={v:g}", "bound", (*_POLY, *sp), v, "bound")]
    return tuple(out)


ABLATIONS: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = (
    ("default", ()),
    ("records=1", (("safety.records", 1),)), ("records=2", (("safety.records", 2),)),
    ("trace=parabola", (("safety.trace", "parabola"),)), ("reflect=off", (("safety.reflect", False),)),
    ("horizon=3", (("safety.horizon", 3),)), ("horizon=8", (("safety.horizon", 8),)),
    ("margin=0.8", (("safety.margin", 0.8),)), ("margin=1.6", (("safety.margin", 1.6),)),
    ("growth=0", (("safety.margin_growth", 0.0),)), ("growth=0.3", (("safety.margin_growth", 0.3),)),
    ("headings=16", (("safety.headings", 16),)), ("headings=64", (("safety.headings", 64),)),
    ("envelope=on", (("safety.envelope", True),)),
)


def _ablation_variants() -> tuple[Variant, ...]:
    out = []
    for v in (4.5,):  # where the goal is hardest (3x: see the speed part)
        for name, over in ABLATIONS:
            out.append(Variant(f"safe {name} speed={v:g}", "safe",
                               (*_POLY, *_M12, ("obstacles.speed_ratio", v), *over), v, name))
    return tuple(out)


def _delay_variants() -> tuple[Variant, ...]:
    out = []
    for d in DELAYS:
        dl = (("delay.steps", d), ("obstacles.speed_ratio", 3.0), *_M12)
        off, on = (*dl, ("delay.compensate", False)), (*dl, ("delay.compensate", True))
        out += [Variant(f"Naiv d={d}", "naive", off, d, "naive"),
                Variant(f"poly eta=0.8 d={d}", "pred", (*_POLY, *off), d, "poly"),
                Variant(f"poly eta=0.8 +comp d={d}", "pred", (*_POLY, *on), d, "poly+comp"),
                Variant(f"safe d={d}", "safe", (*_POLY, *off), d, "safe"),
                Variant(f"safe +comp d={d}", "safe", (*_POLY, *on), d, "safe+comp"),
                Variant(f"safe +comp +first sight d={d}", "safe", (*_POLY, *on, ("safety.first_sight", "disc")), d,
                        "safe+comp+disc"),
                # the layer fed the true future of what was sensed d steps late: what no
                # predictor can win back (the obstacles that came into range in the meantime)
                Variant(f"bound d={d}", "bound", (*_POLY, *on), d, "bound")]
    return tuple(out)


def _reference(res: ExperimentResult, v: Variant, family: str) -> Variant | None:
    return next((u for u in res.variants if u.family == family and u.x == v.x), None)


def part_rows(res: ExperimentResult, reference: str = "poly") -> list[dict[str, Any]]:
    """One row per variant: collisions per run (mean, std, total), the time-mean potential V,
    and against the reference family at the same x (the paper's method by default): the
    collision reduction factor and the ratio of the run-averaged potentials (time mean)."""
    rows = []
    for v in res.variants:
        r = res.results[v.label]
        c = r.collisions.astype(float)
        row: dict[str, Any] = {
            "label": v.label, "method": v.method, "family": v.family, "x": v.x, "runs": len(c),
            "steps": res.configs[v.label].run.steps, "collisions_total": int(c.sum()),
            "collisions_mean": float(c.mean()), "collisions_std": float(c.std(ddof=1)) if len(c) > 1 else 0.0,
            "V_mean": float(r.potential["V"].mean()),
        }
        ref = _reference(res, v, reference)
        if ref is not None and ref.label != v.label:
            rc = res.results[ref.label]
            ratio = r.potential["V"].mean(axis=0) / rc.potential["V"].mean(axis=0)
            row["V_ratio_vs_ref"] = float(np.mean(ratio))
            tot = float(rc.collisions.sum())
            row["fewer_collisions_x"] = tot / float(c.sum()) if c.sum() > 0 else float("inf")
        rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]], xname: str, ref_name: str) -> str:
    """The rows as a markdown table, `xname` heading the x column, against `ref_name`."""
    head = [xname, "variant", "runs", "steps", "collisions mean ± std", "total", "V (time mean)",
            f"V ratio vs {ref_name}", f"× fewer collisions than {ref_name}"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        fx = r.get("fewer_collisions_x")
        lines.append("| " + " | ".join([
            "" if r["x"] is None else f"{r['x']:g}", r["label"], str(r["runs"]), str(r["steps"]),
            f"{r['collisions_mean']:.3f} ± {r['collisions_std']:.3f}", str(r["collisions_total"]),
            f"{r['V_mean']:.2f}", f"{r['V_ratio_vs_ref']:.4f}" if "V_ratio_vs_ref" in r else "",
            "" if fx is None else ("no collisions" if fx == float("inf") else f"{fx:.1f}")]) + " |")
    return "\n".join(lines) + "\n"


def _plot(name: str, res: ExperimentResult, rows: list[dict[str, Any]]) -> Figure:
    from . import figures_beyond  # matplotlib only when a figure is drawn

    draw = getattr(figures_beyond, f"plot_{name}")
    fig: Figure = draw(res, rows)
    return fig


def _report(name: str, title: str) -> Report:
    """A part's report: table.md (titled), table.csv, collisions.csv, provenance and the
    part's figure (the ablation has none); rows against the paper's method (the ablation:
    against the default layer)."""
    ref = "default" if name == "ablation" else "poly"
    xname = {"speed": "speed", "delay": "d", "ablation": "speed"}.get(name, "")
    ref_name = "default" if ref == "default" else "paper's method"
    return Report(
        rows=lambda res: part_rows(res, ref),
        markdown=lambda res, rows: f"# {title}\n\n" + markdown(rows, xname, ref_name),
        printed=lambda res, rows: markdown(rows, name, ref),  # as it always printed
        plot=None if name == "ablation" else partial(_plot, name),
        figure=None if name == "ablation" else f"beyond_{name}.png",
        files={k: FILES[k] for k in ("table_md", "table_csv", "runs_csv", "provenance")})


def _part(name: str, title: str, variants: tuple[Variant, ...], runs: int, steps: int, quick_runs: int,
          quick_steps: int) -> Experiment:
    return Experiment(f"beyond/{name}", title, variants, runs=runs, steps=steps, quick_runs=quick_runs,
                      quick_steps=quick_steps, report=_report(name, title))


# part -> its experiment (named beyond/<part> in EXPERIMENTS)
PARTS: dict[str, Experiment] = {
    "speed": _part("speed", "Collisions against obstacle speed (Fig. 8 protocol)", _speed_variants(),
                   runs=50, steps=1000, quick_runs=4, quick_steps=300),
    "fig5": _part("fig5", "Fig. 5 settings: n=80, m=3, speed 1.5x",
                  (Variant("poly eta=0.8", "pred", _POLY, None, "poly"),
                   Variant("safe", "safe", _POLY, None, "safe")),
                  runs=20, steps=5000, quick_runs=2, quick_steps=500),
    "ablation": _part("ablation", "The layer's knobs, one at a time", _ablation_variants(),
                      runs=10, steps=1000, quick_runs=2, quick_steps=200),
    "delay": _part("delay", "Collisions against sensing delay (n=80, m=3, speed 3x)", _delay_variants(),
                   runs=20, steps=1000, quick_runs=2, quick_steps=300),
}
