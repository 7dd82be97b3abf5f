"""Animations of a recording: matplotlib frames piped raw to ffmpeg (.mp4 or .gif).

Fast path: the arena is drawn once and kept as a background; each frame restores it,
updates the few animated artists (robots, obstacles, predicted traces, collision flashes,
the caption), draws only those, and writes the Agg canvas's RGBA buffer to ffmpeg's stdin
(the ffmpeg binary bundled with imageio-ffmpeg). No matplotlib animation writer is used.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from foresight.core.scene import DT

__all__ = ["Recording", "RenderStats", "load", "render", "snapshot"]

FLASH_STEPS = 10  # a collision flashes for at least this many steps


@dataclass
class Recording:
    """A recording read back: one entry per scene frame (the steps the recorder wrote).

    robots[f] (n, 2) and obstacles[f] (m, 2) float32 positions at steps[f];
    traces[f] (P, k, 2) predicted traces and weights[f] (P, k) their weights (alpha);
    events: the /events dicts; metric_steps, V: the /metrics series; arena: (V, 2) outline.
    """

    meta: dict[str, Any]
    arena: np.ndarray
    steps: np.ndarray
    robots: list[np.ndarray]
    obstacles: list[np.ndarray]
    traces: list[np.ndarray]
    weights: list[np.ndarray]
    events: list[dict] = field(default_factory=list)
    metric_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    V: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def config(self) -> dict[str, Any]:
        """The recording's Config.to_dict(), from its metadata ({} without)."""
        return json.loads(self.meta.get("config", "{}"))

    @property
    def collisions(self) -> list[dict]:
        """The collision events, in recorded order."""
        return [e for e in self.events if e["kind"] == "collision"]


def _source_file(source: str | Path) -> Path:
    p = Path(source)
    if p.is_dir():  # a run directory holding one recording
        found = sorted(p.glob("*.mcap"))
        if len(found) != 1:
            raise FileNotFoundError(f"{p}: expected exactly one .mcap file, found {len(found)}")
        return found[0]
    if not p.exists():
        raise FileNotFoundError(f"recording not found: {p}")
    return p


def _xy(prims) -> np.ndarray:
    return np.array([(s.pose.position.x, s.pose.position.y) for s in prims], dtype=np.float32).reshape(-1, 2)


def load(source: str | Path, every: int = 1, start: int = 0, stop: int | None = None) -> Recording:
    """Read a recording written by `orchestrator.view.record.McapRecorder` (or a directory holding one).

    every: keep every this many scene frames; start/stop: the step range [start, stop].
    Events and metrics are always read whole.
    """
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = _source_file(source)
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = next((dict(m.metadata) for m in reader.iter_metadata() if m.name == "foresight"), {})
        dt_ns = float(meta.get("dt", DT)) * 1e9

        def step_of(msg) -> int:
            return round(msg.log_time / dt_ns)

        frame_steps = sorted({step_of(msg) for _, _, msg in reader.iter_messages(topics=["/robots"])})
        keep = {s for s in frame_steps if s >= start and (stop is None or s <= stop)}
        keep = set(sorted(keep)[::every])
        got: dict[str, dict[int, Any]] = {t: {} for t in ("/arena", "/robots", "/obstacles", "/predictions")}
        events: list[dict[str, Any]] = []
        metrics: list[dict[str, Any]] = []
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            topic, step = channel.topic, step_of(msg)
            if topic in ("/events", "/metrics"):
                (events if topic == "/events" else metrics).append(json.loads(msg.data))
                continue
            if topic not in got or (topic != "/arena" and step not in keep):
                continue
            dec = decoders.get(channel.id)
            if dec is None:
                dec = factory.decoder_for(channel.message_encoding, schema)
                if dec is None:
                    raise ValueError(f"{path}: no decoder for channel {topic!r} ({channel.message_encoding})")
                decoders[channel.id] = dec
            for ent in dec(msg.data).entities:
                if topic == "/arena" and ent.id == "arena":
                    got[topic][step] = _xy_points(ent.lines[0].points)
                elif topic in ("/robots", "/obstacles"):
                    got[topic][step] = _xy(ent.spheres)
                elif topic == "/predictions":
                    lines = ent.lines
                    k = len(lines[0].points) if lines else 2
                    got[topic][step] = (
                        np.array([_xy_points(ln.points) for ln in lines], dtype=np.float32).reshape(-1, k, 2),
                        np.array([[c.a for c in ln.colors] for ln in lines], dtype=np.float32).reshape(-1, k))
    steps = np.array(sorted(got["/robots"]), dtype=np.int64)
    no_pred = (np.zeros((0, 2, 2), dtype=np.float32), np.zeros((0, 2), dtype=np.float32))
    preds = [got["/predictions"].get(s, no_pred) for s in steps.tolist()]
    arena = next(iter(got["/arena"].values()), np.zeros((0, 2), dtype=np.float32))
    return Recording(
        meta=meta, arena=arena, steps=steps, robots=[got["/robots"][s] for s in steps.tolist()],
        obstacles=[got["/obstacles"].get(s, np.zeros((0, 2), np.float32)) for s in steps.tolist()],
        traces=[p[0] for p in preds], weights=[p[1] for p in preds],
        events=events, metric_steps=np.array([r["step"] for r in metrics], dtype=np.int64),
        V=np.array([r["V"] for r in metrics], dtype=float),
    )


