"""The scene description layer: frozen, typed objects built from a ``.psys`` file.

Nothing here touches OpenCL. ``particles.scene.loader`` parses and validates a file and
builds these objects; the runtime (``particles.simulation``) turns them into device
buffers and kernels.

Every object checks itself when it is made, against the same JSON Schema a file is
checked against (each has a ``to_json()``, its form in a file), so a scene built or
changed from Python (``dataclasses.replace``) gets the same checks and the same
one-paragraph :class:`~particles.errors.SceneError` as a loaded file; the loader re-issues
an object's error at the object's place in the file.

Units follow the paper: positions in scene units, time in the integrator's ``timestep``
units, emitter rates and lifetimes in *frames*.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from particles.errors import SceneError
from particles.scene.curves import (
    Curve,
    OverLife,
    animated,
    number_from_json,
    number_to_json,
    with_bounds,
)
from particles.scene.emitter_shapes import SHAPES as EMITTER_SHAPE_TABLE
from particles.scene.emitter_shapes import shape_defaults, shape_keys

#: Newton's constant as the original program used it.
GRAVITATIONAL_CONSTANT = 6.673e-11

#: Precisions of the device state and force arithmetic.
PRECISIONS = ("float32", "float64")
#: Softening laws of gravity and n-body forces.
SOFTENING_LAWS = ("paper", "plummer")
#: What a point force's falloff measures: the distance to its point, to its axis, or to
#: the plane through its point normal to its axis.
FALLOFF_SHAPES = ("sphere", "tube", "plane")
#: Render methods: ``exact`` (tile-binned, every pixel-particle pair), ``splat`` (grid
#: deposit and FFT convolution, approximate), ``auto`` (splat where its error is
#: negligible for 8-bit output, else exact; see :mod:`particles.render.splat`).
RENDER_METHODS = ("auto", "exact", "splat")
#: Where on an emitter particles are born (particles.emitters samples each).
EMITTER_SHAPES = tuple(EMITTER_SHAPE_TABLE)
#: What render.color can map through its ramp (computed per particle on the device).
COLOR_ATTRIBUTES = ("age", "speed", "depth", "emitter")
#: The 3-D cameras of render.camera (particles.scene.camera).
CAMERA_PROJECTIONS = ("perspective", "orthographic")

Color = tuple[float, float, float]


def parse_color(value: Any) -> Color:
    """A colour's file form as (r, g, b): ``"#rrggbb"`` is (rr, gg, bb) / 255, values as
    they are written to 8-bit files (no transfer curve), or a list of three numbers."""
    if isinstance(value, str):
        return tuple(int(value[i:i + 2], 16) / 255.0 for i in (1, 3, 5))  # type: ignore
    return (float(value[0]), float(value[1]), float(value[2]))


def color_to_json(color: Color) -> list[float]:
    return [float(c) for c in color]

Vec3 = tuple[float, float, float]
#: A number of a scene that may be animated: a float, or a :class:`Curve` of frames.
Number = float | Curve


def _check(obj: Any, definition: str) -> None:
    """Check ``obj.to_json()`` against the schema's ``$defs/<definition>``; then each of
    its curves learns the bounds of the number it stands for (clamping overshoot)."""
    from particles.scene.validation import check_object, curve_bounds

    form = obj.to_json()
    check_object(form, definition)
    if animated(obj):
        bounds = curve_bounds(form, definition)
        for name in obj.__dataclass_fields__:
            object.__setattr__(obj, name, with_bounds(getattr(obj, name), bounds))


def _static(value: Any) -> bool:
    """Whether a scene value is a plain number (not a curve): the checks between values
    (falloff min <= max) are made where both are known."""
    return not isinstance(value, Curve)


def reach(value: Any) -> float:
    """A number's magnitude, or the largest a curve's keys reach (scale checks)."""
    if isinstance(value, Curve):
        lo, hi = value.value_range
        return max(abs(lo), abs(hi))
    return abs(float(value))


def most(value: Any) -> float:
    """A number's value, or a curve's highest key value (for checks such as "can this
    ever be above 0")."""
    return value.value_range[1] if isinstance(value, Curve) else float(value)


def _problem(path: tuple[str | int, ...], problem: str, value: Any, expected: str) -> SceneError:
    from particles.scene.validation import scene_error

    return scene_error(None, path, problem, value=value, expected=expected)


def _bound(value: float) -> str:
    from particles.scene.validation import bound

    return bound(value)


def _is_real(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    """A real number or a curve."""
    return _is_real(x) or isinstance(x, Curve)


def _vec3(values: Any) -> Vec3:
    return tuple(x if isinstance(x, Curve) else float(x) for x in values[:3])  # type: ignore


# --------------------------------------------------------------------------- values


@dataclass(frozen=True)
class Falloff:
    """Falloff of a point force: ``F = 1 / (d + 1) ** strength`` where ``min <= d <= max``,
    else 0; ``d`` per ``shape``: the distance to the force's point (``sphere``), to its
    axis (``tube``) or to the plane through its point normal to its axis (``plane``)."""

    strength: float = 0.0
    min: float = 0.0
    max: float = 10000.0
    shape: str = "sphere"

    def __post_init__(self) -> None:
        _check(self, "falloff")
        if _static(self.min) and _static(self.max) and self.min > self.max:
            # Reported at min: against the defaults only a too-large min can break the
            # rule (a max below the default min of 0 is already a schema error).
            raise _problem(("min",), f"falloff min is greater than max ({_bound(self.max)})",
                           self.min, f"a number <= falloff max ({_bound(self.max)})")

    @property
    def integer_strength(self) -> int | None:
        """The exponent if it is a small non-negative integer (compiled as products)."""
        s = self.strength
        if isinstance(s, Curve):
            return None  # animated: powr at run time
        if s == int(s) and 0 <= s <= 8:
            return int(s)
        return None

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> Falloff:
        kwargs: dict[str, Any] = {k: number_from_json(block[k], (k,))
                                  for k in ("strength", "min", "max") if k in block}
        if "shape" in block:
            kwargs["shape"] = block["shape"]
        return cls(**kwargs)

    def to_json(self) -> dict[str, Any]:
        return {"strength": number_to_json(self.strength), "min": number_to_json(self.min),
                "max": number_to_json(self.max), "shape": self.shape}


@dataclass(frozen=True)
class Softening:
    """How gravity avoids the singularity at d = 0.

    ``paper``: the original's ``1 / (d + 1)^2``; ``plummer``: ``r / (d^2 + epsilon^2)^(3/2)``,
    true Newtonian gravity for ``epsilon = 0`` (still finite at d = 0: no force there).
    """

    law: str = "paper"
    epsilon: float = 0.0

    def __post_init__(self) -> None:
        _check(self, "softening")
        if self.law != "plummer" and (not _static(self.epsilon) or self.epsilon != 0.0):
            raise _problem(("epsilon",), 'epsilon only applies to the "plummer" law',
                           self.epsilon, 'no epsilon, or "law": "plummer"')

    @property
    def plummer(self) -> bool:
        return self.law == "plummer"

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> Softening:
        if block.get("law", "paper") != "plummer" and "epsilon" in block:
            # An explicit epsilon without the plummer law, even 0, is a mistake.
            raise _problem(("epsilon",), 'epsilon only applies to the "plummer" law',
                           block["epsilon"], 'no epsilon, or "law": "plummer"')
        return cls(**({"law": block["law"]} if "law" in block else {}),
                   **({"epsilon": number_from_json(block["epsilon"], ("epsilon",))}
                      if "epsilon" in block
                      else {}))

    def to_json(self) -> dict[str, Any]:
        return ({"law": self.law, "epsilon": number_to_json(self.epsilon)} if self.plummer
                else {"law": self.law})


# --------------------------------------------------------------------------- groups

#: The word of an ``emitters`` list that stands for the initial particles.
INITIAL = "initial"
#: Emitters a scene with groups may have: a group is one 32-bit mask on the device, bit 0
#: for the initial particles and bit k + 1 for emitter k.
MAX_GROUP_EMITTERS = 31
GROUP_DOC = """``emitters``: the emitters (by ``name``, or by index in ``emitters`` counting
from 0) whose particles a force or collider acts on, and ``"initial"`` for the initial
particles; absent, it acts on every particle."""


def _group(value: Any) -> Any:
    """An ``emitters`` list as a tuple (anything else is left for the schema to name)."""
    if isinstance(value, list):
        return tuple(value)
    return value


def _group_json(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def group_code(emitter: int) -> int:
    """The bit of the group mask of emitter index ``emitter`` (-1: an initial particle)."""
    return emitter + 1


# --------------------------------------------------------------------------- forces

#: The fields every force has; a kind's other keys live in ``Force.options``.
FORCE_FIELDS = ("kernel", "strength", "noise", "position")


def _force_kind(name: Any):
    from particles.forces import kinds

    registry = kinds()
    if name not in registry:
        raise _problem(("kernel",), "unknown kernel", name, "one of " + ", ".join(registry))
    return registry[name]


@dataclass(frozen=True, init=False)
class Force:
    """One entry of ``forces``: a kind (``kernel``, see :mod:`particles.forces`) and its keys.

    ``strength``, ``noise`` and ``position`` (``particle.{x,y,z}`` in the file; for
    ``wind`` also the wind's direction, as in the original program) are fields of every
    force; each kind's other keys are attributes too (``force.mass``, ``force.falloff``,
    ``force.separation_radius``...), filled with the kind's defaults and held in
    ``options``. A key the kind does not take is an error, as in a file::

        Force("gravity", mass=1e11, position=(1.2, 1.2, 0.5))
        Force("normal", strength=-5, falloff=Falloff(strength=2, max=3))
        dataclasses.replace(force, strength=2.0)
    """

    kernel: str
    strength: float
    noise: float
    position: Vec3
    options: tuple[tuple[str, Any], ...]
    #: The particles it acts on (see :data:`GROUP_DOC`); None: every particle.
    emitters: tuple[str | int, ...] | None

    def __init__(self, kernel: str, strength: float = 1.0, noise: float = 0.0,
                 position: Vec3 = (0.0, 0.0, 0.0), options: Any = (),
                 emitters: Any = None, **values: Any) -> None:
        kind = _force_kind(kernel)
        given = dict(options)
        given.update(values)
        taken = {k.attr: k for k in kind.option_keys}
        for name in given:
            if name not in taken:
                raise _unknown_option(kind, name, given[name])
        filled = tuple((k.attr, given.get(k.attr, k.default)) for k in kind.option_keys)
        set_ = object.__setattr__
        set_(self, "kernel", kernel)
        set_(self, "strength", strength)
        set_(self, "noise", noise)
        if not (isinstance(position, (tuple, list)) and len(position) == 3
                and all(_is_number(x) for x in position)):
            raise _problem(("particle",), "wrong type", position, "a point (x, y, z)")
        set_(self, "position", _vec3(position))
        set_(self, "options", filled)
        set_(self, "emitters", _group(emitters))
        if self.emitters is not None and not kind.is_point:
            # A pair force is a sum over pairs: restricting it would need a rule for
            # mixed pairs, which no scene has asked for yet.
            raise _problem(("emitters",), f'emitter groups are for point forces, this is a '
                           f'pairwise "{kind.name}" force', list(self.emitters),
                           f'no "emitters" key on a "{kind.name}" force')
        _check(self, "force")
        for key in kind.option_keys:  # rules the schema cannot say (a nonzero axis)
            if key.check is not None:
                problem = key.check(getattr(self, key.attr))
                if problem is not None:
                    raise _problem((key.json,), problem[0], key.to_json(getattr(self, key.attr)),
                                   problem[1])

    def __getattr__(self, name: str) -> Any:
        # Only reached for names that are not fields: the kind's own keys.
        for key, value in self.__dict__.get("options", ()):
            if key == name:
                return value
        raise AttributeError(f"a {self.__dict__.get('kernel', '?')!r} force has no {name!r}")

    @property
    def kind(self):
        """The :class:`~particles.forces.kind.ForceKind` of this force."""
        return _force_kind(self.kernel)

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> Force:
        """A force from its (already schema-checked) file form."""
        kind = _force_kind(block.get("kernel"))
        values: dict[str, Any] = {}
        for key in kind.keys:
            if key.json in block:
                try:
                    values[key.attr] = key.from_json(block[key.json])
                except SceneError as exc:
                    from particles.scene.validation import relocate  # a cycle within the scene
                    raise relocate(exc, None, (key.json,)) if exc.path_elements else exc from None
        if "emitters" in block:
            values["emitters"] = block["emitters"]
        return cls(kind.name, **values)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kernel": self.kernel}
        for key in self.kind.keys:
            value = getattr(self, key.attr)
            if value is not None:  # an optional key left out (boids' radius)
                out[key.json] = key.to_json(value)
        if self.emitters is not None:
            out["emitters"] = _group_json(self.emitters)
        return out


def _unknown_option(kind, attr: str, value: Any) -> SceneError:
    from particles.forces import kinds

    owners = [k.name for k in kinds().values()
              if k.name != kind.name and any(key.attr == attr for key in k.keys)]
    json_name = next((key.json for k in kinds().values() for key in k.keys if key.attr == attr),
                     attr)
    allowed = ", ".join(k.attr for k in kind.keys)
    if owners:
        where = " and ".join(f'"{o}"' for o in owners)
        return _problem((json_name,), f'key only allowed on {where} forces, this is a '
                        f'"{kind.name}" force', value, f"one of {allowed} (or another kernel)")
    return _problem((json_name,), f'unknown key for a "{kind.name}" force', attr,
                    f"one of {allowed}")


# --------------------------------------------------------------------------- emitters

#: File key -> attribute of the emitter's number keys (each a number or a curve).
EMITTER_KEYS = {
    "birthRate": "birth_rate",
    "birthRateNoise": "birth_rate_noise",
    "lifetime": "lifetime",
    "lifetimeNoise": "lifetime_noise",
    "initialVelocity": "initial_velocity",
    "initialVelocityNoise": "initial_velocity_noise",
    "emissionAngleStart": "emission_angle_start",
    "emissionAngleEnd": "emission_angle_end",
    "emissionAngleNoise": "emission_angle_noise",
    "mass": "mass",
    "radius": "radius",
    "spread": "spread",
    "inheritVelocity": "inherit_velocity",
}
#: File key -> attribute of the emitter's vector keys (each component a number or curve).
EMITTER_VECTORS = {"size": "size", "normal": "normal", "end": "end", "direction": "direction"}
#: The keys only some shapes take, and which (particles.scene.emitter_shapes).
EMITTER_SHAPE_KEYS = shape_keys()
#: The shape keys' values when absent.
EMITTER_SHAPE_DEFAULTS = shape_defaults()

#: How a particle's light meets the image: ``add`` (emission: light adds up, the
#: paper's renderer) or ``over`` (premultiplied-alpha compositing, back to front in
#: depth: it hides what is behind it by its opacity).
BLENDS = ("add", "over")
#: A look's number: a number, a curve over frames, or an :class:`OverLife` curve.
LookNumber = float | Curve | OverLife
#: File key -> attribute of a look's numbers.
LOOK_NUMBERS = {"size": "size", "opacity": "opacity", "intensity": "intensity"}


@dataclass(frozen=True)
class ParticleLook:
    """An emitter's ``look``: how its particles are drawn (:mod:`particles.look` has
    the formulas). ``size`` is the disc radius in scene units (None: ``render.epsilon``),
    ``size_range`` (lo, hi) multiplies it by a factor drawn once per particle;
    ``opacity`` in [0, 1]; ``intensity`` >= 0 scales the light (HDR past 1); ``color``
    replaces the emitter's colour, or ``color_over_life`` (stops (age, colour), linear
    between them) follows its life; ``fade`` replaces ``render.fade``; ``blend`` is one of
    :data:`BLENDS`. Numbers may be curves over frames or :class:`OverLife` curves."""

    size: LookNumber | None = None
    size_range: tuple[float, float] | None = None
    opacity: LookNumber = 1.0
    intensity: LookNumber = 1.0
    color: Color | None = None
    color_over_life: tuple[tuple[float, Color], ...] | None = None
    fade: Fade | None = None
    blend: str = "add"

    def __post_init__(self) -> None:
        if isinstance(self.size_range, list):
            object.__setattr__(self, "size_range", tuple(self.size_range))
        if isinstance(self.color, (str, list)):
            try:
                object.__setattr__(self, "color", parse_color(self.color))
            except (ValueError, IndexError, TypeError):
                pass  # left for the schema to name
        _check(self, "look")
        if self.color is not None and self.color_over_life is not None:
            raise _problem(("color",), "a colour and a colour over life together",
                           None, "one colour, or one list of stops over life")
        if self.size_range is not None and self.size_range[0] > self.size_range[1]:
            raise _problem(("sizeRange", 0), "sizeRange low end is greater than its high "
                           f"end ({_bound(self.size_range[1])})", self.size_range[0],
                           f"a number <= {_bound(self.size_range[1])}")
        stops = self.color_over_life or ()
        for i in range(1, len(stops)):
            if stops[i][0] < stops[i - 1][0]:
                raise _problem(("color", "overLife", i, 0), "stops not in increasing order",
                               stops[i][0], f"an age >= {_bound(stops[i - 1][0])} (the "
                               "previous stop's)")

    @property
    def over_life(self) -> bool:
        """Whether anything of the look follows each particle's life."""
        return self.color_over_life is not None or any(
            isinstance(getattr(self, a), OverLife) for a in LOOK_NUMBERS.values())

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> ParticleLook:
        kwargs: dict[str, Any] = {attr: number_from_json(block[key], (key,))
                                  for key, attr in LOOK_NUMBERS.items() if key in block}
        if "sizeRange" in block:
            kwargs["size_range"] = (float(block["sizeRange"][0]), float(block["sizeRange"][1]))
        color = block.get("color")
        if isinstance(color, Mapping):
            kwargs["color_over_life"] = tuple((float(t), parse_color(c))
                                              for t, c in color["overLife"])
        elif color is not None:
            kwargs["color"] = parse_color(color)
        if "fade" in block:
            kwargs["fade"] = Fade.from_json(block["fade"])
        if "blend" in block:
            kwargs["blend"] = block["blend"]
        return cls(**kwargs)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, attr in LOOK_NUMBERS.items():
            value = getattr(self, attr)
            if value is not None:
                out[key] = number_to_json(value)
        if self.size_range is not None:
            out["sizeRange"] = list(self.size_range) if isinstance(self.size_range, tuple) \
                else self.size_range
        if self.color is not None:
            out["color"] = (color_to_json(self.color) if isinstance(self.color, tuple)
                            else self.color)
        if self.color_over_life is not None:
            out["color"] = {"overLife": [[t, color_to_json(c) if isinstance(c, tuple) else c]
                                         for t, c in self.color_over_life]}
        if self.fade is not None:
            out["fade"] = self.fade.to_json() if isinstance(self.fade, Fade) else self.fade
        out["blend"] = self.blend
        return out


@dataclass(frozen=True)
class Emitter:
    """One entry of ``emitters``: particles born around ``position`` over time.

    Every number may be a :class:`Curve` of frames, every vector per component. Births of
    the frame from f to f + 1 happen at times spread through (f, f + 1] (see
    :mod:`particles.emitters`). ``shape`` chooses where on the emitter they are born (its
    point; a ``sphere`` of ``radius``, in its volume or on its ``surface``; a ``box`` of
    edge lengths ``size``; a ``disc`` of ``radius`` facing ``normal``; a ``line`` from
    the point to ``end``); ``direction`` (with ``spread``, a cone's half-angle) replaces the
    xy arc of the emission angles; ``inherit_velocity`` gives particles that fraction of
    a moving emitter's velocity; ``bursts`` are (frame, count) pairs; ``mass_range``
    (lo, hi) replaces ``mass``; ``name`` seeds the emitter's random stream (else its
    index does). The shape keys are None when absent (their defaults are
    :data:`EMITTER_SHAPE_DEFAULTS`).
    """

    birth_rate: Number = 0.0
    birth_rate_noise: Number = 0.0
    lifetime: Number = -1.0  # frames; negative means forever
    lifetime_noise: Number = 0.0
    initial_velocity: Number = 0.0
    initial_velocity_noise: Number = 0.0
    emission_angle_start: Number = 0.0  # radians, in the xy plane, from +x
    emission_angle_end: Number = 2.0 * math.pi
    emission_angle_noise: Number = 0.0
    position: Vec3 = (0.0, 0.0, 0.0)
    mass: Number = 1.0
    mass_range: tuple[float, float] | None = None
    shape: str = "point"
    radius: Number | None = None
    surface: bool | None = None
    size: Vec3 | None = None
    normal: Vec3 | None = None
    end: Vec3 | None = None
    direction: Vec3 | None = None
    spread: Number = 0.0
    inherit_velocity: Number = 0.0
    bursts: tuple[tuple[int, int], ...] = ()
    name: str | None = None
    color: Color | None = None
    look: ParticleLook | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for name in ("position", *EMITTER_VECTORS.values()):
            value = getattr(self, name)
            if isinstance(value, (tuple, list)) and len(value) == 3 and all(
                    _is_number(x) for x in value):
                set_(self, name, _vec3(value))
        if isinstance(self.bursts, (tuple, list)):
            set_(self, "bursts", tuple(tuple(b) if isinstance(b, (tuple, list)) else b
                                       for b in self.bursts))
        if isinstance(self.mass_range, list):
            set_(self, "mass_range", tuple(self.mass_range))
        if isinstance(self.color, (str, list)) and (not isinstance(self.color, str)
                                                    or self.color.startswith("#")):
            try:
                set_(self, "color", parse_color(self.color))
            except (ValueError, IndexError, TypeError):
                pass  # left for the schema to name
        _check(self, "emitter")
        for key, shapes in EMITTER_SHAPE_KEYS.items():
            if getattr(self, _snake(key)) is not None and self.shape not in shapes:
                which = " or ".join(f'"{x}"' for x in shapes)
                raise _problem((key,), f"key only for a {which} emitter, this one's shape is "
                               f'"{self.shape}"', self.to_json()[key],
                               f'no {key}, or "shape": {which}')
        if self.shape == "line" and self.end is None:
            raise _problem(("end",), 'missing required key "end" of a "line" emitter', None,
                           "the line's other end [x, y, z]")
        for key in ("normal", "direction"):
            vector = getattr(self, key)
            if vector is not None and all(_static(x) for x in vector) and not any(vector):
                raise _problem((key,), f"a zero {key} has no direction", list(vector),
                               "a nonzero vector [x, y, z]")
        if self.direction is None and (not _static(self.spread) or self.spread != 0.0):
            raise _problem(("spread",), "spread is the cone around a direction",
                           number_to_json(self.spread), "no spread, or a direction [x, y, z]")
        if self.mass_range is not None:
            if not _static(self.mass) or self.mass != 1.0:
                raise _problem(("massRange",), "mass and massRange together",
                               list(self.mass_range), "either mass or massRange")
            lo, hi = self.mass_range
            if lo > hi:
                raise _problem(("massRange", 0), "massRange low end is greater than its "
                               f"high end ({_bound(hi)})", lo, f"a number <= {_bound(hi)}")

    @property
    def mortal(self) -> bool:
        """Whether any particle of this emitter can die."""
        return most(self.lifetime) >= 0.0 or most(self.lifetime_noise) > 0.0

    def shape_value(self, key: str) -> Any:
        """A shape key's value, its default when absent."""
        value = getattr(self, _snake(key))
        return EMITTER_SHAPE_DEFAULTS.get(key) if value is None else value

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> Emitter:
        kwargs: dict[str, Any] = {attr: number_from_json(block[key], (key,))
                                  for key, attr in EMITTER_KEYS.items() if key in block}
        for key, attr in EMITTER_VECTORS.items():
            if key in block:
                kwargs[attr] = tuple(number_from_json(x, (key, i))
                                     for i, x in enumerate(block[key]))
        if "massRange" in block:
            kwargs["mass_range"] = (float(block["massRange"][0]), float(block["massRange"][1]))
        for key in ("shape", "surface", "name"):
            if key in block:
                kwargs[key] = block[key]
        if "color" in block:
            kwargs["color"] = parse_color(block["color"])
        if "look" in block:
            from particles.scene.validation import relocate

            try:
                kwargs["look"] = ParticleLook.from_json(block["look"])
            except SceneError as exc:
                raise relocate(exc, None, ("look",)) from None
        if "bursts" in block:
            kwargs["bursts"] = tuple((int(b["frame"]), int(b["count"])) for b in block["bursts"])
        point = block.get("particle") or {}
        kwargs["position"] = tuple(number_from_json(point.get(a, 0.0), ("particle", a))
                                   for a in "xyz")
        return cls(**kwargs)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, attr in EMITTER_KEYS.items():
            value = getattr(self, attr)
            if value is not None:
                out[key] = number_to_json(value)
        x, y, z = (number_to_json(c) for c in self.position) if isinstance(
            self.position, tuple) else (self.position, None, None)
        out["particle"] = {"x": x, "y": y, "z": z}
        for key, attr in EMITTER_VECTORS.items():
            value = getattr(self, attr)
            if value is not None:
                out[key] = number_to_json(value) if isinstance(value, tuple) else value
        if self.mass_range is not None:
            out["massRange"] = list(self.mass_range) if isinstance(
                self.mass_range, tuple) else self.mass_range
        out["shape"] = self.shape
        if self.surface is not None:
            out["surface"] = self.surface
        if self.name is not None:
            out["name"] = self.name
        if self.color is not None:
            out["color"] = (color_to_json(self.color) if isinstance(self.color, tuple)
                            else self.color)
        if self.look is not None:
            out["look"] = self.look.to_json() if isinstance(self.look, ParticleLook) \
                else self.look
        out["bursts"] = [{"frame": b[0], "count": b[1]} if isinstance(b, tuple) and len(b) == 2
                         else b for b in self.bursts] if isinstance(self.bursts, tuple) else \
            self.bursts
        return out


def _snake(name: str) -> str:
    out = ""
    for ch in name:
        out += "_" + ch.lower() if ch.isupper() else ch
    return out


# --------------------------------------------------------------------------- colliders


def _is_vec3(value: Any) -> bool:
    return isinstance(value, (tuple, list)) and len(value) == 3 and all(_is_real(x) for x in value)


@dataclass(frozen=True)
class Collider:
    """One entry of ``colliders`` (see :mod:`particles.colliders`): a ``plane`` (``point``,
    ``normal``), a ``sphere`` (``center``, ``radius``, ``inside``, default False) or a
    ``box`` (``min``, ``max``, ``inside``, default True), with ``bounce`` (restitution,
    0 to 1), ``friction`` (0 to 1) and ``action`` (``bounce``, ``stick`` or ``kill``).
    A shape takes only its own keys."""

    shape: str
    point: Vec3 = (0.0, 0.0, 0.0)
    normal: Vec3 = (0.0, 1.0, 0.0)
    center: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 1.0
    min: Vec3 = (-1.0, -1.0, -1.0)
    max: Vec3 = (1.0, 1.0, 1.0)
    inside: bool | None = None  # None: the shape's default
    bounce: float = 0.5
    friction: float = 0.0
    action: str = "bounce"
    #: The particles it acts on (see :data:`GROUP_DOC`); None: every particle.
    emitters: tuple[str | int, ...] | None = None

    def __post_init__(self) -> None:
        from particles.colliders import SHAPES

        set_ = object.__setattr__
        set_(self, "emitters", _group(self.emitters))
        for name in ("point", "normal", "center", "min", "max"):
            value = getattr(self, name)
            if _is_vec3(value):
                set_(self, name, _vec3(value))
        if self.shape in SHAPES:
            defaults = Collider.__dataclass_fields__
            taken = set(SHAPES[self.shape].keys) | {"inside"}
            for name in ("point", "normal", "center", "radius", "min", "max", "inside"):
                unused = name not in taken or (name == "inside"
                                               and SHAPES[self.shape].default_inside is None)
                if unused and getattr(self, name) != defaults[name].default:
                    raise _problem((name,), f"key not used by {self.shape} colliders",
                                   getattr(self, name), "one of the keys "
                                   + ", ".join(["shape", *sorted(taken), "bounce",
                                                "friction", "action"]))
            if self.inside is None and SHAPES[self.shape].default_inside is not None:
                set_(self, "inside", SHAPES[self.shape].default_inside)
        _check(self, "collider")
        if self.shape == "plane" and all(x == 0 for x in self.normal):
            raise _problem(("normal",), "a zero normal has no direction", list(self.normal),
                           "a nonzero vector [x, y, z]")
        if self.shape == "box":
            for axis in range(3):
                if self.min[axis] > self.max[axis]:
                    hi = _bound(self.max[axis])
                    raise _problem(("min", axis), f"box min is greater than box max ({hi}) "
                                   f"on axis {'xyz'[axis]}", self.min[axis],
                                   f"a number <= box max ({hi})")

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> Collider:
        kwargs: dict[str, Any] = {"shape": block["shape"]}
        for key in ("point", "normal", "center", "min", "max"):
            if key in block:
                kwargs[key] = _vec3(block[key])
        for key in ("radius", "bounce", "friction"):
            if key in block:
                kwargs[key] = float(block[key])
        for key in ("inside", "action", "emitters"):
            if key in block:
                kwargs[key] = block[key]
        return cls(**kwargs)

    def to_json(self) -> dict[str, Any]:
        from particles.colliders import SHAPES

        out: dict[str, Any] = {"shape": self.shape}
        if self.shape in SHAPES:
            for key in SHAPES[self.shape].keys:
                value = getattr(self, key)
                out[key] = list(value) if isinstance(value, tuple) else value
            if SHAPES[self.shape].default_inside is not None:
                out["inside"] = self.inside
        out.update(bounce=self.bounce, friction=self.friction, action=self.action)
        if self.emitters is not None:
            out["emitters"] = _group_json(self.emitters)
        return out


# --------------------------------------------------------------------------- particles


@dataclass(frozen=True)
class ExplicitParticle:
    """A particle given one by one in ``initialParticles.particles``."""

    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    mass: float = 1.0
    fixed: bool = False

    def __post_init__(self) -> None:
        # NumPy scalars become floats; anything else is left for the schema to name.
        set_ = object.__setattr__
        for name in ("position", "velocity"):
            value = getattr(self, name)
            if isinstance(value, (tuple, list)) and all(_is_real(x) for x in value):
                set_(self, name, tuple(float(x) for x in value))
        if _is_real(self.mass):
            set_(self, "mass", float(self.mass))
        # Files may list millions: the cheap check first, the schema only when it fails.
        from particles.scene.validation import plainly_valid_particle

        if not plainly_valid_particle(self.to_json()):
            _check(self, "explicitParticle")

    def to_json(self) -> dict[str, Any]:
        return {"position": list(self.position), "velocity": list(self.velocity),
                "mass": self.mass, "fixed": self.fixed}


@dataclass(frozen=True)
class InitialParticles:
    """Particles present at frame 0.

    Either ``count`` random particles in the box ``[box_min, box_max]`` (the unit cube by
    default, as in the paper) with mass uniform in ``mass_range``, or the explicit list
    ``particles`` (then ``count`` is its length).
    """

    count: int = 0
    box_min: Vec3 = (0.0, 0.0, 0.0)
    box_max: Vec3 = (1.0, 1.0, 1.0)
    mass_range: tuple[float, float] = (0.0, 5e7)
    particles: tuple[ExplicitParticle, ...] = ()
    #: How they are drawn (an emitter's ``look``; curves over life have no use here:
    #: initial particles never die by age).
    look: ParticleLook | None = None

    def __post_init__(self) -> None:
        if self.particles:
            if self.count not in (0, len(self.particles)):
                raise _problem(("count",), "count differs from the number of explicit particles",
                               self.count, f"{len(self.particles)} (the length of particles) or "
                               "no count key")
            object.__setattr__(self, "count", len(self.particles))
            object.__setattr__(self, "particles", tuple(self.particles))
        _check(self, "initialParticles")
        for axis in range(3):
            if self.box_min[axis] > self.box_max[axis]:
                hi = _bound(self.box_max[axis])
                raise _problem(("box", "min", axis),
                               f"box min is greater than box max ({hi}) on axis {'xyz'[axis]}",
                               self.box_min[axis], f"a number <= box max ({hi})")
        lo_mass, hi_mass = self.mass_range
        if lo_mass > hi_mass:
            raise _problem(("massRange", 0), "massRange low end is greater than its high end "
                           f"({_bound(hi_mass)})", lo_mass, f"a number <= {_bound(hi_mass)}")

    @property
    def total(self) -> int:
        return len(self.particles) if self.particles else self.count

    def to_json(self) -> dict[str, Any]:
        """The file form, particles left out (each explicit particle checks itself)."""
        out = {"count": self.count,
               "box": {"min": list(self.box_min), "max": list(self.box_max)},
               "massRange": list(self.mass_range)}
        if self.look is not None:
            out["look"] = self.look.to_json() if isinstance(self.look, ParticleLook) \
                else self.look
        return out


# --------------------------------------------------------------------------- time


@dataclass(frozen=True)
class Integration:
    """How time advances: ``substeps`` steps of ``timestep`` per frame."""

    kernel: str = "verlet"
    timestep: float = 0.005
    substeps: int = 1
    precision: str = "float32"

    def __post_init__(self) -> None:
        _check(self, "integration")

    @property
    def frame_dt(self) -> float:
        """Simulated time per frame."""
        return self.timestep * self.substeps

    @property
    def real_bytes(self) -> int:
        """Bytes of one real in the kernels: 8 for float64, 4 for float32."""
        return 8 if self.precision == "float64" else 4

    def to_json(self) -> dict[str, Any]:
        return {"kernel": self.kernel, "timestep": self.timestep, "substeps": self.substeps,
                "precision": self.precision}


# --------------------------------------------------------------------------- render


@dataclass(frozen=True)
class CameraSpec:
    """``render.camera``: a ``perspective`` pinhole (vertical field of view ``fov`` in
    degrees) or an ``orthographic`` view (``width`` scene units across), at ``position``
    looking at ``look_at`` with ``up`` (see :mod:`particles.scene.camera`). A
    perspective camera with both ``f_stop`` (file key ``fStop``) and ``focus_distance``
    (``focusDistance``) is a thin lens with depth of field. Every number may be a
    curve, every vector per component."""

    projection: str = "perspective"
    position: Vec3 = (0.0, 0.0, 5.0)
    look_at: Vec3 = (0.0, 0.0, 0.0)
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: Number | None = None
    width: Number | None = None
    f_stop: Number | None = None
    focus_distance: Number | None = None

    def __post_init__(self) -> None:
        for name in ("position", "look_at", "up"):
            value = getattr(self, name)
            if isinstance(value, (tuple, list)) and len(value) == 3 and all(
                    _is_number(x) for x in value):
                object.__setattr__(self, name, _vec3(value))
        _check(self, "camera")
        if self.projection == "perspective" and self.width is not None:
            raise _problem(("width",), "width is an orthographic camera's", number_to_json(
                self.width), 'no width (fov sets a perspective view), or "projection": '
                '"orthographic"')
        if self.projection == "orthographic":
            if self.fov is not None:
                raise _problem(("fov",), "fov is a perspective camera's",
                               number_to_json(self.fov), 'no fov, or "projection": '
                               '"perspective"')
            if self.width is None:
                raise _problem(("width",), 'missing required key "width" of an '
                               'orthographic camera', None, "the view's width in scene units")
            for key, value in (("fStop", self.f_stop), ("focusDistance", self.focus_distance)):
                # Every point of an orthographic view is as far from the lens: no depth
                # of field to model.
                if value is not None:
                    raise _problem((key,), f"{key} is a perspective camera's (depth of "
                                   "field)", number_to_json(value), f'no {key}, or '
                                   '"projection": "perspective"')
        if (self.f_stop is None) != (self.focus_distance is None):
            # One alone would be silently ignored: the lens needs both.
            given, missing = (("fStop", "focusDistance") if self.focus_distance is None
                              else ("focusDistance", "fStop"))
            raise _problem((missing,), f'missing key "{missing}" beside "{given}": depth of '
                           "field needs both", None, f"{missing} as well, or neither")
        if all(_static(x) for x in (*self.position, *self.look_at, *self.up)):
            forward = [a - b for a, b in zip(self.look_at, self.position, strict=True)]
            if not any(forward):
                raise _problem(("lookAt",), "the camera looks at its own position",
                               list(self.look_at), "a point other than the camera's position")
            cross = (forward[1] * self.up[2] - forward[2] * self.up[1],
                     forward[2] * self.up[0] - forward[0] * self.up[2],
                     forward[0] * self.up[1] - forward[1] * self.up[0])
            if not any(abs(c) > 1e-12 * (1 + max(map(abs, forward))) for c in cross):
                raise _problem(("up",), "up is along the view direction (no image plane)",
                               list(self.up), "a vector not parallel to lookAt - position")

    @property
    def field_of_view(self) -> Number:
        return 40.0 if self.fov is None else self.fov

    @property
    def depth_of_field(self) -> bool:
        """Whether the camera is a thin lens (both fStop and focusDistance given)."""
        return self.f_stop is not None and self.focus_distance is not None

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> CameraSpec:
        kwargs: dict[str, Any] = {}
        if "projection" in block:
            kwargs["projection"] = block["projection"]
        for key, attr in (("position", "position"), ("lookAt", "look_at"), ("up", "up")):
            if key in block:
                kwargs[attr] = tuple(number_from_json(x, (key, i))
                                     for i, x in enumerate(block[key]))
        for key, attr in (("fov", "fov"), ("width", "width"), ("fStop", "f_stop"),
                          ("focusDistance", "focus_distance")):
            if key in block:
                kwargs[attr] = number_from_json(block[key], (key,))
        return cls(**kwargs)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"projection": self.projection,
                               "position": number_to_json(self.position),
                               "lookAt": number_to_json(self.look_at),
                               "up": number_to_json(self.up)}
        for key, attr in (("fov", "fov"), ("width", "width"), ("fStop", "f_stop"),
                          ("focusDistance", "focus_distance")):
            value = getattr(self, attr)
            if value is not None:
                out[key] = number_to_json(value)
        return out


@dataclass(frozen=True)
class ColorRamp:
    """``render.color``: each particle's ``by`` attribute (``age`` in frames, ``speed``,
    camera ``depth``, ``emitter`` index) mapped from ``range`` to [0, 1] (clamped), then
    through ``ramp``: stops (position, colour), linear between them, held past the
    ends. Without ``range``: [0, 1], or for ``emitter`` [0, last emitter's index]."""

    by: str
    range: tuple[float, float] | None = None
    ramp: tuple[tuple[float, Color], ...] = ((0.0, (1.0, 1.0, 1.0)), (1.0, (1.0, 1.0, 1.0)))

    def __post_init__(self) -> None:
        if isinstance(self.range, list):
            object.__setattr__(self, "range", tuple(self.range))
        if isinstance(self.ramp, (list, tuple)):
            stops = []
            for stop in self.ramp:
                if (isinstance(stop, (tuple, list)) and len(stop) == 2
                        and isinstance(stop[1], (str, list, tuple))):
                    try:
                        stops.append((stop[0], parse_color(stop[1])))
                        continue
                    except (ValueError, IndexError, TypeError):
                        pass
                stops.append(stop)
            object.__setattr__(self, "ramp", tuple(stops))
        _check(self, "colorRamp")
        if self.range is not None and self.range[0] == self.range[1]:
            raise _problem(("range", 1), "an empty range", self.range[1],
                           f"a number other than {_bound(self.range[0])}")
        for i in range(1, len(self.ramp)):
            if self.ramp[i][0] < self.ramp[i - 1][0]:
                raise _problem(("ramp", i, 0), "ramp stops not in increasing order",
                               self.ramp[i][0],
                               f"a position >= {_bound(self.ramp[i - 1][0])} (the previous "
                               "stop's)")

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> ColorRamp:
        kwargs: dict[str, Any] = {"by": block["by"]}
        if "range" in block:
            kwargs["range"] = (float(block["range"][0]), float(block["range"][1]))
        if "ramp" in block:
            kwargs["ramp"] = tuple((float(t), parse_color(c)) for t, c in block["ramp"])
        return cls(**kwargs)

    def to_json(self) -> dict[str, Any]:
        def stop_json(stop: Any) -> Any:
            if isinstance(stop, tuple) and len(stop) == 2 and isinstance(stop[1], tuple):
                return [stop[0], color_to_json(stop[1])]
            return list(stop) if isinstance(stop, tuple) else stop

        out: dict[str, Any] = {"by": self.by, "ramp": [stop_json(x) for x in self.ramp]
                               if isinstance(self.ramp, tuple) else self.ramp}
        if self.range is not None:
            out["range"] = list(self.range) if isinstance(self.range, tuple) else self.range
        return out


@dataclass(frozen=True)
class Fade:
    """``render.fade``: particles fade in over their first ``fade_in`` frames and out
    over their last ``fade_out`` frames (of a lifetime), linearly, instead of popping."""

    fade_in: float = 0.0
    fade_out: float = 0.0

    def __post_init__(self) -> None:
        _check(self, "fade")

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> Fade:
        return cls(float(block.get("in", 0.0)), float(block.get("out", 0.0)))

    def to_json(self) -> dict[str, Any]:
        return {"in": self.fade_in, "out": self.fade_out}


#: The most samples a motion-blurred frame takes: each is a whole projection and
#: rasterisation, so the cost grows with N; past 64 the streak is smooth to the eye.
MOTION_BLUR_MAX_SAMPLES = 64


@dataclass(frozen=True)
class MotionBlur:
    """``render.motionBlur``: the shutter stays open ``shutter`` of a frame, centred on
    the frame's time (the usual VFX convention: the streak leads and trails the drawn
    position equally), and each particle is drawn at ``samples`` times within it, each
    with 1/samples of its light. Sample k of N is at ``((k + 0.5) / N - 0.5) * shutter``
    frames from the frame's time, along ``x + v t`` (the velocity at the frame's
    state; the acceleration within one frame is left out). ``samples`` 1 draws exactly
    the unblurred frame."""

    shutter: float = 0.5
    samples: int = 8

    def __post_init__(self) -> None:
        _check(self, "motionBlur")

    @property
    def blurred(self) -> bool:
        return self.samples > 1

    def offsets(self) -> tuple[float, ...]:
        """Each sample's time from the frame's, in frames (deterministic, centred)."""
        n = self.samples
        return tuple(((k + 0.5) / n - 0.5) * self.shutter for k in range(n))

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> MotionBlur:
        return cls(float(block.get("shutter", 0.5)), int(block.get("samples", 8)))

    def to_json(self) -> dict[str, Any]:
        return {"shutter": self.shutter, "samples": self.samples}


#: The kinds of render.lights: parallel rays along a direction.
LIGHT_KINDS = ("directional",)


@dataclass(frozen=True)
class Light:
    """One of ``render.lights``: a directional light whose parallel rays travel along
    ``direction``, of ``color`` times ``intensity``. It lights the particles composited
    "over", each through the opacity of the "over" particles between it and the light
    (:mod:`particles.render.lights`)."""

    direction: Vec3 = (0.0, -1.0, 0.0)
    color: Color = (1.0, 1.0, 1.0)
    intensity: Number = 1.0
    kind: str = "directional"

    def __post_init__(self) -> None:
        if isinstance(self.direction, list):
            object.__setattr__(self, "direction", _vec3(self.direction))
        if isinstance(self.color, (str, list)):
            try:
                object.__setattr__(self, "color", parse_color(self.color))
            except (ValueError, IndexError, TypeError):
                pass
        _check(self, "light")
        if all(_static(x) for x in self.direction) and not any(self.direction):
            raise _problem(("direction",), "a zero direction", list(self.direction),
                           "a nonzero vector [x, y, z]")

    @classmethod
    def from_json(cls, block: Mapping[str, Any]) -> Light:
        kwargs: dict[str, Any] = {"direction": tuple(
            number_from_json(x, ("direction", i)) for i, x in enumerate(block["direction"]))}
        if "color" in block:
            kwargs["color"] = parse_color(block["color"])
        if "intensity" in block:
            kwargs["intensity"] = number_from_json(block["intensity"], ("intensity",))
        if "kind" in block:
            kwargs["kind"] = block["kind"]
        return cls(**kwargs)

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "direction": number_to_json(self.direction),
                "color": color_to_json(self.color) if isinstance(self.color, tuple)
                else self.color, "intensity": number_to_json(self.intensity)}


@dataclass(frozen=True)
class Render:
    """How frames are rendered: the paper's section 3.5 renderer.

    The view: ``center``/``width`` (the original's orthographic view down -z, +y up), or
    ``camera`` (a :class:`CameraSpec`, 3-D). ``auto_view`` (not a file key) marks a view
    the file did not give: the loader framed it from the scene's places, and a
    simulation frames it from a pre-roll of the run (:mod:`particles.render.auto`);
    ``exposure`` may be ``"auto"`` likewise, chosen from the pre-roll's frames
    ``exposure_frames`` (``[first, last]``, file key ``exposureFrames``; None: frames
    spread over the whole shot). ``color`` (a :class:`ColorRamp`) and the
    emitters' colours make a colour scene; ``fade`` fades particles in and out;
    ``lights`` (:class:`Light`) and ``ambient`` light the particles composited "over";
    ``motion_blur`` (a :class:`MotionBlur`) streaks them along their velocity.
    """

    mode: str = "smooth"
    epsilon: float = 0.1
    exposure: Number | str = 1.0
    resolution: tuple[int, int] = (512, 512)  # (width, height) in pixels
    center: tuple[float, float] = (0.0, 0.25)
    width: float = 3.5  # scene units across the image
    method: str = "auto"
    tonemap: str = "clip"
    exposure_frames: tuple[int, int] | None = None
    camera: CameraSpec | None = None
    color: ColorRamp | None = None
    fade: Fade | None = None
    motion_blur: MotionBlur | None = None
    lights: tuple[Light, ...] = ()
    ambient: Color = (0.0, 0.0, 0.0)
    auto_view: bool = field(default=False, compare=False)
    #: Not file keys: what the emitters' looks ask of the renderer, set by
    #: :class:`System` (a disc size of their own; "over" compositing).
    particle_sizes: bool = False
    over: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.lights, list):
            object.__setattr__(self, "lights", tuple(self.lights))
        if isinstance(self.ambient, (str, list)):
            try:
                object.__setattr__(self, "ambient", parse_color(self.ambient))
            except (ValueError, IndexError, TypeError):
                pass
        _check(self, "render")
        if self.exposure_frames is not None:
            self._check_exposure_frames()
        if self.camera is not None and self.camera.projection == "perspective":
            if self.method == "splat":
                raise _problem(("method",), "the splat draws one disc size, a perspective "
                               "camera many", self.method, '"exact" or "auto" with a '
                               'perspective camera')
            if self.camera.depth_of_field and all(
                    _static(x) for x in (self.camera.focus_distance, self.camera.fov)):
                self._check_focus()
        if self.color is not None and self.color.by == "depth" and self.camera is None \
                and self.color.range is None:
            raise _problem(("color", "range"), 'missing "range" of a color by depth', None,
                           "the depths [near, far] the ramp spans")

    def _check_focus(self) -> None:
        """A thin lens focuses only beyond its focal length (s > f; the blur's f / (s - f)
        has no meaning nearer). Animated values are checked per frame drawn
        (:meth:`particles.scene.camera.Camera.lens_values`)."""
        from particles.scene.camera import camera_at

        f = camera_at(self, 0.0).focal_length(self.resolution)
        if not float(self.camera.focus_distance) > f:
            raise _problem(("camera", "focusDistance"), "the focus is nearer than the lens's "
                           f"focal length ({_bound(f)} scene units)",
                           float(self.camera.focus_distance), f"a distance > {_bound(f)}")

    def _check_exposure_frames(self) -> None:
        """The frames an auto exposure is measured over: [first, last] of the run's
        frames, first <= last (the loader refuses them beside a given exposure; they
        are kept, unread, once the pre-roll has chosen one)."""
        from particles.scene.limits import MAX_FRAMES

        first, last = self.exposure_frames
        if first > last:
            raise _problem(("exposureFrames",), "first frame after the last",
                           list(self.exposure_frames), "[first, last] with first <= last")
        if last > MAX_FRAMES:
            raise _problem(("exposureFrames", 1), "past the last frame a run can have", last,
                           f"a frame from 1 to {MAX_FRAMES}")

    @property
    def pixel_size(self) -> float:
        """Scene units per pixel at the view's focus (the look-at point for a camera)."""
        if self.camera is None:
            return self.width / self.resolution[0]
        from particles.scene.camera import camera_at

        return camera_at(self, 0.0).pixel_size(self.resolution)

    @property
    def blur_samples(self) -> int:
        """Projections and rasterisations per drawn frame (1: no motion blur; the
        preview's dots, a quick look, are always drawn where the particles are)."""
        if self.motion_blur is None or self.mode == "preview":
            return 1
        return self.motion_blur.samples

    @property
    def auto_exposure(self) -> bool:
        return isinstance(self.exposure, str)

    @property
    def static(self) -> Render:
        """These settings with an animated exposure at its peak (the renderer is built for
        it; each frame's image is then scaled by exposure(frame) / peak, exact as both
        modes are linear in the exposure)."""
        if self.auto_exposure:
            # Until a pre-roll chooses it (particles.render.auto): the plan's stand-in.
            return self.with_exposure(1.0)
        if _static(self.exposure):
            return self
        return self.with_exposure(most(self.exposure))

    def with_exposure(self, exposure: float) -> Render:
        from dataclasses import replace

        return replace(self, exposure=float(exposure))

    @property
    def colored(self) -> bool:
        """Whether frames have three channels (a ramp; emitters' colours are checked by
        :attr:`System.colored`)."""
        return self.color is not None or self.mode == "preview"

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"mode": self.mode, "epsilon": self.epsilon,
                               "exposure": number_to_json(self.exposure),
                               "resolution": list(self.resolution), "method": self.method,
                               "tonemap": self.tonemap}
        if self.exposure_frames is not None:
            frames = self.exposure_frames
            out["exposureFrames"] = list(frames) if isinstance(frames, (tuple, list)) \
                else frames
        if self.camera is None:
            out.update(center=list(self.center), width=self.width)
        else:
            out["camera"] = self.camera.to_json()
        if self.color is not None:
            out["color"] = self.color.to_json()
        if self.fade is not None:
            out["fade"] = self.fade.to_json()
        if self.motion_blur is not None:
            out["motionBlur"] = self.motion_blur.to_json()
        if self.lights:
            out["lights"] = [x.to_json() if isinstance(x, Light) else x for x in self.lights] \
                if isinstance(self.lights, tuple) else self.lights
            out["ambient"] = (color_to_json(self.ambient) if isinstance(self.ambient, tuple)
                              else self.ambient)
        return out


