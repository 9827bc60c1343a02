"""``particles-sim bench``: the paper's figure 7, on every OpenCL device present.

For the paper's three benchmark scenes (``systems/n-body.psys``, 16,384 particles, all
pairs; ``systems/simple-gravity.psys``, two emitters of 20 particles a frame and three
wells; ``systems/two-forces.psys``, 1,048,576 particles and two normal forces) it times
frames as a user runs them, ``Simulation.run(frames, out=None)`` and then with PNG
output on, and beside each, in the same run:

- a NumPy version of the same step (vectorised, float32, the way a user would write it
  by hand; n-body is chunked so that memory stays bounded and, where a frame would
  take too long, timed on a block of rows and scaled up), and the ratio project/NumPy;
- for n-body, a C reference (``benchmark_c/nbody_omp.c``: OpenMP threads, vectorised
  inner loop, built now with the machine's C compiler at ``-O3 -march=native
  -fopenmp``), the stand-in for what the CPU can do, and the ratio in interactions/s;
- for two-forces, a device copy kernel (``kernels/copy.cl``) moving the same bytes as
  a step (pos and prev read and written: 64 B a particle in float32), the memory
  bandwidth ceiling, and the ratio in bytes/s; and one 1024 x 1024 render;
- simple-gravity at the paper's scale and after 10,000 frames of growth;
- the paper's own figures (Radeon 4890 GPU and Core 2 Duo CPU).

One table goes to stdout; ``--csv``, ``--out-md`` and ``--chart`` keep the numbers,
a Markdown report (machine, devices, table) and a bar chart in the style of the
paper's figure 7. ``--from-csv`` redraws those from earlier runs (several CSV files:
a CPU run and a GPU run side by side) without measuring. ``--sweep`` times every
layout of the pair-force kernel (see particles.runtime.tuning) instead; ``--layouts`` and
``--first-run`` (particles.tools.layouts_bench) what the vector limits of the kernels
and their checks in a child process cost.

This module stays import-light (the CLI imports it to build its parser): NumPy,
pyopencl and matplotlib are imported inside the functions that need them.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from particles.errors import DeviceError, SceneError
from particles.params import layout as param_layout
from particles.params import pack, step_params
from particles.reference import physics as ref
from particles.resources import require, systems_dir
from particles.runtime import Runtime
from particles.runtime.device import all_devices, describe_devices, select_device
from particles.runtime.traits import DeviceTraits
from particles.runtime.tuning import pair_layout
from particles.scene.model import GRAVITATIONAL_CONSTANT, Force, System
from particles.simulation import Simulation

#: The paper's figure 7, frames per second: (Radeon 4890 GPU, Core 2 Duo CPU).
PAPER_FPS = {"n-body": (70.0, 7.0), "simple-gravity": (145.0, 475.0), "two-forces": (30.0, 7.0)}
PAPER_DEVICES = ("Radeon 4890 (paper)", "Core 2 Duo (paper)")
SCENE_FILES = {"n-body": "n-body.psys", "simple-gravity": "simple-gravity.psys",
               "two-forces": "two-forces.psys"}
GROWN = "simple-gravity grown"
RENDER = "two-forces render"
FIRST_RUN = "simple-gravity first run"
#: Frames of the first-run measurement (the README's quick start runs 120).
FIRST_RUN_FRAMES = 120
#: Flops counted per pair interaction (the usual n-body convention).
FLOPS_PER_INTERACTION = 20
#: Bytes a two-forces step must move per particle and per byte of real: pos and prev,
#: four reals each, read once and written once.
STEP_REALS = 2 * 2 * 4
C_FLAGS = ("-O3", "-march=native", "-fopenmp", "-fno-math-errno")


@dataclass
class Row:
    """One measurement. ``kind``: opencl, numpy, c, copy, render or paper."""

    scene: str
    kind: str
    device: str
    particles: int
    fps: float | None = None
    fps_png: float | None = None
    rate: float | None = None  # n-body: interactions/s; two-forces: bytes/s
    note: str = ""


@dataclass(frozen=True)
class Sizes:
    nbody: tuple[int, ...] | None  # None: 16,384, and 262,144 too on GPUs
    two_forces: int | None  # None: the scene's count
    frames: dict[str, int]
    png_frames: dict[str, int]
    growth_frames: int
    repeats: int
    render_resolution: tuple[int, int]
    budget_s: float  # seconds a timed run should take, about


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, metavar="N",
                        help="frames per timed run (default: per scene, about a second each)")
    parser.add_argument("--devices", metavar="SPECS",
                        help="comma-separated device specs (name substrings or 'p:d' indices; "
                             "default: every device but the Oclgrind simulator)")
    parser.add_argument("--quick", action="store_true",
                        help="small sizes and few frames (seconds; for tests)")
    parser.add_argument("--no-c", action="store_true", help="skip the C/OpenMP reference")
    parser.add_argument("--no-numpy", action="store_true", help="skip the NumPy versions")
    parser.add_argument("--no-png", action="store_true", help="skip the runs with PNG output")
    parser.add_argument("--nbody-count", metavar="N[,N...]",
                        help="n-body particle counts (default 16384, and 262144 on GPUs)")
    parser.add_argument("--two-forces-count", type=int, metavar="N",
                        help="two-forces particle count (default: the scene's 1,048,576)")
    parser.add_argument("--growth-frames", type=int, metavar="N",
                        help="frames of simple-gravity growth before the second timing "
                             "(default 10000)")
    parser.add_argument("--repeats", type=int, metavar="N",
                        help="timed runs per measurement, median reported (default 3)")
    parser.add_argument("--systems", metavar="DIR",
                        help="folder holding the paper's .psys scenes (default: the scenes shipped "
                             "with the package)")
    parser.add_argument("--out-md", metavar="PATH",
                        help="write a Markdown report (replaces the part between the "
                             "'<!-- bench:NAME -->' markers if the file has them)")
    parser.add_argument("--md-section", default="results", metavar="NAME",
                        help="marker name for --out-md (default: results)")
    parser.add_argument("--csv", metavar="PATH", help="write every measurement as CSV")
    parser.add_argument("--chart", metavar="PATH", help="write the figure-7 bar chart (PNG)")
    parser.add_argument("--from-csv", nargs="+", metavar="CSV",
                        help="measure nothing: redraw table, report and chart from CSV files")
    parser.add_argument("--sweep", action="store_true",
                        help="time every pair-force kernel layout on each device instead")
    from particles.tools import checkpoint_bench, effects_bench, layouts_bench, shots_bench

    effects_bench.configure(parser)
    shots_bench.configure(parser)
    checkpoint_bench.configure(parser)
    layouts_bench.configure(parser)


# -- entry point ---------------------------------------------------------------------------


def main(args: argparse.Namespace) -> int:

    if args.chart:
        # Before any measuring: a chart asked for without its extra is a one-line error.

        require("matplotlib", "plot", "bench --chart")
    if args.from_csv:
        rows, machine = [], {}
        for path in args.from_csv:
            got, info = read_csv(Path(path))
            rows += got
            for key, value in info.items():
                if key in machine and machine[key] != value:
                    value = f"{machine[key]}; {value}"
                machine[key] = value
    elif args.sweep:
        return sweep(args)
    elif args.effects:
        from particles.tools import effects_bench

        return effects_bench.main(args)
    elif args.shots:
        from particles.tools import shots_bench

        return shots_bench.main(args)
    elif args.checkpoints:
        from particles.tools import checkpoint_bench

        return checkpoint_bench.main(args)
    elif args.layouts or args.first_run:
        from particles.tools import layouts_bench

        return layouts_bench.main(args)
    else:
        for name in ("frames", "repeats", "growth_frames", "two_forces_count"):
            value = getattr(args, name)
            if value is not None and value < 1:
                raise SceneError(f"--{name.replace('_', '-')}: got {value}; expected >= 1.",
                                 value=value, expected=">= 1")
        machine = machine_info()
        rows = measure(args, machine)
    print(format_table(rows))
    if args.csv:
        write_csv(Path(args.csv), rows, machine)
    if args.out_md:
        write_markdown(Path(args.out_md), rows, machine, args.md_section,
                       chart=Path(args.chart) if args.chart else None)
    if args.chart:
        message = write_chart(Path(args.chart), rows)
        if message:
            print(message, file=sys.stderr)
    return 0


def sizes(args: argparse.Namespace) -> Sizes:
    quick = args.quick
    frames = ({"n-body": 3, "simple-gravity": 20, "two-forces": 3, GROWN: 20} if quick else
              {"n-body": 10, "simple-gravity": 500, "two-forces": 50, GROWN: 200})
    png = ({"n-body": 2, "simple-gravity": 5, "two-forces": 2, GROWN: 5} if quick else
           {"n-body": 5, "simple-gravity": 100, "two-forces": 10, GROWN: 50})
    if args.frames:
        frames = dict.fromkeys(frames, args.frames)
        png = dict.fromkeys(png, args.frames)
    counts = parse_counts(args.nbody_count) if args.nbody_count else ((1024,) if quick else None)
    return Sizes(
        nbody=counts,
        two_forces=args.two_forces_count or (16384 if quick else None),
        frames=frames,
        png_frames=png,
        growth_frames=args.growth_frames or (200 if quick else 10000),
        repeats=args.repeats or (1 if quick else 3),
        render_resolution=(256, 256) if quick else (1024, 1024),
        budget_s=0.3 if quick else 3.0,
    )


def parse_counts(text: str) -> tuple[int, ...]:
    """``--nbody-count 16384,262144`` as integers >= 1."""

    try:
        counts = tuple(int(c) for c in text.split(",") if c.strip())
    except ValueError:
        counts = ()
    if not counts or min(counts) < 1:
        raise SceneError(f"--nbody-count: got {text!r}; expected particle counts >= 1, "
                         "comma-separated (e.g. 16384,262144).", value=text,
                         expected="counts >= 1")
    return counts


# -- the machine -----------------------------------------------------------------------------


def host_label() -> str:
    """A short name of this machine's CPU, for the NumPy and C rows."""
    cpu = platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    for junk in ("(R)", "(TM)", " CPU", " Processor", " processor"):
        cpu = cpu.replace(junk, "")
    return f"{' '.join(cpu.split())}, {os.cpu_count()} cores"


