"""Pieces every command shares: config options, progress bars, the live view's options."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from foresight.core.config_io import parse_set_items
from foresight.core.params import Config, apply_overrides, load_config

__all__ = ["add_config_args", "add_live_args", "load_args_config", "progress_bar", "say", "serve_live"]


def say(line: str) -> None:
    """A progress or status line, on stderr (stdout is for results)."""
    print(line, file=sys.stderr, flush=True)


def progress_bar(desc: str, enabled: bool) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """A tqdm bar fed with (done, total), and its close(); silent when disabled."""
    if not enabled:
        return lambda done, total: None, lambda: None
    from tqdm import tqdm

    bar = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit="run-step", unit_scale=True, file=sys.stderr,
                       mininterval=0.5, smoothing=0.1)
        bar.update(done - bar.n)

    def close() -> None:
        if bar is not None:
            bar.close()

    return update, close


def add_config_args(p: argparse.ArgumentParser) -> None:
    """--config FILE and --set SECTION.KEY=VALUE (read by `load_args_config`)."""
    p.add_argument("--config", type=Path, help="TOML file with overrides of the calibrated defaults")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override one parameter, e.g. --set robot.collision_radius=0.4 (repeatable)")


def load_args_config(args: argparse.Namespace) -> Config:
    """The calibrated defaults, then --config FILE, then every --set (ConfigError names the key)."""
    return apply_overrides(load_config(args.config), parse_set_items(args.set), source="--set")


def add_live_args(p: argparse.ArgumentParser) -> None:
    """--live, --port and --wait (the live view's options, for `serve_live`)."""
    p.add_argument("--live", action="store_true",
                   help="serve the run over the Foxglove WebSocket protocol on ws://127.0.0.1:PORT")
    p.add_argument("--port", type=int, default=8765, help="live server port (0: any free port)")
    p.add_argument("--wait", type=float, default=0.0, metavar="SECONDS",
                   help="with --live: wait up to this long for a viewer to subscribe before the run starts")


def serve_live(stack: ExitStack, cfg: Config, port: int, wait: float, **view: Any) -> Any:
    """Start a LiveServer (closed with `stack`), say where, wait up to `wait` s for a viewer."""
    from orchestrator.view.live import LiveServer

    live = stack.enter_context(LiveServer(cfg, port=port, **view))
    say(f"live view on {live.url} (Foxglove: Open connection > Foxglove WebSocket)")
    if wait and not live.wait_for_client(wait):
        say(f"no viewer after {wait:g} s; running anyway")
    return live
