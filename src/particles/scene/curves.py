"""Curves: any animatable number of a scene as a function of the frame (the paper's
Interpolator, as Blender's F-curves and Houdini's channels do it).

In a file, a number may be written as a curve::

    {"keys": [[0, 1.0], [24, 5.0], [48, 1.0]], "interpolation": "smooth"}
    {"keys": [{"frame": 0, "value": 1, "right": [8, 3]},
              {"frame": 24, "value": 5, "left": [16, 5], "right": [32, 5]}],
     "interpolation": "bezier"}
    {"curve": "curves/rate.json"}          (a file holding one such object)

Frames are counted from 0 (the initial state). Before the first key and after the last
the value is held. Interpolations:

- ``step``: the value of the last key at or before the frame;
- ``linear``: straight lines between keys;
- ``smooth``: the cubic Hermite curve through the keys whose slope at each inner key is
  the three-point estimate ``((v1 - v0)/(f1 - f0) * (f2 - f1) + (v2 - v1)/(f2 - f1) *
  (f1 - f0)) / (f2 - f0)`` (exact for a parabola; Catmull-Rom for even spacing) and at
  the first and last key the slope of its one segment: C1, passing through every key;
- ``bezier``: the segment from key i to key i + 1 is the cubic Bezier with control
  points (f_i, v_i), right_i, left_{i+1}, (f_{i+1}, v_{i+1}), handles being absolute
  (frame, value) points; it is evaluated at a frame by solving its frame coordinate for
  the curve parameter. As Blender's F-curves, handles are kept inside their segment: a
  handle's frame is clamped into [f_i, f_{i+1}], and where the two handles of a segment
  together reach further than the segment is long, both are shortened in proportion,
  so that the frame coordinate never turns back and the curve stays a function. A
  missing handle lies a third of its segment away along the ``smooth`` slope, so a
  Bezier curve with no handles is the ``smooth`` one.

A curve standing for a number with bounds (``birthRate`` >= 0) has every key within
them (checked where it is loaded); where ``smooth`` or ``bezier`` would overshoot past a
bound between keys, the value is held at the bound (at the nearest key value for a
bound that excludes its end, such as ``size`` > 0).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from particles.errors import SceneError

#: How a curve goes from key to key.
INTERPOLATIONS = ("step", "linear", "smooth", "bezier")
#: Bisection steps solving a Bezier segment's frame coordinate (2^-60 of the segment).
_BISECTIONS = 60


def _problem(path: tuple[str | int, ...], problem: str, value: Any, expected: str):
    from particles.scene.validation import scene_error

    return scene_error(None, path, problem, value=value, expected=expected)


def _real(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class CurveKey:
    """One key: its frame and value, and for ``bezier`` curves its handles (absolute
    (frame, value) points; None: the smooth default)."""

    frame: float
    value: float
    left: tuple[float, float] | None = None
    right: tuple[float, float] | None = None

    def to_json(self, bezier: bool) -> Any:
        if not bezier or (self.left is None and self.right is None):
            return [self.frame, self.value]
        out: dict[str, Any] = {"frame": self.frame, "value": self.value}
        if self.left is not None:
            out["left"] = list(self.left)
        if self.right is not None:
            out["right"] = list(self.right)
        return out


@dataclass(frozen=True, init=False)
class Curve:
    """A number as a function of the frame (see the module docstring).

    ``Curve([(0, 1.0), (24, 5.0)], "smooth")``; keys are (frame, value) pairs or
    :class:`CurveKey` (with handles, for ``bezier``). ``bounds`` (low, high, low
    exclusive, high exclusive) are the limits of the number it stands for, set where the
    curve is attached to a scene value; ``source`` the file it came from, if any.
    Calling it evaluates it: ``curve(12.5)``, or ``curve(array_of_frames)``.
    """

    keys: tuple[CurveKey, ...]
    interpolation: str = "linear"
    bounds: tuple[float | None, float | None, bool, bool] = (None, None, False, False)
    source: str | None = field(default=None, compare=False)

    def __init__(self, keys: Sequence[Any], interpolation: str = "linear",
                 bounds: tuple[float | None, float | None, bool, bool] = (None, None, False,
                                                                            False),
                 source: str | None = None) -> None:
        set_ = object.__setattr__
        set_(self, "interpolation", interpolation)
        set_(self, "bounds", tuple(bounds))
        set_(self, "source", source)
        set_(self, "keys", tuple(_as_key(k, i) for i, k in enumerate(keys)))
        self._check()
        set_(self, "_table", _Table(self))

    def __repr__(self) -> str:
        bezier = self.interpolation == "bezier"
        keys = ", ".join(repr(tuple(k.to_json(bezier))) if isinstance(k.to_json(bezier), list)
                         else repr(k) for k in self.keys)
        return f"Curve([{keys}], {self.interpolation!r})"

    # -- checks ------------------------------------------------------------------------

    def _check(self) -> None:
        if self.interpolation not in INTERPOLATIONS:
            raise _problem(("interpolation",), "unknown interpolation", self.interpolation,
                           "one of " + ", ".join(INTERPOLATIONS))
        if not self.keys:
            raise _problem(("keys",), "a curve without keys", [],
                           "at least one key [frame, value]")
        for i in range(1, len(self.keys)):
            if not self.keys[i].frame > self.keys[i - 1].frame:
                where = ("keys", i, "frame") if self._object_key(i) else ("keys", i, 0)
                raise _problem(where, "keys not in increasing frame order", self.keys[i].frame,
                               f"a frame > {_num(self.keys[i - 1].frame)} (the previous "
                               f"key's)")
        if self.interpolation != "bezier":
            for i, k in enumerate(self.keys):
                if k.left is not None or k.right is not None:
                    side = "left" if k.left is not None else "right"
                    raise _problem(("keys", i, side), "handles only shape a bezier curve",
                                   list(k.left or k.right),
                                   'no handles, or "interpolation": "bezier"')
        lo, hi, lo_open, hi_open = self.bounds
        for i, k in enumerate(self.keys):
            where = ("keys", i, "value") if self._object_key(i) else ("keys", i, 1)
            if lo is not None and (k.value < lo or (lo_open and k.value == lo)):
                raise _problem(where, "too small", k.value,
                               f"a number {'>' if lo_open else '>='} {_num(lo)}")
            if hi is not None and (k.value > hi or (hi_open and k.value == hi)):
                raise _problem(where, "too large", k.value,
                               f"a number {'<' if hi_open else '<='} {_num(hi)}")

    def _object_key(self, i: int) -> bool:
        k = self.keys[i]
        return self.interpolation == "bezier" and (k.left is not None or k.right is not None)

    def within(self, low: float | None, high: float | None, low_open: bool = False,
               high_open: bool = False) -> Curve:
        """This curve standing for a number with these bounds (its keys checked)."""
        return Curve(self.keys, self.interpolation, (low, high, low_open, high_open),
                     self.source)

    # -- values ------------------------------------------------------------------------

    def __call__(self, frame: Any) -> Any:
        t = np.asarray(frame, dtype=np.float64)
        out = self._table.evaluate(np.atleast_1d(t))
        out = self._clamp(out)
        return float(out[0]) if t.ndim == 0 else out.reshape(t.shape)

    def _clamp(self, values: np.ndarray) -> np.ndarray:
        if self.interpolation in ("step", "linear"):
            return values  # never leaves the keys' range
        lo, hi, lo_open, hi_open = self.bounds
        key_values = [k.value for k in self.keys]
        if lo is not None:
            values = np.maximum(values, min(key_values) if lo_open else lo)
        if hi is not None:
            values = np.minimum(values, max(key_values) if hi_open else hi)
        return values

    def slope(self, frame: Any) -> Any:
        """d value / d frame (a central difference of a thousandth of a frame; 0 for a
        ``step`` curve, whose jumps are not motion)."""
        if self.interpolation == "step":
            zero = np.zeros_like(np.asarray(frame, dtype=np.float64))
            return float(zero) if zero.ndim == 0 else zero
        h = 1e-3
        t = np.asarray(frame, dtype=np.float64)
        return (self(t + h) - self(t - h)) / (2 * h)

    @property
    def value_range(self) -> tuple[float, float]:
        """The lowest and highest key values (framing and plots use them)."""
        values = [k.value for k in self.keys]
        return min(values), max(values)

    @property
    def frames(self) -> tuple[float, float]:
        return self.keys[0].frame, self.keys[-1].frame

    # -- file form ---------------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        bezier = self.interpolation == "bezier"
        return {"keys": [k.to_json(bezier) for k in self.keys],
                "interpolation": self.interpolation}

    @classmethod
    def from_json(cls, block: Mapping[str, Any], source: str | None = None) -> Curve:
        """A curve from its (schema-checked) file form."""
        keys = []
        for item in block["keys"]:
            if isinstance(item, Mapping):
                keys.append(CurveKey(float(item["frame"]), float(item["value"]),
                                     _pair(item.get("left")), _pair(item.get("right"))))
            else:
                keys.append(CurveKey(float(item[0]), float(item[1])))
        return cls(keys, block.get("interpolation", "linear"), source=source)


def _num(x: float) -> str:
    from particles.scene.validation import bound

    return bound(x)


def _pair(value: Any) -> tuple[float, float] | None:
    return None if value is None else (float(value[0]), float(value[1]))


def _as_key(item: Any, i: int) -> CurveKey:
    if isinstance(item, CurveKey):
        key = item
    elif isinstance(item, (tuple, list)) and len(item) == 2 and all(_real(x) for x in item):
        key = CurveKey(float(item[0]), float(item[1]))
    else:
        raise _problem(("keys", i), "not a key", item if isinstance(item, (list, tuple, float,
                                                                           int, str)) else
                       repr(item), "a [frame, value] pair or a CurveKey")
    for side in ("left", "right"):
        handle = getattr(key, side)
        if handle is not None and not (len(handle) == 2 and all(_real(x) for x in handle)):
            raise _problem(("keys", i, side), "a handle is two numbers", list(handle),
                           "[frame, value]")
    if not (_real(key.frame) and _real(key.value)):
        raise _problem(("keys", i), "not a key", [key.frame, key.value],
                       "a [frame, value] pair of finite numbers")
    return key


# --------------------------------------------------------------------------- evaluation


def smooth_slopes(frames: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The ``smooth`` interpolation's slope at every key (see the module docstring)."""
    n = len(frames)
    if n < 2:
        return np.zeros(n)
    secant = np.diff(values) / np.diff(frames)
    slopes = np.empty(n)
    slopes[0], slopes[-1] = secant[0], secant[-1]
    if n > 2:
        h0, h1 = np.diff(frames)[:-1], np.diff(frames)[1:]
        slopes[1:-1] = (secant[:-1] * h1 + secant[1:] * h0) / (h0 + h1)
    return slopes


