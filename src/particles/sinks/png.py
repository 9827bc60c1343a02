"""Writing a frame: float luminance to an 8-bit greyscale PNG, atomically."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image


def _read_umask() -> int:
    # The only way to read the umask is to set it; done once, at import.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def to_gray8(image: np.ndarray, tonemap: str = "clip") -> np.ndarray:
    """Luminance through ``tonemap`` (particles.render.tonemap) to 0..255, rounding
    halves up. NaN (which the renderer never produces) becomes black rather than an
    undefined cast; +inf is white."""
    from particles.render.tonemap import quantise, to_display

    return quantise(to_display(image, tonemap), 8)


def write_png(path: str | os.PathLike[str], image: np.ndarray) -> None:
    """Write ``image`` (2-D luminance, row 0 on top) as an 8-bit greyscale PNG.

    The file is written to a temporary name in the same folder, flushed to disk and
    then renamed over ``path`` (``os.replace`` is atomic on one file system), so a
    crash leaves either the old file or the complete new one, never half a frame.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"a greyscale frame must be 2-D, got shape {img.shape}")
    target = Path(path)
    picture = Image.fromarray(to_gray8(img))  # a 2-D uint8 array is mode "L"
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            # mkstemp makes the file private (0600); a frame gets ordinary permissions.
            os.fchmod(f.fileno(), 0o666 & ~_UMASK)
            picture.save(f, format="PNG")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
