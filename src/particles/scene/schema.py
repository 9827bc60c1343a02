"""The JSON Schema of ``.psys`` files: the packaged file plus what the registries declare.

``psys.schema.json`` holds everything that is not a list of kinds. The lists come from
their registries (``"x-enum-from"`` names one of :data:`ENUM_SOURCES`), and the
``force`` definition is generated from :mod:`particles.forces`: one ``force-<kind>``
definition per kind with exactly that kind's keys, chosen by ``kernel``. So a new force
kind, integrator or render mode changes the schema without touching this file.

A number marked ``"x-animatable": true`` (and every plain number key of a force kind)
may be a curve instead (with ``"x-over-life": true`` also ``{"overLife": curve}``, a
look's number over each particle's life) (:mod:`particles.scene.curves`):
:func:`_animate` turns it into "a curve if it is an object, else the number", the
curve's key values held to the number's own rules, so a bad key value is reported at its place
(``emitters[0].birthRate.keys[2][1]``).
"""

from __future__ import annotations

import copy
import functools
import json
from collections.abc import Callable
from importlib import resources
from typing import Any

import jsonschema

from particles.integrators import INTEGRATORS


def _force_kernels() -> tuple[str, ...]:
    from particles.forces import kinds

    return tuple(kinds())


def _integrators() -> tuple[str, ...]:

    return tuple(INTEGRATORS)


def _render_modes() -> tuple[str, ...]:
    from particles.scene.modes import MODES

    return tuple(MODES)


def _model(name: str) -> Callable[[], tuple[str, ...]]:
    def get() -> tuple[str, ...]:
        from particles.scene import model

        return tuple(getattr(model, name))

    return get


#: Where each ``x-enum-from`` list comes from.
ENUM_SOURCES: dict[str, Callable[[], tuple[str, ...]]] = {
    "FORCE_KERNELS": _force_kernels,
    "INTEGRATORS": _integrators,
    "RENDER_MODES": _render_modes,
    "PRECISIONS": _model("PRECISIONS"),
    "SOFTENING_LAWS": _model("SOFTENING_LAWS"),
    "FALLOFF_SHAPES": _model("FALLOFF_SHAPES"),
    "RENDER_METHODS": _model("RENDER_METHODS"),
    "EMITTER_SHAPES": _model("EMITTER_SHAPES"),
    "COLOR_ATTRIBUTES": _model("COLOR_ATTRIBUTES"),
    "CAMERA_PROJECTIONS": _model("CAMERA_PROJECTIONS"),
    "BLENDS": _model("BLENDS"),
    "LIGHT_KINDS": _model("LIGHT_KINDS"),
    "TONEMAPS": lambda: __import__("particles.render.tonemap", fromlist=["TONEMAPS"]).TONEMAPS,
    "INTERPOLATIONS": lambda: __import__("particles.scene.curves",
                                         fromlist=["INTERPOLATIONS"]).INTERPOLATIONS,
}

#: What a curve is, in words (error messages).
CURVE_WORDS = 'a curve {"keys": [[frame, value], ...]}'


def curve_schema(value: dict[str, Any]) -> dict[str, Any]:
    """The schema of a curve standing for a number of schema ``value``: inline keys (each
    value checked as ``value``), or ``{"curve": "file.json"}`` (resolved by the loader)."""
    frame = {"type": "number", "x-expected": "a frame (a number)"}
    handle = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
              "x-expected": "a handle [frame, value]"}
    key_object = {"type": "object", "additionalProperties": False,
                  "required": ["frame", "value"],
                  "properties": {"frame": frame, "value": value, "left": handle,
                                 "right": handle}}
    key_pair = {"type": "array", "prefixItems": [frame, value], "minItems": 2, "maxItems": 2,
                "x-expected": "a key [frame, value]"}
    inline = {
        "type": "object",
        "additionalProperties": False,
        "required": ["keys"],
        "properties": {
            "keys": {"type": "array", "minItems": 1,
                     "items": {"if": {"type": "object"}, "then": key_object,
                               "else": key_pair},
                     "x-expected": "a list of at least one key [frame, value]"},
            "interpolation": {"type": "string", "x-enum-from": "INTERPOLATIONS",
                              "default": "linear"},
        },
        "x-expected": CURVE_WORDS,
    }
    file = {"type": "object", "additionalProperties": False, "required": ["curve"],
            "properties": {"curve": {"type": "string",
                                     "x-expected": "the path of a curve file, relative to "
                                                   "the scene's folder"}}}
    return {"if": {"type": "object", "required": ["curve"]}, "then": file, "else": inline}


