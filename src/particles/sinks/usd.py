"""The USD point cache: the whole run as one animated ``UsdGeom.Points`` prim.

``points.usdc`` (binary crate), ``points.usda`` (text) or ``points.usd`` (crate) holds,
through Pixar's ``usd-core`` (the ``usd`` extra):

- ``/World`` (an ``Xform``, the stage's default prim) and under it ``/World/particles``
  (:data:`PRIM`), a ``Points`` prim with one time sample per written frame (time code =
  frame number) of ``points`` (position, scene units), ``velocities`` (scene units per
  second of playback, see below), ``ids`` (:attr:`Simulation.ids`, int64; the same
  particle keeps its id, so importers can follow particles whose count changes),
  and ``extent``; ``widths`` (diameters: ``2 * render.epsilon`` once, not time-sampled,
  constant interpolation, for a scene without emitter looks; see below for looks); the
  primvars ``age`` (float, vertex: frames since the particle's birth) and, for a colour
  scene, ``displayColor`` (vertex: the particle's own linear RGB colour,
  :attr:`Simulation.colors`, the emitter's) and, for a scene whose particles die,
  ``deathFrame`` (int, vertex: the last frame the particle is drawn at,
  :attr:`Simulation.deaths`; what ``particles-sim render`` needs for a fade out) and,
  for a scene with emitters, ``emitter`` (int, vertex: the point's emitter index, -1
  for an initial particle), and :data:`ID_PRIMVAR` (int, vertex: ``ids`` again, as
  32-bit integers), all from the frame's :class:`~particles.snapshot.Snapshot`.
  ``displayColor`` is an *indexed* primvar: each frame's distinct colours once, in the
  order they first occur, and ``primvars:displayColor:indices`` (int, per point); a
  colour that a whole group shares is stored once a frame (what USD's
  ``ComputeFlattened``, Blender and Houdini expand back per point);
- stage metadata: ``timeCodesPerSecond`` = ``framesPerSecond`` = ``fps``,
  ``startTimeCode`` / ``endTimeCode`` = the run's first and last frame, ``upAxis`` = ``Y``
  (the renderer's views are y-up: the original's view looks down -z with +y up, and a
  camera's default ``up`` is +y), ``metersPerUnit`` = 1 (a scene unit is taken as one
  metre; scenes have no physical unit).

A scene with emitter looks (``emitters[i].look`` or ``initialParticles.look``) writes
each particle's look as :func:`look_primvars` computes it (the formulas of
:func:`particles.look.looks_reference`, curves over life evaluated exactly where the
device samples them), at frame ``now`` with the particle's normalised age ``a``:

- ``displayColor`` = ``rgb(a) * ramp * intensity(a)``: the particle's own colour
  (the look's colour, over life or constant, else its emitter's, else white) times the
  ``render.color`` ramp where the scene has one by ``age``, ``speed`` or ``emitter`` (a
  ramp by ``depth`` is the camera's, not the particle's, and is left out) times its
  intensity: linear RGB, HDR (past 1 where the intensity makes it), *not* multiplied by
  its opacity or fade (straight, not premultiplied: Houdini's ``Cd``);
- ``displayOpacity`` = ``opacity(a) * fade`` (the look's fade, else ``render.fade``)
  for every particle, "add" and "over" alike: what the renderer draws of a particle is
  ``displayColor * displayOpacity`` (premultiplied), which an "over" particle
  composites with coverage ``displayOpacity`` and an "add" one adds, occluding nothing
  (in the renderer's tint an "add" particle's alpha is 0; the opacity is kept here so
  that a downstream shader gets its light without knowing the blend). Which groups are
  "over" is :data:`GROUP_BLENDS_ATTRIBUTE`;
- ``widths`` = ``2 * size`` (the disc's diameter, scene units, the ``sizeRange`` draw
  applied), per point (vertex interpolation) where sizes differ within a frame (a size
  over life, a ``sizeRange``, groups of different sizes); else one constant width,
  written once (or once a frame where a look's size is a curve over frames);
- once, not time-sampled, as custom attributes of the prim (not primvars: Blender's
  importer, 5.0.1, stops reading a prim's primvars at the first it does not convert,
  such as a constant string array or a ``half[]`` one, and drops those after it):
  :data:`LOOKS_ATTRIBUTE` (bool, true), :data:`GROUP_NAMES_ATTRIBUTE` and
  :data:`GROUP_BLENDS_ATTRIBUTE` (``token[]``: element 0 the initial particles, element
  ``k + 1`` emitter ``k``, so that the ``emitter`` primvar + 1 indexes them).

Neither the smooth mode's size factor (the renderer's taller cone for a bigger disc,
``size / epsilon``), nor the light scale, nor the lights' shading of "over" particles
(``render.lights``), nor motion blur or depth of field is in these values: they are
the particle's, not the view's. ``particles-sim render`` of such a cache reads none of
them: it recomputes the looks from the scene's current ones (``emitter``, ``ids``,
``age``, ``deathFrame``).

Blender (its USD importer, 5.0; ``scripts/blender_usd_check.py`` checks what it makes of
a cache) reads the prim as a point cloud animated by a Mesh Sequence Cache modifier:
``points`` as ``position``, ``widths`` as ``radius`` (half of them: the constant one
given to every point, or each point's own), ``velocities`` as ``velocity``, every
primvar as an attribute of its name (``displayColor`` a colour attribute, flattened,
HDR values kept; ``displayOpacity`` a float one), the stage's Y up as a rotation of the
object. It does not read the Points schema's ``ids``; Blender's own point identity is
an ``id`` integer attribute (what Geometry Nodes' *ID* input and *Random Value* read, so
that a particle keeps its random values while others are born and die), hence the
``id`` primvar (``ids`` wrapped to 32 bits past 2**31 - 1 births, Blender's integer; 4
bytes per point per frame). Blender keeps its scene's frame rate: set it to ``fps``
(Output properties) for playback and motion blur from ``velocities`` to be right.

Velocities: the simulation's are scene units per unit of *simulated* time; one frame is
``timestep * substeps`` of it and lasts ``1 / fps`` seconds of playback, so the stored
velocity is ``v * timestep * substeps * fps``. Then ``points + velocities * dt / fps``
(``dt`` in time codes) is where motion blur and sub-frame interpolation put a particle,
as USD defines it.

The file is in place only when the run ends well (:mod:`particles.sinks.whole`). A
binary (crate) cache is saved to its temporary file whenever :data:`FLUSH_BYTES` of
samples have gathered, which usd-core appends to the file and then no longer holds in
memory; a text (``.usda``) one can only be written whole, so its samples (40 bytes per
particle per frame, about 4 more with (indexed) colours, 24 more with looks, 4 more with
emitters, 4 more with death frames) stay in memory until the end.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from particles.errors import ParticlesError
from particles.look import look_of
from particles.messages import shown
from particles.resources import require
from particles.sinks.base import (
    AGES,
    COLORS,
    DEATHS,
    EMITTERS,
    IDS,
    POSITIONS,
    VELOCITIES,
    FrameOutput,
)
from particles.sinks.whole import WholeFileSink

if TYPE_CHECKING:
    from particles.scene.model import System

FEATURE = "a USD point cache (--cache FILE.usdc)"
#: The extensions of a USD file (``.usd`` is written as binary crate).
SUFFIXES = (".usd", ".usdc", ".usda")
#: Where the particles are on the stage (under the default prim, ``/World``).
PRIM = "/World/particles"
#: How many metres a scene unit is taken to be (stage metadata ``metersPerUnit``).
METERS_PER_UNIT = 1.0
#: The primvar of each particle's death index (scenes whose particles die).
DEATH_PRIMVAR = "deathFrame"
#: The primvar of each point's emitter (its index in the scene's ``emitters``; -1 for an
#: initial particle), in scenes with emitters.
EMITTER_PRIMVAR = "emitter"
#: The primvar of each point's id as Blender reads it (its point cloud's ``id``
#: attribute; Blender's importer skips the Points schema's ``ids``).
ID_PRIMVAR = "id"
#: The prim's attribute saying that its ``displayColor`` is the looks' colour (bool,
#: written once; a scene with emitter looks): the cache reader then takes each
#: particle's emitter colour from the scene and the ``emitter`` primvar instead.
LOOKS_ATTRIBUTE = "particles:looks"
#: The prim's attributes naming each group and its blend (``token[]``, written once):
#: element 0 the initial particles, element k + 1 emitter k (the ``emitter`` primvar + 1).
GROUP_NAMES_ATTRIBUTE = "particles:groupNames"
GROUP_BLENDS_ATTRIBUTE = "particles:groupBlends"
#: Samples gathered before a binary cache is saved to its file (bounding the memory).
FLUSH_BYTES = 64 * 2**20


def velocity_scale(timestep: float, substeps: int, fps: float) -> float:
    """USD velocity (units per second of playback) over simulation velocity (units per
    unit of simulated time): simulated time per frame, times frames per second."""
    return timestep * substeps * fps


def look_primvars(system: System, now: float, *, emitters: np.ndarray, ages: np.ndarray,
                  deaths: np.ndarray | None, ids: np.ndarray,
                  velocities: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each particle's look as the cache writes it (the module docstring's definitions):
    its colour (n, 3) float64 linear RGB, HDR (``displayColor``), its opacity (n,)
    (``displayOpacity``) and its disc radius (n,) in scene units (``widths`` / 2), at
    frame ``now``. The formulas are :func:`particles.look.looks_reference`'s: the
    colour is its weight without the opacity, the fade and the smooth mode's size factor
    (``rgb * ramp * intensity``); the opacity is its ``opacity * fade`` for every blend
    (its alpha, which is 0 for "add"). ``velocities``: simulation units, for a ramp by
    speed."""
    from particles.look import look_values_of, ramp_colors

    render = system.render
    ages = np.asarray(ages, np.float64)
    emitters = np.asarray(emitters)
    v = look_values_of(system, now, emitters=emitters, ages=ages, deaths=deaths, ids=ids)
    colors = v.rgb * v.intensity[:, None]
    opacity = v.opacity * v.fade
    size = v.size
    ramp = render.color
    if ramp is not None and ramp.by != "depth":  # the depth is the view's, not the particle's
        values = {"age": ages, "emitter": emitters.astype(np.float64),
                  "speed": (np.linalg.norm(np.asarray(velocities, np.float64).reshape(-1, 3),
                                           axis=1) if velocities is not None else None)
                  }[ramp.by]
        if values is not None:
            colors = colors * ramp_colors(system, values)
    return colors, opacity, size


