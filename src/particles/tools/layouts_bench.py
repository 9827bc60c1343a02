"""``particles-sim bench --layouts`` and ``--first-run``: what the vector limits and the
kernel checks cost.

**--layouts.** A device's vector probe (particles.runtime.health) limits its kernels'
vectors to what its compiler computes right: no limit, 256, 128 or 64 bits (scalars).
For each OpenCL CPU device (default: every device but Oclgrind; ``--devices``) and each
of those limits, a fresh :class:`~particles.runtime.Runtime` is made with
``PARTICLES_VECTOR_BITS`` set around its creation (restored after), and the engine's
vector-sensitive work is timed on the paper's scenes:

- **n-body**: the step of ``systems/n-body.psys`` (all pairs, 16,384 particles;
  ``pair_forces`` follows ``PAIR_VW``, the integrator ``LANES``);
- **two-forces**: the step of ``systems/two-forces.psys`` (1,048,576 particles; the
  integrator's ``LANES``);
- **exact render**: ``Simulation.render()`` of the two-forces particles with the exact
  rasteriser (``PIXEL_VEC``; the projection's ``LANES``) at 1024 x 1024, 4-pixel discs
  (the scene's own 73-pixel discs take the exact rasteriser seconds a frame);
- **simple-gravity**: a whole frame of ``systems/simple-gravity.psys`` as
  ``Simulation.run(frames, out=None)`` runs it from an empty scene.

Every kernel is built and run before anything is timed (compiles are not timed). The
limits are timed in turn, round after round (their order rotating), so that a slow
moment of the machine falls on all of them alike: each figure is the median of the
rounds, each ratio the median of the rounds' ratios to the no-limit layout. The table
names the layout each limit selects: ``LANES`` (particles per work item of the
per-particle kernels), ``PAIR_VW`` (particles i per vector of ``pair_forces``) and
``PIXEL_VEC`` (pixels per work item of the exact rasteriser's gather).

**--first-run.** What the kernel checks (every variant compiled first in a child
process, the vector probe) cost a user: the README's first command (``particles-sim run
systems/simple-gravity.psys --frames 120 -o DIR``) in a new process with every cache in
an empty folder (``PARTICLES_CACHE_DIR``, ``POCL_CACHE_DIR``, ``XDG_CACHE_HOME``,
``CUDA_CACHE_PATH``), then again with the caches it left, with the checks on
(``PARTICLES_KERNEL_CHECK=run``, the default) and off (``off``: no child), in turns.

Import-light, as bench.py: NumPy and pyopencl are imported inside the functions.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

from particles.errors import DeviceError, SceneError
from particles.render.exact import choose_layout
from particles.runtime import Runtime
from particles.scene.model import Render
from particles.simulation import Simulation
from particles.tools.report import cell, write_csv

#: The vector limits compared, the first the reference (None: no limit).
LIMITS = (None, 256, 128, 64)
CASES = ("n-body", "two-forces", "exact render", "simple-gravity")
#: What each case's figure is of, for the table's heading.
CASE_UNITS = {"n-body": "step", "two-forces": "step", "exact render": "frame",
              "simple-gravity": "frame"}
#: The exact render: resolution and disc radius in pixels.
RENDER_RESOLUTION = 1024
RENDER_RADIUS_PX = 4.0


def limit_name(bits: int | None) -> str:
    return "none" if bits is None else "64 (scalars)" if bits == 64 else str(bits)


@dataclass
class LayoutRow:
    """One case on one device under one vector limit."""

    device: str
    limit: str  # asked for: none, 256, 128, 64 (scalars)
    vector_bits: str  # in effect (the device's probe may allow less than asked)
    lanes: int
    pair_vw: str  # a number, or "scalar" (PAIR_VARIANT=0)
    pixel_vec: int
    case: str
    particles: int
    ms: float | None
    ratio: float | None = None
    note: str = ""


@dataclass
class FirstRunRow:
    """The README's first command on one device, the kernel checks on or off."""

    device: str
    check: str  # PARTICLES_KERNEL_CHECK
    frames: int
    cold_s: float | None
    warm_s: float | None
    cold_ratio: float | None = None  # to the checks off, median of the rounds' ratios
    warm_ratio: float | None = None
    functions: int | None = None  # work-group functions PoCL compiled in the cold run
    probe_functions: int | None = None  # of which the vector probe's
    note: str = ""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--layouts", action="store_true",
                        help="time the vector-sensitive work under each vector limit "
                             "(none, 256, 128, 64 bits) on each CPU device instead "
                             "(docs/benchmarks.md)")
    parser.add_argument("--first-run", action="store_true",
                        help="time the README's first command from empty caches and "
                             "warm, with the kernel checks on and off, instead")


