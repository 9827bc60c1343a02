"""Keys more than one force kind takes, each declared once."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from particles.forces.kind import Key
from particles.scene.curves import Curve, number_from_json, number_to_json
from particles.scene.model import Falloff, Softening, Vec3


def _point_from_json(block: Mapping[str, Any] | None) -> Vec3:
    block = block or {}
    return tuple(number_from_json(block.get(axis, 0.0), (axis,))  # type: ignore
                 for axis in "xyz")


def _point_to_json(point: Vec3) -> dict[str, Any]:
    return {"x": number_to_json(point[0]), "y": number_to_json(point[1]),
            "z": number_to_json(point[2])}


STRENGTH = Key("strength", "strength", {"type": "number", "default": 1}, 1.0,
               doc="scale of the acceleration; negative reverses the force")

NOISE = Key("noise", "noise", {"type": "number", "minimum": 0, "default": 0}, 0.0,
            doc="scales the strength by 1 + noise * u per particle and step, u uniform in "
                "[-1, 1) from a counter-based hash of the seed")

#: The original program writes ``"noise": 0.0`` on every force, pairwise ones included;
#: those take no noise, so 0 is the only value they accept.
NO_NOISE = Key("noise", "noise",
               {"type": "number", "const": 0, "default": 0,
                "x-expected": "0 (this kernel takes no noise; the key is accepted because the "
                              "original program writes it)"},
               0.0, doc="accepted as 0 only (the original program writes it)")

PARTICLE = Key("particle", "position", {"$ref": "#/$defs/point"}, (0.0, 0.0, 0.0),
               from_json=_point_from_json, to_json=_point_to_json,
               doc="the force's point c (x, y, z)")

#: Pairwise kinds have no point; the original program writes one anyway (ignored).
IGNORED_PARTICLE = Key("particle", "position", {"$ref": "#/$defs/point"}, (0.0, 0.0, 0.0),
                       from_json=_point_from_json, to_json=_point_to_json,
                       doc="accepted and ignored (the original program writes it)")

FALLOFF = Key("falloff", "falloff", {"$ref": "#/$defs/falloff"}, Falloff(),
              from_json=lambda block: Falloff.from_json(block or {}),
              to_json=lambda falloff: falloff.to_json(),
              doc="F = 1 / (d + 1)^strength where min <= d <= max, else 0; d per shape")

SOFTENING = Key("softening", "softening", {"$ref": "#/$defs/softening"}, Softening(),
                from_json=lambda block: Softening.from_json(block or {}),
                to_json=lambda softening: softening.to_json(),
                doc='"paper": 1/(d+1)^2; "plummer": r/(d^2+epsilon^2)^(3/2)')


def _vec3_from_json(values) -> Vec3:
    return tuple(number_from_json(x, (i,)) for i, x in enumerate(values[:3]))  # type: ignore


def _nonzero(vector) -> tuple[str, str] | None:
    if any(isinstance(x, Curve) for x in vector):
        return None  # animated: a zero at some frame turns the axis' effects off there
    if all(float(x) == 0.0 for x in vector):
        return ("a zero axis has no direction", "a nonzero vector [x, y, z]")
    return None


#: The force's axis â (normalised when packed): vortex's swirl axis, and the axis of the
#: tube and plane falloff shapes of every point force.
AXIS = Key("axis", "axis", {"$ref": "#/$defs/axis", "default": [0, 0, 1]}, (0.0, 0.0, 1.0),
           from_json=_vec3_from_json, to_json=number_to_json, check=_nonzero,
           doc="the force's axis (normalised): vortex's, and the tube and plane falloffs'")

#: Every point force has these (the header of its record in the parameter buffer).
POINT_KEYS = (STRENGTH, NOISE, PARTICLE, AXIS, FALLOFF)
