"""Lit smoke: ``render.lights`` for the particles composited "over".

The model (``kernels/light.cl`` computes it, :func:`lights_reference` is the same in
NumPy): each "over" particle i gets the light

    L_i = ambient + sum over lights l of  colour_l * intensity_l * T_l(i),
    T_l(i) = prod over "over" particles j nearer light l, whose disc covers i along
             the light's rays, of (1 - alpha_j * p_j(r_ij)),

with p_j the render mode's disc profile (cloudy 1, smooth 1 - r / size_j) at the
distance r_ij across the rays and alpha_j its opacity times its fade: the light that
compositing would let through the particles between it and the light (Krakatoa's
attenuation maps, each particle a disc). The tint pass multiplies an "over"
particle's colour by L_i; "add" particles emit, cast no shadow and stay unlit. Every
light is directional (parallel rays along ``direction``); a particle never shadows
itself, and ties in depth go by slot.

:class:`LightPass` runs it on the device: binned on each light's plane into hashed
cells at least a disc's diameter wide, each particle summing the optical depth
-ln(1 - alpha p) over its own cell's list in 64-bit fixed point (deterministic).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pyopencl as cl

from particles.runtime.defines import Define
from particles.runtime.launch import GrowingBuffer, Launcher
from particles.runtime.programs import Runtime
from particles.scene.curves import value_at
from particles.scene.model import Light, Render
from particles.scene.modes import MODES

#: Reals of a light-list entry (light.cl's LIGHT_ENTRY).
LIGHT_ENTRY = 8
#: The largest cover alpha * profile counted (light.cl's ALPHA_MAX): an opaque disc
#: lets through 2^-20 of the light, not 0, so optical depths stay finite.
ALPHA_MAX = 1.0 - 2.0**-20
#: Hash buckets of the light cells (a power of two): fixed, so that what a frame copies
#: is known before it runs (the plan); collisions cost a test each, never a wrong sum.
LIGHT_BUCKETS = 1 << 16
#: light.cl's defines, of the tint pass's (the look's structure, lifetimes, precision).
LIGHT_DEFINES = ("PRECISION_DOUBLE", "HAS_LIFETIME", "PARTICLE_LOOKS", "FADE_IN", "FADE_OUT")


def light_basis(direction) -> np.ndarray:
    """(e1, e2, d) of a light travelling along ``direction``: d its unit vector, e1 and
    e2 unit vectors across it (light.cl's basis argument, 16 reals)."""
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    out = np.zeros(16)
    out[0:3], out[4:7], out[8:11] = e1, e2, d
    return out


def light_at(light: Light, frame: float) -> tuple[np.ndarray, np.ndarray]:
    """A light's basis and its colour times intensity (r, g, b, 0) at ``frame``."""
    direction = value_at(light.direction, frame)
    colour = np.zeros(4)
    colour[:3] = np.asarray(light.color, np.float64) * float(value_at(light.intensity, frame))
    return light_basis(direction), colour


def lights_reference(render: Render, frame: float, positions: np.ndarray, sizes: np.ndarray,
                     alphas: np.ndarray, over: np.ndarray) -> np.ndarray:
    """L_i (n, 3) of the module docstring in float64 by brute force over every pair
    (rows of particles that are not "over" are the ambient alone, unused)."""
    p = np.asarray(positions, np.float64)
    n = len(p)
    out = np.tile(np.asarray(render.ambient, np.float64), (n, 1))
    idx = np.flatnonzero(over & (alphas > 0))
    targets = np.flatnonzero(over)
    smooth = MODES[render.mode].define == "RENDER_SMOOTH"
    for light in render.lights:
        basis, colour = light_at(light, frame)
        e1, e2, d = basis[0:3], basis[4:7], basis[8:11]
        a, b, z = p @ e1, p @ e2, p @ d
        for i in targets:
            nearer = idx[(z[idx] < z[i]) | ((z[idx] == z[i]) & (idx < i))]
            r = np.hypot(a[nearer] - a[i], b[nearer] - b[i])
            s = sizes[nearer]
            inside = r < s
            profile = np.where(inside, (1 - r / s) if smooth else 1.0, 0.0)
            cover = np.minimum(alphas[nearer] * profile, ALPHA_MAX)
            out[i] += colour[:3] * np.exp(np.log1p(-cover).sum())
    return out


def light_defines(tint_defines: Mapping[str, Define], render: Render) -> dict[str, Define]:
    """light.cl's defines: the look's structure from the tint pass's and the mode's
    profile."""
    out: dict[str, Define] = {k: v for k, v in tint_defines.items() if k in LIGHT_DEFINES}
    if MODES[render.mode].define == "RENDER_SMOOTH":
        out["RENDER_SMOOTH"] = True
    return out


class LightPass:
    """Each "over" particle's light (the module docstring) into a real4 buffer the
    tint pass reads."""

    source = "light.cl"

    def __init__(self, runtime: Runtime, launcher: Launcher, render: Render,
                 defines: Mapping[str, Define], real: np.dtype) -> None:
        self.runtime = runtime
        self.launcher = launcher
        self.render = render
        self.defines = dict(defines)
        self.real = real
        self._light = GrowingBuffer(runtime.context, 4 * real.itemsize, 64)
        self._buckets = 0
        self._counts = self._cursor = self._offsets = None
        self._entries: cl.Buffer | None = None
        self._entries_len = 0
        self._kernels = {name: runtime.kernel(self.source, self.defines, name)
                         for name in ("light_bin", "light_gather")}

    def _tables(self, count: int) -> int:
        buckets = LIGHT_BUCKETS
        if buckets != self._buckets:
            ctx, mf = self.runtime.context, cl.mem_flags
            self._counts = cl.Buffer(ctx, mf.READ_WRITE, buckets * 4)
            self._cursor = cl.Buffer(ctx, mf.READ_WRITE, buckets * 4)
            self._offsets = cl.Buffer(ctx, mf.READ_ONLY, buckets * 4)
            self._buckets = buckets
        return buckets

    def run(self, *, pos: cl.Buffer, death: cl.Buffer | None, color: cl.Buffer,
            birth: cl.Buffer, look: cl.Buffer, count: int, shown_frame: int, now: float,
            cell: float) -> cl.Buffer:
        """The light of ``count`` slots at frame ``now`` (``shown_frame``: who is alive),
        binned in cells of edge ``cell`` (at least every "over" disc's diameter)."""
        real = self.real.type
        out = self._light.get(count)
        ambient = np.zeros(4, self.real)
        ambient[:3] = self.render.ambient
        cl.enqueue_fill_buffer(self.runtime.queue, out, ambient, 0,
                               max(count, 1) * 4 * self.real.itemsize)
        buckets = self._tables(count)
        mask = np.uint32(buckets - 1)
        inv_cell = real(1.0 / cell)
        counts = np.empty(buckets, np.uint32)
        offsets = np.empty(buckets, np.uint32)
        common = (pos, death, color, birth, look, np.uint32(count), np.int32(shown_frame),
                  real(now))
        for light in self.render.lights:
            basis, colour = light_at(light, now)
            basis = basis.astype(self.real)
            self.launcher.fill(self._counts, np.uint32(0), buckets * 4)
            self.launcher.launch("light_bin", self._kernels["light_bin"], count, *common,
                                 basis, inv_cell, mask, np.int32(0), self._counts, None,
                                 None, None)
            self.launcher.download(counts, self._counts)
            total = int(counts.sum(dtype=np.int64))
            if total == 0:
                continue
            np.cumsum(counts[:-1], out=offsets[1:])
            offsets[0] = 0
            self.launcher.upload(self._offsets, offsets, blocking=True)
            entries = self._ensure_entries(total)
            self.launcher.fill(self._cursor, np.uint32(0), buckets * 4)
            self.launcher.launch("light_bin", self._kernels["light_bin"], count, *common,
                                 basis, inv_cell, mask, np.int32(1), self._counts,
                                 self._cursor, self._offsets, entries)
            self.launcher.launch("light_gather", self._kernels["light_gather"], count,
                                 *common, basis, inv_cell, mask, self._counts, self._cursor,
                                 self._offsets, entries, colour.astype(self.real), out)
        return out

    def _ensure_entries(self, total: int) -> cl.Buffer:
        if self._entries is None or total > self._entries_len:
            self._entries_len = max(total, 2 * self._entries_len)
            self._entries = cl.Buffer(self.runtime.context, cl.mem_flags.READ_WRITE,
                                      self._entries_len * LIGHT_ENTRY * self.real.itemsize)
        return self._entries
