"""The emitter manager: capacity growth, slot reuse, lifetimes, births on the device."""

from __future__ import annotations

import math

import numpy as np
import pytest

from particles.emitters import EmitterManager, SlotAllocator
from particles.scene.model import Emitter, Force, InitialParticles, Integration, System
from particles.simulation import Simulation


def test_capacity_grows_geometrically_not_per_frame():
    slots = SlotAllocator(initial_count=0, capacity=64)
    for _ in range(2000):
        slots.allocate(np.full(37, -1, np.int32))
        assert slots.capacity >= slots.count
    assert slots.count == 2000 * 37
    # Doubling from 64 to 74,000 slots takes about log2(74000 / 64) ~ 10 growths.
    assert slots.grow_events <= math.ceil(math.log2(2000 * 37 / 64)) + 1


def test_dead_slots_are_reused_lowest_first():
    slots = SlotAllocator(initial_count=0, capacity=64)
    first = slots.allocate(np.array([3, 5, 3, -1], np.int32))  # deaths at frames 3, 5, 3, never
    np.testing.assert_array_equal(first, [0, 1, 2, 3])
    slots.release(2)
    assert slots.allocate(np.array([-1], np.int32)).tolist() == [4]  # nobody dead yet
    slots.release(3)
    assert slots.allocate(np.array([9, 9, 9], np.int32)).tolist() == [0, 2, 5]
    slots.release(5)
    assert slots.allocate(np.array([9], np.int32)).tolist() == [1]
    assert slots.count == 6
    alive = slots.alive_mask(5)
    assert alive.tolist() == [True, True, True, True, True, True]
    assert slots.alive_mask(9).tolist() == [False, False, False, True, True, False]


@pytest.mark.parametrize("second_death", [9, 20])
def test_a_killed_particles_first_death_never_frees_its_slot_again(second_death):
    """A kill collider frees a slot early; the particle's own death, still queued, must
    not free the slot again later, while a newborn lives there (two particles then
    shared one slot), whether the newborn dies at another frame or at that same one."""
    slots = SlotAllocator(initial_count=0, capacity=64)
    (first,) = slots.allocate(np.array([9], np.int32))
    slots.kill(np.array([first]), 3)
    slots.release(3)
    (second,) = slots.allocate(np.array([second_death], np.int32))
    assert second == first
    slots.release(9)
    if second_death == 9:  # freed once: by its own (identical) entry
        assert sorted(slots._free) == [first]
        (third,) = slots.allocate(np.array([-1], np.int32))
        (fourth,) = slots.allocate(np.array([-1], np.int32))
        assert third == first and fourth != first
    else:  # the newborn lives on: its slot stays taken
        assert slots._free == []
        assert slots.allocate(np.array([-1], np.int32))[0] != first
        slots.release(20)
        assert slots._free == [first]


def test_fractional_birth_rates_accumulate():
    manager = EmitterManager((Emitter(birth_rate=0.25),), 1, 0)
    born = [len(manager.births(f)) for f in range(40)]
    assert sum(born) == 10
    assert set(born) <= {0, 1}


def test_births_are_deterministic_for_a_seed():
    emitter = Emitter(birth_rate=7.5, birth_rate_noise=0.5, lifetime=20, lifetime_noise=5,
                      initial_velocity=1.0, initial_velocity_noise=0.5)
    runs = []
    for _ in range(2):
        m = EmitterManager((emitter,), 42, 0)
        runs.append([m.births(f) for f in range(30)])
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a.slots, b.slots)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        np.testing.assert_array_equal(a.death, b.death)


def test_emission_angles_and_speed_respected():
    emitter = Emitter(birth_rate=500, initial_velocity=2.0, emission_angle_start=0.5,
                      emission_angle_end=1.0, position=(1.0, 2.0, 3.0))
    births = EmitterManager((emitter,), 3, 0).births(0)
    assert len(births) == 500
    np.testing.assert_allclose(np.linalg.norm(births.velocity, axis=1), 2.0)
    angle = np.arctan2(births.velocity[:, 1], births.velocity[:, 0])
    assert angle.min() >= 0.5 and angle.max() <= 1.0
    np.testing.assert_array_equal(births.position, np.tile([1.0, 2.0, 3.0], (500, 1)))


