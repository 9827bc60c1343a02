"""The emitter manager: births, deaths and buffer capacity, all decided on the CPU.

OpenCL cannot resize a buffer from inside a kernel (the paper's section 3.3.4), so the
host decides every birth. Because lifetimes are known at birth, the host also knows
when each particle dies without reading anything back (kill colliders excepted, whose
deaths come back in a compact list): a slot is reusable once its particle is dead.
Capacity (slots allocated on the device) is kept apart from the count (slots in use,
the kernels' range) and from the live population; capacity grows geometrically, so a
steadily emitting scene reallocates O(log n) times, never per frame.

Time. The state after frame f's steps is the scene at time f + 1 (frames counted from 0,
the initial state). The particles an emitter gives birth to during the frame from f to
f + 1 are born at times spread evenly through (f, f + 1] (a rate of r a frame: one every
1/r frames, the phase carried from frame to frame, so a stream has no bands), each at the
emitter's place at its own birth time (curves and shapes evaluated there) with the
velocity of that time; :mod:`particles.engine.births` then advances each by the rest of the
frame. A burst of frame f is born at time f exactly (frame 0's with the initial state).

A particle born at time b with lifetime L (frames) is alive at the integer times t with
b <= t < b + L: its death index (``slot_death``, what the kernels compare the frame
with) is ceil(b + L) - 1, the last time it is seen.

Randomness. Each emitter draws from its own stream, seeded from the scene's seed and the
emitter's ``name`` (else its index), so adding, removing or editing one emitter leaves the
particles of the others unchanged (of those before it in the list, or of every named one).
"""

from __future__ import annotations

import hashlib
import heapq
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from particles.scene.curves import Curve
from particles.scene.emitter_shapes import SHAPES, basis, unit_rows, value_at, vector_at
from particles.scene.model import Emitter, most

#: Slots are allocated in multiples of this, a friendly size for work-groups.
SLOT_GRANULE = 64
#: Growth factor of the capacity when it runs out.
GROWTH = 2.0
#: The paper's headroom: room for this many frames of emission, plus EXTRA_SLOTS.
HEADROOM_FRAMES = 10
EXTRA_SLOTS = 1024
#: The stream key of the emitters' random streams (the initial particles' is 0).
EMITTER_STREAM = 1


