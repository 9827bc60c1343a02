"""Putting newborn particles on the device: the ``spawn`` launch of a frame.

The emitter manager (:mod:`particles.emitters`) decides on the host who is born where,
when and into which slot. A frame's newborns are spawned after its steps: each one,
born at time b within the frame, is advanced by the rest of the frame, tau = (f + 1 -
b) frames, under the point forces at its birth place (``p + v tau + a tau^2 / 2``,
``v + a tau``; the forces as they are at the frame's middle), so that a moving or fast
emitter leaves an even trail. Then only the newborns are uploaded (position and mass,
the second half of the state, slot and death frame) into staging buffers reused across
frames, and ``kernels/spawn.cl`` scatters them into their slots.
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


def point_accel(sim: Simulation, position: np.ndarray, frame: float | None = None
                ) -> np.ndarray:
    """The point forces at host positions (their float64 references, at rest; curves at
    ``frame``, default the current one), for newborns' advance and second-order start."""
    from particles.scene.curves import evaluated

    a = np.zeros_like(position)
    still = np.zeros_like(position)
    at = float(sim.frame if frame is None else frame)
    for force in (evaluated(f, at) for f in sim.system.forces):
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
        self._extras: dict[str, tuple[int, cl.Buffer]] = {}

    def spawn(self) -> None:
        """The newborns of the frame just stepped (from ``sim.frame - 1`` to ``sim.frame``;
        at the start, the bursts of frame 0)."""
        sim = self.sim
        frame_dt = sim.timestep * sim.system.integration.substeps
        births = sim.emitters.births(sim.frame - 1, frame_dt)
        slots = sim.emitters.slots
        if slots.capacity > sim.state.capacity:
            sim.preflight_memory(slots.capacity)
            sim.state.grow(slots.capacity, min(sim.count, sim.state.capacity))
        n = len(births)
        if not n:
            return
        sim.invalidate_pairs()
        a = point_accel(sim, births.position, sim.frame - 0.5)
        tau = (births.advance * frame_dt)[:, None]
        position = births.position + births.velocity * tau + 0.5 * a * tau**2
        velocity = births.velocity + a * tau
        pos_mass = np.empty((n, 4), dtype=sim.real)
        pos_mass[:, :3] = position
        pos_mass[:, 3] = births.mass
        motion = motion_of(sim, position, velocity)
        if sim.state.motion == "particle_prev_pos":
            # Second-order start from the point forces (pairwise ones are left out).
            motion[:, :3] += 0.5 * sim.timestep**2 * a
        slot_death = np.stack([births.slots, births.death], axis=1).astype(np.int32)
        staging = self._staging(n)
        for buf, host in zip(staging, (pos_mass, motion, slot_death), strict=True):
            sim.launcher.upload(buf, host)
        s = sim.state
        color = birth = None
        if s.particle_color is not None:
            rgb = np.ones((n, 4), dtype=sim.real)
            rgb[:, :3] = births.color
            rgb[:, 3] = births.emitter
            color = self._extra("color", n, 4 * sim.plan.real_bytes)
            sim.launcher.upload(color, rgb)
        if s.particle_birth is not None:
            birth = self._extra("birth", n, sim.plan.real_bytes)
            sim.launcher.upload(birth, births.birth_time.astype(sim.real))
        sim.launcher.launch("spawn", sim.kernel("spawn.cl", "spawn"), n, s.particle_pos,
                            s.particle_motion, s.particle_mass, s.particle_death, *staging,
                            np.uint32(n), s.particle_color, color, s.particle_birth, birth)

    def _extra(self, name: str, n: int, row: int) -> cl.Buffer:
        """An upload buffer for the look's per-particle extras, grown and reused."""
        held = self._extras.get(name)
        if held is None or held[0] < n:
            size = max(n, 2 * (held[0] if held else 0))
            held = (size, cl.Buffer(self.sim.runtime.context, cl.mem_flags.READ_ONLY,
                                    size * row))
            self._extras[name] = held
        return held[1]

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
