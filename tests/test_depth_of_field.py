"""Depth of field: a perspective camera's thin lens (render.camera fStop, focusDistance).

The lens is written out here again from the formulas of docs/psys-format.md (a 36 mm
film across the image's width, one scene unit a metre), independently of
particles.scene.camera, and the renderer is held to it: the disc's radius, its light,
and a brute-force image of random particles.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from particles.errors import SceneError
from particles.reference.render import render_screen_reference
from particles.render import Renderer
from particles.scene.camera import camera_at
from particles.scene.loader import from_dict, loads
from particles.scene.model import CameraSpec, Render
from particles.simulation import Simulation
from test_render_color import COLOUR, _emitting, assert_close, near_edges, tinted_render

RES = (160, 120)
FOV = 40.0
#: The camera sits at z = 4 looking down -z: a particle at z = 4 - d has depth d exactly.
EYE = 4.0


def lens_render(mode="smooth", f_stop=None, focus=None, epsilon=0.05, resolution=RES,
                **kw) -> Render:
    return Render(mode=mode, epsilon=epsilon, exposure=0.7, resolution=resolution,
                  method="exact",
                  camera=CameraSpec(projection="perspective", position=(0.0, 0.0, EYE),
                                    look_at=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov=FOV,
                                    f_stop=f_stop, focus_distance=focus), **kw)


def thin_lens(depth, radius, f_stop, focus, fov_deg, w, h):
    """The documented thin lens: drawn radius and light weight of a pinhole disc of
    ``radius`` pixels at ``depth``."""
    focal_px = h / (2 * math.tan(math.radians(fov_deg) / 2))
    f = 0.036 * focal_px / w  # a 36 mm film across the width; scene units are metres
    aperture = f / f_stop
    depth = np.asarray(depth, float)
    c = aperture * np.abs(depth - focus) / depth * f / (focus - f)  # on the film
    c_px = c * w / 0.036
    wide = np.sqrt(np.asarray(radius, float) ** 2 + (c_px / 2) ** 2)
    return wide, (radius / wide) ** 2


def support_radius(image: np.ndarray, u: float, v: float) -> float:
    """The farthest lit pixel centre from (u, v), in pixels."""
    rows, cols = np.nonzero(image)
    return float(np.hypot(cols - u, rows - v).max())


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_a_particle_at_the_focus_renders_as_without_the_lens(runtime, mode):
    """At depth s exactly the blur circle is 0: same radius, weight 1, same bits."""
    q = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.0], [-0.5, 0.1, 0.0]])  # depth 4
    pinhole = Renderer(runtime, lens_render(mode)).render_positions(q)
    focused = Renderer(runtime, lens_render(mode, f_stop=0.1, focus=EYE)).render_positions(q)
    assert pinhole.any()
    assert np.array_equal(focused, pinhole)


@pytest.mark.parametrize("depth", [2.5, 7.0])
def test_the_disc_radius_is_the_circle_of_confusion(runtime, depth):
    """A cloudy disc (flat, so lit wherever it reaches) measured from the image: its
    farthest lit pixel centre is within one pixel inside the formula's radius."""
    f_stop, focus = 0.08, EYE
    st = lens_render("cloudy", f_stop, focus, epsilon=0.04)
    q = np.array([[0.0, 0.0, EYE - depth]])
    image = Renderer(runtime, st).render_positions(q)
    w, h = RES
    focal_px = h / (2 * math.tan(math.radians(FOV) / 2))
    pinhole_px = 0.04 * focal_px / depth
    want, _ = thin_lens(depth, pinhole_px, f_stop, focus, FOV, w, h)
    assert want > 2 * pinhole_px  # well defocused
    got = support_radius(image, (w - 1) / 2, (h - 1) / 2)
    assert want - 1.0 <= got < want, (got, float(want))


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_a_defocused_particle_keeps_its_light(runtime, mode):
    """The image's sum with the lens equals the pinhole one, and both the disc's
    integral (cloudy exposure pi r^2, smooth exposure epsilon pi r^2 / 3, r the pinhole
    radius in pixels): the disc (about 16 pixels' radius, widened to about 43) is well
    inside the frame. Each image samples its disc on the pixel grid, off by about its
    rim over its area: cloudy's hard edge by 0.7 % at 16 pixels (measured; 1.5 %
    allowed), smooth's cone, which is 0 at its rim, by 0.02 % (0.1 % allowed)."""
    depth, eps = 6.0, 0.6
    q = np.array([[0.0, 0.0, EYE - depth]])
    st = lens_render(mode, epsilon=eps)
    pinhole = Renderer(runtime, st).render_positions(q)
    blurred = Renderer(runtime, lens_render(mode, 0.006, EYE, epsilon=eps)).render_positions(q)
    w, h = RES
    u, v = (w - 1) / 2, (h - 1) / 2
    r = eps * h / (2 * math.tan(math.radians(FOV) / 2)) / depth
    assert support_radius(blurred, u, v) > 2.5 * support_radius(pinhole, u, v)
    assert not blurred[0].any() and not blurred[-1].any()  # inside the frame
    assert not blurred[:, 0].any() and not blurred[:, -1].any()
    integral = 0.7 * math.pi * r**2 * (1.0 if mode == "cloudy" else eps / 3)
    rtol = 1.5e-2 if mode == "cloudy" else 1e-3
    for image in (pinhole, blurred):
        np.testing.assert_allclose(image.sum(dtype=np.float64), integral, rtol=rtol)
    np.testing.assert_allclose(blurred.sum(dtype=np.float64), pinhole.sum(dtype=np.float64),
                               rtol=rtol)


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_random_particles_match_the_brute_force_lens(runtime, seed, mode):
    """Every pixel against every particle (particles.reference.render) with the lens's
    radii and light weights written out here: within test_render_color's float32
    tolerance (2e-5 of the image's peak), cloudy pixel centres within 1e-3 px of a
    disc's edge aside (the device's float32 projection may put them either side)."""
    rng = np.random.default_rng(seed)
    f_stop, focus = 0.03, 4.5
    st = lens_render(mode, f_stop, focus, epsilon=0.05)
    q = rng.uniform(-1.0, 1.0, (60, 3)) * np.array([1.2, 0.9, 2.0])
    image = Renderer(runtime, st).render_positions(q)
    cam = camera_at(st, 0.0)
    u, v, z, rad = cam.project(q.astype(np.float32), st.resolution, st.epsilon)
    wide, light = thin_lens(z, rad, f_stop, focus, FOV, *st.resolution)
    wide = np.where(rad > 0, wide, 0.0)
    light = np.where(rad > 0, light, 0.0)
    ref = render_screen_reference(u, v, wide, st, light[:, None])
    assert (wide > rad + 1).sum() > 30, f"seed={seed}"  # most discs visibly widened
    assert_close(image, ref, seed, exclude=near_edges(u, v, wide, st.resolution))


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_colour_weights_and_the_lens_multiply(runtime, seed, mode):
    """A tinted scene's hits carry both weights: the tint pass's per channel, and the
    lens's light (the tint and the light share the 2^-30 fixed-point unit)."""
    rng = np.random.default_rng(seed)
    f_stop, focus = 0.03, 4.5
    st = lens_render(mode, f_stop, focus, epsilon=0.05)
    q = rng.uniform(-1.0, 1.0, (50, 3)) * np.array([1.2, 0.9, 2.0])
    weights = rng.uniform(0, 1, (len(q), 3))
    image = tinted_render(runtime, st, q, weights, COLOUR)
    u, v, z, rad = camera_at(st, 0.0).project(q.astype(np.float32), st.resolution, st.epsilon)
    wide, light = thin_lens(z, rad, f_stop, focus, FOV, *st.resolution)
    wide = np.where(rad > 0, wide, 0.0)
    ref = render_screen_reference(u, v, wide, st,
                                  weights.astype(np.float32) * np.where(rad > 0, light, 0)[:, None])
    edges = near_edges(u, v, wide, st.resolution)
    assert_close(image, ref, seed, exclude=np.repeat(edges[:, :, None], 3, axis=2))


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_the_lens_in_float64(runtime, seed, mode):
    """The double-precision programs (the lens argument a double2) match the reference
    too, and keep the in-focus bits."""
    if not runtime.has_fp64:
        pytest.skip("the device has no fp64")
    rng = np.random.default_rng(seed)
    f_stop, focus = 0.03, 4.5
    st = lens_render(mode, f_stop, focus, epsilon=0.05)
    q = rng.uniform(-1.0, 1.0, (40, 3)) * np.array([1.2, 0.9, 2.0])
    image = Renderer(runtime, st, {"PRECISION_DOUBLE": True}).render_positions(q)
    u, v, z, rad = camera_at(st, 0.0).project(q, st.resolution, st.epsilon)
    wide, light = thin_lens(z, rad, f_stop, focus, FOV, *st.resolution)
    wide = np.where(rad > 0, wide, 0.0)
    ref = render_screen_reference(u, v, wide, st, np.where(rad > 0, light, 0.0)[:, None])
    assert_close(image, ref, seed, exclude=near_edges(u, v, wide, st.resolution, 1e-9))
    flat = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.0]])
    focused = lens_render(mode, f_stop, EYE, epsilon=0.05)
    assert np.array_equal(
        Renderer(runtime, focused, {"PRECISION_DOUBLE": True}).render_positions(flat),
        Renderer(runtime, lens_render(mode, epsilon=0.05),
                 {"PRECISION_DOUBLE": True}).render_positions(flat))