# -- the vector limits -----------------------------------------------------------------------


@contextlib.contextmanager
def vector_limit(bits: int | None):
    """``PARTICLES_VECTOR_BITS`` set to ``bits`` (512 for none) while the block runs,
    as it was after."""
    name = "PARTICLES_VECTOR_BITS"
    old = os.environ.get(name)
    os.environ[name] = str(bits or 512)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


def limited_runtime(device, bits: int | None):
    """A fresh Runtime on ``device`` whose kernels' vectors are limited to ``bits``."""

    with vector_limit(bits):
        return Runtime(device)


def layout_of(runtime, sim_render=None) -> tuple[int, str, int]:
    """(LANES, PAIR_VW, PIXEL_VEC) a float32 scene gets on ``runtime``: what its
    programs are built with (the exact rasteriser's as built, when given)."""

    lanes = int(runtime.tuned("integrators/verlet.cl")["LANES"])
    pair = runtime.tuned("pairwise.cl")
    pair_vw = str(pair["PAIR_VW"]) if pair.get("PAIR_VARIANT") == 1 else (
        "scalar" if pair.get("PAIR_VARIANT") == 0 else f"variant {pair.get('PAIR_VARIANT')}")
    pixel_vec = (sim_render.pixel_vector if sim_render is not None
                 else choose_layout(Render(), runtime.traits)[1])
    return lanes, pair_vw, int(pixel_vec)


@dataclass(frozen=True)
class LayoutSizes:
    nbody: int
    two_forces: int
    render: int
    render_resolution: int
    gravity_frames: int
    rounds: int
    budget_s: float  # seconds one timing should take, about


def layout_sizes(args: argparse.Namespace) -> LayoutSizes:
    quick = args.quick
    from particles.tools.bench import parse_counts

    nbody = parse_counts(args.nbody_count)[0] if args.nbody_count else (
        1024 if quick else 16384)
    two = args.two_forces_count or (16384 if quick else 1 << 20)
    return LayoutSizes(nbody=nbody, two_forces=two, render=two,
                       render_resolution=256 if quick else RENDER_RESOLUTION,
                       gravity_frames=args.frames or (20 if quick else 500),
                       rounds=args.repeats or (2 if quick else 5),
                       budget_s=0.03 if quick else 0.8)


class _Case:
    """One case on one runtime: ``warm()`` builds and runs everything once, ``time()``
    returns seconds per step or frame of one timing."""

    particles = 0

    def warm(self) -> None:  # pragma: no cover - every case has its own
        raise NotImplementedError

    def time(self) -> float:  # pragma: no cover
        raise NotImplementedError


class _Steps(_Case):
    def __init__(self, runtime, system, budget_s: float) -> None:
        self.sim = Simulation(system, runtime=runtime)
        self.particles = system.initial_particles.total
        self.budget_s = budget_s
        self.steps = 1

    def warm(self) -> None:
        from particles.tools.effects_bench import _steps_for

        self.steps = _steps_for(self.sim, self.budget_s, 200)

    def time(self) -> float:
        from particles.tools.effects_bench import _time_steps

        return _time_steps(self.sim, self.steps)


class _Render(_Case):
    def __init__(self, runtime, system, resolution: int, budget_s: float) -> None:
        width = system.render.width
        render = replace(system.render, method="exact", resolution=(resolution, resolution),
                         epsilon=RENDER_RADIUS_PX * width / resolution)
        self.sim = Simulation(replace(system, render=render), runtime=runtime)
        self.particles = system.initial_particles.total
        self.budget_s = budget_s
        self.frames = 1

    def _once(self) -> float:
        queue = self.sim.runtime.queue
        queue.finish()
        t0 = time.perf_counter()
        self.sim.render()
        queue.finish()
        return time.perf_counter() - t0

    def warm(self) -> None:
        self.sim.step(2)
        self._once()  # builds the render programs
        self.frames = max(1, min(20, int(self.budget_s / max(self._once(), 1e-9))))

    def time(self) -> float:
        return statistics.median(self._once() for _ in range(self.frames))


