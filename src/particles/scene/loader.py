"""Read a ``.psys`` scene: parse JSON strictly, validate against the schema, build a ``System``.

Three stages, each reporting the first problem as one :class:`~particles.errors.SceneError`:

1. *Parse* (``load``/``loads``): strict JSON. NaN, Infinity, numbers that overflow a double
   and duplicate keys are rejected, because Python's ``json`` would silently accept them.
2. *Validate* (``from_dict``): the packaged JSON Schema, with the enums of kernels,
   integrators, precisions and render modes injected from :mod:`particles.scene.model`.
3. *Build*: cross-field rules the schema cannot say well, defaults from the dataclasses
   (the single source of truth for defaults) and automatic framing of the render view.
"""

from __future__ import annotations

import copy
import difflib
import functools
import json
import math
import numbers
import os
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from particles.errors import SceneError
from particles.scene import model
from particles.scene.model import (
    Boids,
    Emitter,
    ExplicitParticle,
    Falloff,
    Force,
    InitialParticles,
    Integration,
    Render,
    Softening,
    System,
    Vec3,
)

__all__ = ["TOP_LEVEL", "from_dict", "load", "loads", "schema"]

#: The ``json_path`` of errors about the document as a whole.
TOP_LEVEL = "(top level)"

#: Keys of a force that only mean something for the ``boids`` kernel.
_BOIDS_KEYS = {
    "cohesion": "cohesion",
    "separation": "separation",
    "separationRadius": "separation_radius",
    "alignment": "alignment",
}
#: Forces whose law has a softening choice.
_SOFTENED_KERNELS = ("gravity", "nbody")
#: Forces whose point is a place in the scene (wind's point is a direction, nbody/boids ignore it).
_FRAMED_FORCE_KERNELS = ("gravity", "normal")
#: Fraction of the scene's larger extent added as a margin on each side when framing.
_FRAME_MARGIN = 0.1
#: Longest rendering of a value inside a message; whole objects would drown the message.
_MAX_VALUE_CHARS = 60

PathElem = str | int
JsonPath = tuple[PathElem, ...]


# --------------------------------------------------------------------------- errors


def _format_path(path: Sequence[PathElem]) -> str:
    if not path:
        return TOP_LEVEL
    out = ""
    for elem in path:
        if isinstance(elem, int):
            out += f"[{elem}]"
        elif re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", elem):
            out += f".{elem}" if out else elem
        else:
            out += f"[{json.dumps(elem)}]"
    return out


def _format_value(value: object) -> str:
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    if len(text) > _MAX_VALUE_CHARS:
        text = text[: _MAX_VALUE_CHARS - 3] + "..."
    return text


def _json_type(value: object) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    if value is None:
        return "null"
    return f"a Python {type(value).__name__}"


def _error(
    source: str,
    path: Sequence[PathElem] | str,
    problem: str,
    *,
    value: object,
    expected: str,
    got: str | None = None,
) -> SceneError:
    """Build the one-paragraph error every failure of this module is reported as."""
    json_path = path if isinstance(path, str) else _format_path(path)
    got_text = got if got is not None else _format_value(value)
    message = f"{source}: {json_path}: {problem}: got {got_text}; expected {expected}."
    return SceneError(message, path=source, json_path=json_path, value=value, expected=expected)


# --------------------------------------------------------------------------- parsing


class _BadNumber:
    """Stands in for a number token Python would accept but a scene must not (NaN, 1e999)."""

    __slots__ = ("token",)

    def __init__(self, token: str) -> None:
        self.token = token


class _JsonObject(dict[str, Any]):
    """A parsed JSON object that had a key twice (``json`` would keep the last silently)."""

    duplicate: str


def _object_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    obj = dict(pairs)
    if len(obj) == len(pairs):
        return obj
    marked = _JsonObject(obj)
    seen: set[str] = set()
    for key, _ in pairs:
        if key in seen:
            marked.duplicate = key
            break
        seen.add(key)
    return marked