def _xy_points(points) -> np.ndarray:
    return np.array([(p.x, p.y) for p in points], dtype=np.float32).reshape(-1, 2)


@dataclass
class RenderStats:
    """What a render wrote: frames, wall seconds and frame size in pixels."""

    frames: int
    seconds: float
    width: int
    height: int

    @property
    def fps(self) -> float:
        """Frames rendered per wall second."""
        return self.frames / self.seconds if self.seconds > 0 else float("inf")


def _writer(out: Path, size: tuple[int, int], fps: float):
    """A generator fed with raw RGBA frames, writing through the bundled ffmpeg."""
    import imageio_ffmpeg

    suffix = out.suffix.lower()
    common = dict(pix_fmt_in="rgba", fps=fps, quality=None, ffmpeg_log_level="error")
    if suffix == ".gif":
        # one palette, from the first frame (its legend shows every colour): a global
        # palettegen pass would hold every frame in memory, one palette per frame is 5x slower
        gen = imageio_ffmpeg.write_frames(
            str(out), size, pix_fmt_out="pal8", codec="gif", macro_block_size=1,
            output_params=["-vf", "split[a][b];[a]trim=end_frame=1,palettegen[p];[b][p]paletteuse=dither=none"],
            **common)
    elif suffix == ".mp4":
        gen = imageio_ffmpeg.write_frames(str(out), size, codec="libx264", macro_block_size=16,
                                          output_params=["-preset", "veryfast", "-crf", "23"], **common)
    else:
        raise ValueError(f"{out}: the output must end in .mp4 or .gif")
    gen.send(None)
    return gen


_ALPHA_BANDS = (0.9, 0.6, 0.35, 0.15)  # trace segments are drawn in these alphas ...
_BAND_EDGES = np.array([0.75, 0.45, 0.22])  # ... by their weight: >= 0.75, >= 0.45, >= 0.22, below


def _banded_segments(tr: np.ndarray, wt: np.ndarray) -> list[np.ndarray]:
    """Trace segments grouped by weight band, each group one NaN-separated polyline (S*3, 2)."""
    a, b = tr[:, :-1], tr[:, 1:]
    seg = np.stack([a, b, np.full_like(a, np.nan)], axis=2).reshape(-1, 3, 2)
    band = np.searchsorted(-_BAND_EDGES, -0.5 * (wt[:, :-1] + wt[:, 1:]).reshape(-1), side="right")
    return [seg[band == k].reshape(-1, 2) for k in range(len(_ALPHA_BANDS))]


