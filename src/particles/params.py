"""The scene's numbers on the device: one parameter buffer, and the step parameters.

Structure is decided at build time, numbers at run time. ``-D`` defines say which
force kinds a scene has, how many of each and where their numbers lie
(:meth:`ParamLayout.defines`); every number a user could animate (strengths, masses,
points, falloff ranges, softening, n-body and boids weights) lives in one buffer of
reals, filled by :func:`pack` and uploaded into a persistent device buffer. A scene
whose numbers do not change over time uploads it once, at the start (``plan`` lists
that upload and 0 bytes per frame).

Layout of the buffer:

- point forces, grouped by kind in the order each kind first appears in the scene; a
  force's record is the header every point force has (:data:`POINT_HEADER`: its point,
  strength, noise, unit axis and falloff; named ``F_X``... in kernels/forces.h) followed
  by its kind's own numbers (``ForceKind.params``, named ``<KIND>_<NAME>`` in the kind's
  ``.cl`` file);
- then one record per pair kind present, for all its forces together
  (``<KIND>_PARAMS`` is its offset; kernels/pairwise.cl names the fields).

The integrators' per-step numbers travel as one struct argument instead
(:func:`step_params`, ``step_params`` in kernels/common.h).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from particles import colliders
from particles.colliders import RECORD
from particles.colliders import pack as pack_collider
from particles.forces import kind as force_kind
from particles.runtime.defines import Define
from particles.scene.curves import animated, evaluated
from particles.scene.limits import direction
from particles.scene.model import System, most

#: The fields every point force's record starts with, in order (kernels/forces.h).
POINT_HEADER = ("X", "Y", "Z", "STRENGTH", "NOISE", "AX", "AY", "AZ", "FALLOFF",
                "FALLOFF_MIN", "FALLOFF_MAX", "FALLOFF_SHAPE")
#: The fields a point force's header gains in a scene with emitter groups: its group
#: mask (System.group_mask) as two 16-bit halves, exact in float32 (kernels/forces.h).
GROUP_HEADER = ("GROUP_LO", "GROUP_HI")
#: FALLOFF_SHAPE's numbers, and the bits of <KIND>_FALLOFF_SHAPES.
FALLOFF_SHAPE_CODES = {"sphere": 0, "tube": 1, "plane": 2}


def point_header(force) -> list[float]:
    """The header of a point force's record (see POINT_HEADER), for a force whose curves
    are evaluated. An animated axis passing through zero is packed as zero: no swirl, a
    tube falloff measures |r| and a plane one 0 at that instant."""

    axis = direction(force.axis)  # zero stays zero; no square under- or overflows
    fall = force.falloff
    return [*force.position, force.strength, force.noise, *axis, fall.strength, fall.min,
            fall.max, float(FALLOFF_SHAPE_CODES[fall.shape])]


def header_size(system: System) -> int:
    """Reals of the header of each point force's record in ``system``."""
    return len(POINT_HEADER) + (len(GROUP_HEADER) if system.uses_groups else 0)


def group_header(system: System, force) -> list[float]:
    """The group fields of a point force's record (GROUP_HEADER), empty without groups."""
    if not system.uses_groups:
        return []
    mask = system.group_mask(force)
    return [float(mask & 0xFFFF), float(mask >> 16)]


@dataclass(frozen=True)
class ForceGroup:
    """The forces of one kind: where their numbers lie in the buffer."""

    kind: str
    forces: tuple[int, ...]  # indices into System.forces
    offset: int
    stride: int  # reals per force (point kinds); the record's size (pair kinds)


@dataclass(frozen=True)
class ParamLayout:
    """Where every number of a scene lives in its parameter buffer (fixed for a run)."""

    point_groups: tuple[ForceGroup, ...]
    pair_groups: tuple[ForceGroup, ...]
    size: int  # reals; at least 1, as OpenCL has no empty buffers
    collider_offset: int = 0  # where the colliders' records start (particles.colliders)

    def point_defines(self, system: System) -> dict[str, Define]:
        """Defines of kernels/forces.h: which point kinds, how many, where."""

        out: dict[str, Define] = {}
        if not self.point_groups:
            return out
        out["POINT_FORCE_KINDS"] = len(self.point_groups)
        records = 0
        for i, group in enumerate(self.point_groups):
            kind = force_kind(group.kind)
            forces = [system.forces[j] for j in group.forces]
            out[f"PF_KIND_{i}"] = group.kind
            out[f"PF_COUNT_{i}"] = len(group.forces)
            out[f"PF_OFFSET_{i}"] = group.offset
            out[f"PF_STRIDE_{i}"] = group.stride
            if system.uses_groups:
                # Noise streams as without groups (kernels/forces.h NOISE_STREAM).
                out[f"PF_RECORDS_{i}"] = records
            records += len(group.forces)
            # The falloff's structure, shared by every kind (forces.h): a common small
            # integer exponent becomes multiplications (-1: powr at run time), and only
            # the distance shapes the forces use are compiled in (a bit each).
            exponents = {f.falloff.integer_strength for f in forces}
            out[f"{kind.macro}_FALLOFF_POW"] = (exponents.pop() if len(exponents) == 1
                                                and None not in exponents else -1)
            out[f"{kind.macro}_FALLOFF_SHAPES"] = sum(
                1 << code for name, code in FALLOFF_SHAPE_CODES.items()
                if any(f.falloff.shape == name for f in forces))
            out.update(kind.defines(forces))
        forces = [system.forces[j] for g in self.point_groups for j in g.forces]
        if any(most(f.noise) > 0 for f in forces):
            out["FORCE_NOISE"] = True
        if any(force_kind(g.kind).needs_velocity for g in self.point_groups):
            out["FORCES_NEED_VELOCITY"] = True
        return out

    def collider_defines(self, system: System) -> dict[str, Define]:
        """Defines of kernels/colliders.h (through the integrators): none without colliders."""
        if not system.colliders:
            return {}

        out = colliders.defines(system.colliders) | {"COLLIDER_PARAMS": self.collider_offset}
        if system.uses_groups:
            # Which particles each collider acts on is structure, fixed for a run.
            for i, collider in enumerate(system.colliders):
                out[f"COLLIDER_GROUP_{i}"] = system.group_mask(collider)
        return out

    def grid_kinds(self, system: System) -> tuple[str, ...]:
        """The macros of the pair kinds whose neighbours come from the grid."""
        return tuple(force_kind(g.kind).macro for g in self.pair_groups
                     if force_kind(g.kind).needs_neighbour_grid(
                         [system.forces[j] for j in g.forces]))

    def pair_defines(self, system: System) -> dict[str, Define]:
        """Defines of kernels/pairwise.cl: ``HAS_<KIND>`` and ``<KIND>_PARAMS``."""

        out: dict[str, Define] = {}
        for group in self.pair_groups:
            kind = force_kind(group.kind)
            out[f"HAS_{kind.macro}"] = True
            out[f"{kind.macro}_PARAMS"] = group.offset
            out.update(kind.defines([system.forces[j] for j in group.forces]))
        return out


