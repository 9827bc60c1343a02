"""Scene description: the ``.psys`` format, its loader and the frozen objects it builds."""

from particles.scene.loader import from_dict, load, loads
from particles.scene.model import (
    FALLOFF_SHAPES,
    GRAVITATIONAL_CONSTANT,
    PRECISIONS,
    RENDER_METHODS,
    SOFTENING_LAWS,
    Collider,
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
from particles.scene.schema import schema

__all__ = [
    "FALLOFF_SHAPES",
    "FORCE_KERNELS",
    "GRAVITATIONAL_CONSTANT",
    "INTEGRATORS",
    "PRECISIONS",
    "RENDER_METHODS",
    "RENDER_MODES",
    "SOFTENING_LAWS",
    "Collider",
    "Emitter",
    "ExplicitParticle",
    "Falloff",
    "Force",
    "InitialParticles",
    "Integration",
    "Render",
    "Softening",
    "System",
    "Vec3",
    "from_dict",
    "load",
    "loads",
    "schema",
]


def __getattr__(name: str):
    # The lists of kinds come from their registries, read on first use.
    if name == "FORCE_KERNELS":
        from particles.forces import kinds

        return tuple(kinds())
    if name == "INTEGRATORS":
        from particles.integrators import INTEGRATORS

        return tuple(INTEGRATORS)
    if name == "RENDER_MODES":
        from particles.scene.modes import MODES

        return tuple(MODES)
    raise AttributeError(f"module 'particles.scene' has no attribute {name!r}")
