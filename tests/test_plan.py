"""The frame plan matches the scene, and a run does exactly what the plan says.

"Exactly": the programs built (source and every define, the device's choices
included), the launches of every kernel at the start, in a frame and in a written
frame (check and render, splat renders included), and the bytes each moves, on every
scene in systems/ and on small scenes covering each path.
"""

from __future__ import annotations

import pytest

import particles
from conftest import SYSTEMS
from particles.engine.build import plan_frame
from particles.runtime import Runtime
from particles.scene.model import (
    Emitter,
    Falloff,
    Force,
    InitialParticles,
    Integration,
    Render,
    System,
)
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
    "rk4 + boids, float64, splat": System(
        initial_particles=InitialParticles(count=300), forces=(Force("boids"), PUSH),
        integration=Integration(kernel="rk4", precision="float64"),
        render=Render(method="splat", epsilon=0.3, center=(0.5, 0.5), width=2.0),
    ),
}
SHIPPED = sorted(p.name for p in SYSTEMS.glob("*.psys"))
#: Frames to run: n-body is 16,384^2 pairs a frame, two-forces a million particles.
FRAMES = {"n-body.psys": 1, "two-forces.psys": 1}


def all_defines(plan):
    return {k for p in plan.programs for k in p.defines}


def test_scene_without_nbody_or_emitters_compiles_only_its_point_forces():
    plan = plan_frame(SCENES["wells only"])
    assert plan.kernels == ("integrate",)
    assert [p.source for p in plan.programs] == ["integrators/verlet.cl", "check.cl",
                                                 "project.cl", "render.cl"]
    defines = plan.source_defines("integrators/verlet.cl")
    assert defines["POINT_FORCE_KINDS"] == 2
    assert (defines["PF_KIND_0"], defines["PF_KIND_1"]) == ("gravity", "normal")
    assert defines["NORMAL_FALLOFF_POW"] == 2
    assert not all_defines(plan) & {"HAS_NBODY", "HAS_PAIR_FORCES", "HAS_LIFETIME",
                                    "FORCE_NOISE", "HAS_FIXED", "FORCES_NEED_VELOCITY"}
    assert plan.bytes_per_frame("host->device", writing=False) == 0
    assert plan.bytes_per_frame("device->host", writing=False) == 0


def test_numbers_are_not_defines():
    """Strengths, masses, points and weights live in the parameter buffer: scenes that
    differ only in such numbers build the same programs."""
    a = System(forces=(Force("gravity", mass=1e11, position=(1.0, 2.0, 3.0)),
                       Force("nbody", strength=2.0), Force("boids", cohesion=0.3)))
    b = System(forces=(Force("gravity", mass=5e9, strength=-2.0, position=(0.0, 1.0, 0.0)),
                       Force("nbody", strength=0.5), Force("boids", cohesion=0.9,
                                                           separation_radius=0.4)))
    assert plan_frame(a).programs == plan_frame(b).programs
    assert plan_frame(a).bytes_at_start("host->device") > 0


def test_a_static_scene_uploads_its_parameters_once():
    plan = plan_frame(SCENES["wells only"])
    start = [t for t in plan.transfers if t.per == "start" and "force parameters" in t.what]
    # A well's record is the 12-real header and 3 of its own, a normal force's the header.
    assert len(start) == 1 and start[0].bytes == (15 + 12) * 4
    assert not [t for t in plan.transfers if t.per != "start" and "parameters" in t.what]


def test_real_falloff_exponent_keeps_powr():
    scene = System(forces=(Force("normal", falloff=Falloff(strength=1.5)),))
    defines = plan_frame(scene).source_defines("integrators/verlet.cl")
    assert defines["NORMAL_FALLOFF_POW"] == -1  # powr at run time
    assert defines["NORMAL_FALLOFF_SHAPES"] == 1  # spheres only: no tube or plane code


def test_nbody_scene_adds_the_pair_kernel_and_no_emitter_work():
    plan = plan_frame(SCENES["n-body"])
    assert plan.kernels == ("pair_forces", "integrate")
    assert "spawn.cl" not in [p.source for p in plan.programs]
    assert plan.bytes_per_frame("host->device", writing=False) == 0
    assert "POINT_FORCE_KINDS" not in all_defines(plan)
    assert plan.source_defines("pairwise.cl")["NBODY_PARAMS"] == 0


