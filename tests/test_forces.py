"""The effects an artist reaches for, as physics: vortex, harmonic, drag, turbulence, falloff.

Each force kind is compared with its NumPy reference in tests/test_kernels.py (every
sample the registry declares); here every point kind meets every falloff shape, and the
claims the formulas make are tested as such: curl noise has no divergence (measured by
differences of sampled accelerations, against its own gradient and against a plain
noise field that has one), evolves with ``flow`` and is the same field for the same
seed; a vortex only swirls; drag only brakes; a spring pulls back.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import particles
from particles.forces import POINT, kinds
from particles.forces import turbulence as turbulence_kind
from particles.reference import physics as ref
from particles.scene.model import (
    ExplicitParticle,
    Falloff,
    Force,
    InitialParticles,
    Integration,
    System,
)
from particles.simulation import Simulation

#: float64 runs agree to summation order and libm; float32 to a few ulps of |a| ~ 1.
TOL = {"float32": 2e-5, "float64": 1e-11}


def scene(pos, vel, forces, precision="float64", dt=0.01, seed=0) -> System:
    return System(
        initial_particles=InitialParticles(particles=tuple(
            ExplicitParticle(tuple(p), tuple(v)) for p, v in zip(pos, vel, strict=True))),
        forces=tuple(forces), integration=Integration(timestep=dt, precision=precision),
        seed=seed)


def device_accel(runtime, pos, vel, forces, precision="float64", dt=0.01, seed=0, steps=0):
    """a(p) by the scene's own kernels (the verlet acceleration kernel), after ``steps``."""
    sim = Simulation(scene(pos, vel, forces, precision, dt, seed), runtime=runtime)
    if steps:
        sim.step(steps)
    return sim, sim.accelerations()


POINT_KINDS = sorted(k.name for k in kinds().values() if k.role == POINT)


@pytest.mark.parametrize("shape", ["sphere", "tube", "plane"])
@pytest.mark.parametrize("name", POINT_KINDS)
def test_every_point_kind_with_every_falloff_shape_matches_numpy(runtime, seed, name, shape):
    rng = np.random.default_rng(seed)
    force = next(iter(kinds()[name].samples(rng).values()))
    force = dataclasses.replace(force, position=tuple(rng.uniform(-0.5, 0.5, 3)),
                                axis=tuple(rng.normal(size=3)),
                                falloff=Falloff(float(rng.integers(0, 3)), 0.05, 0.9, shape))
    pos = rng.uniform(-1, 1, (300, 3))
    vel = rng.normal(0, 0.5, (300, 3))
    sim, got = device_accel(runtime, pos, vel, [force])
    # The acceleration kernel sees Verlet's velocity estimate (p - p_prev) / dt_prev.
    prev = sim.download("particle_prev_pos")[:, :3]
    want = ref.total_accel(sim.system, pos, (pos - prev) / sim.timestep, np.ones(len(pos)))
    scale = max(1.0, float(np.abs(want).max()))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-11 * scale, err_msg=f"seed {seed}")
    assert (want == 0).all(axis=1).any() and not (want == 0).all(), "the range must cut"


