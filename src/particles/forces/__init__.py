"""The force registry: one module per kind in this package, each declaring ``KIND``.

Adding a point force is a module here (its keys, reference and packing, see
:class:`~particles.forces.kind.ForceKind`) and its ``kernels/forces/<name>.cl``; the
schema, the loader's checks, the parameter buffer, the defines, the plan and the
parametrised tests all read :func:`kinds`. Modules are found by listing this package's
folders (``__path__``), so nothing else names them; ``tests/test_force_registry.py``
checks that the registry, the schema and ``kernels/forces/*.cl`` agree.
"""

from __future__ import annotations

import importlib
import pkgutil
import re
from functools import cache
from types import MappingProxyType

from particles.forces import keys
from particles.forces.kind import PAIR, POINT, ForceKind, Key

__all__ = ["PAIR", "POINT", "ForceKind", "Key", "kind", "kinds", "kinds_with_key", "refresh"]

#: Modules of this package that are not kinds.
_NOT_KINDS = {"kind", "keys"}


@cache
def kinds() -> MappingProxyType[str, ForceKind]:
    """Every force kind, by name, in name order (read once, then cached)."""
    found: dict[str, ForceKind] = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name in _NOT_KINDS:
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        declared = getattr(module, "KIND", None)
        if not isinstance(declared, ForceKind):
            raise TypeError(f"{module.__name__} declares no KIND = ForceKind(...)")
        if not re.fullmatch(r"[a-z][a-z0-9_]*", declared.name):
            # The name is also a C identifier in the kernels (PF_KIND_0=gravity).
            raise TypeError(f"force kind name {declared.name!r} is not a lower-case identifier")
        if declared.name in found:
            raise TypeError(f"force kind {declared.name!r} is declared twice")
        if declared.is_point and not all(any(k is p for k in declared.keys)
                                         for p in keys.POINT_KEYS):
            # Every point force's record starts with their numbers (params.POINT_HEADER).
            raise TypeError(f"point force kind {declared.name!r} must take every key of "
                            "particles.forces.keys.POINT_KEYS")
        found[declared.name] = declared
    return MappingProxyType(dict(sorted(found.items())))


def refresh() -> None:
    """Forget the registry and everything derived from it (after a kind module was added
    at run time, as tests do)."""
    kinds.cache_clear()
    importlib.import_module("particles.scene.schema").clear_caches()


def kind(name: str) -> ForceKind:
    """The kind called ``name`` (KeyError if there is none)."""
    return kinds()[name]


def kinds_with_key(json_name: str) -> list[str]:
    """The kinds that take the file key ``json_name``."""
    return [k.name for k in kinds().values() if k.key(json_name) is not None]


def uses_neighbour_grid(forces) -> bool:
    """Whether any kind among ``forces`` finds its neighbours through the grid."""
    by_kind: dict[str, list] = {}
    for force in forces:
        by_kind.setdefault(force.kernel, []).append(force)
    return any(kind(name).needs_neighbour_grid(group) for name, group in by_kind.items())
