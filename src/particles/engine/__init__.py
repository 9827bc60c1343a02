"""The engine: a compiled :class:`~particles.engine.build.Build` (what never changes),
one :class:`~particles.engine.state.SimState` (what a step changes) and the
:class:`~particles.engine.stepper.Stepper` that runs the build's launches on the state.

As in NVIDIA Warp's ``sim``: the build is made once from the scene and the device's
traits, the state is handed to every call explicitly, and nothing here reads the
:class:`~particles.simulation.Simulation` facade that holds them. The state lives on
the device, so a step changes it in place rather than returning a new one.
"""