def machine_info() -> dict[str, str]:
    import numpy as np
    import pyopencl as cl

    from particles.tools.machine import cpu_model

    cpu = cpu_model()
    platforms = sorted({f"{p.name.strip()} {p.version.strip()}" for p in cl.get_platforms()})
    return {
        "cpu": f"{cpu}, {os.cpu_count()} logical cores",
        "os": f"{platform.system()} {platform.release()} ({platform.platform()})",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pyopencl": cl.VERSION_TEXT,
        "opencl platforms": "; ".join(platforms),
        "devices": "; ".join(f"{d.index} {d.name} [{d.platform}] {d.kind}, "
                             f"{d.compute_units} compute units" for d in describe_devices()),
    }


def bench_devices(spec: str | None):

    if spec:
        return [select_device(s) for s in spec.split(",") if s.strip()]
    found = [d for _, _, p, d in all_devices()
             if "oclgrind" not in (p.name + " " + d.name).lower()]
    if not found:
        raise DeviceError("no OpenCL device to benchmark (the Oclgrind simulator is used only "
                          "when named with --devices)")
    return found


def find_systems(folder: str | None) -> Path:

    candidates = [Path(folder)] if folder else [systems_dir()]
    for c in candidates:
        if all((c / f).is_file() for f in SCENE_FILES.values()):
            return c
    raise SceneError(
        f"cannot find the paper's scenes ({', '.join(SCENE_FILES.values())}) in "
        f"{', '.join(str(c) for c in candidates)}; expected --systems DIR naming a folder "
        "that holds them.", expected="--systems DIR")


def is_gpu(device) -> bool:
    import pyopencl as cl

    return bool(device.type & cl.device_type.GPU)


def fp32_peak(device) -> float | None:
    """FP32 flop/s of an NVIDIA GPU from its SM count and clock (None when unknown)."""
    try:
        major = device.compute_capability_major_nv
        minor = device.compute_capability_minor_nv
    except Exception:  # not an NVIDIA device, or the extension is missing
        return None
    lanes = {(7, 0): 64, (7, 5): 64, (8, 0): 64}.get((major, minor), 128)
    return device.max_compute_units * lanes * 2 * device.max_clock_frequency * 1e6


# -- measuring -------------------------------------------------------------------------------


