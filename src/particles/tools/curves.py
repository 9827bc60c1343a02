"""``particles-sim curves SCENE -o curves.png``: every curve of a scene against frames.

One panel per animated value, titled with its JSON path (``emitters[0].birthRate``,
``forces[1].axis[2]``): the curve sampled finely, its keys as dots and, for Bezier
curves, its handles as squares joined to their keys. The frames shown run from 0 to past
the last key (or to ``--frames``). The first step towards the paper's design tool.

Import-light (the CLI imports it to build its parser): matplotlib, NumPy and the scene
loader are imported in :func:`main`.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from particles.errors import SceneError
from particles.messages import shown
from particles.resources import require
from particles.scene import load
from particles.scene.curves import CurveJson, bezier_controls, smooth_slopes
from particles.scene.validation import format_path
from particles.sinks.atomic import atomic_path, check_new_file

#: Points each curve is sampled at for its line.
SAMPLES = 600


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="the .psys file")
    parser.add_argument("-o", "--out", metavar="PNG", default="curves.png",
                        help="the picture to write (default curves.png)")
    parser.add_argument("--frames", type=int, metavar="N",
                        help="frames shown (default: a little past the last key)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the picture if it exists")


def scene_curves(system) -> list[tuple[str, Any]]:
    """(JSON path, curve) for every curve of ``system``, in file order."""

    found: list[tuple[str, Any]] = []

    def walk(node: Any, path: tuple) -> None:
        if isinstance(node, CurveJson):
            found.append((format_path(path), node.curve))
        elif isinstance(node, dict):
            for key, value in node.items():
                walk(value, (*path, key))
        elif isinstance(node, (list, tuple)):
            for i, value in enumerate(node):
                walk(value, (*path, i))

    form = system.to_json()
    for section in ("forces", "emitters", "render"):
        walk(form.get(section, []), (section,))
    return found


def draw(curves: list[tuple[str, Any]], path: Path, frames: float | None = None) -> None:
    """The panels of ``curves`` into the PNG ``path`` (matplotlib, headless)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    last = max(c.frames[1] for _, c in curves)
    end = frames if frames is not None else max(1.0, last * 1.1)
    start = min(0.0, min(c.frames[0] for _, c in curves))
    columns = min(3, len(curves))
    rows = math.ceil(len(curves) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 2.8 * rows), squeeze=False)
    t = np.linspace(start, end, SAMPLES)
    for ax, (name, curve) in zip(axes.flat, curves, strict=False):
        ax.plot(t, curve(t), color="#1f5fa8", lw=1.6)
        kf = [k.frame for k in curve.keys]
        kv = [k.value for k in curve.keys]
        ax.plot(kf, kv, "o", color="#d0402b", ms=5, zorder=3)
        if curve.interpolation == "bezier" and len(curve.keys) > 1:
            controls = bezier_controls(curve.keys, smooth_slopes(np.array(kf), np.array(kv)))
            for seg in controls:
                for key, handle in ((seg[0], seg[1]), (seg[3], seg[2])):
                    ax.plot([key[0], handle[0]], [key[1], handle[1]], color="#888", lw=0.8)
                    ax.plot(handle[0], handle[1], "s", color="#555", ms=3.5)
        ax.set_title(f"{name}  ({curve.interpolation})", fontsize=9)
        ax.set_xlabel("frame", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(curves):]:
        ax.axis("off")
    fig.tight_layout()

    # Written beside the target and renamed (never a half-written picture), as every
    # output is, so that a device or a folder there is refused, not replaced.
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)


def main(args: argparse.Namespace) -> int:

    require("matplotlib", "plot", "curves")  # before any work
    if args.frames is not None and args.frames < 1:
        raise SceneError(f"--frames: got {args.frames}; expected >= 1.", value=args.frames,
                         expected=">= 1")

    out = Path(args.out)
    if not out.parent.is_dir():
        raise SceneError(f"{shown(out)}: its folder {shown(out.parent)} does not exist; "
                         f"expected an existing folder.", path=str(out), value=str(out.parent),
                         expected="an existing folder")
    # The check every output makes: taken (without --overwrite), a folder, a device.
    check_new_file(out, overwrite=args.overwrite, what="the curves' picture", option="-o FILE")
    system = load(args.scene)
    curves = scene_curves(system)
    if not curves:
        print(f"{shown(args.scene)}: no curves (nothing in the scene changes over time); "
              f"nothing written")
        return 0
    draw(curves, out, args.frames)
    print(f"{len(curves)} curve(s) of {shown(args.scene)} drawn in {shown(out)}")
    return 0