def _parse_float(token: str) -> float | _BadNumber:
    value = float(token)
    return value if math.isfinite(value) else _BadNumber(token)


_DECODER = json.JSONDecoder(
    object_pairs_hook=_object_pairs, parse_float=_parse_float, parse_constant=_BadNumber
)


def _locate(text: str, token: str) -> tuple[int, int] | None:
    """Line and column of the first ``token`` outside a JSON string."""
    pattern = re.compile(
        r'"(?:[^"\\]|\\.)*"|(?<![\w.+-])(' + re.escape(token) + r")(?![\w.])", re.DOTALL
    )
    for match in pattern.finditer(text):
        if match.group(1) is not None:
            pos = match.start(1)
            return text.count("\n", 0, pos) + 1, pos - text.rfind("\n", 0, pos)
    return None


def _parse(text: str, source: str) -> Any:
    try:
        return _DECODER.decode(text)
    except json.JSONDecodeError as exc:
        rest = exc.doc[exc.pos :].split("\n", 1)[0].strip()
        got = _format_value(rest[:30]) if rest else "the end of the file"
        raise _error(
            source,
            TOP_LEVEL,
            f"invalid JSON at line {exc.lineno}, column {exc.colno} ({exc.msg})",
            value=rest,
            got=got,
            expected="well-formed JSON (double-quoted keys and strings, commas between items,"
            " no trailing commas, no comments)",
        ) from None
    except RecursionError:
        raise _error(
            source,
            TOP_LEVEL,
            "invalid JSON (nested too deeply)",
            value=None,
            got="more nested lists or objects than Python can parse",
            expected="a scene nested a few levels deep",
        ) from None
    except ValueError:
        # int() refuses integer literals of more than ~4300 digits.
        raise _error(
            source,
            TOP_LEVEL,
            "number out of range",
            value=None,
            got="an integer literal thousands of digits long",
            expected="a number a double can hold (below 1.8e308)",
        ) from None


# --------------------------------------------------------------------------- normalising

_NOT_FINITE = "a finite number (NaN and Infinity are not JSON numbers)"


class _Located(Exception):
    """A problem found deep in the data; frames add their key while it unwinds.

    Building the path only on failure keeps the walk over large particle lists cheap.
    """

    def __init__(self, problem: str, value: object, got: str, expected: str) -> None:
        super().__init__(problem)
        self.problem, self.value, self.got, self.expected = problem, value, got, expected
        self.reversed_path: list[PathElem] = []


def _walk(node: Any, text: str | None) -> Any:
    kind = type(node)
    if kind is float:
        if math.isfinite(node):
            return node
        raise _Located("not a finite number", node, repr(node), _NOT_FINITE)
    if kind is int or kind is str or kind is bool or node is None:
        if kind is int and abs(node) > sys.float_info.max:
            raise _Located(
                "number out of range",
                node,
                _format_value(node),
                "a number a double can hold (below 1.8e308)",
            )
        return node
    if kind is list or kind is tuple:
        out_list = []
        for i, item in enumerate(node):
            try:
                out_list.append(_walk(item, text))
            except _Located as exc:
                exc.reversed_path.append(i)
                raise
        return out_list
    if isinstance(node, Mapping):
        duplicate = getattr(node, "duplicate", None)
        if duplicate is not None:
            exc = _Located(
                "duplicate key",
                duplicate,
                _format_value(duplicate),
                "each key at most once per object",
            )
            exc.reversed_path.append(duplicate)
            raise exc
        out: dict[str, Any] = {}
        for key, value in node.items():
            if type(key) is not str:
                raise _Located("key is not a string", key, repr(key), "string keys only")
            try:
                out[key] = _walk(value, text)
            except _Located as exc:
                exc.reversed_path.append(key)
                raise
        return out
    if isinstance(node, _BadNumber):
        where = _locate(text, node.token) if text is not None else None
        at = f" (line {where[0]}, column {where[1]})" if where else ""
        got = node.token if len(node.token) <= 30 else node.token[:27] + "..."
        raise _Located(f"not a finite number{at}", node.token, got, _NOT_FINITE)
    # Python callers may pass numpy scalars and other registered numeric types.
    if isinstance(node, numbers.Integral):
        return _walk(int(node), text)
    if isinstance(node, numbers.Real):
        return _walk(float(node), text)
    raise _Located(
        "not a JSON value", node, repr(node), "an object, list, string, number, boolean or null"
    )