def _divergence(runtime, force, points, h):
    """div a at ``points`` by central differences of the device's accelerations, and the
    size of a's Jacobian there (its Frobenius norm)."""
    offsets = np.concatenate([np.zeros((1, 3)), np.eye(3) * h, -np.eye(3) * h])
    probes = (points[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
    _, a = device_accel(runtime, probes, np.zeros_like(probes), [force])
    a = a.reshape(len(points), 7, 3)
    jac = (a[:, 1:4, :] - a[:, 4:7, :]) / (2 * h)  # [point, derivative j, component i]
    div = jac[:, 0, 0] + jac[:, 1, 1] + jac[:, 2, 2]
    return div, np.sqrt((jac**2).sum(axis=(1, 2)))


def test_turbulence_has_no_divergence_and_plain_noise_has(runtime, seed):
    if not runtime.has_fp64:
        pytest.skip("differences of float32 accelerations are too coarse here")
    rng = np.random.default_rng(seed)
    force = Force("turbulence", size=0.7, octaves=2)
    points = rng.uniform(-2, 2, (64, 3))
    div, jac = _divergence(runtime, force, points, 1e-5)
    assert np.median(jac) > 0.1, "the field must vary"
    assert np.abs(div).max() < 1e-6 * np.median(jac), (np.abs(div).max(), np.median(jac))
    # The same noise, not curled (the gradient of Psi_x), is no such field.
    grad = turbulence_kind.psi_gradients(points, 1 / 0.7, 0.0, 2, 0.0, 0)[0]
    lap = np.zeros(len(points))
    for j in range(3):
        e = np.eye(3)[j] * 1e-5
        up = turbulence_kind.psi_gradients(points + e, 1 / 0.7, 0.0, 2, 0.0, 0)[0][:, j]
        down = turbulence_kind.psi_gradients(points - e, 1 / 0.7, 0.0, 2, 0.0, 0)[0][:, j]
        lap += (up - down) / 2e-5
    assert np.median(np.abs(lap)) > 0.1 * np.median(np.abs(grad))


def test_turbulence_evolves_with_flow_and_is_one_field_per_seed(runtime, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (200, 3))
    still = np.zeros_like(pos)
    flowing = Force("turbulence", size=0.5, flow=3.0)
    frozen = Force("turbulence", size=0.5)
    # After 20 steps of 0.01 the field has moved on by tau = 0.6, as the reference says.
    sim, later = device_accel(runtime, pos, still, [flowing], seed=seed % 1000, steps=20)
    want = turbulence_kind.accel(sim.positions, still, flowing, time=sim.time, seed=sim.seed)
    np.testing.assert_allclose(later, want, rtol=0, atol=1e-10)
    _, start = device_accel(runtime, sim.positions, still, [flowing], seed=seed % 1000)
    assert np.abs(later - start).max() > 0.05
    sim2, frozen_later = device_accel(runtime, pos, still, [frozen], steps=20)
    _, frozen_start = device_accel(runtime, sim2.positions, still, [frozen])
    np.testing.assert_array_equal(frozen_later, frozen_start)
    # One field per seed: the same seed again is the same field, another is another.
    _, a = device_accel(runtime, pos, still, [frozen], seed=7)
    _, b = device_accel(runtime, pos, still, [frozen], seed=7)
    _, c = device_accel(runtime, pos, still, [frozen], seed=2**40 + 7)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.05


def test_a_vortex_swirls_around_its_axis_and_nothing_else(runtime, seed):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    unit = axis / np.linalg.norm(axis)
    centre = rng.uniform(-0.5, 0.5, 3)
    force = Force("vortex", strength=2.0, axis=tuple(axis), position=tuple(centre))
    pos = rng.uniform(-1, 1, (300, 3))
    pos[0] = centre + 0.7 * unit  # on the axis: no swirl
    _, a = device_accel(runtime, pos, np.zeros_like(pos), [force])
    r = pos - centre
    perp = r - (r @ unit)[:, None] * unit
    assert np.abs(a[0]).max() == 0
    np.testing.assert_allclose(a @ unit, 0, atol=1e-12)  # in the plane normal to the axis
    np.testing.assert_allclose((a * perp).sum(axis=1), 0, atol=1e-12)  # tangential
    np.testing.assert_allclose(np.linalg.norm(a[1:], axis=1), 2.0, rtol=1e-12)
    # Counter-clockwise seen from the axis' tip: a . (axis x r_perp) > 0.
    assert (np.einsum("ij,ij->i", a[1:], np.cross(unit, perp[1:])) > 0).all()


def test_drag_only_brakes_and_a_spring_pulls_back(runtime, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (200, 3))
    vel = rng.normal(0, 1, (200, 3))
    drag = Force("drag", linear=0.5, quadratic=0.3)
    sim = Simulation(scene(pos, vel, [drag], dt=0.001), runtime=runtime)
    speed0 = np.linalg.norm(sim.velocities, axis=1)
    sim.step(50)
    speed1 = np.linalg.norm(sim.velocities, axis=1)
    assert (speed1 < speed0).all()
    spring = Force("harmonic", strength=4.0, damping=0.0, position=(0.2, 0.0, 0.0))
    sim = Simulation(scene(pos, np.zeros_like(pos), [spring], dt=0.002), runtime=runtime)
    e0 = sim.energy()
    sim.step(500)  # about a third of a period
    assert abs(sim.energy() / e0 - 1) < 1e-4  # conservative without damping
    damped = dataclasses.replace(spring, damping=1.0)
    sim = Simulation(scene(pos, np.zeros_like(pos), [damped], dt=0.002), runtime=runtime)
    with pytest.raises(particles.SceneError, match="potential"):
        sim.energy()


@pytest.mark.parametrize(("text", "json_path"), [
    ('{"forces": [{"kernel": "vortex", "axis": [0, 0, 0]}]}', "forces[0].axis"),
    ('{"forces": [{"kernel": "gravity", "axis": [0, 1]}]}', "forces[0].axis"),
    ('{"forces": [{"kernel": "turbulence", "size": 0}]}', "forces[0].size"),
    ('{"forces": [{"kernel": "turbulence", "octaves": 9}]}', "forces[0].octaves"),
    ('{"forces": [{"kernel": "turbulence", "flow": -1}]}', "forces[0].flow"),
    ('{"forces": [{"kernel": "harmonic", "damping": -0.5}]}', "forces[0].damping"),
    ('{"forces": [{"kernel": "drag", "quadratic": -1}]}', "forces[0].quadratic"),
    ('{"forces": [{"kernel": "drag", "falloff": {"shape": "cone"}}]}',
     "forces[0].falloff.shape"),
    ('{"forces": [{"kernel": "vortex", "falloff": {"min": 3, "max": 1}}]}',
     "forces[0].falloff.min"),
    ('{"forces": [{"kernel": "nbody", "axis": [0, 0, 1]}]}', "forces[0].axis"),
])
def test_bad_new_keys_are_refused_where_they_are(text, json_path):
    with pytest.raises(particles.SceneError) as info:
        particles.loads(text, "fx.psys")
    assert info.value.json_path == json_path, str(info.value)
    assert str(info.value).startswith(f"fx.psys: {json_path}: ")
