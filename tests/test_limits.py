"""Values the schema accepts but the engine's types cannot hold are refused at their JSON
path, and memory is checked before it is allocated (particles.scene.limits,
particles.preflight). Each case here once crashed, leaked NumPy warnings, blamed the
timestep or silently changed the scene."""

from __future__ import annotations

import json
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

from particles.emitters import EmitterManager
from particles.errors import SceneError
from particles.preflight import HOST_BYTES_PER_BIRTH, host_memory
from particles.scene.limits import MAX_FRAMES, MAX_PARTICLES
from particles.scene.loader import loads
from particles.simulation import Simulation

FEW = {"initialParticles": {"count": 4}}


def refused(doc: dict, path: str, words: str = "") -> SceneError:
    with pytest.raises(SceneError) as info:
        loads(json.dumps(doc))
    message = str(info.value)
    assert f"<string>: {path}:" in message, message
    assert words in message, message
    assert "\n" not in message
    return info.value


@pytest.mark.parametrize(("doc", "path"), [
    ({**FEW, "forces": [{"kernel": "gravity", "mass": 1e308}]}, "forces[0].mass"),
    ({**FEW, "forces": [{"kernel": "gravity", "falloff": {"strength": 1e39}}]},
     "forces[0].falloff.strength"),
    ({**FEW, "forces": [{"kernel": "gravity", "particle": {"x": 1e39}}]},
     "forces[0].particle.x"),
    ({**FEW, "forces": [{"kernel": "wind", "strength": 1e-45}]}, "forces[0].strength"),
    ({"emitters": [{"particle": {"y": -1e39}}]}, "emitters[0].particle.y"),
    ({"initialParticles": {"particles": [{"position": [0, 1e39, 0]}]}},
     "initialParticles.particles[0].position[1]"),
    ({**FEW, "integration": {"timestep": 1e300}}, "integration.timestep"),
    ({**FEW, "integration": {"timestep": 1e20}}, "integration.timestep"),  # dt^2 overflows
    ({**FEW, "render": {"epsilon": 1e-300}}, "render.epsilon"),
    ({**FEW, "render": {"width": 1e-300, "center": [0, 0]}}, "render.width"),
    ({**FEW, "render": {"center": [1e300, 0], "width": 2}}, "render.center[0]"),
])
def test_numbers_beyond_float32_are_refused_at_their_path(doc, path):
    error = refused(doc, path, "out of range for float32 kernels")
    assert "float64" in str(error)  # the way out is named


def test_the_same_numbers_are_fine_in_float64():
    doc = {**FEW, "forces": [{"kernel": "gravity", "mass": 1e300}],
           "integration": {"precision": "float64"}}
    assert loads(json.dumps(doc)).forces[0].mass == 1e300


def test_a_number_too_small_for_a_double_is_not_silently_zero():
    refused_text = '{"forces": [{"kernel": "wind", "strength": 1e-400}]}'
    with pytest.raises(SceneError, match=r"forces\[0\]\.strength: a nonzero number too small"):
        loads(refused_text)
    assert loads('{"forces": [{"kernel": "wind", "strength": 0e-400}]}').forces[0].strength == 0


def test_lifetimes_beyond_the_frame_counter_are_refused():
    refused({"emitters": [{"birthRate": 1, "lifetime": 1e12}]}, "emitters[0].lifetime",
            "32-bit frame numbers")
    ok = loads(json.dumps({"emitters": [{"birthRate": 1, "lifetime": MAX_FRAMES - 1}]}))
    assert ok.emitters[0].lifetime == MAX_FRAMES - 1


def test_stepping_past_the_frame_counter_is_refused(runtime):
    sim = Simulation(loads(json.dumps(FEW)), runtime=runtime)
    with pytest.raises(ValueError, match="32-bit"):
        sim.step(MAX_FRAMES + 1)
    assert sim.frame == 0


@pytest.mark.parametrize("arc", [(7.0, 20.0), (3.0, -9.0), (-20.0, -19.0)])
def test_emission_arcs_outside_one_turn_or_reversed_run(runtime, arc):
    doc = {"emitters": [{"birthRate": 5, "initialVelocity": 1,
                         "emissionAngleStart": arc[0], "emissionAngleEnd": arc[1]}]}
    sim = Simulation(loads(json.dumps(doc)), runtime=runtime)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no NumPy warning leaks either
        sim.step(3)
    assert sim.live_count == 15


def _births_beyond_this_host() -> tuple[dict, str]:
    """Births a frame whose making alone exceeds this host's memory (a fixed rate fits
    the 128 GiB of a large machine, whose GPU then holds the slots too), and the path
    the refusal names: the births, or the slots where they pass 32-bit counts first."""
    births = int(0.6 * host_memory() / HOST_BYTES_PER_BIRTH)
    slots = EmitterManager.initial_capacity(
        loads(json.dumps({"emitters": [{"birthRate": births}]})).emitters, 0)
    return ({"emitters": [{"birthRate": births}]},
            "emitters[0].birthRate" if slots <= MAX_PARTICLES else "emitters")