def _normalise(data: Any, source: str, text: str | None) -> Any:
    """Plain JSON types only, every number finite; tuples from Python callers become lists."""
    try:
        return _walk(data, text)
    except _Located as exc:
        raise _error(
            source,
            exc.reversed_path[::-1],
            exc.problem,
            value=exc.value,
            got=exc.got,
            expected=exc.expected,
        ) from None


# --------------------------------------------------------------------------- schema


def _inject(node: Any) -> None:
    """Turn every ``"x-enum-from": "NAME"`` into ``"enum": list(model.NAME)``."""
    if isinstance(node, dict):
        name = node.get("x-enum-from")
        if name is not None:
            node["enum"] = list(getattr(model, name))
        for child in node.values():
            _inject(child)
    elif isinstance(node, list):
        for child in node:
            _inject(child)


@functools.cache
def _schema() -> dict[str, Any]:
    text = (resources.files("particles.scene") / "psys.schema.json").read_text(encoding="utf-8")
    loaded: dict[str, Any] = json.loads(text)
    _inject(loaded)
    return loaded


@functools.cache
def _validator() -> jsonschema.protocols.Validator:
    return jsonschema.Draft202012Validator(_schema())


@functools.cache
def _particle_validator() -> jsonschema.protocols.Validator:
    root = _schema()
    return jsonschema.Draft202012Validator(
        {"$schema": root["$schema"], "$defs": root["$defs"], "$ref": "#/$defs/explicitParticle"}
    )


def schema() -> dict[str, Any]:
    """The JSON Schema of ``.psys`` files, enums filled in from :mod:`particles.scene.model`."""
    return copy.deepcopy(_schema())


def _resolve(sub: Mapping[str, Any]) -> Mapping[str, Any]:
    ref = sub.get("$ref")
    if isinstance(ref, str) and ref.startswith("#/"):
        target: Any = _schema()
        for part in ref[2:].split("/"):
            target = target[part]
        return {**target, **{k: v for k, v in sub.items() if k != "$ref"}}
    return sub


def _bound(value: float) -> str:
    return repr(int(value)) if float(value).is_integer() and abs(value) < 1e15 else repr(value)


def _describe(sub: Mapping[str, Any] | bool) -> str:
    """Words for what a (sub)schema accepts."""
    if not isinstance(sub, Mapping):
        return "nothing here" if sub is False else "any value"
    sub = _resolve(sub)
    if "x-expected" in sub:
        return str(sub["x-expected"])
    if "enum" in sub:
        return "one of " + ", ".join(str(v) for v in sub["enum"])
    kind = sub.get("type")
    if isinstance(kind, list):
        return " or ".join(_describe({"type": k}) for k in kind)
    if kind in ("number", "integer"):
        noun = "an integer" if kind == "integer" else "a number"
        lo = sub.get("minimum")
        hi = sub.get("maximum")
        if lo is not None and hi is not None:
            return f"{noun} from {_bound(lo)} to {_bound(hi)}"
        parts = []
        if lo is not None:
            parts.append(f">= {_bound(lo)}")
        if "exclusiveMinimum" in sub:
            parts.append(f"> {_bound(sub['exclusiveMinimum'])}")
        if hi is not None:
            parts.append(f"<= {_bound(hi)}")
        if "exclusiveMaximum" in sub:
            parts.append(f"< {_bound(sub['exclusiveMaximum'])}")
        return " and ".join([f"{noun} {parts[0]}", *parts[1:]]) if parts else noun
    return {
        "object": "an object",
        "array": "a list",
        "string": "a string",
        "boolean": "true or false",
        "null": "null",
    }.get(str(kind), "a valid value")