def measure(args: argparse.Namespace, machine: dict[str, str]) -> list[Row]:
    import particles

    size = sizes(args)
    systems = find_systems(args.systems)
    scenes = {name: particles.load(systems / f) for name, f in SCENE_FILES.items()}
    rows: list[Row] = []
    counts_run: set[int] = set()
    for device in bench_devices(args.devices):
        runtime = Runtime(device)
        name = runtime.device_name
        print(f"[bench] {name}", file=sys.stderr)
        counts = size.nbody or ((16384, 262144) if is_gpu(device) else (16384,))
        for n in counts:
            first = n not in counts_run
            rows += bench_nbody(runtime, scenes["n-body"], n, size, args.no_png,
                                with_c=not args.no_c and first,
                                with_numpy=not args.no_numpy and first, quick=args.quick)
            counts_run.add(n)
        rows += bench_simple_gravity(runtime, scenes["simple-gravity"], size, args.no_png)
        rows.append(bench_first_run(device, systems / SCENE_FILES["simple-gravity"],
                                    20 if args.quick else FIRST_RUN_FRAMES))
        rows += bench_two_forces(runtime, scenes["two-forces"], size, args.no_png,
                                 with_numpy=not args.no_numpy and not any(
                                     r.scene == "two-forces" and r.kind == "numpy"
                                     for r in rows))
        machine[f"device {name}"] = device_details(device)
    if not args.no_numpy:
        print("[bench] NumPy", file=sys.stderr)
        rows += numpy_simple_gravity(scenes["simple-gravity"], rows, size)
    for r in rows:
        if r.kind == "c" and r.fps is None:
            print(f"[bench] {r.note}", file=sys.stderr)
            break
    for scene, (gpu, cpu) in PAPER_FPS.items():
        n = {"n-body": 16384, "two-forces": 1048576}.get(scene, 0)
        rows.append(Row(scene, "paper", PAPER_DEVICES[0], n, gpu))
        rows.append(Row(scene, "paper", PAPER_DEVICES[1], n, cpu))
    return rows


def device_details(device) -> str:
    text = (f"{device.name.strip()}, driver {device.driver_version}, "
            f"{device.max_compute_units} compute units at {device.max_clock_frequency} MHz, "
            f"{device.global_mem_size / 2**30:.1f} GiB")
    peak = fp32_peak(device)
    if peak:
        text += f", FP32 peak {peak / 1e12:.1f} TFLOP/s (SMs x 128 lanes x 2 x clock)"
    return text


def _median(values) -> float:
    return float(statistics.median(values))


def _sized(system, count: int):
    return replace(system, initial_particles=replace(system.initial_particles, count=count))


def calibrate(sim, frames: int, out: Path | None, budget_s: float) -> int:
    """Frames for one timed run: at most ``frames``, about ``budget_s`` seconds, >= 1.

    Runs two single frames: the first compiles what is built lazily (the state check,
    the renderer), the second says how long a frame takes, so that a slow device (PNG
    output through a CPU renderer, say) runs fewer frames."""
    sim.run(1, out=out, overwrite=True)
    per_frame = sim.run(1, out=out, overwrite=True).seconds
    return max(1, min(frames, int(budget_s / max(per_frame, 1e-9))))


def timed_fps(sim, frames: int, out: Path | None) -> float:
    """Frames/s of one ``Simulation.run`` of ``frames`` frames, as a user runs it."""
    return frames / sim.run(frames, out=out, overwrite=True).seconds


def run_fps(sim, frames: int, repeats: int, out: Path | None, budget_s: float,
            between=None) -> float:
    """Median frames/s of ``repeats`` timed runs; ``between()`` runs after each one (the
    reference measured alternately with the device, so that both see the same load)."""
    frames = calibrate(sim, frames, out, budget_s)
    fps = []
    for _ in range(repeats):
        fps.append(timed_fps(sim, frames, out))
        if between is not None:
            between()
    return _median(fps)


def png_fps(sim, frames: int, size: Sizes, no_png: bool) -> float | None:
    """Frames/s of one timed run writing PNG frames into a throw-away folder (None: skipped)."""
    if no_png:
        return None
    with tempfile.TemporaryDirectory(prefix="bench-") as tmp:
        return run_fps(sim, frames, 1, Path(tmp), size.budget_s)


def bench_nbody(runtime, system, n: int, size: Sizes, no_png: bool, with_c: bool,
                with_numpy: bool, quick: bool) -> list[Row]:

    sim = Simulation(_sized(system, n), runtime=runtime)
    c_runs: list[Row] = []
    numpy_ref = NumpyNbody(system, n, quick) if with_numpy else None

    def between():  # the references, alternating with the device's runs
        if with_c:
            c_runs.append(c_nbody(n, quick))
        if numpy_ref is not None:
            numpy_ref.time_frame()

    fps = run_fps(sim, size.frames["n-body"], size.repeats, None, size.budget_s, between)
    fps_png = png_fps(sim, size.png_frames["n-body"], size, no_png)
    ips = fps * n * n * system.integration.substeps
    note = ""
    peak = fp32_peak(runtime.device)
    if peak:
        flops = ips * FLOPS_PER_INTERACTION
        note = f"{flops / 1e12:.1f} TFLOP/s = {100 * flops / peak:.0f}% of FP32 peak"
    rows = [Row("n-body", "opencl", runtime.device_name, n, fps, fps_png, ips, note)]
    if c_runs:
        done = [r for r in c_runs if r.fps is not None]
        if done:
            c = done[0]
            c.fps = _median([r.fps for r in done])
            c.rate = c.fps * n * n
            c.note += f"; median of {len(done)} runs alternating with the OpenCL runs"
            rows.append(c)
        else:
            rows.append(c_runs[0])
    if numpy_ref is not None:
        rows.append(numpy_ref.row())
    return rows


