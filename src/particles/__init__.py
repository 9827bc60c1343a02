"""particles: cinematic particle systems on OpenCL.

>>> import particles
>>> system = particles.load("systems/simple-gravity.psys")   # doctest: +SKIP
>>> sim = particles.Simulation(system)                         # doctest: +SKIP
>>> sim.step(10); image = sim.render()                         # doctest: +SKIP

The package is layered, and each layer imports only those below it (import-linter
checks the contract in ``pyproject.toml``, imports inside functions included):

1. ``cli`` and ``tools``: the command line and the benchmarks;
2. ``simulation``: :class:`Simulation`, the core with its outputs (``run``, checkpoints),
   and beside it ``cached``: a point cache's frames drawn through the same renderer and
   frame sinks, with no simulation (``particles-sim render``);
3. ``frames`` and ``checkpoint``, then ``sinks``, then ``snapshot``: writing a run;
4. ``core``: :class:`~particles.core.SimulationCore`, one scene running on one device;
5. ``engine`` (the build, the state, the stepper), ``diagnostics``, ``preroll`` (the
   auto view and exposure) and ``arguments`` (the core's argument checks); then
   ``render``;
6. ``preflight``, ``plan`` (what a run compiles, launches and copies), ``state`` (what
   each slot holds), ``params``, ``emitters``, ``initial``, ``reference``, ``look``;
7. the declarations: ``scene`` with the registries it is written in (``forces``,
   ``colliders``), and ``integrators``;
8. ``runtime`` (devices, programs, launches, the compiler's health), then the leaves:
   ``resources``, ``stopping``, ``messages``, ``errors``.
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