#: Which of several errors at one place is the most useful to show first.
_KEYWORD_RANK = {"type": 0, "additionalProperties": 1, "required": 2, "enum": 3}


def _document_order(instance: Any, path: Sequence[PathElem]) -> tuple[int, ...]:
    """Sort key placing a path where it occurs in the file; absent keys go after their object."""
    key: list[int] = []
    node = instance
    for elem in path:
        if isinstance(node, dict) and isinstance(elem, str):
            keys = list(node)
            key.append(keys.index(elem) if elem in keys else len(keys))
            node = node.get(elem)
        elif isinstance(node, list) and isinstance(elem, int):
            key.append(elem)
            node = node[elem] if elem < len(node) else None
        else:
            key.append(0)
            node = None
    return tuple(key)


def _translate(
    err: jsonschema.ValidationError, source: str, prefix: JsonPath = ()
) -> list[tuple[JsonPath, SceneError]]:
    """One schema error as user-facing errors, each with the path it is really about."""
    path: JsonPath = (*prefix, *err.absolute_path)
    keyword = err.validator
    value = err.instance
    sub = err.schema

    if keyword == "additionalProperties" and isinstance(value, dict) and isinstance(sub, dict):
        allowed = list(sub.get("properties", {}))
        out = []
        for key in value:
            if key in allowed:
                continue
            close = difflib.get_close_matches(key, allowed, n=1)
            hint = f' (did you mean "{close[0]}"?)' if close else ""
            expected = (
                ("one of the keys " + ", ".join(allowed) + hint) if allowed else "no keys here"
            )
            out.append(
                (
                    (*path, key),
                    _error(source, (*path, key), "unknown key", value=key, expected=expected),
                )
            )
        return out

    if keyword == "required" and isinstance(value, dict) and isinstance(sub, dict):
        out = []
        for key in sub.get("required", []):
            if key not in value:
                expected = _describe(sub.get("properties", {}).get(key, True))
                out.append(
                    (
                        (*path, key),
                        _error(
                            source,
                            (*path, key),
                            f'missing required key "{key}"',
                            value=None,
                            got="nothing",
                            expected=expected,
                        ),
                    )
                )
        return out

    expected = _describe(sub)
    if keyword == "type":
        problem = "wrong type"
        got = f"{_format_value(value)} ({_json_type(value)})"
        return [(path, _error(source, path, problem, value=value, got=got, expected=expected))]
    if keyword in ("minimum", "exclusiveMinimum"):
        problem = "too small"
    elif keyword in ("maximum", "exclusiveMaximum"):
        problem = "too large"
    elif keyword == "enum":
        name = path[-1] if path and isinstance(path[-1], str) else "value"
        problem = f"unknown {name}"
    elif keyword == "minItems":
        problem = f"too few items ({len(value)})" if isinstance(value, list) else "too few items"
    elif keyword == "maxItems":
        problem = f"too many items ({len(value)})" if isinstance(value, list) else "too many items"
    elif keyword in ("anyOf", "oneOf", "const"):
        problem = "value not allowed"
    else:
        problem = f"invalid value ({err.message})"
    return [(path, _error(source, path, problem, value=value, expected=expected))]


_PARTICLE_KEYS = frozenset({"position", "velocity", "mass", "fixed"})


def _is_vec3(value: Any) -> bool:
    return (
        type(value) is list
        and len(value) == 3
        and all(type(x) is float or type(x) is int for x in value)
    )


