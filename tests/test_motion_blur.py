"""render.motionBlur: each particle drawn at N times within the shutter, x + v t.

Every sample's records go into one screen buffer (and, tinted, its weights into the
matching range of one tint buffer), rasterised at once; that is compared here with the
sum of the samples drawn one by one, each projected, tinted and rasterised on its own.

Tolerances, and why:

* samples 1 draws through the very program and calls of an unblurred frame: bit for bit.
* Against the NumPy reference (the particles moved to the sample times in float64,
  each drawn with the exact rasteriser and the images averaged): the kernel moves them
  in float32 (a few ulps of coordinates of magnitude <= 2, under 1e-6 scene units),
  and the smooth disc is continuous (exposure * (epsilon - d)), so a pixel may differ by
  about hits * exposure * 1e-6; atol 1e-5 covers it with room.
* Light: a smooth disc's sum over the pixel centres depends on where it falls between
  them (a fraction of a percent for discs several pixels wide), so blurred and
  unblurred sums of many particles agree to 1%.
* Streak length: measured between the first and last lit columns, minus the same for
  the unblurred disc, within one pixel of speed * shutter * frame time / pixel size
  (the samples span (1 - 1/N) of the shutter; with N = 64 that is 0.16 px short here).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from particles.engine import drawing
from particles.errors import SceneError
from particles.look import look_of
from particles.render import Renderer
from particles.render.pipeline import render_footprint, render_plan
from particles.scene.loader import from_dict
from particles.scene.model import MotionBlur
from particles.simulation import Simulation

TIMESTEP = 0.02
SUBSTEPS = 2


def _scene(positions, velocities, blur: dict | None, integrator: str = "verlet",
           **render) -> dict:
    block = {"resolution": [96, 64], "epsilon": 0.08, "exposure": 0.5, "center": [0.0, 0.0],
             "width": 3.0, "method": "exact", **render}
    if blur is not None:
        block["motionBlur"] = blur
    return {
        "integration": {"kernel": integrator, "timestep": TIMESTEP, "substeps": SUBSTEPS},
        "initialParticles": {"particles": [
            {"position": [float(c) for c in p], "velocity": [float(c) for c in v]}
            for p, v in zip(positions, velocities, strict=True)]},
        "render": block,
    }


def _random(seed: int, n: int = 40):
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-0.6, 0.6, n), np.zeros(n)])
    vel = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), np.zeros(n)])
    return pos, vel


def _frame(runtime, doc: dict, frames: int = 2) -> tuple[Simulation, np.ndarray]:
    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.step(frames)
    return sim, sim.render()


@pytest.mark.parametrize("integrator", ["verlet", "rk4"])
def test_one_sample_is_the_unblurred_frame_bit_for_bit(runtime, seed, integrator):
    pos, vel = _random(seed)
    _, plain = _frame(runtime, _scene(pos, vel, None, integrator))
    _, one = _frame(runtime, _scene(pos, vel, {"shutter": 0.7, "samples": 1}, integrator))
    assert one.tobytes() == plain.tobytes(), f"seed={seed}"


@pytest.mark.parametrize("integrator", ["verlet", "rk4"])
def test_blur_is_the_mean_of_the_frames_at_the_sample_times(runtime, seed, integrator):
    pos, vel = _random(seed)
    blur = MotionBlur(shutter=0.6, samples=5)
    sim, image = _frame(runtime, _scene(pos, vel, blur.to_json(), integrator))
    # No forces: the velocity is constant, x + v t is the path itself.
    p, v = sim.positions, sim.velocities
    frame_time = SUBSTEPS * TIMESTEP
    plain = Renderer(runtime, dataclasses.replace(sim.system.render, motion_blur=None))
    expected = np.mean([plain.render_positions(p + v * (k * frame_time))
                        for k in blur.offsets()], axis=0)
    assert expected.max() > 0.01
    np.testing.assert_allclose(image, expected, rtol=0, atol=1e-5, err_msg=f"seed={seed}")
    # And it is not the unblurred frame.
    still = plain.render_positions(p)
    assert np.abs(image - still).max() > 100 * 1e-5  # far beyond the tolerance
    # Host positions carry no velocity: a blurred renderer draws them where they are.
    blurred = Renderer(runtime, sim.system.render)
    assert blurred.render_positions(p).tobytes() == still.tobytes()


WHITE = {"by": "speed", "range": [0, 5], "ramp": [[0, "#ffffff"]]}
RAMP = {"by": "speed", "range": [0, 3], "ramp": [[0, "#ff2000"], [1, "#2040ff"]]}


@pytest.mark.parametrize("integrator", ["verlet", "rk4"])
def test_tinted_blur_sums_its_samples_like_the_untinted(runtime, seed, integrator):
    # White tints weigh 1: a tinted blur's light is the untinted one's.
    pos, vel = _random(seed)
    blur = {"shutter": 0.8, "samples": 6}
    _, grey = _frame(runtime, _scene(pos, vel, blur, integrator))
    _, white = _frame(runtime, _scene(pos, vel, blur, integrator, color=WHITE))
    assert white.shape == (*grey.shape, 3)
    for c in range(3):
        np.testing.assert_allclose(white[..., c], grey, rtol=0, atol=1e-5,
                                   err_msg=f"seed={seed}")


DEPTH = {"by": "depth", "range": [-0.4, 0.4], "ramp": [[0, "#ff2000"], [1, "#2040ff"]]}


@pytest.mark.parametrize(("color", "method"), [(RAMP, "exact"), (RAMP, "splat"),
                                               (DEPTH, "exact"), (DEPTH, "splat")])
def test_one_buffer_tinted_blur_is_the_sum_of_its_samples_drawn_apart(runtime, seed,
                                                                      color, method):
    # 41 particles: the samples' ranges start at k * 41 records, not a multiple of any
    # lane group. A depth ramp tints each sample by its own depth (z moves with it).
    rng = np.random.default_rng(seed)
    n = 41
    pos = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-0.8, 0.8, n),
                           rng.uniform(-0.3, 0.3, n)])
    vel = rng.uniform(-3, 3, (n, 3))
    blur = MotionBlur(shutter=0.8, samples=6)
    sim = Simulation(from_dict(_scene(pos, vel, blur.to_json(), color=color, method=method)),
                     runtime=runtime)
    sim.step(2)
    image = sim.render()
    renderer, state = sim.renderer, sim._drawn()
    assert renderer.tint_channels and renderer.stacks_samples
    s = state.buffers
    total = np.zeros(image.shape, np.float64)
    for offset in blur.offsets():
        t = offset * state.frame_time
        moved = ((s.particle_motion, 0.0, t) if s.stores_velocity
                 else (s.particle_motion, 1.0, -t / float(state.dt_prev)))
        # Each sample alone, into the first range of the buffers (sample 0's slots).
        total += drawing._draw(renderer, state, moved, sim._judge).astype(np.float64)
    expected = total / blur.samples
    assert expected.max() > 0.01
    np.testing.assert_allclose(image, expected, rtol=0, atol=1e-5, err_msg=f"seed={seed}")
    if color is DEPTH:
        # And the tint is the sample's own: the frame tinted by the unmoved depth differs.
        still = Simulation(from_dict(_scene(pos, vel, None, color=color, method=method)),
                           runtime=runtime)
        still.step(2)
        assert np.abs(image - still.render()).max() > 100 * 1e-5


@pytest.mark.parametrize("color", [None, RAMP])
def test_blur_keeps_the_total_light(runtime, seed, color):
    rng = np.random.default_rng(seed)
    n = 200
    pos = np.column_stack([rng.uniform(-0.9, 0.9, n), rng.uniform(-0.4, 0.4, n), np.zeros(n)])
    vel = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), np.zeros(n)])
    look = {} if color is None else {"color": color}
    _, plain = _frame(runtime, _scene(pos, vel, None, epsilon=0.15, **look))
    _, blurred = _frame(runtime, _scene(pos, vel, {"shutter": 1.0, "samples": 16},
                                        epsilon=0.15, **look))
    axes = (0, 1)
    total = plain.sum(axis=axes, dtype=np.float64)
    blurred_total = blurred.sum(axis=axes, dtype=np.float64)
    np.testing.assert_allclose(blurred_total, total, rtol=1e-2, err_msg=f"seed={seed}")
    # The light is spread, not added: the blurred frame is the mean of the frames at the
    # sample times, whose squared norm is at most the mean of theirs (convexity; their
    # spread makes it strictly less). The peak alone may rise where moved discs overlap.
    assert (blurred.astype(np.float64) ** 2).sum() < (plain.astype(np.float64) ** 2).sum()


def _lit_columns(image: np.ndarray) -> int:
    cols = np.flatnonzero(image.max(axis=0) > 0)
    return int(cols[-1] - cols[0])


@pytest.mark.parametrize("integrator", ["verlet", "euler"])
def test_streak_length_is_speed_times_shutter_time(runtime, integrator):
    speed, shutter = 10.0, 0.5
    render = {"resolution": [200, 20], "width": 2.0, "epsilon": 0.02, "center": [0.0, 0.0]}
    pos, vel = [[-0.3, 0.0, 0.0]], [[speed, 0.0, 0.0]]
    _, plain = _frame(runtime, _scene(pos, vel, None, integrator, **render), frames=1)
    _, blurred = _frame(runtime, _scene(pos, vel, {"shutter": shutter, "samples": 64},
                                        integrator, **render), frames=1)
    pixel = 2.0 / 200
    expected = speed * shutter * SUBSTEPS * TIMESTEP / pixel  # 20 px
    streak = _lit_columns(blurred) - _lit_columns(plain)
    assert abs(streak - expected) <= 1, (streak, expected)


@pytest.mark.parametrize(("blur", "path"), [
    ({"shutter": 0, "samples": 4}, "render.motionBlur.shutter"),
    ({"shutter": -0.5}, "render.motionBlur.shutter"),
    ({"shutter": 1.5}, "render.motionBlur.shutter"),
    ({"samples": 0}, "render.motionBlur.samples"),
    ({"samples": 65}, "render.motionBlur.samples"),
    ({"samples": 2.5}, "render.motionBlur.samples"),
    ({"exposure": 1}, "render.motionBlur.exposure"),
])
def test_bad_motion_blur_is_refused_with_its_path(blur, path):
    with pytest.raises(SceneError) as caught:
        from_dict(_scene([[0, 0, 0]], [[0, 0, 0]], blur), source="blur.psys")
    assert caught.value.json_path == path
    assert "blur.psys" in str(caught.value) and path in str(caught.value)


def test_the_cli_refuses_bad_motion_blur_with_exit_code_2(tmp_path, capsys):
    from particles.cli import main

    scene = tmp_path / "blur.psys"
    scene.write_text(json.dumps(_scene([[0, 0, 0]], [[0, 0, 0]], {"samples": 100})))
    assert main(["plan", str(scene)]) == 2
    err = capsys.readouterr().err
    assert "render.motionBlur.samples" in err and "from 1 to 64" in err


def test_the_plan_and_the_memory_check_count_the_samples(runtime):
    system = from_dict(_scene([[0, 0, 0]], [[0, 0, 0]], {"shutter": 0.5, "samples": 8},
                              method="splat", epsilon=0.5))
    blurred = system.render
    plain = dataclasses.replace(blurred, motion_blur=None)
    traits = runtime.traits
    # Untinted: 8 projections into one screen buffer, one rasterisation of 8000 records.
    a = render_plan(plain, traits, {}).part
    b = render_plan(blurred, traits, {}).part
    times = {launch.kernel: launch.times for launch in a.launches}
    assert {launch.kernel: launch.times for launch in b.launches} == {
        **times, "project": 8 * times["project"]}
    project = next(p for p in b.programs if p.source == "project.cl")
    assert "MOTION_BLUR" in project.defines
    assert "MOTION_BLUR" not in next(p for p in a.programs if p.source == "project.cl").defines
    grown = render_footprint(blurred, traits, 4, None, 1000)
    assert grown.device > render_footprint(plain, traits, 4, None, 1000).device
    assert grown.device == render_footprint(plain, traits, 4, None, 8000).device
    # Tinted: the projection and the tint per sample, into N-fold buffers, one
    # rasterisation.
    system = from_dict(_scene([[0, 0, 0]], [[0, 0, 0]], {"shutter": 0.5, "samples": 8},
                              method="splat", epsilon=0.5, color=RAMP))
    look = look_of(system)
    blurred = system.render
    plain = dataclasses.replace(blurred, motion_blur=None)
    a = render_plan(plain, traits, {}, look).part
    b = render_plan(blurred, traits, {}, look).part
    times = {launch.kernel: launch.times for launch in a.launches}
    assert "tint" in times
    assert {launch.kernel: launch.times for launch in b.launches} == {
        **times, "project": 8 * times["project"], "tint": 8 * times["tint"]}
    tint = next(p for p in b.programs if p.source == "tint.cl")
    assert "MOTION_BLUR" in tint.defines
    assert "MOTION_BLUR" not in next(p for p in a.programs if p.source == "tint.cl").defines
    # The state check's flags come back per sample; the rasteriser's transfers once.
    flags = 8
    assert (sum(t.bytes for t in b.transfers) - 8 * flags
            == sum(t.bytes for t in a.transfers) - flags)
    # The screen and tint buffers hold 8 x the records; nothing is summed on the host.
    grown = render_footprint(blurred, traits, 4, look, 1000)
    assert grown == render_footprint(plain, traits, 4, look, 8000)


def test_the_preview_draws_its_dots_unblurred(runtime, seed):
    """The preview is a quick look: its dots sit where the particles are, blur or not
    (and draws no N-fold screen buffer)."""
    pos, vel = _random(seed)
    images = []
    for blur in (None, {"shutter": 1.0, "samples": 8}):
        sim = Simulation(from_dict(_scene(pos, vel, blur, mode="preview", method="auto")),
                         runtime=runtime)
        sim.step(1)
        images.append(sim.render())
        assert "MOTION_BLUR" not in sim.renderer.planned("project.cl")
    np.testing.assert_array_equal(images[0], images[1])