class _Table:
    """A curve's keys as arrays, and its segments' Bezier control points (made once)."""

    def __init__(self, curve: Curve) -> None:
        self.kind = curve.interpolation
        self.f = np.array([k.frame for k in curve.keys])
        self.v = np.array([k.value for k in curve.keys])
        if self.kind in ("smooth", "bezier"):
            self.m = smooth_slopes(self.f, self.v)
        if self.kind == "bezier" and len(self.f) > 1:
            self.controls = bezier_controls(curve.keys, self.m)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        f, v = self.f, self.v
        if len(f) == 1:
            return np.full(t.shape, v[0])
        if self.kind == "step":
            i = np.searchsorted(f, t, side="right") - 1
            return v[np.clip(i, 0, len(f) - 1)]
        if self.kind == "linear":
            return np.interp(t, f, v)
        tc = np.clip(t, f[0], f[-1])
        i = np.clip(np.searchsorted(f, tc, side="right") - 1, 0, len(f) - 2)
        if self.kind == "smooth":
            h = f[i + 1] - f[i]
            s = (tc - f[i]) / h
            h00 = (1 + 2 * s) * (1 - s) ** 2
            h10 = s * (1 - s) ** 2
            h01 = s * s * (3 - 2 * s)
            h11 = s * s * (s - 1)
            return h00 * v[i] + h10 * h * self.m[i] + h01 * v[i + 1] + h11 * h * self.m[i + 1]
        # Held beyond the ends exactly (a flat handle makes the last key ill-conditioned
        # for the parameter solve).
        inner = bezier_value(self.controls[i], tc)
        return np.where(t >= f[-1], v[-1], np.where(t <= f[0], v[0], inner))


