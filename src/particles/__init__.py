"""particles: cinematic particle systems on OpenCL.

>>> import particles
>>> system = particles.load("systems/simple-gravity.psys")   # doctest: +SKIP
>>> sim = particles.Simulation(system)                         # doctest: +SKIP
>>> sim.step(10); image = sim.render()                         # doctest: +SKIP
"""

from particles.errors import (
    DeviceError,
    KernelBuildError,
    ParticlesError,
    PrecisionWarning,
    SceneError,
    SimulationError,
)
from particles.version import __version__

__all__ = [
    "DeviceError",
    "KernelBuildError",
    "ParticlesError",
    "PrecisionWarning",
    "SceneError",
    "Simulation",
    "SimulationError",
    "__version__",
    "from_dict",
    "load",
    "loads",
]


def __getattr__(name: str):
    # Importing the package stays light (no NumPy, no OpenCL) until a scene or a
    # simulation is needed: the CLI's signal handlers are installed before those load.
    if name == "Simulation":
        from particles.simulation import Simulation

        return Simulation
    if name in ("from_dict", "load", "loads"):
        from particles import scene

        return getattr(scene, name)
    raise AttributeError(f"module 'particles' has no attribute {name!r}")
