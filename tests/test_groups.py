"""Emitter groups: a force or collider with an ``emitters`` list acts only on the particles
of those emitters (and the initial ones with ``"initial"``).

Particles outside a group must move exactly as if the force or collider were not in the
scene at all (bit for bit: the group test is a select, not a product), those inside
must feel it as the NumPy reference says, and a scene without the key compiles exactly
the programs it did before groups existed.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from particles.engine.build import plan_frame
from particles.errors import SceneError
from particles.reference import physics as ref
from particles.scene.loader import loads
from particles.scene.model import (
    Collider,
    Emitter,
    ExplicitParticle,
    Force,
    InitialParticles,
    Integration,
    System,
)
from particles.simulation import Simulation

WELL = Force("gravity", mass=2e9, position=(0.0, -0.5, 0.0))


def two_emitters(forces, colliders=(), initial=8, precision="float64",
                 kernel="verlet") -> System:
    """Emitters "left" and "right" shooting upwards, and a few initial particles."""
    rng = np.random.default_rng(3)
    pos = rng.uniform(-0.3, 0.3, (initial, 3))
    return System(
        initial_particles=InitialParticles(particles=tuple(
            ExplicitParticle(tuple(p), (0.0, 0.5, 0.0)) for p in pos)),
        emitters=(Emitter(name="left", position=(-0.5, 0.0, 0.0), birth_rate=7,
                          initial_velocity=1.0, emission_angle_start=1.2,
                          emission_angle_end=1.9),
                  Emitter(name="right", position=(0.5, 0.0, 0.0), birth_rate=5,
                          initial_velocity=1.2, emission_angle_start=1.3,
                          emission_angle_end=2.0)),
        forces=tuple(forces), colliders=tuple(colliders),
        integration=Integration(kernel=kernel, timestep=0.01, substeps=2,
                                precision=precision), seed=11)


def run(runtime, system, frames=12):
    sim = Simulation(system, runtime=runtime)
    sim.step(frames)
    return sim.download("particle_pos")[:, :3], sim.emitter_indices


def compare(runtime, with_item: System, without: System, affected: set[int],
            share: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """Particles of emitters outside ``affected`` (-1: initial) move as if the item were
    absent, bit for bit; the affected ones do not."""
    got, emitter = run(runtime, with_item)
    want, emitter_base = run(runtime, without)
    np.testing.assert_array_equal(emitter, emitter_base)
    inside = np.isin(emitter, sorted(affected))
    assert inside.any() and (~inside).any()
    np.testing.assert_array_equal(got[~inside], want[~inside])
    # (A particle born at the very end of the last frame has not felt it yet.)
    moved = np.abs(got[inside] - want[inside]).max(axis=1) > 0
    assert moved.mean() > share, moved
    return got, emitter


WIND = Force("wind", strength=3.0, position=(1.0, 0.0, 0.0))


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_a_force_of_one_emitter_leaves_the_others_exactly_alone(runtime, precision):
    restricted = Force("wind", strength=3.0, position=(1.0, 0.0, 0.0), emitters=("right",))
    compare(runtime, two_emitters([WELL, restricted], precision=precision),
            two_emitters([WELL], precision=precision), {1})


@pytest.mark.parametrize("kernel", ["euler", "symplectic-euler", "leapfrog", "rk4"])
def test_every_integrator_keeps_the_group(runtime, kernel):
    restricted = Force("wind", strength=3.0, position=(1.0, 0.0, 0.0), emitters=("left",))
    floor = Collider("plane", point=(0.0, 0.2, 0.0), normal=(0.0, -1.0, 0.0),
                     emitters=("right",))
    compare(runtime, two_emitters([WELL, restricted], [floor], kernel=kernel),
            two_emitters([WELL], [Collider("plane", point=(0.0, 0.2, 0.0),
                                           normal=(0.0, -1.0, 0.0), emitters=("right",))],
                         kernel=kernel), {0})


def test_adding_a_group_keeps_the_other_forces_noise(runtime):
    # A noisy force's stream is keyed on its record's place, which the group mask moves
    # (the restricted force is of a kind of its own, after the others: without groups
    # their records would not move).
    noisy = [Force("wind", strength=0.4, noise=0.8, position=(0.0, 1.0, 0.0)),
             Force("gravity", mass=2e9, noise=0.5, position=(0.0, -0.5, 0.0)),
             Force("wind", strength=0.2, noise=0.3, position=(0.0, 0.0, 1.0))]
    restricted = Force("harmonic", strength=-3.0, position=(1.0, 0.0, 0.0),
                       emitters=("right",))
    compare(runtime, two_emitters([*noisy, restricted]), two_emitters(noisy), {1})


def test_emitters_may_be_named_by_index(runtime):
    restricted = Force("wind", strength=3.0, position=(1.0, 0.0, 0.0), emitters=(0,))
    compare(runtime, two_emitters([WELL, restricted]), two_emitters([WELL]), {0})


def test_a_collider_of_one_emitter_leaves_the_others_exactly_alone(runtime):
    floor = dict(shape="plane", point=(0.0, 0.15, 0.0), normal=(0.0, -1.0, 0.0), bounce=0.3)
    # Only the particles that reach the ceiling meet it.
    got, emitter = compare(runtime, two_emitters([WELL], [Collider(**floor, emitters=("left",))]),
                           two_emitters([WELL]), {0}, share=0.2)
    assert got[emitter == 0, 1].max() <= 0.15
    assert got[emitter == 1, 1].max() > 0.15


def test_initial_in_the_list_takes_the_initial_particles(runtime):
    restricted = Force("wind", strength=3.0, position=(1.0, 0.0, 0.0),
                       emitters=("initial", "left"))
    compare(runtime, two_emitters([WELL, restricted]), two_emitters([WELL]), {-1, 0})


def test_a_scene_with_groups_keeps_the_forces_without_them_for_everyone(runtime):
    # The unrestricted well still acts on all: the same run as with the well alone,
    # plus a force no particle is in the group of.
    idle = Force("wind", strength=3.0, position=(1.0, 0.0, 0.0), emitters=("initial",))
    got, _ = run(runtime, two_emitters([WELL, idle], initial=0))
    want, _ = run(runtime, two_emitters([WELL], initial=0))
    np.testing.assert_array_equal(got, want)


def test_the_restricted_acceleration_matches_numpy(runtime):
    restricted = Force("harmonic", strength=-4.0, position=(0.1, 0.3, 0.0),
                       emitters=("initial", "right"))
    system = two_emitters([WELL, restricted], initial=20)
    sim = Simulation(system, runtime=runtime)
    sim.step(10)
    # Per slot, as the accelerations and downloads are.
    emitter = sim.state.slots.slot_emitter[:sim.count]
    alive = sim.alive_mask
    got = sim.accelerations()
    pos = sim.download("particle_pos")[:, :3]
    prev = sim.download("particle_prev_pos")[:, :3]
    want = ref.total_accel(system, pos, (pos - prev) / sim.timestep, np.ones(len(pos)),
                           emitter=emitter)
    np.testing.assert_allclose(got[alive], want[alive], rtol=0,
                               atol=1e-11 * max(1.0, float(np.abs(want).max())))
    # The reference's group is what the kernel honoured: left's particles feel the well
    # alone, the others the well and the spring.
    well_only = ref.total_accel(two_emitters([WELL], initial=20), pos, pos, np.ones(len(pos)))
    left = alive & (emitter == 0)
    others = alive & (emitter != 0)
    assert left.any() and others.any()
    np.testing.assert_allclose(got[left], well_only[left], rtol=0, atol=1e-11 * 1e3)
    assert (np.abs(got[others] - well_only[others]).max(axis=1) > 1e-6).all()


def test_a_scene_with_a_restricted_force_reports_no_energy():
    from particles.diagnostics import check_energy_defined

    with pytest.raises(SceneError, match=r"forces\[1\]: a gravity force acts on some "
                       r"emitters' particles only"):
        check_energy_defined(two_emitters([WELL, Force("gravity", emitters=("left",))]))
    check_energy_defined(two_emitters([WELL]))


def _file(forces, colliders=(), emitters=None) -> str:
    return json.dumps({
        "initialParticles": {"count": 4},
        "emitters": emitters if emitters is not None else [
            {"name": "left", "birthRate": 1}, {"name": "right", "birthRate": 1}],
        "forces": forces, "colliders": list(colliders)})


@pytest.mark.parametrize(("forces", "colliders", "json_path", "expected"), [
    ([{"kernel": "gravity"}, {"kernel": "gravity", "emitters": ["left", "centre"]}], [],
     "forces[1].emitters[1]", '"initial", "left", "right"'),
    ([], [{"shape": "plane", "emitters": ["nope"]}], "colliders[0].emitters[0]",
     '"initial", "left", "right"'),
    ([{"kernel": "wind", "emitters": [2]}], [], "forces[0].emitters[0]",
     "an index from 0 to 1"),
    ([{"kernel": "wind", "emitters": []}], [], "forces[0].emitters", "non-empty list"),
    ([{"kernel": "nbody", "emitters": ["left"]}], [], "forces[0].emitters",
     'no "emitters" key on a "nbody" force'),
])
def test_bad_groups_name_the_file_and_place(forces, colliders, json_path, expected):
    with pytest.raises(SceneError) as info:
        loads(_file(forces, colliders), "scene.psys")
    message = str(info.value)
    assert message.startswith(f"scene.psys: {json_path}: "), message
    assert info.value.json_path == json_path
    assert expected in message


def test_a_name_two_emitters_share_is_refused_where_it_is_used():
    emitters = [{"name": "twin", "birthRate": 1}, {"name": "twin", "birthRate": 1}]
    with pytest.raises(SceneError, match=r"forces\[0\]\.emitters\[0\]: emitters 0 and 1"):
        loads(_file([{"kernel": "wind", "emitters": ["twin"]}], emitters=emitters), "s.psys")
    loads(_file([{"kernel": "wind", "emitters": [1]}], emitters=emitters), "s.psys")


def test_more_emitters_than_mask_bits_are_refused_only_with_groups():
    many = [{"birthRate": 1} for _ in range(32)]
    loads(_file([{"kernel": "wind"}], emitters=many))
    with pytest.raises(SceneError, match=r"emitters\[31\]: too many emitters.*at most 31"):
        loads(_file([{"kernel": "wind", "emitters": [0]}], emitters=many), "s.psys")


def test_groups_round_trip_through_the_file_form():
    text = _file([{"kernel": "wind", "emitters": ["right", "initial", 0]}],
                 [{"shape": "plane", "emitters": [1]}])
    system = loads(text)
    again = loads(json.dumps(system.to_json()))
    assert again.forces == system.forces and again.colliders == system.colliders
    assert system.group_mask(system.forces[0]) == 0b111
    assert system.group_mask(system.colliders[0]) == 0b100


def test_only_a_scene_with_groups_has_the_group_buffer_and_define():
    plain = plan_frame(two_emitters([WELL, WIND]))
    grouped = plan_frame(two_emitters([WELL, Force("wind", emitters=("left",))]))
    for plan, on in ((plain, False), (grouped, True)):
        defines = plan.source_defines("integrators/verlet.cl")
        assert ("GROUPS" in defines) is on
        assert ("GROUPS" in plan.source_defines("spawn.cl")) is on
    assert grouped.bytes_per_particle == plain.bytes_per_particle + 4
