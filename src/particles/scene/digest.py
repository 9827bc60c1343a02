"""A scene's identity: canonical JSON of every value, and its digest.

What a checkpoint must have been made from (particles.checkpoint): equal scenes give
equal text, whichever file or dict they came from, and moving a class to another module
changes nothing (a pickle would: it names the module, and two equal scenes' pickles can
differ).
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from particles.scene.model import System


def _plain(value: Any) -> Any:
    """``value`` (a scene's dataclasses, tuples, numbers, curves, enums, arrays) as plain
    JSON data, such that equal values give equal data: a dataclass by its class's name
    and its compared fields, a whole float as an integer (1 and 1.0, 0.0 and -0.0 are
    equal), a non-finite one as text."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = {f.name: _plain(getattr(value, f.name))
                  for f in dataclasses.fields(value) if f.compare}
        return {"type": type(value).__name__, **fields}
    if isinstance(value, enum.Enum):
        return _plain(value.value)
    if isinstance(value, np.ndarray):
        return {"dtype": value.dtype.str, "shape": list(value.shape),
                "data": _plain(value.tolist())}
    if isinstance(value, np.generic):
        return _plain(value.item())
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return repr(value)
        return int(value) if value.is_integer() and abs(value) < 2**53 else value
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"a scene value of type {type(value).__name__} has no canonical form")


def canonical_scene(system: System) -> str:
    """The scene as canonical JSON (sorted keys, no spaces): every value, curves' keys
    and initial particles included, not where the file was read from. Not a pickle: a
    pickle of two equal scenes can differ, and names the module a class lives in."""
    return json.dumps(_plain(dataclasses.replace(system, source=None)), sort_keys=True,
                      separators=(",", ":"), allow_nan=False)


def scene_digest(system: System) -> str:
    """A digest of the scene as loaded (:func:`canonical_scene`)."""
    return hashlib.sha256(canonical_scene(system).encode("utf-8")).hexdigest()
