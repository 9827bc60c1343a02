"""``particles-sim render CACHE SCENE``: a point cache's frames drawn with the scene's
current ``render`` block, without simulating (:mod:`particles.cached`; docs/outputs.md).

The frame files are ``run``'s (``frame_0001.png`` ... in ``-o DIR``, ``--format``), so
a look change costs a render, not a simulation."""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    from particles.sinks.frames import FORMATS

    parser.add_argument("cache", help="the point cache a run wrote (run --cache): a USD file "
                                      "(.usd, .usdc, .usda) or a folder of PLY files")
    parser.add_argument("scene", help="the .psys file whose render block draws the frames")
    parser.add_argument("--frames", metavar="A-B",
                        help="the frames to render, first and last (default: every frame "
                             "of the cache)")
    parser.add_argument("-o", "--out", metavar="DIR",
                        help="folder for frame_0001.png ... (default: out/<scene name>)")
    parser.add_argument("--format", choices=list(FORMATS), default="png8",
                        help="the frame files, as run writes them: png8 (default), png16 or "
                             "exr (exr extra)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace frames an earlier run or render left in the folder")
    parser.add_argument("--device", metavar="DEV",
                        help="OpenCL device: a name substring or 'platform:device' index "
                             "(default: PYOPENCL_CTX, else the PoCL CPU device)")


def main(args: argparse.Namespace) -> int:
    from pathlib import Path

    from particles.cached import frames_option, render_cache
    from particles.messages import printable
    from particles.scene import load

    frames = frames_option(args.frames) if args.frames is not None else None
    system = load(args.scene)
    out = Path(args.out or Path("out") / Path(args.scene).stem)
    summary = render_cache(args.cache, system, out, frames=frames, format=args.format,
                           overwrite=args.overwrite, device=args.device)
    print(printable(summary.line()))
    return 0