def _legend(ax, method: str) -> None:
    """A legend along the bottom edge; it also puts every colour into the first frame."""
    from matplotlib.lines import Line2D

    tf, y, kw = ax.transAxes, 0.018, dict(fontsize=7, va="center", color="#444444")
    ax.add_line(Line2D([0.015], [y], transform=tf, ls="none", marker="o", ms=4, mfc="#2668e8", mec="none"))
    ax.text(0.028, y, "robot", transform=tf, **kw)
    ax.add_line(Line2D([0.10], [y], transform=tf, ls="none", marker="o", ms=7, mfc="#e03a2a", mec="none",
                       alpha=0.85))
    ax.text(0.115, y, "obstacle (collision disk)", transform=tf, **kw)
    for k, a in enumerate(_ALPHA_BANDS):
        ax.add_line(Line2D([0.33 + 0.02 * k, 0.35 + 0.02 * k], [y, y], transform=tf, color="#ff8c00", alpha=a,
                           lw=2.0))
    ax.text(0.415, y, "predicted trace, opacity = weight", transform=tf, **kw)
    ax.add_line(Line2D([0.72], [y], transform=tf, ls="none", marker="o", ms=7, mfc="none", mec="#ffb300",
                       mew=2.0))
    ax.text(0.735, y, "collision", transform=tf, **kw)
    ax.text(0.985, y, f"method {method}", transform=tf, ha="right", **{k: v for k, v in kw.items() if k != "va"},
            va="center")


class _Frames:
    """The figure, its static background and the animated artists; `draw(f)` paints frame f."""

    def __init__(self, rec: Recording, dpi: int, inches: float) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Polygon

        from .record import ROBOT_DIAMETER

        if not len(rec.steps):
            raise ValueError("the recording has no frames in the chosen range")
        self.rec = rec
        px = max(16, 16 * round(inches * dpi / 16))
        fig = Figure(figsize=(px / dpi, px / dpi), dpi=dpi, facecolor="white")
        self.canvas = canvas = FigureCanvasAgg(fig)
        if canvas.get_width_height() != (px, px):  # float rounding of figsize * dpi
            fig.set_size_inches((px + 0.5) / dpi, (px + 0.5) / dpi)
        self.size = w, _ = canvas.get_width_height()
        self.ax = ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        cfg = rec.config
        radius = float(cfg.get("arena", {}).get("radius", np.abs(rec.arena).max() if len(rec.arena) else 18.0))
        lim = 1.06 * radius
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_axis_off()
        outline = None
        if len(rec.arena):
            outline = ax.add_patch(Polygon(rec.arena, closed=True, facecolor="#f4f6f8", edgecolor="#555555",
                                           lw=1.2))
        _legend(ax, rec.meta.get("method", "?"))
        ax.text(0.012, 0.988, "step\ncollisions", transform=ax.transAxes, ha="left", va="top", fontsize=9)

        self.pts_per_unit = ppu = (w / (2 * lim)) * 72.0 / dpi  # marker sizes are in points
        rc = float(cfg.get("robot", {}).get("collision_radius", 0.4))

        def line(**kw):
            return ax.add_line(Line2D([], [], animated=True, **kw))

        self.bands = [line(color="#ff8c00", alpha=a, lw=1.0, zorder=2) for a in _ALPHA_BANDS]
        for band in self.bands:  # a trace beyond the wall means nothing: obstacles reflect there
            band.set_clip_path(outline)
        self.obstacles = line(ls="none", marker="o", ms=2 * rc * ppu, mfc="#e03a2a", mec="none", alpha=0.85,
                              zorder=3)
        self.robots = line(ls="none", marker="o", ms=max(2.0, ROBOT_DIAMETER * ppu), mfc="#2668e8", mec="none",
                           zorder=4)
        self.flashes = ax.scatter([], [], s=[], facecolors="none", edgecolors=[], lw=2.0, animated=True, zorder=5)
        self.counters = ax.text(0.16, 0.988, "", transform=ax.transAxes, ha="left", va="top", fontsize=9,
                                animated=True, zorder=6)
        canvas.draw()
        self.background = canvas.copy_from_bbox(fig.bbox)

        hits = rec.collisions
        self.hit_steps = np.array([e["step"] for e in hits], dtype=np.int64)
        self.hit_xy = np.array([(e["x"], e["y"]) for e in hits], dtype=float).reshape(-1, 2)
        stride = int(np.median(np.diff(rec.steps))) if len(rec.steps) > 1 else 1
        self.flash = max(FLASH_STEPS, 4 * stride)  # steps a collision marker lives
        self.cum_hits = np.searchsorted(np.sort(self.hit_steps), rec.steps, side="right")

    def draw(self, f: int) -> memoryview:
        """Paint frame f over the background; returns the canvas's RGBA buffer (h, w, 4)."""
        rec, ax, step = self.rec, self.ax, int(self.rec.steps[f])
        self.canvas.restore_region(self.background)
        for artist, xy in zip(self.bands, _banded_segments(rec.traces[f], rec.weights[f])):
            artist.set_data(xy[:, 0], xy[:, 1])
            ax.draw_artist(artist)
        for artist, xy in ((self.obstacles, rec.obstacles[f]), (self.robots, rec.robots[f])):
            artist.set_data(xy[:, 0], xy[:, 1])
            ax.draw_artist(artist)
        age = step - self.hit_steps
        live = (age >= 0) & (age < self.flash)
        if live.any():  # an expanding, fading ring
            k = age[live] / self.flash
            self.flashes.set_offsets(self.hit_xy[live])
            self.flashes.set_sizes((self.pts_per_unit * (1.0 + 3.0 * k)) ** 2)
            self.flashes.set_edgecolor(np.column_stack([np.ones_like(k), 0.7 * (1 - k), np.zeros_like(k), 1 - k]))  # type: ignore[arg-type]  # an (N, 4) RGBA array is accepted
            ax.draw_artist(self.flashes)
        self.counters.set_text(f"{step}\n{self.cum_hits[f]}")
        ax.draw_artist(self.counters)
        return self.canvas.buffer_rgba()


