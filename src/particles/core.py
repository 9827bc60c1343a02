"""A scene running on one device: :class:`SimulationCore`, the facade over the engine
that :class:`particles.simulation.Simulation` completes with the outputs.

Construction compiles the scene for the device (:func:`particles.engine.build.
compile_build`: the frame plan, every program's defines), makes the state
(:class:`~particles.engine.state.SimState`) and the stepper that runs the build's
launches on it (:class:`~particles.engine.stepper.Stepper`). Reading back, checking and
rendering a frame go through :mod:`particles.engine.readback`, :mod:`particles.engine.
verdict` and the renderer. Writing a run's frames (:mod:`particles.frames`), the sinks
and the checkpoints take a core; the :class:`~particles.simulation.Simulation` users
drive adds them (``run``, ``save_checkpoint``, ``restore_checkpoint``), a layer above.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from functools import partial

import numpy as np
import pyopencl as cl

from particles import diagnostics, preflight
from particles.arguments import check_device, checked_seed, scene_of
from particles.emitters import EmitterManager
from particles.engine import drawing, readback, verdict
from particles.engine.build import EXPLOSION_LIMIT, Build, compile_build
from particles.engine.clock import Clock
from particles.engine.state import SimState
from particles.engine.stepper import Stepper
from particles.errors import SceneError
from particles.initial import initial_state
from particles.integrators import INTEGRATORS
from particles.look import look_of, look_values, over_size_bound
from particles.messages import shown
from particles.plan import Footprint, FramePlan
from particles.preroll import preroll
from particles.render import auto
from particles.render.pipeline import Renderer, render_footprint
from particles.runtime import Runtime
from particles.runtime.launch import Launcher
from particles.scene.digest import scene_digest
from particles.scene.limits import frames_from
from particles.scene.model import System
from particles.state import ParticleState

__all__ = ["EXPLOSION_LIMIT", "SimulationCore"]


class SimulationCore:
    """A scene running on one OpenCL device.

    >>> sim = Simulation(particles.load("systems/gravity.psys"))  # doctest: +SKIP
    >>> sim.step(10); sim.positions.shape                           # doctest: +SKIP

    ``system`` is a :class:`System` (from :func:`particles.load`), a ``.psys`` path or a
    dict of a scene's keys. ``device`` is a name substring or ``platform:device`` index
    (default: ``PYOPENCL_CTX``, else the PoCL shipped with the package), or give a
    ``runtime``; ``seed`` (0 to 2**63 - 1) overrides the scene's. The same scene, seed and
    device always give the same frames. Misuse is a :class:`TypeError` or
    :class:`ValueError` saying what was expected. A state found non-finite (by
    :meth:`check`, a rendered frame or a read-back) is a :class:`SimulationError` from
    then on: nothing more is read or drawn from it.
    """

    def __init__(self, system: System | str | os.PathLike | Mapping,
                 device: str | cl.Device | None = None,
                 seed: int | None = None, runtime: Runtime | None = None) -> None:
        system = scene_of(system)
        check_device(device, runtime)
        self.system = system
        #: The scene as given (self.system holds the view the pre-roll chose, once it ran).
        self._given = system
        self._digest: str | None = None
        self.seed = system.seed if seed is None else checked_seed(seed)
        self.integrator = INTEGRATORS[system.integration.kernel]
        self.runtime = runtime or Runtime(device)
        if system.integration.precision == "float64" and not self.runtime.has_fp64:
            raise SceneError(
                f"{shown(system.source or '<scene>')}: integration.precision: float64 is not "
                f"supported by {self.runtime.device_name}; expected float32 on this device.",
                path=str(system.source), json_path="integration.precision", value="float64",
                expected="float32 on this device")
        self.build: Build = compile_build(system, self.runtime)
        #: Counted launches and transfers (the renderer's too).
        self.launcher = Launcher(self.runtime)
        #: What the frames need once the simulation renders (depth, written), counted by
        #: every memory check from then on (None: it has not rendered).
        self._rendering: tuple[bool, bool] | None = None
        self._renderer: Renderer | None = None
        #: The shot's length in frames, which exposure "auto" is measured over (its
        #: pre-roll samples frames 1 to this: particles.render.auto); a run sets it to
        #: its own before its first frame is drawn.
        self.shot_length: int = auto.PREROLL_FRAMES
        total = system.initial_particles.total
        # Checked before anything is allocated, on the device or on the host.
        capacity = EmitterManager.initial_capacity(system.emitters, total)
        self._check_memory(capacity, None)
        # The initial particles' stream; each emitter has its own (particles.emitters).
        initial_seq = np.random.SeedSequence(self.seed, spawn_key=(0,))
        emitters = EmitterManager(system.emitters, self.seed, total)
        init = initial_state(system.initial_particles, np.random.default_rng(initial_seq))
        buffers = ParticleState(self.runtime.context, self.runtime.queue, system,
                                emitters.slots.capacity)
        self.state = SimState(buffers, emitters, Clock(buffers.real,
                                                       float(system.integration.timestep)))
        self.stepper = Stepper(self.build, self.runtime, self.launcher, self.seed,
                               self.preflight_memory)
        self.stepper.build_programs()
        preflight.warn_precision(self.plan, init, self.state.clock.timestep)
        within = np.all(np.abs(init.position) <= self.build.limit)  # False for NaN too
        self.state.healthy_frame = 0 if within else None
        self.stepper.start(self.state, init)

    # -- what it runs --------------------------------------------------------------------

    @property
    def plan(self) -> FramePlan:
        """What every frame compiles, launches and copies, on this device."""
        return self.build.plan

    @property
    def scene_digest(self) -> str:
        """A digest of the scene as given (what a checkpoint must have been made from)."""
        if self._digest is None:
            self._digest = scene_digest(self._given)
        return self._digest

    @property
    def scene_source(self):
        """The file the scene was read from (None: built in memory)."""
        return self._given.source

    @property
    def device_name(self) -> str:
        return self.runtime.device_name

    @property
    def launch_counts(self) -> dict[str, int]:
        """Launches of each kernel so far (the renderer's included)."""
        return self.launcher.counts

    @property
    def bytes_up(self) -> int:
        return self.launcher.bytes_up

    @property
    def bytes_down(self) -> int:
        return self.launcher.bytes_down

    def preflight_memory(self, capacity: int) -> None:
        """Refuse ``capacity`` slots that would not fit (before allocating them), with
        the buffers of the frames once the simulation renders (:meth:`preflight_render`)."""
        self._check_memory(capacity, self._rendering)

    def preflight_render(self, depth: bool = False, written: bool = False) -> None:
        """Refuse rendering frames (``depth``: and their depth; ``written``: handed to
        frame writers) that would not fit beside the particles, before any of it is
        allocated; from then on every memory check (the slots' growth) counts them."""
        was = self._rendering or (False, False)
        wanted = (depth or was[0], written or was[1])
        if wanted != self._rendering:
            self._check_memory(self.state.capacity, wanted)
            self._rendering = wanted

    def _check_memory(self, capacity: int, rendering: tuple[bool, bool] | None) -> None:
        render = None
        if rendering is not None:
            depth, written = rendering
            settings = self.system.render.static  # what the renderer is built for
            render = render_footprint(settings, self.runtime.traits, self.plan.real_bytes,
                                      look_of(self.system), capacity, depth)
            if written:
                w, h = settings.resolution
                samples = w * h * (3 if self.system.colored else 1) + (w * h if depth else 0)
                render += Footprint(host=samples * preflight.HOST_BYTES_PER_WRITTEN_SAMPLE)
        preflight.check_memory(self.plan, self.runtime.device, self.runtime.device_name,
                               capacity, render)

    # -- time ------------------------------------------------------------------------------

    @property
    def frame(self) -> int:
        """Frames simulated so far."""
        return self.state.clock.frame

    @property
    def time(self) -> float:
        """Simulated time so far (the sum of the steps taken)."""
        return self.state.clock.time

    @property
    def dt(self):
        return self.state.clock.dt

    @property
    def dt_prev(self):
        return self.state.clock.dt_prev

    @property
    def timestep(self) -> float:
        """The integration step; may be changed between frames (Verlet then uses
        Dummer's time-corrected form, with ``dt_prev`` the step before)."""
        return self.state.clock.timestep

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
        self.state.clock.set_timestep(value)

    def step(self, frames: int = 1) -> None:
        """Advance ``frames`` frames: ``substeps`` steps of the integrator each, then
        the frame's births."""
        self.stepper.step(self.state, frames_from(self.frame, frames, "step() frames"))

    def reverse(self) -> None:
        """Reverse time: negate every velocity (Verlet: make the next position the
        previous). Running ``n`` steps, reversing and running ``n`` more returns a
        time-reversible integrator (verlet, leapfrog) to its start up to round-off.
        Assumes the timestep did not change in the last step."""
        readback.reverse(self.state, self.stepper)

    def check(self) -> None:
        """Raise :class:`SimulationError` if a live particle is non-finite or beyond the
        range limit (:data:`EXPLOSION_LIMIT`); one pass over the positions on the device
        and an 8-byte read back."""
        verdict.raise_if_known_broken(self.state)
        if not self.count:
            self.state.healthy_frame = self.frame
            return
        verdict.judge(self.state, self.build, *self.stepper.check(self.state))

    # -- reading the state back ------------------------------------------------------------

    @property
    def count(self) -> int:
        """Slots in use (live or awaiting reuse): the range every kernel covers."""
        return self.state.count

    @property
    def emitters(self) -> EmitterManager:
        return self.state.emitters

    @property
    def alive_mask(self) -> np.ndarray:
        """Which slots in use hold a live particle now."""
        return self.state.alive_mask()

    @property
    def live_count(self) -> int:
        return int(self.alive_mask.sum())

    #: The buffers copied back while :meth:`downloads_held` holds them (None: not held).
    _held: dict[str, np.ndarray] | None = None

    def download(self, name: str) -> np.ndarray:
        """Slots in use of one state buffer (``particle_pos``...), counted; while
        :meth:`downloads_held`, the copy made first (read-only)."""
        if self._held is not None and name in self._held:
            return self._held[name]
        data = readback.download(self.state, self.launcher, name)
        if self._held is not None:
            data.flags.writeable = False  # shared by every read: none may change it
            self._held[name] = data
        return data

    @contextmanager
    def downloads_held(self) -> Iterator[None]:
        """Within it each state buffer is copied back at most once, for reads of one
        unchanged state: :attr:`positions`, :attr:`velocities` (which for position
        Verlet reads the positions too) and :attr:`masses` of one written frame share
        their copies (:mod:`particles.snapshot`)."""
        held = self._held
        self._held = {} if held is None else held  # nested: the outer hold's copies
        try:
            yield
        finally:
            self._held = held

    @property
    def positions(self) -> np.ndarray:
        """Positions of the live particles, (n, 3) float64 copy. A non-finite one is a
        :class:`SimulationError` (finite ones beyond the range limit are returned)."""
        return readback.positions(self.state, self.build, self.download)

    @property
    def velocities(self) -> np.ndarray:
        """Velocities of the live particles, (n, 3) float64 copy (position Verlet's
        estimated to second order: :func:`particles.engine.readback.velocities`)."""
        return readback.velocities(self.state, self.stepper, self.download)

    def accelerations(self) -> np.ndarray:
        """a(p) for every slot in use (live or not), (count, 3) float64, evaluated by the
        scene's own kernels (the pairwise forces included)."""
        return self.stepper.acceleration(self.state)

    @property
    def ids(self) -> np.ndarray:
        """Each live particle's id (int64; unique, and the same for its whole life), in
        the order of :attr:`positions`: the initial particles 0, 1, ..., then every
        newborn the next number. Kept on the host: reading it copies nothing back."""
        return self.state.slots.slot_id[: self.count][self.alive_mask].copy()

    @property
    def ages(self) -> np.ndarray:
        """Each live particle's age in frames since its birth (fractional: births happen
        through a frame; the initial particles were born at frame 0)."""
        return float(self.frame) - self.state.slots.slot_birth[: self.count][self.alive_mask]

    @property
    def deaths(self) -> np.ndarray | None:
        """Each live particle's death index (int32): the last frame it is drawn at, -1
        for one that never dies (what ``render.fade``'s fade out counts down to), in the
        order of :attr:`positions`; None for a scene whose particles never die. Kept on
        the host: reading it copies nothing back."""
        if not self.system.has_mortal_particles:
            return None
        return self.state.slots.slot_death[: self.count][self.alive_mask].copy()

    @property
    def emitter_indices(self) -> np.ndarray:
        """Which emitter each live particle came from (its index in ``emitters``; -1 for
        an initial particle), int32."""
        return self.state.slots.slot_emitter[: self.count][self.alive_mask].copy()

    @property
    def colors(self) -> np.ndarray | None:
        """Each live particle's own colour, (n, 3) float64 linear RGB, in the order of
        :attr:`positions`; None for a grey scene, which stores no colour."""
        if self.state.buffers.particle_color is None:
            return None
        return self.download("particle_color")[self.alive_mask, :3].astype(np.float64)

    @property
    def masses(self) -> np.ndarray:
        """Masses of the live particles, (n,) float64 copy."""
        return self.download("particle_mass")[self.alive_mask].astype(np.float64)

    def energy_terms(self) -> dict[str, float]:
        """Kinetic, potential and total energy in float64 (fixed wells are external)."""
        return diagnostics.energy_terms(self)

    def energy(self) -> float:
        """Total energy (kinetic + potential), float64 on the host."""
        return self.energy_terms()["total"]

    def angular_momentum(self) -> np.ndarray:
        """Total angular momentum about the origin, ``sum m r x v``, float64 3-vector."""
        return diagnostics.angular_momentum(self)

    # -- rendering ---------------------------------------------------------------------------

    def choose_view(self) -> None:
        """The pre-roll: the default view and exposure "auto", chosen from the run's own
        frames simulated once on their own (:mod:`particles.render.auto`: the view from
        the first, the exposure from frames over the whole shot of :attr:`shot_length`
        frames), then the renderer for them. Runs once, before the first frame is drawn
        (the frame loop and the first :meth:`render` call it); a scene with its view and
        exposure given runs no pre-roll."""
        if self._renderer is not None:
            return
        self.preflight_render()  # before the pre-roll (which renders too)
        if auto.preroll_frames(self.system, self.shot_length):
            resolved = preroll(self.system, lambda scene: SimulationCore(
                scene, runtime=self.runtime, seed=self.seed), self.shot_length)
            self.system = dataclasses.replace(
                self.system, render=dataclasses.replace(resolved, auto_view=False))
            # The chosen view can change what rendering runs (auto's method).
            self.build = compile_build(self.system, self.runtime)
            self.stepper.build = self.build
            if self._rendering is not None:  # and what it holds
                self.preflight_memory(self.state.capacity)
        # The build's render programs, as planned: the renderer derives none of its own.
        self._renderer = Renderer(self.runtime, self.system.render.static, self.build.shared,
                                  programs=self.build.plan.programs, launcher=self.launcher,
                                  look=look_of(self.system),
                                  look_values=look_values(self.system),
                                  over_size=partial(over_size_bound, self.system))

    @property
    def renderer(self) -> Renderer:
        """The renderer of the scene's ``render`` settings, once :meth:`choose_view` ran."""
        self.choose_view()
        return self._renderer

    def build_output_programs(self) -> None:
        """Build the render programs now rather than at the first written frame."""
        self.choose_view()
        self._renderer.build_programs()

    def render(self) -> np.ndarray:
        """The current frame in linear light, before any tonemap: (h, w) float32 for a
        grey scene, (h, w, 3) for a colour one (:attr:`System.colored`). Raises
        :class:`SimulationError` (and draws nothing) when a live particle is not finite
        or has exploded: the projection checks the state on its pass over the positions."""
        verdict.raise_if_known_broken(self.state)
        self.choose_view()
        # The drawing itself is shared with frames drawn from a point cache
        # (particles.engine.drawing), so that both draw a state the same way.
        drawn = drawing.draw_state(self._renderer, self._drawn(), self.system.render.exposure,
                                   self._judge)
        self._alpha = drawn.alpha
        return drawn.image

    @property
    def alpha(self) -> np.ndarray | None:
        """The last :meth:`render`'s premultiplied alpha: per pixel the coverage of the
        particles composited "over" ((h, w) float32), None in a scene without them
        (additive light covers nothing)."""
        return getattr(self, "_alpha", None)

    def _drawn(self) -> drawing.DrawnState:
        """The current state as the renderer reads it."""
        clock = self.state.clock
        return drawing.DrawnState(
            self.state.buffers, self.count, self.frame, clock.shown_frame, float(clock.dt_prev),
            self.system.integration.substeps * float(clock.timestep), self.build.limit)

    def _judge(self) -> None:
        """The state check on the last projection's pass (raises if it found it broken)."""
        verdict.judge(self.state, self.build, *self._renderer.state_flags())

    def render_depth(self) -> np.ndarray:
        """(h, w) float32: per pixel the camera depth (scene units along the view) of the
        nearest particle whose disc covers the pixel's centre, +inf where none; what an
        EXR's Z channel stores. An exact pass of its own, whatever ``render.method``."""
        verdict.raise_if_known_broken(self.state)
        self.preflight_render(depth=True)
        self.choose_view()
        if not self.count:
            return self._renderer.depth(None, 0)
        return self._renderer.depth(self._project(), self.count)

    def _project(self) -> cl.Buffer:
        """The projection step over the slots in use (and the state check on its pass)."""
        return drawing.project(self._renderer, self._drawn(), None, 0, self._judge)