def layout(system: System) -> ParamLayout:
    """The buffer layout of ``system``'s forces (see the module docstring)."""

    order: list[str] = []
    members: dict[str, list[int]] = {}
    for i, force in enumerate(system.forces):
        if force.kernel not in members:
            order.append(force.kernel)
            members[force.kernel] = []
        members[force.kernel].append(i)
    offset = 0
    point: list[ForceGroup] = []
    for name in order:
        kind = force_kind(name)
        if kind.is_point:
            stride = header_size(system) + len(kind.param_names)
            point.append(ForceGroup(name, tuple(members[name]), offset, stride))
            offset += stride * len(members[name])
    pair: list[ForceGroup] = []
    for name in order:
        kind = force_kind(name)
        if not kind.is_point:
            pair.append(ForceGroup(name, tuple(members[name]), offset, len(kind.param_names)))
            offset += len(kind.param_names)

    collider_offset = offset
    offset += RECORD * len(system.colliders)
    return ParamLayout(tuple(point), tuple(pair), max(1, offset), collider_offset)


def pack(system: System, time: float = 0.0, param_layout: ParamLayout | None = None
         ) -> np.ndarray:
    """Every number of ``system``'s forces at ``time`` (frames), float64, in buffer order:
    each curve evaluated at ``time`` (the substep s of the frame from f to f + 1 is at
    f + s / substeps). The caller casts to the device's precision."""

    lay = param_layout or layout(system)
    out = np.zeros(lay.size, dtype=np.float64)
    forces = [evaluated(f, time) for f in system.forces]
    for group in lay.point_groups:
        kind = force_kind(group.kind)
        for k, j in enumerate(group.forces):
            force = forces[j]
            at = group.offset + k * group.stride
            values = [*point_header(force), *group_header(system, force), *kind.params(force)]
            if len(values) != group.stride:
                raise ValueError(f"{kind.name}.params gave {len(values) - header_size(system)} "
                                 f"numbers; its param_names name {len(kind.param_names)}")
            out[at:at + group.stride] = values
    for group in lay.pair_groups:
        kind = force_kind(group.kind)
        values = list(kind.params([forces[j] for j in group.forces]))
        if len(values) != group.stride:
            raise ValueError(f"{kind.name}.params gave {len(values)} numbers; its "
                             f"param_names name {group.stride}")
        out[group.offset:group.offset + group.stride] = values
    if system.colliders:
        for i, collider in enumerate(system.colliders):
            at = lay.collider_offset + i * RECORD
            out[at:at + RECORD] = pack_collider(collider)
    return out


def varies_in_time(system: System) -> bool:
    """Whether :func:`pack` can give different numbers at different times (a force holds
    a curve), i.e. whether the buffer is uploaded again every substep."""
    return any(animated(f) for f in system.forces)


def step_dtype(real: type) -> np.dtype:
    """The host form of kernels/common.h's ``step_params`` struct for ``real``."""
    return np.dtype([("dt", real), ("dt_prev", real), ("time", real),
                     ("step_index", np.uint32), ("frame", np.int32),
                     ("seed_lo", np.uint32), ("seed_hi", np.uint32)], align=True)


_STEP_PACKERS = {np.dtype(np.float32): struct.Struct("=fffIiII"),
                 np.dtype(np.float64): struct.Struct("=dddIiII")}


def step_bytes(real: type, *, dt: float, dt_prev: float, time: float, step_index: int,
               frame: int, seed: int) -> bytes:
    """:func:`step_params` as the bytes a kernel gets (the same layout, 25 times cheaper
    to make: the frame loop makes one per step)."""
    return _STEP_PACKERS[np.dtype(real)].pack(
        dt, dt_prev, time, step_index & 0xFFFFFFFF, frame, seed & 0xFFFFFFFF,
        (seed >> 32) & 0xFFFFFFFF)


def step_params(real: type, *, dt: float, dt_prev: float, time: float, step_index: int,
                frame: int, seed: int) -> np.ndarray:
    """One ``step_params`` value (a 0-d structured array, passed to kernels by value)."""
    out = np.zeros((), step_dtype(real))
    out["dt"] = dt
    out["dt_prev"] = dt_prev
    out["time"] = time
    out["step_index"] = step_index & 0xFFFFFFFF
    out["frame"] = frame
    out["seed_lo"] = seed & 0xFFFFFFFF
    out["seed_hi"] = (seed >> 32) & 0xFFFFFFFF
    return out
