"""The frame plan matches the scene, and a run does exactly what the plan says."""

from __future__ import annotations

import pytest

from particles.plan import plan_frame
from particles.runtime import Runtime
from particles.scene.model import Emitter, Falloff, Force, InitialParticles, Integration, System
from particles.simulation import Simulation

WELL = Force("gravity", mass=1e11, position=(1.0, 1.0, 0.5))
PUSH = Force("normal", falloff=Falloff(strength=2.0), position=(0.3, 0.3, 0.5))

SCENES = {
    "wells only": System(initial_particles=InitialParticles(count=100), forces=(WELL, PUSH)),
    "n-body": System(initial_particles=InitialParticles(count=100), forces=(Force("nbody"),)),
    "emitters": System(forces=(WELL,), emitters=(Emitter(birth_rate=20),)),
    "mortal emitters + n-body": System(
        forces=(Force("nbody"), WELL), emitters=(Emitter(birth_rate=5, lifetime=3),),
        integration=Integration(substeps=3),
    ),
}


def all_defines(plan):
    return {k for p in plan.programs for k in p.defines}


def test_scene_without_nbody_or_emitters_compiles_only_its_point_forces():
    plan = plan_frame(SCENES["wells only"])
    assert plan.kernels == ("integrate",)
    assert [p.source for p in plan.programs] == ["integrators/verlet.cl", "check.cl",
                                                 "render.cl"]
    defines = all_defines(plan)
    assert {"HAS_GRAVITY", "HAS_NORMAL", "NORMAL_FALLOFF_POW"} <= defines
    assert not defines & {"HAS_NBODY", "HAS_PAIR_FORCES", "HAS_LIFETIME", "HAS_WIND",
                          "FORCE_NOISE", "HAS_FIXED"}
    assert plan.source_defines("integrators/verlet.cl")["NORMAL_FALLOFF_POW"] == 2
    assert plan.bytes_per_frame("host->device", writing=False) == 0
    assert plan.bytes_per_frame("device->host", writing=False) == 0


def test_real_falloff_exponent_keeps_powr():
    scene = System(forces=(Force("normal", falloff=Falloff(strength=1.5)),))
    assert "NORMAL_FALLOFF_POW" not in all_defines(plan_frame(scene))


def test_nbody_scene_adds_the_pair_kernel_and_no_emitter_work():
    plan = plan_frame(SCENES["n-body"])
    assert plan.kernels == ("pair_forces", "integrate")
    assert "spawn.cl" not in [p.source for p in plan.programs]
    assert plan.bytes_per_frame("host->device", writing=False) == 0
    assert "HAS_GRAVITY" not in all_defines(plan)


def test_emitter_scene_uploads_only_newborns():
    plan = plan_frame(SCENES["emitters"])
    assert plan.kernels == ("spawn", "integrate")
    assert plan.bytes_per_frame("host->device", writing=False) == 20 * 40
    assert "HAS_LIFETIME" not in all_defines(plan)  # immortal particles: no death buffer


def test_plan_text_names_kernels_and_bytes():
    text = plan_frame(SCENES["mortal emitters + n-body"]).describe()
    assert "3 x pair_forces" in text and "3 x integrate" in text and "1 x spawn" in text
    assert "200 B" in text  # 5 newborns x 40 B


@pytest.mark.parametrize("name", sorted(SCENES))
def test_run_executes_exactly_the_plan(runtime, name):
    system = SCENES[name]
    fresh = Runtime(runtime.device)  # its program cache holds only what this scene builds
    sim = Simulation(system, runtime=fresh)
    plan = sim.plan
    built = {source for source, _ in fresh._programs}
    for program in plan.programs:
        if program.when == "at start":
            assert program.source in built
    assert not built - {p.source for p in plan.programs}
    at_start = {}
    for lc in plan.launches:
        if lc.per == "start":
            at_start[lc.kernel] = at_start.get(lc.kernel, 0) + 1
    # Nothing to start from when the scene begins empty (OpenCL has no empty launches).
    assert dict(sim.launch_counts) == (at_start if sim.count else {})
    sim.launch_counts.clear()
    up0, frames = sim.bytes_up, 6
    sim.step(frames)
    per_frame = plan.launches_per_frame()
    # spawn is skipped in a frame with no births; here every frame has births.
    assert dict(sim.launch_counts) == {k: v * frames for k, v in per_frame.items()}
    assert sim.bytes_up - up0 == plan.bytes_per_frame("host->device", writing=False) * frames
    assert sim.bytes_down == 0  # nothing written, nothing copied back
