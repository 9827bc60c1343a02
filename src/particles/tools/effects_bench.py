"""``particles-sim bench --effects``: what each effect costs, measured beside its reference.

Three tables, each device in turn (every number measured in this run):

- **forces**: 1,048,576 particles (``--effects-count``) in a cube, position Verlet, one
  step a frame, no output. The bare integrator step (no force at all) is the reference;
  each of ``vortex``, ``harmonic``, ``drag`` and ``turbulence`` (1 and 3 octaves) is
  timed alone on the same particles, and reported as ms a step, its ratio to the bare
  step and the extra nanoseconds per particle. The variants are timed in turn, round
  after round, so that a slow moment of the machine falls on all of them alike; each
  figure is the median of the rounds, each ratio the median of the rounds' ratios.
- **colliders**: the same, with one plane, one sphere, one box, the three together, and
  a plane with ``action: kill`` (which adds the per-frame readback of the kill count;
  no particle reaches it, so the count of particles stays the same).
- **boids**: 16k, 64k and 256k particles at one density (the cube grows with the count,
  about 20 neighbours within the perception radius), the grid version (``radius``) and
  the all-pairs one (the original's, no ``radius``), each ms a step and the growth from
  the previous count (the goal: 4x the particles costs at most 5x the time). All pairs at
  a count whose estimate (from the previous count, times 16) is over the budget are not
  run and say so; ``--effects-full`` runs them anyway.

Import-light, as bench.py: NumPy and pyopencl are imported inside the functions.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass

from particles.errors import SceneError
from particles.runtime import Runtime
from particles.scene.model import Collider, Force, InitialParticles, Integration, System
from particles.simulation import Simulation
from particles.tools.report import cell, write_csv

#: The forces' and colliders' particle count (the paper's two-forces scene).
FORCE_COUNT = 1 << 20
BOIDS_COUNTS = (16384, 65536, 262144)
#: Boids: the perception radius and the neighbours expected within it.
BOIDS_RADIUS = 0.1
BOIDS_NEIGHBOURS = 20
#: Seconds an all-pairs boids step may be expected to take before it is skipped.
ALL_PAIRS_BUDGET_S = 20.0


@dataclass
class EffectRow:
    """One measured variant. ``ratio``: to the table's reference (the bare step, or for
    boids the previous count of the same method)."""

    table: str
    variant: str
    device: str
    particles: int
    ms_per_step: float | None
    ratio: float | None = None
    extra_ns_per_particle: float | None = None
    note: str = ""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--effects", action="store_true",
                        help="time each force, collider and the boids grid against the bare "
                             "step and all pairs instead (docs/benchmarks.md)")
    parser.add_argument("--effects-count", type=int, metavar="N",
                        help=f"particles of the forces and colliders tables "
                             f"(default {FORCE_COUNT:,})")
    parser.add_argument("--effects-full", action="store_true",
                        help="run all-pairs boids at every count, however long it takes")


def force_variants() -> dict[str, tuple[tuple, tuple]]:
    """Variant name -> (forces, colliders); the first is the reference."""

    return {
        "bare step": ((), ()),
        "vortex": ((Force("vortex", strength=0.5, axis=(0.0, 0.0, 1.0)),), ()),
        "harmonic": ((Force("harmonic", strength=0.5, damping=0.1),), ()),
        "drag": ((Force("drag", linear=0.5, quadratic=0.2),), ()),
        "turbulence, 1 octave": ((Force("turbulence", size=0.5),), ()),
        "turbulence, 3 octaves, flow": ((Force("turbulence", size=0.5, octaves=3, flow=0.5),),
                                        ()),
        "plane collider": ((), (Collider("plane", point=(0.0, -1.0, 0.0)),)),
        "sphere collider": ((), (Collider("sphere", radius=0.3),)),
        "box collider (inside)": ((), (Collider("box", min=(-1.5,) * 3, max=(1.5,) * 3),)),
        "plane + sphere + box": ((), (Collider("plane", point=(0.0, -1.0, 0.0)),
                                      Collider("sphere", radius=0.3),
                                      Collider("box", min=(-1.5,) * 3, max=(1.5,) * 3))),
        "plane collider, kill": ((), (Collider("plane", point=(0.0, -1.0, 0.0),
                                               action="kill"),)),
    }


def _system(n: int, half: float, forces=(), colliders=()):

    box = InitialParticles(count=n, box_min=(-half,) * 3, box_max=(half,) * 3,
                           mass_range=(1.0, 1.0))
    return System(initial_particles=box, forces=forces, colliders=colliders,
                  integration=Integration("verlet", 0.005, 1), seed=1)


def _time_steps(sim, steps: int) -> float:
    """Seconds a step of ``steps`` steps (one a frame), the queue drained at both ends."""
    queue = sim.runtime.queue
    queue.finish()
    t0 = time.perf_counter()
    sim.step(steps)
    queue.finish()
    return (time.perf_counter() - t0) / steps


def _steps_for(sim, budget_s: float, most: int) -> int:
    sim.step(2)  # builds what is built lazily
    per = _time_steps(sim, 1)
    return max(1, min(most, int(budget_s / max(per, 1e-9))))


def bench_forces(runtime, n: int, rounds: int, budget_s: float) -> list[EffectRow]:
    """The forces' and colliders' tables: every variant against the bare step, in turns."""

    variants = force_variants()
    sims = {name: Simulation(_system(n, 1.0, f, c), runtime=runtime)
            for name, (f, c) in variants.items()}
    steps = {name: _steps_for(sim, budget_s / len(sims), 200) for name, sim in sims.items()}
    times: dict[str, list[float]] = {name: [] for name in sims}
    for _ in range(rounds):
        for name, sim in sims.items():
            times[name].append(_time_steps(sim, steps[name]))
    bare = times["bare step"]
    rows = []
    device = runtime.device_name
    for name, got in times.items():
        colliders = variants[name][1]
        ratio = statistics.median(t / b for t, b in zip(got, bare, strict=True))
        med = statistics.median(got)
        extra = (med - statistics.median(bare)) / n * 1e9
        table = "colliders" if colliders else "forces"
        rows.append(EffectRow(table, name, device, n, med * 1e3,
                              None if name == "bare step" else ratio,
                              None if name == "bare step" else extra,
                              f"median of {rounds} rounds of {steps[name]} steps"))
    # The reference heads both tables.
    head = rows[0]
    rows.insert(1 + sum(r.table == "forces" for r in rows[1:]),
                EffectRow("colliders", head.variant, device, n, head.ms_per_step, None, None,
                          head.note))
    return rows


def _boids_system(n: int, radius: float | None):
    """n particles at the density that puts ~BOIDS_NEIGHBOURS within BOIDS_RADIUS."""
    import math


    density = BOIDS_NEIGHBOURS / (4.0 / 3.0 * math.pi * BOIDS_RADIUS**3)
    half = 0.5 * (n / density) ** (1.0 / 3.0)
    boids = Force("boids", cohesion=0.5, separation=2.0, separation_radius=0.03,
                  alignment=0.5, radius=radius)
    return _system(n, half, (boids,)), half


def bench_boids(runtime, counts, rounds: int, budget_s: float, full: bool
                ) -> list[EffectRow]:
    """Grid boids and all-pairs boids at constant density, growing counts."""

    device = runtime.device_name
    rows: list[EffectRow] = []
    previous: dict[str, float] = {}
    prev_n = counts[0]
    for n in counts:
        for method, radius in (("grid (radius)", BOIDS_RADIUS), ("all pairs", None)):
            system, half = _boids_system(n, radius)
            last = previous.get(method)
            if radius is None and last is not None and not full:
                estimate = last * (n / prev_n) ** 2
                if estimate > ALL_PAIRS_BUDGET_S:
                    rows.append(EffectRow("boids", method, device, n, None, None, None,
                                          f"not run: about {estimate:.0f} s a step expected "
                                          f"(the previous count's time x {(n / prev_n)**2:.0f}); "
                                          f"--effects-full runs it"))
                    previous.pop(method)
                    continue
            sim = Simulation(system, runtime=runtime)
            steps = _steps_for(sim, budget_s, 50)
            got = statistics.median(_time_steps(sim, steps) for _ in range(rounds))
            rows.append(EffectRow("boids", method, device, n, got * 1e3,
                                  got / last if last is not None else None, None,
                                  f"cube of side {2 * half:.2f}, median of {rounds} x "
                                  f"{steps} steps"))
            previous[method] = got
            del sim
        prev_n = n
    return rows


def measure(args: argparse.Namespace) -> list[EffectRow]:
    from particles.tools.bench import bench_devices

    quick = args.quick
    n = args.effects_count or (16384 if quick else FORCE_COUNT)
    counts = (4096, 16384) if quick else BOIDS_COUNTS
    rounds = args.repeats or (1 if quick else 5)
    budget = 0.3 if quick else 3.0
    rows: list[EffectRow] = []
    for device in bench_devices(args.devices):
        runtime = Runtime(device)
        print(f"[bench --effects] {runtime.device_name}", file=sys.stderr)
        rows += bench_forces(runtime, n, rounds, budget)
        rows += bench_boids(runtime, counts, max(1, rounds // 2), budget, args.effects_full)
    return rows


def format_tables(rows: list[EffectRow]) -> str:
    """Markdown tables, one per device and table."""
    out = []
    for device in dict.fromkeys(r.device for r in rows):
        for table in ("forces", "colliders", "boids"):
            got = [r for r in rows if r.device == device and r.table == table]
            if not got:
                continue
            if table == "boids":
                out.append(f"**boids** on {device}: ms a step, and the growth from the "
                           f"previous count (4x the particles)\n")
                out.append("| method | particles | ms / step | x previous count | note |")
                out.append("|---|---:|---:|---:|---|")
                for r in got:
                    out.append(f"| {r.variant} | {r.particles:,} | {cell(r.ms_per_step, '.2f')} "
                               f"| {cell(r.ratio, '.2f')} | {r.note} |")
            else:
                out.append(f"**{table}** on {device}, {got[0].particles:,} particles, "
                           f"position Verlet: against the bare step of the same run\n")
                out.append("| variant | ms / step | x bare step | extra ns / particle | note |")
                out.append("|---|---:|---:|---:|---|")
                for r in got:
                    out.append(f"| {r.variant} | {cell(r.ms_per_step, '.3f')} "
                               f"| {cell(r.ratio, '.3f')} "
                               f"| {cell(r.extra_ns_per_particle, '.2f')} | {r.note} |")
            out.append("")
    return "\n".join(out)


def main(args: argparse.Namespace) -> int:

    for name in ("effects_count", "repeats"):
        value = getattr(args, name, None)
        if value is not None and value < 1:
            raise SceneError(f"--{name.replace('_', '-')}: got {value}; expected >= 1.",
                             value=value, expected=">= 1")
    rows = measure(args)
    print(format_tables(rows))
    if args.csv:
        write_csv(args.csv, rows, EffectRow)
    return 0
