"""Colliders: surfaces particles bounce on, stick to or die at (kernels/colliders.h).

One table of shapes (:data:`SHAPES`), from which the schema's ``collider`` part, the
packing into the parameter buffer and the defines come: each shape declares its keys
and how its numbers are packed; its contact test is ``collide_<shape>`` in
``kernels/colliders.h`` and :func:`contact` here (the NumPy reference).

Every collider is tested against the segment each particle moves along in a step (from
its position before the step to the one after), so no particle ends a step on the wrong
side, whatever its speed. The response (:func:`respond`): ``bounce`` reflects the normal
component of the velocity scaled by ``bounce`` and keeps ``1 - friction`` of the
tangential one, and moves the rest of the step's path the same way from the contact;
``stick`` stops the particle at the contact; ``kill`` frees its slot (the host learns
of the deaths through a compact readback, ``plan`` shows its bytes). For position
Verlet the previous position is set so that the velocity is the one after the bounce.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Reals per collider record in the parameter buffer (see kernels/colliders.h).
RECORD = 12
#: Colliders a scene may have (kernels/colliders.h unrolls them).
MAX_COLLIDERS = 8
#: The record's last two numbers, shared by every shape.
BOUNCE, FRICTION = 8, 9
ACTIONS = ("bounce", "stick", "kill")


@dataclass(frozen=True)
class ColliderShape:
    """One shape: its keys (with their JSON Schema), its default ``inside``, how its
    numbers are packed (the first 8 reals of the record) and its kernel code."""

    name: str
    code: int
    keys: Mapping[str, Mapping[str, Any]]
    default_inside: bool | None  # None: the shape has no inside (a plane has sides)
    pack: Callable[[Any], list[float]]
    summary: str


def _unit(v) -> np.ndarray:
    from particles.scene.limits import direction

    return direction(v)


def _vec3_schema(default, expected: str = "a list of 3 numbers [x, y, z]") -> dict:
    return {"$ref": "#/$defs/vec3", "default": list(default), "x-expected": expected}


SHAPES: dict[str, ColliderShape] = {
    "plane": ColliderShape(
        "plane", 0,
        {"point": _vec3_schema((0, 0, 0)),
         "normal": _vec3_schema((0, 1, 0), "a list of 3 numbers [x, y, z], not all 0 (the "
                                            "side particles stay on)")},
        None, lambda c: [*c.point, *_unit(c.normal), 0.0, 0.0],
        "an infinite plane through point; particles stay on the side its normal points to"),
    "sphere": ColliderShape(
        "sphere", 1,
        {"center": _vec3_schema((0, 0, 0)),
         "radius": {"type": "number", "exclusiveMinimum": 0, "default": 1}},
        False, lambda c: [*c.center, c.radius, 0.0, 0.0, 0.0, 0.0],
        "a ball: particles stay outside it, or inside with inside: true"),
    "box": ColliderShape(
        "box", 2,
        {"min": _vec3_schema((-1, -1, -1)), "max": _vec3_schema((1, 1, 1))},
        True, lambda c: [*c.min, *c.max, 0.0, 0.0],
        "an axis-aligned box: particles stay inside it, or outside with inside: false"),
}


def shape(name: str) -> ColliderShape:
    return SHAPES[name]


#: The ``emitters`` key every force and collider may have (particles.scene.model
#: GROUP_DOC): which emitters' particles it acts on, and "initial" for the initial ones.
GROUP_SCHEMA: Mapping[str, Any] = {
    "description": "NEW. Acts only on the particles of these emitters (each a name, or an "
                   "index in emitters counting from 0) and, with \"initial\", on the "
                   "initial particles; without the key, on every particle.",
    "type": "array",
    "minItems": 1,
    "items": {"anyOf": [{"type": "string", "minLength": 1},
                        {"type": "integer", "minimum": 0}],
              "x-expected": 'an emitter\'s name, its index, or "initial"'},
    "x-expected": 'a non-empty list of emitter names, emitter indices or "initial"',
}


def schema_definitions() -> dict[str, Any]:
    """The ``collider`` definition (one ``collider-<shape>`` per shape, chosen by ``shape``)."""
    common = {
        "bounce": {"type": "number", "minimum": 0, "maximum": 1, "default": 0.5},
        "friction": {"type": "number", "minimum": 0, "maximum": 1, "default": 0},
        "action": {"type": "string", "enum": list(ACTIONS), "default": "bounce"},
        "emitters": dict(GROUP_SCHEMA),
    }
    defs: dict[str, Any] = {
        "collider": {
            "type": "object",
            "x-expected": "a collider object",
            "required": ["shape"],
            "properties": {"shape": {"type": "string", "enum": list(SHAPES)}},
            "allOf": [
                {"if": {"required": ["shape"], "properties": {"shape": {"const": name}}},
                 "then": {"$ref": f"#/$defs/collider-{name}"}}
                for name in SHAPES
            ],
        }
    }
    for name, s in SHAPES.items():
        properties: dict[str, Any] = {"shape": {"type": "string", "const": name}, **s.keys}
        if s.default_inside is not None:
            properties["inside"] = {"type": "boolean", "default": s.default_inside}
        properties.update(common)
        defs[f"collider-{name}"] = {"type": "object", "description": s.summary,
                                    "additionalProperties": False, "required": ["shape"],
                                    "properties": properties, "x-collider-shape": name}
    return defs


def pack(collider) -> list[float]:
    """A collider's record: its shape's 8 numbers, bounce, friction, two unused."""
    out = SHAPES[collider.shape].pack(collider)
    return [*out, collider.bounce, collider.friction, 0.0, 0.0]


def defines(colliders) -> dict[str, Any]:
    """Structure: how many colliders, and per collider its shape, side and action."""
    out: dict[str, Any] = {"COLLIDERS": len(colliders)}
    for i, c in enumerate(colliders):
        out[f"COLLIDER_SHAPE_{i}"] = SHAPES[c.shape].code
        out[f"COLLIDER_INSIDE_{i}"] = int(bool(c.inside))
        out[f"COLLIDER_ACTION_{i}"] = ACTIONS.index(c.action)
    if any(c.action == "kill" for c in colliders):
        out["COLLIDER_KILLS"] = True
    return out


# --------------------------------------------------------------------------- NumPy reference
#
# The same contacts and responses as kernels/colliders.h, step by step, in float64.

#: How far past a surface a point is put, in epsilons of its coordinates' size.
MARGIN = 16
_EPS = float(np.finfo(np.float64).eps)


def _margin(points: np.ndarray, eps: float) -> np.ndarray:
    return MARGIN * eps * (np.abs(points).max(axis=1) + 1.0)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=1)


def signed_distance(points: np.ndarray, collider) -> np.ndarray:
    """How far each point is on the allowed side (< 0: the wrong side)."""
    p = np.asarray(points, dtype=np.float64)
    if collider.shape == "plane":
        return (p - np.asarray(collider.point)) @ _unit(collider.normal)
    if collider.shape == "sphere":
        d = np.linalg.norm(p - np.asarray(collider.center), axis=1) - collider.radius
        return -d if collider.inside else d
    lo, hi = np.asarray(collider.min), np.asarray(collider.max)
    inner = np.minimum(p - lo, hi - p).min(axis=1)  # > 0 inside the box
    if collider.inside:
        return inner
    outside = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)
    return np.where(inner > 0, -inner, outside)


def _respond(hit, c, n, p1, v, bounce, friction, action, killed, eps):
    c = c + n * _margin(c, eps)[:, None]
    h = hit[:, None]
    if action == "kill":
        return np.where(h, c, p1), v, killed | hit
    if action == "stick":
        return np.where(h, c, p1), np.where(h, 0.0, v), killed
    rest = p1 - c
    rn = _dot(rest, n)
    tangent = rest - n * rn[:, None]
    end = c + tangent * (1 - friction) - n * (rn * bounce)[:, None]
    vn = _dot(v, n)
    vt = v - n * vn[:, None]
    bounced = vt * (1 - friction) - n * (vn * bounce)[:, None]
    return (np.where(h, end, p1), np.where((hit & (vn < 0))[:, None], bounced, v), killed)


def _plane(p0, p1, v, point, normal, bounce, friction, action, killed, eps):
    n = np.broadcast_to(np.asarray(normal, dtype=np.float64), p1.shape)
    point = np.asarray(point, dtype=np.float64)
    s0 = _dot(p0 - point, n)
    s1 = _dot(p1 - point, n)
    hit = s1 < 0
    crossing = s0 > 0
    t = s0 / np.where(crossing & hit, s0 - s1, 1.0)
    crossed = p0 + (p1 - p0) * np.where(crossing, t, 0.0)[:, None]
    pushed = p1 - n * s1[:, None]
    c = np.where(crossing[:, None], crossed, pushed)
    p1, v, killed = _respond(hit, c, n, p1, v, bounce, friction, action, killed, eps)
    s2 = _dot(p1 - point, n)
    again = s2 < 0
    p1 = np.where(again[:, None], p1 + n * (_margin(p1, eps) - s2)[:, None], p1)
    return p1, v, killed


def _sphere(p0, p1, v, collider, killed, eps):
    centre = np.asarray(collider.center, dtype=np.float64)
    r = collider.radius
    d = p1 - p0
    m = p0 - centre
    a = _dot(d, d)
    b = _dot(m, d)
    cc = _dot(m, m) - r * r
    disc = np.maximum(b * b - a * cc, 0.0)
    away = p1 - centre
    dist2 = _dot(away, away)
    if collider.inside:
        hit, started_right, root = dist2 > r * r, cc < 0, -b + np.sqrt(disc)
    else:
        # An end inside, or a path through the ball with both ends outside.
        through = (cc > 0) & (b < 0) & (b > -a) & (a * cc < b * b)
        hit, started_right, root = (dist2 < r * r) | through, cc > 0, -b - np.sqrt(disc)
    moving = a > 0
    t = np.clip(np.where(moving, root / np.where(moving, a, 1.0), 0.0), 0.0, 1.0)
    crossed = p0 + d * t[:, None]
    up = np.array([0.0, 1.0, 0.0])

    def unit(x):
        length = np.sqrt(_dot(x, x))
        return np.where((length > 0)[:, None], x / np.where(length > 0, length, 1.0)[:, None], up)

    projected = centre + unit(away) * r
    c = np.where(started_right[:, None], crossed, projected)
    n = unit(c - centre)
    if collider.inside:
        n = -n
    p1, v, killed = _respond(hit, c, n, p1, v, collider.bounce, collider.friction,
                             collider.action, killed, eps)
    away2 = p1 - centre
    dist2b = _dot(away2, away2)
    again = dist2b > r * r if collider.inside else dist2b < r * r
    unit2 = unit(away2)
    surface = centre + unit2 * r
    push = -_margin(surface, eps) if collider.inside else _margin(surface, eps)
    p1 = np.where(again[:, None], surface + unit2 * push[:, None], p1)
    return p1, v, killed


def _box_outside(p0, p1, v, collider, killed, eps):
    lo, hi = np.asarray(collider.min, dtype=np.float64), np.asarray(collider.max)
    e = p1
    d = e - p0
    nonzero = d != 0
    safe = np.where(nonzero, d, 1.0)
    within = (p0 > lo) & (p0 < hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        slab = np.where(nonzero, np.where(d > 0, (lo - p0) / safe, (hi - p0) / safe),
                        np.where(within, -np.inf, np.inf))
        leave = np.where(nonzero, np.where(d > 0, (hi - p0) / safe, (lo - p0) / safe),
                         np.where(within, np.inf, -np.inf))
    t_in, t_out = slab.max(axis=1), leave.min(axis=1)
    through = (t_in >= 0) & (t_in < 1) & (t_in < t_out)  # both ends outside, path inside
    hit = ((e > lo) & (e < hi)).all(axis=1) | through
    if not hit.any():
        return p1, v, killed
    tx, ty, tz = slab.T
    use_x = (tx >= ty) & (tx >= tz)
    use_y = (ty > tx) & (ty >= tz)
    t = np.clip(np.where(use_x, tx, np.where(use_y, ty, tz)), 0.0, 1.0)
    entry = p0 + d * t[:, None]
    sign = np.where(d > 0, -1.0, 1.0)
    n_entry = np.stack([np.where(use_x, sign[:, 0], 0.0),
                        np.where(use_y & ~use_x, sign[:, 1], 0.0),
                        np.where(use_x | use_y, 0.0, sign[:, 2])], axis=1)
    started_in = ((p0 > lo) & (p0 < hi)).all(axis=1)
    low, high = e - lo, hi - e
    best = np.where(low < high, low, high)
    out_x = (best[:, 0] <= best[:, 1]) & (best[:, 0] <= best[:, 2])
    out_y = (best[:, 1] < best[:, 0]) & (best[:, 1] <= best[:, 2])
    out = np.stack([out_x, out_y, ~(out_x | out_y)], axis=1)
    face = np.where(low < high, lo, hi)
    exit_point = np.where(out, face, e)
    n_exit = np.where(out, np.where(low < high, -1.0, 1.0), 0.0)
    c = np.where(started_in[:, None], exit_point, entry)
    n = np.where(started_in[:, None], n_exit, n_entry)
    return _respond(hit, c, n, p1, v, collider.bounce, collider.friction, collider.action,
                    killed, eps)


def collide(p0: np.ndarray, p1: np.ndarray, v: np.ndarray, colliders, eps: float = _EPS
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step's paths p0 -> p1 (velocity v after the step) through ``colliders``, in
    turn, as kernels/colliders.h does: the new ends, velocities and who was killed.
    ``eps`` is the device's epsilon (its margins)."""
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.array(p1, dtype=np.float64)
    v = np.array(v, dtype=np.float64)
    killed = np.zeros(len(p0), dtype=bool)
    for c in colliders:
        if c.shape == "plane":
            p1, v, killed = _plane(p0, p1, v, c.point, _unit(c.normal), c.bounce, c.friction,
                                   c.action, killed, eps)
        elif c.shape == "sphere":
            p1, v, killed = _sphere(p0, p1, v, c, killed, eps)
        elif c.inside:
            for axis in range(3):
                n = np.eye(3)[axis]
                p1, v, killed = _plane(p0, p1, v, c.min, n, c.bounce, c.friction, c.action,
                                       killed, eps)
                p1, v, killed = _plane(p0, p1, v, c.max, -n, c.bounce, c.friction, c.action,
                                       killed, eps)
            # A path bounced off one face can overshoot the opposite one: it stays there.
            lo, hi = np.asarray(c.min), np.asarray(c.max)
            m = _margin(p1, eps)[:, None]
            out = ((p1 < lo) | (p1 > hi)).any(axis=1)
            clamped = np.where(p1 < lo, lo + m, np.where(p1 > hi, hi - m, p1))
            p1 = np.where(out[:, None], clamped, p1)
        else:
            p1, v, killed = _box_outside(p0, p1, v, c, killed, eps)
    return p1, v, killed
