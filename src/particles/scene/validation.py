"""Checking scene values against the JSON Schema, and wording what is wrong.

Shared by the loader (a whole ``.psys`` document) and the scene model (one object built
in Python, :mod:`particles.scene.model`), so that a scene changed from Python gets the
same checks and the same one-paragraph errors as a file:

    ``<file>: <json path>: <problem>: got <value>; expected <what would do>.``

Errors found inside one object carry their path relative to it
(:attr:`SceneError.path_elements`); :meth:`SceneError.at` re-issues them at the object's
place in the whole file.
"""

from __future__ import annotations

import difflib
import json
import math
import numbers
import re
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import jsonschema

from particles.errors import TOP_LEVEL, SceneError
from particles.messages import shown

#: Longest rendering of a value inside a message; whole objects would drown the message.
MAX_VALUE_CHARS = 60

PathElem = str | int
JsonPath = tuple[PathElem, ...]

#: Which of several errors at one place is the most useful to show first.
_KEYWORD_RANK = {"type": 0, "additionalProperties": 1, "required": 2, "enum": 3}
_NOT_FINITE = "a finite number (NaN and Infinity are not JSON numbers)"


# --------------------------------------------------------------------------- wording


def format_path(path: Sequence[PathElem]) -> str:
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


def format_value(value: object) -> str:
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    if len(text) > MAX_VALUE_CHARS:
        text = text[: MAX_VALUE_CHARS - 3] + "..."
    return text


def json_type(value: object) -> str:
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


def bound(value: float) -> str:
    """A number as a message shows it: 2 rather than 2.0, full precision otherwise."""
    return repr(int(value)) if float(value).is_integer() and abs(value) < 1e15 else repr(value)


def scene_error(
    source: str | None,
    path: Sequence[PathElem] | str,
    problem: str,
    *,
    value: object,
    expected: str,
    got: str | None = None,
) -> SceneError:
    """The one-paragraph error every scene problem is reported as.

    ``source`` names the file (None: an object built in Python, which has no file)."""
    json_path = path if isinstance(path, str) else format_path(path)
    got_text = got if got is not None else format_value(value)
    where = f"{shown(source)}: " if source is not None else ""
    message = f"{where}{json_path}: {problem}: got {got_text}; expected {expected}."
    return SceneError(message, path=source, json_path=json_path, value=value, expected=expected,
                      problem=problem, got=got,
                      path_elements=None if isinstance(path, str) else tuple(path))


def relocate(error: SceneError, source: str | None, prefix: tuple[str | int, ...]
             ) -> SceneError:
    """``error`` as found in ``source``, inside the object at ``prefix``. Errors without
    their parts (built by hand) come back unchanged."""
    if error.problem is None or error.path_elements is None:
        return error
    return scene_error(source, (*prefix, *error.path_elements), error.problem,
                       value=error.value, expected=error.expected or "", got=error.got)


# --------------------------------------------------------------------------- plain JSON


class _Located(Exception):
    """A problem found deep in the data; frames add their key while it unwinds.

    Building the path only on failure keeps the walk over large particle lists cheap.
    """

    def __init__(self, problem: str, value: object, got: str, expected: str) -> None:
        super().__init__(problem)
        self.problem, self.value, self.got, self.expected = problem, value, got, expected
        self.reversed_path: list[PathElem] = []


class BadNumber:
    """Stands in for a number token Python would accept but a scene must not (NaN, 1e999)."""

    __slots__ = ("token",)

    def __init__(self, token: str) -> None:
        self.token = token


class TinyNumber(BadNumber):
    """A nonzero number token a double cannot hold, which Python would read as 0 (1e-400)."""

    __slots__ = ()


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


def _walk(node: Any, text: str | None) -> Any:
    kind = type(node)
    if kind is float:
        if math.isfinite(node):
            return node
        raise _Located("not a finite number", node, repr(node), _NOT_FINITE)
    if kind is int or kind is str or kind is bool or node is None:
        if kind is int and abs(node) > sys.float_info.max:
            raise _Located("number out of range", node, format_value(node),
                           "a number a double can hold (below 1.8e308)")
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
            exc = _Located("duplicate key", duplicate, format_value(duplicate),
                           "each key at most once per object")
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
    if isinstance(node, BadNumber):
        where = _locate(text, node.token) if text is not None else None
        at = f" (line {where[0]}, column {where[1]})" if where else ""
        got = node.token if len(node.token) <= 30 else node.token[:27] + "..."
        if isinstance(node, TinyNumber):
            raise _Located(f"a nonzero number too small for a double{at}", node.token, got,
                           "0, or a magnitude of at least 2.2e-308 (it would be read as 0)")
        raise _Located(f"not a finite number{at}", node.token, got, _NOT_FINITE)
    # Python callers may pass numpy scalars and other registered numeric types.
    if isinstance(node, numbers.Integral):
        return _walk(int(node), text)
    if isinstance(node, numbers.Real):
        return _walk(float(node), text)
    raise _Located(
        "not a JSON value", node, repr(node), "an object, list, string, number, boolean or null"
    )