def render(source: str | Path | Recording, out_path: str | Path, fps: float = 30, every: int = 1,
           dpi: int = 100, *, inches: float = 6.4, start: int = 0, stop: int | None = None,
           progress=None) -> RenderStats:
    """Draw a recording to out_path (.mp4 or .gif): arena, robots, obstacles (their collision
    disks), the predicted parabolas (alpha = weight), collisions flashing, step and counters.

    source: an MCAP file from the recorder, a directory holding one, or a loaded Recording.
    every: one frame per this many recorded frames; start/stop: the step range.
    dpi x inches = pixels (rounded to a multiple of 16).  progress(done, total) after each frame.
    """
    t0 = time.perf_counter()
    out = Path(out_path)
    if out.suffix.lower() not in (".mp4", ".gif"):
        raise ValueError(f"{out}: the output must end in .mp4 or .gif")
    rec = source if isinstance(source, Recording) else load(source, every=every, start=start, stop=stop)
    frames = _Frames(rec, dpi, inches)
    writer = _writer(out, frames.size, fps)
    try:
        for f in range(len(rec.steps)):
            writer.send(frames.draw(f))
            if progress:
                progress(f + 1, len(rec.steps))
    finally:
        writer.close()
    w, h = frames.size
    return RenderStats(frames=len(rec.steps), seconds=time.perf_counter() - t0, width=w, height=h)


def snapshot(source: str | Path | Recording, out_png: str | Path, step: int | None = None, dpi: int = 100,
             *, inches: float = 6.4) -> int:
    """One frame as a PNG (the recorded frame at or before `step`; None: the last). Returns its step."""
    rec = source if isinstance(source, Recording) else load(source)
    if not len(rec.steps):
        raise ValueError("the recording has no frames")
    f = len(rec.steps) - 1 if step is None else max(0, int(np.searchsorted(rec.steps, step, side="right")) - 1)
    import matplotlib.image

    frames = _Frames(rec, dpi, inches)
    matplotlib.image.imsave(out_png, np.asarray(frames.draw(f)))  # print_png would drop the animated artists
    return int(rec.steps[f])
