"""The GPU figures of docs/benchmarks.md that ``particles-sim bench`` does not print.

- two-forces at 1,048,576 and 16,777,216 particles, float32 and float64: a frame's
  bytes moved per second beside the device's own copy bandwidth, measured alternately
  in the same run (``bench.copy_bandwidth``, the ceiling of the bench's table);
- n-body (the paper's law, all pairs) at 16,384 and 262,144 particles in float64
  beside float32;
- one 1024 x 1024 frame of 1,048,576 two-forces particles with the splat and the
  exact rasteriser, split into the projection, the rasterisation and the read-back.

    python benchmarks/gpu_targets.py --device NVIDIA [--quick]

Every figure is a median of timed runs after a warm-up run (programs built, buffers
allocated); times include the host's launch overhead, as a user's run does.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import numpy as np
import pyopencl as cl

from particles import load
from particles.resources import systems_dir
from particles.runtime import Runtime
from particles.simulation import Simulation
from particles.tools.bench import (
    FLOPS_PER_INTERACTION,
    STEP_REALS,
    copy_bandwidth,
    fp32_peak,
    run_fps,
)


def scene(name: str, count: int, precision: str, **render):
    system = load(systems_dir() / name)
    integration = replace(system.integration, precision=precision)
    system = replace(system, integration=integration,
                     initial_particles=replace(system.initial_particles, count=count))
    if render:
        system = replace(system, render=replace(system.render, **render))
    return system


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up: builds what is built lazily
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def two_forces(runtime: Runtime, counts, repeats: int) -> None:
    print("| two-forces | precision | particles | fps | step bytes/s | copy bytes/s "
          "| vs copy |")
    print("|---|---|---|---|---|---|---|")
    for precision in ("float32", "float64"):
        if precision == "float64" and not runtime.has_fp64:
            continue
        real_bytes = 8 if precision == "float64" else 4
        for n in counts:
            sim = Simulation(scene("two-forces.psys", n, precision), runtime=runtime)
            step_bytes = STEP_REALS * real_bytes * n * sim.system.integration.substeps
            copies: list[float] = []

            def copy_once(copies=copies, step_bytes=step_bytes) -> None:
                copies.append(copy_bandwidth(runtime, step_bytes, 1)[0])

            fps = run_fps(sim, 200, repeats, None, 3.0, copy_once)
            copy = statistics.median(copies)
            rate = fps * step_bytes
            print(f"| two-forces | {precision} | {n:,} | {fps:,.0f} | {rate / 1e9:,.0f} GB/s "
                  f"| {copy / 1e9:,.0f} GB/s | {rate / copy:.2f}x |")
            del sim


def nbody(runtime: Runtime, counts, repeats: int) -> None:
    peak = fp32_peak(runtime.device)
    print("| n-body | precision | particles | fps | pairs/s | TFLOP/s (20 a pair) "
          "| of FP32 peak |")
    print("|---|---|---|---|---|---|---|")
    for precision in ("float32", "float64"):
        if precision == "float64" and not runtime.has_fp64:
            continue
        for n in counts:
            sim = Simulation(scene("n-body.psys", n, precision), runtime=runtime)
            fps = run_fps(sim, 20, repeats, None, 3.0)
            pairs = fps * n * n * sim.system.integration.substeps
            flops = pairs * FLOPS_PER_INTERACTION
            share = f"{100 * flops / peak:.1f}%" if peak else ""
            print(f"| n-body | {precision} | {n:,} | {fps:,.1f} | {pairs / 1e9:,.0f} G "
                  f"| {flops / 1e12:.1f} | {share} |")
            del sim


def render(runtime: Runtime, n: int, repeats: int) -> None:
    print("| render 1024x1024 | method | particles | frame | project | rasterise "
          "| image read back |")
    print("|---|---|---|---|---|---|---|")
    for method in ("splat", "exact"):
        times = render_times(runtime, n, method, repeats)
        print(f"| render | {method} | {n:,} | " + " | ".join(f"{t * 1e3:.2f} ms" for t in times)
              + " |")


def render_times(runtime: Runtime, n: int, method: str, repeats: int) -> list[float]:
    """A 1024 x 1024 frame with ``method``: the whole frame, the projection, the
    rasterisation (its image read back included) and the copy of one frame's image."""
    sim = Simulation(scene("two-forces.psys", n, "float32", resolution=(1024, 1024),
                           method=method), runtime=runtime)
    sim.step(2)
    queue = runtime.queue
    renderer = sim.renderer
    screen = sim._project()
    image = np.empty((1024, 1024), np.float32)
    # Allocated once, outside the timing: only the copy of one frame's image is timed.
    frame_buffer = cl.Buffer(runtime.context, cl.mem_flags.READ_WRITE, image.nbytes)
    cl.enqueue_fill_buffer(queue, frame_buffer, np.float32(0), 0, image.nbytes)

    def frame() -> None:
        sim.render()

    def project() -> None:
        sim._project()
        queue.finish()

    def rasterise() -> None:
        renderer.rasterise(screen, sim.count)
        queue.finish()

    def read_back() -> None:
        cl.enqueue_copy(queue, image, frame_buffer)
        queue.finish()

    return [median_time(f, repeats) for f in (frame, project, rasterise, read_back)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None)
    parser.add_argument("--quick", action="store_true", help="small sizes (seconds)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--only", default="two-forces,n-body,render")
    args = parser.parse_args()
    runtime = Runtime(args.device)
    print(f"device: {runtime.device_name}, {runtime.device.max_compute_units} compute units "
          f"at {runtime.device.max_clock_frequency} MHz")
    only = set(args.only.split(","))
    big = not args.quick
    if "two-forces" in only:
        two_forces(runtime, (2**20, 2**24) if big else (2**14,), args.repeats)
    if "n-body" in only:
        nbody(runtime, (16384, 262144) if big else (1024,), args.repeats)
    if "render" in only:
        render(runtime, 2**20 if big else 2**12, args.repeats)


if __name__ == "__main__":
    main()