class _Frames(_Case):
    """Frames from an empty scene (simple-gravity), a fresh simulation each timing."""

    def __init__(self, runtime, system, frames: int) -> None:
        self.runtime, self.system, self.frames = runtime, system, frames

    def _sim(self):
        sim = Simulation(self.system, runtime=self.runtime)
        sim.run(1, out=None)
        return sim

    def warm(self) -> None:
        sim = self._sim()
        sim.run(self.frames, out=None)
        self.particles = sim.live_count

    def time(self) -> float:
        sim = self._sim()
        seconds = sim.run(self.frames, out=None).seconds / self.frames
        self.particles = sim.live_count
        return seconds


def _make_case(name: str, runtime, scenes: dict, size: LayoutSizes) -> _Case:
    from particles.tools.bench import _sized

    if name == "n-body":
        return _Steps(runtime, _sized(scenes["n-body"], size.nbody), size.budget_s)
    if name == "two-forces":
        return _Steps(runtime, _sized(scenes["two-forces"], size.two_forces), size.budget_s)
    if name == "exact render":
        return _Render(runtime, _sized(scenes["two-forces"], size.render),
                       size.render_resolution, size.budget_s)
    return _Frames(runtime, scenes["simple-gravity"], size.gravity_frames)


def bench_device(device, scenes: dict, size: LayoutSizes) -> list[LayoutRow]:
    """Every case under every limit on ``device``; the limits in turn, round by round."""
    runtimes = {bits: limited_runtime(device, bits) for bits in LIMITS}
    name = runtimes[None].device_name
    rows: list[LayoutRow] = []
    for case in CASES:
        print(f"[bench --layouts] {name}: {case}", file=sys.stderr)
        cases = {bits: _make_case(case, rt, scenes, size) for bits, rt in runtimes.items()}
        for c in cases.values():
            c.warm()
        times: dict[int | None, list[float]] = {bits: [] for bits in LIMITS}
        for r in range(size.rounds):
            order = LIMITS[r % len(LIMITS):] + LIMITS[:r % len(LIMITS)]
            for bits in order:
                times[bits].append(cases[bits].time())
        base = times[None]
        for bits in LIMITS:
            rt = cases[bits]
            got = times[bits]
            ratio = statistics.median(t / b for t, b in zip(got, base, strict=True))
            lanes, pair_vw, pixel_vec = layout_of(
                runtimes[bits], rt.sim.renderer if isinstance(rt, _Render) else None)
            effective = runtimes[bits].traits.vector_bits
            note = f"median of {size.rounds} rounds"
            if isinstance(rt, _Steps):
                note += f" of {rt.steps} steps"
            elif isinstance(rt, _Render):
                note += (f" of {rt.frames} frames, {size.render_resolution}x"
                         f"{size.render_resolution}, {RENDER_RADIUS_PX:g}-pixel discs")
            else:
                note += f" of {size.gravity_frames} frames from an empty scene"
            rows.append(LayoutRow(name, limit_name(bits), limit_name(effective), lanes,
                                  pair_vw, pixel_vec, case, rt.particles,
                                  statistics.median(got) * 1e3, ratio, note))
        del cases
    return rows


def cpu_devices(spec: str | None):
    """The OpenCL CPU devices to measure (``--devices``, else every CPU but Oclgrind)."""
    import pyopencl as cl

    from particles.tools.bench import bench_devices

    found = bench_devices(spec)
    cpus = [d for d in found if d.type & cl.device_type.CPU]
    if spec:
        return found
    if not cpus:
        raise DeviceError("no OpenCL CPU device to benchmark the vector limits on")
    return cpus


def measure_layouts(args: argparse.Namespace, machine: dict[str, str]) -> list[LayoutRow]:
    import particles
    from particles.tools.bench import SCENE_FILES, device_details, find_systems

    size = layout_sizes(args)
    systems = find_systems(args.systems)
    scenes = {name: particles.load(systems / f) for name, f in SCENE_FILES.items()}
    rows: list[LayoutRow] = []
    for device in cpu_devices(args.devices):
        rows += bench_device(device, scenes, size)
        machine[f"device {rows[-1].device}"] = device_details(device)
    return rows


