"""Misusing the Python API is a TypeError or ValueError (or SceneError, a ValueError)
saying what was expected; a broken state is a SimulationError, worded for what happened.

A Simulation takes a System, a .psys path (read with particles.load) or a dict of a
scene's keys (particles.from_dict). Once the state is found non-finite, reading it back
or drawing it raises; a message says "blew up" only when something went non-finite or
flew off, names the frames it can have happened in when some went unchecked, and tells a
particle that merely stands beyond the range limit from an instability.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import particles
from particles.errors import DeviceError, PrecisionWarning, SceneError, SimulationError
from particles.scene import from_dict
from particles.simulation import Simulation

SYSTEMS = Path(__file__).resolve().parents[1] / "systems"
SMALL = {"initialParticles": {"count": 8}}

#: A spring a 2.1 timestep makes unstable (omega dt > 2): it flies off within ~60 frames.
UNSTABLE = {"initialParticles": {"particles": [{"position": [1000.0, 0.0, 0.0]}]},
            "forces": [{"kernel": "normal", "strength": -1.0,
                        "falloff": {"strength": -1.0, "min": 0.0, "max": 1e30}}],
            "integration": {"timestep": 2.1},
            "render": {"resolution": [16, 16], "center": [0, 0], "width": 1e4}}

#: A timestep so large that one step overflows float32: non-finite at once.
OVERFLOWING = {"initialParticles": {"count": 10},
               "forces": [{"kernel": "gravity", "mass": 1e38,
                           "particle": {"fixed": True, "x": 0.5, "y": 0.5, "z": 0.5}}],
               "integration": {"timestep": 1e15},
               "render": {"resolution": [16, 16], "center": [0.5, 0.5], "width": 2}}


@pytest.fixture
def sim(runtime):
    return Simulation(from_dict(SMALL), runtime=runtime)


# -- what Simulation takes -------------------------------------------------------------


def test_a_path_is_loaded(runtime):
    path = SYSTEMS / "gravity.psys"
    want = Simulation(particles.load(path), runtime=runtime).positions
    for given in (path, str(path)):
        got = Simulation(given, runtime=runtime)
        assert got.system.source == path
        np.testing.assert_array_equal(got.positions, want)


def test_a_missing_path_is_a_scene_error(runtime, tmp_path):
    with pytest.raises(SceneError, match="cannot read the file"):
        Simulation(str(tmp_path / "nope.psys"), runtime=runtime)


def test_json_text_is_refused_pointing_at_loads(runtime):
    with pytest.raises(TypeError, match=r"particles\.loads"):
        Simulation('{"initialParticles": {"count": 1}}', runtime=runtime)


def test_a_dict_is_built_with_from_dict(runtime):
    sim = Simulation({**SMALL, "seed": 3}, runtime=runtime)
    want = Simulation(from_dict({**SMALL, "seed": 3}), runtime=runtime)
    np.testing.assert_array_equal(sim.positions, want.positions)
    with pytest.raises(SceneError, match=r"initialParticles\.cuont"):
        Simulation({"initialParticles": {"cuont": 1}}, runtime=runtime)


@pytest.mark.parametrize("scene", [None, 5, b"x.psys", [SMALL]])
def test_other_scenes_are_a_type_error(runtime, scene):
    with pytest.raises(TypeError, match="Simulation takes a scene"):
        Simulation(scene, runtime=runtime)


@pytest.mark.parametrize(("device", "error"), [(5, TypeError), (1.5, TypeError),
                                               ("", DeviceError), ("  ", DeviceError)])
def test_a_bad_device_says_what_it_takes(device, error):
    with pytest.raises(error, match="platform:device"):
        Simulation(from_dict(SMALL), device=device)


def test_a_bad_runtime_is_a_type_error_and_not_beside_a_device(runtime):
    with pytest.raises(TypeError, match="Runtime"):
        Simulation(from_dict(SMALL), runtime="pocl")
    with pytest.raises(ValueError, match="not both"):
        Simulation(from_dict(SMALL), device="cpu", runtime=runtime)


@pytest.mark.parametrize(("seed", "error"), [(-1, ValueError), (2**63, ValueError),
                                             (2**80, ValueError), (1.5, TypeError),
                                             (True, TypeError), ("3", TypeError)])
def test_a_bad_seed_says_what_it_takes(runtime, seed, error):
    with pytest.raises(error, match=r"seed must be") as caught:
        Simulation(from_dict(SMALL), runtime=runtime, seed=seed)
    assert "2**63 - 1" in str(caught.value) or "whole number" in str(caught.value)


def test_numpy_integer_seeds_are_whole_numbers(runtime):
    assert Simulation(from_dict(SMALL), runtime=runtime, seed=np.int64(7)).seed == 7


# -- stepping and running --------------------------------------------------------------


@pytest.mark.parametrize(("frames", "error"), [(-1, ValueError), (1.5, TypeError),
                                               (True, TypeError), ("2", TypeError)])
def test_step_takes_a_whole_number_of_frames(sim, frames, error):
    with pytest.raises(error, match="step"):
        sim.step(frames)
    assert sim.frame == 0


def test_step_takes_numpy_integers(sim):
    sim.step(np.int32(2))
    assert sim.frame == 2


def test_run_refuses_bad_frames_and_an_empty_folder(sim):
    with pytest.raises(ValueError, match="folder"):
        sim.run(1, out="")
    with pytest.raises(TypeError, match="whole number"):
        sim.run(1.5, out=None)
    with pytest.raises(ValueError, match="frames"):
        sim.run(-1, out=None)
    assert sim.frame == 0


@pytest.mark.parametrize(("value", "error"), [("fast", TypeError), (None, TypeError),
                                              (0.0, ValueError), (float("nan"), ValueError)])
def test_a_bad_timestep_says_what_it_takes(sim, value, error):
    with pytest.raises(error, match="timestep"):
        sim.timestep = value


# -- a broken state --------------------------------------------------------------------


def test_a_non_finite_state_is_never_read_back_or_drawn(runtime):
    sim = Simulation(from_dict(OVERFLOWING), runtime=runtime)
    sim.step(3)
    with pytest.raises(SimulationError, match="non-finite positions") as first:
        _ = sim.positions
    # Remembered: every later read or drawing gives the same error, cheaply.
    for read in (lambda: sim.positions, lambda: sim.velocities, sim.check, sim.render,
                 sim.render_depth, sim.energy, sim.angular_momentum):
        with pytest.raises(SimulationError) as again:
            read()
        assert str(again.value) == str(first.value)


@pytest.mark.parametrize("kernel", ["verlet", "euler", "rk4", "leapfrog"])
def test_velocities_of_a_non_finite_state_raise(runtime, kernel):
    scene = {**OVERFLOWING, "integration": {**OVERFLOWING["integration"], "kernel": kernel}}
    sim = Simulation(from_dict(scene), runtime=runtime)
    sim.step(3)
    with pytest.raises(SimulationError, match="blew up"):
        _ = sim.velocities


def test_a_blow_up_found_late_names_the_frames_it_can_have_happened_in(runtime):
    # Checked every frame, the blow-up is found at the frame it happened.
    every = Simulation(from_dict(UNSTABLE), runtime=runtime)
    with pytest.raises(SimulationError) as exact:
        for _ in range(200):
            every.step()
            every.check()
    happened = every.frame
    assert str(exact.value).startswith(f"frame {happened}: the simulation blew up: ")
    assert 10 < happened < 200
    # Checked only at the end (a run writing no frames), the message gives the range.
    late = Simulation(from_dict(UNSTABLE), runtime=runtime)
    with pytest.raises(SimulationError) as found:
        late.run(200, out=None)
    text = str(found.value)
    assert "blew up in frames 1-200" in text and "found at frame 200" in text, text
    assert "timestep" in text


def test_a_particle_standing_beyond_the_range_limit_is_not_called_a_blow_up(runtime):
    scene = {"initialParticles": {"particles": [{"position": [1e20, 0, 0]},
                                                {"position": [0.5, 0.5, 0.5]}]},
             "forces": [{"kernel": "gravity", "mass": 1e10}],
             "render": {"resolution": [16, 16], "center": [0, 0], "width": 4}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PrecisionWarning)
        sim = Simulation(from_dict(scene), runtime=runtime)
    sim.step(3)
    assert np.isfinite(sim.positions).all()  # finite: read back as it is
    with pytest.raises(SimulationError) as caught:
        sim.check()
    text = str(caught.value)
    assert "blew up" not in text and "timestep" not in text, text
    assert "1 particle(s) stand beyond |x| = 1e+18" in text and "not moving" in text, text
    assert "float64" in text
    with pytest.raises(SimulationError, match="not moving"):
        sim.render()


def test_a_particle_flying_beyond_the_range_limit_is_a_blow_up(runtime):
    sim = Simulation(from_dict(UNSTABLE), runtime=runtime)
    sim.step(200)
    assert np.isfinite(sim.positions).all() and np.abs(sim.positions).max() > 1e18
    with pytest.raises(SimulationError, match=r"blew up .*1 particle\(s\) beyond"):
        sim.check()
