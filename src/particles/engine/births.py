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

from collections.abc import Callable

import numpy as np
import pyopencl as cl

from particles.engine.state import SimState
from particles.look import look_of, particle_draws
from particles.reference.physics import in_group
from particles.runtime import Runtime
from particles.runtime.launch import Launcher
from particles.scene.curves import evaluated
from particles.scene.model import System


def motion_of(state: SimState, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The second half of the state for newborns: previous position or velocity.

    Verlet's previous position is ``p - v*dt``; the integrator's start (initial
    particles) or :func:`point_accel` (emitted ones) then add ``a*dt^2/2``."""
    out = np.zeros((len(position), 4), dtype=state.buffers.real)
    if state.buffers.stores_velocity:
        out[:, :3] = velocity
    else:
        out[:, :3] = position - velocity * state.clock.timestep
    return out


def point_accel(system: System, seed: int, time: float, position: np.ndarray,
                frame: float, emitter: np.ndarray | None = None) -> np.ndarray:
    """The point forces at host positions (their float64 references, at rest; curves at
    ``frame``, the kinds that depend on time at ``time``), for newborns' advance and
    second-order start. ``emitter`` (each particle's emitter index, -1 initial) keeps
    a force with an ``emitters`` list to the particles of its group."""
    a = np.zeros_like(position)
    still = np.zeros_like(position)
    for source, force in zip(system.forces, (evaluated(f, float(frame))
                                             for f in system.forces), strict=True):
        kind = force.kind
        if kind.needs_time:
            term = kind.accel(position, still, force, time=time, seed=seed)
        elif kind.is_point:
            term = kind.accel(position, still, force)
        else:
            continue
        if source.emitters is not None and emitter is not None:
            term = np.where(in_group(system, source, emitter)[:, None], term, 0.0)
        a += term
    return a



class Spawner:
    """The newborns of each frame onto the device (one per run): staging buffers reused
    across frames, and the ``spawn`` launch."""

    def __init__(self, system: System, seed: int, runtime: Runtime, launcher: Launcher,
                 kernel: Callable[[], cl.Kernel], grow: Callable[[SimState, int], None]
                 ) -> None:
        self.system = system
        self.seed = seed
        self.runtime = runtime
        self.launcher = launcher
        #: spawn.cl's kernel (built on first use), and how the state grows its buffers.
        self._kernel = kernel
        self._grow = grow
        self._capacity = 0
        self._buffers: tuple[cl.Buffer, cl.Buffer, cl.Buffer] | None = None
        self._extras: dict[str, tuple[int, cl.Buffer]] = {}
        self.looks = look_of(system).looks

    def spawn(self, state: SimState) -> None:
        """The newborns of the frame just stepped (from ``frame - 1`` to ``frame``; at
        the start, the bursts of frame 0)."""
        clock = state.clock
        frame_dt = clock.timestep * self.system.integration.substeps
        births = state.emitters.births(clock.frame - 1, frame_dt)
        if state.slots.capacity > state.capacity:
            self._grow(state, state.slots.capacity)
        n = len(births)
        if not n:
            return
        state.pairs_current = False
        s, real = state.buffers, state.buffers.real
        a = point_accel(self.system, self.seed, clock.time, births.position, clock.frame - 0.5,
                        births.emitter)
        tau = (births.advance * frame_dt)[:, None]
        position = births.position + births.velocity * tau + 0.5 * a * tau**2
        velocity = births.velocity + a * tau
        pos_mass = np.empty((n, 4), dtype=real)
        pos_mass[:, :3] = position
        pos_mass[:, 3] = births.mass
        motion = motion_of(state, position, velocity)
        if not s.stores_velocity:
            # Second-order start from the point forces (pairwise ones are left out).
            motion[:, :3] += 0.5 * clock.timestep**2 * a
        slot_death = np.stack([births.slots, births.death], axis=1).astype(np.int32)
        staging = self._staging(n, s.real_bytes)
        for buf, host in zip(staging, (pos_mass, motion, slot_death), strict=True):
            self.launcher.upload(buf, host)
        color = birth = group = None
        if s.particle_color is not None:
            rgb = np.ones((n, 4), dtype=real)
            rgb[:, :3] = births.color
            rgb[:, 3] = births.emitter
            if self.looks:
                # The emitters' looks hold their colours: x is each particle's size draw.
                rgb[:, 0] = particle_draws(state.slots.slot_id[births.slots], self.seed)
            color = self._extra("color", n, 4 * s.real_bytes)
            self.launcher.upload(color, rgb)
        if s.particle_birth is not None:
            birth = self._extra("birth", n, s.real_bytes)
            self.launcher.upload(birth, births.birth_time.astype(real))
        if s.particle_group is not None:
            group = self._extra("group", n, 4)
            self.launcher.upload(group, (np.asarray(births.emitter) + 1).astype(np.int32))
        self.launcher.launch("spawn", self._kernel(), n, s.particle_pos, s.particle_motion,
                             s.particle_mass, s.particle_death, *staging, np.uint32(n),
                             s.particle_color, color, s.particle_birth, birth,
                             s.particle_group, group)

    def _extra(self, name: str, n: int, row: int) -> cl.Buffer:
        """An upload buffer for the look's per-particle extras, grown and reused."""
        held = self._extras.get(name)
        if held is None or held[0] < n:
            size = max(n, 2 * (held[0] if held else 0))
            held = (size, cl.Buffer(self.runtime.context, cl.mem_flags.READ_ONLY, size * row))
            self._extras[name] = held
        return held[1]

    def _staging(self, n: int, real_bytes: int) -> tuple[cl.Buffer, cl.Buffer, cl.Buffer]:
        """Upload buffers for ``n`` newborns, grown geometrically and reused across frames."""
        if n > self._capacity or self._buffers is None:
            self._capacity = max(n, 2 * self._capacity)
            ctx, ro = self.runtime.context, cl.mem_flags.READ_ONLY
            row = 4 * real_bytes
            self._buffers = (cl.Buffer(ctx, ro, self._capacity * row),
                             cl.Buffer(ctx, ro, self._capacity * row),
                             cl.Buffer(ctx, ro, self._capacity * 8))
        return self._buffers