@pytest.mark.parametrize(("doc", "path"), [
    _births_beyond_this_host(),
    ({"emitters": [{"birthRate": 1, "bursts": [{"frame": 1, "count": 10**9}]}]}, "emitters"),
    ({"initialParticles": {"count": 2**31 - 1}}, "initialParticles.count"),
])
def test_memory_is_checked_before_it_is_allocated(runtime, doc, path):
    system = loads(json.dumps(doc))
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(SceneError) as info:
            Simulation(system, runtime=runtime).step(1)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert f": {path}" in str(info.value), str(info.value)
    assert peak < 64 * 2**20, f"{peak / 2**20:.0f} MiB allocated before refusing"
    assert time.perf_counter() - start < 5


# -- render numbers, counts and frame counts ------------------------------------------

VIEW = {"center": [0, 0], "width": 2, "resolution": [64, 48]}


@pytest.mark.parametrize(("render", "path", "words"), [
    ({**VIEW, "epsilon": 1e20}, "render.epsilon", "a disc wider than the renderers draw"),
    ({"exposure": 1e300}, "render.exposure", "more light than float32 frames hold"),
    ({"exposure": 1e-45}, "render.exposure", "less light than float32 frames resolve"),
    ({"exposure": 1e29, "mode": "smooth", "epsilon": 10}, "render.exposure", "more light"),
    ({"exposure": {"keys": [[0, 1e-20], [9, 1e20]]}}, "render.exposure", "keys too far"),
    ({"color": {"by": "age", "range": [-3e38, 3e38]}}, "render.color.range",
     "cannot divide by"),
    ({"color": {"by": "age", "ramp": [[0, [1e39, 0, 0]]]}}, "render.color.ramp[0][1][0]",
     "out of range"),
    ({"fade": {"in": 1e-45}}, "render.fade.in", "out of range"),
])
def test_render_numbers_that_would_make_a_frame_nan_or_inf_are_refused(render, path, words):
    refused({**FEW, "render": render}, path, words)


@pytest.mark.parametrize(("doc", "path"), [
    ({"integration": {"substeps": 3.5e38}}, "integration.substeps"),
    ({"integration": {"substeps": 2**16 + 1}}, "integration.substeps"),
    ({"initialParticles": {"count": 2**31}}, "initialParticles.count"),
    ({"emitters": [{"bursts": [{"frame": 1, "count": 2**40}]}]},
     "emitters[0].bursts[0].count"),
])
def test_counts_beyond_what_the_engine_finishes_or_holds_are_refused(doc, path):
    refused(doc, path, "than the engine")


@pytest.mark.parametrize(("mode", "method"), [("smooth", "exact"), ("smooth", "splat"),
                                               ("cloudy", "exact")])
@pytest.mark.parametrize("end", [0, 1])
def test_frames_at_the_light_bounds_are_finite_and_not_black(runtime, mode, method, end):
    from particles.scene.limits import light_range
    from particles.scene.modes import MODES

    epsilon = 0.25
    exposure = light_range()[end] / MODES[mode].peak(epsilon)
    doc = {"initialParticles": {"particles": [{"position": [0, 0, 0]}] * 8},
           "render": {**VIEW, "epsilon": epsilon, "mode": mode, "method": method,
                      "exposure": exposure}}
    image = Simulation(loads(json.dumps(doc)), runtime=runtime).render()
    assert np.isfinite(image).all() and image.max() > 0


def test_an_auto_exposure_stays_within_the_light_bounds():
    from dataclasses import replace

    from particles.render.auto import within_light
    from particles.scene.limits import light_range

    render = replace(loads(json.dumps(FEW)).render, epsilon=0.5)
    least, most = light_range()
    assert within_light(1e-300, render) * 0.5 == pytest.approx(least)
    assert within_light(1e300, render) * 0.5 == pytest.approx(most)
    assert within_light(3.0, render) == 3.0


@pytest.mark.parametrize("frames", [np.int32(2**31 - 1), np.int64(2**40), 2**31, -1])
def test_frame_counts_are_checked_as_python_integers(runtime, frames):
    sim = Simulation(loads(json.dumps(FEW)), runtime=runtime)
    start = time.perf_counter()
    for call in (sim.step, lambda n: sim.run(n, out=None)):
        with pytest.raises(ValueError, match="frame"):
            call(frames)
    assert sim.frame == 0 and time.perf_counter() - start < 1
    with pytest.raises(ValueError, match="checkpoint_every"):
        sim.run(1, out=None, checkpoint=Path("c.npz"), checkpoint_every=np.int64(2**40))
    sim.step(np.int32(2))  # a NumPy integer in range is a whole number
    assert sim.frame == 2 and isinstance(sim.frame, int)


def test_a_frame_count_beyond_the_counter_exits_2_before_the_device(tmp_path, capsys,
                                                                    no_simulation):
    from particles.cli import main

    scene = tmp_path / "s.psys"
    scene.write_text(json.dumps(FEW))
    assert main(["run", str(scene), "--no-output", "--frames", str(10**12)]) == 2
    err = capsys.readouterr().err
    assert "--frames: got 1000000000000" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("options", [["-o", "out"], ["-o", "out", "--format", "exr"]])
