"""Rendering a point cache: ``particles-sim render CACHE SCENE``, frames without a run.

A point cache (``run --cache``: :mod:`particles.sinks.usd`, :mod:`particles.sinks.ply`)
holds every live particle of every written frame. A look change (exposure, epsilon, a
colour ramp, the view) then costs a render, not a simulation: each cached frame is put
into device buffers of the simulation's layout (:class:`particles.state.ParticleState`'s
attributes) and drawn by the code the run draws with
(:func:`particles.engine.drawing.draw_state`), with the scene's *current* ``render``
block, into the frame files ``run`` writes (:mod:`particles.sinks.frames`: the same
names, atomic files, and refusal to replace an earlier run's without ``overwrite``).

What is filled from the cache:

- ``particle_pos``: the positions (float32 in both caches: exact for a float32 scene);
- ``particle_vel`` (the motion buffer): the velocities in simulation units (USD's are
  divided by :func:`~particles.sinks.usd.velocity_scale` of the scene's timestep and
  substeps and the stage's fps). The cache stores velocities whatever the integrator,
  so a frame is drawn with the velocity convention (a speed ramp and motion blur read
  the velocity itself) also for position Verlet, whose run reads (p - p_prev) / dt_prev;
- ``particle_death``: USD's ``deathFrame`` (the last frame each particle is drawn at,
  written for scenes whose particles die), else -1 (never: every cached particle is
  alive at its frame, and only a fade out reads more);
- ``particle_birth``: frame - age;
- ``particle_color``: USD's ``displayColor`` where the scene's emitters have colours
  (flattened: the cache writes it as an indexed primvar). A cache of a scene with
  emitter looks (``particles:looks``) holds the looks' colour there instead, which a
  render recomputes from the scene's current looks; a particle's emitter colour is then
  the scene's, by its ``emitter`` primvar.

A look that needs what no cache stores is refused before anything is written, naming
the scene key: a fade out of mortal particles from a cache without ``deathFrame`` (a
PLY cache, or a USD cache of a scene whose particles did not die; ``render.fade``), a
ramp by emitter (``render.color.by``: the emitter index), emitters' colours from a cache
without them (a PLY cache, ``emitters[i].color``), and a view or exposure chosen by a
pre-roll (``render.center``/``render.width``), which simulates the scene from frame 0.
``render.exposure: "auto"`` is chosen from the cache's own sample frames, as the run's
pre-roll chooses it from the same frames simulated (refused where the cache lacks them).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pyopencl as cl

from particles.engine.build import EXPLOSION_LIMIT, shared_defines
from particles.engine.drawing import DrawnState, draw_state, project
from particles.errors import SceneError, SimulationError
from particles.look import look_of, look_values, over_size_bound, particle_draws, tint_defines
from particles.messages import shown
from particles.render import auto
from particles.render.pipeline import SCREEN_GRANULE, Renderer, render_plan
from particles.resources import require
from particles.runtime import Runtime
from particles.runtime.programs import round_up
from particles.scene.model import System
from particles.sinks import DEPTH, FrameOutput, Snapshot
from particles.sinks.frames import FrameSequenceSink
from particles.sinks.lock import FolderLocks, remove_stale
from particles.sinks.outputs import cache_format_for
from particles.sinks.usd import (
    DEATH_PRIMVAR,
    EMITTER_PRIMVAR,
    LOOKS_ATTRIBUTE,
    PRIM,
    velocity_scale,
)
from particles.state import ATTRIBUTES

__all__ = ["CachedFrame", "PointCache", "RenderCacheSummary", "open_cache", "render_cache"]


@dataclass(frozen=True)
class CachedFrame:
    """One frame of a cache, in the simulation's units."""

    frame: int
    positions: np.ndarray  # (n, 3) float32, scene units
    velocities: np.ndarray  # (n, 3), scene units per unit of simulated time
    ages: np.ndarray  # (n,) float32, frames since birth
    colors: np.ndarray | None  # (n, 3) linear RGB, or None where the cache has none
    deaths: np.ndarray | None = None  # (n,) int32 death indices, or None: never
    ids: np.ndarray | None = None  # (n,) int64 particle ids (USD), or None
    emitters: np.ndarray | None = None  # (n,) int32 emitter indices (-1 initial), or None


