"""What a step changes: :class:`SimState`.

The device buffers of every slot (:class:`~particles.state.ParticleState`), the host's
slot table and the emitters' random streams and phases
(:class:`~particles.emitters.EmitterManager`), the clock, whether the pairwise forces
match the positions (leapfrog's reuse) and what the last state check found. A
checkpoint is a copy of exactly this (particles.checkpoint).
"""

from __future__ import annotations

import numpy as np

from particles.emitters import EmitterManager, SlotAllocator
from particles.engine.clock import Clock
from particles.state import ParticleState


class SimState:
    """One run's changing state (the stepper changes it in place: it lives on the
    device). ``buffers`` may be replaced whole (growth keeps the object; a restored
    checkpoint brings new ones)."""

    def __init__(self, buffers: ParticleState, emitters: EmitterManager, clock: Clock) -> None:
        self.buffers = buffers
        self.emitters = emitters
        self.clock = clock
        #: Whether particle_pair_accel holds the pairwise forces at the current positions.
        self.pairs_current = False
        #: The last frame whose state a check found healthy (None: none yet).
        self.healthy_frame: int | None = None
        #: The message of the check that found the state non-finite, if one did: nothing
        #: more is read or drawn from it.
        self.broken: str | None = None

    @property
    def slots(self) -> SlotAllocator:
        return self.emitters.slots

    @property
    def count(self) -> int:
        """Slots in use (live or awaiting reuse): the range every kernel covers."""
        return self.emitters.slots.count

    @property
    def capacity(self) -> int:
        """Slots the device buffers hold."""
        return self.buffers.capacity

    @property
    def frame(self) -> int:
        return self.clock.frame

    def alive_mask(self) -> np.ndarray:
        """Which slots in use hold a live particle now."""
        return self.emitters.slots.alive_mask(self.clock.shown_frame)

    def download(self, name: str) -> np.ndarray:
        """Slots in use of one device buffer (``particle_pos``...)."""
        return self.buffers.download(name, self.count)
