"""Colour, cameras, fades, the preview and the depth image, against NumPy.

Every comparison is with a brute-force evaluation (every pixel against every particle,
float64) on fresh random inputs; the seed is in every failure message. The pinhole
camera is written out here again from the issue's formulas, independently of
particles.scene.camera, and the device's projection is held to both.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import SYSTEMS
from particles.look import Look, look_of, tint_reference
from particles.reference.render import render_screen_reference
from particles.render import Renderer
from particles.render.preview import PREVIEW_COLOR, dot_mask, preview_reference
from particles.render.splat import TINT_ONE
from particles.scene.camera import camera_at
from particles.scene.loader import from_dict
from particles.scene.model import CameraSpec, Render
from particles.simulation import Simulation
from test_render import real4, upload

#: Exact renders are fixed point (2^-30 of a particle's peak per hit), but the device
#: projects in float32 (a camera's rotation: ~1e-6 relative of coordinates of a few
#: units, ~1e-5 pixel here), so a smooth hit's weight can differ by ~1e-5 of its peak:
#: relative to the image's largest value.
RTOL_EXACT = 2e-5

COLOUR = Look(channels=3, tinted=True, emitter_colors=True, births=False, by=None,
              fade_in=0.0, fade_out=0.0)
GREY_FADE = Look(channels=1, tinted=True, emitter_colors=False, births=True, by=None,
                 fade_in=2.0, fade_out=0.0)


def pinhole(q: np.ndarray, position, look_at, up, fov_deg: float, w: int, h: int,
            epsilon: float):
    """The issue's pinhole, written out: columns, rows, depths and disc radii (pixels)."""
    position = np.asarray(position, float)
    f = np.asarray(look_at, float) - position
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, float))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(q, float) - position
    xc, yc, zc = d @ r, d @ u, d @ f
    t = math.tan(math.radians(fov_deg) / 2)
    aspect = w / h
    with np.errstate(divide="ignore", invalid="ignore"):
        col = (xc / (zc * t * aspect) + 1) / 2 * w - 0.5
        row = (1 - yc / (zc * t)) / 2 * h - 0.5
        radius = np.where(zc > epsilon, epsilon / (zc * t) * h / 2, 0.0)
    return col, row, zc, radius


def perspective(mode="smooth", **kw) -> Render:
    base = dict(mode=mode, epsilon=0.06, exposure=0.7, resolution=(67, 45), method="exact",
                camera=CameraSpec(projection="perspective", position=(0.4, 0.6, 2.5),
                                  look_at=(0.05, -0.1, 0.0), up=(0.0, 1.0, 0.0), fov=50.0))
    base.update(kw)
    return Render(**base)


def orthographic(mode="smooth", **kw) -> Render:
    base = dict(mode=mode, epsilon=0.09, exposure=0.7, resolution=(61, 43), method="exact",
                center=(0.11, -0.07), width=2.0)
    base.update(kw)
    return Render(**base)


def random_scene(rng: np.random.Generator, n: int) -> np.ndarray:
    pos = rng.uniform(-1.0, 1.0, (n, 3))
    pos[:, 2] *= 0.8
    return pos


def tinted_render(runtime, st: Render, pos: np.ndarray, weights: np.ndarray, look: Look
                  ) -> np.ndarray:
    """Project ``pos`` on the device, then rasterise with ``weights`` as the tint."""
    r = Renderer(runtime, st, look=look)
    pos_buf = upload(runtime, real4(pos))
    screen = r.project(pos_buf, len(pos), None, 0, False)
    tint = np.zeros((len(pos), 4), np.float32)
    tint[:, : weights.shape[1]] = weights
    return r.rasterise(screen, len(pos), upload(runtime, tint)).image


