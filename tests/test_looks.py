"""The emitters' looks: per-particle size, opacity, HDR intensity, colour over life,
fades and "over" compositing, against NumPy.

Every frame is compared with a brute-force evaluation on fresh random scenes (the seed
is in every failure message): the looks written out from the scene
(:func:`particles.look.looks_reference`, which evaluates curves over life exactly) and
the image summed (``add``) or composited front to back per pixel (``over``) over every
pixel-particle pair in float64 (:mod:`particles.reference.render`).
"""

from __future__ import annotations

import numpy as np
import pytest

from particles.errors import SceneError
from particles.look import LIFE_SAMPLES, _life_table, look_of, looks_reference
from particles.reference.render import composite_reference, render_screen_reference
from particles.render.lights import lights_reference
from particles.scene.camera import camera_at
from particles.scene.curves import Curve, OverLife
from particles.scene.loader import from_dict
from particles.simulation import Simulation

#: The device samples a curve over life at LIFE_SAMPLES ages and interpolates: a
#: particle's size, opacity or intensity is then off by at most h^2 / 8 times the
#: curve's second derivative, h = 1 / 256 of a life (tested below), and the exact rasteriser's
#: fixed point and float32 projection add ~1e-5 of the image's peak. Relative to the
#: image's largest value.
RTOL = 2e-4
#: "over" sums in float32 front to back (not fixed point): ~1e-6 per step, over the
#: few hundred discs a pixel here sees.
RTOL_OVER = 5e-4


def scene(seed: int, looks: list[dict | None], render: dict | None = None,
          resolution=(80, 60)) -> dict:
    rng = np.random.default_rng(seed)
    emitters = []
    for k, look in enumerate(looks):
        e = {"name": f"e{k}", "particle": {"x": float(rng.uniform(-0.5, 0.5)),
                                            "y": float(rng.uniform(-0.3, 0.3)),
                                            "z": float(rng.uniform(-0.2, 0.2))},
             "birthRate": float(rng.integers(20, 50)), "lifetime": float(rng.integers(8, 16)),
             "lifetimeNoise": 3.0, "initialVelocity": float(rng.uniform(0.5, 1.5)),
             "initialVelocityNoise": 0.4, "emissionAngleStart": 0, "emissionAngleEnd": 6.283}
        if k == 1:
            e["color"] = "#40a0ff"
        if look is not None:
            e["look"] = look
        emitters.append(e)
    return {"seed": seed, "integration": {"kernel": "verlet", "timestep": 0.02},
            "forces": [{"kernel": "wind", "strength": 1.0,
                        "particle": {"x": 0.2, "y": -1, "z": 0.1}}],
            "emitters": emitters,
            "render": {"resolution": list(resolution), "epsilon": 0.05, "exposure": 0.5,
                       "center": [0.0, 0.0], "width": 2.6, "method": "auto",
                       **(render or {})}}


def reference_frame(sim: Simulation, shift: float = 0.0, coverage: bool = False):
    """The brute-force frame of ``sim``'s state, its particles moved ``shift`` (simulated
    time) along their velocities (a motion-blur sample); with ``coverage`` also its
    alpha."""
    system = sim.system
    st = system.render
    cam = camera_at(st, float(sim.frame))
    weights, alpha, size = looks_reference(system, float(sim.frame),
                                           emitters=sim.emitter_indices, ages=sim.ages,
                                           deaths=sim.deaths, ids=sim.ids)
    drawn = sim.positions.astype(np.float32)
    if shift:
        # Along the velocity the blur reads: position Verlet's (p - p_prev) / dt_prev.
        pos = sim.download("particle_pos")[:, :3].astype(np.float64)
        prev = sim.download("particle_prev_pos")[:, :3].astype(np.float64)
        velocity = ((pos - prev) / float(sim.dt_prev))[sim.alive_mask]
        drawn = (drawn.astype(np.float64) + shift * velocity).astype(np.float32)
    u, v, z, rad = cam.project(drawn, st.resolution, st.epsilon)
    if st.lights:
        # Lit "over" particles: their colour times the light reaching them.
        positions = sim.positions.astype(np.float32).astype(np.float64)
        lit = lights_reference(st, float(sim.frame), positions, size,
                               looks_alpha(sim), looks_over(sim))
        weights = np.where(looks_over(sim)[:, None], weights * lit[:, :weights.shape[1]],
                           weights)
    rad, light = cam.defocus(z, rad * (size / st.epsilon), st.resolution)
    weights = weights * light[:, None]
    alpha = alpha * light
    if st.over:
        return composite_reference(u, v, rad, z, st, weights, alpha, coverage)
    return render_screen_reference(u, v, rad, st, weights)