def bench_simple_gravity(runtime, system, size: Sizes, no_png: bool) -> list[Row]:

    frames = size.frames["simple-gravity"]
    # The paper's scale: a fresh scene, emitting from frame 0 (median of fresh runs).
    fps, n_end = [], 0
    for _ in range(size.repeats):
        sim = Simulation(system, runtime=runtime)
        sim.run(1, out=None)
        up0 = sim.bytes_up
        summary = sim.run(frames, out=None)
        fps.append(frames / summary.seconds)
        n_end = sim.live_count
    up_start = (sim.bytes_up - up0) / frames
    # Two fresh runs with output, the second timed: PoCL compiles a kernel again for new
    # launch sizes, and a scene growing from empty meets new sizes for frames on end, so
    # the first run of new kernels times the compiler (13 fps here, 148 fps warm).
    fps_png = None
    for _ in range(1 if no_png else 2):
        fps_png = png_fps(Simulation(system, runtime=runtime),
                          size.png_frames["simple-gravity"], size, no_png)
    start = Row("simple-gravity", "opencl", runtime.device_name, n_end, _median(fps), fps_png,
                note=f"frames 1-{frames + 1} from an empty scene")
    # After growth: simulate growth_frames frames (output off), then time a window.
    sim = Simulation(system, runtime=runtime)
    t0 = time.perf_counter()
    sim.run(size.growth_frames, out=None)
    growth_s = time.perf_counter() - t0
    up0, f0 = sim.bytes_up, sim.frame
    fps_grown = run_fps(sim, size.frames[GROWN], size.repeats, None, size.budget_s)
    up_per_frame = (sim.bytes_up - up0) / (sim.frame - f0)
    fps_grown_png = png_fps(sim, size.png_frames[GROWN], size, no_png)
    grown = Row(GROWN, "opencl", runtime.device_name, sim.live_count, fps_grown, fps_grown_png,
                note=f"after {size.growth_frames:,} frames ({growth_s:.1f} s, "
                     f"{size.growth_frames / growth_s:.0f} fps on average); "
                     f"{up_per_frame:,.0f} B uploaded a frame, as at the start "
                     f"({up_start:,.0f} B): the newborns only")
    return [start, grown]


def device_spec(device) -> str:
    """A ``--device`` for a child process that finds ``device`` again: its name where
    no other device's matches it, else its ``platform:device`` index. The name first:
    the indices follow the loader's list of platforms, which changes when an ICD file
    comes or goes between two processes (an Oclgrind platform installed for a test
    run takes index 0, and the child's 0:0 is then the simulator)."""

    entries = all_devices()
    name = device.name.strip()
    matching = [d for _, _, p, d in entries if name.lower() in f"{p.name} {d.name}".lower()]
    if matching == [device]:
        return name
    for pi, di, _, d in entries:
        if d == device:
            return f"{pi}:{di}"
    return name


def bench_first_run(device, scene: Path, frames: int) -> Row:
    """The README's quick start as a user first meets it: ``particles-sim run`` of
    ``frames`` frames with PNG output in a fresh process, with every kernel cache empty
    (the project's, which holds PoCL's and pyopencl's, and NVIDIA's, each pointed at a
    new folder), then again with the caches it left (warm). A run must build a bounded
    number of kernel variants whatever its particle count (particles.runtime.launch):
    the PoCL cache's count of work-group functions is reported (the kernel checks'
    builds in a child process among them: ``bench --first-run`` times them apart)."""
    from particles.tools.layouts_bench import first_run_env, machine_code_files, run_seconds

    name = f"{device.name.strip()} ({device.platform.name.strip()})"
    with tempfile.TemporaryDirectory(prefix="particles-first-run-") as tmp:
        root = Path(tmp)
        # PARTICLES_CACHE_DIR: the engine points PoCL at its own folder, whatever
        # POCL_CACHE_DIR says (particles.runtime.cachedir).
        env = first_run_env(root)
        times = []
        for run in ("cold", "warm"):
            seconds, why = run_seconds(device, scene, frames, root / run, env)
            if seconds is None:
                return Row(FIRST_RUN, "firstrun", name, 0, note=f"skipped: {why}")
            times.append(seconds)
        variants = machine_code_files(root)
    cold, warm = times
    built = (f"{variants} kernel variants built (PoCL's cache)"
             if DeviceTraits.of(device).is_pocl else "variants not counted off PoCL")
    note = (f"{frames} frames with PNG, whole process: cold caches {cold:.2f} s, warm "
            f"{warm:.2f} s ({cold / warm:.1f}x); {built}")
    return Row(FIRST_RUN, "firstrun", name, 0, fps=frames / cold, rate=frames / warm,
               note=note)


def bench_two_forces(runtime, system, size: Sizes, no_png: bool,
                     with_numpy: bool) -> list[Row]:

    n = size.two_forces or system.initial_particles.total
    system = _sized(system, n)
    sim = Simulation(system, runtime=runtime)
    real_bytes = system.integration.real_bytes
    step_bytes = STEP_REALS * real_bytes * n
    copies: list[tuple[float, str]] = []
    numpy_ref = NumpyTwoForces(system, n) if with_numpy else None

    def between():  # the references, alternating with the device's runs
        copies.append(copy_bandwidth(runtime, step_bytes, 1))
        if numpy_ref is not None:
            numpy_ref.time_frame()

    fps = run_fps(sim, size.frames["two-forces"], size.repeats, None, size.budget_s, between)
    fps_png = png_fps(sim, size.png_frames["two-forces"], size, no_png)
    name = runtime.device_name
    rows = [Row("two-forces", "opencl", name, n, fps, fps_png, fps * step_bytes,
                f"{step_bytes / n:.0f} B a particle a step")]
    bandwidth = _median([b for b, _ in copies])
    which = sorted({w for _, w in copies})
    rows.append(Row("two-forces", "copy", name, n, bandwidth / step_bytes, None, bandwidth,
                    f"copy.cl {'/'.join(which)} over {step_bytes / 2**20:.0f} MiB moved; "
                    f"median of {len(copies)} alternating with the step's runs"))
    if numpy_ref is not None:
        rows.append(numpy_ref.row())
    # One frame rendered at the render resolution (the scene's own is 512 x 512).
    w, h = size.render_resolution
    big = replace(system, render=replace(system.render, resolution=(w, h)))
    rsim = Simulation(big, runtime=runtime)
    rsim.step(2)
    rsim.render()  # builds the render programs
    runtime.queue.finish()
    times: list[float] = []
    while len(times) < max(3, size.repeats) and (not times or sum(times) < size.budget_s):
        t0 = time.perf_counter()
        rsim.render()
        times.append(time.perf_counter() - t0)
    render_s = _median(times)
    rows.append(Row(RENDER, "render", name, n, 1.0 / render_s, None, None,
                    f"Simulation.render() at {w}x{h} ({rsim.renderer.method}): "
                    f"{render_s * 1e3:.1f} ms = "
                    f"{render_s * fps:.1f} steps"))
    return rows