# --------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class System:
    """A whole validated scene, as loaded from one ``.psys`` file."""

    initial_particles: InitialParticles = field(default_factory=InitialParticles)
    forces: tuple[Force, ...] = ()
    emitters: tuple[Emitter, ...] = ()
    colliders: tuple[Collider, ...] = ()
    integration: Integration = field(default_factory=Integration)
    render: Render = field(default_factory=Render)
    seed: int = 0
    source: Path | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "forces", tuple(self.forces))
        object.__setattr__(self, "emitters", tuple(self.emitters))
        object.__setattr__(self, "colliders", tuple(self.colliders))
        for name, cls in (("initial_particles", InitialParticles), ("integration", Integration),
                          ("render", Render)):
            if not isinstance(getattr(self, name), cls):
                raise _problem((_JSON_NAMES[name],), "wrong type", getattr(self, name),
                               f"a particles.scene.{cls.__name__}")
        for key, items, cls in (("forces", self.forces, Force),
                                ("emitters", self.emitters, Emitter),
                                ("colliders", self.colliders, Collider)):
            for i, item in enumerate(items):
                if not isinstance(item, cls):
                    raise _problem((key, i), "wrong type", item,
                                   f"a particles.scene.{cls.__name__}")
        from particles.colliders import MAX_COLLIDERS

        if len(self.colliders) > MAX_COLLIDERS:
            raise _problem(("colliders", MAX_COLLIDERS), "too many colliders",
                           len(self.colliders), f"at most {MAX_COLLIDERS} colliders")
        if type(self.seed) is not int:
            if isinstance(self.seed, bool) or not hasattr(self.seed, "__index__"):
                raise _problem(("seed",), "wrong type", self.seed, "an integer from 0 to 2**63 - 1")
            object.__setattr__(self, "seed", int(self.seed))
        if not 0 <= self.seed < 2**63:
            raise _problem(("seed",), "out of range", self.seed, "an integer from 0 to 2**63 - 1")
        self._check_force_groups()
        self._check_emitter_groups()
        self._derive_look_needs()
        from particles.scene.limits import check_system

        check_system(self)

    def _derive_look_needs(self) -> None:
        """The render settings learn what the emitters' looks need (discs of their own
        sizes, "over" compositing); the checks that need both the looks and the render
        block are made here."""
        from dataclasses import replace

        looks = [(i, e.look) for i, e in enumerate(self.emitters) if e.look is not None]
        initial = self.initial_particles.look
        if initial is not None and initial.over_life:
            raise _problem(("initialParticles", "look"), "a curve over life on the initial "
                           "particles (they never die by age)", None,
                           "numbers, or curves over frames")
        every = [k for _, k in looks] + ([initial] if initial is not None else [])
        sized = any(k.size is not None or k.size_range is not None for k in every)
        over = any(k.blend == "over" for k in every)
        render = self.render
        for i, look in looks:
            if look.over_life and not self.emitters[i].mortal:
                key = next(k for k in ("size", "opacity", "intensity", "color")
                           if isinstance(getattr(look, k if k != "color" else
                                                 "color_over_life"), (OverLife, tuple)))
                raise _problem(("emitters", i, "look", key), "a curve over life on "
                               "particles that never die", None, 'a "lifetime" >= 0 on the '
                               "emitter, or a number or a curve over frames")
        if render.mode == "preview":
            return  # the preview's dots have no look
        if (sized or over) and render.method == "splat":
            which = "discs of their own sizes" if sized else '"over" compositing'
            raise _problem(("render", "method"), f"the splat draws one disc size, additive "
                           f"only; this scene's looks need {which}", render.method,
                           '"exact" or "auto"')
        if (sized, over) != (render.particle_sizes, render.over):
            object.__setattr__(self, "render", replace(render, particle_sizes=sized,
                                                        over=over))

    def _check_force_groups(self) -> None:
        """Rules among the forces of one kind (one n-body softening, one boids radius)."""
        by_kind: dict[str, list[int]] = {}
        for i, force in enumerate(self.forces):
            by_kind.setdefault(force.kernel, []).append(i)
        for indices in by_kind.values():
            group = [self.forces[i] for i in indices]
            found = group[0].kind.check(group)
            if found is not None:
                k, key, problem, expected = found
                force = group[k]
                value = next(key_.to_json(getattr(force, key_.attr))
                             for key_ in force.kind.keys if key_.json == key)
                raise _problem(("forces", indices[k], key), problem, value, expected)

    def _check_emitter_groups(self) -> None:
        """Every ``emitters`` entry names one emitter (see :data:`GROUP_DOC`), and a scene
        with groups has no more emitters than a group mask has bits."""
        if not self.uses_groups:
            return
        if len(self.emitters) > MAX_GROUP_EMITTERS:
            raise _problem(("emitters", MAX_GROUP_EMITTERS), "too many emitters for a scene "
                           "with emitter groups", len(self.emitters),
                           f"at most {MAX_GROUP_EMITTERS} emitters where a force or collider "
                           'has an "emitters" list')
        named: dict[str, list[int]] = {}
        for i, emitter in enumerate(self.emitters):
            if emitter.name is not None:
                named.setdefault(emitter.name, []).append(i)
        choices = ", ".join([f'"{INITIAL}"', *(f'"{n}"' for n in named)])
        count = len(self.emitters)
        indices = f"an index from 0 to {count - 1}" if count else "no index (no emitters)"
        for key, items in (("forces", self.forces), ("colliders", self.colliders)):
            for i, item in enumerate(items):
                for j, ref in enumerate(item.emitters or ()):
                    where = (key, i, "emitters", j)
                    if ref == INITIAL:
                        continue
                    if isinstance(ref, int):
                        if ref >= count:
                            raise _problem(where, "no emitter at this index", ref,
                                           f"one of {choices}, or {indices}")
                        continue
                    if ref not in named:
                        raise _problem(where, "unknown emitter name", ref,
                                       f"one of {choices}, or {indices}")
                    if len(named[ref]) > 1:
                        first, second = named[ref][:2]
                        raise _problem(where, f"emitters {first} and {second} share this "
                                       "name", ref, "a name only one emitter has, or an "
                                       "emitter's index")

    @property
    def uses_groups(self) -> bool:
        """Whether any force or collider acts only on some emitters' particles."""
        return any(item.emitters is not None for item in (*self.forces, *self.colliders))

    def group_mask(self, item: Force | Collider) -> int:
        """The particles ``item`` acts on as a 32-bit mask: bit 0 the initial particles,
        bit k + 1 emitter k's (every bit: no ``emitters`` list)."""
        if item.emitters is None:
            return 0xFFFFFFFF
        named = {e.name: i for i, e in enumerate(self.emitters) if e.name is not None}
        mask = 0
        for ref in item.emitters:
            if ref == INITIAL:
                mask |= 1 << group_code(-1)
            else:
                mask |= 1 << group_code(ref if isinstance(ref, int) else named[ref])
        return mask

    def forces_of(self, kernel: str) -> tuple[Force, ...]:
        return tuple(f for f in self.forces if f.kernel == kernel)

    @property
    def has_fixed_particles(self) -> bool:
        return any(p.fixed for p in self.initial_particles.particles)

    @property
    def colored(self) -> bool:
        """Whether frames have three channels: an emitter's colour, a ramp, the preview,
        a look's colour, or lights on "over" looks (particles.look.look_of agrees)."""
        looks = [k for k in (self.initial_particles.look, *(e.look for e in self.emitters))
                 if k is not None]
        return (self.render.colored or any(e.color is not None for e in self.emitters)
                or any(k.color is not None or k.color_over_life is not None for k in looks)
                or (bool(self.render.lights) and any(k.blend == "over" for k in looks)))

    @property
    def has_mortal_particles(self) -> bool:
        """Whether any particle can die: a mortal emitter's, or one a collider kills."""
        return (any(e.mortal for e in self.emitters)
                or any(c.action == "kill" for c in self.colliders))

    def to_json(self) -> dict[str, Any]:
        """The scene as a ``.psys`` document (explicit particles included)."""
        initial = self.initial_particles.to_json()
        if self.initial_particles.particles:
            initial = {"particles": [p.to_json() for p in self.initial_particles.particles]}
            if self.initial_particles.look is not None:
                initial["look"] = self.initial_particles.look.to_json()
        return {"initialParticles": initial,
                "forces": [f.to_json() for f in self.forces],
                "emitters": [e.to_json() for e in self.emitters],
                "colliders": [c.to_json() for c in self.colliders],
                "integration": self.integration.to_json(),
                "render": self.render.to_json(),
                "seed": self.seed}


_JSON_NAMES = {"initial_particles": "initialParticles", "integration": "integration",
               "render": "render"}


def field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))
