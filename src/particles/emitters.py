"""The emitter manager: births, deaths and buffer capacity, all decided on the CPU.

OpenCL cannot resize a buffer from inside a kernel (the paper's section 3.3.4), so the
host decides every birth. Because lifetimes are known at birth, the host also knows
when each particle dies without reading anything back: a slot is reusable from its
death frame on. Capacity (slots allocated on the device) is kept apart from the
count (slots in use, the kernels' range) and from the live population; capacity grows
geometrically, so a steadily emitting scene reallocates O(log n) times, never per frame.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from particles.scene.model import Emitter

#: Slots are allocated in multiples of this, a friendly size for work-groups.
SLOT_GRANULE = 64
#: Growth factor of the capacity when it runs out.
GROWTH = 2.0
#: The paper's headroom: room for this many frames of emission, plus EXTRA_SLOTS.
HEADROOM_FRAMES = 10
EXTRA_SLOTS = 1024


def round_up(n: int, granule: int = SLOT_GRANULE) -> int:
    return max(granule, -(-n // granule) * granule)


@dataclass(frozen=True)
class Births:
    """The particles born in one frame, and the slots they go to."""

    slots: np.ndarray  # (n,) int32
    position: np.ndarray  # (n, 3) float64
    velocity: np.ndarray  # (n, 3) float64
    mass: np.ndarray  # (n,) float64
    death: np.ndarray  # (n,) int32, frame of death, -1 for never

    def __len__(self) -> int:
        return len(self.slots)


class SlotAllocator:
    """Slots ``[0, count)`` are in use (live, or dead and awaiting reuse); ``capacity`` >= count."""

    def __init__(self, initial_count: int, capacity: int) -> None:
        self.capacity = round_up(max(capacity, initial_count))
        self.count = initial_count
        self.grow_events = 0
        #: Host mirror of each slot's death frame (-1: never); kernels get the same values.
        self.slot_death = np.full(self.capacity, -1, dtype=np.int32)
        self._free: list[int] = []  # min-heap: reuse low slots first, keeping count small
        self._dying: list[tuple[int, int]] = []  # min-heap of (death frame, slot)

    def release(self, frame: int) -> None:
        """Free every slot whose particle is dead at ``frame``."""
        while self._dying and self._dying[0][0] <= frame:
            _, slot = heapq.heappop(self._dying)
            heapq.heappush(self._free, slot)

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
        for slot, death in zip(slots.tolist(), deaths.tolist(), strict=True):
            if death >= 0:
                heapq.heappush(self._dying, (death, slot))
        return slots

    def kill(self, slots: np.ndarray, frame: int) -> None:
        """Slots whose particles died on the device at ``frame`` (a kill collider): dead
        from that frame, free from the next frame's births."""
        for slot in np.unique(np.asarray(slots, dtype=np.int64)).tolist():
            if self.slot_death[slot] < 0 or self.slot_death[slot] > frame:
                self.slot_death[slot] = frame
                heapq.heappush(self._dying, (frame, slot))

    def _grow(self, needed: int) -> None:
        new_capacity = round_up(max(needed, math.ceil(self.capacity * GROWTH)))
        grown = np.full(new_capacity, -1, dtype=np.int32)
        grown[: self.capacity] = self.slot_death
        self.slot_death = grown
        self.capacity = new_capacity
        self.grow_events += 1

    def alive_mask(self, frame: int) -> np.ndarray:
        """Which of the slots ``[0, count)`` hold a particle alive at ``frame``."""
        death = self.slot_death[: self.count]
        return (death < 0) | (frame < death)


class EmitterManager:
    """Turns the scene's emitters into :class:`Births`, frame by frame, deterministically."""

    def __init__(
        self,
        emitters: tuple[Emitter, ...],
        rng: np.random.Generator,
        initial_count: int,
    ) -> None:
        self.emitters = emitters
        self.rng = rng
        self._accumulated = np.zeros(len(emitters))
        self.slots = SlotAllocator(initial_count, self.initial_capacity(emitters, initial_count))

    @staticmethod
    def initial_capacity(emitters: tuple[Emitter, ...], initial_count: int) -> int:
        """The slots allocated at the start: the initial particles plus the paper's
        headroom for emission. Pure arithmetic, so that memory is checked before
        anything is allocated."""
        per_frame = sum(e.birth_rate * (1.0 + e.birth_rate_noise) for e in emitters)
        headroom = math.ceil(per_frame * HEADROOM_FRAMES) + (EXTRA_SLOTS if emitters else 0)
        return round_up(initial_count + headroom)

    def births(self, frame: int) -> Births:
        """Release the slots of particles dead at ``frame``, then emit this frame's newborns."""
        self.slots.release(frame)
        parts = [self._emit(i, e, frame) for i, e in enumerate(self.emitters)]
        position = np.concatenate([p[0] for p in parts]) if parts else np.empty((0, 3))
        velocity = np.concatenate([p[1] for p in parts]) if parts else np.empty((0, 3))
        mass = np.concatenate([p[2] for p in parts]) if parts else np.empty(0)
        death = np.concatenate([p[3] for p in parts]).astype(np.int32) if parts else np.empty(
            0, np.int32
        )
        slots = self.slots.allocate(death)
        return Births(slots, position, velocity, mass, death)

    def _emit(self, index: int, e: Emitter, frame: int) -> tuple[np.ndarray, ...]:
        rng = self.rng
        rate = e.birth_rate
        if e.birth_rate_noise:
            rate = max(0.0, rate * (1.0 + e.birth_rate_noise * rng.uniform(-1.0, 1.0)))
        # Fractional rates accumulate, so 0.5 per frame gives one particle every other frame.
        self._accumulated[index] += rate
        n = math.floor(self._accumulated[index] + 1e-9)
        self._accumulated[index] -= n
        position = np.tile(np.asarray(e.position, dtype=np.float64), (n, 1))
        speed = e.initial_velocity + e.initial_velocity_noise * rng.uniform(-1.0, 1.0, n)
        angle = rng.uniform(e.emission_angle_start, e.emission_angle_end, n)
        if e.emission_angle_noise:
            angle = angle + e.emission_angle_noise * rng.uniform(-1.0, 1.0, n)
        velocity = np.stack([speed * np.cos(angle), speed * np.sin(angle), np.zeros(n)], axis=1)
        mass = np.full(n, e.mass)
        if e.mortal:
            life = e.lifetime + e.lifetime_noise * rng.uniform(-1.0, 1.0, n)
            death = frame + np.rint(np.maximum(life, 0.0)).astype(np.int64)
        else:
            death = np.full(n, -1, dtype=np.int64)
        return position, velocity, mass, death