def test_a_simulated_frame_follows_an_animated_lens(runtime, seed):
    """A run's frame (programs from the frame plan) with the field of view and the focus
    both animated: the lens of the frame drawn, against the brute-force image of the
    run's positions."""
    doc = _emitting({}, seed % 2**31)
    for e in doc["emitters"]:
        del e["color"]
    render = doc["render"]
    del render["center"], render["width"]
    render["camera"] = {"position": [0.4, 0.3, 3.0], "lookAt": [0, 0, 0],
                        "fov": {"keys": [[0, 35], [20, 55]]}, "fStop": 0.1,
                        "focusDistance": {"keys": [[0, 1.0], [20, 1.6]]}}
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(11)
    image = sim.render()
    st = sim.system.render
    cam = camera_at(st, float(sim.frame))
    assert cam.fov != camera_at(st, 0.0).fov and cam.focus_distance != 1.0
    u, v, z, rad = cam.project(sim.positions.astype(np.float32), st.resolution, st.epsilon)
    wide, light = cam.defocus(z, rad, st.resolution)
    assert (wide > rad + 1).sum() > 10, f"seed={seed}"
    ref = render_screen_reference(u, v, wide, st, light[:, None])
    assert_close(image, ref, seed, rtol=1e-5, exclude=near_edges(u, v, wide, st.resolution))