def near_edges(u, v, rad, resolution, within=1e-3) -> np.ndarray:
    """(h, w): pixel centres within ``within`` px of a disc's edge, where the device's
    float32 projection may put them on the other side (a cloudy disc's whole exposure)."""
    w, h = resolution
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    out = np.zeros((h, w), bool)
    for i in np.flatnonzero(rad > 0):
        out |= np.abs(np.hypot(cols - u[i], rows - v[i]) - rad[i]) < within
    return out


def assert_close(image, ref, seed, rtol=RTOL_EXACT, exclude=None):
    err = np.abs(image.astype(np.float64) - ref)
    if exclude is not None:
        err[exclude] = 0.0
    tol = rtol * max(float(np.abs(ref).max()), 1e-30)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= tol, f"seed={seed}: {worst} {image[worst]!r} vs {ref[worst]!r}"


# -- the camera ------------------------------------------------------------------------


def test_camera_matches_the_pinhole_formula_disc_sizes_included(seed):
    rng = np.random.default_rng(seed)
    st = perspective()
    q = random_scene(rng, 500)
    cam = camera_at(st, 0.0)
    u, v, z, rad = cam.project(q, st.resolution, st.epsilon)
    w, h = st.resolution
    c = st.camera
    col, row, zc, radius = pinhole(q, c.position, c.look_at, c.up, c.fov, w, h, st.epsilon)
    seen = radius > 0
    assert seen.sum() > 400, f"seed={seed}"
    np.testing.assert_allclose(u[seen], col[seen], rtol=0, atol=1e-9, err_msg=f"seed={seed}")
    np.testing.assert_allclose(v[seen], row[seen], rtol=0, atol=1e-9, err_msg=f"seed={seed}")
    np.testing.assert_allclose(z, zc, rtol=0, atol=1e-12, err_msg=f"seed={seed}")
    np.testing.assert_allclose(rad, radius, rtol=1e-12, atol=0, err_msg=f"seed={seed}")


def test_device_projection_matches_numpy(runtime, seed):
    rng = np.random.default_rng(seed)
    st = perspective()
    q = random_scene(rng, 300)
    q[:40] = np.array([0.4, 0.6, 4.0]) + rng.normal(0, 0.3, (40, 3))  # behind the camera
    r = Renderer(runtime, st)
    screen_buf = r.project(upload(runtime, real4(q)), len(q), None, 0, False)
    screen = np.empty((len(q), 4), np.float32)
    import pyopencl as cl

    cl.enqueue_copy(runtime.queue, screen, screen_buf)
    u, v, z, rad = camera_at(st, 0.0).project(q, st.resolution, st.epsilon)
    seen = rad > 0
    assert not seen[:40].any() and (screen[:40, 3] == 0).all(), f"seed={seed}"
    np.testing.assert_allclose(screen[seen, 0], u[seen], atol=2e-4, err_msg=f"seed={seed}")
    np.testing.assert_allclose(screen[seen, 1], v[seen], atol=2e-4, err_msg=f"seed={seed}")
    np.testing.assert_allclose(screen[seen, 2], z[seen], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(screen[seen, 3], rad[seen], rtol=1e-5)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_perspective_render_matches_brute_force(runtime, seed, mode):
    rng = np.random.default_rng(seed)
    st = perspective(mode)
    q = random_scene(rng, 400)
    r = Renderer(runtime, st)
    image = r.render_positions(q)
    u, v, _z, rad = camera_at(st, 0.0).project(q.astype(np.float32), st.resolution, st.epsilon)
    ref = render_screen_reference(u, v, rad, st)
    assert image.shape == (45, 67)
    assert_close(image, ref, seed, exclude=near_edges(u, v, rad, st.resolution))


def test_particles_behind_the_camera_are_not_drawn(runtime):
    st = perspective()
    behind = np.array([[0.4, 0.6, 3.5], [0.8, 1.2, 5.0], [0.4, 0.6, 2.5]])  # last: at it
    assert not Renderer(runtime, st).render_positions(behind).any()


def test_an_orthographic_camera_is_the_original_view_turned(runtime, seed):
    """Orthographic from +z looking down -z, width w, is the original view of that width."""
    rng = np.random.default_rng(seed)
    flat = orthographic()
    cam = replace(flat, camera=CameraSpec(projection="orthographic",
                                          position=(0.11, -0.07, 5.0),
                                          look_at=(0.11, -0.07, 0.0), up=(0, 1, 0), width=2.0))
    q = random_scene(rng, 300)
    a = Renderer(runtime, flat).render_positions(q)
    b = Renderer(runtime, cam).render_positions(q)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-5 * a.max(), err_msg=f"seed={seed}")