def test_frames_too_big_for_memory_are_refused_before_simulating(tmp_path, monkeypatch,
                                                                 capsys, options):
    """The image, its sums, depth, the splat's grid and FFT and the frames being written
    are counted before anything is simulated (a 16384 x 16384 scene once ran 38 s into a
    MemoryError). The host is made 4 GiB, so that this holds on any machine."""
    from particles import preflight
    from particles.cli import main

    monkeypatch.setattr(preflight, "host_memory", lambda: 4.0 * 2**30)
    steps = []
    monkeypatch.setattr(Simulation, "step", lambda self, frames=1: steps.append(frames))
    monkeypatch.chdir(tmp_path)
    scene = tmp_path / "big.psys"
    scene.write_text(json.dumps({**FEW, "render": {"resolution": [16384, 16384]}}))
    start = time.perf_counter()
    assert main(["run", str(scene), "-n", "2", "-q", *options]) == 2
    err = capsys.readouterr().err
    assert f"{scene}: render.resolution: frames of 16,384 x 16,384 pixels need" in err, err
    assert "expected a resolution of at most about" in err
    assert steps == [] and not (tmp_path / "out").exists()
    assert time.perf_counter() - start < 20
    # A run that renders nothing needs none of it.
    assert main(["run", str(scene), "-n", "1", "-q", "--no-output"]) == 0


def test_rendering_from_python_is_checked_too(runtime, monkeypatch):
    """render() and render_depth() check their buffers before the first is made: a
    16384 x 16384 float32 image alone is 1 GiB, over 80 % of a host made 1 GiB."""
    from particles import preflight

    monkeypatch.setattr(preflight, "host_memory", lambda: 1.0 * 2**30)
    sim = Simulation(loads(json.dumps({**FEW, "render": {"resolution": [16384, 16384]}})),
                     runtime=runtime)
    for draw in (sim.render, sim.render_depth):
        with pytest.raises(SceneError, match=r"render\.resolution: frames of 16,384 x 16,384"):
            draw()
        assert sim._renderer is None


def test_collider_numbers_are_held_to_the_same_limits():
    plane = {"shape": "plane", "normal": [0, 1e-300, 0]}
    refused({**FEW, "colliders": [plane]}, "colliders[0].normal[1]", "out of range")
    refused({**FEW, "colliders": [{"shape": "sphere", "radius": 1e39}]}, "colliders[0].radius",
            "out of range")
    # In float64 the normal is fine, and its direction is found without its square
    # underflowing (it was packed as NaN).
    from particles.colliders import SHAPES

    system = loads(json.dumps({**FEW, "colliders": [plane],
                               "integration": {"precision": "float64"}}))
    record = SHAPES["plane"].pack(system.colliders[0])
    assert record[3:6] == [0.0, 1.0, 0.0]


def test_a_small_scene_is_not_refused_for_tile_lists_it_cannot_fill(runtime, monkeypatch):
    """The exact rasteriser's tile lists grow only as far as a frame needs, one entry per
    slot and tile at most, so the memory check counts no more than that: a small scene
    rendered with its depth pass on a device of 128 MiB (Oclgrind's) was refused for
    two 64 MiB list budgets it could never fill. The lists a frame does grow stay within
    what was counted."""
    from particles.render.exact import ExactRasteriser

    doc = {"initialParticles": {"count": 40},
           "render": {"resolution": [48, 32], "method": "exact", "epsilon": 0.1}}
    sim = Simulation(loads(json.dumps(doc)), runtime=runtime)
    settings, traits = sim.system.render, runtime.traits
    capacity = sim.state.capacity
    counted = ExactRasteriser.footprint(settings, traits, sim.plan.real_bytes,
                                        capacity=capacity)
    assert counted.device < 2**20
    unbounded = ExactRasteriser.footprint(settings, traits, sim.plan.real_bytes)
    assert unbounded.device > 32 * 2**20  # without the slots, the whole budget
    image = sim.render()
    depth = sim.render_depth()
    assert image.shape[:2] == depth.shape[:2] == (32, 48)
    renderer = sim._renderer
    for raster in (renderer.rasteriser, renderer._depth_rasteriser):
        if raster is not None and raster._list is not None:
            grown = raster._list_entries * raster._entry_bytes
            assert grown <= counted.device, (grown, counted)


def test_every_rasteriser_counts_its_memory_for_the_slots_given():
    """render_footprint hands every rasteriser the slots' count: each registered one
    takes it (the preview once did not, and every preview run failed its memory check)."""
    from particles.render.pipeline import RASTERISERS
    from particles.runtime.traits import GENERIC_CPU

    settings = loads(json.dumps({**FEW, "render": {"resolution": [64, 48]}})).render
    for name, rasteriser in RASTERISERS.items():
        small = rasteriser.footprint(settings, GENERIC_CPU, 4, 0, capacity=16)
        large = rasteriser.footprint(settings, GENERIC_CPU, 4, 0, capacity=2**20)
        assert 0 < small.device <= large.device, name
