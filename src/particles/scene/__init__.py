"""Scene description: the ``.psys`` format, its loader and the frozen objects it builds."""

from particles.scene.loader import from_dict, load, loads, schema
from particles.scene.model import (
    FORCE_KERNELS,
    GRAVITATIONAL_CONSTANT,
    INTEGRATORS,
    PRECISIONS,
    RENDER_MODES,
    Boids,
    Emitter,
    ExplicitParticle,
    Falloff,
    Force,
    InitialParticles,
    Integration,
    Render,
    System,
    Vec3,
)

__all__ = [
    "FORCE_KERNELS",
    "GRAVITATIONAL_CONSTANT",
    "INTEGRATORS",
    "PRECISIONS",
    "RENDER_MODES",
    "Boids",
    "Emitter",
    "ExplicitParticle",
    "Falloff",
    "Force",
    "InitialParticles",
    "Integration",
    "Render",
    "System",
    "Vec3",
    "from_dict",
    "load",
    "loads",
    "schema",
]
