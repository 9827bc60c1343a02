"""Per-frame device state: one buffer per particle attribute, named by entity.

:data:`ATTRIBUTES` is the table of every attribute a particle can have, each with the
rule that says when a scene needs it; a buffer a scene does not need is never allocated
(its attribute reads ``None``). The plan's bytes per particle come from the same table.
All buffers hold ``capacity`` slots; the kernels work on slots ``[0, count)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from particles.forces import uses_neighbour_grid
from particles.integrators import INTEGRATORS
from particles.look import look_of
from particles.runtime.launch import device_memory
from particles.scene.model import System

#: Bytes the neighbour grid (particles.engine.grid) takes per particle slot: its bucket
#: and its place in the sorted order, its position and motion in that order (two real4,
#: counted at float64), and (at most two buckets a slot) each bucket's count, offset and
#: cursor.
GRID_BYTES_PER_SLOT = 8 + 2 * 32 + 2 * 12
#: Frames between checkpoints of a run, unless ``--checkpoint-every`` says otherwise.
DEFAULT_CHECKPOINT_EVERY = 10
#: Host bytes a checkpoint stores per slot of capacity: the slot allocator's arrays
#: (particles.emitters.SlotAllocator.ARRAYS: death, id, birth time, emitter).
HOST_BYTES_PER_CHECKPOINT_SLOT = 24


def _integrator(system: System):

    return INTEGRATORS[system.integration.kernel]


def _has_pair_forces(system: System) -> bool:
    return any(not f.kind.is_point for f in system.forces)


@dataclass(frozen=True)
class Attribute:
    """One per-particle device array."""

    name: str
    #: "real" (the scene's precision), "int32", "uint32" or "uint8".
    element: str
    #: Elements per particle (4: a real4).
    width: int
    doc: str
    needed: Callable[[System], bool]
    #: Whether it carries over from one step to the next (what a checkpoint saves); False
    #: for scratch a step fills before it reads (rk4's stages, the frame's kill list).
    persistent: bool = True

    def item_bytes(self, real_bytes: int) -> int:
        size = {"real": real_bytes, "int32": 4, "uint32": 4, "uint8": 1}[self.element]
        return size * self.width

    def dtype(self, real: type) -> np.dtype:
        return np.dtype({"real": real, "int32": np.int32, "uint32": np.uint32,
                         "uint8": np.uint8}[self.element])


_RK = ("particle_stage_pos", "the next rk4 stage's evaluation point"), (
    "particle_stage_vel", "the next rk4 stage's velocity"), (
    "particle_rk_dx", "rk4's weighted sum of position slopes"), (
    "particle_rk_dv", "rk4's weighted sum of velocity slopes")

#: Every attribute a particle can have, and when a scene needs it.
ATTRIBUTES: tuple[Attribute, ...] = (
    Attribute("particle_pos", "real", 4, "position x, y, z (w unused, 0)", lambda s: True),
    Attribute("particle_prev_pos", "real", 4, "the position one step earlier (position Verlet)",
              lambda s: _integrator(s).motion == "previous"),
    Attribute("particle_vel", "real", 4, "the velocity (every integrator but position Verlet)",
              lambda s: _integrator(s).motion != "previous"),
    Attribute("particle_mass", "real", 1, "mass (n-body forces, diagnostics)", lambda s: True),
    Attribute("particle_death", "int32", 1, "frame of death, -1 never (mortal particles)",
              lambda s: s.has_mortal_particles),
    Attribute("particle_fixed", "uint8", 1, "1 where a particle never moves",
              lambda s: s.has_fixed_particles),
    Attribute("particle_pair_accel", "real", 4, "the pairwise forces' acceleration",
              _has_pair_forces),
    *(Attribute(name, "real", 4, doc, lambda s: _integrator(s).needs_rk_buffers, False)
      for name, doc in _RK),
    Attribute("particle_kill_list", "uint32", 1,
              "the slots kill colliders took this frame (read back by the host)",
              lambda s: any(c.action == "kill" for c in s.colliders), False),
    Attribute("particle_color", "real", 4,
              "the emitter's colour (r, g, b) and index (w; -1: an initial particle)",
              lambda s: look_of(s).needs_color_buffer),
    Attribute("particle_birth", "real", 1, "the birth time in frames (age, fades)",
              lambda s: look_of(s).births),
    # Fresh slots read 0: an initial particle, so only births upload it.
    Attribute("particle_group", "int32", 1,
              "the bit of the emitter groups' masks: 0 initial, emitter index + 1",
              lambda s: s.uses_groups),
)


def needed_attributes(system: System) -> tuple[Attribute, ...]:
    return tuple(a for a in ATTRIBUTES if a.needed(system))


def persistent_attributes(system: System) -> tuple[Attribute, ...]:
    """The attributes that carry the state from step to step: what a checkpoint saves."""
    return tuple(a for a in needed_attributes(system) if a.persistent)


def bytes_per_particle(system: System) -> int:
    """Device bytes per slot: the attributes the scene needs, and the neighbour grid's."""
    real_bytes = system.integration.real_bytes
    total = sum(a.item_bytes(real_bytes) for a in needed_attributes(system))
    if uses_neighbour_grid(system.forces):
        total += GRID_BYTES_PER_SLOT
    return total