@pytest.mark.parametrize("lifetime", [0, 1, 7])
def test_lifetime_on_device(runtime, lifetime):
    """Particles live exactly ``lifetime`` frames; the live count then stays steady."""
    system = System(emitters=(Emitter(birth_rate=10, lifetime=lifetime),))
    sim = Simulation(system, runtime=runtime)
    for frame in range(1, 20):
        sim.step()
        assert sim.live_count == 10 * min(frame, lifetime), frame
    # Reused slots keep the kernels' range at the steady population (one frame spare).
    assert sim.count <= 10 * (lifetime + 1)


def test_emitted_particles_start_at_emitter_and_fall_into_well(runtime):
    well = Force("gravity", mass=1e12, position=(1.0, 0.0, 0.0))
    system = System(forces=(well,), emitters=(Emitter(birth_rate=3, position=(0.0, 0.0, 0.0)),))
    sim = Simulation(system, runtime=runtime)
    sim.step()
    pos = sim.positions
    assert pos.shape == (3, 3)
    # Born at 1/3, 2/3 and 1 of the frame from rest, then advanced by the rest of it:
    # the earlier ones have moved a little toward +x, the last one is at the emitter.
    np.testing.assert_array_equal(pos[2], 0.0)
    assert 0 < pos[1, 0] < pos[0, 0] < 1e-3
    np.testing.assert_allclose(pos[:, 1:], 0.0, atol=1e-7)


def test_growth_keeps_existing_particles(runtime):
    """Buffers grow on the device with their contents: earlier particles keep moving."""
    system = System(initial_particles=InitialParticles(count=10),
                    emitters=(Emitter(birth_rate=400, initial_velocity=1.0),))
    sim = Simulation(system, runtime=runtime)
    capacity0 = sim.state.capacity
    before = None
    for _ in range(20):
        sim.step()
        if before is None:
            before = sim.positions[:10].copy()
    assert sim.state.capacity > capacity0
    assert sim.live_count == 10 + 20 * 400
    np.testing.assert_array_equal(sim.positions[:10], before)  # at rest, no forces
    speed = np.linalg.norm(sim.velocities[10:], axis=1)
    np.testing.assert_allclose(speed, 1.0, rtol=1e-3)


def test_upload_is_only_the_newborns(runtime):
    system = System(initial_particles=InitialParticles(count=5000),
                    emitters=(Emitter(birth_rate=20, lifetime=50),))
    sim = Simulation(system, runtime=runtime)
    start = sim.bytes_up
    sim.step(100)
    per_particle = (sim.bytes_up - start) / (100 * 20)
    assert per_particle == 40  # real4 position+mass, real4 previous position, (slot, death)
    assert sim.bytes_down == 0


# -- emitters as artists use them ------------------------------------------------------

from particles.scene.curves import Curve  # noqa: E402


def _births(emitter, frames=1, seed=0):
    manager = EmitterManager((emitter,), seed, 0)
    return [manager.births(f) for f in range(frames)]


def test_a_wrapping_arc_goes_through_two_pi():
    """An arc from 5.5 to 0.8 wraps: its directions cover [5.5, 2 pi) and [0, 0.8] in
    proportion to their lengths, nothing in between."""
    emitter = Emitter(birth_rate=20000, initial_velocity=1.0, emission_angle_start=5.5,
                      emission_angle_end=0.8)
    v = _births(emitter)[0].velocity
    angle = np.mod(np.arctan2(v[:, 1], v[:, 0]), 2 * np.pi)
    assert ((angle >= 5.5 - 1e-9) | (angle <= 0.8 + 1e-9)).all()
    high = (angle >= 5.5 - 1e-9).mean()
    expected = (2 * np.pi - 5.5) / (2 * np.pi - 5.5 + 0.8)
    assert abs(high - expected) < 4 * np.sqrt(expected * (1 - expected) / len(angle))


def _uniform_ok(u: np.ndarray) -> bool:
    """u should be uniform on [0, 1]: its mean, variance and deciles within 5 sigma."""
    n = len(u)
    counts = np.histogram(u, bins=10, range=(0, 1))[0]
    return (abs(u.mean() - 0.5) < 5 * np.sqrt(1 / 12 / n)
            and abs(u.var() - 1 / 12) < 5 * np.sqrt(1 / 180 / n)
            and np.all(np.abs(counts - n / 10) < 5 * np.sqrt(n / 10)))


@pytest.mark.parametrize("surface", [False, True])
def test_sphere_emitters_fill_the_ball_or_its_surface_uniformly(seed, surface):
    centre = np.array([0.5, -1.0, 2.0])
    e = Emitter(birth_rate=20000, shape="sphere", radius=0.7, surface=surface,
                position=tuple(centre))
    p = _births(e, seed=seed)[0].position - centre
    r = np.linalg.norm(p, axis=1)
    if surface:
        np.testing.assert_allclose(r, 0.7, rtol=1e-12)
    else:
        assert r.max() <= 0.7 and _uniform_ok((r / 0.7) ** 3), f"seed {seed}"
    # Directions uniform on the sphere: each coordinate of the unit vector uniform in [-1, 1].
    assert _uniform_ok((p[:, 2] / r + 1) / 2), f"seed {seed}"


