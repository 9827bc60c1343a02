"""Colliders: against their NumPy reference, and as the physics they claim.

Paths are tested, not ends: particles fast enough to cross a collider many times over in
one step never end a step on the wrong side, for every shape, side, action, integrator
and several timesteps; a bounce reflects the normal velocity scaled by ``bounce`` and
keeps ``1 - friction`` of the tangential one (position Verlet's previous position
follows); ``stick`` stops at the contact; ``kill`` frees slots that births reuse; a scene
without colliders compiles and launches nothing for them.
"""

from __future__ import annotations

import numpy as np
import pytest

import particles
from particles import colliders
from particles.engine.build import plan_frame
from particles.scene.model import (
    Collider,
    Emitter,
    ExplicitParticle,
    Force,
    InitialParticles,
    Integration,
    System,
)
from particles.simulation import Simulation

INTEGRATORS = ["verlet", "euler", "symplectic-euler", "leapfrog", "rk4"]

COLLIDERS = {
    "plane": Collider("plane", point=(0.1, -0.2, 0.0), normal=(0.3, 1.0, -0.2), bounce=0.7,
                      friction=0.2),
    "sphere": Collider("sphere", center=(0.0, 0.0, 0.0), radius=0.5, bounce=0.6, friction=0.1),
    "sphere-inside": Collider("sphere", center=(0.1, 0.0, 0.0), radius=1.2, inside=True,
                              bounce=0.9),
    "box-inside": Collider("box", min=(-1.0, -0.8, -1.2), max=(1.1, 1.0, 0.9), bounce=0.5,
                           friction=0.3),
    "box": Collider("box", min=(-0.4, -0.3, -0.5), max=(0.3, 0.5, 0.4), inside=False,
                    bounce=0.8),
}


def toward(rng, pos, collider) -> np.ndarray:
    """Fast velocities, aimed through the small shapes particles stay out of (random
    elsewhere: walls around the particles are hit anyway)."""
    if collider.shape == "sphere" and not collider.inside:
        target = np.asarray(collider.center)
    elif collider.shape == "box" and not collider.inside:
        target = (np.asarray(collider.min) + np.asarray(collider.max)) / 2
    else:
        return rng.normal(0, 150, pos.shape)
    return (target - pos) * rng.uniform(50, 200, (len(pos), 1)) + rng.normal(0, 10, pos.shape)


def allowed_points(rng, n, collider) -> np.ndarray:
    """Points on the allowed side of ``collider`` (and inside the 3-unit cube)."""
    out = []
    while sum(len(x) for x in out) < n:
        p = rng.uniform(-1.5, 1.5, (4 * n, 3))
        out.append(p[colliders.signed_distance(p, collider) > 1e-3])
    return np.concatenate(out)[:n]


def scene(pos, vel, found, kernel="euler", dt=0.01, precision="float64", forces=()):
    return System(
        initial_particles=InitialParticles(particles=tuple(
            ExplicitParticle(tuple(p), tuple(v)) for p, v in zip(pos, vel, strict=True))),
        forces=tuple(forces), colliders=tuple(found),
        integration=Integration(kernel=kernel, timestep=dt, precision=precision))


