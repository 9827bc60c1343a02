"""The render pipeline: a camera, one projection step, a tint pass, then a rasteriser.

:class:`Renderer` projects the particles on the device (``kernels/project.cl``: per slot
its screen position, depth and disc radius in pixels, or a mark for a slot with
nothing to draw) into a screen buffer; a scene with colours or fades then runs the tint
pass (``kernels/tint.cl``, :mod:`particles.look`: each drawn particle's weights
per channel); and hands those buffers to the rasteriser :func:`choose_method` picks for
the settings: :class:`~particles.render.exact.ExactRasteriser`,
:class:`~particles.render.splat.SplatRasteriser` or, for ``mode: preview``,
:class:`~particles.render.preview.PreviewRasteriser`. The rasterisers read only those
buffers, so a new camera changes none; each supplies its own entries of the frame plan
(:func:`render_plan`), and the renderer runs exactly those.

Every render program's ``-D`` defines are decided by :func:`render_plan`, once, from the
scene's shared defines: the frame plan lists them and the renderer builds them as they
are (a simulation's from its build, a renderer of its own from :func:`render_plan` on
its device). What the plan does not hold (the depth pass, a tile layout a device's
compiler refuses, a layout the caller forces) comes from the same functions.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from particles.errors import SceneError
from particles.look import Look
from particles.plan import WRITTEN, Footprint, Launch, PlanPart, ProgramBuild, Transfer
from particles.render.exact import ExactRasteriser
from particles.render.lights import LIGHT_BUCKETS, LightPass, light_defines
from particles.render.preview import PreviewRasteriser
from particles.render.splat import SplatRasteriser, choose_splat
from particles.runtime.defines import Define
from particles.runtime.launch import GrowingBuffer, Launcher
from particles.runtime.programs import Runtime, round_up
from particles.runtime.traits import DeviceTraits
from particles.runtime.tuning import tuned_defines
from particles.scene.camera import camera_at
from particles.scene.curves import animated
from particles.scene.limits import check_render
from particles.scene.model import Render
from particles.scene.modes import MODES

#: Slots of the screen buffer come in multiples of this (every LANES divides it).
SCREEN_GRANULE = 64

RASTERISERS = {"exact": ExactRasteriser, "splat": SplatRasteriser,
               "preview": PreviewRasteriser}


@dataclass(frozen=True)
class RenderResult:
    """One rendered frame.

    ``image`` is the float32 luminance, shape ``(height, width)`` (``(height, width,
    channels)`` for colour), row 0 at the top, before any clipping; ``nonfinite`` counts
    the live particles whose position was not finite (they are skipped, never drawn).
    """

    image: np.ndarray
    nonfinite: int


@dataclass(frozen=True)
class RenderPlan:
    part: PlanPart
    method: str
    reason: str


def choose_method(settings: Render) -> tuple[str, str]:
    """The rasteriser for ``settings`` (``exact``, ``splat`` or ``preview``) and why
    (device-independent)."""
    fixed = MODES[settings.mode].rasteriser
    if fixed is not None:
        return fixed, f"render.mode is {settings.mode}"
    return choose_splat(settings)


def tint_channels(settings: Render, look: Look | None) -> int:
    """Channels the tint pass weighs (0: no tint pass; the preview takes none)."""
    if look is None or not look.tinted or MODES[settings.mode].rasteriser is not None:
        return 0
    return look.channels


def projection_defines(settings: Render, shared: Mapping[str, Define]) -> dict[str, Define]:
    """project.cl's defines: the scene's shared ones and the camera's projection (and
    MOTION_BLUR, the time offset along the velocity, for a blurred frame)."""
    defines = dict(shared) | camera_at(settings, 0.0).defines()
    if settings.particle_sizes:
        # The tint pass sizes the discs, then widens them (tint.cl's LOOK_DEFOCUS).
        defines.pop("DEPTH_OF_FIELD", None)
    if settings.blur_samples > 1:
        defines["MOTION_BLUR"] = True
    return defines


def _per_sample(launches: Iterable[Launch], transfers: Iterable[Transfer], samples: int
                ) -> tuple[tuple[Launch, ...], tuple[Transfer, ...]]:
    """A written frame's launches and transfers, made once per motion-blur sample."""
    if samples == 1:
        return tuple(launches), tuple(transfers)
    return (tuple(dataclasses.replace(x, times=x.times * samples) if x.per == WRITTEN
                  else x for x in launches),
            tuple(dataclasses.replace(x, bytes=x.bytes * samples) if x.per == WRITTEN
                  else x for x in transfers))


