"""Render the README's gallery: frames of every scene in systems/, with their statistics.

    python scripts/gallery.py [--out docs/gallery] [--frames 120] [SCENE ...]

For each scene, frames 1, frames/2 and frames (the CLI's default length, 120) are
rendered through the scene's own tonemap and written side by side as
``<out>/<scene>.png`` (each frame scaled to 256 pixels across); a line per frame reports
the share of lit pixels, of pixels clipped to white and of lit pixels in the 4-pixel
border (what tests/test_systems.py holds the scenes to). About a minute on two CPU cores.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

import particles
from particles.render.tonemap import quantise, to_display
from particles.simulation import Simulation

REPO = Path(__file__).resolve().parents[1]
THUMB = 256


def stats(display: np.ndarray) -> tuple[float, float, float]:
    grey = display.max(axis=2) if display.ndim == 3 else display
    lit = grey > 10 / 255
    border = np.concatenate([lit[:4].ravel(), lit[-4:].ravel(), lit[:, :4].ravel(),
                             lit[:, -4:].ravel()])
    return float(lit.mean()), float((grey >= 254 / 255).mean()), float(border.mean())


def thumb(display: np.ndarray) -> Image.Image:
    pixels = quantise(display, 8)
    image = Image.fromarray(pixels, "RGB" if pixels.ndim == 3 else "L").convert("RGB")
    h = round(image.height * THUMB / image.width)
    return image.resize((THUMB, h), Image.LANCZOS)


def render_scene(path: Path, frames: list[int], out: Path) -> None:
    sim = Simulation(particles.load(path))
    tiles = []
    start = time.perf_counter()
    for f in frames:
        sim.step(f - sim.frame)
        display = to_display(sim.render(), sim.system.render.tonemap)
        lit, clip, border = stats(display)
        print(f"  {path.name} frame {f}: lit {lit:.1%}, clipped {clip:.2%}, border "
              f"{border:.1%}, {sim.live_count:,} particles")
        tiles.append(thumb(display))
    sheet = Image.new("RGB", (sum(t.width for t in tiles) + 4 * (len(tiles) - 1),
                              max(t.height for t in tiles)), (40, 40, 40))
    x = 0
    for t in tiles:
        sheet.paste(t, (x, 0))
        x += t.width + 4
    sheet.save(out / f"{path.stem}.png", optimize=True)
    print(f"  {path.name}: {time.perf_counter() - start:.1f} s -> {out / (path.stem + '.png')}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", help="scene files (default: every systems/*.psys)")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "gallery")
    ap.add_argument("--frames", type=int, default=120)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    paths = [Path(s) for s in args.scenes] or sorted((REPO / "systems").glob("*.psys"))
    for path in paths:
        n = args.frames
        render_scene(path, sorted({1, max(1, n // 2), n}), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
