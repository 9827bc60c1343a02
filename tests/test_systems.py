"""Every scene in systems/ runs, renders and repeats itself exactly."""

from __future__ import annotations

import numpy as np
import pytest

import particles
from conftest import SHARED_SYSTEMS, SYSTEMS
from particles.render.tonemap import to_display
from particles.simulation import Simulation

SCENES = sorted(p.name for p in SYSTEMS.glob("*.psys"))
#: Few frames for the heavy ones: n-body is 16,384^2 pairs a frame on two CPU cores.
FRAMES = {"n-body.psys": 2, "two-forces.psys": 3}


@pytest.mark.parametrize("name", SCENES)
def test_scene_runs_and_renders(runtime, name):
    system = particles.load(SYSTEMS / name)
    sim = Simulation(system, runtime=runtime)
    start = sim.positions
    sim.step(FRAMES.get(name, 8))
    pos = sim.positions
    assert np.isfinite(pos).all()
    assert len(pos) == sim.live_count >= len(start)
    image = sim.render()
    channels = (3,) if system.colored else ()
    assert image.shape == (*reversed(system.render.resolution), *channels)
    assert image.dtype == np.float32 and np.isfinite(image).all()
    if sim.live_count:
        assert image.max() > 0


@pytest.mark.parametrize("name", ["simple-gravity.psys", "sample.psys", "orbits.psys"])
def test_same_seed_same_device_same_frames(runtime, name):
    system = particles.load(SYSTEMS / name)
    images = []
    for _ in range(2):
        sim = Simulation(system, runtime=runtime)
        sim.step(5)
        images.append((sim.positions, sim.render()))
    np.testing.assert_array_equal(images[0][0], images[1][0])
    np.testing.assert_array_equal(images[0][1], images[1][1])


def test_seed_changes_the_initial_cloud(runtime):
    system = particles.load(SYSTEMS / "sample.psys")
    a = Simulation(system, runtime=runtime, seed=1).positions
    b = Simulation(system, runtime=runtime, seed=2).positions
    assert a.shape == b.shape and not np.array_equal(a, b)
    # The paper's initial cloud: the unit cube, masses in [0, 5e7].
    assert a.min() >= 0 and a.max() <= 1
    m = Simulation(system, runtime=runtime, seed=1).masses
    assert m.min() >= 0 and m.max() <= 5e7


def test_original_scenes_run_unchanged(runtime):
    if not SHARED_SYSTEMS.is_dir():
        pytest.skip(f"{SHARED_SYSTEMS} is absent (a user's clone has no ../shared)")
    for path in sorted(SHARED_SYSTEMS.glob("*.psys")):
        system = particles.load(path)
        if system.initial_particles.total > 100_000:
            continue  # two-forces at full size runs in test_scene_runs_and_renders
        sim = Simulation(system, runtime=runtime)
        sim.step(2)
        assert np.isfinite(sim.positions).all(), path.name


#: Every shipped scene is checked over its default length (the CLI's 120 frames).
LOOK_FRAMES: dict[str, tuple[int, ...]] = {}


@pytest.mark.parametrize("name", SCENES)
def test_shipped_scenes_look_right_at_their_default_length(runtime, name):
    """Framed, not blank, not clipped: every 20th frame draws something, saturates almost
    none of the picture and leaves its border nearly dark (nothing cut off); by the last
    frame a fair part of the picture is lit (scenes that start empty fill up)."""
    system = particles.load(SYSTEMS / name)
    sim = Simulation(system, runtime=runtime)
    frames = LOOK_FRAMES.get(name, range(20, 121, 20))
    for frame in frames:
        sim.step(frame - sim.frame)
        display = to_display(sim.render(), sim.system.render.tonemap)
        grey = display.max(axis=2) if display.ndim == 3 else display
        lit = grey > 10 / 255
        assert lit.any(), (name, frame, "blank")
        assert (grey >= 254 / 255).mean() < 0.01, (name, frame, "clipped to white")
        border = np.concatenate([lit[:4].ravel(), lit[-4:].ravel(),
                                 lit[:, :4].ravel(), lit[:, -4:].ravel()])
        assert border.mean() < 0.05, (name, frame, "cut off at the frame's edge")
    assert lit.mean() > 0.01, (name, frame, "too little lit by the last frame")