class PointCache:
    """A point cache read back: its frames and, one at a time, their particles."""

    #: "usd" or "ply".
    format: str
    path: Path
    frames: tuple[int, ...]
    #: Whether the cache holds each particle's colour, and its death index.
    has_colors: bool
    has_deaths: bool = False
    #: Whether it holds each particle's emitter and id (what the emitters' looks read).
    has_emitters: bool = False

    def frame(self, number: int, system: System) -> CachedFrame:
        raise NotImplementedError

    def _bad(self, why: str) -> SceneError:
        return SceneError(f"{shown(self.path)}: {why}; expected a point cache written by "
                          f"particles-sim run --cache.", path=str(self.path),
                          expected="a particles-sim point cache")


class UsdCache(PointCache):
    format = "usd"

    def __init__(self, path: Path) -> None:
        require("pxr", "usd", f"rendering the USD point cache {shown(path)}")
        from pxr import Tf, Usd, UsdGeom

        self.path = path
        if not path.is_file():
            raise self._bad("no such file" if not path.exists() else "is not a file")
        try:
            stage = Usd.Stage.Open(str(path))
        except Tf.ErrorException as exc:
            raise self._bad(f"usd-core cannot read it ({' '.join(str(exc).split())[:300]})"
                            ) from None
        if stage is None:
            raise self._bad("usd-core cannot read it")
        prim = stage.GetPrimAtPath(PRIM)
        if not prim or not prim.IsA(UsdGeom.Points):
            raise self._bad(f"holds no {PRIM} Points prim")
        self._points = UsdGeom.Points(prim)
        self._age = UsdGeom.PrimvarsAPI(prim).GetPrimvar("age")
        self._color = UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor")
        self._death = UsdGeom.PrimvarsAPI(prim).GetPrimvar(DEATH_PRIMVAR)
        self._emitter = UsdGeom.PrimvarsAPI(prim).GetPrimvar(EMITTER_PRIMVAR)
        if not self._age or not self._points.GetVelocitiesAttr():
            raise self._bad(f"its {PRIM} has no velocities or age primvar")
        self.fps = float(stage.GetTimeCodesPerSecond())
        samples = self._points.GetPointsAttr().GetTimeSamples()
        if not samples or any(t != int(t) for t in samples):
            raise self._bad("its points have no time samples, one a whole frame")
        self.frames = tuple(int(t) for t in samples)
        self.has_colors = bool(self._color) and bool(self._color.GetAttr().GetTimeSamples())
        self.has_deaths = bool(self._death) and bool(self._death.GetAttr().GetTimeSamples())
        self.has_emitters = (bool(self._emitter) and bool(self._emitter.GetAttr().GetTimeSamples())
                             and bool(self._points.GetIdsAttr().GetTimeSamples()))
        looks = prim.GetAttribute(LOOKS_ATTRIBUTE)
        #: displayColor is the looks' colour: emitter colours come from the scene.
        self.looks_colors = bool(looks) and bool(looks.Get())
        if self.looks_colors:
            self.has_colors = self.has_emitters
        self._stage = stage

    def frame(self, number: int, system: System) -> CachedFrame:
        t = float(number)
        positions = _vectors(self._points.GetPointsAttr().Get(t))
        scale = velocity_scale(float(system.integration.timestep),
                               system.integration.substeps, self.fps)
        velocities = _vectors(self._points.GetVelocitiesAttr().Get(t)).astype(
            np.float64) / scale
        ages = np.asarray(self._age.Get(t), dtype=np.float32).reshape(-1)
        colors = None
        if self.has_colors and not self.looks_colors:
            colors = _vectors(self._color.ComputeFlattened(t))
        deaths = ids = emitters = None
        if self.has_deaths:
            deaths = np.asarray(self._death.Get(t), dtype=np.int32).reshape(-1)
        if self.has_emitters:
            ids = np.asarray(self._points.GetIdsAttr().Get(t), dtype=np.int64).reshape(-1)
            emitters = np.asarray(self._emitter.Get(t), dtype=np.int32).reshape(-1)
        if self.has_colors and self.looks_colors:
            if len(emitters) and emitters.max() >= len(system.emitters):
                raise self._bad(f"frame {number} has particles of emitter "
                                f"{int(emitters.max())}, which the scene does not have")
            table = np.array([(1.0, 1.0, 1.0), *((e.color if e.color is not None else
                                                  (1.0, 1.0, 1.0)) for e in system.emitters)],
                             np.float32)
            colors = table[emitters + 1]
        n = len(positions)
        if len(velocities) != n or len(ages) != n or any(
                a is not None and len(a) != n for a in (colors, deaths, ids, emitters)):
            raise self._bad(f"frame {number} has arrays of different lengths")
        return CachedFrame(number, positions, velocities, ages, colors, deaths, ids, emitters)


