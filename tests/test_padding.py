"""Slots past the count hold defined values, after allocation and after growth.

Kernels read whole lane groups and work-groups, so slots in ``[count, capacity)`` are
read (their results masked, never stored or drawn): on a GPU such memory would be
whatever the allocation held. ParticleState fills each buffer on the device when it
allocates it (death 0, i.e. dead; unfixed; at rest), and growth copies only the live
slots into a buffer filled that way. Oclgrind's uninitialised-value check reports these
reads nonetheless (see scripts/oclgrind_host_writes.py for why); this is the guarantee
read back from the device.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from particles.scene.loader import from_dict
from particles.simulation import Simulation

SCENE = {
    "initialParticles": {"count": 3},
    "forces": [{"kernel": "gravity", "strength": 1.0, "mass": 1.0,
                "particle": {"fixed": True, "x": 0.0, "y": 0.0, "z": 0.0}}],
    "emitters": [{"birthRate": 3000.0, "particle": {"x": 0.5, "y": 0.0, "z": 0.0}}],
    "integration": {"kernel": "verlet", "timestep": 0.01},
    "seed": 3,
    "render": {"resolution": [16, 16]},
}


def _whole(sim: Simulation, name: str) -> np.ndarray:
    """Every slot of one state buffer, capacity included."""
    state = sim.state.buffers
    attribute = state.attributes[name]
    raw = np.empty(state.capacity * state.item_bytes[name], np.uint8)
    cl.enqueue_copy(sim.runtime.queue, raw, getattr(state, name))
    return raw.view(attribute.dtype(state.real)).reshape(state.capacity, -1)


def _assert_padding_zero(sim: Simulation) -> None:
    count = sim.count
    assert count < sim.state.capacity
    for name in sim.state.buffers.item_bytes:
        if name == "particle_kill_list":
            continue  # a list of slots, not per-slot state
        tail = _whole(sim, name)[count:]
        assert not tail.any(), f"{name}: slots {count}.. hold {tail[tail != 0][:4]}"


def test_slots_past_count_are_zero_after_allocation_and_growth(runtime):
    sim = Simulation(from_dict(SCENE, source="test"), runtime=runtime)
    _assert_padding_zero(sim)
    capacity = sim.state.capacity
    for _ in range(20):
        sim.step(1)
        if sim.state.capacity > capacity and sim.count < sim.state.capacity:
            break
    assert sim.state.capacity > capacity, "the scene never grew its capacity"
    _assert_padding_zero(sim)