def checkpoint_bytes_per_slot(system: System) -> int:
    """Device bytes a checkpoint copies back per slot in use (particles.checkpoint)."""
    real_bytes = system.integration.real_bytes
    return sum(a.item_bytes(real_bytes) for a in persistent_attributes(system))


class ParticleState:
    """Device arrays of the simulation: ``particle_pos`` ... (see :data:`ATTRIBUTES`)."""

    def __init__(self, context: cl.Context, queue: cl.CommandQueue, system: System,
                 capacity: int) -> None:
        self.context = context
        self.queue = queue
        self.real_bytes = system.integration.real_bytes
        self.real = np.float64 if self.real_bytes == 8 else np.float32
        #: The buffer holding the second half of the state: previous position or velocity.
        self.motion = ("particle_prev_pos" if _integrator(system).motion == "previous"
                       else "particle_vel")
        self.attributes = {a.name: a for a in needed_attributes(system)}
        self.item_bytes = {name: a.item_bytes(self.real_bytes)
                           for name, a in self.attributes.items()}
        self.capacity = 0
        for attribute in ATTRIBUTES:
            setattr(self, attribute.name, None)
        self.grow(capacity, count=0)

    @property
    def stores_velocity(self) -> bool:
        """Whether the second half of the state is the velocity (else the previous
        position: position Verlet)."""
        return self.motion == "particle_vel"

    @property
    def particle_motion(self) -> cl.Buffer:
        return getattr(self, self.motion)

    def _alloc(self, name: str, capacity: int) -> cl.Buffer:
        nbytes = capacity * self.item_bytes[name]
        buf = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, nbytes)
        # Fresh slots must read as dead (death 0), unfixed and at rest.
        cl.enqueue_fill_buffer(self.queue, buf, np.int32(0), 0, nbytes)
        return buf

    def grow(self, capacity: int, count: int) -> None:
        """Reallocate every buffer to ``capacity`` slots, keeping slots ``[0, count)``."""
        with device_memory(self.queue.device, capacity * sum(self.item_bytes.values()),
                           f"{capacity:,} particle slots"):
            for name in self.item_bytes:
                new = self._alloc(name, capacity)
                old = getattr(self, name)
                if old is not None and count:
                    cl.enqueue_copy(self.queue, new, old,
                                    byte_count=count * self.item_bytes[name])
                setattr(self, name, new)
            # Drivers that allocate at first use answer here rather than at a later
            # launch (growth is geometric: a few waits a run).
            self.queue.finish()
        self.capacity = capacity

    def upload(self, name: str, data: np.ndarray, offset_slots: int = 0) -> int:
        """Copy host data into slots from ``offset_slots``; returns the bytes sent."""
        buf = getattr(self, name)
        cl.enqueue_copy(self.queue, buf, np.ascontiguousarray(data),
                        dst_offset=offset_slots * self.item_bytes[name])
        return data.nbytes

    def download(self, name: str, count: int) -> np.ndarray:
        """Slots ``[0, count)`` of one buffer as a host array."""
        attribute = self.attributes[name]
        dtype = attribute.dtype(self.real)
        out = np.empty((count, attribute.width) if attribute.width > 1 else count, dtype=dtype)
        if count:
            cl.enqueue_copy(self.queue, out, getattr(self, name))
        return out

    @property
    def nbytes(self) -> int:
        return self.capacity * sum(self.item_bytes.values())