def round_up(n: int, granule: int = SLOT_GRANULE) -> int:
    return max(granule, -(-n // granule) * granule)


def emitter_rng(seed: int, index: int, name: str | None = None) -> np.random.Generator:
    """An emitter's own random stream for the scene seed ``seed``: from its ``name`` if it
    has one (so that it survives other emitters being removed before it), else from its
    ``index``."""
    if name is None:
        key: tuple[int, ...] = (EMITTER_STREAM, index)
    else:
        digest = hashlib.sha256(name.encode("utf-8")).digest()
        key = (EMITTER_STREAM + 1, *np.frombuffer(digest[:16], dtype="<u4").tolist())
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


@dataclass(frozen=True)
class Births:
    """The particles born in one frame, and the slots they go to.

    ``position`` and ``velocity`` are at each particle's birth time; ``advance`` is the
    frames from its birth to the end of the frame (what :mod:`particles.engine.births` moves it
    by); ``birth_time`` in frames, ``emitter`` its emitter's index."""

    slots: np.ndarray  # (n,) int32
    position: np.ndarray  # (n, 3) float64
    velocity: np.ndarray  # (n, 3) float64
    mass: np.ndarray  # (n,) float64
    death: np.ndarray  # (n,) int32, last frame seen, -1 for never
    advance: np.ndarray  # (n,) float64, frames
    birth_time: np.ndarray  # (n,) float64, frames
    emitter: np.ndarray  # (n,) int32
    color: np.ndarray  # (n, 3) float64: the emitter's colour (white without one)

    def __len__(self) -> int:
        return len(self.slots)


class SlotAllocator:
    """Slots ``[0, count)`` are in use (live, or dead and awaiting reuse); ``capacity`` >= count.

    Besides each slot's death frame, the host keeps each particle's id (unique, stable
    for its life), birth time and emitter (-1: an initial particle): what ``Simulation``'s
    ``ids``, ``ages`` and ``emitter_indices`` read, without a copy from the device."""

    #: The per-slot arrays and the value a slot holds before its first particle: what
    #: growth extends and a checkpoint (particles.checkpoint) saves.
    ARRAYS: ClassVar[Mapping[str, float]] = MappingProxyType(
        {"slot_death": -1, "slot_id": -1, "slot_birth": 0.0, "slot_emitter": -1})

    def __init__(self, initial_count: int, capacity: int) -> None:
        self.capacity = round_up(max(capacity, initial_count))
        self.count = initial_count
        self.grow_events = 0
        #: Host mirror of each slot's death frame (-1: never); kernels get the same values.
        self.slot_death = np.full(self.capacity, -1, dtype=np.int32)
        self.slot_id = np.full(self.capacity, -1, dtype=np.int64)
        self.slot_id[:initial_count] = np.arange(initial_count)
        self.slot_birth = np.zeros(self.capacity)
        self.slot_emitter = np.full(self.capacity, -1, dtype=np.int32)
        self.next_id = initial_count
        self._free: list[int] = []  # min-heap: reuse low slots first, keeping count small
        self._dying: list[tuple[int, int]] = []  # min-heap of (death frame, slot)
        #: Entries of ``_dying`` left behind by kills (see :meth:`release`).
        self._stale = 0

    def release(self, frame: int) -> None:
        """Free every slot whose particle was last seen at or before ``frame``.

        A kill (:meth:`kill`) leaves its particle's first death in the heap, where it
        is stale: it no longer matches the slot's death, or (a new particle in the slot
        dies at that same frame) duplicates that particle's entry. Both are skipped, so
        a slot is freed once per particle and never while a particle lives in it. The
        stale entries are counted, so a scene without kills pays nothing for them."""
        dying, free = self._dying, self._free
        if not self._stale:
            while dying and dying[0][0] <= frame:
                heapq.heappush(free, heapq.heappop(dying)[1])
            return
        last = None
        while dying and dying[0][0] <= frame:
            entry = heapq.heappop(dying)
            if entry == last or self.slot_death[entry[1]] != entry[0]:
                self._stale -= 1
                continue
            heapq.heappush(free, entry[1])
            last = entry

    def recount_stale(self) -> None:
        """Count the stale entries of the dying heap anew (after it was restored)."""
        if not self._dying:
            self._stale = 0
            return
        entries = np.asarray(sorted(self._dying), dtype=np.int64)
        first = np.ones(len(entries), dtype=bool)
        first[1:] = np.any(entries[1:] != entries[:-1], axis=1)
        current = self.slot_death[entries[:, 1]] == entries[:, 0]
        self._stale = int((~(first & current)).sum())

    def allocate(self, deaths: np.ndarray) -> np.ndarray:
        """Slots for newborns with the given death frames; grows capacity when needed."""
        n = len(deaths)
        slots = np.empty(n, dtype=np.int32)
        reused = min(n, len(self._free))
        for i in range(reused):
            slots[i] = heapq.heappop(self._free)
        fresh = n - reused
        if fresh:
            needed = self.count + fresh
            if needed > self.capacity:
                self._grow(needed)
            slots[reused:] = np.arange(self.count, needed, dtype=np.int32)
            self.count = needed
        self.slot_death[slots] = deaths
        self.slot_id[slots] = np.arange(self.next_id, self.next_id + n)
        self.next_id += n
        for slot, death in zip(slots.tolist(), deaths.tolist(), strict=True):
            if death >= 0:
                heapq.heappush(self._dying, (death, slot))
        return slots

    def kill(self, slots: np.ndarray, frame: int) -> None:
        """Slots whose particles died on the device during the steps of ``frame`` (a kill
        collider): last seen at ``frame``'s start, free for that frame's births."""
        for slot in np.unique(np.asarray(slots, dtype=np.int64)).tolist():
            if self.slot_death[slot] < 0 or self.slot_death[slot] > frame:
                if self.slot_death[slot] >= 0:
                    self._stale += 1  # its own death's entry stays behind (release)
                self.slot_death[slot] = frame
                heapq.heappush(self._dying, (frame, slot))

    def _grow(self, needed: int) -> None:
        new_capacity = round_up(max(needed, math.ceil(self.capacity * GROWTH)))

        def grown(old: np.ndarray, fill) -> np.ndarray:
            out = np.full(new_capacity, fill, dtype=old.dtype)
            out[: self.capacity] = old
            return out

        for name, fill in self.ARRAYS.items():
            setattr(self, name, grown(getattr(self, name), fill))
        self.capacity = new_capacity
        self.grow_events += 1

    def alive_mask(self, frame: int) -> np.ndarray:
        """Which of the slots ``[0, count)`` hold a particle alive at ``frame`` (the death
        index convention of the kernels: alive while ``frame < death``)."""
        death = self.slot_death[: self.count]
        return (death < 0) | (frame < death)

    #: The counters :meth:`to_arrays` gives with the arrays.
    COUNTERS: ClassVar[tuple[str, ...]] = ("capacity", "count", "grow_events", "next_id")

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, int]]:
        """A copy of the whole table, for a checkpoint: the per-slot arrays (:data:`ARRAYS`)
        and the heaps in their order, ``free`` (slots) and ``dying`` ((death frame, slot)
        rows), both as int64; and the counters (:data:`COUNTERS`). The heaps keep their
        order, not just their entries: the order decides which slot the next birth
        takes, so :meth:`from_arrays` of it hands out the same slots this table would."""
        arrays = {name: getattr(self, name)[: self.capacity].copy() for name in self.ARRAYS}
        arrays["free"] = np.asarray(self._free, dtype=np.int64)
        arrays["dying"] = np.asarray(self._dying, dtype=np.int64).reshape(-1, 2)
        counters = {name: int(getattr(self, name)) for name in self.COUNTERS}
        return arrays, counters

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray],
                    counters: Mapping[str, int]) -> SlotAllocator:
        """The table :meth:`to_arrays` copied, whole (the arrays copied again, the stale
        entries of the dying heap counted anew). Only the arrays' lengths and types are
        checked here (a ValueError); whether their values make a table a run could have
        left is for the caller to know (particles.checkpoint checks a file's first)."""
        capacity, count = int(counters["capacity"]), int(counters["count"])
        if not 0 <= count <= capacity:
            raise ValueError(f"{count} slots in use of {capacity}")
        slots = cls(0, 0)
        table = {}
        for name in cls.ARRAYS:
            dtype = getattr(slots, name).dtype
            data = np.asarray(arrays[name])
            if data.dtype != dtype or data.shape != (capacity,):
                raise ValueError(f"{name} is {data.dtype}{list(data.shape)}, expected "
                                 f"{dtype}[{capacity}]")
            table[name] = data.copy()
        free = np.asarray(arrays["free"], dtype=np.int64)
        dying = np.asarray(arrays["dying"], dtype=np.int64)
        if free.ndim != 1 or dying.ndim != 2 or dying.shape[1] != 2:
            raise ValueError(f"free is {list(free.shape)} and dying {list(dying.shape)}, "
                             f"expected [n] and [n, 2]")
        for name, data in table.items():
            setattr(slots, name, data)
        slots.capacity, slots.count = capacity, count
        slots.grow_events = int(counters["grow_events"])
        slots.next_id = int(counters["next_id"])
        slots._free = free.tolist()  # Python ints: what allocate() pushes
        slots._dying = [(death, slot) for death, slot in dying.tolist()]
        slots.recount_stale()
        return slots