def copy_bandwidth(runtime, step_bytes: int, repeats: int) -> tuple[float, str]:
    """Bytes/s of the faster of copy.cl's kernels moving ``step_bytes`` (read + written)."""
    import numpy as np
    import pyopencl as cl

    ctx, queue = runtime.context, runtime.queue
    prg = runtime.program("copy.cl")
    half = step_bytes // 2  # bytes read (= bytes written)
    items = half // 16
    wg = runtime.work_group_size
    mf = cl.mem_flags
    best, which = 0.0, ""
    for name in ("copy", "exchange"):
        kernel = cl.Kernel(prg, name)
        if name == "copy":
            a, b = cl.Buffer(ctx, mf.READ_WRITE, half), cl.Buffer(ctx, mf.READ_WRITE, half)
            n = items
        else:
            a, b = cl.Buffer(ctx, mf.READ_WRITE, half // 2), cl.Buffer(ctx, mf.READ_WRITE,
                                                                        half // 2)
            n = items // 2
        for buf in (a, b):
            cl.enqueue_fill_buffer(queue, buf, np.float32(1.0), 0, buf.size)
        global_size = (-(-n // wg) * wg,)
        kernel(queue, global_size, (wg,), a, b, np.uint32(n))
        queue.finish()
        reps = max(5, 3 * repeats)
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            kernel(queue, global_size, (wg,), a, b, np.uint32(n))
            queue.finish()
            times.append(time.perf_counter() - t0)
        rate = 2 * 16 * (items if name == "copy" else 2 * n) / _median(times)
        if rate > best:
            best, which = rate, name
        a.release()
        b.release()
    return best, which


# -- NumPy, the way a user would write the steps by hand (float32) ---------------------------


def numpy_nbody_accel(pos, mass, scale: float, lo: int, hi: int):
    """Accelerations of rows [lo, hi) from all j: the paper's law, 0 at d = 0."""
    import numpy as np

    n = len(pos)
    chunk = max(1, (1 << 22) // max(n, 1))  # about 4M pairs (50 MB of temporaries) at once
    out = np.empty((hi - lo, 3), pos.dtype)
    for a in range(lo, hi, chunk):
        b = min(hi, a + chunk)
        r = pos[None, :, :] - pos[a:b, None, :]
        d = np.sqrt(np.einsum("ijk,ijk->ij", r, r))
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(d > 0, mass[None, :] / (d * (d + 1) ** 2), 0).astype(pos.dtype)
        out[a - lo:b - lo] = np.einsum("ijk,ij->ik", r, w)
    return out * pos.dtype.type(scale)


class NumpyNbody:
    """n-body by hand in NumPy; ``time_frame()`` times one frame (or a block of rows)."""

    def __init__(self, system, n: int, quick: bool) -> None:
        import numpy as np


        rng = np.random.default_rng(0)
        self.n = n
        self.pos = rng.random((n, 3)).astype(np.float32)
        self.prev = self.pos.copy()
        lo_m, hi_m = system.initial_particles.mass_range
        self.mass = rng.uniform(lo_m, hi_m, n).astype(np.float32)
        strength = sum(f.strength for f in system.forces_of("nbody"))
        self.scale = strength * GRAVITATIONAL_CONSTANT
        self.dt = np.float32(system.integration.timestep)
        budget = 2e8 if quick else 3e8  # pairs per timing: a full frame up to ~16k particles
        self.rows = n if n * n <= budget else max(64, int(budget // n))
        self.times: list[float] = []

    def time_frame(self) -> None:
        t0 = time.perf_counter()
        a = numpy_nbody_accel(self.pos, self.mass, self.scale, 0, self.rows)
        if self.rows == self.n:
            self.pos, self.prev = ref.verlet_step(self.pos, self.prev, a, self.dt)
        self.times.append((time.perf_counter() - t0) * self.n / self.rows)

    def row(self) -> Row:
        import numpy as np

        while len(self.times) < 3 and sum(self.times) < 1.0:
            self.time_frame()
        frame_s = _median(self.times)
        n = self.n
        note = ("full frames" if self.rows == n else
                f"{self.rows:,} of {n:,} rows timed, scaled up")
        note += f"; median of {len(self.times)}"
        return Row("n-body", "numpy", f"NumPy {np.__version__} ({host_label()})", n,
                   1 / frame_s, None, n * n / frame_s, note)


class NumpyTwoForces:
    """two-forces by hand in NumPy; ``time_frame()`` times one step."""

    def __init__(self, system, n: int) -> None:
        import numpy as np

        rng = np.random.default_rng(0)
        self.n = n
        self.pos = rng.random((n, 3)).astype(np.float32)
        self.prev = self.pos.copy()
        self.dt = np.float32(system.integration.timestep)
        self.forces = system.forces_of("normal")
        self.times: list[float] = []
        self._frame()

    def _frame(self) -> None:
        import numpy as np


        a = sum(ref.normal_accel(self.pos, f) for f in self.forces)
        self.pos, self.prev = ref.verlet_step(self.pos, self.prev, a.astype(np.float32),
                                              self.dt)

    def time_frame(self) -> None:
        t0 = time.perf_counter()
        self._frame()
        self.times.append(time.perf_counter() - t0)

    def row(self) -> Row:
        import numpy as np

        while len(self.times) < 3:
            self.time_frame()
        s = _median(self.times)
        return Row("two-forces", "numpy", f"NumPy {np.__version__} ({host_label()})", self.n,
                   1 / s, None, STEP_REALS * 4 * self.n / s, f"median of {len(self.times)}")


class NumpyEmitters:
    """simple-gravity by hand: emitted particles appended to preallocated arrays."""

    def __init__(self, system, pos=None, prev=None):
        import numpy as np

        self.np = np
        self.wells = system.forces_of("gravity")
        self.emitters = system.emitters
        self.dt = np.float32(system.integration.timestep)
        self.acc = [0.0] * len(self.emitters)
        n = 0 if pos is None else len(pos)
        cap = max(1024, 2 * n)
        self.pos = np.zeros((cap, 3), np.float32)
        self.prev = np.zeros((cap, 3), np.float32)
        if n:
            self.pos[:n], self.prev[:n] = pos, prev
        self.n = n

    def frame(self) -> None:
        np = self.np

        born = []
        for k, e in enumerate(self.emitters):
            self.acc[k] += e.birth_rate
            m = int(self.acc[k])
            self.acc[k] -= m
            born.append(np.repeat(np.asarray(e.position, np.float32)[None], m, axis=0))
        born = np.concatenate(born)
        if self.n + len(born) > len(self.pos):
            cap = 2 * (self.n + len(born))
            for name in ("pos", "prev"):
                grown = np.zeros((cap, 3), np.float32)
                grown[:self.n] = getattr(self, name)[:self.n]
                setattr(self, name, grown)
        self.pos[self.n:self.n + len(born)] = born
        self.prev[self.n:self.n + len(born)] = born
        self.n += len(born)
        p, q = self.pos[:self.n], self.prev[:self.n]
        a = sum(ref.gravity_accel(p, w) for w in self.wells).astype(np.float32)
        nxt, cur = ref.verlet_step(p, q, a, self.dt)
        self.prev[:self.n] = cur
        self.pos[:self.n] = nxt


def numpy_simple_gravity(system, rows: list[Row], size: Sizes) -> list[Row]:
    import numpy as np

    label = f"NumPy {np.__version__} ({host_label()})"
    out = []
    frames = size.frames["simple-gravity"]
    sim = NumpyEmitters(system)
    sim.frame()
    t0 = time.perf_counter()
    for _ in range(frames):
        sim.frame()
    s = (time.perf_counter() - t0) / frames
    out.append(Row("simple-gravity", "numpy", label, sim.n, 1 / s, None, None,
                   "frames from an empty scene"))
    # After growth: start from as many particles as the device run had, then time.
    grown = [r for r in rows if r.scene == GROWN and r.kind == "opencl"]
    n = grown[0].particles if grown else 40 * size.growth_frames
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1.5, 1.5, (n, 3)).astype(np.float32)
    sim = NumpyEmitters(system, pos, pos.copy())
    sim.frame()
    window = max(3, min(size.frames[GROWN], 50))
    t0 = time.perf_counter()
    for _ in range(window):
        sim.frame()
    s = (time.perf_counter() - t0) / window
    out.append(Row(GROWN, "numpy", label, n, 1 / s, None, None,
                   f"{window} frames from {n:,} particles"))
    return out


# -- C/OpenMP reference ----------------------------------------------------------------------


def c_compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


_C_BINARY: dict[str, Path] = {}


def build_c() -> tuple[Path | None, str]:
    """The compiled n-body reference, or None and why not."""
    from importlib import resources

    if "exe" in _C_BINARY:
        return _C_BINARY["exe"], _C_BINARY.get("cc", "")
    cc = c_compiler()
    if cc is None:
        return None, "C reference skipped: no C compiler found (set CC)"
    source = resources.files("particles.tools") / "benchmark_c" / "nbody_omp.c"
    folder = Path(tempfile.mkdtemp(prefix="particles-bench-c-"))
    exe = folder / "nbody_omp"
    cmd = [cc, *C_FLAGS, "-o", str(exe), str(source), "-lm"]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return None, f"C reference skipped: {' '.join(cmd)} failed: {exc}"
    if done.returncode != 0:
        return None, (f"C reference skipped: {' '.join(cmd)} failed: "
                      f"{done.stderr.strip().splitlines()[-1:] or done.returncode}")
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    _C_BINARY["exe"] = exe
    _C_BINARY["cc"] = (version.splitlines() or [Path(cc).name])[0]
    return exe, _C_BINARY["cc"]


def c_nbody(n: int, quick: bool) -> Row:
    exe, compiler = build_c()
    if exe is None:
        return Row("n-body", "c", f"C/OpenMP ({host_label()})", n, None, note=compiler)
    frames = max(1, min(10, int((5e8 if quick else 3e9) / (n * n))))
    done = subprocess.run([str(exe), str(n), str(frames)], capture_output=True, text=True,
                          timeout=3600)
    fields_ = dict(part.split("=", 1) for part in done.stdout.split() if "=" in part)
    seconds = float(fields_["seconds"])
    threads = fields_.get("threads", "?")
    return Row("n-body", "c", f"C/OpenMP ({host_label()})", n, 1 / seconds, None,
               n * n / seconds,
               f"{compiler} {' '.join(C_FLAGS)}, {threads} threads; median of {frames} force "
               f"evaluations")


# -- the pair-force layout sweep -------------------------------------------------------------


def sweep_layouts(device) -> list[dict]:
    if is_gpu(device):
        layouts = [{"PAIR_VARIANT": 0}]
        for native in (False, True):
            for tile in (128, 256, 512):
                for unroll in (4, 8, 16):
                    # Particles i per work item: the IEEE forms, which the native ones
                    # beat by 1.5x, only at one.
                    for items in (1, 2, 4) if native else (1,):
                        d = {"PAIR_VARIANT": 2, "PAIR_TILE": tile, "PAIR_UNROLL": unroll}
                        if items != 1:
                            d["PAIR_I_PER_ITEM"] = items
                        if native:
                            d["PAIR_NATIVE"] = True
                        layouts.append(d)
        if DeviceTraits.of(device).is_nvidia:
            # The special functions as flush-to-zero PTX (pairwise.cl, PAIR_PTX_FTZ).
            for tile in (128, 256, 512):
                for unroll in (8, 16):
                    for items in (1, 2):
                        d = {"PAIR_VARIANT": 2, "PAIR_TILE": tile, "PAIR_UNROLL": unroll}
                        if items != 1:
                            d["PAIR_I_PER_ITEM"] = items
                        layouts.append(d | {"PAIR_NATIVE": True, "PAIR_PTX_FTZ": True})
        return layouts
    layouts = [{"PAIR_VARIANT": 0}, {"PAIR_VARIANT": 2, "PAIR_TILE": 128}]
    for vw in (8, 16):
        for per in (1, 2, 4):
            layouts.append({"PAIR_VARIANT": 1, "PAIR_VW": vw, "PAIR_I": per})
    layouts.append({"PAIR_VARIANT": 1, "PAIR_VW": 16, "PAIR_I": 1,
                    "PARTICLES_SQRT_BUILTIN": False})
    return layouts


def sweep(args: argparse.Namespace) -> int:
    import numpy as np
    import pyopencl as cl


    counts = parse_counts(args.nbody_count) if args.nbody_count else None
    for device in bench_devices(args.devices):
        runtime = Runtime(device)
        ctx, queue = runtime.context, runtime.queue
        ns = counts or ((262144,) if is_gpu(device) else (16384,))
        peak = fp32_peak(device)
        tuned = pair_layout(device, double=False).defines()
        print(f"pair_forces layouts on {runtime.device_name} (tuned: {tuned})")
        for n in ns:
            rng = np.random.default_rng(0)
            pos = np.zeros((n, 4), np.float32)
            pos[:, :3] = rng.random((n, 3))
            mass = rng.uniform(0, 5e7, n).astype(np.float32)
            mf = cl.mem_flags
            bp = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pos)
            bm = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=mass)
            bd = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,
                           hostbuf=np.full(n, -1, np.int32))
            ba = cl.Buffer(ctx, mf.READ_WRITE, pos.nbytes)
            wg = runtime.work_group_size
            gsize = (-(-n // wg) * wg,)
            scene = System(forces=(Force("nbody"),))
            base = {"VELOCITY_FROM_PREV": True} | param_layout(scene).pair_defines(scene)
            bparams = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR,
                                hostbuf=pack(scene).astype(np.float32))
            step = step_params(np.float32, dt=0.005, dt_prev=0.005, time=0.0, step_index=0,
                               frame=0, seed=0)
            kargs = (bp, bp, bm, bd, ba, bparams, np.uint32(n), step)
            reference = None
            layouts = sweep_layouts(device)
            kernels = []
            for layout in layouts:
                try:
                    prg = runtime.program("pairwise.cl", base | layout)
                    kernels.append(cl.Kernel(prg, "pair_forces"))
                except Exception as exc:  # report and go on with the others
                    print(f"  {layout}: build failed: {str(exc).splitlines()[0]}")
                    kernels.append(None)
            times: dict[int, list[float]] = {i: [] for i in range(len(layouts))}
            reps = args.repeats or 3
            for k in kernels:
                if k is not None:
                    k(queue, gsize, (wg,), *kargs)
                    queue.finish()
            for _ in range(reps):
                for i, k in enumerate(kernels):
                    if k is None:
                        continue
                    t0 = time.perf_counter()
                    k(queue, gsize, (wg,), *kargs)
                    queue.finish()
                    times[i].append(time.perf_counter() - t0)
            for i, (layout, k) in enumerate(zip(layouts, kernels, strict=True)):
                if k is None:
                    continue
                cl.enqueue_fill_buffer(queue, ba, np.float32(np.nan), 0, pos.nbytes)
                k(queue, gsize, (wg,), *kargs)
                out = np.empty_like(pos)
                cl.enqueue_copy(queue, out, ba)
                if reference is None:
                    reference = out
                err = float(np.abs(out - reference).max() / np.abs(reference).max())
                if not np.isfinite(out).all():
                    err = float("nan")
                t = _median(times[i])
                ips = n * n / t
                extra = ""
                if peak:
                    extra = f" {ips * FLOPS_PER_INTERACTION / peak * 100:5.1f}% of FP32 peak"
                print(f"  n={n:>7} {t * 1e3:9.2f} ms {ips / 1e9:9.2f} G pairs/s{extra} "
                      f"diff {err:.1e}  {layout}")
    return 0


# -- output ----------------------------------------------------------------------------------


def _si(value: float | None, unit: str) -> str:
    if value is None or not math.isfinite(value):
        return ""
    for factor, prefix in ((1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(value) >= factor:
            return f"{value / factor:.3g} {prefix}{unit}"
    return f"{value:.3g} {unit}"


def _fps(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return ""
    return f"{value:.3g}" if value < 1000 else f"{value:,.0f}"


def _ratio(a: float | None, b: float | None) -> str:
    if a is None or b is None or not b:
        return ""
    r = a / b
    return f"{r:.2f}x" if r < 100 else f"{r:,.0f}x"


TABLE_COLUMNS = ("scene", "device", "particles", "fps", "fps with PNG", "rate", "NumPy fps",
                 "vs NumPy", "ceiling", "vs ceiling", "paper fps (GPU / CPU)", "notes")


def table_rows(rows: list[Row]) -> list[list[str]]:
    """The table: one line per (scene, OpenCL device), references beside it."""

    def find(scene, kind, n=None, device=None):
        for r in rows:
            if r.scene == scene and r.kind == kind and (n is None or r.particles == n) and \
                    (device is None or r.device == device):
                return r
        return None

    lines = []
    order = ["n-body", "simple-gravity", GROWN, FIRST_RUN, "two-forces", RENDER]
    for scene in order:
        for r in [r for r in rows if r.scene == scene and r.kind in ("opencl", "render",
                                                                     "firstrun")]:
            if r.kind == "firstrun":
                lines.append([scene, r.device, "", _fps(r.fps), "", "", "", "",
                              f"warm run {_fps(r.rate)} fps" if r.rate else "",
                              _ratio(r.fps, r.rate), "", r.note])
                continue
            paper = PAPER_FPS.get(scene)
            paper_text = f"{paper[0]:g} / {paper[1]:g}" if paper else ""
            by_count = scene in ("n-body", "two-forces")
            numpy_row = find(scene, "numpy", r.particles if by_count else None)
            rate = ceiling = vs_ceiling = ""
            if scene == "n-body":
                rate = _si(r.rate, "pairs/s")
                c = find("n-body", "c", r.particles)
                if c is not None and c.rate:
                    ceiling = f"C/OpenMP {_si(c.rate, 'pairs/s')}"
                    vs_ceiling = _ratio(r.rate, c.rate)
                elif c is not None:
                    ceiling = "C skipped"
            elif scene == "two-forces":
                rate = _si(r.rate, "B/s")
                copy = find("two-forces", "copy", r.particles, r.device)
                if copy is not None:
                    ceiling = f"copy {_si(copy.rate, 'B/s')}"
                    vs_ceiling = _ratio(r.rate, copy.rate)
            numpy_fps = numpy_row.fps if numpy_row is not None else None
            vs_numpy = _ratio(r.fps, numpy_fps) if scene != RENDER else ""
            lines.append([
                scene, r.device, f"{r.particles:,}", _fps(r.fps), _fps(r.fps_png), rate,
                _fps(numpy_fps) if scene != RENDER else "", vs_numpy, ceiling, vs_ceiling,
                paper_text, r.note,
            ])
    return lines


def format_table(rows: list[Row]) -> str:
    lines = table_rows(rows)
    head = list(TABLE_COLUMNS)
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(cell.replace("|", "/") for cell in line) + " |"
            for line in lines]
    refs = [r for r in rows if r.kind in ("numpy", "c") and r.fps is None]
    for r in refs:
        out.append(f"\n{r.note}")
    return "\n".join(out)


def write_csv(path: Path, rows: list[Row], machine: dict[str, str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    names = [f.name for f in fields(Row)]
    with path.open("w", newline="", encoding="utf-8") as fh:
        for key, value in machine.items():
            fh.write(f"# {key}: {value}\n")
        writer = csv.DictWriter(fh, fieldnames=names)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if v is None else v) for k, v in asdict(r).items()})


def read_csv(path: Path) -> tuple[list[Row], dict[str, str]]:
    machine: dict[str, str] = {}
    lines = path.read_text(encoding="utf-8").splitlines()
    body = []
    for line in lines:
        if line.startswith("# ") and ": " in line:
            key, value = line[2:].split(": ", 1)
            machine[key] = value
        else:
            body.append(line)
    rows = []
    def num(rec, key):
        return float(rec[key]) if rec.get(key) not in (None, "") else None

    for rec in csv.DictReader(body):
        rows.append(Row(rec["scene"], rec["kind"], rec["device"], int(float(rec["particles"])),
                        num(rec, "fps"), num(rec, "fps_png"), num(rec, "rate"),
                        rec.get("note", "")))
    return rows, machine


def write_markdown(path: Path, rows: list[Row], machine: dict[str, str], section: str,
                   chart: Path | None) -> None:
    parts = [f"Measured {time.strftime('%Y-%m-%d %H:%M %Z')} with `particles-sim bench`.", ""]
    parts += [f"- {key}: {value}" for key, value in machine.items()]
    parts += ["", format_table(rows), ""]
    if chart is not None:
        try:
            rel = os.path.relpath(chart, path.parent)
        except ValueError:
            rel = str(chart)
        parts += [f"![figure 7 reproduced]({rel})", ""]
    refs = [r for r in rows if r.kind in ("numpy", "c", "copy")]
    if refs:
        parts += ["References measured in the same run:", ""]
        for r in refs:
            unit = "pairs/s" if r.scene == "n-body" else "B/s"
            line = f"- {r.scene}, {r.device}, {r.particles:,} particles: {_fps(r.fps)} fps"
            if r.rate:
                line += f", {_si(r.rate, unit)}"
            if r.note:
                line += f" ({r.note})"
            parts.append(line)
        parts.append("")
    replace_section(path, section, "\n".join(parts))


def write_section(path: Path, section: str, machine: dict[str, str], intro: str,
                  table: str) -> None:
    """A report of one table (``bench --layouts``, ``--first-run``): ``intro``, the
    machine's lines, the table, between ``section``'s markers in ``path``."""
    parts = [intro, "", *(f"- {key}: {value}" for key, value in machine.items()), "",
             table, ""]
    replace_section(path, section, "\n".join(parts))


def replace_section(path: Path, section: str, text: str) -> None:
    """``text`` between the ``<!-- bench:SECTION begin/end -->`` markers of ``path``
    (the rest of the file kept), or as a new file when it has none."""
    begin, end = f"<!-- bench:{section} begin -->", f"<!-- bench:{section} end -->"
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        old = path.read_text(encoding="utf-8")
        if begin in old and end in old:
            head, rest = old.split(begin, 1)
            _, tail = rest.split(end, 1)
            path.write_text(f"{head}{begin}\n{text}\n{end}{tail}", encoding="utf-8")
            return
    path.write_text(f"# Benchmarks\n\n{begin}\n{text}\n{end}\n", encoding="utf-8")


def write_chart(path: Path, rows: list[Row]) -> str | None:
    """Figure 7's bar chart: log-scale frames/s per scene, one bar per device/reference."""

    require("matplotlib", "plot", "bench --chart")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    scenes = ["n-body", "simple-gravity", "two-forces"]
    labels: list[str] = []
    for r in rows:
        if r.scene in scenes and r.fps and r.kind in ("opencl", "numpy", "c", "paper"):
            key = _bar_label(r)
            if key not in labels:
                labels.append(key)
    values = {(s, lab): None for s in scenes for lab in labels}
    for r in rows:
        if r.scene in scenes and r.fps and r.kind in ("opencl", "numpy", "c", "paper"):
            if r.scene == "n-body" and r.kind != "paper" and r.particles != 16384 and \
                    any(x.scene == "n-body" and x.particles == 16384 and _bar_label(x) ==
                        _bar_label(r) for x in rows):
                continue  # the figure is at the paper's 16,384 particles
            values[(r.scene, _bar_label(r))] = values[(r.scene, _bar_label(r))] or r.fps
    fig, ax = plt.subplots(figsize=(10, 5.5), dpi=110)
    width = 0.8 / max(1, len(labels))
    colours = plt.get_cmap("tab10")
    for k, lab in enumerate(labels):
        xs, ys = [], []
        for i, s in enumerate(scenes):
            v = values[(s, lab)]
            if v:
                xs.append(i - 0.4 + width * (k + 0.5))
                ys.append(v)
        hatch = "//" if "(paper)" in lab else None
        bars = ax.bar(xs, ys, width, label=lab, color=colours(k % 10), hatch=hatch,
                      edgecolor="black", linewidth=0.5)
        for bar, y in zip(bars, ys, strict=True):
            ax.text(bar.get_x() + bar.get_width() / 2, y * 1.08, _fps(y), ha="center",
                    va="bottom", fontsize=7, rotation=90)
    ax.set_yscale("log")
    ax.set_xticks(range(len(scenes)))
    ax.set_xticklabels(["n-body (16,384)", "simple gravity", "two forces (1,048,576)"])
    ax.set_ylabel("frames per second (log scale)")
    ax.set_title("Figure 7 reproduced: frames per second, output off")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3)
    ymax = max((v for v in values.values() if v), default=10)
    ax.set_ylim(top=ymax * 8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return None


def _bar_label(r: Row) -> str:
    return r.device
