"""The USD point cache: the whole run as one animated ``UsdGeom.Points`` prim.

``points.usdc`` (binary crate), ``points.usda`` (text) or ``points.usd`` (crate) holds,
through Pixar's ``usd-core`` (the ``usd`` extra):

- ``/World`` (an ``Xform``, the stage's default prim) and under it ``/World/particles``
  (:data:`PRIM`), a ``Points`` prim with one time sample per written frame (time code =
  frame number) of ``points`` (position, scene units), ``velocities`` (scene units per
  second of playback, see below), ``ids`` (:attr:`Simulation.ids`, int64; the same
  particle keeps its id, so importers can follow particles whose count changes),
  and ``extent``; ``widths`` once, not time-sampled (``2 * render.epsilon``, the
  diameter of every particle's disc, constant interpolation); the primvars ``age``
  (float, vertex: frames since the particle's birth) and, for a colour scene,
  ``displayColor`` (vertex: the particle's own linear RGB colour,
  :attr:`Simulation.colors`) and, for a scene whose particles die, ``deathFrame`` (int,
  vertex: the last frame the particle is drawn at, :attr:`Simulation.deaths`; what
  ``particles-sim render`` needs for a fade out) and, for a scene with emitters,
  ``emitter`` (int, vertex: the point's emitter index, -1 for an initial particle), and
  :data:`ID_PRIMVAR` (int, vertex: ``ids`` again, as 32-bit integers), all from the
  frame's :class:`~particles.snapshot.Snapshot`;
- stage metadata: ``timeCodesPerSecond`` = ``framesPerSecond`` = ``fps``,
  ``startTimeCode`` / ``endTimeCode`` = the run's first and last frame, ``upAxis`` = ``Y``
  (the renderer's views are y-up: the original's view looks down -z with +y up, and a
  camera's default ``up`` is +y), ``metersPerUnit`` = 1 (a scene unit is taken as one
  metre; scenes have no physical unit).

Blender (its USD importer, 5.0; ``scripts/blender_usd_check.py`` checks what it makes of
a cache) reads the prim as a point cloud animated by a Mesh Sequence Cache modifier:
``points`` as ``position``, ``widths`` as ``radius`` (half of them, the constant one
given to every point), ``velocities`` as ``velocity``, every primvar as an attribute of
its name (``displayColor`` a colour attribute), the stage's Y up as a rotation of the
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
particle per frame, 12 more with colours, 4 more with emitters, 4 more with death
frames) stay in memory until the end.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from particles.errors import ParticlesError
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
#: Samples gathered before a binary cache is saved to its file (bounding the memory).
FLUSH_BYTES = 64 * 2**20


def velocity_scale(timestep: float, substeps: int, fps: float) -> float:
    """USD velocity (units per second of playback) over simulation velocity (units per
    unit of simulated time): simulated time per frame, times frames per second."""
    return timestep * substeps * fps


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
        # One width for every particle of the run (the scene has one disc size): written
        # once with constant interpolation, not per point per frame.
        self._width = 2.0 * float(system.render.epsilon)
        points.CreateWidthsAttr().Set(Vt.FloatArray([self._width]))
        points.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        points.CreateExtentAttr()
        self._age = UsdGeom.PrimvarsAPI(points).CreatePrimvar(
            "age", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        self._color = None
        self._death = None
        if system.has_mortal_particles:
            self._death = UsdGeom.PrimvarsAPI(points).CreatePrimvar(
                DEATH_PRIMVAR, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        self._id = UsdGeom.PrimvarsAPI(points).CreatePrimvar(
            ID_PRIMVAR, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        self._emitter = None
        if system.emitters:  # which emitter each point came from (-1: an initial particle)
            self._emitter = UsdGeom.PrimvarsAPI(points).CreatePrimvar(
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
        points.GetExtentAttr().Set(_extent(snap.positions, self._width), t)
        self._age.Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(snap.ages, np.float32)), t)
        colors = snap.colors
        if colors is not None:
            if self._color is None:
                self._color = points.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
            self._color.Set(Vt.Vec3fArray.FromNumpy(_f32(colors)), t)
        if self._emitter is not None and snap.emitter_indices is not None:
            self._emitter.Set(Vt.IntArray.FromNumpy(
                np.ascontiguousarray(snap.emitter_indices, dtype=np.int32)), t)
        if self._death is not None and snap.deaths is not None:
            self._death.Set(Vt.IntArray.FromNumpy(
                np.ascontiguousarray(snap.deaths, dtype=np.int32)), t)
        self._unsaved += len(positions) * ((40 if colors is None else 52)
                                           + (4 if self._death is not None else 0)
                                           + (4 if self._emitter is not None else 0))
        if self._crate and self._unsaved >= FLUSH_BYTES:
            self._save()
            self._unsaved = 0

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
        self._emitter = self._id = None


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
