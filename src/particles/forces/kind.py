"""What a force kind declares: its keys, its role, its kernel and its NumPy reference.

Everything else about forces is derived from these declarations (see
:mod:`particles.forces`): the force part of the JSON Schema, the loader's per-kind
checks, the parameter packing (:mod:`particles.params`), the defines that compile a
kind in, the plan and the parametrised tests.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from particles.scene.model import Force

Define = str | int | float | bool | None

#: A point force's acceleration on each particle: f(pos, vel, force) -> (n, 3), float64,
#: strength included, noise off.
PointAccel = Callable[["np.ndarray", "np.ndarray", "Force"], "np.ndarray"]
#: A pair force's acceleration: f(pos, vel, mass, force) -> (n, 3) over every pair.
PairAccel = Callable[["np.ndarray", "np.ndarray", "np.ndarray", "Force"], "np.ndarray"]
#: The potential energy of the particles under one force: f(pos, mass, force) -> float.
PotentialEnergy = Callable[["np.ndarray", "np.ndarray", "Force"], float]

POINT = "point"
PAIR = "pair"


def _number_from_json(value: Any) -> Any:
    from particles.scene.curves import number_from_json

    return number_from_json(value)


def _number_to_json(value: Any) -> Any:
    from particles.scene.curves import number_to_json

    return number_to_json(value)


@dataclass(frozen=True)
class Key:
    """One key of a force in a ``.psys`` file.

    ``json`` is its name in the file, ``attr`` the attribute of
    :class:`particles.scene.model.Force` that holds it, ``schema`` its JSON Schema
    (with ``"default"``), ``default`` its Python value when absent, and
    ``from_json``/``to_json`` convert between the two forms."""

    json: str
    attr: str
    schema: Mapping[str, Any]
    default: Any
    #: A number or, for an object, a curve (particles.scene.curves).
    from_json: Callable[[Any], Any] = field(default=lambda value: _number_from_json(value))
    to_json: Callable[[Any], Any] = field(default=lambda value: _number_to_json(value))
    doc: str = ""
    #: A rule the schema cannot say: f(value) -> (problem, expected), or None when fine.
    check: Callable[[Any], tuple[str, str] | None] | None = None


@dataclass(frozen=True)
class ForceKind:
    """One kind of force (the ``kernel`` of a ``forces[i]`` entry).

    - ``role``: :data:`POINT` (each particle feels it on its own: its ``.cl`` file
      defines ``<name>_accel(p, v, f, time, seed)``, summed by ``kernels/forces.h``) or
      :data:`PAIR`
      (every pair of particles, summed by ``kernels/pairwise.cl`` beforehand).
    - ``keys``: every key the kind takes; any other is an error at its JSON path.
    - ``params``: the kind's own numbers, packed after the common header of every point
      force (point, strength, noise; see :mod:`particles.params`), in the order of
      ``param_names``, which its ``.cl`` file names ``<NAME>_<PARAM>``. Pair kinds pack
      one record for all their forces of a scene (``params`` gets them all).
    - ``defines``: structure (integer exponents, laws) as ``-D`` defines, from the
      scene's forces of this kind; numbers never go here.
    - ``check``: a problem among the scene's forces of this kind together, as
      (index in the group, file key, problem, expected), or None.
    - ``accel``, ``potential_energy``: the NumPy references (``potential_energy`` None
      for a force with no potential).
    - ``samples``: forces of the kind with random numbers, one per variant (law,
      falloff...), on which the tests compare the kernel with ``accel``.
    """

    name: str
    summary: str
    role: str
    keys: tuple[Key, ...]
    source: str
    accel: Callable[..., Any]
    params: Callable[..., Sequence[float]]
    param_names: tuple[str, ...]
    potential_energy: PotentialEnergy | None = None
    needs_velocity: bool = False
    #: Whether the acceleration depends on the time and the seed (``accel`` then takes
    #: ``time=`` and ``seed=`` keywords too).
    needs_time: bool = False
    defines: Callable[[Sequence[Force]], Mapping[str, Define]] = field(
        default=lambda forces: {})
    check: Callable[[Sequence[Force]], tuple[int, str, str, str] | None] = field(
        default=lambda forces: None)
    #: Whether the kind's neighbours come from the neighbour grid (kernels/grid.cl,
    #: particles.engine.grid) rather than all pairs, for the scene's forces of the kind:
    #: f(forces) -> bool. The grid's program, launches and memory follow from it.
    needs_neighbour_grid: Callable[[Sequence[Force]], bool] = field(
        default=lambda forces: False)
    #: Whether the force's point is a place in the scene (framing looks at it).
    has_place: bool = False
    #: Representative forces of this kind with random numbers, by variant name, for the
    #: parametrised tests (every law, falloff and option the kind has): f(rng) -> dict.
    samples: Callable[[np.random.Generator], dict[str, Force]] = field(
        default=lambda rng: {})

    @property
    def is_point(self) -> bool:
        return self.role == POINT

    @property
    def macro(self) -> str:
        """The kind's name in ``-D`` defines: ``GRAVITY``."""
        return self.name.upper().replace("-", "_")

    def key(self, json_name: str) -> Key | None:
        return next((k for k in self.keys if k.json == json_name), None)

    @property
    def option_keys(self) -> tuple[Key, ...]:
        """Keys held in ``Force.options`` (all but the fields every force has)."""
        from particles.scene.model import FORCE_FIELDS

        return tuple(k for k in self.keys if k.attr not in FORCE_FIELDS)

    def schema(self) -> dict[str, Any]:
        """The JSON Schema of a force of this kind (``kernel`` included)."""
        properties: dict[str, Any] = {"kernel": {"type": "string", "const": self.name}}
        for k in self.keys:
            properties[k.json] = dict(k.schema)
            if k.schema.get("type") == "number" and "const" not in k.schema:
                # Every plain number of a force may be a curve (particles.scene.curves).
                properties[k.json]["x-animatable"] = True
        # Pair kinds refuse it with their own message (particles.scene.model.Force).
        from particles.colliders import GROUP_SCHEMA

        properties["emitters"] = dict(GROUP_SCHEMA)
        return {
            "type": "object",
            "description": self.summary,
            "additionalProperties": False,
            "required": ["kernel"],
            "properties": properties,
            "x-force-kind": self.name,
        }


def first_difference(forces: Sequence[Force], attr: str) -> int | None:
    """The index of the first force whose ``attr`` differs from the first one's, or None
    (for the kinds whose forces must share a value: a law, a radius)."""
    first = getattr(forces[0], attr)
    return next((k for k, f in enumerate(forces) if getattr(f, attr) != first), None)