def bezier_controls(keys: Sequence[CurveKey], slopes: np.ndarray) -> np.ndarray:
    """Per segment, the four control points (frame, value) after the handles are kept
    inside the segment: (segments, 4, 2)."""
    out = np.empty((len(keys) - 1, 4, 2))
    for i in range(len(keys) - 1):
        a, b = keys[i], keys[i + 1]
        span = b.frame - a.frame
        right = np.array(a.right if a.right is not None
                         else (a.frame + span / 3, a.value + slopes[i] * span / 3))
        left = np.array(b.left if b.left is not None
                        else (b.frame - span / 3, b.value - slopes[i + 1] * span / 3))
        p0, p3 = np.array([a.frame, a.value]), np.array([b.frame, b.value])
        d1, d2 = right - p0, left - p3
        # A handle pointing out of its segment lies flat on its key in frame.
        d1[0] = min(max(d1[0], 0.0), span)
        d2[0] = max(min(d2[0], 0.0), -span)
        reach = d1[0] - d2[0]
        if reach > span:  # together longer than the segment: both shortened alike
            d1, d2 = d1 * (span / reach), d2 * (span / reach)
        out[i] = (p0, p0 + d1, p3 + d2, p3)
    return out


def _bezier(c: np.ndarray, s: np.ndarray, axis: int) -> np.ndarray:
    u = 1 - s
    return (u**3 * c[:, 0, axis] + 3 * u * u * s * c[:, 1, axis] + 3 * u * s * s * c[:, 2, axis]
            + s**3 * c[:, 3, axis])


