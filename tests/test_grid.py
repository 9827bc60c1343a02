"""Boids with a perception radius, through the neighbour grid (kernels/grid.cl).

The grid's sums equal the all-pairs NumPy reference (neighbours within the radius for
cohesion and alignment, within separationRadius for separation) at counts around the
table's sizes, with dead slots, far-away particles and cells that hash into one bucket;
they are the same bits run after run (each bucket's slots are summed in one order); the
plan runs the grid, and only it, for such boids.
"""

from __future__ import annotations

import numpy as np
import pytest

from particles.engine.build import plan_frame
from particles.engine.grid import MIN_BUCKETS, buckets_for
from particles.plan import GRID_KERNELS
from particles.reference import physics as ref
from particles.scene.model import (
    Emitter,
    ExplicitParticle,
    Force,
    InitialParticles,
    Integration,
    System,
)
from particles.simulation import Simulation

TOL = {"float32": 1e-4, "float64": 1e-12}
#: A particle with another at a radius (perception or separation) within TIE is left
#: out of the comparison: the kernel's d2 < r*r in the test's precision and the float64
#: reference's may then disagree on whether that one is a neighbour, which changes both
#: particles' sums by a whole neighbour (seed 3340211848: a pair 1.6e-11 from 0.2). In
#: float32 d2 carries ~5 roundings of 2^-24 relative, so d is off by < 4e-8 at r = 0.2;
#: 1e-6 is 25 times that and leaves out ~1 particle of 3000 (float64: ~1e-16 and 1e-12).
TIE = {"float32": 1e-6, "float64": 1e-12}
# Some particles are far out on purpose (the grid's outer cells): float32 says so.
pytestmark = pytest.mark.filterwarnings("ignore::particles.PrecisionWarning")
FLOCK = Force("boids", cohesion=0.6, separation=2.0, separation_radius=0.05, alignment=0.4,
              radius=0.2)


def flock(rng, n, spread=1.0):
    pos = rng.uniform(-spread, spread, (n, 3))
    pos[::97] *= 1e6  # far away: the outer cells, alone
    vel = rng.normal(0, 0.3, (n, 3))
    return pos, vel


def scene(pos, vel, forces, precision, emitters=()):
    return System(
        initial_particles=InitialParticles(particles=tuple(
            ExplicitParticle(tuple(p), tuple(v), 1e8) for p, v in zip(pos, vel, strict=True))),
        forces=tuple(forces), emitters=tuple(emitters),
        integration=Integration(timestep=0.01, precision=precision))


def near_a_radius(pos: np.ndarray, radii, within: float) -> np.ndarray:
    """Particles with another at a distance within ``within`` of one of ``radii``."""
    out = np.zeros(len(pos), bool)
    for lo in range(0, len(pos), 512):
        r = pos[None, :, :] - pos[lo:lo + 512, None, :]
        d = np.sqrt((r * r).sum(axis=2))
        for radius in radii:
            out[lo:lo + 512] |= (np.abs(d - radius) < within).any(axis=1)
    return out


def check(runtime, system, seed):
    sim = Simulation(system, runtime=runtime)
    sim.step(2)
    got = sim.accelerations()
    pos = sim.download("particle_pos")[:, :3].astype(np.float64)
    prev = sim.download("particle_prev_pos")[:, :3].astype(np.float64)
    mass = sim.download("particle_mass").astype(np.float64)
    alive = sim.alive_mask
    want = np.zeros_like(pos)
    want[alive] = ref.total_accel(system, pos[alive], (pos[alive] - prev[alive]) / sim.timestep,
                                  mass[alive])
    precision = system.integration.precision
    radii = [r for f in system.forces if f.kernel == "boids"
             for r in (f.radius, f.separation_radius) if r is not None]
    keep = alive.copy()
    keep[alive] = ~near_a_radius(pos[alive], radii, TIE[precision])
    assert keep.sum() >= 0.99 * alive.sum(), f"seed {seed}: {alive.sum() - keep.sum()} ties"
    scale = max(1e-30, float(np.abs(want[keep]).max(initial=0.0)))
    err = float(np.abs(got[keep] - want[keep]).max(initial=0.0))
    assert err <= TOL[precision] * scale, f"seed {seed}: {err:.3g} against {scale:.3g}"
    return got


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("n", [1, 63, MIN_BUCKETS - 1, MIN_BUCKETS + 1, 3000])
def test_grid_boids_equal_all_pairs(runtime, seed, n, precision):
    if precision == "float64" and not runtime.has_fp64:
        pytest.skip("no float64 on this device")
    rng = np.random.default_rng(seed)
    pos, vel = flock(rng, n)
    check(runtime, scene(pos, vel, [FLOCK], precision), seed)


def test_grid_beside_nbody_and_with_dead_slots(runtime, seed):
    """n-body through pairwise.cl, the flock added by the grid; mortal emitted particles
    leave dead slots, which are no one's neighbours."""
    rng = np.random.default_rng(seed)
    pos, vel = flock(rng, 500, 0.5)
    jet = Emitter(birth_rate=30, lifetime=2, initial_velocity=0.5, position=(0.1, 0.0, 0.0))
    system = scene(pos, vel, [FLOCK, Force("nbody", strength=0.01)], "float64", [jet])
    check(runtime, system, seed)


def test_the_grid_is_the_same_bits_every_run(runtime, seed):
    rng = np.random.default_rng(seed)
    pos, vel = flock(rng, 2000)
    runs = []
    for _ in range(2):
        sim = Simulation(scene(pos, vel, [FLOCK], "float32"), runtime=runtime)
        sim.step(4)
        runs.append(sim.positions)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_the_plan_runs_the_grid_for_boids_with_a_radius():
    pos, vel = flock(np.random.default_rng(0), 10)
    plan = plan_frame(scene(pos, vel, [FLOCK], "float32"))
    assert plan.kernels == (*GRID_KERNELS, "integrate")
    assert "pairwise.cl" not in [p.source for p in plan.programs]
    plain = Force("boids")
    assert plan_frame(scene(pos, vel, [plain], "float32")).kernels == ("pair_forces",
                                                                        "integrate")
    assert buckets_for(1000) == MIN_BUCKETS and buckets_for(5000) == 8192
