"""The section 3.5 renderer evaluated directly: every pixel against every particle.

No tiles, no fixed point, float64 throughout: obviously correct and slow, for
checking :class:`particles.render.Renderer`.
"""

from __future__ import annotations

import numpy as np

from particles.scene.model import Render

#: Pixel x particle pairs evaluated at once (bounds the temporary arrays to ~70 MB).
_PAIRS_PER_CHUNK = 2_000_000


def pixel_centres(settings: Render) -> tuple[np.ndarray, np.ndarray]:
    """Scene x of each column's centre and scene y of each row's centre (row 0 on top)."""
    w, h = settings.resolution
    s = settings.width / w
    cx, cy = settings.center
    xs = cx + (np.arange(w, dtype=np.float64) + 0.5 - w / 2) * s
    ys = cy - (np.arange(h, dtype=np.float64) + 0.5 - h / 2) * s
    return xs, ys


def render_reference(xy: np.ndarray, settings: Render) -> np.ndarray:
    """The float32 ``(h, w)`` luminance of particles ``xy`` (``(n, 2)`` or more columns;
    only x and y are used), before clipping.

    A particle at distance ``d < epsilon`` from a pixel centre adds ``exposure``
    (``cloudy``) or ``exposure * (epsilon - d)`` (``smooth``). Particles with a
    non-finite x or y are skipped, as the device renderer does.
    """
    pts = np.asarray(xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise ValueError(f"xy must have shape (n, 2), got {pts.shape}")
    pts = pts[:, :2]
    pts = pts[np.isfinite(pts).all(axis=1)]
    w, h = settings.resolution
    xs, ys = pixel_centres(settings)
    px = np.broadcast_to(xs[None, :], (h, w)).reshape(-1)
    py = np.broadcast_to(ys[:, None], (h, w)).reshape(-1)
    eps = settings.epsilon
    image = np.zeros(h * w, np.float64)
    step = max(1, _PAIRS_PER_CHUNK // (h * w))
    with np.errstate(over="ignore", invalid="ignore"):  # 1e300 - x overflows to inf: fine
        for i in range(0, len(pts), step):
            chunk = pts[i : i + step]
            d = np.hypot(chunk[:, 0, None] - px[None, :], chunk[:, 1, None] - py[None, :])
            inside = d < eps
            if settings.mode == "cloudy":
                image += inside.sum(axis=0) * settings.exposure
            else:
                image += np.where(inside, settings.exposure * (eps - d), 0.0).sum(axis=0)
    return image.reshape(h, w).astype(np.float32)


def render_screen_reference(u: np.ndarray, v: np.ndarray, radius: np.ndarray,
                            settings: Render, weights: np.ndarray | None = None
                            ) -> np.ndarray:
    """The image of particles already projected (any camera), float64 per pixel pair.

    ``u``, ``v``: columns and rows in pixels (pixel centres at integers, row 0 on top);
    ``radius``: each disc's radius in pixels (0: not drawn); ``weights``: (n, c) per
    channel (None: one channel of 1). A particle at d < radius pixels from a pixel centre
    adds exposure (cloudy) or exposure * epsilon * (1 - d / radius) (smooth: exposure *
    (epsilon - d) in scene units at the particle) times its weight in each channel.
    Returns float32 (h, w) for one channel, (h, w, c) for more."""
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    radius = np.asarray(radius, np.float64)
    n = len(u)
    wts = np.ones((n, 1)) if weights is None else np.asarray(weights, np.float64).reshape(n, -1)
    w, h = settings.resolution
    cols = np.arange(w, dtype=np.float64)
    rows = np.arange(h, dtype=np.float64)
    image = np.zeros((h, w, wts.shape[1]))
    ok = np.isfinite(u) & np.isfinite(v) & (radius > 0)
    for i in np.flatnonzero(ok):
        r = radius[i]
        c0, c1 = max(0, int(np.ceil(u[i] - r))), min(w - 1, int(np.floor(u[i] + r)))
        r0, r1 = max(0, int(np.ceil(v[i] - r))), min(h - 1, int(np.floor(v[i] + r)))
        if c0 > c1 or r0 > r1:
            continue
        d = np.hypot(cols[None, c0:c1 + 1] - u[i], rows[r0:r1 + 1, None] - v[i])
        inside = d < r
        if settings.mode == "cloudy":
            value = np.where(inside, settings.exposure, 0.0)
        else:
            value = np.where(inside, settings.exposure * settings.epsilon * (1 - d / r), 0.0)
        image[r0:r1 + 1, c0:c1 + 1] += value[:, :, None] * wts[i]
    out = image.astype(np.float32)
    return out[:, :, 0] if out.shape[2] == 1 else out


def composite_reference(u: np.ndarray, v: np.ndarray, radius: np.ndarray, depth: np.ndarray,
                        settings: Render, weights: np.ndarray, alpha: np.ndarray,
                        coverage: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The image of projected particles composited front to back (a look's ``blend:
    over``), float64 per pixel-particle pair: at each pixel the discs over it in order of
    depth (nearest first, ties by index), each adding its profile times its weights
    times the transmittance of those in front of it, T = prod(1 - profile_j * alpha_j);
    an "add" particle has alpha 0. The profile is the disc's, normalised to 1 at its
    centre (cloudy 1, smooth 1 - d / radius), times exposure and, for smooth, epsilon
    (the weights of "over" particles carry 1 / epsilon there: particles.look). With
    ``coverage``, also the premultiplied alpha 1 - T per pixel ((h, w) float32)."""
    u, v, radius = (np.asarray(a, np.float64) for a in (u, v, radius))
    depth = np.asarray(depth, np.float64)
    n = len(u)
    wts = np.asarray(weights, np.float64).reshape(n, -1)
    alpha = np.asarray(alpha, np.float64).reshape(n)
    w, h = settings.resolution
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    order = np.argsort(depth, kind="stable")
    ok = np.isfinite(u) & np.isfinite(v) & (radius > 0)
    order = order[ok[order]]
    trans = np.ones(h * w)
    image = np.zeros((h * w, wts.shape[1]))
    cx, cy = cols.ravel(), rows.ravel()
    peak = settings.epsilon if settings.mode == "smooth" else 1.0
    for i in order:
        d = np.hypot(cx - u[i], cy - v[i])
        inside = d < radius[i]
        profile = np.where(inside, 1.0 if settings.mode == "cloudy" else 1 - d / radius[i], 0.0)
        image += (trans * profile)[:, None] * wts[i] * settings.exposure * peak
        trans *= 1 - profile * alpha[i]
    out = image.reshape(h, w, -1).astype(np.float32)
    out = out[:, :, 0] if out.shape[2] == 1 else out
    if coverage:
        return out, (1.0 - trans).reshape(h, w).astype(np.float32)
    return out