def test_a_camera_on_a_curve_moves():
    slide = {"keys": [[0, 0.0], [10, 0.5]], "interpolation": "linear"}
    doc = {"initialParticles": {"particles": [{"position": [0, 0, 0]}]},
           "render": {"resolution": [32, 32], "camera": {
               "projection": "orthographic", "width": 2.0, "lookAt": [slide, 0, 0],
               "position": [slide, 0, 1]}}}
    system = from_dict(doc)
    assert camera_at(system.render, 0.0).position[0] == 0.0
    assert camera_at(system.render, 10.0).position[0] == pytest.approx(0.5)
    assert camera_at(system.render, 5.0).position[0] == pytest.approx(0.25)


# -- colour ----------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
@pytest.mark.parametrize("view", ["orthographic", "perspective"])
def test_colour_is_each_channel_summed_with_its_weight(runtime, seed, mode, view):
    rng = np.random.default_rng(seed)
    st = (orthographic if view == "orthographic" else perspective)(mode)
    q = random_scene(rng, 350)
    q[::53, 0] = np.nan
    weights = rng.uniform(0, 1, (len(q), 3))
    weights[::7] = 0.0
    image = tinted_render(runtime, st, q, weights, COLOUR)
    u, v, _z, rad = camera_at(st, 0.0).project(q.astype(np.float32), st.resolution, st.epsilon)
    ref = render_screen_reference(u, v, rad, st, weights.astype(np.float32))
    assert image.shape == (*st.resolution[::-1], 3)
    edges = near_edges(u, v, rad, st.resolution)
    assert edges.mean() < 0.01
    assert_close(image, ref, seed, exclude=np.repeat(edges[:, :, None], 3, axis=2))


def test_a_grey_tint_keeps_one_channel(runtime, seed):
    rng = np.random.default_rng(seed)
    st = orthographic()
    q = random_scene(rng, 200)
    weights = rng.uniform(0, 1, (len(q), 1))
    image = tinted_render(runtime, st, q, weights, GREY_FADE)
    u, v, _z, rad = camera_at(st, 0.0).project(q.astype(np.float32), st.resolution, st.epsilon)
    assert image.shape == st.resolution[::-1]
    assert_close(image, render_screen_reference(u, v, rad, st, weights.astype(np.float32)),
                 seed)


def test_white_weights_give_the_grey_image_in_every_channel(runtime, seed):
    rng = np.random.default_rng(seed)
    st = orthographic()
    q = random_scene(rng, 300)
    grey = Renderer(runtime, st).render_positions(q)
    colour = tinted_render(runtime, st, q, np.ones((len(q), 3)), COLOUR)
    for c in range(3):
        assert_close(colour[:, :, c], grey.astype(np.float64), seed)


