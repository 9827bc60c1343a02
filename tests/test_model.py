"""The scene model checks itself: a scene built or changed in Python gets the same checks
and errors as a file; the step parameters reach the kernels field by field."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyopencl as cl
import pytest

import particles
from conftest import SYSTEMS
from particles.errors import SceneError
from particles.params import step_bytes, step_dtype, step_params
from particles.scene import Emitter, Falloff, Force, InitialParticles, Integration, Render, System


def test_replace_gets_the_files_check():
    """Today's bug: birth_rate=-50 passed and gave no particles."""
    system = particles.load(SYSTEMS / "gravity.psys")
    with pytest.raises(SceneError) as from_python:
        dataclasses.replace(system.emitters[0], birth_rate=-50)
    with pytest.raises(SceneError) as from_file:
        particles.loads('{"emitters": [{"birthRate": -50}]}', "e.psys")
    for err in (from_python.value, from_file.value):
        assert err.problem == "too small" and err.expected == "a number >= 0"
    assert from_python.value.json_path == "birthRate"
    assert from_file.value.json_path == "emitters[0].birthRate"


@pytest.mark.parametrize(("make", "json_path"), [
    (lambda: Falloff(min=5.0, max=1.0), "min"),
    (lambda: Integration(timestep=0.0), "timestep"),
    (lambda: Integration(kernel="runge-kutta"), "kernel"),
    (lambda: Render(epsilon=-1.0), "epsilon"),
    (lambda: Render(mode="glow"), "mode"),
    (lambda: InitialParticles(count=-3), "count"),
    (lambda: InitialParticles(box_min=(0, 0, 2), box_max=(1, 1, 1)), "box.min[2]"),
    (lambda: Emitter(lifetime=-2.0), "lifetime"),
    (lambda: Emitter(birth_rate=float("nan")), "birthRate"),
    (lambda: Force("normal", noise=-1.0), "noise"),
    (lambda: Force("gravity", cohesion=0.5), "cohesion"),
    (lambda: Force("nbody", noise=0.5), "noise"),
    (lambda: Force("boids", separation_radius=0.0), "separationRadius"),
    (lambda: Force("no_such_kind"), "kernel"),
    (lambda: Force("vortex", axis=(0.0, 0.0, 0.0)), "axis"),
    (lambda: System(seed=-1), "seed"),
    (lambda: System(forces=(Force("nbody"),
                            Force("nbody", softening=particles.scene.Softening("plummer")))),
     "forces[1].softening"),
])
def test_python_objects_refuse_what_a_file_would(make, json_path):
    with pytest.raises(SceneError) as info:
        make()
    assert info.value.json_path == json_path, str(info.value)
    assert str(info.value).endswith(".") and "got" in str(info.value)


def test_forces_are_frozen_replaceable_and_compare_by_value():
    force = Force("gravity", mass=2e10, position=(1, 2, 3))
    assert force.mass == 2e10 and force.position == (1.0, 2.0, 3.0)
    assert force.softening == particles.scene.Softening()
    stronger = dataclasses.replace(force, strength=3.0)
    assert (stronger.strength, stronger.mass) == (3.0, 2e10)
    assert dataclasses.replace(force, mass=5.0).mass == 5.0
    assert Force("gravity", mass=2e10, position=(1, 2, 3)) == force
    assert hash(force) == hash(Force("gravity", mass=2e10, position=(1, 2, 3)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        force.strength = 2.0  # type: ignore[misc]
    with pytest.raises(AttributeError):
        _ = force.cohesion


def test_a_scene_round_trips_through_its_file_form():
    for path in sorted(SYSTEMS.glob("*.psys")):
        system = particles.load(path)
        again = particles.from_dict(system.to_json(), str(path))
        assert dataclasses.replace(again, source=path) == system, path.name


def test_step_parameters_reach_the_kernel_field_by_field(runtime):
    """kernels/common.h's step_params and particles.params.step_dtype have one layout."""
    src = """
    #include "common.h"
    __kernel void echo(const step_params s, __global double *reals, __global uint *ints)
    {
        reals[0] = s.dt; reals[1] = s.dt_prev; reals[2] = s.time;
        ints[0] = s.step_index; ints[1] = (uint)s.frame; ints[2] = s.seed_lo;
        ints[3] = s.seed_hi;
    }
    """
    for double in ([False, True] if runtime.has_fp64 else [False]):
        defines = {"PRECISION_DOUBLE": True} if double else {}
        real = np.float64 if double else np.float32
        if not double:
            src_used = src.replace("__global double", "__global float")
        else:
            src_used = src
        prg = cl.Program(runtime.context, src_used).build(
            options=list(runtime.options(defines)))
        step = step_params(real, dt=0.25, dt_prev=0.5, time=12.5, step_index=2**32 + 7,
                           frame=-3 & 0x7FFFFFFF, seed=(5 << 32) | 9)
        assert step.dtype == step_dtype(real)
        assert step.tobytes() == step_bytes(real, dt=0.25, dt_prev=0.5, time=12.5,
                                            step_index=2**32 + 7, frame=-3 & 0x7FFFFFFF,
                                            seed=(5 << 32) | 9)
        reals = np.zeros(3, real)
        ints = np.zeros(4, np.uint32)
        rb = cl.Buffer(runtime.context, cl.mem_flags.WRITE_ONLY, reals.nbytes)
        ib = cl.Buffer(runtime.context, cl.mem_flags.WRITE_ONLY, ints.nbytes)
        cl.Kernel(prg, "echo")(runtime.queue, (1,), (1,), step, rb, ib)
        cl.enqueue_copy(runtime.queue, reals, rb)
        cl.enqueue_copy(runtime.queue, ints, ib)
        assert reals.tolist() == [0.25, 0.5, 12.5]
        assert ints.tolist() == [7, -3 & 0x7FFFFFFF, 9, 5]
