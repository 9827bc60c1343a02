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
"""

from __future__ import annotations

import numpy as np

#: How a linear value becomes a display value, by name (render.tonemap).
TONEMAPS = ("clip", "filmic")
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
    raise ValueError(f"unknown tonemap {tonemap!r}; expected one of {', '.join(TONEMAPS)}")


def quantise(display: np.ndarray, bits: int) -> np.ndarray:
    """Display values in [0, 1] to integers of ``bits`` (8 or 16), rounding halves up."""
    top = (1 << bits) - 1
    dtype = np.uint8 if bits == 8 else np.uint16
    return np.floor(np.clip(display, 0.0, 1.0) * top + 0.5).astype(dtype)