LAYOUT_COLUMNS = ("device", "vector limit", "LANES", "PAIR_VW", "PIXEL_VEC")


def layout_table(rows: list[LayoutRow]) -> str:
    """One Markdown table: a line per (device, limit), a pair of columns per case (ms,
    and the ratio to the same device's no-limit layout in the same run)."""
    counts = {case: next((r.particles for r in rows if r.case == case), 0) for case in CASES}
    head = list(LAYOUT_COLUMNS)
    for case in CASES:
        head += [f"{case} ({counts[case]:,}) ms / {CASE_UNITS[case]}", "x none"]
    out = ["| " + " | ".join(head) + " |",
           "|---|---|---:|---:|---:|" + "---:|" * (2 * len(CASES))]
    for device in dict.fromkeys(r.device for r in rows):
        for limit in dict.fromkeys(r.limit for r in rows if r.device == device):
            got = {r.case: r for r in rows if r.device == device and r.limit == limit}
            first = next(iter(got.values()))
            # The exact rasteriser's pixels as built (its gather kernel may allow fewer).
            pixel_vec = got["exact render"].pixel_vec if "exact render" in got else \
                first.pixel_vec
            shown = limit if first.vector_bits == limit else \
                f"{limit} (in effect: {first.vector_bits})"
            line = [device, shown, str(first.lanes), first.pair_vw, str(pixel_vec)]
            for case in CASES:
                r = got.get(case)
                ms = r.ms if r else None
                line += [cell(ms, ".2f" if ms is None or ms < 100 else ".0f"),
                         cell(r.ratio if r else None, ".2f")]
            out.append("| " + " | ".join(line) + " |")
    return "\n".join(out)


# -- the first run, checks on and off --------------------------------------------------------


def first_run_env(root: Path, **extra: str) -> dict[str, str]:
    """The environment of a process whose every kernel cache is under ``root``."""
    return os.environ | {"PARTICLES_CACHE_DIR": str(root / "particles"),
                         "POCL_CACHE_DIR": str(root / "pocl"),
                         "XDG_CACHE_HOME": str(root / "xdg"),
                         "CUDA_CACHE_PATH": str(root / "cuda")} | extra


def run_seconds(device, scene: Path, frames: int, out: Path, env: dict[str, str]
                ) -> tuple[float | None, str]:
    """Seconds of ``particles-sim run SCENE --frames N -o OUT`` in a new process on
    ``device`` (None and why not when it fails or ran on another device)."""
    from particles.tools.bench import device_spec

    cmd = [sys.executable, "-m", "particles", "run", str(scene), "--frames", str(frames),
           "-o", str(out), "-q", "--device", device_spec(device)]
    began = time.perf_counter()
    result = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
    seconds = time.perf_counter() - began
    if result.returncode != 0:
        why = result.stderr.strip() or f"exit code {result.returncode}"
        return None, f"the run failed ({why[:120]})"
    name = f"{device.name.strip()} ({device.platform.name.strip()})"
    if f"on {name}" not in result.stdout:
        # Its summary names the device it ran on: another device's time is no figure.
        return None, f"the run did not say it ran on {name}: {result.stdout.strip()[:120]}"
    return seconds, ""


def machine_code_files(root: Path, kernel: str | None = None) -> int:
    """Work-group functions PoCL compiled under ``root`` (one ``.so`` a kernel and launch
    shape; only ``kernel``'s when given)."""
    return sum(1 for p in root.rglob("*.so") if kernel is None or p.stem == kernel)


