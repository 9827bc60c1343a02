"""Integrators: NumPy references, convergence order, energy, stability, reversibility.

All physics claims are tested as such (orders, bounds, growth), on float64 unless a
test says otherwise. Long runs live in ``particles-sim accuracy``, not here.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pyopencl as cl
import pytest

from particles.errors import PrecisionWarning, SimulationError
from particles.integrators import INTEGRATORS as REGISTRY
from particles.reference import physics as ref
from particles.reference.orbits import kepler_position, periapsis_state, period
from particles.scene.model import (
    GRAVITATIONAL_CONSTANT,
    Emitter,
    ExplicitParticle,
    Falloff,
    Force,
    InitialParticles,
    Integration,
    Render,
    Softening,
    System,
)
from particles.simulation import Simulation

#: Every registered integrator: a new one is tested without editing this file.
INTEGRATORS = list(REGISTRY)
VELOCITY_INTEGRATORS = [name for name, i in REGISTRY.items() if i.stores_velocity]
NEWTON = Softening("plummer", 0.0)
#: A well with G * M = 1 at the origin: circular speed 1 at radius 1, period 2 pi.
UNIT_WELL = Force("gravity", mass=1.0 / GRAVITATIONAL_CONSTANT, softening=NEWTON)


def particles_scene(pos, vel, mass=None, forces=(UNIT_WELL,), kernel="verlet", dt=0.01,
                    substeps=1, precision="float64", fixed=None, **kw) -> System:
    n = len(pos)
    mass = np.ones(n) if mass is None else mass
    fixed = np.zeros(n, bool) if fixed is None else fixed
    ps = tuple(ExplicitParticle(tuple(map(float, p)), tuple(map(float, v)), float(m), bool(f))
               for p, v, m, f in zip(pos, vel, mass, fixed, strict=True))
    return System(initial_particles=InitialParticles(particles=ps), forces=tuple(forces),
                  integration=Integration(kernel, dt, substeps, precision), **kw)


def kepler(e: float, kernel: str, steps: int, orbits: float = 1.0, **kw) -> System:
    """A particle at periapsis of an orbit of semi-major axis 1 and eccentricity e,
    integrated with ``steps`` steps per orbit over ``orbits`` orbits in 10 frames."""
    pos, vel = periapsis_state(e)
    total = round(steps * orbits)
    assert total % 10 == 0
    return particles_scene([pos], [vel], kernel=kernel, dt=period() / steps,
                           substeps=total // 10, **kw)


def orbit_error(runtime, e, kernel, steps, orbits=0.7, **sim_kw) -> float:
    """Distance from the analytic Kepler position after ``orbits`` orbits.

    Not a whole number of orbits: after exactly one period some first-order methods
    (symplectic Euler) close the orbit to second order by symmetry.
    """
    system = kepler(e, kernel, steps, orbits)
    sim = Simulation(system, runtime=runtime, **sim_kw)
    sim.step(10)
    return float(np.linalg.norm(sim.positions[0] - kepler_position(sim.time, e)))


# -- each integrator against its NumPy reference -------------------------------------


@pytest.mark.parametrize("kernel", VELOCITY_INTEGRATORS)
@pytest.mark.parametrize("pairs", [False, True], ids=["point-forces", "with-nbody"])
def test_one_step_matches_numpy(runtime, seed, kernel, pairs):
    rng = np.random.default_rng(seed)
    n = 150
    pos = rng.uniform(-1, 1, (n, 3))
    vel = rng.normal(0, 0.3, (n, 3))
    mass = rng.uniform(0.5, 2, n) * 1e10
    forces = [Force("gravity", mass=3e10, position=tuple(rng.uniform(-1, 1, 3))),
              Force("normal", falloff=Falloff(2.0, 0.0, 1.5),
                    position=tuple(rng.uniform(-1, 1, 3)))]
    if pairs:
        forces.append(Force("nbody", softening=Softening("plummer", 0.1)))
    dt = 0.3
    system = particles_scene(pos, vel, mass, forces, kernel, dt)
    sim = Simulation(system, runtime=runtime)
    sim.step()

    def accel(x):
        return ref.total_accel(system, x, np.zeros_like(x), mass)

    want_x, want_v = ref.velocity_step(kernel, accel, pos, vel, dt)
    moved = np.abs(want_x - pos).max()
    assert moved > 0.01, f"seed {seed}: forces too weak to test"
    np.testing.assert_allclose(sim.positions, want_x, rtol=0, atol=1e-12 * 10,
                               err_msg=f"seed {seed}")
    np.testing.assert_allclose(sim.velocities, want_v, rtol=0, atol=1e-11,
                               err_msg=f"seed {seed}")


def test_verlet_velocity_estimate_is_second_order(runtime):
    """Verlet stores no velocity; its estimate matches velocity Verlet's to round-off."""
    pos, vel = np.array([[0.8, 0.1, 0.0]]), np.array([[0.1, 1.05, 0.0]])
    a = particles_scene(pos, vel, kernel="verlet", dt=0.01)
    b = particles_scene(pos, vel, kernel="leapfrog", dt=0.01)
    sa, sb = Simulation(a, runtime=runtime), Simulation(b, runtime=runtime)
    sa.step(50)
    sb.step(50)
    np.testing.assert_allclose(sa.positions, sb.positions, atol=1e-12)
    np.testing.assert_allclose(sa.velocities, sb.velocities, atol=1e-11)


