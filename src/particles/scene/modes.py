"""Render modes: how one particle lights the pixels within ``epsilon`` of it.

One entry per mode, read by the schema (the list of modes), the rasterisers (the
``-D`` define that selects the kernel's profile and its fixed-point unit) and ``auto``'s
choice of method; the NumPy reference (:mod:`particles.reference.render`) writes each
profile out on its own, as the oracle. Distances ``d`` and ``epsilon`` are in scene
units at the particle.
``preview`` is not a disc: every particle is one red dot of a fixed size in pixels (the
paper's preview), drawn by its own rasteriser (:mod:`particles.render.preview`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class RenderMode:
    """One render mode (the paper's section 3.5 has two)."""

    name: str
    summary: str
    #: The define that selects this profile in kernels/render.cl and render_splat.cl.
    define: str
    #: A particle's largest contribution per unit exposure (at d = 0): f(epsilon).
    peak: Callable[[float], float]
    #: The exact renderer's fixed-point unit of one full-weight hit (see render.cl).
    fixed_one: float
    #: Whether ``render.method: auto`` may take the splat for this mode (its error bound
    #: needs a continuous profile).
    splat_ok: bool
    #: Why not, when it may not.
    splat_reason: str = ""
    #: The rasteriser this mode always takes (None: the disc rasterisers, by method).
    rasteriser: str | None = None


MODES: dict[str, RenderMode] = {
    "smooth": RenderMode(
        name="smooth",
        summary="each particle adds exposure * (epsilon - d): a cone, brightest at its centre",
        define="RENDER_SMOOTH",
        peak=lambda eps: eps,
        fixed_one=2.0**30,
        splat_ok=True,
    ),
    "cloudy": RenderMode(
        name="cloudy",
        summary="each particle adds exposure to every pixel centre within epsilon: a flat disc",
        define="RENDER_CLOUDY",
        peak=lambda eps: 1.0,
        fixed_one=1.0,
        splat_ok=False,
        splat_reason="cloudy discs have hard edges, where the splat can be off by a whole "
                     "exposure per particle",
    ),
    "preview": RenderMode(
        name="preview",
        summary="each particle one red dot of a fixed size in pixels, whatever epsilon: "
                "the paper's quick preview",
        define="RENDER_PREVIEW",
        peak=lambda eps: 1.0,
        fixed_one=1.0,
        splat_ok=False,
        splat_reason="the preview draws dots, not discs",
        rasteriser="preview",
    ),
}


def mode(name: str) -> RenderMode:
    return MODES[name]
