"""Rendering: a camera, a projection step, then a rasteriser (exact or splat).

- :mod:`particles.scene.camera`: cameras and their NumPy projection;
- :mod:`particles.scene.modes`: the render modes (``smooth``, ``cloudy``);
- :mod:`particles.render.pipeline`: :class:`Renderer`, which projects the particles on
  the device (``kernels/project.cl``) and hands the screen positions to the rasteriser
  the settings choose (:func:`~particles.render.pipeline.choose_method`);
- :mod:`particles.render.exact`, :mod:`particles.render.splat`: the two rasterisers,
  each supplying its own entries of the frame plan.

Importing this package loads no OpenCL; :class:`Renderer` does, on first use.
"""

from __future__ import annotations

__all__ = ["RenderResult", "Renderer"]


def __getattr__(name: str):
    if name in __all__:
        from particles.render import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'particles.render' has no attribute {name!r}")