def rasteriser_precision(shared: Mapping[str, Define]) -> dict[str, Define]:
    """What a rasteriser's program takes of the scene's shared defines: the precision
    alone (it reads the projection's screen records, where the dead are marked already)."""
    return {k: v for k, v in shared.items() if k == "PRECISION_DOUBLE"}


def render_plan(settings: Render, traits: DeviceTraits, shared: Mapping[str, Define],
                look: Look | None = None, tint_defines: Mapping[str, Define] | None = None
                ) -> RenderPlan:
    """What writing a frame compiles, launches and copies, on a device with ``traits``
    (``tint_defines``: the tint pass's, when the scene has one)."""
    method, reason = choose_method(settings)
    when = "on the first written frame"
    project = ProgramBuild("project.cl", tuned_defines(traits, "project.cl",
                                                       projection_defines(settings, shared)),
                           when)
    launch = Launch("project", "project.cl", WRITTEN,
                    "slots in use (screen position, depth and disc radius of each; the "
                    "state check on the same pass)")
    channels = tint_channels(settings, look)
    samples = settings.blur_samples
    programs, launches = [project], [launch]
    # Once a frame whatever the samples: the lights' passes and the looks' table.
    once: list[Launch] = []
    once_transfers: list[Transfer] = []
    if channels:
        tint = dict(tint_defines or {})
        if samples > 1 and not settings.over:
            # Each sample's weights into its own range of the N-fold tint buffer.
            tint["MOTION_BLUR"] = True
        programs.append(ProgramBuild("tint.cl", tuned_defines(traits, "tint.cl", tint), when))
        if "LIGHTS" in tint:
            lights = len(settings.lights)
            programs.append(ProgramBuild("light.cl", tuned_defines(
                traits, "light.cl", light_defines(tint, settings)), when))
            once += [
                Launch("light_bin", "light.cl", WRITTEN, "slots in use (count, then fill: "
                       "the \"over\" particles binned on the light's plane)",
                       times=2 * lights, condition="per light; the fill only when one is lit"),
                Launch("light_gather", "light.cl", WRITTEN, "slots in use (each \"over\" "
                       "particle's optical depth towards the light)", times=lights,
                       condition="per light, only when one is lit"),
            ]
            table = f"{LIGHT_BUCKETS} x 4 B, per light"
            once_transfers += [
                Transfer(f"light cell counts ({table})", "device->host",
                         4 * LIGHT_BUCKETS * lights, WRITTEN),
                Transfer(f"light cell offsets ({table})", "host->device",
                         4 * LIGHT_BUCKETS * lights, WRITTEN, "only when one is lit")]
        if look is not None and look.animated:
            once_transfers.append(Transfer(
                "the looks' table (a look's number is animated over frames)", "host->device",
                look.table_reals * (8 if "PRECISION_DOUBLE" in shared else 4), WRITTEN,
                "when it changed since the last written frame"))
        launches.append(Launch("tint", "tint.cl", WRITTEN,
                               f"slots in use ({channels} weight(s) each: colour, ramp, fade)"))
    part = RASTERISERS[method].plan_part(settings, traits, rasteriser_precision(shared),
                                         channels)
    flags = Transfer("state check flags (non-finite, exploded)", "device->host", 8, WRITTEN)
    if samples > 1 and settings.over:
        # Composited "over": every sample projected, tinted and rasterised on its own.
        launches, transfers = _per_sample((*launches, *part.launches),
                                          (flags, *part.transfers), samples)
        reason += (f"; motion blur: {samples} samples a frame, each composited on its "
                   "own and averaged")
    elif samples > 1:
        # Every sample projected (and tinted) into one screen buffer, rasterised once (N
        # times the records: the splat's deposit grows, its FFT does not).
        launches, transfers = _per_sample((*launches,), (flags,), samples)
        launches += tuple(dataclasses.replace(x, work_items=x.work_items.replace(
            "slots in use", f"{samples} x the slots in use (every sample's records)"))
            for x in part.launches)
        transfers += tuple(part.transfers)
        passes = "projections and tints" if channels else "projections"
        reason += (f"; motion blur: {samples} {passes} a frame into one screen buffer "
                   f"of {samples} x the slots, rasterised at once")
    else:
        launches, transfers = (*launches, *part.launches), (flags, *part.transfers)
    launches, transfers = (*once, *launches), (*once_transfers, *transfers)
    return RenderPlan(PlanPart((*programs, *part.programs), launches, transfers), method,
                      reason)


