"""Values the schema accepts but the engine's types cannot hold are refused at their JSON
path, and memory is checked before it is allocated (particles.scene.limits,
particles.preflight). Each case here once crashed, leaked NumPy warnings, blamed the
timestep or silently changed the scene."""

from __future__ import annotations

import json
import time
import tracemalloc
import warnings

import pytest

from particles.errors import SceneError
from particles.scene.limits import MAX_FRAMES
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
    with pytest.raises(ValueError, match="32-bit frame numbers"):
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


@pytest.mark.parametrize(("doc", "path"), [
    ({"emitters": [{"birthRate": 1e8}]}, "emitters[0].birthRate"),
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