def _animate(node: Any) -> Any:
    """Every ``"x-animatable": true`` number of ``node`` as "a curve, or the number"."""
    if isinstance(node, list):
        return [_animate(child) for child in node]
    if not isinstance(node, dict):
        return node
    node = {key: _animate(value) for key, value in node.items()}
    over_life = node.pop("x-over-life", False)
    if not node.pop("x-animatable", False):
        return node
    outer = {k: node.pop(k) for k in ("description", "default") if k in node}
    number = {**node, "x-or-curve": True}
    animated = {"if": {"type": "object"}, "then": curve_schema(node), "else": number}
    if not over_life:
        return {**outer, **animated}
    # A look's number may also follow each particle's life: {"overLife": curve}.
    life = {"type": "object", "additionalProperties": False, "required": ["overLife"],
            "properties": {"overLife": curve_schema(node)},
            "x-expected": '{"overLife": a curve over the normalised age}'}
    return {**outer, "if": {"type": "object", "required": ["overLife"]}, "then": life,
            "else": animated}


def _inject(node: Any) -> None:
    """Turn every ``"x-enum-from": "NAME"`` into ``"enum": [...]`` from its registry."""
    if isinstance(node, dict):
        name = node.get("x-enum-from")
        if name is not None:
            node["enum"] = list(ENUM_SOURCES[name]())
        for child in node.values():
            _inject(child)
    elif isinstance(node, list):
        for child in node:
            _inject(child)


def _all_force_keys() -> list[str]:
    from particles.forces import kinds

    keys = ["kernel"]
    for kind in kinds().values():
        keys += [k.json for k in kind.keys if k.json not in keys]
    return [*keys, "emitters"]


def _force_definitions() -> dict[str, Any]:
    from particles.forces import kinds

    defs: dict[str, Any] = {
        "force": {
            "type": "object",
            "x-expected": "a force object",
            "required": ["kernel"],
            "properties": {"kernel": {"type": "string", "x-enum-from": "FORCE_KERNELS"}},
            "allOf": [
                {"if": {"required": ["kernel"], "properties": {"kernel": {"const": name}}},
                 "then": {"$ref": f"#/$defs/force-{name}"}}
                for name in kinds()
            ] + [
                # Without a kernel, a key no kind takes is still reported (it may be the
                # misspelt kernel: "kernal").
                {"if": {"not": {"required": ["kernel"]}},
                 "then": {"properties": {key: True for key in _all_force_keys()},
                          "additionalProperties": False}}
            ],
        }
    }
    for name, kind in kinds().items():
        defs[f"force-{name}"] = kind.schema()
    return defs


@functools.cache
def _static_root() -> dict[str, Any]:
    """The packaged file with its lists filled in: every definition but the forces'.

    Kept apart so that checking a falloff or an emitter never needs the force registry
    (whose modules build such objects when they are imported)."""
    text = (resources.files("particles.scene") / "psys.schema.json").read_text(encoding="utf-8")
    loaded: dict[str, Any] = json.loads(text)
    loaded["$defs"].update(_collider_definitions())
    loaded = _animate(loaded)
    _inject(loaded)
    return loaded


@functools.cache
def schema_root() -> dict[str, Any]:
    """The whole schema (cached; never modify it: :func:`schema` returns copies)."""
    root = copy.deepcopy(_static_root())
    forces = _animate(_force_definitions())
    _inject(forces)
    root["$defs"].update(forces)
    return root


def _collider_definitions() -> dict[str, Any]:
    from particles.colliders import schema_definitions

    return schema_definitions()


@functools.cache
def validator() -> jsonschema.protocols.Validator:
    return jsonschema.Draft202012Validator(schema_root())


@functools.cache
def definition_validator(name: str) -> jsonschema.protocols.Validator:
    """A validator of ``$defs/<name>`` alone (one scene object)."""
    root = schema_root() if name == "force" or name.startswith("force-") else _static_root()
    return jsonschema.Draft202012Validator(
        {"$schema": root["$schema"], "$defs": root["$defs"], "$ref": f"#/$defs/{name}"})


def schema() -> dict[str, Any]:
    """The JSON Schema of ``.psys`` files, with every registry's list filled in."""
    return copy.deepcopy(schema_root())


def clear_caches() -> None:
    """Rebuild the schema on next use (after a registry changed)."""
    _static_root.cache_clear()
    schema_root.cache_clear()
    validator.cache_clear()
    definition_validator.cache_clear()