def sizes_vary(system: System) -> bool:
    """Whether particles of one frame can have different disc sizes: a size over life or
    a ``sizeRange``, or groups of different sizes (else one width a frame)."""
    from particles.scene.curves import OverLife

    eps = system.render.epsilon
    groups = [e.look for e in system.emitters]
    if system.initial_particles.count or not groups:  # a group with particles
        groups.insert(0, system.initial_particles.look)
    sizes = set()
    for look in groups:
        if look is not None and (look.size_range is not None
                                 or isinstance(look.size, OverLife)):
            return True
        sizes.add(repr(look.size) if look is not None and look.size is not None else eps)
    return len(sizes) > 1


def _indexed(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float32 rows ``values`` (n, 3) as an indexed primvar's distinct rows, in the order
    each first occurs, and each row's index into them (int32): ``distinct[indices] ==
    values``, bit for bit. In first-occurrence order a run of distinct rows gets
    consecutive indices, which the crate's integer compression keeps to a few bits
    each. (A sort of the rows' bit patterns: np.unique(axis=0) takes 3x as long.)"""
    values = np.ascontiguousarray(values, np.float32).reshape(-1, 3)
    n = len(values)
    if not n:
        return values, np.zeros(0, np.int32)
    bits = values.view(np.uint32).astype(np.uint64)
    high = (bits[:, 0] << np.uint64(32)) | bits[:, 1]
    low = bits[:, 2]
    order = np.lexsort((low, high))
    high, low = high[order], low[order]
    new = np.empty(n, bool)
    new[0] = True
    new[1:] = (high[1:] != high[:-1]) | (low[1:] != low[:-1])
    group = np.cumsum(new) - 1  # each sorted row's distinct row
    first = np.minimum.reduceat(order, np.flatnonzero(new))  # where each first occurs
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    indices = np.empty(n, np.int32)
    indices[order] = rank[group]
    return values[np.sort(first)], indices


class UsdCacheSink(WholeFileSink):
    """Every live particle, each written frame, as time samples of one ``Points`` prim."""

    needs = frozenset({POSITIONS, VELOCITIES, IDS, AGES, COLORS, DEATHS, EMITTERS})
    what = "the USD point cache"
    label = "USD point cache"
    option = "--cache"
    suffixes = SUFFIXES

    def __init__(self, path: Path, *, fps: float = 24.0, overwrite: bool = False) -> None:
        require("pxr", "usd", FEATURE)
        super().__init__(path, overwrite=overwrite)
        self.fps = float(fps)
        self._stage = None
        self._points = None
        self._age = None
        self._color = None
        self._death = None
        self._id = None
        self._emitter = None
        self._opacity = None
        self._system = None
        self._looks = self._vertex_widths = self._animated_width = False
        self._width = 0.0
        self._substeps = 1
        self._crate = True
        self._unsaved = 0

    def check(self, system: System, first: int, last: int) -> None:
        require("pxr", "usd", FEATURE)
        super().check(system, first, last)

    def start(self, system: System, tmp: Path, first: int, last: int) -> None:
        from pxr import Sdf, Usd, UsdGeom, Vt

        stage = Usd.Stage.CreateNew(str(tmp))
        self._stage = stage
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, METERS_PER_UNIT)
        stage.SetTimeCodesPerSecond(self.fps)
        stage.SetFramesPerSecond(self.fps)
        stage.SetStartTimeCode(first)
        stage.SetEndTimeCode(last)
        scene = str(system.source) if system.source is not None else "<scene>"
        stage.GetRootLayer().documentation = (
            f"Particles of {scene}, frames {first} to {last}, written by particles-sim.")
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        points = UsdGeom.Points.Define(stage, PRIM)
        points.CreatePointsAttr()
        points.CreateVelocitiesAttr()
        points.CreateIdsAttr()
        primvars = UsdGeom.PrimvarsAPI(points)
        self._system = system
        self._looks = look_of(system).looks
        self._vertex_widths = self._looks and sizes_vary(system)
        self._width = 2.0 * float(system.render.epsilon)
        widths = points.CreateWidthsAttr()
        if self._vertex_widths:  # each particle its own disc: a width per point per frame
            points.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
        else:
            # One width for every particle of a frame: constant interpolation, written
            # once (or once a frame where a look's size is a curve over frames).
            if self._looks:
                self._width = 2.0 * float(look_primvars(
                    system, float(first), emitters=np.array([_first_group(system)]),
                    ages=np.zeros(1), deaths=None, ids=np.zeros(1, np.int64))[2][0])
            widths.Set(Vt.FloatArray([self._width]))
            points.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        self._animated_width = (self._looks and not self._vertex_widths
                                and _sizes_animated(system))
        points.CreateExtentAttr()
        self._age = primvars.CreatePrimvar("age", Sdf.ValueTypeNames.FloatArray,
                                           UsdGeom.Tokens.vertex)
        self._color = self._opacity = None
        if self._looks:
            # The looks' colour and opacity (look_primvars), and which the looks are.
            self._color = points.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
            self._opacity = points.CreateDisplayOpacityPrimvar(UsdGeom.Tokens.vertex)
            prim = points.GetPrim()
            prim.CreateAttribute(LOOKS_ATTRIBUTE, Sdf.ValueTypeNames.Bool,
                                 custom=True).Set(True)
            looks = [system.initial_particles.look, *(e.look for e in system.emitters)]
            names = ["initial", *(e.name or f"emitter {i}"
                                  for i, e in enumerate(system.emitters))]
            prim.CreateAttribute(GROUP_NAMES_ATTRIBUTE, Sdf.ValueTypeNames.TokenArray,
                                 custom=True).Set(Vt.TokenArray(names))
            prim.CreateAttribute(GROUP_BLENDS_ATTRIBUTE, Sdf.ValueTypeNames.TokenArray,
                                 custom=True).Set(Vt.TokenArray(
                                     [k.blend if k is not None else "add" for k in looks]))
        self._death = None
        if system.has_mortal_particles:
            self._death = primvars.CreatePrimvar(
                DEATH_PRIMVAR, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        self._id = primvars.CreatePrimvar(
            ID_PRIMVAR, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        self._emitter = None
        if system.emitters:  # which emitter each point came from (-1: an initial particle)
            self._emitter = primvars.CreatePrimvar(
                EMITTER_PRIMVAR, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        self._points = points
        self._substeps = system.integration.substeps
        self._crate = tmp.suffix.lower() != ".usda"
        self._unsaved = 0

    def write(self, out: FrameOutput) -> None:
        from pxr import UsdGeom, Vt

        snap, t = out.snapshot, float(out.frame)
        points = self._points
        positions = Vt.Vec3fArray.FromNumpy(_f32(snap.positions))
        points.GetPointsAttr().Set(positions, t)
        points.GetVelocitiesAttr().Set(
            Vt.Vec3fArray.FromNumpy(_f32(snap.velocities * velocity_scale(
                snap.timestep, self._substeps, self.fps))), t)
        ids = np.ascontiguousarray(snap.ids, dtype=np.int64)
        points.GetIdsAttr().Set(Vt.Int64Array.FromNumpy(ids), t)
        # Wrapped to 32 bits (numpy's cast is modular): still distinct for 2**32 births.
        self._id.Set(Vt.IntArray.FromNumpy(ids.astype(np.int32)), t)
        self._age.Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(snap.ages, np.float32)), t)
        n = len(positions)
        width = self._width
        if self._looks:
            emitters = (snap.emitter_indices if snap.emitter_indices is not None
                        else np.full(n, -1, np.int32))
            colors, opacity, size = look_primvars(
                self._system, t, emitters=emitters, ages=snap.ages, deaths=snap.deaths,
                ids=snap.ids, velocities=snap.velocities)
            self._set_colors(_f32(colors), t)
            self._opacity.Set(Vt.FloatArray.FromNumpy(
                np.ascontiguousarray(opacity, np.float32)), t)
            widths = np.ascontiguousarray(2.0 * size, np.float32)
            if self._vertex_widths:
                points.GetWidthsAttr().Set(Vt.FloatArray.FromNumpy(widths), t)
                width = float(widths.max()) if n else 0.0
            elif self._animated_width and n:
                width = float(widths[0])
                points.GetWidthsAttr().Set(Vt.FloatArray([width]), t)
        elif snap.colors is not None:
            if self._color is None:
                self._color = points.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
            self._set_colors(_f32(snap.colors), t)
        points.GetExtentAttr().Set(_extent(snap.positions, width), t)
        if self._emitter is not None and snap.emitter_indices is not None:
            self._emitter.Set(Vt.IntArray.FromNumpy(
                np.ascontiguousarray(snap.emitter_indices, dtype=np.int32)), t)
        if self._death is not None and snap.deaths is not None:
            self._death.Set(Vt.IntArray.FromNumpy(
                np.ascontiguousarray(snap.deaths, dtype=np.int32)), t)
        self._unsaved += n * (40 + (24 if self._looks else 0)
                              + (4 if self._color is not None else 0)
                              + (4 if self._death is not None else 0)
                              + (4 if self._emitter is not None else 0))
        if self._crate and self._unsaved >= FLUSH_BYTES:
            self._save()
            self._unsaved = 0

    def _set_colors(self, colors: np.ndarray, t: float) -> None:
        """displayColor at ``t`` as an indexed primvar (its distinct colours and each
        point's index): a colour shared by many points is stored once a frame."""
        from pxr import Vt

        distinct, indices = _indexed(colors)
        self._color.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(distinct)), t)
        self._color.SetIndices(Vt.IntArray.FromNumpy(indices), t)

    def finish(self) -> None:
        self._save()
        self._release()

    def _save(self) -> None:
        if not self._stage.GetRootLayer().Save():
            raise ParticlesError(f"{shown(self.path)}: usd-core could not write the USD point "
                                 f"cache.")

    def abort(self) -> None:
        self._release()

    def _release(self) -> None:
        # The stage's layer stays registered (by the temporary file's name) while held.
        self._stage = self._points = self._age = self._color = self._death = None
        self._emitter = self._id = self._opacity = self._system = None


def _first_group(system: System) -> int:
    """The group whose particles a one-size scene's width is taken from (one that has
    particles: :func:`sizes_vary` leaves out initial particles where there are none)."""
    return 0 if system.emitters else -1


def _sizes_animated(system: System) -> bool:
    """Whether a look's size is a curve over frames (one width a frame, time-sampled)."""
    from particles.scene.curves import animated

    return any(k is not None and animated(k.size)
               for k in (system.initial_particles.look, *(e.look for e in system.emitters)))


def _f32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float32).reshape(-1, 3))


def _extent(positions: np.ndarray, width: float) -> object:
    """The points' bounds grown by half the width, as UsdGeom computes them."""
    from pxr import Vt

    p = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
    if not len(p):
        return Vt.Vec3fArray(0)
    half = np.float32(width / 2)
    return Vt.Vec3fArray.FromNumpy(np.stack([p.min(axis=0) - half, p.max(axis=0) + half]))