def render_footprint(settings: Render, traits: DeviceTraits, real_bytes: int,
                     look: Look | None, capacity: int, depth: bool = False) -> Footprint:
    """What rendering frames of ``capacity`` slots holds at once, on the device and the
    host (:class:`~particles.plan.Footprint`): the screen records (and the tint pass's
    weights) of every slot, the rasteriser's buffers and, with ``depth``, the depth
    pass's (an exact rasteriser of its own). Checked before anything is rendered
    (:func:`particles.preflight.check_memory`)."""
    method, _ = choose_method(settings)
    channels = tint_channels(settings, look)
    samples = settings.blur_samples
    # A blur's screen buffer (and tint buffer) holds every sample's records, all
    # rasterised at once.
    records = max(capacity, 1) * samples
    slots = round_up(records, SCREEN_GRANULE) * 4 * real_bytes
    per_slot = [slots, slots] if channels else [slots]
    rasteriser = RASTERISERS[method]
    part = rasteriser.footprint(settings, traits, real_bytes, channels,
                                capacity=capacity * samples)
    if channels and look is not None and look.over and settings.lights:
        # The lights' pass: each slot's light, its hash tables and at most 4 entries a
        # slot (a disc touches at most 2 x 2 cells).
        from particles.render.lights import LIGHT_ENTRY

        slots_ = max(capacity, 1)
        per_slot += [slots_ * 4 * real_bytes, 3 * 4 * LIGHT_BUCKETS,
                     4 * slots_ * LIGHT_ENTRY * real_bytes]
    total = Footprint.buffers(*per_slot) + part
    if depth:
        total = total + ExactRasteriser.footprint(settings, traits, real_bytes,
                                                  depth_pass=True, capacity=capacity)
    return total


def _check_representable(settings: Render, real: np.dtype) -> None:
    """Every quantity the kernels get must survive the cast to ``real`` (float32 unless
    PRECISION_DOUBLE): a 1e-40 epsilon would become 0 there."""
    s = settings.pixel_size
    for name, value in (("epsilon", settings.epsilon), ("1 / epsilon", 1.0 / settings.epsilon),
                        ("pixel size", s), ("1 / pixel size", 1.0 / s),
                        ("disc radius in pixels", settings.epsilon / s)):
        with np.errstate(over="ignore"):
            as_real = real.type(value)
        if not (math.isfinite(value) and np.isfinite(as_real) and as_real > 0):
            raise SceneError(
                f"render {name} {value!r} is out of range for {real.name} kernels",
                json_path="render", value=value,
                expected=f"a value representable in {real.name}",
            )