def test_box_disc_and_line_emitters_are_uniform_on_their_shapes(seed):
    n = 20000
    box = _births(Emitter(birth_rate=n, shape="box", size=(2.0, 0.5, 0.0),
                          position=(1.0, 1.0, 1.0)), seed=seed)[0].position - 1.0
    assert np.all(np.abs(box) <= [1.0, 0.25, 0.0])
    assert _uniform_ok(box[:, 0] / 2 + 0.5) and _uniform_ok(box[:, 1] / 0.5 + 0.5)
    normal = np.array([1.0, 2.0, 2.0]) / 3.0
    disc = _births(Emitter(birth_rate=n, shape="disc", radius=1.5, normal=(1.0, 2.0, 2.0)),
                   seed=seed)[0].position
    np.testing.assert_allclose(disc @ normal, 0.0, atol=1e-12)  # in the disc's plane
    r = np.linalg.norm(disc, axis=1)
    assert r.max() <= 1.5 and _uniform_ok((r / 1.5) ** 2), f"seed {seed}"  # uniform area
    line = _births(Emitter(birth_rate=n, shape="line", end=(3.0, 0.0, 4.0)),
                   seed=seed)[0].position
    u = line[:, 0] / 3.0
    np.testing.assert_allclose(line, np.outer(u, [3.0, 0.0, 4.0]), atol=1e-12)  # on it
    assert _uniform_ok(u), f"seed {seed}"


def test_a_direction_cone_is_uniform_over_its_solid_angle(seed):
    e = Emitter(birth_rate=20000, initial_velocity=2.0, direction=(0.0, 3.0, 4.0), spread=0.6)
    v = _births(e, seed=seed)[0].velocity
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 2.0, rtol=1e-12)
    cos_theta = (v / 2.0) @ np.array([0.0, 0.6, 0.8])
    assert cos_theta.min() >= np.cos(0.6) - 1e-12
    assert _uniform_ok((1 - cos_theta) / (1 - np.cos(0.6))), f"seed {seed}"


def test_a_moving_emitter_leaves_an_even_trail_along_its_path():
    """At rest particles stay where they were born: a frame's newborns lie on the
    emitter's path at their birth times, evenly spaced through the frame."""
    path = Curve([(0, 0.0), (10, 5.0)], "linear")  # 0.5 a frame along x
    e = Emitter(birth_rate=8, position=(path, 0.0, 0.0))
    for frame, births in enumerate(_births(e, frames=6)):
        times = np.sort(births.birth_time)
        np.testing.assert_allclose(times, frame + np.arange(1, 9) / 8)
        np.testing.assert_allclose(np.sort(births.position[:, 0]), 0.5 * times)
        np.testing.assert_allclose(births.advance, frame + 1 - births.birth_time)


def test_newborns_are_advanced_by_the_rest_of_their_frame(runtime):
    """Fired along y at speed 2 with no force: after its frame each newborn is 2 * (time
    since its birth) above the emitter, the stream even across frames."""
    dt, substeps = 0.01, 2
    e = Emitter(birth_rate=4, initial_velocity=2.0, emission_angle_start=np.pi / 2,
                emission_angle_end=np.pi / 2)
    sim = Simulation(System(emitters=(e,), integration=Integration("euler", dt, substeps)),
                     runtime=runtime)
    sim.step(3)
    y = np.sort(sim.positions[:, 1])
    ages = np.sort(sim.ages)
    np.testing.assert_allclose(ages, np.arange(12) / 4)
    np.testing.assert_allclose(y, 2.0 * ages * dt * substeps, rtol=1e-5, atol=1e-7)


def test_bursts_come_at_their_frames_frame_zero_included(runtime):
    e = Emitter(bursts=((0, 5), (3, 40)), lifetime=2)
    sim = Simulation(System(emitters=(e,)), runtime=runtime)
    counts = [sim.live_count]
    for _ in range(6):
        sim.step()
        counts.append(sim.live_count)
    # Lifetime 2: seen at the burst's frame and the next one.
    assert counts == [5, 5, 0, 40, 40, 0, 0]