@pytest.mark.parametrize("action", colliders.ACTIONS)
@pytest.mark.parametrize("name", sorted(COLLIDERS))
def test_one_step_matches_numpy(runtime, seed, name, action):
    """Euler without forces moves p by v dt: the kernel's contacts and responses are then
    exactly the reference's, up to float64 rounding."""
    if not runtime.has_fp64:
        pytest.skip("the comparison is in float64")
    rng = np.random.default_rng(seed)
    collider = Collider(**{**COLLIDERS[name].__dict__, "action": action})
    pos = allowed_points(rng, 500, collider)
    vel = toward(rng, pos, collider)  # up to several units in one 0.01 step
    dt = 0.01
    sim = Simulation(scene(pos, vel, [collider], dt=dt), runtime=runtime)
    sim.step()
    want_p, want_v, killed = colliders.collide(pos, pos + vel * dt, vel, [collider])
    assert killed.any() == (action == "kill")
    alive = sim.alive_mask
    np.testing.assert_array_equal(alive, ~killed)
    got_p = sim.download("particle_pos")[:, :3]
    got_v = sim.download("particle_vel")[:, :3]
    scale = np.abs(want_p).max() + 1
    np.testing.assert_allclose(got_p, want_p, rtol=0, atol=1e-9 * scale, err_msg=f"seed {seed}")
    np.testing.assert_allclose(got_v, want_v, rtol=0, atol=1e-9 * np.abs(vel).max(),
                               err_msg=f"seed {seed}")
    hit = np.abs(want_p - (pos + vel * dt)).max(axis=1) > 0
    assert hit.mean() > 0.2, "the test must make particles collide"


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("kernel", INTEGRATORS)
@pytest.mark.parametrize("name", sorted(COLLIDERS))
def test_no_particle_ever_ends_a_step_on_the_wrong_side(runtime, seed, name, kernel,
                                                        precision):
    if precision == "float64" and not runtime.has_fp64:
        pytest.skip("no float64 on this device")
    rng = np.random.default_rng(seed)
    collider = COLLIDERS[name]
    pos = allowed_points(rng, 300, collider)
    vel = toward(rng, pos, collider)
    pull = Force("harmonic", strength=30.0, position=(0.2, 0.3, -0.1))  # back at it, fast
    for dt in (0.001, 0.01, 0.05):
        sim = Simulation(scene(pos, vel, [collider], kernel, dt, precision, [pull]),
                         runtime=runtime)
        for frame in range(15):
            sim.step()
            side = colliders.signed_distance(sim.positions, collider)
            assert side.min() >= 0, (f"seed {seed}, dt {dt}, frame {frame}: "
                                     f"{side.min():.3g} on the wrong side")
            assert np.isfinite(sim.positions).all()


@pytest.mark.parametrize("kernel", INTEGRATORS)
@pytest.mark.parametrize("name", ["sphere", "box"])
def test_a_path_through_an_obstacle_bounces_off_it(runtime, seed, name, kernel):
    """A particle fast enough to cross a ball or a box within one step, both ends of its
    path outside, meets it all the same: aimed head-on (a sphere's centre; a box along x),
    it ends the step in front of the obstacle, moving back, never behind it."""
    rng = np.random.default_rng(seed)
    collider = COLLIDERS[name]
    n = 200
    if name == "sphere":
        centre, r = np.asarray(collider.center), collider.radius
        direction = rng.normal(size=(n, 3))
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        pos = centre - direction * rng.uniform(1.05 * r, 1.5 * r, (n, 1))
        gap = np.linalg.norm(pos - centre, axis=1) - r
    else:
        lo, hi = np.asarray(collider.min), np.asarray(collider.max)
        pos = rng.uniform(lo, hi, (n, 3))
        pos[:, 0] = lo[0] - rng.uniform(0.02, 0.2, n)
        direction = np.tile([1.0, 0.0, 0.0], (n, 1))
        gap = lo[0] - pos[:, 0]
    dt = 0.01
    # Each step carries it the gap, through the obstacle and as far again beyond.
    across = 2 * r if name == "sphere" else hi[0] - lo[0]
    speed = (gap + across + rng.uniform(0.05, 0.3, n)) / dt
    vel = direction * speed[:, None]
    sim = Simulation(scene(pos, vel, [collider], kernel, dt, "float32"), runtime=runtime)
    sim.step()
    end = sim.positions
    if name == "sphere":
        ahead = ((end - centre) * direction).sum(axis=1)
        assert ahead.max() < 0, f"seed {seed}: {int((ahead >= 0).sum())} went through the ball"
    else:
        behind = int((end[:, 0] > lo[0]).sum())
        assert behind == 0, f"seed {seed}: {behind} went through the box"
    if kernel != "verlet":  # Verlet's velocity is a difference of positions, checked above
        v = sim.download("particle_vel")[:, :3]
        assert ((v * direction).sum(axis=1) < 0).all(), f"seed {seed}: not moving back"
    assert colliders.signed_distance(end, collider).min() >= 0


@pytest.mark.parametrize("kernel", INTEGRATORS)
def test_bounce_and_friction_are_as_stated(runtime, kernel):
    """A particle crossing the ground plane: its normal velocity comes back times bounce,
    its tangential one times 1 - friction; no force, so every integrator moves p by v dt
    (position Verlet's velocity estimate included)."""
    ground = Collider("plane", point=(0, 0, 0), normal=(0, 1, 0), bounce=0.6, friction=0.25)
    pos = np.array([[0.0, 0.05, 0.0]])
    vel = np.array([[2.0, -10.0, -1.0]])
    sim = Simulation(scene(pos, vel, [ground], kernel, 0.01), runtime=runtime)
    sim.step()
    got = sim.velocities[0]
    np.testing.assert_allclose(got, [2.0 * 0.75, 10.0 * 0.6, -1.0 * 0.75], rtol=1e-9)
    # The contact at t = 0.5 of the step; the rest of the path reflected the same way.
    np.testing.assert_allclose(sim.positions[0, 1], 0.05 * 0.6, rtol=1e-9)
    np.testing.assert_allclose(sim.positions[0, [0, 2]],
                               [0.01 + 0.01 * 0.75, -0.005 - 0.005 * 0.75], rtol=1e-9)


