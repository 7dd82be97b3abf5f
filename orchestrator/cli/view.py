"""Seeing a run on the command line: render a recording or a run directory."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from foresight.core.errors import ForesightError

from .common import progress_bar

__all__ = ["add_commands"]


def cmd_render(args: argparse.Namespace) -> int:
    """`foresight render`: a recording or run directory (replayed into recording.mcap first)
    as an animation, or one step as a .png."""
    from orchestrator.view.render import render, snapshot

    try:
        if args.source.is_dir() and not any(args.source.glob("*.mcap")):
            from orchestrator.view.replay import record_run  # a fleet run directory: replay it first

            record_run(args.source, args.source / "recording.mcap")
        if args.out.suffix.lower() == ".png":
            step = snapshot(args.source, args.out, step=args.stop, dpi=args.dpi)
            print(f"wrote {args.out}: step {step}")
            return 0
        update, close = progress_bar("render", not args.no_progress)
        try:
            st = render(args.source, args.out, fps=args.fps, every=args.every, dpi=args.dpi,
                        start=args.start, stop=args.stop, progress=update)
        finally:
            close()
    except (FileNotFoundError, ValueError) as e:
        raise ForesightError(str(e)) from None
    print(f"wrote {args.out}: {st.frames} frames, {st.width}x{st.height}, {st.seconds:.1f} s ({st.fps:.0f} frames/s)")
    return 0


def add_commands(sub: Any) -> None:
    """Register `render` on `sub`."""
    p = sub.add_parser("render", help="draw a recording as an animation (.mp4, .gif) or one frame (.png)")
    p.add_argument("source", type=Path,
                   help="FILE.mcap written by --record, or a run directory (of foresight launch, or holding a .mcap)")
    p.add_argument("--out", "-o", type=Path, required=True, help="run.mp4, run.gif or frame.png")
    p.add_argument("--fps", type=float, default=30)
    p.add_argument("--every", type=int, default=1, help="one frame per this many recorded frames")
    p.add_argument("--dpi", type=int, default=100, help="pixels = 6.4 x dpi (100: 640 x 640)")
    p.add_argument("--start", type=int, default=0, help="first step")
    p.add_argument("--stop", type=int, help="last step (for .png: the step shown; default the last)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_render)