def test_splat_colour_is_within_its_bound_per_channel(runtime, seed):
    """Per channel: the grey splat's bound (kernels/render_splat.cl) for the particles
    weighted by that channel, plus the tint's quantisation to 1/1023 (half a level, times
    a particle's peak, per particle covering the pixel)."""
    rng = np.random.default_rng(seed)
    st = orthographic(epsilon=20 * 2.0 / 61, method="splat")
    q = random_scene(rng, 300)
    weights = rng.uniform(0, 1, (len(q), 3))
    image = tinted_render(runtime, st, q, weights, COLOUR)
    u, v, _z, rad = camera_at(st, 0.0).project(q.astype(np.float32), st.resolution, st.epsilon)
    ref = render_screen_reference(u, v, rad, st, weights)
    h = st.pixel_size
    reach = render_screen_reference(u, v, rad + math.sqrt(2) + 1e-3,
                                    replace(st, mode="cloudy", exposure=1.0))
    per_particle = st.exposure * (h / math.sqrt(2) + 1e-3 * h)
    quant = st.exposure * st.epsilon * 0.5 / TINT_ONE
    for c in range(3):
        covered = render_screen_reference(u, v, rad + math.sqrt(2) + 1e-3,
                                          replace(st, mode="cloudy", exposure=1.0),
                                          weights[:, c:c + 1])
        bound = per_particle * covered + quant * reach + 1e-6 * ref.max()
        err = np.abs(image[:, :, c] - ref[:, :, c])
        assert (err <= bound).all(), f"seed={seed}: channel {c}, worst {err.max()}"


def test_splat_colour_is_deterministic(runtime, seed):
    rng = np.random.default_rng(seed)
    st = orthographic(epsilon=20 * 2.0 / 61, method="splat")
    q = random_scene(rng, 2000)
    weights = rng.uniform(0, 1, (len(q), 3))
    order = rng.permutation(len(q))
    a = tinted_render(runtime, st, q, weights, COLOUR)
    b = tinted_render(runtime, st, q[order], weights[order], COLOUR)
    assert a.tobytes() == b.tobytes(), f"seed={seed}"


# -- the look through a simulation: emitter colours, ramps, fades ---------------------


def _emitting(render: dict, seed: int, integrator: str = "rk4") -> dict:
    return {
        "seed": seed,
        "integration": {"kernel": integrator, "timestep": 0.02},
        "forces": [{"kernel": "wind", "strength": 1.5, "particle": {"x": 0.3, "y": -1, "z": 0}}],
        "emitters": [
            {"particle": {"x": -0.3, "y": 0.2, "z": 0.0}, "birthRate": 40, "lifetime": 14,
             "initialVelocity": 1.2, "initialVelocityNoise": 0.6, "emissionAngleStart": 0,
             "emissionAngleEnd": 6.283, "color": "#ff8020", "name": "warm"},
            {"particle": {"x": 0.3, "y": 0.0, "z": 0.2}, "birthRate": 25, "lifetime": 9,
             "initialVelocity": 0.8, "emissionAngleStart": 0, "emissionAngleEnd": 6.283,
             "color": [0.2, 0.4, 1.0]},
        ],
        "render": {"resolution": [72, 56], "epsilon": 0.09, "exposure": 0.4,
                   "center": [0.0, 0.0], "width": 2.6, "method": "exact", **render},
    }


def _reference_frame(sim: Simulation) -> np.ndarray:
    system = sim.system
    st = system.render
    cam = camera_at(st, float(sim.frame))
    u, v, z, rad = cam.project(sim.positions.astype(np.float32), st.resolution, st.epsilon)
    slots = sim.emitters.slots
    death = slots.slot_death[: sim.count][sim.alive_mask]
    remaining = np.where(death >= 0, death + 1.0 - sim.frame, np.inf)
    speeds = None
    if look_of(system).by == "speed":
        if sim.state.buffers.stores_velocity:
            speeds = np.linalg.norm(sim.velocities, axis=1)
        else:  # the tint pass's first-order difference (kernels/tint.cl)
            pos = sim.download("particle_pos")[:, :3].astype(np.float64)
            prev = sim.download("particle_prev_pos")[:, :3].astype(np.float64)
            speeds = np.linalg.norm((pos - prev) / float(sim.dt_prev), axis=1)[sim.alive_mask]
    weights = tint_reference(system, colors=sim.colors if look_of(system).emitter_colors
                             else None, ages=sim.ages, speeds=speeds, depths=z,
                             emitters=sim.emitter_indices, remaining=remaining)
    return render_screen_reference(u, v, rad, st, weights)


