"""``particles-sim bench --shots``: what colour, the preview and video output cost.

Every number is measured in this run, beside its reference (each device in turn):

- **colour**: a written frame (``Simulation.render()``: projection, tint pass,
  rasteriser, copy back) of the same particles in grey and in colour (a speed ramp,
  three channels), as ms a frame and the colour/grey ratio (the goal: at most 2x).
  Two cases: the exact rasteriser (262,144 particles at 512 x 512, discs of 4 pixels)
  and the splat (1,048,576 particles at 1024 x 1024, discs of 73 pixels: the paper's
  two-forces frame).
- **preview**: the preview's frame (red dots, ``render.mode: preview``) at 1,048,576 and
  4,194,304 particles, as ns a particle, beside the exact grey frame of the same
  particles (1024 x 1024, 4-pixel discs).
- **outputs**: frames a second of ``Simulation.run`` over a light scene (65,536 particles,
  512 x 512) with no output, PNG frames, a video (``--video``, H.264 through
  imageio-ffmpeg) with no PNG, and both; the ratio is to the PNG run. Skipped (and said)
  when the ``video`` extra is not installed.

Variants are timed in turn, round after round; each figure is the median of its rounds,
each ratio the median of the rounds' ratios. Import-light: NumPy and pyopencl are
imported inside the functions.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from particles.errors import OptionalDependencyError
from particles.runtime import Runtime
from particles.scene.loader import from_dict
from particles.simulation import Simulation
from particles.tools.report import cell, write_csv

COLOUR_CASES = {
    # name: (particles, resolution, disc radius in pixels, method)
    "exact": (262_144, 512, 4.0, "exact"),
    "splat": (1_048_576, 1024, 73.0, "splat"),
}
PREVIEW_COUNTS = (1_048_576, 4_194_304)
OUTPUT_COUNT = 65_536
SPEED_RAMP = {"by": "speed", "range": [0.0, 1.0],
              "ramp": [[0.0, "#2040ff"], [0.5, "#40ffa0"], [1.0, "#ffd080"]]}


@dataclass
class ShotRow:
    table: str
    variant: str
    device: str
    particles: int
    ms: float | None
    ratio: float | None = None
    ns_per_particle: float | None = None
    note: str = ""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--shots", action="store_true",
                        help="time colour against grey, the preview per particle and video "
                             "output against PNG (docs/benchmarks.md)")


def _system(n: int, resolution: int, radius_px: float, method: str, *, mode: str = "smooth",
            color: dict | None = None):

    width = 1.6
    render = {"mode": mode, "resolution": [resolution, resolution], "center": [0.5, 0.5],
              "width": width, "epsilon": radius_px * width / resolution, "exposure": 0.001,
              "method": method}
    if color is not None:
        render["color"] = color
    return from_dict({"seed": 1, "initialParticles": {"count": n},
                      "forces": [{"kernel": "vortex", "strength": 0.5, "axis": [0, 0, 1],
                                  "particle": {"x": 0.5, "y": 0.5, "z": 0.5}}],
                      "integration": {"kernel": "rk4", "timestep": 0.01},
                      "render": render})


def _time_render(sim, rounds: int) -> list[float]:
    sim.render()  # builds the programs
    sim.runtime.queue.finish()
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        sim.render()
        sim.runtime.queue.finish()
        out.append(time.perf_counter() - t0)
    return out


def _in_turns(sims: dict, rounds: int) -> dict[str, list[float]]:
    times: dict[str, list[float]] = {name: [] for name in sims}
    for sim in sims.values():
        _time_render(sim, 1)
    for _ in range(rounds):
        for name, sim in sims.items():
            times[name] += _time_render(sim, 1)
    return times


def bench_colour(runtime, rounds: int, quick: bool) -> list[ShotRow]:

    rows = []
    for _case, (n, res, radius, method) in COLOUR_CASES.items():
        if quick:
            n, res = n // 16, res // 2
        sims = {"grey": Simulation(_system(n, res, radius, method), runtime=runtime),
                "colour": Simulation(_system(n, res, radius, method, color=SPEED_RAMP),
                                     runtime=runtime)}
        for sim in sims.values():
            sim.step(1)
        times = _in_turns(sims, rounds)
        grey = statistics.median(times["grey"])
        ratio = statistics.median(c / g for c, g in zip(times["colour"], times["grey"],
                                                        strict=True))
        label = f"{method}, {res}x{res}, {radius:g}-pixel discs"
        rows.append(ShotRow("colour", f"{label}: grey", runtime.device_name, n, grey * 1e3))
        rows.append(ShotRow("colour", f"{label}: colour (speed ramp)", runtime.device_name, n,
                            statistics.median(times["colour"]) * 1e3, ratio,
                            note="goal <= 2x grey"))
    return rows


def bench_preview(runtime, rounds: int, quick: bool) -> list[ShotRow]:

    rows = []
    for n in PREVIEW_COUNTS:
        if quick:
            n //= 16
        sims = {"exact": Simulation(_system(n, 1024, 4.0, "exact"), runtime=runtime),
                "preview": Simulation(_system(n, 1024, 4.0, "auto", mode="preview"),
                                      runtime=runtime)}
        times = _in_turns(sims, rounds)
        for name in ("exact", "preview"):
            t = statistics.median(times[name])
            ratio = (None if name == "exact" else statistics.median(
                p / e for p, e in zip(times["preview"], times["exact"], strict=True)))
            rows.append(ShotRow("preview", f"{name} (1024x1024)", runtime.device_name, n,
                                t * 1e3, ratio, t / n * 1e9,
                                "x exact grey" if ratio is not None else "reference"))
    return rows


def bench_outputs(runtime, rounds: int, quick: bool, frames: int = 48) -> list[ShotRow]:

    n = OUTPUT_COUNT // (16 if quick else 1)
    frames = 12 if quick else frames
    system = _system(n, 512, 4.0, "exact")
    variants = {"no output": {}, "PNG frames": {"out": "frames"},
                "video, no PNG": {"out": None, "video": "out.mp4"},
                "PNG frames + video": {"out": "frames", "video": "out.mp4"}}
    times: dict[str, list[float]] = {name: [] for name in variants}
    notes: dict[str, str] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for name, kw in variants.items():
                if name in notes:
                    continue
                folder = Path(tmp) / f"{r}-{name.replace(' ', '_').replace(',', '')}"
                folder.mkdir()
                args = {k: (str(folder / v) if isinstance(v, str) else v)
                        for k, v in kw.items()}
                sim = Simulation(system, runtime=runtime)
                sim.build_output_programs()
                try:
                    summary = sim.run(frames, **({"out": None} | args))
                except (OptionalDependencyError, TypeError) as exc:
                    notes[name] = f"not run: {str(exc).splitlines()[0]}"
                    continue
                times[name].append(summary.seconds / frames)
    base = times["PNG frames"]
    rows = []
    for name in variants:
        t = times[name]
        if not t:
            rows.append(ShotRow("outputs", name, runtime.device_name, n, None,
                                note=notes.get(name, "")))
            continue
        ratio = statistics.median(a / b for a, b in zip(t, base, strict=False)) if base else None
        rows.append(ShotRow("outputs", name, runtime.device_name, n,
                            statistics.median(t) * 1e3, ratio,
                            note=f"{1 / statistics.median(t):.1f} frames/s, {frames} frames"))
    return rows


def measure(args: argparse.Namespace) -> list[ShotRow]:
    from particles.tools.bench import bench_devices

    quick = args.quick
    rounds = args.repeats or (2 if quick else 7)
    rows: list[ShotRow] = []
    for device in bench_devices(args.devices):
        runtime = Runtime(device)
        print(f"[bench --shots] {runtime.device_name}", file=sys.stderr)
        rows += bench_colour(runtime, rounds, quick)
        rows += bench_preview(runtime, rounds, quick)
        rows += bench_outputs(runtime, max(1, rounds // 2), quick)
    return rows


def format_tables(rows: list[ShotRow]) -> str:
    out = []
    heads = {"colour": ("variant", "ms / frame", "x grey"),
             "preview": ("variant", "ms / frame", "x exact"),
             "outputs": ("output", "ms / frame", "x PNG run")}
    for device in dict.fromkeys(r.device for r in rows):
        for table, (what, ms, ratio) in heads.items():
            got = [r for r in rows if r.device == device and r.table == table]
            if not got:
                continue
            out.append(f"**{table}** on {device}\n")
            out.append(f"| {what} | particles | {ms} | {ratio} | ns / particle | note |")
            out.append("|---|---:|---:|---:|---:|---|")
            for r in got:
                out.append(f"| {r.variant} | {r.particles:,} | {cell(r.ms, '.2f')} "
                           f"| {cell(r.ratio, '.2f')} | {cell(r.ns_per_particle, '.2f')} "
                           f"| {r.note} |")
            out.append("")
    return "\n".join(out)


def main(args: argparse.Namespace) -> int:
    rows = measure(args)
    print(format_tables(rows))
    if args.csv:
        write_csv(args.csv, rows, ShotRow)
    return 0