# -- convergence order ---------------------------------------------------------------

#: By the order an integrator declares: (steps per orbit for the coarse run, tolerance
#: on the measured order); a run long enough to be in the asymptotic range.
BY_ORDER = {1: (10000, 0.15), 2: (2000, 0.1), 4: (400, 0.3)}
#: Where one integrator needs another coarse run than its order's.
COARSE_STEPS = {"symplectic-euler": 4000}


@pytest.mark.parametrize("kernel", INTEGRATORS)
def test_convergence_order(runtime, kernel):
    """Halving dt divides the one-orbit error by 2^order (eccentric orbit, e = 0.5)."""
    order = REGISTRY[kernel].order
    steps, tol = BY_ORDER[order]
    steps = COARSE_STEPS.get(kernel, steps)
    coarse = orbit_error(runtime, 0.5, kernel, steps)
    fine = orbit_error(runtime, 0.5, kernel, 2 * steps)
    measured = math.log2(coarse / fine)
    assert abs(measured - order) < tol, f"{kernel}: order {measured:.3f} (errors {coarse:.3g}, "\
                                        f"{fine:.3g})"


def test_a_wrong_verlet_start_breaks_second_order(runtime, monkeypatch):
    """With p_prev = p - v dt (no a dt^2/2: Verlet registered without its start kernel)
    Verlet is globally first order: the test above would catch it."""
    import dataclasses

    monkeypatch.setitem(REGISTRY, "verlet", dataclasses.replace(REGISTRY["verlet"], start=None))
    coarse = orbit_error(runtime, 0.5, "verlet", 2000)
    fine = orbit_error(runtime, 0.5, "verlet", 4000)
    assert math.log2(coarse / fine) < 1.5


def test_variable_timestep_verlet_stays_second_order(runtime):
    """Dummer's time-corrected Verlet with a smoothly varying timestep stays second order."""
    errors = []
    for steps in (1000, 2000):
        system = particles_scene([[0.5, 0, 0]], [[0, math.sqrt(3.0), 0]], kernel="verlet",
                                 dt=2 * math.pi / steps)
        sim = Simulation(system, runtime=runtime)
        start = sim.positions[0].copy()
        weights = 1.0 + 0.5 * np.sin(2 * np.pi * 3 * np.arange(steps) / steps)
        for dt in 2 * math.pi * weights / weights.sum():  # still exactly one period
            sim.timestep = dt
            sim.step()
        errors.append(float(np.linalg.norm(sim.positions[0] - start)))
    assert abs(math.log2(errors[0] / errors[1]) - 2.0) < 0.15, errors