@pytest.mark.parametrize("render", [
    {},
    {"fade": {"in": 3, "out": 4}},
    {"color": {"by": "age", "range": [0, 12], "ramp": [[0, "#ffffff"], [0.5, "#ffc040"],
                                                       [1, "#401000"]]}},
    {"color": {"by": "emitter", "ramp": [[0, "#ff0000"], [1, "#0000ff"]]},
     "fade": {"out": 5}},
    {"color": {"by": "depth", "range": [-0.2, 0.3], "ramp": [[0, "#ffffff"],
                                                            [1, "#202060"]]}},
], ids=["emitter colours", "fade", "age ramp", "emitter ramp + fade", "depth ramp"])
def test_a_frame_is_the_brute_force_image_of_the_look(runtime, seed, render):
    sim = Simulation(from_dict(_emitting(render, seed % 2**31)), runtime=runtime)
    sim.step(11)
    image = sim.render()
    assert image.shape == (56, 72, 3)
    assert_close(image, _reference_frame(sim), seed, rtol=1e-5)


@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
def test_a_speed_ramp_uses_each_particles_speed(runtime, seed, integrator):
    render = {"color": {"by": "speed", "range": [0, 2.0],
                        "ramp": [[0, "#0000ff"], [1, "#ff0000"]]}}
    sim = Simulation(from_dict(_emitting(render, seed % 2**31, integrator)), runtime=runtime)
    sim.step(9)
    assert_close(sim.render(), _reference_frame(sim), seed, rtol=1e-5)


def test_a_scene_with_no_colour_renders_one_channel(runtime):
    doc = _emitting({}, 1)
    for e in doc["emitters"]:
        del e["color"]
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(5)
    assert sim.render().shape == (56, 72)
    assert sim.colors is None


def test_a_fade_in_starts_a_newborn_dark(runtime):
    doc = _emitting({"fade": {"in": 1000}}, 2)
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(3)
    faded = sim.render()
    doc["render"].pop("fade")
    plain = Simulation(from_dict(doc), runtime=runtime)
    plain.step(3)
    full = plain.render()
    assert 0 < faded.max() < 0.01 * full.max()


# -- the preview -------------------------------------------------------------------------


def test_preview_is_a_red_dot_per_particle(runtime, seed):
    rng = np.random.default_rng(seed)
    st = orthographic(mode="preview")
    q = random_scene(rng, 500)
    q[::31, 1] = np.inf
    result = Renderer(runtime, st).render_positions_result(q)
    u, v, _z, _rad = camera_at(st, 0.0).project(q.astype(np.float32), st.resolution, st.epsilon)
    drawn = np.isfinite(u) & np.isfinite(v)
    ref = preview_reference(u[drawn], v[drawn], st.resolution)
    assert result.image.shape == (43, 61, 3)
    # A dot starts at the column floor(u) (a row likewise): where u lies within 1e-3 px
    # of a whole number, the device's float32 projection (~1e-5 px off here) may start it
    # one column over (seed 1918835390). Every pixel such a dot could cover, either way,
    # is left out; the margin is near_edges', and leaves out ~2 dots of 500 (~0.7% of
    # the pixels; 10% would take some 30).
    du, dv = u[drawn], v[drawn]
    tie = (np.abs(du - np.round(du)) < 1e-3) | (np.abs(dv - np.round(dv)) < 1e-3)
    unsure = np.zeros(st.resolution[::-1], bool)
    for su in (-1e-3, 1e-3):
        for sv in (-1e-3, 1e-3):
            unsure |= dot_mask(du[tie] + su, dv[tie] + sv, st.resolution)
    assert unsure.mean() < 0.1, f"seed={seed}"
    keep = ~unsure
    assert np.array_equal(result.image[keep], ref[keep]), f"seed={seed}"
    assert result.nonfinite == len(q[::31])
    assert set(map(tuple, result.image.reshape(-1, 3))) <= {(0.0, 0.0, 0.0),
                                                            tuple(np.float32(PREVIEW_COLOR))}


