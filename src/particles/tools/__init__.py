"""The tools around the engine: ``particles-sim bench`` and ``particles-sim accuracy``.

They drive the engine only through its public API (:class:`particles.Simulation`, the
runtime and the plan) and find the example scenes through the installed package
(:func:`particles.resources.systems_dir`), so they run from any folder. Their plots
need the ``plot`` extra (``pip install "particles[plot]"``).
"""