# -- energy and angular momentum -----------------------------------------------------


def test_explicit_euler_gains_energy_every_frame(runtime):
    sim = Simulation(kepler(0.0, "euler", 200), runtime=runtime)
    energies = [sim.energy()]
    for _ in range(10):
        sim.step()
        energies.append(sim.energy())
    assert np.all(np.diff(energies) > 0), energies


@pytest.mark.parametrize("kernel", ["verlet", "leapfrog"])
def test_symplectic_energy_error_is_bounded_over_100_orbits(runtime, kernel):
    steps = 500
    system = kepler(0.0, kernel, steps, orbits=100.0)  # 10 frames of 10 orbits each
    sim = Simulation(system, runtime=runtime)
    e0, l0 = sim.energy(), sim.angular_momentum()
    rel = []
    for _ in range(10):
        sim.step()
        rel.append(abs(sim.energy() / e0 - 1.0))
        np.testing.assert_allclose(sim.angular_momentum(), l0, rtol=1e-10, atol=1e-12)
    assert max(rel) < 1e-4, rel
    # Bounded, not growing: the last tenth is no worse than the first, give or take.
    assert rel[-1] < 2 * max(rel[:2]) + 1e-12, rel


# -- stability limit -----------------------------------------------------------------

#: A linear spring: a normal force of strength -1 and falloff exponent -1 pulls with
#: (d + 1) toward its point, ~ omega^2 d with omega = 1 far from it; no cutoff.
SPRING = Force("normal", strength=-1.0, falloff=Falloff(-1.0, 0.0, 1e30))


@pytest.mark.parametrize(("omega_dt", "stable"), [(1.9, True), (2.1, False)])
def test_verlet_stability_limit(runtime, tmp_path, omega_dt, stable):
    system = particles_scene([[1000.0, 0, 0]], [[0, 0, 0]], forces=(SPRING,), dt=omega_dt,
                             precision="float32",
                             render=Render(resolution=(16, 16), center=(0, 0), width=1e4))
    sim = Simulation(system, runtime=runtime)
    out = tmp_path / "frames"
    if stable:
        sim.run(200, out)
        assert np.abs(sim.positions).max() < 5000
        assert len(list(out.glob("frame_*.png"))) == 200
        return
    with pytest.raises(SimulationError, match="blew up"):
        sim.run(200, out)
    written = sorted(out.glob("frame_*.png"))
    # Frames before the blow-up are complete; none was written from the broken state,
    # and no checkpoint was saved from it either.
    from particles.checkpoint import CHECKPOINT_NAME, read

    assert read(out / CHECKPOINT_NAME, arrays=False).frame <= len(written)
    assert 10 < len(written) < 200
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in written)
    assert sim.frame == len(written) + 1


# -- time reversibility ----------------------------------------------------------------


def cluster(rng, n=12, kernel="verlet", precision="float64", dt=0.01):
    pos = rng.normal(0, 0.5, (n, 3))
    vel = rng.normal(0, 0.2, (n, 3))
    mass = np.full(n, 1.0 / GRAVITATIONAL_CONSTANT / n)
    return particles_scene(pos, vel, mass, forces=(Force("nbody",
                           softening=Softening("plummer", 0.2)),), kernel=kernel, dt=dt,
                           substeps=100, precision=precision)


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("kernel", ["verlet", "leapfrog", "euler"])
def test_time_reversibility(runtime, seed, kernel, precision):
    rng = np.random.default_rng(seed)
    system = cluster(rng, kernel=kernel, precision=precision)
    sim = Simulation(system, runtime=runtime)
    start = sim.positions
    sim.step(5)  # 500 steps
    travelled = np.abs(sim.positions - start).max()
    sim.reverse()
    sim.step(5)
    error = np.abs(sim.positions - start).max()
    # Exactly reversible in exact arithmetic; the round-off of 500 steps each way is
    # amplified by the cluster's chaotic divergence, by how much depends on the draw
    # (measured up to 14 x steps x machine epsilon for Verlet over random clusters):
    # bound by 100 x steps x epsilon, which Euler (irreversible) misses by 80x or more.
    eps = np.finfo(np.float32 if precision == "float32" else np.float64).eps
    bound = 100 * 500 * eps * max(1.0, np.abs(start).max())
    assert travelled > 0.1, f"seed {seed}"
    if kernel == "euler":
        assert error > 10 * bound, f"seed {seed}: Euler returned ({error:.3g})"
    else:
        assert error < bound, f"seed {seed}: {kernel} missed by {error:.3g} > {bound:.3g}"


