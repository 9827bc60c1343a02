"""Each force kernel and one Verlet step against the NumPy reference, on random inputs.

Tolerances: float64 runs must agree to 1e-12 relative (only summation order and
libm differ); float32 runs to 2e-5 of the state's magnitude (float32 carries ~6e-8
relative per operation, a step is a few dozen operations, and pos ~ 1 here).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from particles.forces import PAIR, POINT, kinds
from particles.reference import physics as ref
from particles.scene.model import (
    ExplicitParticle,
    Force,
    InitialParticles,
    Integration,
    Softening,
    System,
)
from particles.simulation import Simulation

TOL = {"float32": 2e-5, "float64": 1e-12}
#: Boids switch a neighbour's terms on at separationRadius and radius, so no pair is
#: drawn within TIE of either: the device's float32 distance (positions rounded to
#: float32, ~1.5e-8 here, and d^2 to a few ulps: < 4e-8 at radius 0.25) and the float64
#: reference's could disagree on a pair that close, a whole neighbour's jump in its
#: force (seed 2507235900: a pair 1.9e-9 from radius 0.25). 1e-6 is 25 times that and
#: moves ~1 particle in 10 draws.
TIE = 1e-6


def random_particles(rng: np.random.Generator, n: int, spread: float = 1.0):
    pos = rng.uniform(-spread, spread, (n, 3))
    vel = rng.normal(0.0, 0.2, (n, 3))
    mass = rng.uniform(0.5, 2.0, n) * 1e9
    return pos, vel, mass


def clear_of_radii(rng: np.random.Generator, pos: np.ndarray, force: Force, spread: float):
    """``pos`` with particles redrawn until no pair lies within TIE of a boids radius."""
    if force.kernel != "boids":
        return pos
    radii = [r for r in (force.separation_radius, force.radius) if r is not None]
    pos = pos.copy()
    while True:
        d = np.sqrt(((pos[None, :, :] - pos[:, None, :]) ** 2).sum(axis=2))
        tied = np.flatnonzero(np.any([np.abs(d - r) < TIE for r in radii], axis=(0, 2)))
        if not len(tied):
            return pos
        pos[tied[0]] = rng.uniform(-spread, spread, 3)


def scene(pos, vel, mass, forces, precision="float64", dt=0.5, fixed=None) -> System:
    fixed = np.zeros(len(pos), bool) if fixed is None else fixed
    particles = tuple(
        ExplicitParticle(tuple(p), tuple(v), float(m), bool(f))
        for p, v, m, f in zip(pos, vel, mass, fixed, strict=True)
    )
    return System(
        initial_particles=InitialParticles(particles=particles),
        forces=tuple(forces),
        integration=Integration(timestep=dt, precision=precision),
    )


def one_step_reference(system: System, pos, vel, mass):
    """The second-order Verlet start (p_prev = p - v dt + a dt^2 / 2), then one step."""
    dt = system.integration.timestep
    prev = pos - vel * dt
    # Velocity-dependent forces see the backward difference (p - p_prev) / dt_prev.
    prev = prev + 0.5 * dt * dt * ref.total_accel(system, pos, (pos - prev) / dt, mass)
    a = ref.total_accel(system, pos, (pos - prev) / dt, mass)
    nxt, _ = ref.verlet_step(pos, prev, a, dt)
    fixed = np.array([p.fixed for p in system.initial_particles.particles])
    nxt[fixed] = pos[fixed]
    return nxt


def check_step(runtime, system, pos, vel, mass, seed):
    sim = Simulation(system, runtime=runtime)
    sim.step()
    got = sim.positions
    want = one_step_reference(system, pos, vel, mass)
    prec = system.integration.precision
    scale = max(1.0, float(np.abs(want).max()))
    err = float(np.abs(got - want).max())
    assert np.isfinite(got).all(), f"seed {seed}"
    assert err <= TOL[prec] * scale, f"seed {seed}: max error {err:.3g} ({prec})"
    # The step must actually move particles by much more than the tolerance,
    # or the comparison above would prove nothing about the force law.
    moved = float(np.abs(want - pos).max())
    assert moved > 1e3 * TOL[prec] * scale, f"seed {seed}: forces too weak to test"


PRECISIONS = ["float32", "float64"]

def variants(role: str) -> list[str]:
    """``kind-variant`` for every sample every registered kind of ``role`` declares (the
    registry is the list: a new kind is tested here without being named)."""
    return [f"{kind.name}-{name}" for kind in kinds().values() if kind.role == role
            for name in kind.samples(np.random.default_rng(0))]


def sample(variant: str, rng: np.random.Generator) -> Force:
    kind, name = variant.split("-", 1)
    return kinds()[kind].samples(rng)[name]


POINT_VARIANTS = variants(POINT)
PAIR_VARIANTS = variants(PAIR)


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("variant", POINT_VARIANTS)
def test_point_force_step_matches_numpy(runtime, seed, variant, precision):
    rng = np.random.default_rng(seed)
    pos, vel, mass = random_particles(rng, 257)
    forces = [sample(variant, rng), sample(variant, rng)]
    check_step(runtime, scene(pos, vel, mass, forces, precision), pos, vel, mass, seed)


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("variant", PAIR_VARIANTS)
def test_pair_force_step_matches_numpy(runtime, seed, variant, precision):
    rng = np.random.default_rng(seed)
    pos, vel, mass = random_particles(rng, 200, spread=0.3)
    force = sample(variant, rng)
    pos = clear_of_radii(rng, pos, force, 0.3)
    if force.kernel == "nbody":
        mass = mass * 20
    check_step(runtime, scene(pos, vel, mass, [force], precision), pos, vel, mass, seed)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_nbody_step_matches_numpy(runtime, seed, precision):
    rng = np.random.default_rng(seed)
    pos, vel, mass = random_particles(rng, 300, spread=0.5)
    mass = mass * 20
    check_step(runtime, scene(pos, vel, mass, [Force("nbody", strength=1.5)], precision),
               pos, vel, mass, seed)


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("epsilon", [0.0, 0.05])
def test_plummer_nbody_step_matches_numpy(runtime, seed, precision, epsilon):
    rng = np.random.default_rng(seed)
    pos, vel, mass = random_particles(rng, 200, spread=0.5)
    force = Force("nbody", softening=Softening("plummer", epsilon))
    check_step(runtime, scene(pos, vel, mass, [force], precision), pos, vel, mass, seed)


@pytest.mark.parametrize("precision", PRECISIONS)
def test_boids_step_matches_numpy(runtime, seed, precision):
    rng = np.random.default_rng(seed)
    pos, vel, mass = random_particles(rng, 200, spread=0.3)
    boids = Force("boids", cohesion=0.5, separation=2.0, separation_radius=0.1, alignment=0.3)
    pos = clear_of_radii(rng, pos, boids, 0.3)
    check_step(runtime, scene(pos, vel, mass, [boids], precision), pos, vel, mass, seed)


def test_every_force_together_matches_numpy(runtime, seed):
    rng = np.random.default_rng(seed)
    pos, vel, mass = random_particles(rng, 130)
    mass = mass * 20
    forces = [sample(v, rng) for v in POINT_VARIANTS] + [Force("nbody")]
    check_step(runtime, scene(pos, vel, mass, forces, "float64"), pos, vel, mass, seed)


def test_fixed_particles_never_move(runtime, seed):
    rng = np.random.default_rng(seed)
    pos, vel, mass = random_particles(rng, 64)
    fixed = rng.random(64) < 0.5
    system = scene(pos, vel, mass, [sample("gravity-paper", rng)], "float64", fixed=fixed)
    sim = Simulation(system, runtime=runtime)
    sim.step(3)
    np.testing.assert_array_equal(sim.positions[fixed], pos[fixed])
    assert not np.allclose(sim.positions[~fixed], pos[~fixed])


def test_plain_verlet_is_the_papers_formula_in_float32(runtime, seed):
    """With a constant timestep the step is exactly p + (p - p_prev) + a*dt^2 in float32."""
    rng = np.random.default_rng(seed)
    pos, vel, _ = random_particles(rng, 100)
    wind = Force("wind", strength=1.0, position=(0.25, -0.5, 1.0))  # falloff 0: a constant
    system = scene(pos, vel, np.ones(100), [wind], "float32", dt=0.125)
    sim = Simulation(system, runtime=runtime)
    p = sim.state.buffers.download("particle_pos", 100)[:, :3]
    q = sim.state.buffers.download("particle_prev_pos", 100)[:, :3]
    sim.step()
    f32 = np.float32
    a = np.array([0.25, -0.5, 1.0], f32)
    dt = f32(0.125)
    want = p + (p - q) + a * (dt * dt)
    np.testing.assert_array_equal(sim.positions.astype(f32), want)


@pytest.mark.parametrize("variant", POINT_VARIANTS)
def test_particle_exactly_on_force_point_is_finite(runtime, variant):
    """A particle on a force's point never gets a NaN; where the law gives it nothing
    (every kind but wind, whose point is a direction), it stays put."""
    force = dataclasses.replace(sample(variant, np.random.default_rng(0)),
                                position=(0.5, 0.5, 0.5))
    pos = np.array([[0.5, 0.5, 0.5], [0.0, 0.0, 0.0]])
    system = scene(pos, np.zeros((2, 3)), np.ones(2), [force], "float32")
    sim = Simulation(system, runtime=runtime)
    sim.step(5)
    assert np.isfinite(sim.positions).all()
    at_point = force.kind.accel(pos[:1], np.zeros((1, 3)), force)
    if not at_point.any():
        np.testing.assert_array_equal(sim.positions[0], pos[0])


@pytest.mark.parametrize("softening", [Softening(), Softening("plummer", 0.0),
                                       Softening("plummer", 0.01)], ids=str)
def test_coincident_nbody_particles_are_finite(runtime, softening):
    pos = np.array([[0.5, 0.5, 0.5]] * 3 + [[0.7, 0.5, 0.5]])
    system = scene(pos, np.zeros((4, 3)), np.full(4, 1e10),
                   [Force("nbody", softening=softening)], "float32")
    sim = Simulation(system, runtime=runtime)
    sim.step(1)
    got = sim.positions
    assert np.isfinite(got).all()
    # The three coincident ones feel only the fourth: they stay together and move toward it.
    np.testing.assert_array_equal(got[0], got[1])
    assert got[0, 0] > 0.5


@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 255, 257])
def test_counts_around_work_group_sizes(runtime, seed, n):
    rng = np.random.default_rng(seed)
    pos, vel, mass = random_particles(rng, n)
    if n == 0:
        system = System(forces=(Force("nbody"), sample("gravity-paper", rng)))
        sim = Simulation(system, runtime=runtime)
        sim.step(2)
        assert sim.positions.shape == (0, 3)
        return
    system = scene(pos, vel, mass * 20, [Force("nbody"), sample("gravity-paper", rng)],
                   "float64")
    check_step(runtime, system, pos, vel, mass * 20, seed)