def test_the_camera_module_is_the_written_out_lens(seed):
    rng = np.random.default_rng(seed)
    st = lens_render("smooth", 1.4, 2.0)
    cam = camera_at(st, 0.0)
    z = rng.uniform(0.5, 9.0, 50)
    r = rng.uniform(0.5, 20.0, 50)
    got = cam.defocus(z, r, st.resolution)
    want = thin_lens(z, r, 1.4, 2.0, FOV, *st.resolution)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-12, err_msg=f"seed={seed}")
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12, err_msg=f"seed={seed}")


def test_the_lens_follows_an_animated_focus(runtime):
    """focusDistance as a curve, like the camera's other numbers: the frame drawn
    uses its value there."""
    block = {"projection": "perspective", "position": [0, 0, EYE], "lookAt": [0, 0, 0],
             "fov": FOV, "fStop": 0.1,
             "focusDistance": {"keys": [[0, 2.0], [10, 6.0]]}}
    spec = CameraSpec.from_json(block)
    st = Render(mode="cloudy", epsilon=0.05, resolution=RES, method="exact", camera=spec)
    assert camera_at(st, 5.0).focus_distance == pytest.approx(4.0)
    assert camera_at(st, 0.0).focus_distance == pytest.approx(2.0)


SCENE = {
    "initialParticles": {"count": 4, "box": {"min": [-1, -1, -1], "max": [1, 1, 1]}},
    "forces": [],
    "render": {"resolution": [64, 48],
               "camera": {"projection": "perspective", "position": [0, 0, 4], "fov": 40}},
}


def scene_with(**camera) -> dict:
    scene = json.loads(json.dumps(SCENE))
    scene["render"]["camera"].update(camera)
    return scene


@pytest.mark.parametrize(("camera", "path"), [
    ({"fStop": 0, "focusDistance": 3}, "render.camera.fStop"),
    ({"fStop": -2, "focusDistance": 3}, "render.camera.fStop"),
    ({"fStop": 2, "focusDistance": 0}, "render.camera.focusDistance"),
    ({"fStop": 2, "focusDistance": -1.5}, "render.camera.focusDistance"),
    ({"fStop": 2}, "render.camera.focusDistance"),
    ({"focusDistance": 3}, "render.camera.fStop"),
    ({"fStop": 2, "focusDistance": 0.01}, "render.camera.focusDistance"),  # inside f
    ({"projection": "orthographic", "width": 2, "fov": None, "fStop": 2, "focusDistance": 3},
     "render.camera.fStop"),
])
def test_bad_lens_values_are_scene_errors(camera, path):
    scene = scene_with(**camera)
    scene["render"]["camera"] = {k: v for k, v in scene["render"]["camera"].items()
                                 if v is not None}
    with pytest.raises(SceneError) as info:
        from_dict(scene)
    assert info.value.json_path == path, str(info.value)


def test_an_orthographic_lens_in_a_file_names_its_place():
    text = json.dumps(scene_with(projection="orthographic", width=2, fStop=2))
    text = text.replace('"fov": 40, ', "")
    with pytest.raises(SceneError) as info:
        loads(text)
    assert "fStop" in str(info.value) and "perspective" in str(info.value)


def test_a_good_lens_round_trips():
    system = from_dict(scene_with(fStop=2.8, focusDistance=3.5))
    camera = system.render.camera
    assert (camera.f_stop, camera.focus_distance) == (2.8, 3.5)
    again = CameraSpec.from_json(camera.to_json())
    assert again == camera