# -- singular configurations, sizes, canaries ------------------------------------------

CANARY = np.float32(-12345.678)


def _fill_canaries(sim) -> dict[str, np.ndarray]:
    """Write a pattern into every slot past the count, for every buffer; return it."""
    s, q = sim.state.buffers, sim.runtime.queue
    seen = {}
    for name, size in s.item_bytes.items():
        buf = getattr(s, name)
        total = s.capacity * size
        data = np.full(total // 4, CANARY, np.float32).view(np.uint8)
        used = sim.count * size
        current = np.empty(total, np.uint8)
        cl.enqueue_copy(q, current, buf)
        current[used:] = data[used:]
        cl.enqueue_copy(q, buf, current)
        seen[name] = current[used:].copy()
    q.finish()
    return seen


def _check_canaries(sim, seen) -> None:
    s, q = sim.state.buffers, sim.runtime.queue
    for name, tail in seen.items():
        total = s.capacity * s.item_bytes[name]
        current = np.empty(total, np.uint8)
        cl.enqueue_copy(q, current, getattr(s, name))
        np.testing.assert_array_equal(current[total - len(tail):], tail, err_msg=name)


@pytest.mark.parametrize("kernel", INTEGRATORS)
@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 127, 129])
def test_sizes_stay_finite_and_in_bounds(runtime, seed, kernel, n):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (n, 3))
    pos[: min(n, 2)] = 0.0  # on the well, and coincident with each other
    forces = (UNIT_WELL, Force("nbody", softening=NEWTON),
              Force("normal", falloff=Falloff(2.0), position=(0.0, 0.0, 0.0)))
    system = particles_scene(pos, np.zeros((n, 3)), np.full(n, 1e9), forces, kernel, dt=1e-3)
    sim = Simulation(system, runtime=runtime)
    seen = _fill_canaries(sim)
    sim.step(3)
    assert np.isfinite(sim.positions).all() and sim.positions.shape == (n, 3)
    sim.check()
    _check_canaries(sim, seen)


@pytest.mark.parametrize("kernel", INTEGRATORS)
def test_particles_emitted_on_a_well_stay_finite(runtime, kernel):
    system = System(forces=(UNIT_WELL, Force("gravity", mass=1e11)),
                    emitters=(Emitter(birth_rate=5, lifetime=4, initial_velocity=0.0),),
                    integration=Integration(kernel, 0.01, 2))
    sim = Simulation(system, runtime=runtime)
    sim.step(10)
    assert np.isfinite(sim.positions).all() and sim.live_count == 20
    np.testing.assert_array_equal(sim.positions, 0.0)  # no force at the well's own point


# -- extreme magnitudes ------------------------------------------------------------------


def test_extreme_masses_stay_finite(runtime, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 1, (100, 3))
    mass = np.where(rng.random(100) < 0.5, 1e11, 1e-30)
    system = particles_scene(pos, np.zeros((100, 3)), mass, (Force("nbody"),),
                             precision="float32", dt=0.005)
    sim = Simulation(system, runtime=runtime)
    sim.step(5)
    assert np.isfinite(sim.positions).all()
    sim.check()


