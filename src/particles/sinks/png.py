"""Writing a frame as a PNG, atomically: 8 or 16 bits, greyscale or RGB.

Linear light goes through the scene's tonemap (:mod:`particles.render.tonemap`) to
display values, then to integers (rounding halves up). 8-bit frames are encoded by
Pillow; 16-bit ones by :func:`encode_png16`, because Pillow has no 16-bit RGB mode (it
writes 16-bit greyscale only).
"""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np
from PIL import Image

from particles.render.tonemap import quantise, to_display
from particles.sinks.atomic import write_atomic

#: PNG's file signature.
SIGNATURE = b"\x89PNG\r\n\x1a\n"


def to_gray8(image: np.ndarray, tonemap: str = "clip") -> np.ndarray:
    """Luminance through ``tonemap`` (particles.render.tonemap) to 0..255, rounding
    halves up. NaN (which the renderer never produces) becomes black rather than an
    undefined cast; +inf is white."""
    return to_pixels(image, 8, tonemap)


def to_pixels(image: np.ndarray, bits: int, tonemap: str = "clip") -> np.ndarray:
    """Linear light (any shape) through ``tonemap`` to integers of ``bits`` (8 or 16)."""

    return quantise(to_display(image, tonemap), bits)


def _checked(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValueError(f"a frame must be (h, w) greyscale or (h, w, 3) RGB, got shape "
                         f"{img.shape}")
    return img


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))


def encode_png16(pixels: np.ndarray) -> bytes:
    """A 16-bit PNG (greyscale for (h, w), RGB for (h, w, 3) integers up to 65535).

    Samples are big-endian (as PNG stores them); every row uses the Up filter (the
    difference from the row above), which suits images that change smoothly."""
    pixels = _checked(pixels)
    h, w = pixels.shape[:2]
    colour_type = 2 if pixels.ndim == 3 else 0  # truecolour, greyscale
    rows = np.ascontiguousarray(pixels, dtype=">u2").view(np.uint8).reshape(h, -1)
    up = rows.copy()
    up[1:] -= rows[:-1]  # wraps modulo 256, as the filter does
    raw = np.empty((h, up.shape[1] + 1), np.uint8)
    raw[:, 0] = 2  # filter type Up
    raw[:, 1:] = up
    header = struct.pack(">IIBBBBB", w, h, 16, colour_type, 0, 0, 0)
    return (SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
            + _chunk(b"IEND", b""))


def write_png(path: str | os.PathLike[str], image: np.ndarray, *, bits: int = 8,
              tonemap: str = "clip", replace: bool = True) -> None:
    """Write ``image`` (linear light, row 0 on top; (h, w) or (h, w, 3)) as a ``bits``-bit
    (8 or 16) greyscale or RGB PNG, through ``tonemap``.

    The file is written to a temporary name in the same folder, flushed to disk and
    then renamed over ``path`` (``os.replace`` is atomic on one file system), so a
    crash leaves either the old file or the complete new one, never half a frame.
    ``replace=False``: never over an existing file (FileExistsError).
    """
    if bits not in (8, 16):
        raise ValueError(f"a PNG frame has 8 or 16 bits, not {bits}")
    pixels = to_pixels(_checked(image), bits, tonemap)
    if bits == 8:
        picture = Image.fromarray(pixels)  # 2-D uint8 is mode "L", (h, w, 3) is "RGB"
        write_atomic(path, lambda f: picture.save(f, format="PNG"), replace=replace)
    else:
        data = encode_png16(pixels)
        write_atomic(path, lambda f: f.write(data), replace=replace)