def normalise(data: Any, source: str | None, text: str | None = None,
              prefix: JsonPath = ()) -> Any:
    """Plain JSON types only, every number finite; tuples from Python callers become lists."""
    try:
        return _walk(data, text)
    except _Located as exc:
        raise scene_error(source, (*prefix, *exc.reversed_path[::-1]), exc.problem,
                          value=exc.value, got=exc.got, expected=exc.expected) from None


# --------------------------------------------------------------------------- schema errors


def _resolve(sub: Mapping[str, Any], root: Mapping[str, Any]) -> Mapping[str, Any]:
    ref = sub.get("$ref")
    if isinstance(ref, str) and ref.startswith("#/"):
        target: Any = root
        for part in ref[2:].split("/"):
            target = target[part]
        return {**target, **{k: v for k, v in sub.items() if k != "$ref"}}
    return sub


def describe(sub: Mapping[str, Any] | bool, root: Mapping[str, Any]) -> str:
    """Words for what a (sub)schema accepts."""
    if not isinstance(sub, Mapping):
        return "nothing here" if sub is False else "any value"
    sub = _resolve(sub, root)
    if "x-expected" in sub:
        return str(sub["x-expected"])
    if "enum" in sub:
        return "one of " + ", ".join(str(v) for v in sub["enum"])
    kind = sub.get("type")
    if isinstance(kind, list):
        return " or ".join(describe({"type": k}, root) for k in kind)
    if kind in ("number", "integer"):
        noun = "an integer" if kind == "integer" else "a number"
        lo = sub.get("minimum")
        hi = sub.get("maximum")
        if lo is not None and hi is not None:
            return f"{noun} from {bound(lo)} to {bound(hi)}"
        parts = []
        if lo is not None:
            parts.append(f">= {bound(lo)}")
        if "exclusiveMinimum" in sub:
            parts.append(f"> {bound(sub['exclusiveMinimum'])}")
        if hi is not None:
            parts.append(f"<= {bound(hi)}")
        if "exclusiveMaximum" in sub:
            parts.append(f"< {bound(sub['exclusiveMaximum'])}")
        return " and ".join([f"{noun} {parts[0]}", *parts[1:]]) if parts else noun
    return {
        "object": "an object",
        "array": "a list",
        "string": "a string",
        "boolean": "true or false",
        "null": "null",
    }.get(str(kind), "a valid value")


def _kinds_text(kinds: Sequence[str]) -> str:
    quoted = [f'"{k}"' for k in kinds]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " and " + quoted[-1]


def _unknown_key(source: str | None, path: JsonPath, key: str, sub: Mapping[str, Any]
                 ) -> SceneError:
    allowed = list(sub.get("properties", {}))
    kind = sub.get("x-force-kind")
    if kind is not None:
        # A force's keys depend on its kernel: say which kernels take the key.
        from particles.forces import kinds_with_key

        owners = [k for k in kinds_with_key(key) if k != kind]
        if owners:
            return scene_error(
                source, (*path, key),
                f'key only allowed on {_kinds_text(owners)} forces, this is a "{kind}" force',
                value=key, expected=f"one of the keys {', '.join(allowed)} (or another kernel)")
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f' (did you mean "{close[0]}"?)' if close else ""
    expected = ("one of the keys " + ", ".join(allowed) + hint) if allowed else "no keys here"
    if kind is not None:
        return scene_error(source, (*path, key), f'unknown key for a "{kind}" force',
                           value=key, expected=expected)
    return scene_error(source, (*path, key), "unknown key", value=key, expected=expected)


