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
- **looks** (100,000 particles at 960 x 540): 8-sample motion blur beside the same
  scene's single-sample frame, untinted and tinted (an age ramp), splatted discs of 64
  pixels (goal: at most 3x); depth of field (``camera.fStop``, ``camera.focusDistance``)
  beside the same perspective camera as a pinhole (goal: at most 1.5x); and a frame
  drawn from a USD point cache (read, uploaded and drawn, as ``particles-sim render``
  does less the PNG) beside the same frame drawn in the run (goal: at most 1.2x;
  a note instead where usd-core is missing); "over" compositing (half-opaque discs
  sorted front to back per tile) beside the same discs added (goal: at most 3x); one
  light with shadows on those discs beside them unlit (goal: at most 2.5x). Each row
  says its target met or not.

Variants are timed in turn, round after round; each figure is the median of its rounds,
each ratio the median of the rounds' ratios. Import-light: NumPy and pyopencl are
imported inside the functions.
"""

from __future__ import annotations

import argparse
import math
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
                        help="time colour against grey, the preview per particle, video "
                             "output against PNG, and motion blur, depth of field and "
                             "rendering from a cache against frames without them "
                             "(docs/benchmarks.md)")


def _system(n: int, resolution: int, radius_px: float, method: str, *, mode: str = "smooth",
            color: dict | None = None):

    width = 1.6
    render = {"mode": mode, "resolution": [resolution, resolution], "center": [0.5, 0.5],
              "width": width, "epsilon": radius_px * width / resolution, "exposure": 0.001,
              "method": method}
    if color is not None:
        render["color"] = color
    return _vortex_scene(n, render)


def _vortex_scene(n: int, render: dict, look: dict | None = None):
    """n particles of a unit cube turning in a vortex: every shot's scene, drawn as
    ``render`` says (and ``look``, the particles' own)."""
    initial = {"count": n} | ({"look": look} if look is not None else {})
    return from_dict({"seed": 1, "initialParticles": initial,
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


# The look issue's sizes: 100,000 particles at 960 x 540 (--quick: a sixteenth of the
# particles at half the size, so the test stays fast).
LOOK_COUNT = 100_000
LOOK_SIZE = (960, 540)
LOOK_BLUR = {"shutter": 0.5, "samples": 8}
AGE_RAMP = {"by": "age", "range": [0.0, 4.0],
            "ramp": [[0.0, "#ffd080"], [0.5, "#ff6040"], [1.0, "#4020a0"]]}
# Splat discs of 64 pixels' radius at 960 wide: the size ``auto`` starts splatting at,
# the rasteriser whose FFT an untinted blur runs once (psys-format.md's motionBlur).
BLUR_RADIUS_PX = 64.0
# The lens: a 4-pixel pinhole disc at the focus, f/0.5 focused on the cloud's centre,
# so that the cloud's near and far faces (depths 2 and 3) get blur circles of 4.2 and
# 2.8 pixels: a visible defocus that widens the discs by about 17% in area.
LENS_DISTANCE = 2.5
LENS_RADIUS_PX = 4.0
LENS = {"fStop": 0.5, "focusDistance": LENS_DISTANCE}
LOOK_TARGETS = {"blur": 3.0, "lens": 1.5, "cache": 1.2, "over": 3.0, "light": 2.5}
#: One light with shadows, on the "over" discs (beside the same discs unlit).
ONE_LIGHT = [{"direction": [0.4, -1.0, -0.3], "intensity": 1.5}]
#: "over" compositing: every particle a half-opaque grey disc of 4 pixels (exact, the
#: only rasteriser that composites), beside the same discs added.
OVER_RADIUS_PX = 4.0
OVER_LOOK = {"blend": "over", "opacity": 0.5, "color": "#c0c8d0"}


def _look_system(n: int, size: tuple[int, int], *, blur: dict | None = None,
                 color: dict | None = None, lens: dict | None = None,
                 camera: bool = False, radius_px: float = BLUR_RADIUS_PX,
                 method: str = "splat", look: dict | None = None,
                 lights: list | None = None):

    w, h = size
    render = {"mode": "smooth", "resolution": [w, h], "exposure": 0.001}
    if camera:
        # A unit cube of particles centred LENS_DISTANCE in front of a perspective camera.
        fov = 40.0
        focal_px = h / (2 * math.tan(math.radians(fov / 2)))
        render["camera"] = {"projection": "perspective",
                            "position": [0.5, 0.5, 0.5 + LENS_DISTANCE],
                            "lookAt": [0.5, 0.5, 0.5], "fov": fov, **(lens or {})}
        render["epsilon"] = radius_px * LENS_DISTANCE / focal_px
        render["method"] = "exact"
    else:
        width = 1.6
        render |= {"center": [0.5, 0.5], "width": width, "method": method,
                   "epsilon": radius_px * width / w}
    if blur is not None:
        render["motionBlur"] = blur
    if color is not None:
        render["color"] = color
    if lights is not None:
        render["lights"] = lights
    return _vortex_scene(n, render, look)


def _ratio_row(table: str, label: str, runtime, n: int, times: dict, base: str, case: str,
               target: float, base_label: str) -> list[ShotRow]:
    """The baseline's row and the case's, the case's ratio the median of the rounds'."""
    ms_base = statistics.median(times[base]) * 1e3
    ms_case = statistics.median(times[case]) * 1e3
    ratio = statistics.median(c / b for c, b in zip(times[case], times[base], strict=True))
    met = "met" if ratio <= target else "not met"
    return [ShotRow(table, f"{label}: {base_label}", runtime.device_name, n, ms_base,
                    note="baseline"),
            ShotRow(table, f"{label}: {case}", runtime.device_name, n, ms_case, ratio,
                    note=f"target <= {target:g}x: {met}")]


def bench_looks(runtime, rounds: int, quick: bool) -> list[ShotRow]:
    """Motion blur, depth of field and rendering from a point cache, each beside the
    same frame without it, timed in turns."""
    n, size, blur_px = LOOK_COUNT, LOOK_SIZE, BLUR_RADIUS_PX
    if quick:  # the discs shrink with the image, so the quick frames stay cheap
        n, size, blur_px = n // 16, (size[0] // 2, size[1] // 2), blur_px / 2
    res = f"{size[0]}x{size[1]}"
    rows: list[ShotRow] = []
    target = LOOK_TARGETS["blur"]
    for tint, color in (("untinted", None), ("tinted by age", AGE_RAMP)):
        sims = {"1 sample": Simulation(_look_system(n, size, color=color, radius_px=blur_px),
                                       runtime=runtime),
                "8 samples": Simulation(_look_system(n, size, color=color, blur=LOOK_BLUR,
                                                     radius_px=blur_px), runtime=runtime)}
        for sim in sims.values():
            sim.step(2)
        times = _in_turns(sims, rounds)
        label = f"motion blur, splat {blur_px:g} px, {res}, {tint}"
        rows += _ratio_row("looks", label, runtime, n, times, "1 sample", "8 samples",
                           target, "1 sample")
    sims = {"pinhole": Simulation(_look_system(n, size, camera=True, radius_px=LENS_RADIUS_PX),
                                  runtime=runtime),
            f"f/{LENS['fStop']:g} lens": Simulation(
                _look_system(n, size, camera=True, lens=LENS, radius_px=LENS_RADIUS_PX),
                runtime=runtime)}
    for sim in sims.values():
        sim.step(2)
    times = _in_turns(sims, rounds)
    rows += _ratio_row("looks", f"depth of field, exact {LENS_RADIUS_PX:g} px, {res}", runtime,
                       n, times, "pinhole", f"f/{LENS['fStop']:g} lens", LOOK_TARGETS["lens"],
                       "pinhole")
    sims = {"add": Simulation(_look_system(n, size, radius_px=OVER_RADIUS_PX, method="exact"),
                              runtime=runtime),
            "over, sorted": Simulation(_look_system(n, size, radius_px=OVER_RADIUS_PX,
                                                    method="exact", look=OVER_LOOK),
                                       runtime=runtime)}
    for sim in sims.values():
        sim.step(2)
    times = _in_turns(sims, rounds)
    rows += _ratio_row("looks", f"\"over\" compositing, exact {OVER_RADIUS_PX:g} px, {res}",
                       runtime, n, times, "add", "over, sorted", LOOK_TARGETS["over"], "add")
    sims = {"unlit": sims["over, sorted"],
            "one light": Simulation(_look_system(n, size, radius_px=OVER_RADIUS_PX,
                                                 method="exact", look=OVER_LOOK,
                                                 lights=ONE_LIGHT), runtime=runtime)}
    sims["one light"].step(2)
    times = _in_turns(sims, rounds)
    rows += _ratio_row("looks", f"a light with shadows, \"over\" {OVER_RADIUS_PX:g} px, {res}",
                       runtime, n, times, "unlit", "one light", LOOK_TARGETS["light"], "unlit")
    rows += bench_cache(runtime, rounds, n, size, blur_px)
    return rows


def bench_cache(runtime, rounds: int, n: int, size: tuple[int, int],
                blur_px: float) -> list[ShotRow]:
    """A frame drawn from a USD point cache (read from the file, uploaded, drawn:
    ``particles-sim render``'s work a frame, less the PNG) beside the same frame drawn
    in the run (``Simulation.render()``)."""
    import importlib.util

    from particles.cached import CacheRenderer, open_cache

    label = f"USD cache, splat {blur_px:g} px, {size[0]}x{size[1]}"
    if importlib.util.find_spec("pxr") is None:
        return [ShotRow("looks", label, runtime.device_name, n, None,
                        note="skipped: usd-core is not installed (the usd extra)")]
    system = _look_system(n, size, radius_px=blur_px)
    frames = 3
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cache.usdc"
        sim = Simulation(system, runtime=runtime)
        sim.run(frames, out=None, cache=str(path))
        drawer = CacheRenderer(open_cache(path), system, runtime)

        def from_cache():
            drawer.load(frames)
            return drawer.render()

        cases = {"in the run": sim.render, "from the cache": from_cache}
        times: dict[str, list[float]] = {name: [] for name in cases}
        for _ in range(rounds + 1):  # the first round builds the programs
            for name, draw in cases.items():
                runtime.queue.finish()
                t0 = time.perf_counter()
                draw()
                runtime.queue.finish()
                times[name].append(time.perf_counter() - t0)
        times = {name: t[1:] for name, t in times.items()}
    return _ratio_row("looks", label, runtime, n, times, "in the run", "from the cache",
                      LOOK_TARGETS["cache"], "in the run")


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
        rows += bench_looks(runtime, rounds, quick)
    return rows


def format_tables(rows: list[ShotRow]) -> str:
    out = []
    heads = {"colour": ("variant", "ms / frame", "x grey"),
             "preview": ("variant", "ms / frame", "x exact"),
             "outputs": ("output", "ms / frame", "x PNG run"),
             "looks": ("case", "ms / frame", "x baseline")}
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