def _look_arrays(sim: Simulation):
    return looks_reference(sim.system, float(sim.frame), emitters=sim.emitter_indices,
                           ages=sim.ages, deaths=sim.deaths, ids=sim.ids)


def looks_alpha(sim: Simulation) -> np.ndarray:
    """Every particle's opacity times fade, "over" or not (what shadows: the over ones)."""
    return _look_arrays(sim)[1]


def looks_over(sim: Simulation) -> np.ndarray:
    system = sim.system
    looks = [system.initial_particles.look, *(e.look for e in system.emitters)]
    over = np.array([k is not None and k.blend == "over" for k in looks])
    return over[np.asarray(sim.emitter_indices) + 1]


def edge_pixels(sim: Simulation) -> np.ndarray:
    """(h, w): pixel centres within 1e-4 of a cloudy disc's edge (relative to its
    radius), where the device's float32 disc test and the float64 reference may differ
    by a whole hit; no pixel for smooth discs, whose profile is 0 at the edge."""
    st = sim.system.render
    w, h = st.resolution
    mask = np.zeros((h, w), bool)
    if st.mode != "cloudy" or not sim.count:
        return mask
    cam = camera_at(st, float(sim.frame))
    _, _, size = _look_arrays(sim)
    u, v, z, rad = cam.project(sim.positions.astype(np.float32), st.resolution, st.epsilon)
    rad, _ = cam.defocus(z, rad * (size / st.epsilon), st.resolution)
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    for i in np.flatnonzero(np.isfinite(u) & (rad > 0)):
        d = np.hypot(cols - u[i], rows - v[i])
        mask |= np.abs(d - rad[i]) <= 1e-4 * rad[i] + 1e-5
    return mask


def assert_close(image, ref, seed, rtol, exclude=None):
    err = np.abs(image.astype(np.float64) - ref)
    if exclude is not None:
        err[exclude] = 0.0
    tol = rtol * max(float(np.abs(ref).max()), 1e-30)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= tol, (f"seed={seed}: at {worst} {image[worst]!r} vs {ref[worst]!r} "
                              f"(tolerance {tol:.3g})")


LIFE = {"keys": [[0, 0.02], [0.4, 0.08], [1, 0.03]], "interpolation": "smooth"}
LOOKS = {
    "sizes": [{"size": 0.03}, {"size": 0.09, "sizeRange": [0.5, 1.5]}, None],
    "size over life": [{"size": {"overLife": LIFE}}, {"size": 0.04}],
    "hdr": [{"intensity": 6.0, "color": "#ffc080"}, {"intensity": 0.5}],
    "opacity and fade": [{"opacity": {"overLife": {"keys": [[0, 1], [1, 0]]}},
                          "fade": {"in": 2, "out": 3}}, None],
    "colour over life": [{"color": {"overLife": [[0, "#ffffff"], [0.5, "#ffaa33"],
                                                 [1, "#ff2200"]]},
                          "intensity": {"keys": [[0, 1], [20, 3]]}}, {"size": 0.06}],
    "over": [{"blend": "over", "opacity": 0.5, "size": 0.08, "color": "#808890"},
             {"intensity": 3.0, "size": 0.03}],
    "over only": [{"blend": "over", "opacity": {"overLife": {"keys": [[0, 0.9], [1, 0.1]]}},
                   "size": {"overLife": LIFE}}, {"blend": "over", "opacity": 1.0}],
}


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
@pytest.mark.parametrize("looks", list(LOOKS.values()), ids=list(LOOKS))
def test_a_frame_is_the_brute_force_image_of_its_looks(runtime, seed, looks, mode):
    sim = Simulation(from_dict(scene(seed % 2**31, looks, {"mode": mode})), runtime=runtime)
    sim.step(12)
    image = sim.render()
    over = any(k is not None and k.get("blend") == "over" for k in looks)
    assert sim.renderer.method == "exact"
    assert_close(image, reference_frame(sim), seed, RTOL_OVER if over else RTOL,
                 edge_pixels(sim))