def test_preview_dots_do_not_grow_with_epsilon(runtime):
    one = np.array([[0.11, -0.07, 0.0]])
    small = Renderer(runtime, orthographic(mode="preview", epsilon=0.01)).render_positions(one)
    large = Renderer(runtime, orthographic(mode="preview", epsilon=0.9)).render_positions(one)
    assert np.array_equal(small, large)
    assert (small[:, :, 0] > 0).sum() == 4


# -- the depth image ---------------------------------------------------------------------


def test_depth_is_the_nearest_disc_over_each_pixel(runtime, seed):
    doc = _emitting({"camera": {"projection": "perspective", "position": [0.2, 0.3, 3.0],
                                "lookAt": [0, 0, 0], "fov": 45}}, seed % 2**31)
    for key in ("center", "width"):
        doc["render"].pop(key)
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(8)
    depth = sim.render_depth()
    st = sim.system.render
    u, v, z, rad = camera_at(st, float(sim.frame)).project(
        sim.positions.astype(np.float32), st.resolution, st.epsilon)
    w, h = st.resolution
    ref = np.full((h, w), np.inf)
    # Pixel centres within 1e-3 px of a disc's edge: the device projects in float32 and
    # may put them on the other side of it (a disc or its depth in, or out).
    edge = np.zeros((h, w), bool)
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    for i in np.flatnonzero(rad > 0):
        d = np.hypot(cols - u[i], rows - v[i])
        inside = d < rad[i]
        ref[inside] = np.minimum(ref[inside], z[i])
        edge |= np.abs(d - rad[i]) < 1e-3
    assert depth.shape == (h, w)
    assert np.isfinite(ref).sum() > 50 and edge.mean() < 0.01
    keep = ~edge
    np.testing.assert_array_equal(np.isfinite(depth)[keep], np.isfinite(ref)[keep],
                                  err_msg=f"seed={seed}")
    both = keep & np.isfinite(ref)
    np.testing.assert_allclose(depth[both], ref[both], rtol=1e-5, err_msg=f"seed={seed}")


# -- auto view and exposure ----------------------------------------------------------------


def test_the_default_view_frames_what_the_run_shows(runtime):
    doc = _emitting({}, 3)
    for key in ("center", "width"):
        doc["render"].pop(key)
    system = from_dict(doc)
    loader_width = system.render.width  # the loader can only frame the two emitters
    sim = Simulation(system, runtime=runtime)
    sim.step(30)
    image = sim.render()
    assert sim.system.render.width > 1.5 * loader_width  # the pre-roll saw the spray
    lit = image.max(axis=2) > 0
    border = np.concatenate([lit[0], lit[-1], lit[:, 0], lit[:, -1]])
    assert lit.mean() > 0.05 and border.mean() < 0.2


def test_auto_exposure_is_one_value_for_the_run(runtime):
    doc = _emitting({"exposure": "auto"}, 4)
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(12)
    image = sim.render()
    chosen = sim.system.render.exposure
    assert isinstance(chosen, float) and chosen > 0
    brightest = image.max(axis=2)
    assert 0.3 < np.percentile(brightest[brightest > 0], 99.5) < 3.0
    sim.step(5)
    sim.render()
    assert sim.system.render.exposure == chosen


def _growing(render: dict) -> dict:
    """A slow emitter whose particles stay near it: the light grows with every frame."""
    return {"seed": 3, "integration": {"kernel": "rk4", "timestep": 0.02},
            "emitters": [{"particle": {"x": 0, "y": 0, "z": 0}, "birthRate": 30,
                          "lifetime": 1000, "initialVelocity": 0.05,
                          "initialVelocityNoise": 0.03, "emissionAngleStart": 0,
                          "emissionAngleEnd": 6.283}],
            "render": {"resolution": [40, 40], "epsilon": 0.12, "center": [0, 0],
                       "width": 2.4, "method": "exact", "exposure": "auto", **render}}


