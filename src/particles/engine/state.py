"""What a step changes: :class:`SimState`.

The device buffers of every slot (:class:`~particles.state.ParticleState`), the host's
slot table and the emitters' random streams and phases
(:class:`~particles.emitters.EmitterManager`), the clock, whether the pairwise forces
match the positions (leapfrog's reuse) and what the last state check found. A
checkpoint is a copy of exactly this (particles.checkpoint).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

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

    # -- a copy of it (particles.checkpoint's layout, version 2) --------------------------

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """A copy of everything a step changes, as a checkpoint holds it: metadata
        (plain data, JSON's types) and host arrays. The names are the checkpoint
        file's (particles.checkpoint reads and checks them by these names; a file
        written by an earlier release must still read, so they stay as they are):

        - ``state/NAME``: the device buffers' persistent attributes, the slots in use
          (rk4's stages and the kill list are scratch a step fills first);
        - ``slots/NAME``: the slot table's per-slot arrays, ``slots/free`` and
          ``slots/dying`` its heaps (:meth:`SlotAllocator.to_arrays`);
        - ``emitters/accumulated``: the emitters' birth phases.

        The metadata: the clock (:meth:`Clock.to_meta`), ``pairs_current``,
        ``healthy_frame``, ``capacity`` (the device's slots), ``count``,
        ``slot_capacity`` (the table's), ``grow_events``, ``next_id`` and ``streams``
        (each emitter's random stream's state), in this order (the file's)."""
        n = self.count
        arrays: dict[str, np.ndarray] = {}
        for name, attribute in self.buffers.attributes.items():
            if attribute.persistent:
                arrays[f"state/{name}"] = self.buffers.download(name, n)
        table, counters = self.slots.to_arrays()
        arrays.update((f"slots/{name}", data) for name, data in table.items())
        phases, streams = self.emitters.to_arrays()
        arrays["emitters/accumulated"] = phases
        meta = {
            **self.clock.to_meta(),
            "pairs_current": bool(self.pairs_current),
            "healthy_frame": self.healthy_frame,
            "capacity": int(self.capacity), "count": counters["count"],
            "slot_capacity": counters["capacity"], "grow_events": counters["grow_events"],
            "next_id": counters["next_id"],
            "streams": streams,
        }
        return meta, arrays

    def restore_arrays(self, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                       new_buffers: Callable[[int], ParticleState]) -> None:
        """Put back what :meth:`to_arrays` copied. Only the arrays' lengths and types
        are checked here (a ValueError, before anything is set): their values, and the
        device's memory for ``meta["capacity"]`` slots, are the caller's to check first.

        ``new_buffers(capacity)`` makes the device buffers to fill. It is called once
        the old ones are released, as the device may not hold both; from then until
        this returns, :attr:`buffers` is None, and a failure leaves it so (the state
        is then no run's: the caller refuses it)."""
        count = meta["count"]
        real = self.buffers.real
        for name, attribute in self.buffers.attributes.items():
            if not attribute.persistent:
                continue
            data = arrays[f"state/{name}"]
            shape = (count, attribute.width) if attribute.width > 1 else (count,)
            if data.dtype != attribute.dtype(real) or data.shape != shape:
                raise ValueError(f"state/{name} is {data.dtype}{list(data.shape)}, expected "
                                 f"{attribute.dtype(real)}{list(shape)}")
        table = {name: arrays[f"slots/{name}"] for name in (*SlotAllocator.ARRAYS,
                                                             "free", "dying")}
        counters = {"capacity": meta["slot_capacity"], "count": count,
                    "grow_events": meta["grow_events"], "next_id": meta["next_id"]}
        self.emitters.restore_arrays(SlotAllocator.from_arrays(table, counters),
                                     arrays["emitters/accumulated"], meta["streams"])
        old, self.buffers = self.buffers, None
        del old
        buffers = new_buffers(meta["capacity"])
        for name, attribute in buffers.attributes.items():
            if attribute.persistent and count:
                buffers.upload(name, arrays[f"state/{name}"])
        buffers.queue.finish()
        self.buffers = buffers
        self.clock.restore(dict(meta))
        self.pairs_current = bool(meta["pairs_current"])
        self.healthy_frame = meta["healthy_frame"]
        self.broken = None
