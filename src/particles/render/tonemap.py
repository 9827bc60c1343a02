"""Tone mapping: the renderer's linear light to display values in [0, 1].

The renderer adds light: a pixel's value (per channel) is the sum over particles of
their colour times the mode's profile times the exposure, unbounded. Formats that store
display values (8- and 16-bit PNG, video) map it through the scene's
``render.tonemap``; formats that store light (EXR) keep it linear.

- ``clip`` (the default, the original's): ``min(x, 1)``. Everything past 1 is white.
- ``filmic``: a soft shoulder, Narkowicz's fit of the ACES film curve (2015),
  ``y = x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14)``, clamped to [0, 1]: a toe in
  the shadows, nearly linear through the middle, and a shoulder that rolls highlights
  off smoothly (1 maps to 0.80, 2 to 0.91, 4 to 0.97, 16 to 0.99), so that dense cores
  keep their shape instead of flattening to white. Applied as is (``FILMIC_GAIN`` 1):
  scenes tuned for ``clip`` keep about their brightness where they were not clipped.
- ``luminance``: the same filmic curve applied to the luminance alone, hue kept. The
  per-channel ``filmic`` compresses each channel on its own, so a bright saturated
  colour's weaker channels catch up with its strongest: hues shift (an orange flame
  turns yellow, a magenta-violet pink) on the way to white. Following the luminance
  operators of Reinhard et al., "Photographic Tone Reproduction for Digital Images"
  (SIGGRAPH 2002), which map the luminance and scale the colour by the ratio, with the
  luminance of ITU-R BT.709 (linear light)::

      L  = 0.2126 R + 0.7152 G + 0.0722 B
      L' = clamp(aces(L), 0, 1)
      c  = (R, G, B) * L' / L                  (0 where L = 0)

  ``c`` has luminance ``L'`` and the input's chromaticity, but a channel can exceed 1
  (a saturated colour is dimmer in luminance than in its strongest channel). Such a
  pixel is brought into gamut along the line towards the grey of the same luminance,
  which changes neither the luminance nor the hue (only the saturation)::

      m  = max(c)
      s  = (1 - L') / (m - L')                 (where m > 1; else s = 1)
      c' = L' + s (c - L')

  so that its largest channel is exactly 1 and none is below 0 (``0 <= s <= 1``). Grey
  input (R = G = B) maps exactly as ``filmic`` maps each channel; a grey image (no
  channel axis) is grey input. The hue angle ``atan2(sqrt(3) (G - B), 2R - G - B)``
  is unchanged by both steps (a positive scale, then a move towards grey), until
  ``L'`` reaches 1, where every colour is white. What it trades for the hue: a
  saturated colour's luminance is well below its strongest channel, so the luminance
  the curve asks for is reached only by desaturating, and bright saturated colours get
  paler (at their own hue) sooner than under ``filmic`` (magenta (1, 0.2, 1) x 2:
  (1, 0.68, 1) here, (0.92, 0.54, 0.92) under ``filmic``).
"""

from __future__ import annotations

import numpy as np

#: How a linear value becomes a display value, by name (render.tonemap).
TONEMAPS = ("clip", "filmic", "luminance")
#: The Rec.709 (BT.709) luminance of linear R, G, B.
LUMA = (0.2126, 0.7152, 0.0722)
#: Input scale of the filmic curve (1: the curve as published; 1 in maps to 0.80 out).
FILMIC_GAIN = 1.0


def aces(x: np.ndarray) -> np.ndarray:
    """Narkowicz's ACES fit, unclamped: x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14)."""
    return x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14)


def to_display(image: np.ndarray, tonemap: str = "clip") -> np.ndarray:
    """Linear light (any shape, float) to display values in [0, 1] (float64).

    NaN (which the renderer never produces) becomes 0, +inf 1."""
    x = np.nan_to_num(np.asarray(image, dtype=np.float64), nan=0.0, posinf=1e30)
    x = np.maximum(x, 0.0)
    if tonemap == "clip":
        return np.minimum(x, 1.0)
    if tonemap == "filmic":
        return np.clip(aces(x * FILMIC_GAIN), 0.0, 1.0)
    if tonemap == "luminance":
        return hue_preserving(x)
    raise ValueError(f"unknown tonemap {tonemap!r}; expected one of {', '.join(TONEMAPS)}")


def hue_preserving(x: np.ndarray) -> np.ndarray:
    """The ``luminance`` tonemap of non-negative finite linear light ``x`` (module
    docstring): RGB when its last axis has 3 channels (an image of H x W x 3), else
    grey, mapped as ``filmic``."""
    if x.ndim < 3 or x.shape[-1] != 3:
        return np.clip(aces(x * FILMIC_GAIN), 0.0, 1.0)
    lum = x @ np.asarray(LUMA)
    mapped = np.clip(aces(lum * FILMIC_GAIN), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(lum > 0, mapped / lum, 0.0)
    c = x * ratio[..., None]
    top = c.max(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(top > 1.0, (1.0 - mapped) / (top - mapped), 1.0)
    s = np.clip(np.nan_to_num(s, nan=0.0), 0.0, 1.0)[..., None]
    grey = mapped[..., None]
    return np.clip(grey + s * (c - grey), 0.0, 1.0)


def quantise(display: np.ndarray, bits: int) -> np.ndarray:
    """Display values in [0, 1] to integers of ``bits`` (8 or 16), rounding halves up."""
    top = (1 << bits) - 1
    dtype = np.uint8 if bits == 8 else np.uint16
    return np.floor(np.clip(display, 0.0, 1.0) * top + 0.5).astype(dtype)