def _plainly_valid_particle(item: Any) -> bool:
    """A cheap check that implies the ``explicitParticle`` schema holds (never the reverse).

    jsonschema needs ~0.15 ms per particle; files written by other tools can list
    hundreds of thousands, so only the items failing this check go through the schema.
    """
    if type(item) is not dict or not item.keys() <= _PARTICLE_KEYS:
        return False
    if not _is_vec3(item.get("position")):
        return False
    if "velocity" in item and not _is_vec3(item["velocity"]):
        return False
    mass = item.get("mass", 0)
    if not (type(mass) is float or type(mass) is int) or mass < 0:
        return False
    return "fixed" not in item or type(item["fixed"]) is bool


def _validate(data: Any, source: str) -> None:
    # Validate explicit particles apart (each one only when the cheap check is not enough),
    # putting their errors in the same document-ordered pool as the rest.
    checks: list[tuple[Any, JsonPath, jsonschema.protocols.Validator]] = [(data, (), _validator())]
    initial = data.get("initialParticles") if isinstance(data, dict) else None
    if isinstance(initial, dict) and isinstance(initial.get("particles"), list):
        particles = initial["particles"]
        prefix: JsonPath = ("initialParticles", "particles")
        checks[0] = ({**data, "initialParticles": {**initial, "particles": []}}, (), _validator())
        checks += [
            (item, (*prefix, i), _particle_validator())
            for i, item in enumerate(particles)
            if not _plainly_valid_particle(item)
        ]

    candidates: list[tuple[tuple[int, ...], int, SceneError]] = []
    for instance, prefix, validator in checks:
        for err in validator.iter_errors(instance):
            for path, scene_error in _translate(err, source, prefix):
                rank = _KEYWORD_RANK.get(str(err.validator), len(_KEYWORD_RANK))
                candidates.append((_document_order(data, path), rank, scene_error))
    if candidates:
        candidates.sort(key=lambda c: (c[0], c[1]))
        raise candidates[0][2]


# --------------------------------------------------------------------------- building


def _vec3(values: Sequence[float]) -> Vec3:
    return (float(values[0]), float(values[1]), float(values[2]))


def _point(particle: Mapping[str, Any] | None) -> Vec3:
    particle = particle or {}
    return (
        float(particle.get("x", 0.0)),
        float(particle.get("y", 0.0)),
        float(particle.get("z", 0.0)),
    )


def _kwargs(
    block: Mapping[str, Any], mapping: Mapping[str, str], convert: Callable[[Any], Any] = float
) -> dict[str, Any]:
    """Only the keys the file gives, so every default stays in the dataclass."""
    return {field: convert(block[key]) for key, field in mapping.items() if key in block}


def _build_falloff(block: Mapping[str, Any], source: str, path: JsonPath) -> Falloff:
    falloff = Falloff(**_kwargs(block, {"strength": "strength", "min": "min", "max": "max"}))
    if falloff.min > falloff.max:
        # Reported at min: against the defaults only a too-large min can break the rule
        # (a max below the default min of 0 is already a schema error), so blame min.
        raise _error(
            source,
            (*path, "min"),
            f"falloff min is greater than max ({_bound(falloff.max)})",
            value=block.get("min", falloff.min),
            expected=f"a number <= falloff max ({_bound(falloff.max)})",
        )
    return falloff


def _build_force(block: Mapping[str, Any], source: str, path: JsonPath) -> Force:
    kernel: str = block["kernel"]
    if kernel != "boids":
        for key in _BOIDS_KEYS:
            if key in block:
                raise _error(
                    source,
                    (*path, key),
                    f'key only allowed on "boids" forces, this is a "{kernel}" force',
                    value=block[key],
                    expected=f"no {key} key (or kernel boids)",
                )
    softening = block.get("softening")
    if softening is not None:
        if kernel not in _SOFTENED_KERNELS:
            raise _error(source, (*path, "softening"),
                         f'softening only applies to gravity and nbody forces, this is a "{kernel}"'
                         " force", value=softening, expected="no softening key")
        if softening.get("law", "paper") != "plummer" and "epsilon" in softening:
            raise _error(source, (*path, "softening", "epsilon"),
                         'epsilon only applies to the "plummer" law', value=softening["epsilon"],
                         expected='no epsilon, or "law": "plummer"')
    return Force(
        kernel=kernel,
        softening=Softening(**_kwargs(softening or {}, {"law": "law", "epsilon": "epsilon"},
                                      convert=lambda v: v if isinstance(v, str) else float(v))),
        **_kwargs(block, {"strength": "strength", "noise": "noise", "mass": "mass"}),
        falloff=_build_falloff(block.get("falloff", {}), source, (*path, "falloff")),
        position=_point(block.get("particle")),
        boids=Boids(**_kwargs(block, _BOIDS_KEYS)),
    )