def test_a_perspective_camera_still_shrinks_sized_discs(runtime, seed):
    camera = {"camera": {"projection": "perspective", "position": [0.3, 0.4, 3.0],
                         "lookAt": [0, 0, 0], "fov": 45}}
    doc = scene(seed % 2**31, LOOKS["sizes"], camera)
    del doc["render"]["center"], doc["render"]["width"]
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(10)
    assert_close(sim.render(), reference_frame(sim), seed, RTOL)


@pytest.mark.parametrize("looks", [LOOKS["sizes"], LOOKS["over"]], ids=["add", "over"])
def test_depth_of_field_widens_sized_discs_and_keeps_their_light(runtime, seed, looks):
    camera = {"camera": {"projection": "perspective", "position": [0.3, 0.4, 3.0],
                         "lookAt": [0, 0, 0], "fov": 45, "fStop": 0.8,
                         "focusDistance": 2.6}}
    doc = scene(seed % 2**31, looks, camera)
    del doc["render"]["center"], doc["render"]["width"]
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(10)
    over = looks is LOOKS["over"]
    assert_close(sim.render(), reference_frame(sim), seed, RTOL_OVER if over else RTOL)


def test_the_initial_particles_take_a_look_too(runtime, seed):
    doc = scene(seed % 2**31, [None])
    doc["initialParticles"] = {"count": 300, "box": {"min": [-1, -0.7, -0.5],
                                                      "max": [1, 0.7, 0.5]},
                               "look": {"blend": "over", "size": 0.05, "sizeRange": [0.4, 2],
                                        "opacity": 0.6, "color": "#a0b0c0"}}
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(6)
    assert_close(sim.render(), reference_frame(sim), seed, RTOL_OVER)


LIGHTS = [{"direction": [0.3, -1.0, -0.2], "color": "#fff0d0", "intensity": 1.5},
          {"direction": [-1.0, 0.1, 0.4], "color": [0.2, 0.3, 0.9], "intensity": 0.7}]


@pytest.mark.parametrize("mode", ["smooth", "cloudy"])
def test_lit_smoke_is_shadowed_by_the_optical_depth_towards_each_light(runtime, seed, mode):
    looks = [{"blend": "over", "opacity": 0.35, "size": 0.12, "color": "#d0d0d0",
              "sizeRange": [0.5, 1.5]},
             {"intensity": 2.0, "size": 0.03}]
    render = {"mode": mode, "lights": LIGHTS, "ambient": [0.05, 0.05, 0.08]}
    sim = Simulation(from_dict(scene(seed % 2**31, looks, render)), runtime=runtime)
    sim.step(12)
    assert_close(sim.render(), reference_frame(sim), seed, RTOL_OVER)


def test_a_particle_behind_smoke_gets_less_light(runtime):
    """Three opaque-ish discs in a column under a light from above: each lower one is
    darker, by exactly (1 - alpha) per disc above it (cloudy discs, centres aligned)."""
    doc = {"initialParticles": {"particles": [{"position": [0.0, y, 0.0]}
                                              for y in (0.6, 0.0, -0.6)],
                                "look": {"blend": "over", "opacity": 0.5, "size": 0.25}},
           "render": {"mode": "cloudy", "resolution": [40, 40], "center": [0, 0],
                      "width": 2.2, "exposure": 1.0,
                      "lights": [{"direction": [0, -1, 0]}]}}
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(1)
    image = sim.render()
    cam = camera_at(sim.system.render, 1.0)
    u, v, _, _ = cam.project(sim.positions, sim.system.render.resolution, 0.1)
    got = [image[round(v[k]), round(u[k])][0] for k in range(3)]  # r of white
    # Each disc is drawn at alpha 0.5 over black: 0.5 x its light (1, 0.5, 0.25).
    assert np.allclose(got, [0.5, 0.25, 0.125], rtol=1e-5), got


