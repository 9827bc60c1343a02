"""The preview rasteriser (``render.mode: "preview"``, ``run --preview``): the paper's
quick look, every particle one red dot of :data:`DOT_PIXELS` x :data:`DOT_PIXELS` pixels.

The dot's pixels are the ``DOT_PIXELS`` columns and rows whose centres are nearest the
particle's screen position (``kernels/render_preview.cl``); its size does not follow
``epsilon`` or the depth, and its cost is one work item per particle plus the pixels
coming back, whatever the discs would cost. Overlapping dots do not add up: a pixel is
red (:data:`PREVIEW_COLOR`, linear light, before the tonemap) or black. Exposure and
colours do not apply. :func:`preview_reference` is the same in NumPy.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pyopencl as cl

from particles.plan import WRITTEN, Footprint, Launch, PlanPart, ProgramBuild, Transfer
from particles.runtime.defines import Define
from particles.runtime.launch import Launcher
from particles.runtime.programs import Runtime
from particles.runtime.traits import DeviceTraits
from particles.runtime.tuning import tuned_defines
from particles.scene.model import Render

#: A dot's edge in pixels.
DOT_PIXELS = 2
#: The dots' colour (linear RGB): red, as the paper's preview drew them.
PREVIEW_COLOR = (1.0, 0.08, 0.04)


def program_defines(precision: Mapping[str, Define]) -> dict[str, Define]:
    """render_preview.cl's defines (before the device's choices). ``precision``: the
    scene's precision define (:func:`particles.render.pipeline.rasteriser_precision`)."""
    defines: dict[str, Define] = dict(precision)
    defines["DOT"] = DOT_PIXELS
    return defines


def dot_mask(u: np.ndarray, v: np.ndarray, resolution: tuple[int, int]) -> np.ndarray:
    """(h, w) bool: the pixels the dots at columns ``u``, rows ``v`` cover (NumPy)."""
    w, h = resolution
    mask = np.zeros((h, w), bool)
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    ok = np.isfinite(u) & np.isfinite(v)
    c0 = np.floor(u[ok] - 0.5 * (DOT_PIXELS - 1) + 0.5).astype(np.int64)
    r0 = np.floor(v[ok] - 0.5 * (DOT_PIXELS - 1) + 0.5).astype(np.int64)
    for dy in range(DOT_PIXELS):
        for dx in range(DOT_PIXELS):
            x, y = c0 + dx, r0 + dy
            inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            mask[y[inside], x[inside]] = True
    return mask


def mask_image(mask: np.ndarray) -> np.ndarray:
    """The (h, w, 3) float32 image of a dot mask."""
    image = np.zeros((*mask.shape, 3), np.float32)
    image[mask.astype(bool)] = PREVIEW_COLOR
    return image


def preview_reference(u: np.ndarray, v: np.ndarray, resolution: tuple[int, int]
                      ) -> np.ndarray:
    """The preview image of particles at screen positions ``u``, ``v`` (drawn ones)."""
    return mask_image(dot_mask(u, v, resolution))


class PreviewRasteriser:
    """Red dots over a screen buffer (see the module docstring). ``defines``: its program
    as the frame plan holds it (:meth:`plan_part`), which it builds; none given, one of
    ``precision`` (the scene's precision define)."""

    method = "preview"
    source = "render_preview.cl"
    channels = 3
    tint_channels = 0

    def __init__(self, runtime: Runtime, launcher: Launcher, settings: Render, real: np.dtype,
                 precision: Mapping[str, Define], *,
                 defines: Mapping[str, Define] | None = None, **ignored) -> None:
        self.runtime = runtime
        self.launcher = launcher
        self.settings = settings
        self.width, self.height = settings.resolution
        self.pixels = self.width * self.height
        ctx, mf = runtime.context, cl.mem_flags
        self._mask = cl.Buffer(ctx, mf.READ_WRITE, self.pixels * 4)
        self._nonfinite = cl.Buffer(ctx, mf.READ_WRITE, 4)
        if defines is None:
            defines = runtime.tuned(self.source, program_defines(precision))
        self._kernel = runtime.kernel(self.source, defines, "preview")

    @classmethod
    def plan_part(cls, settings: Render, traits: DeviceTraits,
                  precision: Mapping[str, Define], tint_channels: int = 0) -> PlanPart:
        w, h = settings.resolution
        source = cls.source
        defines = tuned_defines(traits, source, program_defines(precision))
        return PlanPart(
            (ProgramBuild(source, defines, "on the first written frame"),),
            (Launch("preview", source, WRITTEN,
                    f"slots in use ({DOT_PIXELS}x{DOT_PIXELS}-pixel dots)"),),
            (Transfer(f"dot mask ({w}x{h} x 4 B)", "device->host", w * h * 4, WRITTEN),
             Transfer("non-finite count (4 B)", "device->host", 4, WRITTEN)))

    @classmethod
    def footprint(cls, settings: Render, traits: DeviceTraits, real_bytes: int,
                  tint_channels: int = 0, capacity: int | None = None) -> Footprint:
        """The dot mask on the device; on the host, the mask and the RGB image of it
        (neither grows with the ``capacity`` slots)."""
        w, h = settings.resolution
        return Footprint.buffers(w * h * 4, 4, host=w * h * (4 + 3 * 4))

    def blank(self) -> np.ndarray:
        return np.zeros((self.height, self.width, 3), np.float32)

    def rasterise(self, screen: cl.Buffer, count: int, tint: cl.Buffer | None = None
                  ) -> tuple[np.ndarray, int]:
        launcher = self.launcher
        launcher.fill(self._mask, np.uint32(0), self.pixels * 4)
        launcher.fill(self._nonfinite, np.uint32(0), 4)
        launcher.launch("preview", self._kernel, count, screen, np.uint32(count),
                        np.int32(self.width), np.int32(self.height), self._mask,
                        self._nonfinite)
        mask = np.empty((self.height, self.width), np.uint32)
        launcher.download(mask, self._mask)
        bad = np.zeros(1, np.uint32)
        launcher.download(bad, self._nonfinite)
        return mask_image(mask), int(bad[0])