class PlyCache(PointCache):
    format = "ply"
    has_colors = False
    FIELDS = ("x", "y", "z", "vx", "vy", "vz", "age")

    def __init__(self, folder: Path) -> None:
        require("plyfile", "ply", f"rendering the PLY point cache {shown(folder)}")
        from particles.sinks.ply import PlyCacheSink

        self.path = folder
        if not folder.is_dir():
            raise self._bad("no such folder" if not folder.exists() else "is not a folder")
        names = PlyCacheSink(folder)  # its numbering: the names a run writes
        try:
            found = {names.number(e.name): e.name for e in os.scandir(folder) if e.is_file()}
        except OSError as exc:
            raise self._bad(f"cannot list it ({exc.strerror or exc})") from None
        found.pop(None, None)
        if not found:
            raise self._bad("holds no points_0001.ply ... files")
        self.frames = tuple(sorted(found))
        self._names = found

    def frame(self, number: int, system: System) -> CachedFrame:
        from plyfile import PlyData

        path = self.path / self._names[number]
        try:
            data = PlyData.read(str(path))
            vertex = data["vertex"].data
        except (OSError, ValueError, KeyError, Exception) as exc:
            raise SceneError(f"{shown(path)}: cannot be read as a PLY point cache frame "
                             f"({' '.join(str(exc).split())[:300]}); expected a file written "
                             f"by particles-sim run --cache.", path=str(path),
                             expected="a particles-sim PLY cache frame") from None
        missing = [f for f in self.FIELDS if f not in (vertex.dtype.names or ())]
        if missing:
            raise SceneError(f"{shown(path)}: its vertices have no {', '.join(missing)}; "
                             f"expected a PLY point cache frame written by particles-sim run "
                             f"--cache.", path=str(path),
                             expected="a particles-sim PLY cache frame")
        positions = np.stack([vertex[a] for a in "xyz"], axis=1).astype(np.float32)
        velocities = np.stack([vertex[f"v{a}"] for a in "xyz"], axis=1).astype(np.float32)
        return CachedFrame(number, positions, velocities,
                           np.asarray(vertex["age"], np.float32), None)


def _vectors(value) -> np.ndarray:
    return np.asarray(value, dtype=np.float32).reshape(-1, 3)


def open_cache(path: str | os.PathLike) -> PointCache:
    """The cache at ``path`` (a USD file or a folder of PLY files), its frames listed;
    a :class:`SceneError` naming it when it is missing, unreadable or not a cache."""
    path = Path(path)
    fmt = cache_format_for(path)
    return UsdCache(path) if fmt.name == "usd" else PlyCache(path)


def _refuse(system: System, cache: PointCache, key: str, why: str) -> SceneError:
    scene = shown(system.source or "<scene>")
    return SceneError(
        f"{scene}: {key} {why}, which the point cache {shown(cache.path)} does not store, so "
        f"its frames cannot be drawn with this look; expected a scene without it, or the "
        f"frames of a run (particles-sim run).", path=str(system.source), json_path=key,
        expected=f"no {key}")