def test_a_blurred_over_frame_is_the_mean_of_its_samples_composited_apart(runtime, seed):
    """N stacked copies of a particle would each hide what is behind it: an "over"
    frame's motion blur composites every sample on its own and averages the images (and
    their alphas)."""
    render = {"motionBlur": {"shutter": 0.8, "samples": 3}}
    sim = Simulation(from_dict(scene(seed % 2**31, LOOKS["over"], render)), runtime=runtime)
    sim.step(9)
    image = sim.render()
    blur = sim.system.render.motion_blur
    frame_time = sim.system.integration.substeps * sim.system.integration.timestep
    refs = [reference_frame(sim, offset * frame_time, coverage=True)
            for offset in blur.offsets()]
    assert_close(image, np.mean([r[0] for r in refs], axis=0), seed, RTOL_OVER)
    assert np.abs(sim.alpha - np.mean([r[1] for r in refs], axis=0)).max() <= 5e-4


def test_the_alpha_is_the_coverage_of_the_over_particles(runtime, seed):
    sim = Simulation(from_dict(scene(seed % 2**31, LOOKS["over only"])), runtime=runtime)
    sim.step(10)
    image = sim.render()
    ref_image, ref_alpha = reference_frame(sim, coverage=True)
    assert_close(image, ref_image, seed, RTOL_OVER)
    assert sim.alpha.shape == image.shape[:2]
    assert np.abs(sim.alpha - ref_alpha).max() <= 5e-4, f"seed={seed}"
    assert sim.alpha.max() > 0.2


def test_an_exr_frame_of_an_over_scene_carries_premultiplied_alpha(tmp_path, runtime):
    pytest.importorskip("OpenEXR")
    import OpenEXR

    doc = scene(4, LOOKS["over"], resolution=(40, 30))
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.run(6, out=str(tmp_path / "f"), format="exr")
    sim2 = Simulation(from_dict(doc), runtime=runtime)
    sim2.step(6)
    image = sim2.render()
    with OpenEXR.File(str(tmp_path / "f" / "frame_0006.exr")) as f:
        rgba = f.channels()["RGBA"].pixels  # OpenEXR's Python API groups R, G, B, A
        assert rgba.shape == (*image.shape[:2], 4)
        assert np.array_equal(rgba[:, :, 3], sim2.alpha)
        assert np.array_equal(rgba[:, :, :3], image)


def test_over_hides_what_is_behind_an_opaque_particle(runtime):
    """Two discs on one axis: an opaque "over" one in front hides an emitting one
    behind; swapped in depth, the emitter's light shows through none of it."""
    def frame(front_z: float) -> np.ndarray:
        doc = {"initialParticles": {"particles": []},
               "emitters": [
                   {"name": "wall", "bursts": [{"frame": 0, "count": 1}], "lifetime": 50,
                    "particle": {"x": 0, "y": 0, "z": front_z},
                    "look": {"blend": "over", "opacity": 1.0, "size": 0.5,
                             "color": [0.1, 0.1, 0.1]}},
                   {"name": "light", "bursts": [{"frame": 0, "count": 1}], "lifetime": 50,
                    "particle": {"x": 0, "y": 0, "z": 0},
                    "look": {"intensity": 5.0, "size": 0.3}}],
               "render": {"mode": "cloudy", "resolution": [32, 32], "center": [0, 0],
                          "width": 2, "exposure": 1.0}}
        sim = Simulation(from_dict(doc), runtime=runtime)
        sim.step(1)
        return sim.render()

    # The original view looks down -z: larger z is nearer the camera.
    hidden, shown = frame(0.5), frame(-0.5)
    centre = (16, 16)
    # Hidden: the wall's own colour alone. Shown: the light, then the wall behind it.
    assert np.allclose(hidden[centre], 0.1, rtol=1e-6), hidden[centre]
    assert np.allclose(shown[centre], 5.1, rtol=1e-6), shown[centre]