def test_emitter_scene_uploads_only_newborns():
    plan = plan_frame(SCENES["emitters"])
    assert plan.kernels == ("spawn", "integrate")
    assert plan.bytes_per_frame("host->device", writing=False) == 20 * 40
    assert "HAS_LIFETIME" not in all_defines(plan)  # immortal particles: no death buffer


def test_plan_text_names_kernels_and_bytes_per_frame():
    text = plan_frame(SCENES["mortal emitters + n-body"]).describe()
    assert "3 x pair_forces" in text and "3 x integrate" in text and "1 x spawn" in text
    assert "per frame (1 per substep)" in text  # 3 substeps: 3 launches per frame
    assert "per substep " not in text.replace("(1 per substep)", "")
    assert "200 B" in text  # 5 newborns x 40 B


def test_splat_scenes_plan_the_splat():
    plan = plan_frame(SCENES["rk4 + boids, float64, splat"])
    assert plan.render_method == "splat"
    sources = [p.source for p in plan.programs]
    assert "render_splat.cl" in sources and "render.cl" not in sources
    assert {"locate", "scatter"} <= set(plan.launches_per_written_frame())


def _built(runtime: Runtime) -> set[tuple[str, tuple[str, ...]]]:
    return set(runtime._programs)


def _expected(runtime: Runtime, plan, when: set[str]) -> set[tuple[str, tuple[str, ...]]]:
    return {(p.source, runtime.options(p.defines)) for p in plan.programs if p.when in when}


def _run_and_compare(runtime, system: System, frames: int) -> None:
    fresh = Runtime(runtime.device)  # its caches hold only what this scene builds
    sim = Simulation(system, runtime=fresh)
    plan = sim.plan
    assert plan == plan_frame(system, fresh.traits)
    assert _built(fresh) == _expected(fresh, plan, {"at start"})
    at_start: dict[str, int] = {}
    for lc in plan.launches:
        if lc.per == "start":
            at_start[lc.kernel] = at_start.get(lc.kernel, 0) + lc.times
    # Nothing to start from when the scene begins empty (OpenCL has no empty launches).
    assert dict(sim.launch_counts) == (at_start if sim.count else {})
    assert sim.bytes_up == plan.bytes_at_start("host->device")
    if not sim.count:
        # A scene that starts empty has its first particles after the first frame's
        # steps (births come at the end of the frame they happen in): compare from then.
        sim.step()
        assert sim.count
    sim.launch_counts.clear()
    up0, down0 = sim.bytes_up, sim.bytes_down
    # Kill colliders copy back the slots they took, 4 B each, beyond the planned count.
    killed: list[int] = []
    slots = sim.state.slots
    kill = slots.kill
    slots.kill = lambda taken, frame: (killed.append(len(taken)), kill(taken, frame))[1]
    sim.step(frames)
    # spawn is skipped in a frame with no births; these scenes have births every frame.
    assert dict(sim.launch_counts) == {k: v * frames
                                       for k, v in plan.launches_per_frame().items()}
    assert sim.bytes_up - up0 == plan.bytes_per_frame("host->device", writing=False) * frames
    # Nothing written: only what the plan copies back a frame (nothing, or the kills).
    assert sim.bytes_down - down0 == (plan.bytes_per_frame("device->host", writing=False)
                                      * frames + 4 * sum(killed))
    # A written frame: the check and the render, exactly as planned (by the plan of the
    # view and exposure a pre-roll chose, where the scene leaves them to one).
    sim.build_output_programs()
    plan = sim.plan
    assert plan == plan_frame(sim.system, fresh.traits)
    sim.launch_counts.clear()
    up0, down0 = sim.bytes_up, sim.bytes_down
    sim.render()
    assert dict(sim.launch_counts) == plan.launches_per_written_frame()
    for direction, moved in (("host->device", sim.bytes_up - up0),
                             ("device->host", sim.bytes_down - down0)):
        planned = plan.bytes_per_frame(direction, True) - plan.bytes_per_frame(direction, False)
        assert moved == planned, direction
    assert _built(fresh) == _expected(fresh, plan, {"at start", "on the first written frame"})
    # Simulation.check() (and a run that writes nothing) builds check.cl, as planned.
    sim.check()
    assert _built(fresh) == _expected(fresh, plan, {p.when for p in plan.programs})


@pytest.mark.parametrize("name", sorted(SCENES))
def test_run_executes_exactly_the_plan(runtime, name):
    _run_and_compare(runtime, SCENES[name], 4)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scene_runs_exactly_its_plan(runtime, name):
    _run_and_compare(runtime, particles.load(SYSTEMS / name), FRAMES.get(name, 3))