def check_look(system: System, cache: PointCache) -> None:
    """Refuse a look needing what ``cache`` lacks (the module docstring's list)."""
    render = system.render
    look = look_of(system)
    if look.fade_out > 0 and system.has_mortal_particles and not cache.has_deaths:
        raise _refuse(system, cache, "render.fade",
                      "fades particles out over their last frames: that needs each "
                      "particle's death frame (a USD cache of a scene whose particles "
                      "die holds it as deathFrame)")
    if look.looks and not cache.has_emitters:
        index = next(i for i, e in enumerate(system.emitters) if e.look is not None)
        raise _refuse(system, cache, f"emitters[{index}].look",
                      "draws particles by their emitter's look: that needs each particle's "
                      "emitter and id (a USD cache of a scene with emitters holds them)")
    if look.by == "emitter" and not cache.has_emitters:
        raise _refuse(system, cache, "render.color.by", "is \"emitter\": that needs each "
                      "particle's emitter")
    if look.emitter_colors and not cache.has_colors:
        index = next(i for i, e in enumerate(system.emitters) if e.color is not None)
        raise _refuse(system, cache, f"emitters[{index}].color",
                      "gives particles their emitter's colour: that needs each particle's "
                      "colour (a USD cache of a colour scene holds it as displayColor)")
    if auto.needs_view(system):
        raise _refuse(system, cache, "render.center",
                      "and render.width are not given (the view is framed from a pre-roll "
                      "that simulates the scene's first frames, frame 0 included): that "
                      "needs the simulation")
    if render.auto_exposure:
        wanted = auto.exposure_samples(render, shot_length(cache))
        missing = sorted(set(wanted) - set(cache.frames))
        if missing:
            raise _refuse(system, cache, "render.exposure",
                          f"is \"auto\", chosen from the light of frames "
                          f"{', '.join(map(str, wanted))}: that needs frames "
                          f"{', '.join(map(str, missing))}; give a number, or a cache of "
                          f"those frames")


class CachedBuffers:
    """The device buffers one cached frame is drawn from: those of
    :class:`particles.state.ParticleState` that the renderer reads, in its layout, the
    motion buffer holding the velocity (:attr:`stores_velocity`)."""

    stores_velocity = True

    def __init__(self, runtime: Runtime, system: System) -> None:
        self.runtime = runtime
        self.real = np.float64 if system.integration.real_bytes == 8 else np.float32
        look = look_of(system)
        self.looks, self.seed = look.looks, system.seed
        wanted = {"particle_pos": True, "particle_vel": True,
                  "particle_death": system.has_mortal_particles,
                  "particle_color": look.needs_color_buffer, "particle_birth": look.births}
        self.attributes = {a.name: a for a in ATTRIBUTES if wanted.get(a.name)}
        for name in ("particle_pos", "particle_vel", "particle_death", "particle_color",
                     "particle_birth"):
            setattr(self, name, None)
        self.capacity = 0

    @property
    def particle_motion(self) -> cl.Buffer:
        return self.particle_vel

    def fill(self, frame: CachedFrame) -> int:
        """Upload ``frame``; the slots in use."""
        n = len(frame.positions)
        if n > self.capacity:
            self.capacity = round_up(max(n, 1), SCREEN_GRANULE)
            for name, a in self.attributes.items():
                setattr(self, name, cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE,
                                              self.capacity * a.item_bytes(
                                                  np.dtype(self.real).itemsize)))
        if not n:
            return 0
        real = self.real
        arrays = {"particle_pos": _real4(frame.positions, real),
                  "particle_vel": _real4(frame.velocities, real),
                  "particle_death": (np.full(n, -1, np.int32) if frame.deaths is None
                                     else frame.deaths.astype(np.int32))}
        if "particle_birth" in self.attributes:
            arrays["particle_birth"] = (real(frame.frame) - frame.ages.astype(real)).astype(real)
        if "particle_color" in self.attributes:
            color = np.zeros((n, 4), real)
            if frame.colors is not None:
                color[:, :3] = frame.colors
            if frame.emitters is not None:
                color[:, 3] = frame.emitters
            if self.looks and frame.ids is not None:
                # As a run's births write it: the size draw where the colour was.
                color[:, 0] = particle_draws(frame.ids, self.seed)
            arrays["particle_color"] = color
        queue = self.runtime.queue
        for name in self.attributes:
            cl.enqueue_copy(queue, getattr(self, name), np.ascontiguousarray(arrays[name]))
        return n


