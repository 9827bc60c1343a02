"""Putting newborn particles on the device: the ``spawn`` launch of a frame.

The emitter manager (:mod:`particles.emitters`) decides on the host who is born where
and into which slot; this uploads only the newborns (position and mass, the second half
of the state, slot and death frame) into staging buffers reused across frames, and
launches ``kernels/spawn.cl`` to scatter them into their slots.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pyopencl as cl

if TYPE_CHECKING:
    from particles.simulation import Simulation


def motion_of(sim: Simulation, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The second half of the state for newborns: previous position or velocity.

    Verlet's previous position is ``p - v*dt``; ``verlet_start`` (initial particles) or
    :func:`point_accel` (emitted ones) then add ``a*dt^2/2``."""
    out = np.zeros((len(position), 4), dtype=sim.real)
    if sim.state.motion == "particle_prev_pos":
        out[:, :3] = position - velocity * sim.timestep
    else:
        out[:, :3] = velocity
    return out


def point_accel(sim: Simulation, position: np.ndarray) -> np.ndarray:
    """The point forces at host positions (their float64 references, at rest), for the
    newborns' second-order Verlet start."""
    a = np.zeros_like(position)
    still = np.zeros_like(position)
    for force in sim.system.forces:
        kind = force.kind
        if kind.needs_time:
            a += kind.accel(position, still, force, time=sim.time, seed=sim.seed)
        elif kind.is_point:
            a += kind.accel(position, still, force)
    return a


class Spawner:
    """The newborns of each frame onto the device (one per simulation)."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self._capacity = 0
        self._buffers: tuple[cl.Buffer, cl.Buffer, cl.Buffer] | None = None

    def spawn(self) -> None:
        sim = self.sim
        births = sim.emitters.births(sim.frame)
        slots = sim.emitters.slots
        if slots.capacity > sim.state.capacity:
            sim.preflight_memory(slots.capacity)
            sim.state.grow(slots.capacity, min(sim.count, sim.state.capacity))
        n = len(births)
        if not n:
            return
        sim.invalidate_pairs()
        pos_mass = np.empty((n, 4), dtype=sim.real)
        pos_mass[:, :3] = births.position
        pos_mass[:, 3] = births.mass
        motion = motion_of(sim, births.position, births.velocity)
        if sim.state.motion == "particle_prev_pos":
            # Second-order start from the point forces (pairwise ones are left out).
            motion[:, :3] += 0.5 * sim.timestep**2 * point_accel(sim, births.position)
        slot_death = np.stack([births.slots, births.death], axis=1).astype(np.int32)
        staging = self._staging(n)
        for buf, host in zip(staging, (pos_mass, motion, slot_death), strict=True):
            sim.launcher.upload(buf, host)
        s = sim.state
        sim.launcher.launch("spawn", sim.kernel("spawn.cl", "spawn"), n, s.particle_pos,
                            s.particle_motion, s.particle_mass, s.particle_death, *staging,
                            np.uint32(n))

    def _staging(self, n: int) -> tuple[cl.Buffer, cl.Buffer, cl.Buffer]:
        """Upload buffers for ``n`` newborns, grown geometrically and reused across frames."""
        if n > self._capacity or self._buffers is None:
            self._capacity = max(n, 2 * self._capacity)
            ctx, ro = self.sim.runtime.context, cl.mem_flags.READ_ONLY
            row = 4 * self.sim.plan.real_bytes
            self._buffers = (cl.Buffer(ctx, ro, self._capacity * row),
                             cl.Buffer(ctx, ro, self._capacity * row),
                             cl.Buffer(ctx, ro, self._capacity * 8))
        return self._buffers
