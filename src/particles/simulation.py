"""The one object users drive: :class:`Simulation`.

Three layers, as in NVIDIA Warp's ``sim``: the scene description (:class:`System`,
frozen), the built device-backed system (the plan's programs, the parameter buffer, the
renderer; built once) and the per-frame state (:class:`~particles.state.ParticleState`,
the step counters). The frame plan (:mod:`particles.plan`) decides every launch; this
module dispatches them through a table of handlers (:attr:`Simulation._handlers`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping

import numpy as np
import pyopencl as cl

from particles import births, diagnostics, preflight
from particles.births import Spawner
from particles.emitters import EmitterManager
from particles.errors import DeviceError, SceneError, SimulationError
from particles.grid import NeighbourGrid
from particles.initial import InitialState, initial_state
from particles.integrators import INTEGRATORS
from particles.messages import shown
from particles.params import layout as param_layout
from particles.params import pack, step_bytes, varies_in_time
from particles.plan import (
    FRAME,
    GRID_KERNELS,
    PAIR_KERNELS,
    START,
    SUBSTEP,
    FramePlan,
    Launch,
    plan_frame,
    shared_defines,
)
from particles.runtime import Runtime
from particles.runtime.launch import Launcher
from particles.scene.curves import Curve
from particles.scene.model import System
from particles.state import ParticleState

#: The range limit of positions, by bytes per real: past it a coordinate's square
#: overflows (float32) or nearly so, so forces on the particle and its image are
#: meaningless. A live particle beyond it is an error (:meth:`Simulation.check`); the
#: message says "blew up" only when it got there by flying off (:data:`STILL_FRACTION`).
EXPLOSION_LIMIT = {4: 1e18, 8: 1e150}

#: A particle beyond the range limit whose last step moved it by at most this fraction
#: of its distance from the origin is standing there (placed by the scene, or drifting
#: slowly), not flying off: an instability grows a position by a large fraction of
#: itself per step, and even a constant velocity that reached the limit from near the
#: origin moves 1 / (steps so far) of it per step, more than this before a million steps.
STILL_FRACTION = 1e-6


class Simulation:
    """A scene running on one OpenCL device.

    >>> sim = Simulation(particles.load("systems/gravity.psys"))  # doctest: +SKIP
    >>> sim.step(10); sim.positions.shape                           # doctest: +SKIP

    ``device`` is a name substring or ``platform:device`` index (default: ``PYOPENCL_CTX``,
    else PoCL's CPU device); ``seed`` overrides the scene's ``seed``. The same scene,
    seed and device always give the same frames.

    ``system`` is a :class:`System` (from :func:`particles.load`), a ``.psys`` path (read
    with :func:`particles.load`) or a dict of a scene's keys, as in the file (built with
    :func:`particles.from_dict`). ``seed`` is a whole number from 0 to 2**63 - 1, all of
    whose bits key the random streams. Misuse is a :class:`TypeError` or
    :class:`ValueError` saying what was expected.

    A state found non-finite (by :meth:`check`, a rendered frame or reading
    :attr:`positions` / :attr:`velocities`) is a :class:`SimulationError` from then on:
    nothing more is read or drawn from it.
    """

    def __init__(self, system: System | str | os.PathLike | Mapping,
                 device: str | cl.Device | None = None,
                 seed: int | None = None, runtime: Runtime | None = None, *,
                 second_order_start: bool = True) -> None:
        system = _scene_of(system)
        _check_device(device, runtime)
        self.system = system
        #: The scene as given (self.system may later hold the view a pre-roll chose).
        self._given = system
        self._digest: str | None = None
        self.seed = system.seed if seed is None else _checked_seed(seed)
        self.integrator = INTEGRATORS[system.integration.kernel]
        self.runtime = runtime or Runtime(device)
        if system.integration.precision == "float64" and not self.runtime.has_fp64:
            raise SceneError(
                f"{shown(system.source or '<scene>')}: integration.precision: float64 is not "
                f"supported by {self.runtime.device_name}; expected float32 on this device.",
                path=str(system.source), json_path="integration.precision", value="float64",
                expected="float32 on this device",
            )
        #: What every frame compiles, launches and copies, on this device. Every program
        #: of it is checked in a child process first; one that crashes the device's
        #: compiler narrows the vectors and the plan is made again (Runtime.settle).
        self.plan: FramePlan = self.runtime.settle(lambda traits: plan_frame(system, traits))
        #: Counted launches and transfers (the renderer's too).
        self.launcher = Launcher(self.runtime)
        #: Frames simulated so far.
        self.frame = 0
        #: The message of the SimulationError that found the state non-finite, if one did.
        self._broken: str | None = None
        #: What the frames need once the simulation renders (depth, written), counted by
        #: every memory check from then on (None: it has not rendered).
        self._rendering: tuple[bool, bool] | None = None
        self.state: ParticleState | None = None

        # Checked before anything is allocated, on the device or on the host.
        total = system.initial_particles.total
        self.preflight_memory(EmitterManager.initial_capacity(system.emitters, total))
        # The initial particles' stream; each emitter has its own (particles.emitters).
        initial_seq = np.random.SeedSequence(self.seed, spawn_key=(0,))
        self.emitters = EmitterManager(system.emitters, self.seed, total)
        init = initial_state(system.initial_particles, np.random.default_rng(initial_seq))
        self.state = ParticleState(self.runtime.context, self.runtime.queue, system,
                                   self.emitters.slots.capacity)
        self.real = self.state.real
        self._defines = {p.source: p.defines for p in self.plan.programs}
        self._kernels: dict[tuple[str, str], cl.Kernel] = {}
        self._params_layout = param_layout(system)
        self._animated = varies_in_time(system)
        self._params = cl.Buffer(self.runtime.context, cl.mem_flags.READ_ONLY,
                                 self._params_layout.size * self.state.real_bytes)
        self._renderer = None
        self._spawner = Spawner(self)
        self._scratch: cl.Buffer | None = None
        self._flags: cl.Buffer | None = None
        self._timestep = float(system.integration.timestep)
        self._time = 0.0
        self.dt = self.real(self._timestep)
        self.dt_prev = self.dt
        self._step_index = 0
        #: Whether particle_pair_accel holds the pairwise forces at the current positions.
        self._pairs_current = False
        #: The plan's launches, by the kernel they launch (default: an integrator stage).
        self._handlers = {"spawn": self._spawn,
                          **{k: self._pair_launch for k in PAIR_KERNELS}}
        self._grid = NeighbourGrid(self) if "grid.cl" in self._defines else None
        self._per_frame = [lc for lc in self.plan.launches if lc.per == FRAME]
        #: Kill colliders' count of the frame's deaths (device-side deaths, read back).
        self._kill_count: cl.Buffer | None = None
        if self.state.particle_kill_list is not None:
            self._kill_count = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE, 4)
            self.launcher.fill(self._kill_count, np.uint32(0), 4)
        self._per_substep = [lc for lc in self.plan.launches if lc.per == SUBSTEP]
        for program in self.plan.programs:
            if program.when == "at start":
                self.runtime.program(program.source, program.defines)
        self._upload_params(0.0)
        preflight.warn_precision(self.plan, init, self._timestep)
        self._upload_initial(init)
        #: The last frame whose state a check found healthy (None: none yet). The frame
        #: loop checks every written frame; a run writing none checks only at its end.
        within = np.all(np.abs(init.position) <= self._limit)  # False for NaN too
        self._healthy_frame: int | None = 0 if within else None
        for launch in self.plan.launches:
            if launch.per == START and (second_order_start or launch.kernel != "verlet_start"):
                self._dispatch(launch)
        if any(e.bursts for e in system.emitters):
            self._spawner.spawn()  # the bursts of frame 0: part of the initial state

    # -- counters ----------------------------------------------------------------------

    @property
    def scene_digest(self) -> str:
        """A digest of the scene as given (what a checkpoint must have been made from)."""
        if self._digest is None:
            from particles.checkpoint import scene_digest

            self._digest = scene_digest(self._given)
        return self._digest

    @property
    def scene_source(self):
        """The file the scene was read from (None: built in memory)."""
        return self._given.source

    @property
    def launch_counts(self):
        """Launches of each kernel so far (the renderer's included)."""
        return self.launcher.counts

    @property
    def bytes_up(self) -> int:
        return self.launcher.bytes_up

    @property
    def bytes_down(self) -> int:
        return self.launcher.bytes_down

    # -- set-up ----------------------------------------------------------------------

    def _kernel(self, source: str, name: str) -> cl.Kernel:
        key = (source, name)
        if key not in self._kernels:
            # Built with exactly the plan's defines (the device's choices included), so
            # that launches read LANES from what was compiled.
            self._kernels[key] = self.runtime.kernel(source, self._defines[source], name)
        return self._kernels[key]

    def _lane_items(self, source: str | None = None) -> int:
        """Work items of a launch of the integrator's kernels (or ``source``'s): one per
        LANES slots in use (kernels/lanes.h; the device's choice, see particles.tuning)."""
        source = source or self.integrator.source
        return -(-self.count // int(self._defines[source].get("LANES", 1)))

    def preflight_memory(self, capacity: int) -> None:
        """Refuse ``capacity`` slots that would not fit (before allocating them), with
        the buffers of the frames once the simulation renders (:meth:`preflight_render`)."""
        render = None
        if self._rendering is not None:
            render = self._render_footprint(capacity, *self._rendering)
        preflight.check_memory(self.plan, self.runtime.device, self.runtime.device_name,
                               capacity, render)

    def preflight_render(self, depth: bool = False, written: bool = False) -> None:
        """Refuse rendering frames (``depth``: and their depth; ``written``: handed to
        frame writers) that would not fit beside the particles, before any of it is
        allocated; from then on every memory check (the slots' growth) counts them."""
        wanted = (depth or (self._rendering or (False, False))[0],
                  written or (self._rendering or (False, False))[1])
        if wanted == self._rendering:
            return
        capacity = self.state.capacity if self.state is not None else 0
        preflight.check_memory(self.plan, self.runtime.device, self.runtime.device_name,
                               capacity, self._render_footprint(capacity, *wanted))
        self._rendering = wanted

    def _render_footprint(self, capacity: int, depth: bool, written: bool):
        from particles.plan import Footprint
        from particles.render.look import look_of
        from particles.render.pipeline import render_footprint

        render = self.system.render.static  # what the renderer is built for
        footprint = render_footprint(render, self.runtime.traits, self.plan.real_bytes,
                                     look_of(self.system), capacity, depth)
        if written:
            w, h = render.resolution
            samples = w * h * (3 if self.system.colored else 1) + (w * h if depth else 0)
            footprint += Footprint(host=samples * preflight.HOST_BYTES_PER_WRITTEN_SAMPLE)
        return footprint

    def kernel(self, source: str, name: str) -> cl.Kernel:
        """Kernel ``name`` of one of the plan's programs, built with its defines."""
        return self._kernel(source, name)

    def invalidate_pairs(self) -> None:
        """The pairwise forces no longer match the positions (particles were born)."""
        self._pairs_current = False

    def _upload_initial(self, init: InitialState) -> None:
        n = len(init.mass)
        if not n:
            return
        s, up = self.state, self.launcher.upload
        pos = np.zeros((n, 4), dtype=self.real)
        pos[:, :3] = init.position
        up(s.particle_pos, pos)
        up(s.particle_motion, births.motion_of(self, init.position, init.velocity))
        up(s.particle_mass, init.mass.astype(self.real))
        if s.particle_death is not None:
            up(s.particle_death, np.full(n, -1, np.int32))
        if s.particle_fixed is not None:
            up(s.particle_fixed, init.fixed.astype(np.uint8))
        if s.particle_color is not None:  # white, emitter -1: an initial particle
            color = np.ones((n, 4), dtype=self.real)
            color[:, 3] = -1
            up(s.particle_color, color)
        if s.particle_birth is not None:
            up(s.particle_birth, np.zeros(n, dtype=self.real))

    def _upload_params(self, time: float) -> None:
        """The scene's numbers at ``time`` (frames) into the persistent parameter buffer."""
        values = pack(self.system, time, self._params_layout).astype(self.real)
        self.launcher.upload(self._params, values, blocking=True)

    # -- time --------------------------------------------------------------------------

    @property
    def timestep(self) -> float:
        """The integration step; may be changed between frames (Verlet then uses
        Dummer's time-corrected form, with ``dt_prev`` the step before)."""
        return self._timestep

    @timestep.setter
    def timestep(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                             np.floating)):
            raise TypeError(f"timestep must be a number, not {value!r}")
        value = float(value)
        if not (np.isfinite(value) and value > 0):
            raise SceneError(f"timestep: got {value}; expected a finite number > 0.",
                             json_path="integration.timestep", value=value,
                             expected="a finite number > 0")
        self._timestep = value
        self.dt = self.real(value)

    @property
    def time(self) -> float:
        """Simulated time so far (the sum of the steps taken)."""
        return self._time

    def _step(self, frame: int | None = None) -> bytes:
        """The ``step_params`` argument of this step's kernels (kernels/common.h)."""
        return step_bytes(self.real, dt=float(self.dt), dt_prev=float(self.dt_prev),
                          time=self._time, step_index=self._step_index,
                          frame=self.frame if frame is None else frame, seed=self.seed)

    # -- the frame loop's pieces -----------------------------------------------------

    @property
    def count(self) -> int:
        """Slots in use (live or awaiting reuse): the range every kernel covers."""
        return self.emitters.slots.count

    def _dispatch(self, launch: Launch) -> None:
        """Run one start, frame or substep launch of the plan (the written-frame ones run
        from :meth:`check` and the renderer)."""
        self._handlers.get(launch.kernel, self._integrator_kernel)(launch)

    def _spawn(self, launch: Launch) -> None:
        self._spawner.spawn()

    @property
    def params_buffer(self) -> cl.Buffer:
        """The scene's numbers on the device (particles.params)."""
        return self._params

    def _pair_launch(self, launch: Launch) -> None:
        """One launch of an evaluation of the pairwise forces (pairwise.cl, grid.cl). An
        evaluation the previous step left valid (leapfrog's reuse) is skipped whole."""
        if launch.cached and self._pairs_current:
            return
        self._pairs_current = False
        self._run_pair_kernel(launch.kernel, launch.pair_at or "pos")
        if launch.closes_pairs:
            self._pairs_current = launch.pair_at in (None, "pos")

    def _run_pair_kernel(self, kernel: str, at: str, frame: int | None = None) -> None:
        if kernel != "pair_forces":
            self._grid.run(kernel, at, frame)
            return
        s = self.state
        if at == "stage_pos":
            pos, motion = s.particle_stage_pos, s.particle_stage_vel
        else:
            pos, motion = s.particle_pos, s.particle_motion
        self.launcher.launch("pair_forces", self._kernel("pairwise.cl", "pair_forces"),
                             self.count, pos, motion, s.particle_mass, s.particle_death,
                             s.particle_pair_accel, self._params, np.uint32(self.count),
                             self._step(frame))

    def _pair_forces(self, at: str, frame: int | None = None) -> None:
        """A whole evaluation of the pairwise forces at ``at`` (outside the plan's steps)."""
        kernels = []
        if "pairwise.cl" in self._defines:
            kernels.append("pair_forces")
        if self._grid is not None:
            kernels += list(GRID_KERNELS)
        for kernel in kernels:
            self._run_pair_kernel(kernel, at, frame)
        self._pairs_current = at == "pos"

    def _integrator_args(self, frame: int | None = None) -> list:
        """The arguments every integrator kernel starts with (INTEGRATOR_ARGS)."""
        s = self.state
        return [s.particle_pos, s.particle_motion, s.particle_death, s.particle_fixed,
                s.particle_pair_accel, self._params, np.uint32(self.count), self._step(frame),
                self._kill_count, s.particle_kill_list]

    def _integrator_kernel(self, launch: Launch) -> None:
        s = self.state
        args = self._integrator_args()
        if launch.rk_stage is not None:
            args += [s.particle_stage_pos, s.particle_stage_vel, s.particle_rk_dx,
                     s.particle_rk_dv, np.int32(launch.rk_stage)]
        self.launcher.launch(launch.kernel, self._kernel(launch.source, launch.kernel),
                             self._lane_items(), *args)
        if launch.kernel != "kick":  # only leapfrog's closing kick leaves positions alone
            self._pairs_current = False

    def step(self, frames: int = 1) -> None:
        """Advance ``frames`` frames: emit, then ``substeps`` steps of the integrator each."""
        from particles.scene.limits import frames_from

        frames = frames_from(self.frame, frames, "step() frames")
        per_frame, per_substep = self._per_frame, self._per_substep
        substeps = self.system.integration.substeps
        for _ in range(frames):
            for sub in range(substeps):
                if self._animated:
                    self._upload_params(self.frame + sub / substeps)
                for lc in per_substep:
                    self._dispatch(lc)
                self.dt_prev = self.dt
                self._time += float(self.dt)  # the step the device took, in its precision
                self._step_index += 1
            if self._kill_count is not None:
                self._collect_kills()
            self.frame += 1
            # The frame's newborns, born during its steps, advanced to its end.
            for lc in per_frame:
                self._dispatch(lc)

    def _collect_kills(self) -> None:
        """The slots kill colliders took this frame: freed on the host for reuse."""
        count = np.zeros(1, np.uint32)
        self.launcher.download(count, self._kill_count)
        n = int(count[0])
        if not n:
            return
        slots = np.empty(n, np.uint32)
        self.launcher.download(slots, self.state.particle_kill_list)
        self.emitters.slots.kill(slots, self.frame)
        self.launcher.fill(self._kill_count, np.uint32(0), 4)
        self._pairs_current = False

    def reverse(self) -> None:
        """Reverse time: negate every velocity (Verlet: make the next position the previous).

        Running ``n`` steps, reversing and running ``n`` more returns a time-reversible
        integrator (verlet, leapfrog) to its start up to round-off. Assumes the timestep
        did not change in the last step.
        """
        s, q = self.state, self.runtime.queue
        n = self.count
        if not n:
            return
        if s.motion == "particle_vel":
            vel = s.download("particle_vel", n)
            vel[:, :3] *= -1
            s.upload("particle_vel", vel)
        else:
            # Position Verlet runs backward from (x_N, x_{N+1}): its "previous" position
            # in reversed time is the next one, x_{N+1} = 2 x_N - x_{N-1} + a(x_N) dt^2.
            pos, prev = s.download("particle_pos", n), s.download("particle_prev_pos", n)
            nxt = pos.astype(np.float64)
            a = self._device_accel()
            nxt[:, :3] = 2 * nxt[:, :3] - prev[:, :3] + a * self._timestep**2
            if s.particle_fixed is not None:
                fixed = s.download("particle_fixed", n).astype(bool)
                nxt[fixed] = pos[fixed]
            s.upload("particle_prev_pos", nxt.astype(self.real))
        q.finish()
        self._pairs_current = False

    def check(self) -> None:
        """Raise :class:`SimulationError` if a live particle is non-finite or beyond the
        range limit (:data:`EXPLOSION_LIMIT`); one pass over the positions on the device
        and an 8-byte read back."""
        self._raise_if_known_broken()
        if not self.count:
            self._healthy_frame = self.frame
            return
        if self._flags is None:
            self._flags = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE, 8)
        self.launcher.fill(self._flags, np.int32(0), 8)
        self.launcher.launch("check_state", self._kernel("check.cl", "check_state"),
                             self._lane_items("check.cl"), self.state.particle_pos,
                             self.state.particle_death, np.uint32(self.count),
                             np.int32(self._shown_frame), self.real(self._limit), self._flags)
        flags = np.zeros(2, np.int32)
        self.launcher.download(flags, self._flags)
        self._raise_if_broken(int(flags[0]), int(flags[1]))

    @property
    def _limit(self) -> float:
        return EXPLOSION_LIMIT[self.plan.real_bytes]

    def _raise_if_known_broken(self) -> None:
        if self._broken is not None:
            raise SimulationError(self._broken)

    def _raise_if_broken(self, nonfinite: int, exploded: int, what: str = "positions") -> None:
        """The verdict of a state check: ``nonfinite`` live particles whose ``what`` is not
        finite, ``exploded`` finite ones beyond the range limit. A healthy state is
        remembered as such; a non-finite one for good (:attr:`_broken`).

        "Blew up" is said only of a state with something non-finite or flying off beyond
        the limit; particles that stand there (:data:`STILL_FRACTION`) are the scene's
        placement, and the message says so. The frame named is the one the check ran at;
        where earlier frames went unchecked the message gives the range it happened in."""
        if not (nonfinite or exploded):
            self._healthy_frame = self.frame
            return
        limit = f"{float(self._limit):.0e}"
        still = self._count_still_far() if exploded else 0
        parts = []
        if nonfinite:
            parts.append(f"{nonfinite:,} particle(s) with non-finite {what}")
        if exploded:
            parts.append(f"{exploded:,} particle(s) beyond |x| = {limit}"
                         + (f", {still:,} of them standing still" if still else ""))
        if not nonfinite and still == exploded:
            precision = self.system.integration.precision
            fix = f"keep the scene within {limit} of the origin"
            if precision == "float32":
                fix += ' or set "integration": {"precision": "float64"}'
            raise SimulationError(
                f"frame {self.frame}: {exploded:,} particle(s) stand beyond |x| = {limit}, the "
                f"range limit of {precision} positions (past it squared distances overflow, "
                f"so the forces on them and their image are meaningless). They are not "
                f"moving: this is where the scene put them, not an instability. Nothing was "
                f"written from this state; {fix}.")
        healthy, now = self._healthy_frame, self.frame
        if healthy is not None and healthy >= now - 1:
            when = f"frame {now}: the simulation blew up"
        elif healthy is None:
            when = f"frame {now}: the simulation blew up (found by the first state check)"
        else:
            when = (f"frame {now}: the simulation blew up in frames {healthy + 1}-{now} (found "
                    f"at frame {now}, the first state check since frame {healthy}; a run "
                    f"checks every frame it writes, one writing none only its last)")
        message = (
            f"{when}: {', '.join(parts)}; nothing was written from this state. The "
            f"integration is unstable here: try a smaller integration.timestep (now "
            f"{self._timestep:g}) or more integration.substeps.")
        if nonfinite:
            self._broken = message
        raise SimulationError(message)

    def _count_still_far(self) -> int:
        """Live particles beyond the range limit that their last step moved by at most
        STILL_FRACTION of their distance (read back: only ever on the way to an error)."""
        pos = self.download("particle_pos")[:, :3].astype(np.float64)
        if self.state.motion == "particle_vel":
            moved = self.download("particle_vel")[:, :3] * float(self.dt_prev)
        else:
            moved = pos - self.download("particle_prev_pos")[:, :3]
        with np.errstate(invalid="ignore", over="ignore"):
            size = np.abs(pos).max(axis=1)
            far = self.alive_mask & np.isfinite(size) & (size > self._limit)
            still = np.abs(moved).max(axis=1) <= STILL_FRACTION * size  # NaN: not still
        return int((far & still).sum())

    def _finite_or_raise(self, values: np.ndarray, what: str) -> np.ndarray:
        """``values`` (live particles' rows), after making sure they are all finite: one
        reduction on the healthy path (a sum of finite reals can overflow only in
        float64's far range, then the rows are counted exactly)."""
        with np.errstate(invalid="ignore", over="ignore"):
            if np.isfinite(values.sum()):
                return values
            bad = int((~np.isfinite(values).all(axis=1)).sum())
        if bad:
            self._raise_if_broken(bad, 0, what)
        return values

    # -- reading the state back ------------------------------------------------------

    @property
    def _shown_frame(self) -> int:
        # The death index a kernel compares is the last frame a particle is seen at, so
        # the state at time t shows the particles with t - 1 < death (t = self.frame).
        return self.frame - 1

    @property
    def alive_mask(self) -> np.ndarray:
        """Which slots in use hold a live particle now."""
        return self.emitters.slots.alive_mask(self._shown_frame)

    _alive = alive_mask

    @property
    def live_count(self) -> int:
        return int(self.alive_mask.sum())

    def download(self, name: str) -> np.ndarray:
        """Slots in use of one state buffer (``particle_pos``...), counted."""
        data = self.state.download(name, self.count)
        self.launcher.bytes_down += data.nbytes
        return data

    _download = download

    @property
    def positions(self) -> np.ndarray:
        """Positions of the live particles, (n, 3) float64 copy. A non-finite one is a
        :class:`SimulationError` (finite ones beyond the range limit are returned)."""
        self._raise_if_known_broken()
        pos = self.download("particle_pos")[self.alive_mask, :3].astype(np.float64)
        return self._finite_or_raise(pos, "positions")

    @property
    def velocities(self) -> np.ndarray:
        """Velocities of the live particles, (n, 3) float64 copy.

        Position Verlet stores no velocity: it is estimated to second order as
        ``(p - p_prev) / dt_prev + a(p) * dt_prev / 2`` (what velocity Verlet carries).
        A non-finite one is a :class:`SimulationError`.
        """
        self._raise_if_known_broken()
        if self.state.motion == "particle_vel":
            vel = self.download("particle_vel")[self.alive_mask, :3].astype(np.float64)
            return self._finite_or_raise(vel, "velocities")
        pos = self.download("particle_pos")[:, :3].astype(np.float64)
        prev = self.download("particle_prev_pos")[:, :3].astype(np.float64)
        dt_prev = float(self.dt_prev)
        with np.errstate(invalid="ignore", over="ignore"):  # a broken state: raised below
            v = (pos - prev) / dt_prev + self._device_accel() * (dt_prev / 2)
        if self.state.particle_fixed is not None:
            v[self.download("particle_fixed").astype(bool)] = 0.0
        return self._finite_or_raise(v[self.alive_mask], "velocities")

    def _device_accel(self) -> np.ndarray:
        """a(p) for every slot in use, evaluated by the scene's own kernels."""
        n = self.count
        out = np.zeros((n, 3))
        if not n:
            return out
        if "pairwise.cl" in self._defines or self._grid is not None:
            self._pair_forces("pos", self._shown_frame)
        size = self.state.capacity * 4 * self.plan.real_bytes
        if self._scratch is None or self._scratch.size < size:
            self._scratch = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE, size)
        self.launcher.launch("acceleration", self._kernel(self.integrator.source, "acceleration"),
                             self._lane_items(), *self._integrator_args(self._shown_frame),
                             self._scratch)
        a = np.empty((n, 4), dtype=self.real)
        self.launcher.download(a, self._scratch)
        return a[:, :3].astype(np.float64)

    @property
    def ids(self) -> np.ndarray:
        """Each live particle's id (int64; unique, and the same for its whole life),
        in the order of :attr:`positions`: the initial particles 0, 1, ..., then every
        newborn the next number. Kept on the host: reading it copies nothing back."""
        return self.emitters.slots.slot_id[: self.count][self.alive_mask].copy()

    @property
    def ages(self) -> np.ndarray:
        """Each live particle's age in frames since its birth (fractional: births happen
        through a frame; the initial particles were born at frame 0)."""
        birth = self.emitters.slots.slot_birth[: self.count][self.alive_mask]
        return float(self.frame) - birth

    @property
    def emitter_indices(self) -> np.ndarray:
        """Which emitter each live particle came from (its index in ``emitters``; -1 for
        an initial particle), int32."""
        return self.emitters.slots.slot_emitter[: self.count][self.alive_mask].copy()

    @property
    def colors(self) -> np.ndarray | None:
        """Each live particle's own colour, (n, 3) float64 linear RGB (its emitter's
        ``color``; white for initial particles and emitters without one), in the order of
        :attr:`positions`; None for a grey scene, which stores no colour."""
        if self.state.particle_color is None:
            return None
        return self.download("particle_color")[self.alive_mask, :3].astype(np.float64)

    @property
    def masses(self) -> np.ndarray:
        """Masses of the live particles, (n,) float64 copy."""
        return self.download("particle_mass")[self.alive_mask].astype(np.float64)

    # -- diagnostics (host, float64) ---------------------------------------------------

    def energy_terms(self) -> dict[str, float]:
        """Kinetic, potential and total energy in float64 (fixed wells are external)."""
        return diagnostics.energy_terms(self)

    def energy(self) -> float:
        """Total energy (kinetic + potential), float64 on the host."""
        return self.energy_terms()["total"]

    def angular_momentum(self) -> np.ndarray:
        """Total angular momentum about the origin, ``sum m r x v``, float64 3-vector."""
        return diagnostics.angular_momentum(self)

    # -- output ----------------------------------------------------------------------

    @property
    def renderer(self):
        """The renderer of the scene's ``render`` settings (built on first use)."""
        if self._renderer is None:
            from particles.render import Renderer
            from particles.render.auto import preroll_frames, resolve
            from particles.render.look import look_of, look_params, tint_defines

            # Before the pre-roll (which renders too) and before a buffer is made.
            self.preflight_render()
            if preroll_frames(self.system):
                # The default view and exposure "auto", chosen from a pre-roll of the run
                # (particles.render.auto), before the first frame is drawn.
                from dataclasses import replace

                resolved = resolve(self.system, self.runtime, self.seed)
                self.system = replace(self.system,
                                      render=replace(resolved, auto_view=False))
                # The chosen view can change what rendering runs (auto's method).
                self.plan = self.runtime.settle(
                    lambda traits: plan_frame(self.system, traits))
                if self._rendering is not None:  # and what it holds
                    self.preflight_memory(self.state.capacity)

            self._renderer = Renderer(self.runtime, self.system.render.static,
                                      shared_defines(self.system), launcher=self.launcher,
                                      look=look_of(self.system),
                                      look_values=look_params(self.system),
                                      tint_defines=tint_defines(self.system))
        return self._renderer

    def build_output_programs(self) -> None:
        """Build the render programs now rather than at the first written frame."""
        renderer = self.renderer
        renderer._project_kernel("HAS_LIFETIME" in renderer.defines)
        if renderer.tint_channels:
            self.runtime.kernel("tint.cl", renderer._tint_defines, "tint")

    def render(self) -> np.ndarray:
        """The current frame in linear light, before any tonemap: (h, w) float32 for a
        grey scene, (h, w, 3) for a colour one (:attr:`System.colored`).

        Raises :class:`SimulationError` (and draws nothing) when a live particle is not
        finite or has exploded: the projection step checks the state on its pass over
        the positions, and the rasteriser runs only on a healthy one.
        """
        self._raise_if_known_broken()
        renderer = self.renderer
        if not self.count:
            return renderer.rasterise(None, 0).image
        screen = self._project()
        s = self.state
        verlet = s.motion != "particle_vel"
        tint = renderer.tint(screen, self.count, pos=s.particle_pos,
                             motion=getattr(s, s.motion), death=s.particle_death,
                             color=s.particle_color, birth=s.particle_birth,
                             now=float(self.frame),
                             inv_dt_prev=1.0 / float(self.dt_prev) if verlet else 0.0)
        return self._exposed(renderer.rasterise(screen, self.count, tint).image)

    def render_depth(self) -> np.ndarray:
        """(h, w) float32: per pixel the camera depth (scene units along the view) of the
        nearest particle whose disc covers the pixel's centre, +inf where none; what an
        EXR's Z channel stores. An exact pass of its own, whatever ``render.method``."""
        self._raise_if_known_broken()
        self.preflight_render(depth=True)
        renderer = self.renderer
        if not self.count:
            return renderer.depth(None, 0)
        return renderer.depth(self._project(), self.count)

    def _project(self):
        """The projection step over the slots in use (and the state check on its pass)."""
        self._raise_if_known_broken()
        renderer = self.renderer
        screen = renderer.project(self.state.particle_pos, self.count, self.state.particle_death,
                                  self._shown_frame, "HAS_LIFETIME" in renderer.defines,
                                  self._limit)
        self._raise_if_broken(*renderer.state_flags())
        return screen

    def _exposed(self, image: np.ndarray) -> np.ndarray:
        """An animated exposure's frame: the image made at its peak, scaled to this frame."""
        exposure = self.system.render.exposure
        if not isinstance(exposure, Curve):
            return image
        scale = exposure(float(self.frame)) / self.renderer.settings.exposure
        return (image * np.float32(scale)).astype(np.float32, copy=False)

    def run(self, frames: int, out: str | os.PathLike | None = "out", *,
            format: str = "png8", video: str | os.PathLike | None = None, fps: float = 24,
            cache: str | os.PathLike | None = None, cache_format: str | None = None,
            overwrite: bool = False, energy_log: str | os.PathLike | None = None,
            progress: bool = False, checkpoint_every: int | None = None,
            checkpoint: str | os.PathLike | None = None, resume: bool = False):
        """Simulate ``frames`` frames and write them (``particles-sim run``; see
        docs/outputs.md):

        - ``out``: a folder for ``frame_0001.png``... (None: no frame files), in
          ``format`` ``"png8"`` (default), ``"png16"`` or ``"exr"`` (the ``exr`` extra);
        - ``video``: an ``.mp4`` or ``.webm`` encoded during the run at ``fps`` frames
          per second (the ``video`` extra);
        - ``cache``: the particles of every frame, a USD file (``.usd``, ``.usdc``,
          ``.usda``: the ``usd`` extra; its time codes run at ``fps``) or a folder of PLY
          files (the ``ply`` extra); ``cache_format`` (``"usd"``, ``"ply"``) overrides the
          guess from the path;
        - ``energy_log``: a CSV file getting frame, time, energies and angular momentum
          after every frame (a download and a host evaluation per frame).

        Checkpoints (docs/robustness.md): the state is saved every ``checkpoint_every``
        frames (default 10; 0: never), at a stop at a frame boundary and at the end, into
        ``checkpoint`` (default: ``.particles-sim.checkpoint.npz`` in the frame folder,
        else the PLY cache's; a run writing neither saves none unless given a path).
        ``resume=True`` continues the interrupted run whose checkpoint is there, up to
        frame ``frames`` (the number that run was given, not the frames still to go), so
        that the outputs end as an uninterrupted run's would, byte for byte; the scene,
        seed and device must be that run's, and a video or USD cache cannot be resumed.

        Nothing an earlier run wrote is replaced without ``overwrite`` (or ``resume``:
        then the interrupted run's frames after its checkpoint are redone). Bad choices
        and missing extras are refused before anything is created or simulated; a video
        or a cache is in place only when the run ends well.
        """
        from particles import checkpoint as checkpoints
        from particles.frames import RunSummary, run_frames
        from particles.scene.limits import MAX_FRAMES, whole_count
        from particles.sinks.outputs import build_sinks

        # A Python int from here on: a NumPy integer would wrap in frame arithmetic.
        frames = whole_count(frames, "run() frames", 0, MAX_FRAMES)
        if not isinstance(resume, bool):
            raise TypeError(f"resume must be True or False, not {resume!r}")
        sinks = build_sinks(out, format=format, video=video, fps=fps, cache=cache,
                            cache_format=cache_format, overwrite=overwrite,
                            energy_log=energy_log, resume=resume)
        keeper = checkpoints.checkpointer_for(sinks, checkpoint, checkpoint_every,
                                              resume=resume, overwrite=overwrite)
        if not resume:
            return run_frames(self, frames, sinks, progress=progress, checkpointer=keeper)
        if self.frame != 0:
            raise ValueError(f"run(resume=True) continues a run from its checkpoint on a "
                             f"new Simulation; this one is at frame {self.frame}")
        # A look first, so that a checkpoint of another run is refused before anything
        # is locked; the frame loop reads it again, whole, under the folder's lock.
        start = keeper.look(self, sinks)
        if start > frames:
            raise SceneError(
                f"{shown(keeper.path)}: the checkpoint is of frame {start}, past the "
                f"{int(frames)} frames asked for; expected --frames {start} or more.",
                path=str(keeper.path), value=int(frames), expected=f"frames >= {start}")
        if start == frames:  # that run had finished: nothing is left to do
            return RunSummary(0, self.live_count, 0.0, None,
                              (f"already at frame {start} ({shown(keeper.path)})",))
        summary = run_frames(self, frames - start, sinks, progress=progress,
                             checkpointer=keeper)
        return dataclasses.replace(summary, outputs=(f"resumed from frame {start}",
                                                     *summary.outputs))

    def save_checkpoint(self, path: str | os.PathLike) -> int:
        """Save the whole state now (:mod:`particles.checkpoint`) to ``path``, atomically;
        returns its size in bytes. :meth:`restore_checkpoint` on a new Simulation of the
        same scene, seed and device continues from it exactly."""
        from particles.checkpoint import write
        from particles.sinks.atomic import check_destination

        # Refused before the state is copied back: a folder, a device or a pipe there.
        check_destination(path, "the checkpoint")
        self._raise_if_known_broken()
        if self.count and self._healthy_frame != self.frame:
            self.check()
        return write(path, self)

    def restore_checkpoint(self, checkpoint) -> None:
        """Continue from a checkpoint (a path, or one read by
        :func:`particles.checkpoint.read`) of this scene, seed and device: a
        :class:`~particles.errors.CheckpointError` names what differs otherwise."""
        from particles.checkpoint import Checkpoint, facts_of, read, restore

        if isinstance(checkpoint, Checkpoint):
            saved = checkpoint
            saved.verify(self)
        else:
            saved = read(checkpoint, facts_of(self))  # verified and checked as it is read
        restore(self, saved)  # checks every value (again, for one read elsewhere)

    @property
    def device_name(self) -> str:
        return self.runtime.device_name


