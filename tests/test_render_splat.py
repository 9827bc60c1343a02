"""The splat renderer (render.method "splat"/"auto") against the exact one and the reference.

Inputs are fresh random numbers each run; every assertion message carries the seed.

Error bounds, from the method (kernels/render_splat.cl), on a grid of spacing h whose
nodes are the pixel centres (k == 1): a particle at x contributes to pixel p the
bilinear interpolation at x of K(p - .) sampled at the 4 nodes g' of its cell, with
weights b summing to 1 and reproducing x, so

* smooth (K 1-Lipschitz): |error| <= sum b |g' - x| <= sqrt(sum b |g' - x|^2) <= h / sqrt(2)
  times exposure, and only particles within epsilon + sqrt(2) h of p contribute to
  either image;
* cloudy (K an indicator): the interpolation is exact unless some g' is on the other
  side of the disc edge from x, i.e. unless | |p - x| - epsilon | < sqrt(2) h; there the
  error is at most one exposure;
* with k > 1 the pixels are interpolated bilinearly from the nodes: a second
  interpolation, so twice the smooth bound and reach (epsilon + 2 sqrt(2) h).

On top: the sub-cell quantisation (2^-15 h), float32 positions and grid coordinates
(< 1e-5 h here) and the float32 output and FFT roundoff (1e-6 of the image maximum),
covered by SLACK_H per particle and RTOL.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from particles.reference.render import render_reference
from particles.render import Renderer
from particles.render import splat as render_splat
from particles.scene.model import Render
from test_render import draw_positions, real4, upload

SLACK_H = 1e-3
RTOL = 1e-6


def settings(mode: str = "smooth", radius_px: float = 10.0, **kw) -> Render:
    """A 61 x 43 view whose disc is ``radius_px`` pixels in radius."""
    w = kw.pop("w", 61)
    base = dict(
        mode=mode, exposure=0.7, resolution=(w, 43), center=(0.11, -0.07), width=2.0,
        method="splat",
    )
    base.update(kw)
    base["epsilon"] = radius_px * base["width"] / base["resolution"][0]
    return Render(**base)


def splat_bound(pos: np.ndarray, st: Render, k: int = 1) -> np.ndarray:
    """The per-pixel bound on |splat - exact| of the module docstring, float64."""
    h = k * st.pixel_size
    interpolations = 1 if k == 1 else 2
    reach = math.sqrt(2) * h * interpolations
    within = lambda eps: render_reference(  # noqa: E731
        pos, replace(st, mode="cloudy", exposure=1.0, epsilon=eps)
    ).astype(np.float64)
    if st.mode == "smooth":
        per = st.exposure * (interpolations * h / math.sqrt(2) + SLACK_H * h)
        return per * within(st.epsilon + reach)
    # Particles in the annulus epsilon +- reach of the pixel.
    annulus = within(st.epsilon + reach) - within(max(st.epsilon - reach, 1e-300))
    return st.exposure * annulus


def assert_within_bound(image, pos, st, seed, k=1):
    exact = render_reference(pos, st).astype(np.float64)
    bound = splat_bound(pos, st, k) + RTOL * exact.max()
    err = np.abs(image.astype(np.float64) - exact)
    worst = np.unravel_index(np.argmax(err - bound), err.shape)
    assert np.all(err <= bound), (
        f"seed={seed}: pixel {worst} is {image[worst]!r}, exact {exact[worst]!r}, "
        f"bound {bound[worst]!r}"
    )
    return err, bound


@pytest.mark.parametrize("radius_px", [2.5, 6.0, 15.0, 31.0])
@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_splat_is_within_its_error_bound(runtime, seed, mode, radius_px):
    rng = np.random.default_rng(seed)
    st = settings(mode, radius_px)
    r = Renderer(runtime, st)
    assert r.method == "splat" and r.rasteriser.k == 1
    pos = draw_positions(rng, 300, st)
    result = r.render_positions_result(pos)
    assert result.nonfinite == 0
    assert result.image.dtype == np.float32 and result.image.shape == (43, 61)
    err, _ = assert_within_bound(result.image, pos, st, seed)
    if mode == "smooth":
        # And in the terms of the method's comment: relative to the image maximum, at
        # most h / sqrt(2) per overlapping particle over epsilon per particle's peak.
        exact = render_reference(pos, st)
        assert err.max() <= exact.max() * 1.0 / radius_px, f"seed={seed}"


def test_coarse_grid_is_within_the_doubled_bound(runtime, seed, monkeypatch):
    # Coarse steps start at 192 px of radius; lower that to get k = 3 on a small image.
    monkeypatch.setattr(render_splat, "PIXELS_PER_COARSE_STEP", 5.0)
    rng = np.random.default_rng(seed)
    st = settings("smooth", 16.0)
    r = Renderer(runtime, st)
    assert r.rasteriser.k == 3
    pos = draw_positions(rng, 300, st)
    assert_within_bound(r.render_positions(pos), pos, st, seed, k=3)


@pytest.mark.parametrize(("mode", "shift_px"), [("smooth", 1.0), ("cloudy", 3.0)])
def test_the_bound_would_catch_a_shifted_or_scaled_splat(runtime, seed, mode, shift_px):
    """The bound is tight enough to matter: the splat image is within it of the exact
    image of its particles, but not of the exact image of the particles moved by a
    pixel (smooth: a cone's slope is 1, past the 0.71 px bound; cloudy: 3 pixels, past
    the 1.41 px edge annulus), nor (smooth) of the exact image 10 % brighter. Sparse
    particles, so that overlaps do not average the difference away."""
    rng = np.random.default_rng(seed)
    st = settings(mode, 15.0)
    pos = draw_positions(rng, 12, st)
    image = Renderer(runtime, st).render_positions(pos).astype(np.float64)
    exact = render_reference(pos, st).astype(np.float64)
    bound = splat_bound(pos, st) + RTOL * exact.max()
    assert np.all(np.abs(image - exact) <= bound), f"seed={seed}"
    s = st.pixel_size * shift_px
    for dx, dy in ((s, 0.0), (0.0, s), (-s, 0.0), (0.0, -s)):
        moved = pos + np.array([dx, dy, 0.0], np.float32)
        shifted = render_reference(moved, st).astype(np.float64)
        assert np.any(np.abs(image - shifted) > bound), f"seed={seed}: shift {dx, dy}"
    if mode == "smooth":
        assert np.any(np.abs(image - 1.1 * exact) > bound), f"seed={seed}"


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_splat_is_deterministic_and_independent_of_particle_order(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode, 12.0, resolution=(64, 64))
    pos = rng.normal(st.center[0], 0.3, (20000, 3)).astype(np.float32)
    pos[:, 1] = rng.normal(st.center[1], 0.3, len(pos))
    r = Renderer(runtime, st)
    first = r.render_positions(pos)
    assert first.max() > 0
    for renderer in (r, Renderer(runtime, st)):
        assert renderer.render_positions(pos).tobytes() == first.tobytes(), f"seed={seed}"
    shuffled = pos[rng.permutation(len(pos))]
    assert r.render_positions(shuffled).tobytes() == first.tobytes(), f"seed={seed}"


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_particles_outside_the_view_within_epsilon_contribute(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode, 8.0)
    h = st.resolution[1]
    s = st.pixel_size
    cx, cy = st.center
    left, right = cx - st.width / 2, cx + st.width / 2
    top, bottom = cy + h * s / 2, cy - h * s / 2
    eps = st.epsilon
    # Uniform in the epsilon-wide frames just outside each edge.
    pos = np.concatenate([
        draw_positions(rng, 20, st, low=(left - eps, bottom), high=(left, top)),
        draw_positions(rng, 20, st, low=(right, bottom), high=(right + eps, top)),
        draw_positions(rng, 20, st, low=(left, top), high=(right, top + eps)),
        draw_positions(rng, 20, st, low=(left, bottom - eps), high=(right, bottom)),
    ])
    image = Renderer(runtime, st).render_positions(pos)
    for edge in (image[:, 0], image[:, -1], image[0, :], image[-1, :]):
        assert edge.max() > 0, f"seed={seed}"
    assert_within_bound(image, pos, st, seed)


def test_particles_far_outside_the_view_draw_nothing(runtime, seed):
    rng = np.random.default_rng(seed)
    st = settings("smooth", 8.0)
    cx, cy = st.center
    far = [1e30, -1e30, 3e38, -3e38, 1e20]
    pos = [[x, cy, 0] for x in far] + [[cx, y, 0] for y in far]
    # Beyond epsilon + sqrt(2) h of the left edge, and random far points.
    pos += [[cx - st.width / 2 - st.epsilon - 2 * st.pixel_size, cy, 0]]
    pos += [[x, y, 0] for x, y in rng.uniform(10, 20, (20, 2))]
    result = Renderer(runtime, st).render_positions_result(np.array(pos, np.float32))
    assert result.nonfinite == 0
    assert not result.image.any(), f"seed={seed}"


def test_non_finite_particles_are_counted_and_skipped_as_exact_does(runtime, seed):
    rng = np.random.default_rng(seed)
    st = settings("smooth", 10.0)
    good = draw_positions(rng, 100, st)
    bad = np.array(
        [[np.nan, 0, 0], [0, np.inf, 0], [-np.inf, 0, 0], [np.nan, np.nan, 0],
         [np.inf, -np.inf, 0]],
        np.float32,
    )
    z_nan = good[:3].copy()
    z_nan[:, 2] = np.nan  # z is not drawn: these are fine
    pos = np.concatenate([good[:50], bad, z_nan, good[50:]])
    splat = Renderer(runtime, st).render_positions_result(pos)
    exact = Renderer(runtime, replace(st, method="exact")).render_positions_result(pos)
    assert splat.nonfinite == exact.nonfinite == len(bad)
    assert np.isfinite(splat.image).all()
    expected = Renderer(runtime, st).render_positions(np.concatenate([good, z_nan]))
    assert splat.image.tobytes() == expected.tobytes(), f"seed={seed}"


def test_dead_particles_are_not_drawn(runtime, seed):
    rng = np.random.default_rng(seed)
    st = settings("smooth", 10.0)
    frame = 10
    pos = draw_positions(rng, 300, st)
    death = rng.choice([-1, 0, 5, 10, 11, 100], len(pos)).astype(np.int32)
    pos[death == 5, 0] = np.nan  # dead and non-finite: neither drawn nor counted
    alive = (death < 0) | (frame < death)
    r = Renderer(runtime, st, {"HAS_LIFETIME": True})
    assert r.method == "splat"
    result = r.render(upload(runtime, real4(pos)), len(pos), upload(runtime, death), frame)
    assert result.nonfinite == 0
    expected = Renderer(runtime, st).render_positions(pos[alive])
    assert result.image.tobytes() == expected.tobytes(), f"seed={seed}"
    assert_within_bound(result.image, pos[alive], st, seed)
    with pytest.raises(ValueError, match="particle_death"):
        r.render(upload(runtime, real4(pos)), len(pos), None, frame)


def test_double_precision_splat(runtime, seed):
    if not runtime.has_fp64:
        pytest.skip("the device has no fp64")
    rng = np.random.default_rng(seed)
    st = settings("smooth", 10.0)
    pos = draw_positions(rng, 300, st).astype(np.float64)
    r = Renderer(runtime, st, {"PRECISION_DOUBLE": True})
    image = r.render(upload(runtime, real4(pos, np.float64)), len(pos)).image
    assert_within_bound(image, pos, st, seed)


def test_auto_picks_exact_for_small_discs_and_splat_for_large_smooth_ones(runtime):
    threshold = render_splat.AUTO_MIN_RADIUS_PX
    # settings(w=512): pixel 2/512, exposure 0.7: a particle's bound is 1.9e-3 of white,
    # over a quarter grey level; exposure 0.1 brings it to 2.8e-4, under.
    dim = render_splat.AUTO_ABS_MIN_RADIUS_PX
    for radius, mode, method, exposure in [
        (2.0, "smooth", "exact", 0.7), (threshold * 0.99, "smooth", "exact", 0.7),
        (threshold, "smooth", "splat", 0.7), (150.0, "smooth", "splat", 0.7),
        (150.0, "cloudy", "exact", 0.7), (150.0, "cloudy", "exact", 0.1),
        (dim, "smooth", "splat", 0.1), (dim * 0.99, "smooth", "exact", 0.1),
        (2.0, "smooth", "exact", 1e-6),
    ]:
        st = settings(mode, radius, method="auto", w=512, exposure=exposure)
        r = Renderer(runtime, st)
        assert r.method == method, (radius, mode, r.method_reason)
        assert r.method_reason.startswith("auto")
    # Explicit choices are obeyed whatever the disc.
    assert Renderer(runtime, settings("cloudy", 150.0, w=512)).method == "splat"
    assert Renderer(runtime, settings("smooth", 150.0, w=512, method="exact")).method == "exact"


def test_auto_splat_at_its_threshold_is_within_a_grey_level(runtime, seed):
    """What auto promises: from 64 px of radius on, a lone particle's image is off by at
    most 1/256 of its peak (measured worst 0.25 px of 64; the proven bound is 0.71 px)."""
    rng = np.random.default_rng(seed)
    st = settings("smooth", render_splat.AUTO_MIN_RADIUS_PX, method="auto",
                  resolution=(160, 160), width=4.0)
    r = Renderer(runtime, st)
    assert r.method == "splat"
    peak = st.exposure * st.epsilon
    worst = 0.0
    for _ in range(8):
        one = rng.uniform(-0.3, 0.3, (1, 3)).astype(np.float32)
        one[0, :2] += st.center
        err = np.abs(r.render_positions(one).astype(np.float64) - render_reference(one, st))
        worst = max(worst, float(err.max()))
    assert worst <= peak / 256, f"seed={seed}: {worst / peak:.5f} of the peak"


def test_auto_splat_of_dim_discs_is_within_a_quarter_grey_level(runtime, seed):
    """What auto promises below 64 px: a lone particle's image is off by at most a
    quarter of an 8-bit grey level (1 is white) wherever auto takes the splat for it."""
    rng = np.random.default_rng(seed)
    st = settings("smooth", render_splat.AUTO_ABS_MIN_RADIUS_PX, method="auto",
                  resolution=(160, 160), width=4.0)
    st = replace(st, exposure=render_splat.AUTO_MAX_ABS_ERROR * math.sqrt(2) / st.pixel_size)
    r = Renderer(runtime, st)
    assert r.method == "splat", r.method_reason
    worst = 0.0
    for _ in range(8):
        one = rng.uniform(-0.3, 0.3, (1, 3)).astype(np.float32)
        one[0, :2] += st.center
        err = np.abs(r.render_positions(one).astype(np.float64) - render_reference(one, st))
        worst = max(worst, float(err.max()))
    assert worst <= 0.25 / 255 * (1 + 1e-5), f"seed={seed}: {worst * 255:.4f} grey levels"
    # and not trivially: the particle's peak is 16 sqrt(2) quarter levels, 5.7 levels.
    assert st.exposure * st.epsilon > 5 / 255


def test_unknown_method_is_refused(runtime):
    with pytest.raises(ValueError, match="method"):
        Renderer(runtime, settings(method="fast"))


def test_atomic_deposit_gives_the_same_bits(runtime, seed):
    """GPUs add with 64-bit atomics into one grid, CPUs into a grid per core: the same
    integers, so the same image bit for bit (run here whatever the device)."""
    if "cl_khr_int64_base_atomics" not in runtime.device.extensions:
        pytest.skip("the device has no 64-bit atomics")
    rng = np.random.default_rng(seed)
    st = settings("smooth", 10.0)
    pos = rng.normal(st.center[0], 0.4, (30000, 3)).astype(np.float32)
    pos[:, 1] = rng.normal(st.center[1], 0.4, len(pos))
    pos[::997, 0] = np.nan
    images = []
    for atomic in (False, True):
        r = Renderer(runtime, st, deposit_atomic=atomic)
        assert (r.rasteriser.atomic, "DEPOSIT_ATOMIC" in r.rasteriser.defines) == (atomic,) * 2
        images.append(r.render_positions_result(pos))
    assert images[0].nonfinite == images[1].nonfinite == len(pos[::997])
    assert images[0].image.tobytes() == images[1].image.tobytes(), f"seed={seed}"


def test_a_grid_too_big_for_the_device_falls_back_to_exact(runtime, monkeypatch):
    # Without coarse steps a 1e6-pixel radius needs a 2e6 x 2e6 grid.
    monkeypatch.setattr(render_splat, "PIXELS_PER_COARSE_STEP", 1e12)
    st = settings("smooth", 1e6, w=64)
    r = Renderer(runtime, st)
    assert r.method == "exact"
    assert "does not fit" in r.method_reason, r.method_reason


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_every_locate_width_gives_the_bits_of_one_lane(runtime, monkeypatch, seed, precision):
    """locate takes LANES particles per work item on CPUs (kernels/lanes.h): every width
    gives LANES = 1's image and non-finite count bit for bit, with dead, non-finite,
    far-away and on-the-edge particles and a count that leaves a partial group."""
    if precision == "float64" and not runtime.has_fp64:
        pytest.skip(f"{runtime.device_name} has no fp64")
    dtype = np.float64 if precision == "float64" else np.float32
    defines = {"HAS_LIFETIME": True, "PRECISION_DOUBLE": precision == "float64"}
    rng = np.random.default_rng(seed)
    st = settings("smooth", 10.0)
    pos = draw_positions(rng, 4099, st).astype(np.float64)
    pos[::37, 0] = np.nan
    pos[::41, 1] = np.inf
    pos[::43, 0] = 1e30
    pos[::47, :2] = st.center  # exactly on a node
    death = rng.choice([-1, 0, 5, 100], len(pos)).astype(np.int32)
    results = {}
    for lanes in (1, 4, 8, 16):
        monkeypatch.setenv("PARTICLES_LANES", str(lanes))
        r = Renderer(runtime, st, defines)
        got = r.render(upload(runtime, real4(pos, dtype)), len(pos), upload(runtime, death), 3)
        assert r.rasteriser._locate_lanes == lanes
        results[lanes] = (got.image.tobytes(), got.nonfinite)
    assert results[1][1] > 0
    for lanes, got in results.items():
        assert got == results[1], f"seed={seed}: LANES={lanes} differs from LANES=1"