def shot_length(cache: PointCache) -> int:
    """The length of the shot that wrote ``cache`` (its last frame): exposure "auto" is
    measured over it, as that run's pre-roll measured it (particles.render.auto)."""
    return max(int(cache.frames[-1]), 1) if len(cache.frames) else 1


def chosen_exposure(cache: PointCache, system: System, runtime: Runtime) -> System:
    """``system`` with ``exposure: "auto"`` chosen as the run's pre-roll chooses it
    (:func:`particles.preroll.preroll`), from the same sample frames drawn at exposure
    1, here from the cache (check_look made sure it holds them): by default frames over
    the whole shot, 1 to the cache's last."""
    render = system.render
    if not render.auto_exposure:
        return system
    probe = dataclasses.replace(system, render=dataclasses.replace(render, exposure=1.0,
                                                                     auto_view=False))
    drawer = CacheRenderer(cache, probe, runtime)
    images = []
    for number in auto.exposure_samples(render, shot_length(cache)):
        drawer.load(number)
        image = drawer.render()
        images.append(image.max(axis=2) if image.ndim == 3 else image)
    exposure = auto.within_light(auto.auto_exposure(images, render.tonemap), render)
    return dataclasses.replace(system, render=render.with_exposure(exposure))


def _real4(vectors: np.ndarray, real: type) -> np.ndarray:
    out = np.zeros((len(vectors), 4), real)
    out[:, :3] = vectors
    return out


class CacheRenderer:
    """Draws the frames of one cache with one scene's ``render`` block."""

    def __init__(self, cache: PointCache, system: System, runtime: Runtime) -> None:
        check_look(system, cache)
        self.cache = cache
        self.system = system
        self.runtime = runtime
        shared = shared_defines(system)
        look = look_of(system)
        tint = tint_defines(system, shared, velocity_from_prev=False)
        settings = system.render.static
        # The render programs as a run's plan has them (the tint's motion a velocity).
        part = runtime.settle(lambda traits: render_plan(settings, traits, shared, look,
                                                         tint).part)
        self.renderer = Renderer(runtime, settings, shared, programs=part.programs,
                                 look=look, look_values=look_values(system),
                                 over_size=partial(over_size_bound, system))
        self.buffers = CachedBuffers(runtime, system)
        self.limit = EXPLOSION_LIMIT[system.integration.real_bytes]
        self._state: DrawnState | None = None
        #: The last render's premultiplied alpha (SimulationCore.alpha).
        self.alpha: np.ndarray | None = None

    def load(self, number: int) -> None:
        frame = self.cache.frame(number, self.system)
        count = self.buffers.fill(frame)
        integration = self.system.integration
        timestep = float(integration.timestep)
        self._state = DrawnState(self.buffers, count, number, number - 1, timestep,
                                 integration.substeps * timestep, self.limit)

    def _check(self) -> None:
        nonfinite, exploded = self.renderer.state_flags()
        if nonfinite or exploded:
            raise SimulationError(
                f"{shown(self.cache.path)}: frame {self._state.frame} holds "
                f"{nonfinite + exploded:,} particle(s) with non-finite positions or beyond "
                f"|x| = {self.limit:.0e}; nothing of it is drawn.")

    def render(self) -> np.ndarray:
        """The loaded frame in linear light (:meth:`SimulationCore.render`'s image)."""
        drawn = draw_state(self.renderer, self._state, self.system.render.exposure, self._check)
        self.alpha = drawn.alpha
        return drawn.image

    def render_depth(self) -> np.ndarray:
        if not self._state.count:
            return self.renderer.depth(None, 0)
        screen = project(self.renderer, self._state, None, 0, self._check)
        return self.renderer.depth(screen, self._state.count)