_EMITTER_KEYS = {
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
}


def _build_emitter(block: Mapping[str, Any]) -> Emitter:
    return Emitter(**_kwargs(block, _EMITTER_KEYS), position=_point(block.get("particle")))


def _build_initial(block: Mapping[str, Any], source: str) -> InitialParticles:
    base: JsonPath = ("initialParticles",)
    if "particles" in block:
        for key in ("box", "massRange"):
            if key in block:
                raise _error(
                    source,
                    (*base, key),
                    "not allowed together with an explicit particles list",
                    value=block[key],
                    expected=f"either {key} (for count random particles) or particles, not both",
                )
        particles = tuple(
            ExplicitParticle(
                position=_vec3(p["position"]),
                **({"velocity": _vec3(p["velocity"])} if "velocity" in p else {}),
                **({"mass": float(p["mass"])} if "mass" in p else {}),
                **({"fixed": bool(p["fixed"])} if "fixed" in p else {}),
            )
            for p in block["particles"]
        )
        if "count" in block and int(block["count"]) != len(particles):
            raise _error(
                source,
                (*base, "count"),
                "count differs from the number of explicit particles",
                value=block["count"],
                expected=f"{len(particles)} (the length of particles) or no count key",
            )
        return InitialParticles(count=len(particles), particles=particles)

    kwargs: dict[str, Any] = {}
    if "count" in block:
        kwargs["count"] = int(block["count"])
    if "box" in block:
        lo, hi = _vec3(block["box"]["min"]), _vec3(block["box"]["max"])
        for axis in range(3):
            if lo[axis] > hi[axis]:
                raise _error(
                    source,
                    (*base, "box", "min", axis),
                    f"box min is greater than box max ({_bound(hi[axis])}) on axis {'xyz'[axis]}",
                    value=block["box"]["min"][axis],
                    expected=f"a number <= box max ({_bound(hi[axis])})",
                )
        kwargs["box_min"], kwargs["box_max"] = lo, hi
    if "massRange" in block:
        lo_mass, hi_mass = (float(v) for v in block["massRange"])
        if lo_mass > hi_mass:
            raise _error(
                source,
                (*base, "massRange", 0),
                f"massRange low end is greater than its high end ({_bound(hi_mass)})",
                value=block["massRange"][0],
                expected=f"a number <= {_bound(hi_mass)}",
            )
        kwargs["mass_range"] = (lo_mass, hi_mass)
    return InitialParticles(**kwargs)


def _frame_points(
    initial: InitialParticles, forces: Iterable[Force], emitters: Iterable[Emitter]
) -> list[tuple[float, float]]:
    points = [(p.position[0], p.position[1]) for p in initial.particles]
    if not initial.particles and initial.count > 0:
        points += [initial.box_min[:2], initial.box_max[:2]]
    points += [f.position[:2] for f in forces if f.kernel in _FRAMED_FORCE_KERNELS]
    points += [e.position[:2] for e in emitters]
    return points or [(0.0, 0.0), (1.0, 1.0)]


