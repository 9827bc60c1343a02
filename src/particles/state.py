"""Per-frame device state: one buffer per particle attribute, named by entity.

All buffers hold ``capacity`` slots; the kernels work on slots ``[0, count)``. Buffers
a scene does not need are never allocated (``None``).
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from particles.integrators import INTEGRATORS
from particles.plan import FramePlan

_FIELDS = (
    "particle_pos",
    "particle_prev_pos",
    "particle_vel",
    "particle_mass",
    "particle_death",
    "particle_fixed",
    "particle_pair_accel",
    "particle_stage_pos",
    "particle_stage_vel",
    "particle_rk_dx",
    "particle_rk_dv",
)


class ParticleState:
    """Device arrays of the simulation.

    - ``particle_pos`` (real4 per slot): position x, y, z; w is unused (0).
    - ``particle_prev_pos`` (real4, position Verlet only): the position one step earlier.
    - ``particle_vel`` (real4, every other integrator): the velocity.
    - ``particle_mass`` (real): mass, read by the n-body force and the diagnostics.
    - ``particle_death`` (int32, scenes with mortal particles only): frame of death, -1 never.
    - ``particle_fixed`` (uint8, scenes with fixed particles only): 1 where a particle never moves.
    - ``particle_pair_accel`` (real4, scenes with n-body or boids only): pairwise acceleration.
    - ``particle_stage_pos``, ``particle_stage_vel``, ``particle_rk_dx``, ``particle_rk_dv``
      (real4, rk4 only): the next stage's evaluation point and the weighted stage sums.
    """

    def __init__(self, context: cl.Context, queue: cl.CommandQueue, plan: FramePlan,
                 capacity: int) -> None:
        self.context = context
        self.queue = queue
        self.real_bytes = plan.real_bytes
        self.real = np.float64 if plan.real_bytes == 8 else np.float32
        system = plan.system
        integrator = INTEGRATORS[system.integration.kernel]
        vec = 4 * self.real_bytes
        #: The buffer holding the second half of the state: previous position or velocity.
        self.motion = "particle_prev_pos" if integrator.motion == "previous" else "particle_vel"
        self.item_bytes = {"particle_pos": vec, self.motion: vec, "particle_mass": self.real_bytes}
        if system.has_mortal_particles:
            self.item_bytes["particle_death"] = 4
        if system.has_fixed_particles:
            self.item_bytes["particle_fixed"] = 1
        if "pair_forces" in plan.kernels:
            self.item_bytes["particle_pair_accel"] = vec
        if integrator.needs_rk_buffers:
            for name in ("particle_stage_pos", "particle_stage_vel", "particle_rk_dx",
                         "particle_rk_dv"):
                self.item_bytes[name] = vec
        self.capacity = 0
        for name in _FIELDS:
            setattr(self, name, None)
        self.grow(capacity, count=0)

    @property
    def particle_motion(self) -> cl.Buffer:
        return getattr(self, self.motion)

    def _alloc(self, name: str, capacity: int) -> cl.Buffer:
        buf = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, capacity * self.item_bytes[name])
        # Fresh slots must read as dead (death 0), unfixed and at rest.
        cl.enqueue_fill_buffer(self.queue, buf, np.int32(0), 0, capacity * self.item_bytes[name])
        return buf

    def grow(self, capacity: int, count: int) -> None:
        """Reallocate every buffer to ``capacity`` slots, keeping slots ``[0, count)``."""
        for name in self.item_bytes:
            new = self._alloc(name, capacity)
            old = getattr(self, name)
            if old is not None and count:
                cl.enqueue_copy(self.queue, new, old, byte_count=count * self.item_bytes[name])
            setattr(self, name, new)
        self.capacity = capacity

    def upload(self, name: str, data: np.ndarray, offset_slots: int = 0) -> int:
        """Copy host data into slots from ``offset_slots``; returns the bytes sent."""
        buf = getattr(self, name)
        cl.enqueue_copy(self.queue, buf, np.ascontiguousarray(data),
                        dst_offset=offset_slots * self.item_bytes[name])
        return data.nbytes

    def download(self, name: str, count: int) -> np.ndarray:
        """Slots ``[0, count)`` of one buffer as a host array."""
        dtype = {"particle_death": np.int32, "particle_fixed": np.uint8}.get(name, self.real)
        width = self.item_bytes[name] // np.dtype(dtype).itemsize
        out = np.empty((count, width) if width > 1 else count, dtype=dtype)
        if count:
            cl.enqueue_copy(self.queue, out, getattr(self, name))
        return out

    @property
    def nbytes(self) -> int:
        return self.capacity * sum(self.item_bytes.values())
