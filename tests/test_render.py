"""The tiled device renderer against the brute-force NumPy reference, and write_png.

Inputs are fresh random numbers each run; every assertion message carries the seed
(set PARTICLES_TEST_SEED to replay one).

Tolerances, and why:

* Particle positions are drawn so that no pixel centre lies within BOUNDARY_MARGIN of
  a particle's disc edge (|d - epsilon| >= 2e-5 scene units). The kernel's float32
  distance (a few ulps of coordinates of magnitude <= 4, i.e. < 2e-6) can then never
  put a pair on the other side of ``d < epsilon`` than the float64 reference, so the
  set of hits is exactly the reference's.
* cloudy: a pixel is (exact hit count) * exposure, rounded once to float32: rtol 1e-6.
* smooth: each hit's ``exposure * (epsilon - d)`` carries the same float32 distance
  error plus the 2^-30 * epsilon fixed-point rounding, so a pixel may be off by
  ``hits * exposure * 2e-6`` (SMOOTH_ATOL_PER_HIT), plus 1e-6 relative for the final
  float32 conversions.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest
from PIL import Image

from particles.reference.render import pixel_centres, render_reference
from particles.render import Renderer, RenderResult
from particles.scene.model import Render
from particles.sinks.png import to_gray8, write_png

BOUNDARY_MARGIN = 2e-5
SMOOTH_ATOL_PER_HIT = 2e-6
RTOL = 1e-6


def settings(mode: str = "smooth", **kw) -> Render:
    # The exact renderer, explicitly: these tests compare it with the reference to
    # rounding (auto would choose it for these small discs anyway).
    base = dict(
        mode=mode, epsilon=0.13, exposure=0.7, resolution=(37, 23), center=(0.11, -0.07),
        width=1.9, method="exact",
    )
    base.update(kw)
    return Render(**base)


def boundary_distance(xy: np.ndarray, st: Render) -> np.ndarray:
    """Per particle, the smallest |d - epsilon| over all pixel centres (float64)."""
    xs, ys = pixel_centres(st)
    d = np.hypot(xy[:, 0, None, None] - xs[None, None, :], xy[:, 1, None, None] - ys[None, :, None])
    return np.abs(d - st.epsilon).reshape(len(xy), -1).min(axis=1)


def draw_positions(
    rng: np.random.Generator, n: int, st: Render, low=None, high=None
) -> np.ndarray:
    """``n`` float32 positions (n, 3), uniform in [low, high] (default: the view grown
    by epsilon on each side, so discs cross its edges), none near a disc boundary."""
    w, h = st.resolution
    half_w, half_h = st.width / 2, st.width * h / w / 2
    cx, cy = st.center
    if low is None:
        low = (cx - half_w - st.epsilon * 1.5, cy - half_h - st.epsilon * 1.5)
    if high is None:
        high = (cx + half_w + st.epsilon * 1.5, cy + half_h + st.epsilon * 1.5)
    kept: list[np.ndarray] = []
    total = 0
    while total < n:
        cand = np.zeros((2 * n + 8, 3), np.float32)
        cand[:, 0] = rng.uniform(low[0], high[0], len(cand))
        cand[:, 1] = rng.uniform(low[1], high[1], len(cand))
        cand[:, 2] = rng.uniform(-1, 1, len(cand))
        good = cand[boundary_distance(cand[:, :2].astype(np.float64), st) >= BOUNDARY_MARGIN]
        kept.append(good)
        total += len(good)
    return np.concatenate(kept)[:n]


def assert_matches_reference(image: np.ndarray, pos: np.ndarray, st: Render, seed: int) -> None:
    ref = render_reference(pos, st)
    assert image.shape == ref.shape == (st.resolution[1], st.resolution[0])
    assert image.dtype == np.float32
    if st.mode == "cloudy":
        np.testing.assert_allclose(image, ref, rtol=RTOL, atol=0, err_msg=f"seed={seed}")
    else:
        hits = render_reference(pos, replace(st, mode="cloudy", exposure=1.0))
        atol = hits.astype(np.float64) * abs(st.exposure) * SMOOTH_ATOL_PER_HIT
        err = np.abs(image.astype(np.float64) - ref)
        bound = atol + RTOL * np.abs(ref)
        worst = np.unravel_index(np.argmax(err - bound), err.shape)
        assert np.all(err <= bound), (
            f"seed={seed}: pixel {worst} is {image[worst]!r}, reference {ref[worst]!r}, "
            f"{hits[worst]:.0f} hits"
        )


def upload(runtime, array: np.ndarray) -> cl.Buffer:
    return cl.Buffer(
        runtime.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=array
    )


def real4(pos: np.ndarray, dtype=np.float32) -> np.ndarray:
    out = np.zeros((len(pos), 4), dtype)
    out[:, :3] = pos
    return out


# -- against the reference ----------------------------------------------------------


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_matches_reference_small_non_square_image(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode)
    pos = draw_positions(rng, 400, st)
    r = Renderer(runtime, st)
    result = r.render_positions_result(pos)
    assert isinstance(result, RenderResult)
    assert result.nonfinite == 0
    assert result.image.max() > 0, f"seed={seed}"
    assert_matches_reference(result.image, pos, st, seed)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_every_tile_and_vector_layout_gives_the_same_bits(runtime, seed, mode):
    """Tile edge and pixels per work item (the GPU's scalar path included) are
    implementation choices: the image must not depend on them, bit for bit."""
    rng = np.random.default_rng(seed)
    st = settings(mode, resolution=(45, 19), epsilon=0.2)
    pos = draw_positions(rng, 300, st)
    images = []
    for tile, vec in [(16, 16), (16, 1), (8, 4), (32, 16), (4, 2)]:
        r = Renderer(runtime, st, tile_size=tile, pixel_vector=vec)
        assert (r.tile_size, r.pixel_vector) == (tile, vec)
        images.append(r.render_positions(pos))
    for tile_image in images[1:]:
        assert tile_image.tobytes() == images[0].tobytes(), f"seed={seed}"
    assert_matches_reference(images[0], pos, st, seed)


def test_the_environment_chooses_the_pixels_per_work_item(runtime, monkeypatch):
    """PARTICLES_PIXEL_VEC overrides the device's choice (as PARTICLES_LANES does the
    integrators'): the Oclgrind check runs one pixel a work item on a CPU device."""
    st = settings("smooth", resolution=(45, 19), epsilon=0.2)
    monkeypatch.setenv("PARTICLES_PIXEL_VEC", "1")
    assert Renderer(runtime, st).pixel_vector == 1
    monkeypatch.setenv("PARTICLES_PIXEL_VEC", "4")
    assert Renderer(runtime, st).pixel_vector == 4


def test_a_renderer_builds_the_programs_it_is_given(runtime, seed):
    """A simulation's renderer builds its build's programs as they are: given programs
    marked with a define of their own, exactly those are built and the image is the
    same (the renderer derives no defines of its own to drift from the plan)."""
    from particles.plan import ProgramBuild
    from particles.render.pipeline import render_plan

    st = settings("smooth", resolution=(45, 19), epsilon=0.2)
    plan = render_plan(st, runtime.traits, {"HAS_LIFETIME": True})
    marked = [ProgramBuild(p.source, {**p.defines, "AS_PLANNED": True}, p.when)
              for p in plan.part.programs]
    r = Renderer(runtime, st, {"HAS_LIFETIME": True}, programs=marked)
    pos = draw_positions(np.random.default_rng(seed), 50, st)
    death = np.full(len(pos), -1, np.int32)
    image = r.render(upload(runtime, real4(pos)), len(pos), upload(runtime, death)).image
    for p in marked:
        assert (p.source, runtime.options(p.defines)) in runtime._programs, p.source
    expected = Renderer(runtime, st, {"HAS_LIFETIME": True}).render_positions(pos)
    assert image.tobytes() == expected.tobytes(), f"seed={seed}"


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_particle_exactly_on_a_pixel_centre(runtime, seed, mode):
    # Pixel size 1/16 and centre 0: pixel centres are exact binary fractions.
    w = 37
    st = settings(mode, width=w / 16, center=(0.0, 0.0), epsilon=0.2)
    xs, ys = pixel_centres(st)
    r_, c_ = 7, 30
    pos = np.array([[xs[c_], ys[r_], 0.0]], np.float32)
    assert float(pos[0, 0]) == xs[c_] and float(pos[0, 1]) == ys[r_]
    image = Renderer(runtime, st).render_positions(pos)
    full = st.exposure * (st.epsilon if mode == "smooth" else 1.0)
    assert image[r_, c_] == pytest.approx(full, rel=1e-6)
    assert image[r_, c_] == image.max()
    # epsilon 0.2 = 3.2 pixels: the neighbours within 3 pixels are lit, none further.
    assert image[r_, c_ - 3] > 0 and image[r_ + 3, c_] > 0
    assert image[r_, c_ - 4] == 0 and image[r_ - 4, c_] == 0
    assert_matches_reference(image, pos, st, seed)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_discs_partly_outside_the_view_still_light_the_pixels_they_cover(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode)
    w, h = st.resolution
    s = st.width / w
    cx, cy = st.center
    left, right = cx - st.width / 2, cx + st.width / 2
    top, bottom = cy + h * s / 2, cy - h * s / 2
    eps = st.epsilon
    # Centres outside each edge and corner but within epsilon of it.
    outside = np.array(
        [
            [left - 0.4 * eps, cy, 0], [right + 0.5 * eps, cy + 0.1, 0],
            [cx, top + 0.3 * eps, 0], [cx - 0.2, bottom - 0.6 * eps, 0],
            [left - 0.3 * eps, top + 0.3 * eps, 0], [right + 0.2 * eps, bottom - 0.2 * eps, 0],
        ],
        np.float32,
    )
    outside = outside[boundary_distance(outside[:, :2].astype(np.float64), st) >= BOUNDARY_MARGIN]
    jitter = draw_positions(rng, 50, st, low=(left - eps, top), high=(right + eps, top + eps))
    pos = np.concatenate([outside, jitter])
    image = Renderer(runtime, st).render_positions(pos)
    assert image[:, 0].max() > 0 and image[0, :].max() > 0, f"seed={seed}"
    assert_matches_reference(image, pos, st, seed)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_particles_entirely_outside_the_view_draw_nothing(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode)
    eps = st.epsilon
    cx, cy = st.center
    far = [1e30, -1e30, 3e38, -3e38, 1e20]
    pos = [[x, cy, 0] for x in far] + [[cx, y, 0] for y in far] + [[1e30, -1e30, 0]]
    # Just beyond epsilon of an edge: the bounding box overlaps, the disc does not.
    w, h = st.resolution
    s = st.width / w
    corner = (cx - st.width / 2 - 0.75 * eps, cy + h * s / 2 + 0.75 * eps)  # 1.06 eps away
    pos += [[corner[0], corner[1], 0], [cx - st.width / 2 - 1.01 * eps, cy, 0]]
    pos += [[x, y, 0] for x, y in rng.uniform(10, 20, (20, 2))]
    image_result = Renderer(runtime, st).render_positions_result(np.array(pos, np.float32))
    assert image_result.nonfinite == 0
    assert not image_result.image.any(), f"seed={seed}"


def test_count_zero_and_one(runtime, seed):
    rng = np.random.default_rng(seed)
    st = settings("smooth")
    r = Renderer(runtime, st)
    buf = upload(runtime, real4(np.zeros((4, 3))))
    empty = r.render(buf, 0)
    assert empty.nonfinite == 0
    assert empty.image.shape == (23, 37) and empty.image.dtype == np.float32
    assert not empty.image.any()
    assert not r.render_positions(np.zeros((0, 3))).any()
    with pytest.raises(ValueError, match="particle_pos"):
        r.render(buf, 5)  # the buffer has 4 slots
    one = draw_positions(rng, 1, st)
    image = r.render(upload(runtime, real4(one)), 1).image
    assert_matches_reference(image, one, st, seed)
    inside = np.array([[st.center[0] + 0.01, st.center[1] - 0.02, 0.5]], np.float32)
    assert boundary_distance(inside[:, :2].astype(np.float64), st)[0] >= BOUNDARY_MARGIN
    image = r.render(upload(runtime, real4(inside)), 1).image
    assert image.max() > 0
    assert_matches_reference(image, inside, st, seed)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_many_particles_crowding_one_tile(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode, epsilon=0.05)
    w, h = st.resolution
    s = st.width / w
    left, top = st.center[0] - st.width / 2, st.center[1] + h * s / 2
    # Pixels 3..9 of the top-left tile, and their discs, hold every particle.
    lo, hi = (left + 3 * s, top - 9 * s), (left + 9 * s, top - 3 * s)
    pos = draw_positions(rng, 6000, st, low=lo, high=hi)
    image = Renderer(runtime, st).render_positions(pos)
    assert_matches_reference(image, pos, st, seed)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_chunked_render_equals_unchunked_bit_for_bit(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode, resolution=(70, 41), epsilon=0.2)
    pos = draw_positions(rng, 800, st)
    whole = Renderer(runtime, st)
    # The smallest budget there is: one tile-count's worth of entries per chunk.
    tiny = Renderer(runtime, st, list_budget_bytes=1)
    a = whole.render_positions(pos)
    b = tiny.render_positions(pos)
    assert whole.chunks_last_frame == 1
    assert tiny.chunks_last_frame > 50, tiny.chunks_last_frame
    assert a.tobytes() == b.tobytes(), f"seed={seed}"
    # Again, with the chunk size the first frame learnt.
    assert tiny.render_positions(pos).tobytes() == a.tobytes(), f"seed={seed}"
    assert_matches_reference(a, pos, st, seed)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_render_is_deterministic(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode, resolution=(64, 64), epsilon=0.3)
    # Many particles over few tiles: the atomics' fill order varies from run to run.
    pos = rng.normal(st.center[0], 0.2, (20000, 3)).astype(np.float32)
    pos[:, 1] = rng.normal(st.center[1], 0.2, len(pos))
    r = Renderer(runtime, st)
    first = r.render_positions(pos)
    for renderer in (r, Renderer(runtime, st)):
        assert renderer.render_positions(pos).tobytes() == first.tobytes(), f"seed={seed}"
    # Reversing the particles reverses every list's order; integer sums don't care.
    assert r.render_positions(pos[::-1].copy()).tobytes() == first.tobytes(), f"seed={seed}"


def test_non_finite_particles_are_counted_and_skipped(runtime, seed):
    rng = np.random.default_rng(seed)
    st = settings("smooth")
    good = draw_positions(rng, 100, st)
    bad = np.array(
        [
            [np.nan, 0, 0], [0, np.inf, 0], [-np.inf, 0, 0], [np.nan, np.nan, 0],
            [np.inf, -np.inf, 0],
        ],
        np.float32,
    )
    z_nan = good[:3].copy()
    z_nan[:, 2] = np.nan  # z is not drawn: these are fine
    pos = np.concatenate([good[:50], bad, z_nan, good[50:]])
    result = Renderer(runtime, st).render_positions_result(pos)
    assert result.nonfinite == len(bad)
    assert np.isfinite(result.image).all()
    expected = Renderer(runtime, st).render_positions(np.concatenate([good, z_nan]))
    assert result.image.tobytes() == expected.tobytes(), f"seed={seed}"


def test_lifetimes_draw_only_live_slots(runtime, seed):
    rng = np.random.default_rng(seed)
    st = settings("cloudy")
    frame = 10
    pos = draw_positions(rng, 300, st)
    death = rng.choice([-1, 0, 5, 10, 11, 100], len(pos)).astype(np.int32)
    pos[death == 5, 0] = np.nan  # dead and non-finite: neither drawn nor counted
    alive = (death < 0) | (frame < death)
    r = Renderer(runtime, st, {"HAS_LIFETIME": True})
    result = r.render(upload(runtime, real4(pos)), len(pos), upload(runtime, death), frame)
    assert result.nonfinite == 0
    assert_matches_reference(result.image, pos[alive], st, seed)
    with pytest.raises(ValueError, match="particle_death"):
        r.render(upload(runtime, real4(pos)), len(pos), None, frame)
    # Host data has no lifetimes: every row is drawn.
    finite = np.isfinite(pos[:, 0])
    assert_matches_reference(r.render_positions(pos[finite]), pos[finite], st, seed)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_exposure_and_epsilon_scaling(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = settings(mode)
    pos = draw_positions(rng, 200, st)
    base = Renderer(runtime, st).render_positions(pos)
    # Exposure is a pure factor (and a power of two scales exactly).
    doubled = Renderer(runtime, replace(st, exposure=2 * st.exposure))
    assert doubled.render_positions(pos).tobytes() == (2 * base).tobytes(), f"seed={seed}"
    # Scaling the whole scene by 2 (positions, view, epsilon): cloudy counts are
    # unchanged, smooth's epsilon - d doubles.
    big = replace(
        st, epsilon=2 * st.epsilon, width=2 * st.width,
        center=(2 * st.center[0], 2 * st.center[1]),
    )
    scaled = Renderer(runtime, big).render_positions(2 * pos)
    factor = 2.0 if mode == "smooth" else 1.0
    np.testing.assert_allclose(scaled, factor * base, rtol=1e-5, atol=1e-6, err_msg=f"seed={seed}")
    # Other epsilons against the reference.
    for eps in (0.02, 0.3):
        other = replace(st, epsilon=eps)
        pts = draw_positions(rng, 200, other)
        assert_matches_reference(Renderer(runtime, other).render_positions(pts), pts, other, seed)


def test_row_zero_is_the_top_and_y_is_up(runtime):
    st = settings("cloudy", resolution=(40, 30), center=(0.0, 0.0), width=4.0, epsilon=0.3)
    image = Renderer(runtime, st).render_positions(np.array([[-1.0, 0.8, 0.0]], np.float32))
    rows, cols = np.nonzero(image)
    assert len(rows) > 0
    assert rows.max() < 15 and cols.max() < 20  # upper-left quadrant of the array
    # Its centre: column (x + 2) / 0.1 - 0.5 = 9.5, row (1.5 - y) / 0.1 - 0.5 = 6.5.
    assert rows.mean() == pytest.approx(6.5) and cols.mean() == pytest.approx(9.5)


def test_double_precision(runtime, seed):
    if not runtime.has_fp64:
        pytest.skip("the device has no fp64")
    rng = np.random.default_rng(seed)
    st = settings("smooth")
    pos = draw_positions(rng, 300, st).astype(np.float64)
    r = Renderer(runtime, st, {"PRECISION_DOUBLE": True})
    assert r.real == np.float64
    image = r.render(upload(runtime, real4(pos, np.float64)), len(pos)).image
    assert_matches_reference(image, pos, st, seed)
    assert_matches_reference(r.render_positions(pos), pos, st, seed)


@pytest.mark.parametrize(
    "change",
    [{"epsilon": 0.0}, {"epsilon": -1.0}, {"width": 0.0}, {"epsilon": float("nan")},
     {"resolution": (0, 10)}, {"mode": "sparkly"}, {"exposure": float("inf")},
     {"epsilon": 1e-300}],
)
def test_impossible_settings_are_refused(runtime, change):
    with pytest.raises(ValueError):  # SceneError is a ValueError
        Renderer(runtime, settings(**change))


# -- write_png ----------------------------------------------------------------------


def test_png_mapping_clips_and_rounds_half_up():
    img = np.array([[-1.0, 0.0, 1 / 255, 0.5, 1.0, 2.0, np.inf, np.nan]], np.float32)
    assert to_gray8(img).tolist() == [[0, 0, 1, 128, 255, 255, 255, 0]]
    # 127.5 / 255 is the half-way point between 127 and 128: it rounds up.
    assert to_gray8(np.array([[127.5 / 255, 126.49 / 255]])).tolist() == [[128, 126]]


def test_write_png_is_greyscale_and_atomic(tmp_path: Path, seed, monkeypatch):
    rng = np.random.default_rng(seed)
    img = rng.uniform(-0.2, 1.2, (23, 37)).astype(np.float32)
    path = tmp_path / "frame_0001.png"
    write_png(path, img)
    with Image.open(path) as im:
        assert im.mode == "L" and im.size == (37, 23)
        data = np.asarray(im)
    expected = np.floor(np.clip(img.astype(np.float64), 0, 1) * 255 + 0.5).astype(np.uint8)
    assert np.array_equal(data, expected), f"seed={seed}"
    # Overwriting replaces the file whole and leaves no temporary behind.
    write_png(str(path), np.ones((23, 37)))
    with Image.open(path) as im:
        assert np.asarray(im).min() == 255
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame_0001.png"]

    # A crash while encoding keeps the old frame and removes the temporary.
    def crash(*args, **kwargs):
        raise OSError("disk on fire")

    monkeypatch.setattr(Image.Image, "save", crash)
    with pytest.raises(OSError, match="disk on fire"):
        write_png(path, np.zeros((23, 37)))
    with Image.open(path) as im:
        assert np.asarray(im).min() == 255
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frame_0001.png"]
    with pytest.raises(ValueError):
        write_png(tmp_path / "bad.png", np.zeros((2, 3, 4)))