@pytest.mark.parametrize("offset", [1e3, 1e5])
def test_offset_scene_matches_or_warns(runtime, seed, offset):
    """Shifting a scene far from the origin keeps its dynamics in float32 up to float32
    spacing; where that spacing is too coarse the simulator warns, and float64 is fine."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-0.5, 0.5, (50, 3))
    vel = rng.normal(0, 0.1, (50, 3))
    shift = np.array([offset, -offset, offset])
    results = {}
    for precision in ("float32", "float64"):
        well = Force("gravity", mass=1e10)
        base = particles_scene(pos, vel, forces=(well,), dt=0.01, precision=precision)
        moved_well = Force("gravity", mass=1e10, position=tuple(shift))
        far = particles_scene(pos + shift, vel, forces=(moved_well,), dt=0.01,
                              precision=precision)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            a, b = Simulation(base, runtime=runtime), Simulation(far, runtime=runtime)
        warned = any(issubclass(w.category, PrecisionWarning) for w in caught)
        a.step(20)
        b.step(20)
        results[precision] = (np.abs((b.positions - shift) - a.positions).max(), warned)
    err32, warned32 = results["float32"]
    err64, warned64 = results["float64"]
    assert not warned64 and err64 < 1e-9
    # float32 either follows the unshifted run up to its spacing there, or warns.
    spacing = float(np.spacing(np.float32(offset)))
    assert warned32 or err32 < 20 * spacing, f"seed {seed}: {err32:.3g}"
    if offset >= 1e5:
        assert warned32


def test_overflowing_distances_are_a_clear_error_in_float32(runtime):
    system = particles_scene([[1e20, 0, 0], [0.5, 0.5, 0.5]], np.zeros((2, 3)),
                             forces=(Force("gravity", mass=1e10),), precision="float32")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PrecisionWarning)
        sim = Simulation(system, runtime=runtime)
    sim.step(2)
    assert np.isfinite(sim.positions).all()
    with pytest.raises(SimulationError, match="beyond"):
        sim.render()


# -- order independence and determinism ------------------------------------------------


def test_shuffling_changes_nbody_forces_only_at_round_off(runtime, seed):
    rng = np.random.default_rng(seed)
    n = 700
    pos = rng.uniform(0, 1, (n, 3))
    mass = rng.uniform(0, 5e7, n)
    perm = rng.permutation(n)
    accels = []
    for order in (np.arange(n), perm):
        system = particles_scene(pos[order], np.zeros((n, 3)), mass[order], (Force("nbody"),),
                                 precision="float32")
        accels.append(Simulation(system, runtime=runtime).accelerations())
    a, b = accels[0][perm], accels[1]
    scale = np.abs(a).max()
    assert np.abs(a - b).max() <= 1e-5 * scale, f"seed {seed}"


@pytest.mark.parametrize("kernel", INTEGRATORS)
def test_same_seed_same_frames(runtime, kernel):
    system = System(initial_particles=InitialParticles(count=300),
                    forces=(Force("nbody", noise=0.0), Force("gravity", mass=1e10, noise=0.3)),
                    emitters=(Emitter(birth_rate=7, lifetime=5, initial_velocity=0.3),),
                    integration=Integration(kernel, 0.01, 2), seed=11,
                    render=Render(resolution=(64, 48)))
    runs = []
    for _ in range(2):
        sim = Simulation(system, runtime=runtime)
        sim.step(6)
        runs.append((sim.positions, sim.render()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_float64_on_a_device_without_fp64_is_a_clear_error(runtime, monkeypatch):
    from particles.errors import SceneError
    from particles.runtime import Runtime

    monkeypatch.setattr(Runtime, "has_fp64", property(lambda self: False))
    system = kepler(0.0, "verlet", 100)  # float64
    with pytest.raises(SceneError, match=r"integration\.precision: float64 is not supported"):
        Simulation(system, runtime=runtime)