def test_auto_exposure_over_a_range_keeps_its_last_frame_within_the_percentile(runtime):
    from particles.render.auto import EXPOSURE_PERCENTILE, EXPOSURE_TARGET

    def last_frame(render: dict) -> tuple[float, np.ndarray, np.ndarray]:
        sim = Simulation(from_dict(_growing(render)), runtime=runtime)
        sim.step(12)
        early = sim.render()
        chosen = sim.system.render.exposure
        sim.step(48)
        image = sim.render()
        assert sim.system.render.exposure == chosen  # one value for the run
        return chosen, early, image[image > 0]

    target = EXPOSURE_TARGET["clip"]
    first_frames, _, lit = last_frame({"exposureFrames": [1, 24]})
    # The first frames' exposure (the default before) clips the grown light of frame 60.
    assert np.percentile(lit, EXPOSURE_PERCENTILE) > 1.5 * target
    assert (lit > 1).mean() > 0.05
    chosen, early, lit = last_frame({"exposureFrames": [1, 60]})
    assert chosen < first_frames
    assert np.percentile(lit, EXPOSURE_PERCENTILE) <= target * (1 + 1e-5)
    assert np.percentile(early[early > 0], EXPOSURE_PERCENTILE) > 0.1 * target  # still lit
    # Stepped by hand, a simulation measures the CLI's default shot (frames 1-120),
    # which holds frame 60 within the target as well.
    by_hand, _, lit = last_frame({})
    assert by_hand <= chosen
    assert np.percentile(lit, EXPOSURE_PERCENTILE) <= target * (1 + 1e-5)


def test_auto_exposure_of_a_run_is_measured_over_its_whole_shot(runtime, tmp_path):
    """A shot whose light grows steadily: by default the exposure is chosen from frames
    spread over the whole run, its last included, by the 99.5th-percentile rule (checked
    here in NumPy on the sample frames rendered at exposure 1 by a run of their own),
    so the late frames decide and the shot does not drift into white."""
    from particles.render.auto import (
        EXPOSURE_PERCENTILE,
        EXPOSURE_SAMPLES,
        EXPOSURE_TARGET,
        exposure_samples,
    )

    frames = 72
    sim = Simulation(from_dict(_growing({})), runtime=runtime)
    sim.run(frames, out=tmp_path / "frames")
    chosen = sim.system.render.exposure
    assert sim.shot_length == frames
    samples = exposure_samples(from_dict(_growing({})).render, frames)
    assert len(samples) == EXPOSURE_SAMPLES and samples[0] == 1 and samples[-1] == frames
    # The rule, in NumPy, on the sample frames drawn at exposure 1.
    probe = Simulation(from_dict(_growing({"exposure": 1.0})), runtime=runtime)
    levels = []
    for number in samples:
        probe.step(number - probe.frame)
        image = probe.render()
        brightest = image.max(axis=2) if image.ndim == 3 else image
        levels.append(float(np.percentile(brightest[brightest > 0], EXPOSURE_PERCENTILE)))
    target = EXPOSURE_TARGET["clip"]
    assert chosen == pytest.approx(target / max(levels), rel=1e-6)
    # The light grows: a late frame decides, and the first 24 frames' rule (the old
    # default) would have chosen an exposure that clips the end of the shot.
    assert int(np.argmax(levels)) >= len(levels) - 2
    early = target / max(v for v, n in zip(levels, samples, strict=True) if n <= 24)
    assert early > 1.5 * chosen
    assert levels[-1] * chosen <= target * (1 + 1e-6)  # the last frame within the target


