"""Per-device choices for kernels whose fastest layout differs between devices.

Two kinds of kernel have such choices. The per-particle kernels written on
kernels/lanes.h (the integrators, the state check and the splat renderer's ``locate``,
:data:`LANE_SOURCES`) take ``LANES`` particles per work item (:func:`lane_width`): a
vector of them on CPUs, one on GPUs; the environment variable ``PARTICLES_LANES``
overrides it, and the host launches ``ceil(count / LANES)`` work items; the results
are the same bits whatever the width (tests/test_integrator_lanes.py,
tests/test_render_splat.py).
``kernels/pairwise.cl`` (see the comment at its top) has the same sum laid out for a
CPU's vector units (``PAIR_VARIANT=1``: particles i in vector lanes) or for a GPU's
local memory (``PAIR_VARIANT=2``: j tiles shared by a work-group, ``PAIR_I_PER_ITEM``
particles i per work item); every variant keeps
the kernel's signature and its launch (one work item per slot, the runtime's fixed
work-group size). Either choice is a set of ``-D`` defines added when the program is
built and nothing else; on PoCL every program also gets ``PARTICLES_SQRT_BUILTIN``
(see :func:`sqrt_builtin`). :meth:`particles.runtime.Runtime.program` asks
:func:`tuned_defines` for them. The scene's plan (``particles-sim plan``) is
device-independent and does not list them.

A caller that passes ``PAIR_VARIANT`` itself (tests, ``particles-sim bench --sweep``)
gets exactly what it asked for; the environment variable ``PARTICLES_PAIR_LAYOUT``
(``NAME=VALUE`` or ``NAME`` items, comma-separated, e.g.
``PAIR_VARIANT=2,PAIR_TILE=256,PAIR_NATIVE``) replaces the device's choice, for trying
a layout on a whole run. The numbers behind each choice are in docs/benchmarks.md.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

from particles.runtime.traits import DeviceTraits

Define = str | int | float | bool | None


@dataclass(frozen=True)
class PairLayout:
    """How ``pair_forces`` is laid out on one device (see kernels/pairwise.cl)."""

    variant: int
    vector_width: int = 16  # variant 1: particles i per vector
    vectors: int = 1  # variant 1: vectors of i per work item
    tile: int = 128  # variant 2: j particles staged in local memory at a time
    unroll: int = 8  # variant 2: inner-loop unrolling
    items: int = 1  # variant 2: particles i per work item (PAIR_I_PER_ITEM)
    native: bool = False  # float builds: native_rsqrt / native_recip
    ptx_ftz: bool = False  # with native, NVIDIA, variant 2: their flush-to-zero PTX forms
    sqrt_builtin: bool = False  # clang-based compilers: inline sqrt (PARTICLES_SQRT_BUILTIN)

    def defines(self) -> dict[str, Define]:
        out: dict[str, Define] = {"PAIR_VARIANT": self.variant}
        if self.variant == 1:
            out["PAIR_VW"] = self.vector_width
            out["PAIR_I"] = self.vectors
        elif self.variant == 2:
            out["PAIR_TILE"] = self.tile
            out["PAIR_UNROLL"] = self.unroll
            if self.items != 1:
                out["PAIR_I_PER_ITEM"] = self.items
        if self.native:
            out["PAIR_NATIVE"] = True
            if self.ptx_ftz:
                out["PAIR_PTX_FTZ"] = True
        if self.sqrt_builtin:
            out["PARTICLES_SQRT_BUILTIN"] = True
        return out


def _traits(device) -> DeviceTraits:
    return DeviceTraits.of(device)


def _is_pocl(device) -> bool:
    return _traits(device).is_pocl


def _is_cpu(device) -> bool:
    return _traits(device).is_cpu


def pair_layout(device, double: bool) -> PairLayout:
    """The layout of ``pair_forces`` for ``device`` (``double``: a float64 build)."""
    traits = _traits(device)
    if traits.is_cpu:
        # 512-bit vectors of i (16 floats or 8 doubles), two per work item: the square
        # root and the division (both on the divider) and about 17 other vector
        # operations per pair bound the loop; two vectors per j broadcast gain ~4%
        # (docs/benchmarks.md). Narrower where the device's vector probe says wide
        # vectors are computed wrongly (particles.runtime.health).
        width = widest(traits, (8, 4) if double else (16, 8, 4), 8 if double else 4)
        if width is None:
            return PairLayout(variant=0, sqrt_builtin=sqrt_builtin(traits))
        return PairLayout(variant=1, vector_width=width, vectors=2,
                          sqrt_builtin=sqrt_builtin(traits))
    if traits.is_nvidia:
        # Measured on an H200 (docs/benchmarks.md, "GPU"): rsqrt and reciprocal in
        # hardware make float 1.5x faster than IEEE; 256-particle tiles unrolled by 16
        # are 3% faster than 128 by 8, and every tiling from 128 to 512 is within 4%.
        # Two or four i per work item (items=2, 4) measured slower at 262,144: 21.9% and
        # 19.8% of FP32 peak against 29.9% (93.6 / 103.8 / 68.7 ms), since only 1 / items
        # of the launch computes; no faster at 1M either (31.5% / 30.8% against 31.9%).
        # ptx_ftz measured 40.2% (51.1 ms): NVIDIA's OpenCL wraps native rsqrt and the
        # approximate division in subnormal range checks (27 instructions a pair), the
        # flush-to-zero PTX forms need 19. Its one difference: a pair closer than
        # 1.1e-19 (r^2 subnormal) counts as coincident and adds nothing, as an exactly
        # coincident pair already does; with any softening no force changes.
        return PairLayout(variant=2, tile=256, unroll=16, native=not double,
                          ptx_ftz=not double)
    # Other GPUs and accelerators: the local-memory layout, IEEE arithmetic.
    return PairLayout(variant=2, tile=128, unroll=8)


def widest(traits: DeviceTraits, widths: tuple[int, ...], element_bytes: int) -> int | None:
    """The first of ``widths`` whose vectors of ``element_bytes`` the device allows
    (:meth:`DeviceTraits.fits`), or None."""
    return next((w for w in widths if traits.fits(w, element_bytes)), None)


#: Sources (or folders of them) whose kernels take ``LANES`` particles per work item.
LANE_SOURCES = ("integrators/", "check.cl", "render_splat.cl", "project.cl")


def lane_width(device, double: bool) -> int:
    """Particles per work item of the kernels in :data:`LANE_SOURCES` (``LANES``,
    kernels/lanes.h).

    CPUs: one vector of particles per work item, each lane one particle, which is what
    lets PoCL use the vector unit on the real4-per-particle state (docs/benchmarks.md
    has the measurements); at most as wide as the device's vector probe allows. GPUs
    vectorise across work items themselves: one each."""
    traits = _traits(device)
    if traits.is_cpu:
        # The limit is on the lane vectors, which built-in functions take as arguments
        # (where a kernel library of the wrong ABI breaks them); lanes.h's moves of four
        # particles as one 16-wide vector are loads and shuffles, never calls.
        return widest(traits, (8, 4) if double else (16, 8, 4), 8 if double else 4) or 1
    return 1


def sqrt_builtin(device) -> bool:
    """Whether kernels should take sqrt as the compiler's builtin (PARTICLES_SQRT_BUILTIN).

    PoCL (clang) calls its library's sqrt() out of line, which keeps loops from being
    vectorised and spills registers around each call; ``__builtin_sqrt`` is the same
    IEEE square root, inline. Other compilers keep the OpenCL sqrt()."""
    return _is_pocl(device) and _is_cpu(device)


def tuned_defines(device, source: str, defines: Mapping[str, Define]) -> dict[str, Define]:
    """``defines`` plus this device's choices for ``source``: ``LANES`` for the sources
    in :data:`LANE_SOURCES` (unless given), the pair-force layout for pairwise.cl (unless
    ``PAIR_VARIANT`` is given), the inline sqrt for every program."""
    out = dict(defines)
    if sqrt_builtin(device):
        out.setdefault("PARTICLES_SQRT_BUILTIN", True)
    if source.startswith(LANE_SOURCES) and "LANES" not in defines:
        lanes = os.environ.get("PARTICLES_LANES", "").strip()
        out["LANES"] = (int(lanes) if lanes else
                        lane_width(device, bool(defines.get("PRECISION_DOUBLE"))))
    if source == "render_splat.cl" and sqrt_builtin(device):
        # The CPU deposit's serial loop waits on cache misses into the grid: prefetching
        # 32 particles ahead measured 5.5 - 5.9 ms against 6.6 - 8.2 (render_splat.cl).
        out.setdefault("SPLAT_PREFETCH", 32)
    if source == "pairwise.cl" and "PAIR_VARIANT" not in defines:
        override = layout_from_env()
        if override is not None:
            return override | out
        out = pair_layout(device, bool(defines.get("PRECISION_DOUBLE"))).defines() | out
    return out


def layout_from_env() -> dict[str, Define] | None:
    """The defines in ``PARTICLES_PAIR_LAYOUT``, or None when it is unset or empty."""
    text = os.environ.get("PARTICLES_PAIR_LAYOUT", "").strip()
    if not text:
        return None
    out: dict[str, Define] = {}
    for item in text.split(","):
        name, _, value = item.strip().partition("=")
        if name:
            out[name] = int(value) if value.lstrip("-").isdigit() else (value or True)
    return out
