"""The step as one fixed pipeline: :class:`Stepper` runs a :class:`~particles.engine.
build.Build`'s launches on a :class:`~particles.engine.state.SimState`.

Each launch is run by its role (:data:`~particles.plan.SPAWN`, ``PAIRS``, ``STAGE``,
``STARTUP``), never by its kernel's name: what a stage takes besides the arguments
every stage takes is declared by the integrator (:class:`~particles.integrators.Stage`).
A frame is ``substeps`` steps (each: the animated parameters, then the plan's substep
launches), the kill colliders' count, then the frame's launches (the births).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyopencl as cl

from particles.engine.births import Spawner, motion_of
from particles.engine.build import Build
from particles.engine.grid import NeighbourGrid
from particles.engine.state import SimState
from particles.initial import InitialState
from particles.look import particle_draws
from particles.params import pack, step_bytes
from particles.plan import GRID_KERNELS, PAIRS, SPAWN, STAGE, STARTUP, Launch
from particles.runtime import Runtime
from particles.runtime.launch import Launcher


class Stepper:
    """The kernels, the parameter buffer and the scratch buffers of one build on one
    device; every call takes the state it runs on."""

    def __init__(self, build: Build, runtime: Runtime, launcher: Launcher, seed: int,
                 check_memory: Callable[[int], None]) -> None:
        self.build = build
        self.runtime = runtime
        self.launcher = launcher
        self.seed = seed
        #: Refuses a capacity that would not fit, before the buffers grow to it.
        self._check_memory = check_memory
        self._kernels: dict[tuple[str, str], cl.Kernel] = {}
        real_bytes = build.plan.real_bytes
        self.params = cl.Buffer(runtime.context, cl.mem_flags.READ_ONLY,
                                build.params.size * real_bytes)
        self.spawner = Spawner(build.system, seed, runtime, launcher,
                               lambda: self.kernel("spawn.cl", "spawn"), self._grow)
        self.grid = (NeighbourGrid(runtime.context, real_bytes, runtime.work_group_size)
                     if build.builds("grid.cl") else None)
        self._scratch: cl.Buffer | None = None
        self._flags: cl.Buffer | None = None
        #: Kill colliders' count of the frame's deaths (device-side deaths, read back).
        self._kill_count: cl.Buffer | None = None
        self._runners = {SPAWN: lambda state, launch: self.spawner.spawn(state),
                         PAIRS: self._pair_launch, STAGE: self._stage, STARTUP: self._stage}

    # -- programs --------------------------------------------------------------------

    def kernel(self, source: str, name: str) -> cl.Kernel:
        """Kernel ``name`` of one of the build's programs, built with exactly its defines
        (the device's choices included, so launches read LANES from what was compiled)."""
        key = (source, name)
        if key not in self._kernels:
            self._kernels[key] = self.runtime.kernel(source, self.build.defines[source], name)
        return self._kernels[key]

    def build_programs(self) -> None:
        """Build the programs the plan builds at the start."""
        for program in self.build.plan.programs:
            if program.when == "at start":
                self.runtime.program(program.source, program.defines)

    def lane_items(self, state: SimState, source: str | None = None) -> int:
        """Work items of a launch of the integrator's kernels (or ``source``'s): one per
        LANES slots in use (kernels/lanes.h; the device's choice, see particles.runtime.tuning)."""
        return -(-state.count // self.build.lanes(source or self.build.integrator.source))

    # -- the start ---------------------------------------------------------------------

    def start(self, state: SimState, init: InitialState) -> None:
        """The initial particles onto the device, the parameters at time 0, the
        integrator's start and the bursts of frame 0 (part of the initial state)."""
        if state.buffers.particle_kill_list is not None:
            self._kill_count = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE, 4)
            self.launcher.fill(self._kill_count, np.uint32(0), 4)
        self.upload_params(0.0)
        self._upload_initial(state, init)
        for launch in self.build.at_start:
            self._runners[launch.role](state, launch)
        if any(e.bursts for e in self.build.system.emitters):
            self.spawner.spawn(state)

    def _upload_initial(self, state: SimState, init: InitialState) -> None:
        n = len(init.mass)
        if not n:
            return
        s, up, real = state.buffers, self.launcher.upload, state.buffers.real
        pos = np.zeros((n, 4), dtype=real)
        pos[:, :3] = init.position
        up(s.particle_pos, pos)
        up(s.particle_motion, motion_of(state, init.position, init.velocity))
        up(s.particle_mass, init.mass.astype(real))
        if s.particle_death is not None:
            up(s.particle_death, np.full(n, -1, np.int32))
        if s.particle_fixed is not None:
            up(s.particle_fixed, init.fixed.astype(np.uint8))
        if s.particle_color is not None:  # white, emitter -1: an initial particle
            color = np.ones((n, 4), dtype=real)
            color[:, 3] = -1
            if self.spawner.looks:  # the looks' size draw, of ids 0 .. n - 1
                color[:, 0] = particle_draws(np.arange(n), self.seed)
            up(s.particle_color, color)
        if s.particle_birth is not None:
            up(s.particle_birth, np.zeros(n, dtype=real))

    def upload_params(self, time: float) -> None:
        """The scene's numbers at ``time`` (frames) into the persistent parameter buffer."""
        values = pack(self.build.system, time, self.build.params).astype(self.build.real)
        self.launcher.upload(self.params, values, blocking=True)

    def _grow(self, state: SimState, capacity: int) -> None:
        self._check_memory(capacity)
        state.buffers.grow(capacity, min(state.count, state.capacity))

    # -- a frame -----------------------------------------------------------------------

    def step(self, state: SimState, frames: int) -> None:
        """Advance ``frames`` frames: ``substeps`` steps of the integrator each, then
        the frame's births."""
        build, clock = self.build, state.clock
        substeps = build.system.integration.substeps
        for _ in range(frames):
            for sub in range(substeps):
                if build.animated:
                    self.upload_params(clock.frame + sub / substeps)
                for launch in build.per_substep:
                    self._runners[launch.role](state, launch)
                clock.stepped()
            if self._kill_count is not None:
                self._collect_kills(state)
            clock.frame += 1
            # The frame's newborns, born during its steps, advanced to its end.
            for launch in build.per_frame:
                self._runners[launch.role](state, launch)

    def step_params(self, state: SimState, frame: int | None = None) -> bytes:
        """The ``step_params`` argument of this step's kernels (kernels/common.h)."""
        c = state.clock
        return step_bytes(self.build.real, dt=float(c.dt), dt_prev=float(c.dt_prev),
                          time=c.time, step_index=c.step_index,
                          frame=c.frame if frame is None else frame, seed=self.seed)

    def _common_args(self, state: SimState, frame: int | None = None) -> list:
        """The arguments every integrator kernel starts with (INTEGRATOR_ARGS)."""
        s = state.buffers
        args = [s.particle_pos, s.particle_motion, s.particle_death, s.particle_fixed,
                s.particle_pair_accel, self.params, np.uint32(state.count),
                self.step_params(state, frame), self._kill_count, s.particle_kill_list]
        if s.particle_group is not None:  # GROUPS: the last common argument
            args.append(s.particle_group)
        return args

    def _stage(self, state: SimState, launch: Launch) -> None:
        """An integrator stage (or its start): the common arguments, then those the
        stage declares."""
        args = self._common_args(state)
        if launch.rk_stage is not None:
            stage = self.build.integrator.stages[launch.rk_stage]
            args += [getattr(state.buffers, name) for name in stage.extra_args]
            args.append(np.int32(launch.rk_stage))
        self.launcher.launch(launch.kernel, self.kernel(launch.source, launch.kernel),
                             self.lane_items(state), *args)
        if launch.moves_positions:
            state.pairs_current = False

    def _collect_kills(self, state: SimState) -> None:
        """The slots kill colliders took this frame: freed on the host for reuse."""
        count = np.zeros(1, np.uint32)
        self.launcher.download(count, self._kill_count)
        n = int(count[0])
        if not n:
            return
        slots = np.empty(n, np.uint32)
        self.launcher.download(slots, state.buffers.particle_kill_list)
        state.slots.kill(slots, state.frame)
        self.launcher.fill(self._kill_count, np.uint32(0), 4)
        state.pairs_current = False

    # -- the pairwise forces -----------------------------------------------------------

    def _pair_launch(self, state: SimState, launch: Launch) -> None:
        """One launch of an evaluation of the pairwise forces (pairwise.cl, grid.cl). An
        evaluation the previous step left valid (leapfrog's reuse) is skipped whole."""
        if launch.cached and state.pairs_current:
            return
        state.pairs_current = False
        self._run_pairs(state, launch.kernel, launch.pair_at or "pos")
        if launch.closes_pairs:
            state.pairs_current = launch.pair_at in (None, "pos")

    def _run_pairs(self, state: SimState, kernel: str, at: str, frame: int | None = None
                   ) -> None:
        s = state.buffers
        if at == "stage_pos":
            pos, motion = s.particle_stage_pos, s.particle_stage_vel
        else:
            pos, motion = s.particle_pos, s.particle_motion
        step = self.step_params(state, frame)
        if kernel != "pair_forces":
            self.grid.run(kernel, self.kernel("grid.cl", kernel), self.launcher, pos=pos,
                          motion=motion, death=s.particle_death,
                          pair_accel=s.particle_pair_accel, params=self.params,
                          count=state.count, capacity=state.capacity, step=step)
            return
        self.launcher.launch("pair_forces", self.kernel("pairwise.cl", "pair_forces"),
                             state.count, pos, motion, s.particle_mass, s.particle_death,
                             s.particle_pair_accel, self.params, np.uint32(state.count), step)

    def pair_forces(self, state: SimState, frame: int | None = None) -> None:
        """A whole evaluation of the pairwise forces at the positions (outside the
        plan's steps)."""
        kernels = ["pair_forces"] if self.build.builds("pairwise.cl") else []
        if self.grid is not None:
            kernels += list(GRID_KERNELS)
        for kernel in kernels:
            self._run_pairs(state, kernel, "pos", frame)
        state.pairs_current = True

    # -- read-backs the kernels compute --------------------------------------------------

    def acceleration(self, state: SimState) -> np.ndarray:
        """a(p) for every slot in use, evaluated by the scene's own kernels, float64."""
        n = state.count
        out = np.zeros((n, 3))
        if not n:
            return out
        frame = state.clock.shown_frame
        if self.build.builds("pairwise.cl") or self.grid is not None:
            self.pair_forces(state, frame)
        size = state.capacity * 4 * self.build.plan.real_bytes
        if self._scratch is None or self._scratch.size < size:
            self._scratch = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE, size)
        source = self.build.integrator.source
        self.launcher.launch("acceleration", self.kernel(source, "acceleration"),
                             self.lane_items(state), *self._common_args(state, frame),
                             self._scratch)
        a = np.empty((n, 4), dtype=self.build.real)
        self.launcher.download(a, self._scratch)
        return a[:, :3].astype(np.float64)

    def check(self, state: SimState) -> tuple[int, int]:
        """Live particles with a non-finite position, and finite ones beyond the range
        limit: one pass over the positions on the device and an 8-byte read back."""
        if self._flags is None:
            self._flags = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE, 8)
        self.launcher.fill(self._flags, np.int32(0), 8)
        s = state.buffers
        self.launcher.launch("check_state", self.kernel("check.cl", "check_state"),
                             self.lane_items(state, "check.cl"), s.particle_pos,
                             s.particle_death, np.uint32(state.count),
                             np.int32(state.clock.shown_frame),
                             self.build.real(self.build.limit), self._flags)
        flags = np.zeros(2, np.int32)
        self.launcher.download(flags, self._flags)
        return int(flags[0]), int(flags[1])
