"""Animations of a recording: real ffmpeg output, decoded back and checked frame by frame."""

import itertools

import imageio_ffmpeg
import numpy as np
import pytest

from foresight.core.params import Config
from orchestrator.sim.batch import simulate
from orchestrator.view.record import McapRecorder
from orchestrator.view.render import load, render, snapshot

CFG = Config().replace(run__robots=10, obstacles__count=2, run__steps=24, run__runs=1, run__seed=3,
                       run__method="pred", robot__collision_radius=3.0, obstacles__speed_ratio=3.0)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("render") / "run.mcap"
    with McapRecorder(path, CFG) as rec:
        res = simulate(CFG, observer=rec)
    return path, res


def _frames(path):
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in gen]
    return (w, h), frames


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_render_writes_one_frame_per_recorded_step(recording, tmp_path, suffix):
    path, _ = recording
    out = tmp_path / f"run{suffix}"
    stats = render(path, out, fps=10, dpi=50)  # 6.4 in x 50 dpi = 320 px
    assert stats.frames == CFG.run.steps + 1 and (stats.width, stats.height) == (320, 320)
    size, frames = _frames(out)
    assert size == (320, 320)
    assert len(frames) == stats.frames
    changed = [np.any(a != b) for a, b in itertools.pairwise(frames)]
    assert all(changed)  # the counter and the swarm move every frame
    assert frames[0].mean() > 200  # a light background, not a black frame


def test_every_and_range_pick_the_frames(recording, tmp_path):
    path, _ = recording
    stats = render(path, tmp_path / "thin.mp4", every=4, dpi=50)
    assert stats.frames == len(range(0, CFG.run.steps + 1, 4))
    stats = render(path, tmp_path / "part.mp4", start=10, stop=19, dpi=50)
    _, frames = _frames(tmp_path / "part.mp4")
    assert stats.frames == len(frames) == 10


def test_collisions_flash(recording, tmp_path):
    path, res = recording
    assert len(res.events) > 0
    step = int(res.events[0, 1])
    rec = load(path)
    quiet = load(path)
    quiet.events = []  # the same run without its collisions
    render(rec, tmp_path / "hit.mp4", dpi=50)
    render(quiet, tmp_path / "quiet.mp4", dpi=50)
    _, hit = _frames(tmp_path / "hit.mp4")
    _, calm = _frames(tmp_path / "quiet.mp4")
    f = int(np.searchsorted(rec.steps, step))
    diff = np.abs(hit[f].astype(int) - calm[f].astype(int)).sum(axis=-1)  # (h, w)
    e = rec.collisions[0]
    lim = 1.06 * CFG.arena.radius  # the drawn extent
    h, w = diff.shape
    col, row = int((e["x"] + lim) / (2 * lim) * w), int((lim - e["y"]) / (2 * lim) * h)
    near = diff[max(0, row - 12):row + 13, max(0, col - 12):col + 13]
    assert (near > 60).sum() > 10  # a visible ring where the hit was


def test_bad_output_and_missing_source_are_errors(recording, tmp_path):
    path, _ = recording
    with pytest.raises(ValueError, match=r"mp4 or \.gif"):
        render(path, tmp_path / "run.avi")
    with pytest.raises(FileNotFoundError):
        render(tmp_path / "nope.mcap", tmp_path / "run.mp4")
    run_dir = path.parent  # a run directory holding one recording is accepted
    assert render(run_dir, tmp_path / "dir.gif", dpi=30, stop=3).frames == 4


def test_snapshot_writes_one_frame_as_png(recording, tmp_path):
    import matplotlib.image

    path, _ = recording
    assert snapshot(path, tmp_path / "still.png", step=13, dpi=50) == 13
    img = matplotlib.image.imread(tmp_path / "still.png")
    assert img.shape[:2] == (320, 320)
    robot_blue = (img[:280, :, 2] > 0.8) & (img[:280, :, 0] < 0.3)  # above the legend
    assert robot_blue.sum() >= CFG.run.robots  # the robots are drawn, not only the background
    assert snapshot(path, tmp_path / "last.png", dpi=50) == CFG.run.steps