def bezier_value(controls: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Values of the Bezier segments ``controls`` (n, 4, 2) at frames ``t`` (n,): the
    frame coordinate, monotone in the parameter, is solved by bisection."""
    # Frames relative to each segment's start, so that near a key (where a flat handle
    # makes the frame coordinate flat in the parameter) nothing cancels.
    start = controls[:, 0, 0].copy()
    relative = controls.copy()
    relative[:, :, 0] -= start[:, None]
    target = t - start
    lo = np.zeros_like(t)
    hi = np.ones_like(t)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        below = _bezier(relative, mid, 0) < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return _bezier(controls, 0.5 * (lo + hi), 1)


# --------------------------------------------------------------------------- scene values


def is_curve(value: Any) -> bool:
    return isinstance(value, Curve)


def value_at(value: Any, frame: float) -> Any:
    """A scene value at ``frame``: a curve evaluated, a vector per component, anything
    else as it is."""
    if isinstance(value, Curve):
        return value(frame)
    if isinstance(value, tuple) and any(isinstance(x, Curve) for x in value):
        return tuple(x(frame) if isinstance(x, Curve) else x for x in value)
    return value


def animated(value: Any) -> bool:
    """Whether a scene value (a number, a vector, a nested scene object) holds a curve of
    frames (an :class:`OverLife` curve follows each particle's life, not the frames)."""
    if isinstance(value, Curve):
        return True
    if isinstance(value, OverLife):
        return False
    if isinstance(value, (tuple, list)):
        return any(animated(x) for x in value)
    fields_ = getattr(value, "__dataclass_fields__", None)
    if fields_ is not None:
        return any(animated(getattr(value, name)) for name in fields_)
    return False


def evaluated(obj: Any, frame: float) -> Any:
    """A frozen scene object with every curve in it replaced by its value at ``frame``
    (nested objects too). Built without the objects' checks (a curve's values were
    checked when it was attached), so this is cheap enough for every substep; an object
    holding no curve is returned as it is."""
    if isinstance(obj, Curve):
        return obj(frame)
    if isinstance(obj, OverLife):
        return obj
    if isinstance(obj, tuple):
        return tuple(evaluated(x, frame) for x in obj) if animated(obj) else obj
    fields_ = getattr(obj, "__dataclass_fields__", None)
    if fields_ is None or not animated(obj):
        return obj
    out = object.__new__(type(obj))
    for name in fields_:
        object.__setattr__(out, name, evaluated(getattr(obj, name), frame))
    return out


def curves_in(obj: Any, path: tuple[str | int, ...] = ()) -> list[tuple[tuple, Curve]]:
    """Every curve in a scene value, with the attribute path that leads to it."""
    if isinstance(obj, Curve):
        return [(path, obj)]
    if isinstance(obj, tuple):
        return [found for i, x in enumerate(obj) for found in curves_in(x, (*path, i))]
    fields_ = getattr(obj, "__dataclass_fields__", None)
    if fields_ is None:
        return []
    return [found for name in fields_ for found in curves_in(getattr(obj, name), (*path, name))]


__all__ = ["INTERPOLATIONS", "Curve", "CurveKey", "OverLife", "animated", "curves_in", "evaluated",
           "is_curve", "smooth_slopes", "value_at"]


# --------------------------------------------------------------------------- file form


class CurveJson(dict):
    """A curve's file form that remembers its curve (so that a check of a scene object's
    JSON form can tell the object which bounds each of its curves has)."""

    curve: Curve


@dataclass(frozen=True)
class OverLife:
    """A number over each particle's life (a look's ``{"overLife": curve}``): ``curve``
    maps the particle's normalised age, 0 at its birth and 1 at its last drawn frame,
    to the number. Not an animation over frames (:func:`animated` is False for it): the
    renderer evaluates it per particle (:mod:`particles.look` tabulates it)."""

    curve: Curve

    def __call__(self, age: Any) -> Any:
        return self.curve(age)

    @property
    def value_range(self) -> tuple[float, float]:
        return self.curve.value_range

    def to_json(self) -> dict[str, Any]:
        return {"overLife": self.curve.to_json()}


def number_from_json(value: Any, at: tuple[str | int, ...] = ()) -> Any:
    """A number's file form as a scene value: a float, a :class:`Curve` for an object
    (whose own errors are placed at ``at``, the value's path in its object), or an
    :class:`OverLife` for ``{"overLife": curve}`` (a look's numbers)."""
    if isinstance(value, Mapping) and "overLife" in value:
        return OverLife(number_from_json(value["overLife"], (*at, "overLife")))
    if isinstance(value, Mapping):
        try:
            return Curve.from_json(value, source=getattr(value, "source", None))
        except SceneError as exc:
            from particles.scene.validation import relocate  # a cycle within the scene
            raise relocate(exc, None, at) from None
    return float(value)


def number_to_json(value: Any) -> Any:
    """A scene value's file form: a curve's object, a vector's list, a number as it is."""
    if isinstance(value, Curve):
        out = CurveJson(value.to_json())
        out.curve = value
        return out
    if isinstance(value, OverLife):
        return value.to_json()
    if isinstance(value, (tuple, list)):
        return [number_to_json(x) for x in value]
    return value


def bounds_of(number_schema: Mapping[str, Any]) -> tuple[float | None, float | None, bool,
                                                         bool]:
    """The (low, high, low exclusive, high exclusive) limits a number's schema sets."""
    lo, lo_open = number_schema.get("minimum"), False
    if "exclusiveMinimum" in number_schema:
        lo, lo_open = number_schema["exclusiveMinimum"], True
    hi, hi_open = number_schema.get("maximum"), False
    if "exclusiveMaximum" in number_schema:
        hi, hi_open = number_schema["exclusiveMaximum"], True
    return (lo, hi, lo_open, hi_open)


def with_bounds(obj: Any, bounds: Mapping[int, tuple]) -> Any:
    """``obj`` (a scene value) with each of its curves carrying the bounds found for it
    (by ``id``); objects are rebuilt only where a curve changed."""
    if isinstance(obj, Curve):
        found = bounds.get(id(obj))
        return obj.within(*found) if found is not None and found != obj.bounds else obj
    if isinstance(obj, tuple):
        return tuple(with_bounds(x, bounds) for x in obj) if animated(obj) else obj
    fields_ = getattr(obj, "__dataclass_fields__", None)
    if fields_ is None or not animated(obj):
        return obj
    changed = {name: with_bounds(getattr(obj, name), bounds) for name in fields_}
    if all(changed[name] is getattr(obj, name) for name in fields_):
        return obj
    out = object.__new__(type(obj))
    for name, value in changed.items():
        object.__setattr__(out, name, value)
    return out