def test_exposure_samples_are_bounded_and_spread_over_the_range():
    from particles.render.auto import (
        EXPOSURE_SAMPLES,
        PREROLL_FRAMES,
        exposure_samples,
        preroll_frames,
    )

    render = from_dict({"render": {"exposure": "auto"}}).render
    # By default the whole shot: frames 1 to the run's length, its last included.
    whole = exposure_samples(render, 300)
    assert len(whole) == EXPOSURE_SAMPLES and whole[0] == 1 and whole[-1] == 300
    assert np.ptp(np.diff(whole)) <= 1  # evenly spread
    assert exposure_samples(render)[-1] == PREROLL_FRAMES  # a shot of unknown length
    assert exposure_samples(render, 5) == [1, 2, 3, 4, 5]
    assert exposure_samples(render, 1) == [1]
    wide = replace(render, exposure_frames=(10, 1000))
    samples = exposure_samples(wide, 50)  # a range given is the range measured
    assert len(samples) == EXPOSURE_SAMPLES and samples[0] == 10 and samples[-1] == 1000
    assert np.ptp(np.diff(samples)) <= 1  # evenly spread
    assert exposure_samples(replace(render, exposure_frames=(5, 7))) == [5, 6, 7]
    assert exposure_samples(replace(render, exposure_frames=(9, 9))) == [9]
    system = from_dict({"render": {"exposure": "auto", "exposureFrames": [1, 300],
                                   "center": [0, 0], "width": 2}})
    assert preroll_frames(system) == 300
    given = from_dict({"render": {"exposure": "auto", "center": [0, 0], "width": 2}})
    assert preroll_frames(given, 500) == 500  # simulated up to the shot's last frame
    # The default view's probe runs beside the exposure's.
    assert preroll_frames(from_dict({"render": {"exposure": "auto"}}), 40) \
        == PREROLL_FRAMES + 40


def test_auto_exposure_is_set_by_the_brightest_sample():
    from particles.render.auto import auto_exposure

    dim, bright = np.full((4, 4), 1.0), np.full((4, 4), 8.0)
    assert auto_exposure([dim, bright], "clip") == pytest.approx(0.9 / 8)
    assert auto_exposure([np.zeros((2, 2)), dim], "filmic") == pytest.approx(2.0)
    assert auto_exposure([np.zeros((2, 2))], "clip") == 1.0


@pytest.mark.parametrize(("render", "where", "words"), [
    ({"exposure": "auto", "exposureFrames": [30, 10]}, "render.exposureFrames",
     "first <= last"),
    ({"exposure": "auto", "exposureFrames": [0, 10]}, "render.exposureFrames[0]", ">= 1"),
    ({"exposure": "auto", "exposureFrames": [1, 2.5]}, "render.exposureFrames[1]", "1"),
    ({"exposure": "auto", "exposureFrames": [1]}, "render.exposureFrames", "2 frames"),
    ({"exposure": 2.0, "exposureFrames": [1, 10]}, "render.exposureFrames", '"auto"'),
])
def test_exposure_frames_are_checked_with_their_path(render, where, words):
    from particles.errors import SceneError

    with pytest.raises(SceneError) as caught:
        from_dict({"render": render})
    assert f"{where}:" in str(caught.value), str(caught.value)
    assert words in str(caught.value)


def test_exposure_frames_round_trip_through_json():
    system = from_dict({"render": {"exposure": "auto", "exposureFrames": [4, 90]}})
    assert system.render.exposure_frames == (4, 90)
    assert system.render.to_json()["exposureFrames"] == [4, 90]
    assert "exposureFrames" not in from_dict({}).render.to_json()


def test_run_preview_writes_red_dots(tmp_path):
    from particles.cli import main

    out = tmp_path / "frames"
    assert main(["run", str(SYSTEMS / "fountain.psys"), "--frames", "3", "-o", str(out),
                 "--preview", "-q"]) == 0
    from PIL import Image

    image = np.asarray(Image.open(out / "frame_0003.png"))
    assert image.ndim == 3 and image[..., 0].max() == 255
    colours = {tuple(c) for c in image.reshape(-1, 3)}
    assert colours == {(0, 0, 0), tuple(np.floor(np.minimum(PREVIEW_COLOR, 1) * 255 + 0.5)
                                        .astype(int))}