def test_each_emitter_has_its_own_random_stream(runtime, seed):
    a = Emitter(birth_rate=30, birth_rate_noise=0.3, initial_velocity=1.0,
                initial_velocity_noise=0.5, lifetime=10, lifetime_noise=3)
    b = Emitter(birth_rate=11, initial_velocity=2.0, initial_velocity_noise=1.0,
                position=(1.0, 0.0, 0.0))
    b_edited = Emitter(birth_rate=50, initial_velocity=-1.0, initial_velocity_noise=2.0,
                       shape="sphere", radius=0.3)
    runs = []
    for second in (b, b_edited):
        sim = Simulation(System(emitters=(a, second), seed=seed), runtime=runtime)
        sim.step(12)
        mine = sim.emitter_indices == 0
        runs.append((sim.positions[mine], sim.ages[mine]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_inherited_velocity_is_the_emitters_own(runtime):
    """An emitter moving at 3 units a time unit along x, its particles at rest relative
    to it with inheritVelocity 1, moves its particles at 3 along x."""
    dt = 0.01
    path = Curve([(0, 0.0), (100, 3.0 * 100 * dt)], "linear")
    e = Emitter(birth_rate=5, inherit_velocity=1.0, position=(path, 0.0, 0.0))
    sim = Simulation(System(emitters=(e,), integration=Integration("euler", dt)),
                     runtime=runtime)
    sim.step(4)
    np.testing.assert_allclose(sim.velocities, np.tile([3.0, 0.0, 0.0], (20, 1)), rtol=1e-4)


def test_ids_ages_and_emitters_follow_each_particle(runtime):
    system = System(initial_particles=InitialParticles(count=4),
                    emitters=(Emitter(birth_rate=2, lifetime=3), Emitter(birth_rate=1)))
    sim = Simulation(system, runtime=runtime)
    assert sim.ids.tolist() == [0, 1, 2, 3] and (sim.emitter_indices == -1).all()
    seen: dict[int, float] = {}
    for frame in range(1, 10):
        sim.step()
        ids, ages = sim.ids, sim.ages
        assert len(set(ids.tolist())) == len(ids) == sim.live_count
        for i, age in zip(ids.tolist(), ages.tolist(), strict=True):
            if i in seen:
                assert age == pytest.approx(seen[i] + 1)  # the same particle, a frame older
            seen[i] = age
        emitted = sim.emitter_indices
        assert (ages[emitted == 0] < 3).all()  # lifetime 3
        assert ((emitted == 1).sum() == frame)
    assert max(seen) == sim.emitters.slots.next_id - 1


@pytest.mark.parametrize(
    ("block", "json_path"),
    [
        ({"radius": 1.0}, "emitters[0].radius"),
        ({"shape": "box", "radius": 1.0}, "emitters[0].radius"),
        ({"shape": "disc", "normal": [0, 0, 0]}, "emitters[0].normal"),
        ({"shape": "line"}, "emitters[0].end"),
        ({"shape": "cone"}, "emitters[0].shape"),
        ({"spread": 0.3}, "emitters[0].spread"),
        ({"direction": [0, 0, 0]}, "emitters[0].direction"),
        ({"massRange": [2, 1]}, "emitters[0].massRange[0]"),
        ({"mass": 2, "massRange": [1, 3]}, "emitters[0].massRange"),
        ({"bursts": [{"frame": -1, "count": 3}]}, "emitters[0].bursts[0].frame"),
        ({"shape": "sphere", "surface": "yes"}, "emitters[0].surface"),
        ({"size": [1, -1, 1], "shape": "box"}, "emitters[0].size[1]"),
    ],
)
def test_bad_emitter_keys_are_refused_where_they_are(block, json_path):
    import json

    from particles.errors import SceneError
    from particles.scene import loads

    with pytest.raises(SceneError) as err:
        loads(json.dumps({"emitters": [block]}))
    assert err.value.json_path == json_path, str(err.value)


def test_a_named_emitter_keeps_its_stream_when_one_before_it_goes(runtime, seed):
    named = Emitter(birth_rate=20, initial_velocity=1.0, initial_velocity_noise=0.8,
                    name="sparks")
    other = Emitter(birth_rate=9, initial_velocity=2.0, initial_velocity_noise=1.0)
    runs = []
    for emitters in ((other, named), (named,)):
        sim = Simulation(System(emitters=emitters, seed=seed), runtime=runtime)
        sim.step(5)
        index = len(emitters) - 1
        runs.append(sim.positions[sim.emitter_indices == index])
    np.testing.assert_array_equal(runs[0], runs[1])
