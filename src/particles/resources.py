"""Files the package ships: the OpenCL kernels and the example scenes.

An installed wheel carries both inside the package (``particles/kernels``,
``particles/systems``); an editable checkout finds the repository's top-level folders.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from pathlib import Path

from particles.errors import OptionalDependencyError, ParticlesError

_CHECKOUT = Path(__file__).resolve().parents[2]


def _shipped(name: str) -> Path:
    packaged = resources.files("particles") / name
    if packaged.is_dir():
        return Path(str(packaged))
    checkout = _CHECKOUT / name
    if checkout.is_dir():
        return checkout
    raise ParticlesError(f"the package's {name}/ folder is missing: looked in {packaged} and "
                         f"{checkout}; reinstall the package")


@cache
def systems_dir() -> Path:
    """The folder of example scenes (``systems/``)."""
    return _shipped("systems")


def require(module: str, extra: str, feature: str) -> None:
    """Raise a one-line :class:`OptionalDependencyError` naming ``extra`` when ``module``
    (an optional dependency) is not installed; call it before any work."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise OptionalDependencyError(
            f"{feature} needs {module}, which is not installed: pip install \"particles[{extra}]\"")
