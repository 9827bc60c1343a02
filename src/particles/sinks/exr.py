"""Writing a frame as an OpenEXR image, atomically: linear light in float32 channels.

``Y`` for a greyscale frame, ``R``, ``G``, ``B`` for a colour one, ``A`` (the premultiplied
alpha of the particles composited "over": the colour channels are already multiplied by
it, EXR's convention, so a compositor's "over" puts the frame on a plate as it was
rendered; additive light has none) in a scene with them, and ``Z`` (camera depth
of the nearest particle, +inf where none is drawn) when the depth is known; lossless ZIP
compression, one scanline image. The values are the renderer's, unclipped and not
tonemapped (EXR stores light, not display values). Through the ``OpenEXR`` package (the
``exr`` extra): the reference implementation of the format, which no hand-written
encoder would match.
"""

from __future__ import annotations

import os

import numpy as np

from particles.sinks.atomic import atomic_path


def exr_channels(image: np.ndarray, depth: np.ndarray | None = None,
                 alpha: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The channels of a frame: Y or R, G, B, A when ``alpha`` is given and Z when
    ``depth`` is (float32)."""
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        channels = {"Y": img}
    elif img.ndim == 3 and img.shape[2] == 3:
        channels = {name: img[:, :, i] for i, name in enumerate("RGB")}
    else:
        raise ValueError(f"a frame must be (h, w) greyscale or (h, w, 3) RGB, got shape "
                         f"{img.shape}")
    for name, label, plane in (("Z", "depth", depth), ("A", "alpha", alpha)):
        if plane is None:
            continue
        plane = np.asarray(plane, dtype=np.float32)
        if plane.shape != img.shape[:2]:
            raise ValueError(f"the {label}'s shape {plane.shape} differs from the image's "
                             f"{img.shape[:2]}")
        channels[name] = plane
    return {name: np.ascontiguousarray(c) for name, c in channels.items()}


def write_exr(path: str | os.PathLike[str], image: np.ndarray,
              depth: np.ndarray | None = None, alpha: np.ndarray | None = None, *,
              replace: bool = True) -> None:
    """Write ``image`` (and ``depth``, ``alpha``) as ``path``, whole or not at all
    (``replace=False``: never over an existing file, FileExistsError then)."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    picture = OpenEXR.File(header, exr_channels(image, depth, alpha))
    with atomic_path(path, replace=replace) as tmp:
        picture.write(str(tmp))