def _vector_slope(vector, times: np.ndarray) -> np.ndarray:
    """d vector / d frame at each time (0 for a component that is a number)."""
    return np.stack([np.asarray(c.slope(times), dtype=np.float64) if isinstance(c, Curve)
                     else np.zeros(times.shape) for c in vector], axis=1)


class EmitterManager:
    """Turns the scene's emitters into :class:`Births`, frame by frame, deterministically."""

    def __init__(self, emitters: tuple[Emitter, ...], seed: int, initial_count: int) -> None:
        self.emitters = emitters
        self.streams = [emitter_rng(seed, i, e.name) for i, e in enumerate(emitters)]
        #: Each emitter's phase: the fraction of a particle carried into the next frame.
        self._accumulated = np.zeros(len(emitters))
        self.slots = SlotAllocator(initial_count, self.initial_capacity(emitters, initial_count))

    def to_arrays(self) -> tuple[np.ndarray, list[dict]]:
        """A copy of what the emitters carry from frame to frame, for a checkpoint: each
        emitter's birth phase, and each random stream's state (its bit generator's, as
        NumPy gives it: plain data). The slot table is :attr:`slots`' own
        (:meth:`SlotAllocator.to_arrays`)."""
        return self._accumulated.copy(), [s.bit_generator.state for s in self.streams]

    def restore_arrays(self, slots: SlotAllocator, accumulated: np.ndarray,
                       streams: list[dict]) -> None:
        """Put back what :meth:`to_arrays` copied, with the slot table ``slots``
        (:meth:`SlotAllocator.from_arrays`). The phases' and streams' counts are
        checked (a ValueError, before anything is set); each stream's state is NumPy's
        to check as it is set, so a caller that must not be left half restored tries
        them first (particles.checkpoint does, on scratch generators)."""
        phases = np.array(accumulated, dtype=np.float64)
        if phases.shape != self._accumulated.shape or len(streams) != len(self.streams):
            raise ValueError(f"{list(phases.shape)} phases and {len(streams)} streams, "
                             f"expected {len(self.streams)} of each")
        self.slots = slots
        self._accumulated = phases
        for stream, state in zip(self.streams, streams, strict=True):
            stream.bit_generator.state = state

    @staticmethod
    def initial_capacity(emitters: tuple[Emitter, ...], initial_count: int) -> int:
        """The slots allocated at the start: the initial particles plus the paper's
        headroom for emission (at the highest rate a curve reaches), and the largest
        burst. Pure arithmetic, so that memory is checked before anything is allocated."""
        per_frame = sum(most(e.birth_rate) * (1.0 + most(e.birth_rate_noise)) for e in emitters)
        bursts = max((count for e in emitters for _, count in e.bursts), default=0)
        headroom = (math.ceil(per_frame * HEADROOM_FRAMES) + bursts
                    + (EXTRA_SLOTS if emitters else 0))
        return round_up(initial_count + headroom)

    def births(self, frame: int, frame_dt: float = 1.0) -> Births:
        """The newborns of the frame from ``frame`` to ``frame + 1`` (times in
        (frame, frame + 1]; with ``frame`` -1, the bursts of frame 0 at time 0), into the
        slots of particles no longer seen at ``frame + 1``. ``frame_dt`` (simulated time
        a frame) turns an emitter's motion per frame into the velocity it passes on."""
        self.slots.release(frame)
        parts = [self._emit(i, e, frame, frame_dt) for i, e in enumerate(self.emitters)]
        parts = [p for p in parts if p is not None]
        if not parts:
            empty = np.empty(0)
            return Births(np.empty(0, np.int32), np.empty((0, 3)), np.empty((0, 3)), empty,
                          np.empty(0, np.int32), empty, empty, np.empty(0, np.int32),
                          np.empty((0, 3)))
        cat = [np.concatenate([p[k] for p in parts]) for k in range(8)]
        position, velocity, mass, death, advance, birth_time, emitter, color = cat
        death = death.astype(np.int32)
        slots = self.slots.allocate(death)
        self.slots.slot_birth[slots] = birth_time
        self.slots.slot_emitter[slots] = emitter
        return Births(slots, position, velocity, mass, death, advance, birth_time,
                      emitter.astype(np.int32), color)

    def _birth_times(self, index: int, e: Emitter, frame: int, rng) -> np.ndarray:
        """When emitter ``index`` gives birth during the frame from ``frame`` to
        ``frame + 1``: evenly, at its rate at the frame's middle, the phase carried on."""
        times = [np.full(sum(c for f, c in e.bursts if f == frame + 1), float(frame + 1))]
        if frame < 0:
            return times[0]
        rate = float(value_at(e.birth_rate, np.array([frame + 0.5]))[0])
        noise = float(value_at(e.birth_rate_noise, np.array([frame + 0.5]))[0])
        if noise:
            rate = max(0.0, rate * (1.0 + noise * rng.uniform(-1.0, 1.0)))
        # Fractional rates accumulate, so 0.5 a frame gives one particle every other frame.
        acc = self._accumulated[index]
        n = math.floor(acc + rate + 1e-9)
        self._accumulated[index] = acc + rate - n
        if n:
            u = (np.arange(1, n + 1) - acc) / rate if rate > 0 else np.ones(n)
            times.append(frame + np.clip(u, 1e-12, 1.0))
        return np.concatenate(times)

    def _emit(self, index: int, e: Emitter, frame: int, frame_dt: float):
        rng = self.streams[index]
        t = self._birth_times(index, e, frame, rng)
        n = len(t)
        if not n:
            return None
        place = vector_at(e.position, t)
        position = place + self._shape_offsets(e, t, place, rng)
        noise = value_at(e.initial_velocity_noise, t)
        speed = value_at(e.initial_velocity, t) + noise * rng.uniform(-1.0, 1.0, n)
        velocity = speed[:, None] * self._directions(e, t, rng)
        if isinstance(e.inherit_velocity, Curve) or e.inherit_velocity != 0.0:
            # The emitter's own velocity: its path's slope per frame, over a frame's time.
            emitter_velocity = _vector_slope(e.position, t) / frame_dt
            velocity = velocity + value_at(e.inherit_velocity, t)[:, None] * emitter_velocity
        if e.mass_range is not None:
            mass = rng.uniform(e.mass_range[0], e.mass_range[1], n)
        else:
            mass = value_at(e.mass, t)
        if e.mortal:
            lifetime, noise = value_at(e.lifetime, t), value_at(e.lifetime_noise, t)
            life = lifetime + noise * rng.uniform(-1.0, 1.0, n)
            # Last seen at ceil(b + L) - 1. A lifetime below 0 without noise (a curve at
            # -1) is forever; noise taking a lifetime below 0 ends it at once.
            death = np.ceil(t + np.maximum(life, 0.0) - 1e-9).astype(np.int64) - 1
            death = np.where((lifetime < 0) & (noise == 0), -1, death)
        else:
            death = np.full(n, -1, dtype=np.int64)
        color = np.tile(np.asarray(e.color if e.color is not None else (1.0, 1.0, 1.0)), (n, 1))
        return (position, velocity, mass, death, (frame + 1) - t, t, np.full(n, index), color)

    @staticmethod
    def _shape_offsets(e: Emitter, t: np.ndarray, place: np.ndarray, rng) -> np.ndarray:
        """Where on the emitter's shape each newborn is, from the emitter's point
        (:data:`~particles.scene.emitter_shapes.SHAPES`)."""
        return SHAPES[e.shape].sample(e.shape_value, t, place, rng)

    @staticmethod
    def _directions(e: Emitter, t: np.ndarray, rng) -> np.ndarray:
        """Unit directions: the xy arc of the emission angles (wrapping through 2 pi when
        its end is below its start), or a cone of half-angle ``spread`` around
        ``direction``, uniform over its solid angle."""
        n = len(t)
        if e.direction is None:
            start, end = value_at(e.emission_angle_start, t), value_at(e.emission_angle_end, t)
            end = np.where(end < start, end + 2.0 * math.pi, end)
            angle = start + (end - start) * rng.random(n)
            noise = value_at(e.emission_angle_noise, t)
            if np.any(noise):
                angle = angle + noise * rng.uniform(-1.0, 1.0, n)
            return np.stack([np.cos(angle), np.sin(angle), np.zeros(n)], axis=1)
        axis = unit_rows(vector_at(e.direction, t), (0.0, 0.0, 1.0))
        spread = value_at(e.spread, t)
        cos_theta = 1.0 - rng.random(n) * (1.0 - np.cos(spread))
        sin_theta = np.sqrt(np.maximum(0.0, 1.0 - cos_theta**2))
        phi = rng.uniform(0.0, 2.0 * math.pi, n)
        e1, e2 = basis(axis)
        return (axis * cos_theta[:, None] + e1 * (sin_theta * np.cos(phi))[:, None]
                + e2 * (sin_theta * np.sin(phi))[:, None])