def test_stick_stops_at_the_contact(runtime):
    ground = Collider("plane", point=(0, 0, 0), normal=(0, 1, 0), action="stick")
    sim = Simulation(scene(np.array([[0.0, 0.05, 0.0]]), np.array([[2.0, -10.0, 0.0]]),
                           [ground], "euler", 0.01), runtime=runtime)
    sim.step()
    np.testing.assert_allclose(sim.positions[0], [0.01, 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(sim.velocities[0], [0.0, 0.0, 0.0])


def test_kill_frees_slots_that_births_reuse(runtime):
    """A fountain into a kill plane: particles die on the device, the host learns of it
    by a readback of the frame's kills, and later births take the slots."""
    floor = Collider("plane", point=(0, -0.5, 0), normal=(0, 1, 0), action="kill")
    jet = Emitter(birth_rate=40, initial_velocity=30.0, emission_angle_start=4.6,
                  emission_angle_end=4.8)  # straight down: through the floor in a frame
    system = System(emitters=(jet,), colliders=(floor,),
                    integration=Integration(timestep=0.01))
    sim = Simulation(system, runtime=runtime)
    for _ in range(60):
        sim.step()
        assert sim.live_count <= 80  # this frame's births and the last frame's at most
    assert sim.count <= 3 * 40, "dead slots must be reused, not new ones taken"
    plan = sim.plan
    assert any("collider kills" in t.what for t in plan.transfers)


def test_scenes_without_colliders_compile_and_copy_nothing_for_them():
    plain = System(initial_particles=InitialParticles(count=10))
    plan = plan_frame(plain)
    assert not any(k.startswith("COLLIDER") for p in plan.programs for k in p.defines)
    assert not any("collider" in t.what for t in plan.transfers)
    bouncing = System(initial_particles=InitialParticles(count=10),
                      colliders=(Collider("plane"),))
    plan = plan_frame(bouncing)
    defines = plan.source_defines("integrators/verlet.cl")
    assert defines["COLLIDERS"] == 1 and defines["COLLIDER_SHAPE_0"] == 0
    assert not any("collider" in t.what for t in plan.transfers)  # no kills: no readback
    assert plan.kernels == plan_frame(plain).kernels  # no launch of its own


@pytest.mark.parametrize(("text", "json_path"), [
    ('{"colliders": [{"shape": "plane", "normal": [0, 0, 0]}]}', "colliders[0].normal"),
    ('{"colliders": [{"shape": "sphere", "radius": -1}]}', "colliders[0].radius"),
    ('{"colliders": [{"shape": "box", "min": [0, 0, 3], "max": [1, 1, 1]}]}',
     "colliders[0].min[2]"),
    ('{"colliders": [{"shape": "cylinder"}]}', "colliders[0].shape"),
    ('{"colliders": [{"shape": "plane", "action": "vanish"}]}', "colliders[0].action"),
    ('{"colliders": [{"shape": "plane", "bounce": 1.5}]}', "colliders[0].bounce"),
    ('{"colliders": [{"shape": "plane", "inside": true}]}', "colliders[0].inside"),
    ('{"colliders": [{"shape": "sphere", "normal": [0, 1, 0]}]}', "colliders[0].normal"),
    ('{"colliders": [{"radius": 1}]}', "colliders[0].shape"),
])
def test_bad_colliders_are_refused_where_they_are(text, json_path):
    with pytest.raises(particles.SceneError) as info:
        particles.loads(text, "c.psys")
    assert info.value.json_path == json_path, str(info.value)


def test_the_format_reference_documents_every_shape_action_and_key():
    """docs/psys-format.md's colliders section names what the shape table holds."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "psys-format.md").read_text()
    section = text.split("## `colliders[i]`")[1].split("\n## ")[0]
    for name, shape in colliders.SHAPES.items():
        assert f"| `{name}` |" in section, name
        for key in shape.keys:
            assert f"`{key}`" in section, (name, key)
    for key in ("bounce", "friction", "action", "inside", *colliders.ACTIONS):
        assert f"`{key}`" in section or f'`"{key}"`' in section, key