def _translate(err: jsonschema.ValidationError, source: str | None, root: Mapping[str, Any],
               prefix: JsonPath = ()) -> list[tuple[JsonPath, SceneError]]:
    """One schema error as user-facing errors, each with the path it is really about."""
    path: JsonPath = (*prefix, *err.absolute_path)
    keyword = err.validator
    value = err.instance
    sub = err.schema

    if keyword == "additionalProperties" and isinstance(value, dict) and isinstance(sub, dict):
        allowed = sub.get("properties", {})
        return [((*path, key), _unknown_key(source, path, key, sub))
                for key in value if key not in allowed]

    if keyword == "required" and isinstance(value, dict) and isinstance(sub, dict):
        out = []
        for key in sub.get("required", []):
            if key not in value:
                expected = describe(sub.get("properties", {}).get(key, True), root)
                out.append(((*path, key), scene_error(
                    source, (*path, key), f'missing required key "{key}"', value=None,
                    got="nothing", expected=expected)))
        return out

    expected = describe(sub, root)
    if keyword == "type":
        if isinstance(sub, Mapping) and sub.get("x-or-curve"):
            from particles.scene.schema import CURVE_WORDS

            expected = f"{expected}, or {CURVE_WORDS}"
        got = f"{format_value(value)} ({json_type(value)})"
        return [(path, scene_error(source, path, "wrong type", value=value, got=got,
                                   expected=expected))]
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
    return [(path, scene_error(source, path, problem, value=value, expected=expected))]


def document_order(instance: Any, path: Sequence[PathElem]) -> tuple[int, ...]:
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


def first_error(
    checks: Sequence[tuple[Any, JsonPath, jsonschema.protocols.Validator]],
    document: Any,
    source: str | None,
    root: Mapping[str, Any],
) -> SceneError | None:
    """The first problem, in file order, of ``(instance, path prefix, validator)`` checks."""
    candidates: list[tuple[tuple[int, ...], int, SceneError]] = []
    for instance, prefix, validator in checks:
        for err in validator.iter_errors(instance):
            for path, error in _translate(err, source, root, prefix):
                rank = _KEYWORD_RANK.get(str(err.validator), len(_KEYWORD_RANK))
                candidates.append((document_order(document, path), rank, error))
    if not candidates:
        return None
    candidates.sort(key=lambda c: (c[0], c[1]))
    return candidates[0][2]


def check_object(instance: Any, definition: str, source: str | None = None) -> None:
    """Raise the first problem of one scene object (its JSON form) against ``$defs``.

    ``definition`` names the object's definition in the schema (``emitter``,
    ``force``...). Non-finite numbers are refused first, as the loader does."""
    from particles.scene.schema import definition_validator

    plain = normalise(instance, source)
    checker = definition_validator(definition)
    error = first_error([(plain, (), checker)], plain, source, checker.schema)
    if error is not None:
        raise error


def curve_bounds(instance: Any, definition: str) -> dict[int, tuple]:
    """For each curve in a scene object's (valid) JSON form, the bounds of the number it
    stands for, by the curve's ``id``: each curve is put back as a string, and the
    schema's complaint about it is the number's own schema."""
    from particles.scene.curves import CurveJson, bounds_of
    from particles.scene.schema import definition_validator

    found: dict[tuple, Any] = {}

    def strip(node: Any, path: tuple) -> Any:
        if isinstance(node, CurveJson):
            found[path] = node.curve
            return None  # neither a number nor a curve: the number's schema complains
        if isinstance(node, Mapping):
            return {k: strip(v, (*path, k)) for k, v in node.items()}
        if isinstance(node, (list, tuple)):
            return [strip(v, (*path, i)) for i, v in enumerate(node)]
        return node

    stripped = strip(instance, ())
    if not found:
        return {}
    out: dict[int, tuple] = {}
    for err in definition_validator(definition).iter_errors(normalise(stripped, None)):
        path = tuple(err.absolute_path)
        if path in found and err.validator == "type" and isinstance(err.schema, Mapping):
            curve = found[path]
            bounds = bounds_of(err.schema)
            if id(curve) in out:  # one curve in two places: the tighter limits of both
                bounds = _tighter(out[id(curve)], bounds)
            out[id(curve)] = bounds
    return out


def _tighter(a: tuple, b: tuple) -> tuple:
    lo = max((x for x in (a[0], b[0]) if x is not None), default=None)
    hi = min((x for x in (a[1], b[1]) if x is not None), default=None)
    return (lo, hi, (a[2] and a[0] == lo) or (b[2] and b[0] == lo),
            (a[3] and a[1] == hi) or (b[3] and b[1] == hi))


# --------------------------------------------------------------------------- particles

_PARTICLE_KEYS = frozenset({"position", "velocity", "mass", "fixed"})


def _is_finite_number(x: Any) -> bool:
    return (type(x) is float or type(x) is int) and math.isfinite(x)


def _is_vec3(value: Any) -> bool:
    return (type(value) is list and len(value) == 3
            and all(_is_finite_number(x) for x in value))


def plainly_valid_particle(item: Any) -> bool:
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
    if not _is_finite_number(mass) or mass < 0:
        return False
    return "fixed" not in item or type(item["fixed"]) is bool
