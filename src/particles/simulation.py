"""The one object users drive: :class:`Simulation`."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import numpy as np
import pyopencl as cl

from particles.emitters import EmitterManager
from particles.errors import SceneError, SimulationError
from particles.forces import point_force_params
from particles.initial import initial_state
from particles.plan import FramePlan, plan_frame
from particles.runtime import Runtime
from particles.scene.model import System
from particles.state import ParticleState

#: Part of the device's global memory the particle state may take (the rest is for the
#: renderer, the driver and other programs).
MEMORY_FRACTION = 0.8


class Simulation:
    """A scene running on one OpenCL device.

    >>> sim = Simulation(particles.load("systems/gravity.psys"))  # doctest: +SKIP
    >>> sim.step(10); sim.positions.shape                           # doctest: +SKIP

    ``device`` is a name substring or ``platform:device`` index (default: ``PYOPENCL_CTX``,
    else PoCL's CPU device); ``seed`` overrides the scene's ``seed``. The same scene,
    seed and device always give the same frames.
    """

    def __init__(self, system: System, device: str | cl.Device | None = None,
                 seed: int | None = None, runtime: Runtime | None = None) -> None:
        self.system = system
        self.seed = system.seed if seed is None else int(seed)
        self.plan: FramePlan = plan_frame(system)
        self.runtime = runtime or Runtime(device)
        if system.integration.precision == "float64" and not self.runtime.has_fp64:
            raise SceneError(
                f"{system.source or '<scene>'}: integration.precision: float64 is not "
                f"supported by {self.runtime.device_name}; expected float32 on this device.",
                path=str(system.source), json_path="integration.precision", value="float64",
                expected="float32 on this device",
            )
        self.frame = 0
        #: Kernel launches and bytes moved so far, counted where they happen.
        self.launch_counts: Counter[str] = Counter()
        self.bytes_up = 0
        self.bytes_down = 0

        initial_seq, emitter_seq = np.random.SeedSequence(self.seed).spawn(2)
        init = initial_state(system.initial_particles, np.random.default_rng(initial_seq))
        self.emitters = EmitterManager(system.emitters, np.random.default_rng(emitter_seq),
                                       len(init.mass))
        self._check_memory(self.emitters.slots.capacity)
        queue = self.runtime.queue
        self.state = ParticleState(self.runtime.context, queue, self.plan,
                                   self.emitters.slots.capacity)
        self.real = self.state.real
        self._programs = {p.source: self.runtime.program(p.source, p.defines)
                          for p in self.plan.programs if p.when == "at start"}
        self._kernels = {lc.kernel: cl.Kernel(self._programs[lc.source], lc.kernel)
                         for lc in self.plan.launches}
        params, _ = point_force_params(system, self.real)
        self._force_params = cl.Buffer(self.runtime.context,
                                       cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                                       hostbuf=params)
        self._launchers = {"spawn": self._spawn, "pair_forces": self._pair_forces,
                           "integrate": self._integrate}
        self._renderer = None
        self._staging_capacity = 0
        self._staging_bufs: tuple[cl.Buffer, cl.Buffer, cl.Buffer] | None = None
        self._upload_initial(init)
        self.dt = self.real(system.integration.timestep)
        self.dt_prev = self.dt
        self._step_index = 0

    # -- set-up ----------------------------------------------------------------------

    def _check_memory(self, capacity: int) -> None:
        need = capacity * self.plan.bytes_per_particle
        device = self.runtime.device
        largest = capacity * 4 * self.plan.real_bytes
        if need > MEMORY_FRACTION * device.global_mem_size or largest > device.max_mem_alloc_size:
            max_n = int(min(MEMORY_FRACTION * device.global_mem_size / self.plan.bytes_per_particle,
                            device.max_mem_alloc_size / (4 * self.plan.real_bytes)))
            spec = self.system.initial_particles
            grow = capacity > spec.total + 2048
            json_path = "emitters" if grow else (
                "initialParticles.particles" if spec.particles else "initialParticles.count")
            raise SceneError(
                f"{self.system.source or '<scene>'}: {json_path}: the scene needs {capacity:,} "
                f"particle slots ({need / 2**30:.2f} GiB), more than fits on "
                f"{self.runtime.device_name}; expected at most about {max_n:,} particles.",
                path=str(self.system.source), json_path=json_path, value=capacity,
                expected=f"at most {max_n} particles",
            )

    def _upload_initial(self, init) -> None:
        n = len(init.mass)
        if not n:
            return
        dt = self.system.integration.timestep
        pos = np.zeros((n, 4), dtype=self.real)
        pos[:, :3] = init.position
        prev = np.zeros((n, 4), dtype=self.real)
        # A first-order start from the given velocity: the first step moves by about v*dt.
        prev[:, :3] = init.position - init.velocity * dt
        self.bytes_up += self.state.upload("particle_pos", pos)
        self.bytes_up += self.state.upload("particle_prev_pos", prev)
        self.bytes_up += self.state.upload("particle_mass", init.mass.astype(self.real))
        if self.state.particle_death is not None:
            self.bytes_up += self.state.upload("particle_death", np.full(n, -1, np.int32))
        if self.state.particle_fixed is not None:
            self.bytes_up += self.state.upload("particle_fixed", init.fixed.astype(np.uint8))

    # -- the frame loop's pieces -----------------------------------------------------

    @property
    def count(self) -> int:
        """Slots in use (live or awaiting reuse): the range every kernel covers."""
        return self.emitters.slots.count

    def _launch(self, name: str, n: int, *args) -> None:
        if n:  # OpenCL rejects an empty range
            # A fixed work-group size, with the range rounded up (kernels guard gid >= count):
            # letting the driver choose makes PoCL compile a new variant for each new count.
            wg = self.runtime.work_group_size
            self._kernels[name](self.runtime.queue, (-(-n // wg) * wg,), (wg,), *args)
            self.launch_counts[name] += 1

    def _spawn(self) -> None:
        births = self.emitters.births(self.frame)
        slots = self.emitters.slots
        if slots.capacity > self.state.capacity:
            self._check_memory(slots.capacity)
            self.state.grow(slots.capacity, min(self.count, self.state.capacity))
        n = len(births)
        if not n:
            return
        dt = self.system.integration.timestep
        pos_mass = np.empty((n, 4), dtype=self.real)
        pos_mass[:, :3] = births.position
        pos_mass[:, 3] = births.mass
        prev = np.zeros((n, 4), dtype=self.real)
        prev[:, :3] = births.position - births.velocity * dt
        slot_death = np.stack([births.slots, births.death], axis=1).astype(np.int32)
        staging = self._staging(n)
        for buf, host in zip(staging, (pos_mass, prev, slot_death), strict=True):
            cl.enqueue_copy(self.runtime.queue, buf, host)
            self.bytes_up += host.nbytes
        s = self.state
        self._launch("spawn", n, s.particle_pos, s.particle_prev_pos, s.particle_mass,
                     s.particle_death, *staging, np.uint32(n))

    def _staging(self, n: int) -> tuple[cl.Buffer, cl.Buffer, cl.Buffer]:
        """Upload buffers for ``n`` newborns, grown geometrically and reused across frames."""
        if n > self._staging_capacity:
            self._staging_capacity = max(n, 2 * self._staging_capacity)
            ctx, rw = self.runtime.context, cl.mem_flags.READ_ONLY
            row = 4 * self.plan.real_bytes
            self._staging_bufs = (cl.Buffer(ctx, rw, self._staging_capacity * row),
                                  cl.Buffer(ctx, rw, self._staging_capacity * row),
                                  cl.Buffer(ctx, rw, self._staging_capacity * 8))
        return self._staging_bufs

    def _pair_forces(self) -> None:
        s = self.state
        self._launch("pair_forces", self.count, s.particle_pos, s.particle_prev_pos,
                     s.particle_mass, s.particle_death, s.particle_pair_accel,
                     np.uint32(self.count), np.int32(self.frame), self.dt_prev)

    def _integrate(self) -> None:
        s = self.state
        self._launch("integrate", self.count, s.particle_pos, s.particle_prev_pos, s.particle_death,
                     s.particle_fixed, s.particle_pair_accel, self._force_params,
                     np.uint32(self.count), np.int32(self.frame), self.dt, self.dt_prev,
                     np.uint32(self._step_index & 0xFFFFFFFF), np.uint32(self.seed & 0xFFFFFFFF))
        self.dt_prev = self.dt
        self._step_index += 1

    def step(self, frames: int = 1) -> None:
        """Advance ``frames`` frames: emit, then ``substeps`` force + integration steps each."""
        per_frame = [lc for lc in self.plan.launches if lc.per == "frame"]
        per_substep = [lc for lc in self.plan.launches if lc.per == "substep"]
        for _ in range(frames):
            for lc in per_frame:
                self._launchers[lc.kernel]()
            for _ in range(self.system.integration.substeps):
                for lc in per_substep:
                    self._launchers[lc.kernel]()
            self.frame += 1

    # -- reading the state back ------------------------------------------------------

    @property
    def _alive(self) -> np.ndarray:
        # The frame just simulated decides who is shown.
        return self.emitters.slots.alive_mask(max(self.frame - 1, 0) if self.frame else 0)

    @property
    def live_count(self) -> int:
        return int(self._alive.sum())

    def _download(self, name: str) -> np.ndarray:
        data = self.state.download(name, self.count)
        self.bytes_down += data.nbytes
        return data

    @property
    def positions(self) -> np.ndarray:
        """Positions of the live particles, (n, 3) float64 copy."""
        return self._download("particle_pos")[self._alive, :3].astype(np.float64)

    @property
    def velocities(self) -> np.ndarray:
        """Velocities of the live particles, (n, 3): ``(p - p_prev) / dt`` of the last step."""
        pos = self._download("particle_pos")[:, :3].astype(np.float64)
        prev = self._download("particle_prev_pos")[:, :3].astype(np.float64)
        return ((pos - prev) / float(self.dt_prev))[self._alive]

    @property
    def masses(self) -> np.ndarray:
        """Masses of the live particles, (n,) float64 copy."""
        return self._download("particle_mass")[self._alive].astype(np.float64)

    # -- output ----------------------------------------------------------------------

    @property
    def renderer(self):
        if self._renderer is None:
            from particles.render import Renderer

            self._renderer = Renderer(self.runtime, self.system.render,
                                      self.plan.source_defines("render.cl"))
        return self._renderer

    def render(self) -> np.ndarray:
        """The current frame as (h, w) float32 luminance, before clipping.

        Raises :class:`SimulationError` when a live particle is not finite.
        """
        shown = max(self.frame - 1, 0)
        result = self.renderer.render(self.state.particle_pos, self.count,
                                      self.state.particle_death, shown)
        self.bytes_down += result.image.nbytes + 4
        if result.nonfinite:
            raise SimulationError(
                f"frame {self.frame}: {result.nonfinite} particle(s) have non-finite positions "
                f"(the simulation blew up; try a smaller integration.timestep or more substeps)"
            )
        return result.image

    def run(self, frames: int, out: str | os.PathLike | None = "out", *,
            progress: bool = False, overwrite: bool = False):
        """Simulate ``frames`` frames, writing ``frame_0001.png``... into ``out`` (None: none)."""
        from particles.frames import run_frames

        return run_frames(self, frames, None if out is None else Path(out),
                          progress=progress, overwrite=overwrite)

    @property
    def device_name(self) -> str:
        return self.runtime.device_name
