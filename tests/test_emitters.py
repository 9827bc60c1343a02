"""The emitter manager: capacity growth, slot reuse, lifetimes, births on the device."""

from __future__ import annotations

import math

import numpy as np
import pytest

from particles.emitters import EmitterManager, SlotAllocator
from particles.scene.model import Emitter, Force, InitialParticles, System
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