def bench_first_runs(device, scene: Path, frames: int, rounds: int) -> list[FirstRunRow]:
    """The checks on and off, cold then warm, in turns (on first in even rounds)."""
    name = f"{device.name.strip()} ({device.platform.name.strip()})"
    modes = ("run", "off")
    cold: dict[str, list[float]] = {m: [] for m in modes}
    warm: dict[str, list[float]] = {m: [] for m in modes}
    functions: dict[str, tuple[int, int]] = {}
    errors: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="particles-first-runs-") as tmp:
        for r in range(rounds):
            for mode in modes if r % 2 == 0 else modes[::-1]:
                if mode in errors:
                    continue
                root = Path(tmp) / f"{mode}-{r}"
                env = first_run_env(root, PARTICLES_KERNEL_CHECK=mode)
                c, why = run_seconds(device, scene, frames, root / "cold", env)
                w, why2 = (None, "") if c is None else run_seconds(device, scene, frames,
                                                                   root / "warm", env)
                if c is None or w is None:
                    errors[mode] = why or why2
                    continue
                cold[mode].append(c)
                warm[mode].append(w)
                functions.setdefault(mode, (machine_code_files(root),
                                            machine_code_files(root, "probe_vectors")))
    rows = []
    for mode in modes:
        if mode in errors:
            rows.append(FirstRunRow(name, mode, frames, None, None,
                                    note=f"not measured: {errors[mode]}"))
            continue
        ratios = {}
        if mode != "off" and "off" not in errors:
            ratios = {k: statistics.median(a / b for a, b in zip(got[mode], got["off"],
                                                                   strict=True))
                      for k, got in (("cold", cold), ("warm", warm))}
        rows.append(FirstRunRow(
            name, mode, frames, statistics.median(cold[mode]), statistics.median(warm[mode]),
            ratios.get("cold"), ratios.get("warm"), *functions.get(mode, (None, None)),
            f"median of {len(cold[mode])} rounds, whole process"))
    return rows


def measure_first_runs(args: argparse.Namespace, machine: dict[str, str]
                       ) -> list[FirstRunRow]:
    from particles.tools import bench

    scene = bench.find_systems(args.systems) / bench.SCENE_FILES["simple-gravity"]
    frames = args.frames or (20 if args.quick else bench.FIRST_RUN_FRAMES)
    rounds = args.repeats or (1 if args.quick else 3)
    rows: list[FirstRunRow] = []
    for device in bench.bench_devices(args.devices):
        print(f"[bench --first-run] {device.name.strip()}", file=sys.stderr)
        rows += bench_first_runs(device, scene, frames, rounds)
        machine[f"device {rows[-1].device}"] = bench.device_details(device)
    return rows


def first_run_table(rows: list[FirstRunRow]) -> str:
    out = ["| device | kernel check | frames | cold caches s | warm caches s | "
           "cold x check off | warm x check off | work-group functions compiled "
           "(the probe's) | note |",
           "|---|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        out.append(f"| {r.device} | {r.check} | {r.frames} | {cell(r.cold_s, '.2f')} "
                   f"| {cell(r.warm_s, '.2f')} | {cell(r.cold_ratio, '.2f')} "
                   f"| {cell(r.warm_ratio, '.2f')} "
                   f"| {_functions(r)} | {r.note} |")
    return "\n".join(out)


def _functions(r: FirstRunRow) -> str:
    if r.functions is None:
        return "—"
    return f"{r.functions} ({r.probe_functions})" if r.probe_functions else str(r.functions)


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "unknown"


# -- entry point -------------------------------------------------------------------------------


def main(args: argparse.Namespace) -> int:
    from particles.tools.bench import machine_info, write_section

    for name in ("frames", "repeats", "two_forces_count"):
        value = getattr(args, name, None)
        if value is not None and value < 1:
            raise SceneError(f"--{name.replace('_', '-')}: got {value}; expected >= 1.",
                             value=value, expected=">= 1")
    machine = machine_info()
    load_before = _load()
    if args.layouts:
        rows: list = measure_layouts(args, machine)
        table, row_class = layout_table(rows), LayoutRow
    else:
        rows = measure_first_runs(args, machine)
        table, row_class = first_run_table(rows), FirstRunRow
    # What else ran meanwhile: a loaded machine stretches every launch, and the ratios
    # of the short ones most (they are measured in turns, so both sides see it).
    machine["load average (1 minute), start / end"] = f"{load_before} / {_load()}"
    print(table)
    if args.csv:
        write_csv(args.csv, rows, row_class)
    if args.out_md:
        what = "--layouts" if args.layouts else "--first-run"
        write_section(Path(args.out_md), args.md_section, machine,
                      f"Measured {time.strftime('%Y-%m-%d %H:%M %Z')} with "
                      f"`particles-sim bench {what}`.", table)
    return 0