def test_hdr_light_passes_one_and_keeps_its_ratio(runtime, seed):
    looks = [{"intensity": 40.0, "size": 0.04}, {"intensity": 1.0, "size": 0.04}]
    doc = scene(seed % 2**31, looks, {"mode": "cloudy", "exposure": 1.0})
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(8)
    image = sim.render()
    assert image.max() > 39.0  # past 1: HDR, nothing clipped
    assert_close(image, reference_frame(sim), seed, RTOL)


def test_life_tables_hold_the_curve_within_the_stated_error(seed):
    rng = np.random.default_rng(seed)
    keys = sorted(rng.uniform(0, 1, 5))
    curve = OverLife(Curve([(0.0, 1.0), *((k, float(rng.uniform(0, 3))) for k in keys),
                            (1.0, 0.5)], "smooth"))
    table = _life_table(curve, 0.0, np.inf)
    ages = rng.uniform(0, 1, 10_000)
    x = ages * (LIFE_SAMPLES - 1)
    k = np.minimum(x.astype(int), LIFE_SAMPLES - 2)
    got = table[k] + (table[k + 1] - table[k]) * (x - k)
    # Linear interpolation between samples h apart is off by at most h^2 / 8 times the
    # curve's largest second derivative (taken here on a grid 64 times finer); a curve
    # with a kink (a key) between two samples adds at most h times its slope jump.
    h = 1.0 / (LIFE_SAMPLES - 1)
    fine = np.linspace(0, 1, 64 * (LIFE_SAMPLES - 1) + 1)
    # Held to the number's range, as the table is (an overshoot below 0 is clamped).
    values = np.maximum(curve(fine), 0.0)
    step = fine[1] - fine[0]
    second = np.abs(np.diff(values, 2)).max() / step**2
    slope_jump = np.abs(np.diff(np.diff(values) / step)).max()
    bound = h * h / 8 * second + h * slope_jump / 4 + 1e-9
    assert np.abs(got - np.maximum(curve(ages), 0.0)).max() <= bound, f"seed={seed}"


def test_looks_need_the_exact_rasteriser_and_say_why():
    doc = scene(1, LOOKS["sizes"], {"method": "splat"})
    with pytest.raises(SceneError, match=r"render\.method.*own sizes"):
        from_dict(doc)
    doc = scene(1, LOOKS["sizes"])
    system = from_dict(doc)
    assert system.render.particle_sizes and not system.render.over
    assert look_of(system).sized


def test_a_curve_over_life_needs_particles_that_die():
    doc = scene(1, [{"size": {"overLife": LIFE}}])
    doc["emitters"][0]["lifetime"] = -1
    doc["emitters"][0]["lifetimeNoise"] = 0
    with pytest.raises(SceneError, match=r"emitters\[0\]\.look\.size.*never die"):
        from_dict(doc)


@pytest.mark.parametrize("look, where", [
    ({"opacity": 1.5}, "emitters[0].look.opacity"),
    ({"size": {"overLife": {"keys": [[0, -1]]}}}, "emitters[0].look.size.overLife.keys[0][1]"),
    ({"sizeRange": [2, 1]}, "emitters[0].look.sizeRange[0]"),
    ({"blend": "multiply"}, "emitters[0].look.blend"),
    ({"color": {"overLife": [[0.5, "#fff"]]}}, "emitters[0].look.color"),
])
def test_a_bad_look_is_named_at_its_path(look, where):
    with pytest.raises(SceneError) as err:
        from_dict(scene(1, [look]))
    assert where in str(err.value)


def test_looks_round_trip_through_json():
    system = from_dict(scene(3, [*list(LOOKS["colour over life"]), LOOKS["over"][0]]))
    again = from_dict(system.to_json())
    assert again.emitters == system.emitters
    assert again.render.over and again.render.particle_sizes


def test_the_same_look_gives_the_same_bytes(runtime):
    doc = scene(5, LOOKS["over"])
    images = []
    for _ in range(2):
        sim = Simulation(from_dict(doc), runtime=runtime)
        sim.step(10)
        images.append(sim.render().tobytes())
    assert images[0] == images[1]