def _checked_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be a whole number, not {seed!r}")
    if not 0 <= int(seed) < 2**63:
        raise ValueError(f"seed must be from 0 to 2**63 - 1, not {seed}")
    return int(seed)


def _scene_of(system: object) -> System:
    """The scene ``Simulation`` was given: a System, a ``.psys`` path or a dict."""
    if isinstance(system, System):
        return system
    if isinstance(system, str) and system.lstrip().startswith("{"):
        raise TypeError("Simulation takes a scene, a .psys path or a dict, not JSON text; "
                        "build the scene with particles.loads(text) first")
    if isinstance(system, (str, os.PathLike)):
        from particles.scene import load

        return load(system)
    if isinstance(system, Mapping):
        from particles.scene import from_dict

        return from_dict(dict(system))
    raise TypeError(f"Simulation takes a scene: a particles.scene.System (from "
                    f"particles.load), a .psys path or a dict of the file's keys; got "
                    f"{type(system).__name__}")


def _check_device(device: object, runtime: object) -> None:
    if runtime is not None:
        if not isinstance(runtime, Runtime):
            raise TypeError(f"runtime must be a particles.runtime.Runtime, not "
                            f"{type(runtime).__name__}")
        if device is not None:
            raise ValueError("give Simulation a device or a runtime, not both (a runtime "
                             "already has its device)")
        return
    if device is None or isinstance(device, cl.Device):
        return
    if not isinstance(device, str):
        raise TypeError(f"device must be a name substring or a 'platform:device' index such "
                        f"as '0:0' (a str), a pyopencl.Device or None; got {device!r}")
    if not device.strip():  # a DeviceError, as for any name that matches no device
        raise DeviceError("device: got an empty name; expected a name substring or a "
                          "'platform:device' index such as '0:0' (None: the default device)")