@dataclass(frozen=True)
class RenderCacheSummary:
    frames: int
    seconds: float
    out: Path

    def line(self) -> str:
        rate = self.frames / self.seconds if self.seconds > 0 else math.inf
        return (f"{self.frames} frames rendered from the cache, {self.seconds:.2f} s, "
                f"{rate:.1f} frames/s, into {shown(self.out)}")


def frame_range(cache: PointCache, frames: tuple[int, int] | None) -> list[int]:
    """The cache's frames from ``frames`` (first, last; None: all), refused unless the
    cache holds every one of them."""
    if frames is None:
        return list(cache.frames)
    first, last = frames
    held = set(cache.frames)
    missing = [f for f in range(first, last + 1) if f not in held]
    if first > last or missing:
        span = f"{cache.frames[0]}-{cache.frames[-1]}"
        gaps = len(held) != cache.frames[-1] - cache.frames[0] + 1
        raise SceneError(
            f"{shown(cache.path)}: --frames {first}-{last} asks for frames the cache does not "
            f"hold (it has frames {span}{', with gaps' if gaps else ''}); expected a range "
            f"within {span}.", path=str(cache.path),
            value=f"{first}-{last}", expected=f"frames within {span}")
    return list(range(first, last + 1))


def render_cache(cache_path: str | os.PathLike, system: System, out: str | os.PathLike, *,
                 frames: tuple[int, int] | None = None, format: str = "png8",
                 overwrite: bool = False, device: str | None = None,
                 runtime: Runtime | None = None) -> RenderCacheSummary:
    """Render ``frames`` of the cache at ``cache_path`` with ``system``'s look into the
    folder ``out``, as ``run -o out --format format`` names and writes them. Everything
    that can be refused (the cache, the frames, the look, the folder, an extra) is
    refused before a file is written."""
    sink = FrameSequenceSink(Path(out), format, overwrite=overwrite)
    cache = open_cache(cache_path)
    numbers = frame_range(cache, frames)
    check_look(system, cache)
    first, last = numbers[0], numbers[-1]
    sink.check(system, first, last)
    runtime = runtime or Runtime(device)
    system = chosen_exposure(cache, system, runtime)
    drawer = CacheRenderer(cache, system, runtime)
    depth = DEPTH in sink.needs
    locks = FolderLocks()
    opened = completed = False
    error: BaseException | None = None
    started = time.time()
    start = time.perf_counter()
    try:
        locks.acquire(sink.folders())
        sink.check(system, first, last)  # again, now that no run can write there
        for folder in locks.alone_in():  # what a killed run or render left, as run does
            remove_stale(folder, [sink.stale], started)
        sink.open(system, first, last)
        opened = True
        for number in numbers:
            drawer.load(number)
            image = drawer.render()
            nearest = drawer.render_depth() if depth else None
            timestep = float(system.integration.timestep)
            snapshot = Snapshot(number, number * system.integration.substeps * timestep,
                                timestep)
            sink.write(FrameOutput(number, snapshot, image, nearest, drawer.alpha))
        sink.flush()
        completed = True
    except BaseException as exc:
        error = exc
    try:
        if opened:
            try:
                sink.close(completed)
            except BaseException as exc:
                error = error or exc
    finally:
        locks.release()
        if error is not None and not opened:
            locks.remove_created()
    if error is not None:
        raise error
    return RenderCacheSummary(len(numbers), time.perf_counter() - start, Path(out))


def frames_option(text: str) -> tuple[int, int]:
    """``A-B`` (or ``A``) as (first, last)."""
    parts = text.split("-")
    try:
        if len(parts) == 1:
            first = last = int(parts[0])
        elif len(parts) == 2:
            first, last = int(parts[0]), int(parts[1])
        else:
            raise ValueError
    except ValueError:
        raise SceneError(f"--frames: got {text!r}; expected A-B (first and last frame, "
                         f"whole numbers) or A.", value=text, expected="A-B") from None
    if first < 1 or last < first:
        raise SceneError(f"--frames: got {text!r}; expected 1 <= A <= B.", value=text,
                         expected="1 <= A <= B")
    return first, last