def _build_render(block: Mapping[str, Any], points: Sequence[tuple[float, float]]) -> Render:
    kwargs: dict[str, Any] = _kwargs(block, {"epsilon": "epsilon", "exposure": "exposure"})
    if "mode" in block:
        kwargs["mode"] = block["mode"]
    if "method" in block:
        kwargs["method"] = block["method"]
    if "resolution" in block:
        kwargs["resolution"] = (int(block["resolution"][0]), int(block["resolution"][1]))
    render = Render(**kwargs)

    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    pad = _FRAME_MARGIN * max(max(xs) - min(xs), max(ys) - min(ys)) + render.epsilon
    x0, x1, y0, y1 = min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad

    if "center" in block:
        center = (float(block["center"][0]), float(block["center"][1]))
    else:
        center = ((x0 + x1) / 2.0, (y0 + y1) / 2.0)
    if "width" in block:
        width = float(block["width"])
    else:
        # Half-extents measured from the (possibly user-given) centre, so the padded box
        # fits even when the user moved the centre; height in scene units is width * h / w.
        half_w = max(center[0] - x0, x1 - center[0])
        half_h = max(center[1] - y0, y1 - center[1])
        w_px, h_px = render.resolution
        width = max(2.0 * half_w, 2.0 * half_h * w_px / h_px)
    return Render(**{**kwargs, "center": center, "width": width})


def _build(data: Mapping[str, Any], source: str) -> System:
    initial = _build_initial(data.get("initialParticles", {}), source)
    forces = tuple(
        _build_force(block, source, ("forces", i)) for i, block in enumerate(data.get("forces", []))
    )
    emitters = tuple(_build_emitter(block) for block in data.get("emitters", []))
    integration_block = data.get("integration", {})
    integration = Integration(
        **_kwargs(integration_block, {"kernel": "kernel", "precision": "precision"}, str),
        **_kwargs(integration_block, {"timestep": "timestep"}),
        **_kwargs(integration_block, {"substeps": "substeps"}, int),
    )
    render = _build_render(data.get("render", {}), _frame_points(initial, forces, emitters))
    return System(
        initial_particles=initial,
        forces=forces,
        emitters=emitters,
        integration=integration,
        render=render,
        **({"seed": int(data["seed"])} if "seed" in data else {}),
    )


# --------------------------------------------------------------------------- public API


def _from_parsed(data: Any, source: str, text: str | None) -> System:
    plain = _normalise(data, source, text)
    _validate(plain, source)
    return _build(plain, source)


def from_dict(data: dict[str, Any], source: str | None = None) -> System:
    """Validate an already-parsed scene (camelCase keys, as in the file) and build it.

    ``source`` names the scene in error messages (``"<dict>"`` when omitted). Tuples are
    accepted where the file has lists. Raises :class:`SceneError` on any problem.
    """
    return _from_parsed(data, source if source is not None else "<dict>", None)


def loads(text: str, source: str = "<string>") -> System:
    """Parse ``.psys`` JSON text and build it; ``source`` names it in error messages."""
    if not isinstance(text, str):
        raise _error(
            source,
            TOP_LEVEL,
            "not text",
            value=text,
            got=_json_type(text),
            expected="a str of JSON text",
        )
    return _from_parsed(_parse(text, source), source, text)


def load(path: str | os.PathLike[str]) -> System:
    """Read a ``.psys`` file; the returned ``System.source`` is its path."""
    file = Path(path)
    source = str(path)
    try:
        raw = file.read_bytes()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise _error(
            source,
            TOP_LEVEL,
            f"cannot read the file ({reason})",
            value=source,
            got=_format_value(source),
            expected="an existing, readable .psys file",
        ) from None
    try:
        # utf-8-sig: editors on Windows like to prepend a byte-order mark.
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise _error(
            source,
            TOP_LEVEL,
            f"not UTF-8 text (byte {exc.start} on line {line})",
            value=raw[exc.start : exc.end],
            got=repr(raw[exc.start : exc.end]),
            expected="a UTF-8 encoded JSON file",
        ) from None
    return replace(loads(text, source), source=file)
