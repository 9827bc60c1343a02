"""The copies a checkpoint is made of: the slot table and the emitters round-trip through
their own ``to_arrays`` and back, to the same slots, ids and births from then on."""

from __future__ import annotations

import numpy as np
import pytest

from particles.emitters import EmitterManager, SlotAllocator
from particles.scene.model import Emitter


def same_table(a: SlotAllocator, b: SlotAllocator) -> None:
    (arrays_a, counters_a), (arrays_b, counters_b) = a.to_arrays(), b.to_arrays()
    assert counters_a == counters_b
    assert arrays_a.keys() == arrays_b.keys()
    for name, data in arrays_a.items():
        assert data.dtype == arrays_b[name].dtype, name
        np.testing.assert_array_equal(data, arrays_b[name], err_msg=name)


def used_table() -> SlotAllocator:
    """A table with every kind of entry: reused slots, a growth, kills that leave stale
    entries in the dying heap (one duplicating a newborn's own), slots never dying."""
    slots = SlotAllocator(initial_count=5, capacity=64)
    slots.allocate(np.array([3, 5, 3, -1, 9] * 20, np.int32))  # past 64: a growth
    slots.kill(np.array([6, 7, 8]), 2)
    slots.release(3)
    slots.allocate(np.array([9, 9, -1, 4], np.int32))
    slots.kill(np.array([9, 6]), 4)
    return slots


def test_a_slot_table_round_trips_and_runs_on_the_same():
    slots = used_table()
    assert slots.grow_events and slots._stale  # the kinds the copy must carry
    arrays, counters = slots.to_arrays()
    copy = SlotAllocator.from_arrays(arrays, counters)
    same_table(copy, slots)
    assert copy._free == slots._free and copy._dying == slots._dying
    assert copy._stale == slots._stale
    for arrays_of in (arrays, copy.to_arrays()[0]):  # copies: neither shares the other's
        for name in SlotAllocator.ARRAYS:
            assert not np.shares_memory(arrays_of[name], getattr(slots, name)), name
    for frame in range(4, 12):
        for table in (slots, copy):
            table.release(frame)
        deaths = np.array([frame + 2, -1, frame + 1] * 30, np.int32)
        np.testing.assert_array_equal(copy.allocate(deaths), slots.allocate(deaths))
        if frame % 3 == 0:
            for table in (slots, copy):
                table.kill(np.array([1, 2, frame]), frame)
        same_table(copy, slots)


def test_an_empty_table_round_trips():
    slots = SlotAllocator(initial_count=0, capacity=0)
    arrays, counters = slots.to_arrays()
    assert arrays["free"].shape == (0,) and arrays["dying"].shape == (0, 2)
    same_table(SlotAllocator.from_arrays(arrays, counters), slots)


@pytest.mark.parametrize("fault", ["short", "type", "dying", "count"])
def test_a_table_of_the_wrong_shape_is_refused(fault):
    arrays, counters = used_table().to_arrays()
    if fault == "short":
        arrays["slot_id"] = arrays["slot_id"][:-1]
    elif fault == "type":
        arrays["slot_death"] = arrays["slot_death"].astype(np.int64)
    elif fault == "dying":
        arrays["dying"] = arrays["dying"].reshape(-1)
    else:
        counters["count"] = counters["capacity"] + 1
    with pytest.raises(ValueError):
        SlotAllocator.from_arrays(arrays, counters)


def test_the_emitters_round_trip_to_the_same_births():
    emitters = (Emitter(birth_rate=2.7, birth_rate_noise=0.3, lifetime=4, lifetime_noise=2),
                Emitter(birth_rate=0.4, name="slow", lifetime=6))
    manager = EmitterManager(emitters, 7, 3)
    for frame in range(5):
        manager.births(frame)
    phases, streams = manager.to_arrays()
    table, counters = manager.slots.to_arrays()
    other = EmitterManager(emitters, 99, 0)  # another seed: all of it comes from the copy
    other.restore_arrays(SlotAllocator.from_arrays(table, counters), phases, streams)
    phases[:] = 0.5  # the manager keeps its own copy
    for frame in range(5, 15):
        a, b = manager.births(frame), other.births(frame)
        for field in ("slots", "position", "velocity", "death", "birth_time", "emitter"):
            np.testing.assert_array_equal(getattr(b, field), getattr(a, field), field)
    same_table(other.slots, manager.slots)


def test_emitters_of_another_count_are_refused_before_anything_is_set():
    manager = EmitterManager((Emitter(birth_rate=0.5),), 1, 0)
    manager.births(0)  # a phase of 0.5 carried on
    phases, streams = manager.to_arrays()
    slots = manager.slots
    with pytest.raises(ValueError):
        manager.restore_arrays(SlotAllocator(0, 64), np.zeros(2), streams + streams)
    assert manager.slots is slots
    after, _ = manager.to_arrays()
    np.testing.assert_array_equal(after, phases)