class Renderer:
    """Renders device-resident particle positions with one scene's :class:`Render`.

    ``defines`` are the scene's shared program defines (``PRECISION_DOUBLE``,
    ``HAS_LIFETIME``: :func:`particles.engine.build.shared_defines`). ``programs`` are
    the frame plan's (a simulation's build: :attr:`FramePlan.programs`, planned from
    the same ``defines``): the renderer builds project.cl, tint.cl and its rasteriser's
    program with exactly their defines. Without them the renderer plans its own
    (:func:`render_plan` on the runtime's device, from ``defines``, ``look`` and
    ``tint_defines``). ``launcher`` counts launches and bytes (the simulation's, so that
    its counts include the frames it renders). ``list_budget_bytes``, ``tile_size`` and
    ``pixel_vector`` tune the exact rasteriser (:class:`ExactRasteriser`),
    ``deposit_atomic`` the splat (:class:`SplatRasteriser`); none changes the image,
    bit for bit. ``method`` is ``exact`` or ``splat`` (the settings' method, or what
    ``auto`` chose) and ``method_reason`` says why.
    """

    def __init__(self, runtime: Runtime, settings: Render,
                 defines: Mapping[str, Define] | None = None, *,
                 programs: Iterable[ProgramBuild] | None = None,
                 launcher: Launcher | None = None, look: Look | None = None,
                 look_values: np.ndarray | Callable[[float], tuple[np.ndarray, float]]
                 | None = None,
                 tint_defines: Mapping[str, Define] | None = None,
                 over_size: Callable[[float], float] | None = None, **tuning) -> None:
        self.runtime = runtime
        self.settings = settings
        self.defines: dict[str, Define] = {k: v for k, v in (defines or {}).items()
                                           if v is not False}
        self.real = np.dtype(np.float64 if "PRECISION_DOUBLE" in self.defines else np.float32)
        # Settings given to the renderer directly meet the scene's limits too (no frame
        # of inf or NaN), and every quantity must survive the cast to the kernels' real.

        check_render(settings, self.real.name)
        _check_representable(settings, self.real)
        self.launcher = launcher or Launcher(runtime)
        self.width, self.height = settings.resolution
        self.camera = camera_at(settings, 0.0)
        #: Whether the camera moves (its argument is recomputed for every frame drawn).
        self.moving_camera = settings.camera is not None and animated(settings.camera)
        self.method, self.method_reason = choose_method(settings)
        if programs is None:
            programs = render_plan(settings, runtime.traits, self.defines, look,
                                   tint_defines).part.programs
        #: Each planned program's defines, by source: what the kernels are built with.
        self.programs: dict[str, Mapping[str, Define]] = {p.source: p.defines
                                                          for p in programs}
        #: The precision of the rasterisers' programs (the depth pass's too).
        self._precision = rasteriser_precision(self.defines)
        #: Channels of the tint pass (0: none) and of the image.
        self.tint_channels = tint_channels(settings, look)
        rasteriser = RASTERISERS[self.method]
        self.rasteriser = rasteriser(runtime, self.launcher, settings, self.real,
                                     self._precision, defines=self.planned(rasteriser.source),
                                     tint_channels=self.tint_channels, **tuning)
        self.channels = self.rasteriser.channels
        # The look buffer: fixed numbers, or (the emitters' looks) a function of the frame
        # giving them and the frame's light scale (particles.look.look_params_at).
        self._look_at = look_values if callable(look_values) else None
        self._look_frame: float | None = None
        #: The light scale of the frame last tinted: the image is multiplied by it.
        self.light_scale = 1.0
        self._look_values: np.ndarray | None = None
        if self._look_at is not None:
            look_values, self.light_scale = self._look_at(0.0)
            self._look_frame = 0.0
            self._look_values = np.ascontiguousarray(look_values, dtype=self.real)
        if look_values is None:
            look_values = np.zeros(16)
        self._look = cl.Buffer(runtime.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                               hostbuf=np.ascontiguousarray(look_values, dtype=self.real))
        self._tint = GrowingBuffer(runtime.context, 4 * self.real.itemsize, SCREEN_GRANULE)
        #: The lights' pass (render.lights on "over" looks), and the frame it last lit.
        self._lights: LightPass | None = None
        self._lit: tuple[float, int, cl.Buffer] | None = None
        #: How large an "over" disc can be at a frame (the lights' cells are twice it:
        #: particles.look.over_size_bound); None: epsilon.
        self._over_size = over_size
        if self.tint_channels and "LIGHTS" in self.programs.get("tint.cl", {}):
            self._lights = LightPass(runtime, self.launcher, settings, self.planned("light.cl"),
                                     self.real)
        self._depth_rasteriser: ExactRasteriser | None = None
        self._last_screen: tuple[cl.Buffer, int] | None = None
        self._camera_values = self.camera.kernel_values(settings.resolution,
                                                        settings.epsilon).astype(self.real)
        self._camera_frame = 0.0
        # Screen records and host uploads: real4 slots, whole lane groups.
        record = 4 * self.real.itemsize
        self._screen = GrowingBuffer(runtime.context, record, SCREEN_GRANULE)
        self._upload = GrowingBuffer(runtime.context, record, SCREEN_GRANULE)
        self._project_kernels: dict[bool, cl.Kernel] = {}
        self._flags: cl.Buffer | None = None

    def planned(self, source: str) -> Mapping[str, Define]:
        """The defines the plan builds ``source`` with."""
        try:
            return self.programs[source]
        except KeyError:
            raise ValueError(f"the render programs given plan no {source} (planned: "
                             f"{', '.join(sorted(self.programs))}); they belong to other "
                             "render settings") from None

    # -- the projection step ------------------------------------------------------------

    def _project_kernel(self, lifetime: bool) -> cl.Kernel:
        if lifetime not in self._project_kernels:
            defines = self.planned("project.cl")
            if lifetime != ("HAS_LIFETIME" in defines):
                # Host positions (render_positions) have no lifetimes: the planned
                # program with HAS_LIFETIME as asked.
                defines = {k: v for k, v in defines.items() if k != "HAS_LIFETIME"}
                if lifetime:
                    defines["HAS_LIFETIME"] = True
            self._project_lanes = int(defines.get("LANES", 1))
            self._project_kernels[lifetime] = self.runtime.kernel("project.cl", defines,
                                                                  "project")
        return self._project_kernels[lifetime]


    def project(self, pos: cl.Buffer, count: int, death: cl.Buffer | None, frame: int,
                lifetime: bool, limit: float = math.inf,
                blur: tuple[cl.Buffer, float, float] | None = None, sample: int = 0
                ) -> cl.Buffer:
        """Run the projection step over ``count`` slots of ``pos``; the screen buffer.

        The same pass checks the state: live particles with a non-finite position or a
        coordinate beyond ``limit`` are counted (:meth:`state_flags`). With motion blur
        ``blur`` is (motion buffer, pscale, vscale): the positions drawn are moved along
        the velocity (project.cl's MOTION_BLUR); None draws them where they are.
        ``sample``: which of a blur's samples (:attr:`stacks_samples`), written to slots
        ``sample * count`` on of the one screen buffer all of them share."""
        kernel = self._project_kernel(lifetime)
        if self.moving_camera and frame + 1 != self._camera_frame:
            # The camera at the frame drawn (state time frame + 1, see Simulation).
            self._camera_frame = frame + 1
            self.camera = camera_at(self.settings, float(frame + 1))
            self._camera_values = self.camera.kernel_values(
                self.settings.resolution, self.settings.epsilon).astype(self.real)
        samples, stacked = self.settings.blur_samples, self.stacks_samples
        if stacked and count * samples >= 2**32:
            raise ValueError(f"{count} slots x {samples} motion-blur samples are more than "
                             "the 2**32 - 1 screen records a rasteriser takes")
        screen = self._screen.get(count * samples if stacked else count)
        if self._flags is None:
            self._flags = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE, 8)
        self.launcher.fill(self._flags, np.int32(0), 8)
        items = -(-count // self._project_lanes)
        with np.errstate(over="ignore"):
            bound = self.real.type(limit)
        args = [pos, death, np.uint32(count), np.int32(frame), self._camera_values, bound,
                self._flags, screen]
        if "MOTION_BLUR" in self.planned("project.cl"):
            # Without a motion record (host positions): m = p and no offset, p as it is.
            motion, pscale, vscale = blur or (pos, 1.0, 0.0)
            args += [motion, self.real.type(pscale), self.real.type(vscale),
                     np.uint32(sample * count if stacked else 0)]
        if "DEPTH_OF_FIELD" in self.planned("project.cl"):
            # The lens of the camera drawn, and the pinhole radius the rasteriser
            # weighs each widened disc's light by.
            args.append(self.camera.lens_values(self.settings.resolution).astype(self.real))
            if hasattr(self.rasteriser, "radius_depth"):
                self.rasteriser.radius_depth = float(self._camera_values[15])
        self.launcher.launch("project", kernel, items, *args)
        self._last_screen = (screen, count)
        return screen

    @property
    def stacks_samples(self) -> bool:
        """Whether a blurred frame's samples are rasterised together, from one screen
        buffer of ``samples`` times the slots (and, tinted, one tint buffer as long,
        each sample's weights in its range): the splat's FFT then runs once a frame
        instead of once a sample. Every blurred frame is, tinted or not, but one
        composited "over": its samples are composited apart and averaged (N stacked
        copies of a particle would each hide what is behind it, compounding its
        opacity). Past 2**32 - 1 records, more than a rasteriser takes, :meth:`project`
        refuses it."""
        return self.settings.blur_samples > 1 and not self.settings.over

    def tint(self, screen: cl.Buffer, count: int, *, pos: cl.Buffer, motion: cl.Buffer | None,
             death: cl.Buffer | None, color: cl.Buffer | None, birth: cl.Buffer | None,
             now: float, inv_dt_prev: float = 0.0, sample: int = 0, shown_frame: int = 0
             ) -> cl.Buffer | None:
        """The tint pass over ``count`` slots (None when the scene has none): each drawn
        slot's weights per channel (:mod:`particles.look`). ``sample``: which of a blur's
        samples, read from and written to slots ``sample * count`` on of the screen and
        tint buffers (:meth:`project`'s layout)."""
        if not self.tint_channels:
            return None
        defines = self.planned("tint.cl")
        kernel = self.runtime.kernel("tint.cl", defines, "tint")
        if self._look_at is not None and now != self._look_frame:
            # Uploaded only when a look's number animated over frames changed it.
            values, self.light_scale = self._look_at(now)
            values = np.ascontiguousarray(values, dtype=self.real)
            if self._look_values is None or not np.array_equal(values, self._look_values):
                self.launcher.upload(self._look, values, blocking=True)
                self._look_values = values
            self._look_frame = now
        stacked = self.stacks_samples
        out = self._tint.get(count * self.settings.blur_samples if stacked else count)
        real = self.real.type
        args = [pos, motion, death, color, birth, screen, np.uint32(count), real(now),
                real(inv_dt_prev), self._look, out]
        if "MOTION_BLUR" in defines:
            args.append(np.uint32(sample * count if stacked else 0))
        if "LOOK_DEFOCUS" in defines:
            args.append(self.camera.lens_values(self.settings.resolution).astype(self.real))
        if self._lights is not None:
            # Once a drawn frame, at its first sample: every motion-blur sample is lit as
            # the frame's particles are.
            if sample == 0 or self._lit is None or self._lit[:2] != (now, count):
                size = self._over_size(now) if self._over_size else self.settings.epsilon
                lit = self._lights.run(pos=pos, death=death, color=color, birth=birth,
                                       look=self._look, count=count, shown_frame=shown_frame,
                                       now=now, cell=2.0 * max(size, 1e-30))
                self._lit = (now, count, lit)
            args.append(self._lit[2])
        self.launcher.launch("tint", kernel, count, *args)
        return out

    def state_flags(self) -> tuple[int, int]:
        """The last projection's counts of live particles with a non-finite position and
        of those beyond its limit (8 bytes come back)."""
        flags = np.zeros(2, np.int32)
        if self._flags is not None:
            self.launcher.download(flags, self._flags)
        return int(flags[0]), int(flags[1])

    def rasterise(self, screen: cl.Buffer, count: int, tint: cl.Buffer | None = None
                  ) -> RenderResult:
        """The rasteriser's image of ``count`` screen records (weighted by ``tint``)."""
        if count <= 0:
            return RenderResult(self.rasteriser.blank(), 0)
        image, nonfinite = self.rasteriser.rasterise(screen, count, tint)
        if tint is not None and self.light_scale != 1.0:
            # The tint pass divided every weight by the frame's light scale (HDR looks).
            image *= np.float32(self.light_scale)
        return RenderResult(image, nonfinite)

    def depth(self, screen: cl.Buffer, count: int) -> np.ndarray:
        """(h, w) float32: per pixel the camera depth of the nearest disc over its centre
        (+inf where none), from ``count`` screen records (an exact depth pass, whatever
        the image's rasteriser)."""
        if self._depth_rasteriser is None:
            # No plan holds the depth pass (a run asks for it or not): its program is
            # made by the exact rasteriser's own define function.
            self._depth_rasteriser = ExactRasteriser(self.runtime, self.launcher,
                                                     self.settings, self.real, self._precision,
                                                     depth_pass=True)
        if count <= 0:
            return np.full((self.height, self.width), np.inf, np.float32)
        return self._depth_rasteriser.rasterise_depth(screen, count)

    # -- rendering ----------------------------------------------------------------------

    @property
    def has_lifetime(self) -> bool:
        """Whether particles die (the projection then skips the dead)."""
        return "HAS_LIFETIME" in self.defines

    def build_programs(self) -> None:
        """Build what a written frame runs now, rather than at the first one."""
        self._project_kernel(self.has_lifetime)
        if self.tint_channels:
            self.runtime.kernel("tint.cl", self.planned("tint.cl"), "tint")

    def render(self, particle_pos: cl.Buffer, count: int,
               particle_death: cl.Buffer | None = None, frame: int = 0) -> RenderResult:
        """Render ``count`` slots of ``particle_pos`` (device ``real4``) to an image.

        With ``HAS_LIFETIME``
        among the defines, ``particle_death`` (device int32) is required and a slot is
        drawn iff ``death < 0 or frame < death``."""
        if count >= 2**32:
            raise ValueError(f"at most 2**32 - 1 particle slots can be rendered, got {count}")
        if count > 0:
            if particle_pos.size < count * 4 * self.real.itemsize:
                raise ValueError(f"particle_pos holds {particle_pos.size} bytes, fewer than "
                                 f"{count} {self.real.name} real4 slots")
            if self.has_lifetime:
                if particle_death is None:
                    raise ValueError(
                        "HAS_LIFETIME is defined: render() needs the particle_death buffer")
                if particle_death.size < count * 4:
                    raise ValueError(f"particle_death holds {particle_death.size} bytes, "
                                     f"fewer than {count} int32 slots")
        return self._render(particle_pos, count, particle_death, frame, self.has_lifetime)

    def _render(self, pos: cl.Buffer, count: int, death: cl.Buffer | None, frame: int,
                lifetime: bool) -> RenderResult:
        if count <= 0:
            return RenderResult(self.rasteriser.blank(), 0)
        screen = self.project(pos, count, death if lifetime else None, frame, lifetime)
        if self.tint_channels:
            raise ValueError("a tinted scene renders through Simulation.render (the tint pass "
                             "reads the simulation's buffers)")
        return self.rasterise(screen, count)

    def render_positions(self, positions: np.ndarray) -> np.ndarray:
        """Upload host positions ``(n, 3)`` (or ``(n, 2)``; z is 0) and render them.

        Every row is drawn (no lifetimes); returns the float32 image."""
        return self.render_positions_result(positions).image

    def render_positions_result(self, positions: np.ndarray) -> RenderResult:
        """:meth:`render_positions` with the non-finite count."""
        pts = np.asarray(positions)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3, 4):
            raise ValueError(f"positions must have shape (n, 3), got {pts.shape}")
        n = pts.shape[0]
        if n == 0:
            return RenderResult(self.rasteriser.blank(), 0)
        packed = np.zeros((round_up(n, SCREEN_GRANULE), 4), self.real)
        packed[:n, : min(pts.shape[1], 3)] = pts[:, :3]
        buf = self._upload.get(n)
        cl.enqueue_copy(self.runtime.queue, buf, packed, is_blocking=True)
        return self._render(buf, n, None, 0, lifetime=False)

    # -- what the tests and the plan read -------------------------------------------------

    @property
    def last_alpha(self) -> np.ndarray | None:
        """The last image's premultiplied alpha ((h, w) float32: the coverage of the
        particles composited "over"); None for a scene without them."""
        return getattr(self.rasteriser, "last_alpha", None)

    @property
    def tile_size(self) -> int | None:
        """The exact rasteriser's tile edge in pixels (None for the others)."""
        return getattr(self.rasteriser, "tile_size", None)

    @property
    def pixel_vector(self) -> int | None:
        """The exact rasteriser's pixels per work item (None for the others)."""
        return getattr(self.rasteriser, "pixel_vector", None)

    @property
    def chunks_last_frame(self) -> int:
        """Chunks of the particles the last frame took (the exact rasteriser's tile
        lists bound them; 1 for the others)."""
        return getattr(self.rasteriser, "chunks_last_frame", 1)
