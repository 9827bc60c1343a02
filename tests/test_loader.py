"""Tests of the ``.psys`` loader: the original files, the new keys, framing and every error path."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from particles.errors import SceneError
from particles.scene import (
    FORCE_KERNELS,
    INTEGRATORS,
    PRECISIONS,
    RENDER_MODES,
    Emitter,
    ExplicitParticle,
    Falloff,
    Force,
    InitialParticles,
    Integration,
    Render,
    Softening,
    System,
    from_dict,
    load,
    loads,
    schema,
)
from particles.scene.validation import plainly_valid_particle

REPO = Path(__file__).parents[1]
SYSTEMS = REPO / "systems"
ORIGINALS = REPO.parent / "shared" / "original-systems"
ORIGINAL_NAMES = ("gravity.psys", "n-body.psys", "sample.psys", "two-forces.psys")

FIGURE_2 = """\
{
  "initialParticles": {
    "count": 1
  },
  "forces": [
    {
      "kernel": "gravity",
      "strength": 1.0,
      "noise": 0.0,
      "mass": 100000000000.0,
      "particle": {
        "fixed": true,
        "x": 1.2,
        "y": 1.2,
        "z": 0.5
      }
    }
  ],
  "emitters": [
    {
      "birthRate": 20.0,
      "initialVelocity": 0.0,
      "particle": {
        "fixed": true,
        "x": -1.2,
        "y": 1.2,
        "z": 1.5
      }
    }
  ],
  "integration": {
    "kernel": "verlet",
    "timestep": 0.005
  }
}
"""


def view_bounds(render: Render) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) of the rendered view; pixels are square."""
    w_px, h_px = render.resolution
    height = render.width * h_px / w_px
    cx, cy = render.center
    return cx - render.width / 2, cx + render.width / 2, cy - height / 2, cy + height / 2


def assert_in_view(render: Render, points: list[tuple[float, float]]) -> None:
    x0, x1, y0, y1 = view_bounds(render)
    eps = render.epsilon
    for x, y in points:
        # A particle draws within epsilon of itself: that disc must be in the image too.
        assert x0 <= x - eps and x + eps <= x1, (x, render)
        assert y0 <= y - eps and y + eps <= y1, (y, render)


# --------------------------------------------------------------------------- the original files


@pytest.mark.parametrize("path", sorted(SYSTEMS.glob("*.psys")), ids=lambda p: p.name)
def test_every_shipped_system_loads(path: Path) -> None:
    system = load(path)
    assert isinstance(system, System)
    assert system.source == path
    render_block = json.loads(path.read_text()).get("render", {})
    if "center" not in render_block and "width" not in render_block:
        assert_in_view(system.render, frame_points(system))


def check_original(name: str, system: System) -> None:
    """The documented content of the four scene files published with the 2010 program."""
    assert system.integration == Integration()
    assert system.seed == 0
    initial = system.initial_particles
    assert (initial.box_min, initial.box_max) == ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    assert initial.mass_range == (0.0, 5e7)
    assert initial.particles == ()
    if name == "two-forces.psys":
        check_two_forces(system)
    elif name == "gravity.psys":
        check_gravity(system)
    elif name == "sample.psys":
        check_sample(system)
    else:
        assert initial.count == 4096
        assert system.forces == (Force(kernel="nbody"),)
        assert system.emitters == ()


@pytest.mark.parametrize("name", ORIGINAL_NAMES)
def test_shared_originals_load_unchanged(name: str) -> None:
    if not ORIGINALS.is_dir():
        pytest.skip(f"{ORIGINALS} is absent (only CI and developer checkouts have ../shared)")
    system = load(ORIGINALS / name)
    assert system.source == ORIGINALS / name
    check_original(name, system)


@pytest.mark.parametrize("name", ["gravity.psys", "sample.psys", "two-forces.psys"])
def test_shipped_copies_of_the_originals(name: str) -> None:
    check_original(name, load(SYSTEMS / name))


def test_shipped_n_body() -> None:
    # systems/n-body.psys may be scaled to the paper's benchmark size (16,384 particles);
    # the published 4,096-particle file is checked through ../shared above.
    system = load(SYSTEMS / "n-body.psys")
    assert system.initial_particles.count in (4096, 16384)
    assert system.forces == (Force(kernel="nbody"),)


def check_two_forces(system: System) -> None:
    assert system.initial_particles.count == 1048576
    assert system.initial_particles.total == 1048576
    assert system.emitters == ()
    assert [f.kernel for f in system.forces] == ["normal", "normal"]
    for force in system.forces:
        assert force.falloff == Falloff(strength=2.0, min=0.0, max=10000.0)
        assert force.noise == 0.0
        assert force.strength == 1.0
        assert force.falloff.integer_strength == 2
    assert system.forces[0].position == (0.3, 0.3, 0.5)
    assert system.forces[1].position == (0.7, 0.7, 0.5)


def check_gravity(system: System) -> None:
    assert system.initial_particles.count == 1
    wells = system.forces_of("gravity")
    assert len(wells) == 3 == len(system.forces)
    assert all(w.mass == 1e11 and w.strength == 1.0 and w.softening == Softening()
               for w in wells)
    assert [w.position for w in wells] == [(1.2, 1.2, 0.5), (0.2, 1.2, 0.5), (0.0, -0.5, 0.5)]
    assert len(system.emitters) == 2
    for emitter in system.emitters:
        assert emitter.birth_rate == 20.0
        assert emitter.lifetime == -1.0
        assert not emitter.mortal
        assert emitter.initial_velocity == 0.0
        assert emitter.emission_angle_start == 0.0
        assert emitter.emission_angle_end == 2 * math.pi
        assert emitter.mass == 1.0
    assert system.emitters[0].position == (-1.2, 1.2, 1.5)
    assert system.emitters[1].position == (-1.2, -1.2, 0.5)
    assert not system.has_mortal_particles


def check_sample(system: System) -> None:
    assert system.initial_particles.count == 1024
    boids, normal = system.forces
    assert boids.kernel == "boids"
    assert (boids.cohesion, boids.separation, boids.separation_radius, boids.alignment) == (
        0.01, 1.0, 0.1, 0.125)
    assert normal.kernel == "normal"
    assert normal.strength == 50.0
    assert normal.falloff.strength == 2.0
    assert normal.position == (1.0, 1.0, 0.5)


def test_figure_2_of_the_paper() -> None:
    system = loads(FIGURE_2, "figure-2.psys")
    assert system.source is None
    assert system.initial_particles.count == 1
    (well,) = system.forces
    assert well == Force(kernel="gravity", mass=1e11, position=(1.2, 1.2, 0.5))
    (emitter,) = system.emitters
    assert emitter == Emitter(birth_rate=20.0, position=(-1.2, 1.2, 1.5))
    assert system.integration == Integration(kernel="verlet", timestep=0.005)


def test_empty_scene_gets_every_default() -> None:
    system = loads("{}")
    assert system.initial_particles == InitialParticles()
    assert system.forces == ()
    assert system.emitters == ()
    assert system.integration == Integration()
    assert system.integration.frame_dt == 0.005
    assert system.seed == 0
    assert system.source is None
    render = system.render
    assert (render.mode, render.epsilon, render.exposure) == ("smooth", 0.1, 1.0)
    assert render.resolution == (512, 512)
    # Nothing to frame: the unit square, padded by 10% + epsilon on each side.
    assert render.center == pytest.approx((0.5, 0.5))
    assert render.width == pytest.approx(1.0 + 2 * (0.1 + 0.1))


# --------------------------------------------------------------------------- new keys


def test_explicit_particles() -> None:
    system = loads(
        json.dumps(
            {
                "initialParticles": {
                    "count": 2,
                    "particles": [
                        {"position": [1, 2, 3]},
                        {"position": [4, 5, 6], "velocity": [0.5, 0, -1], "mass": 7, "fixed": True},
                    ],
                }
            }
        )
    )
    initial = system.initial_particles
    assert initial.count == 2 == initial.total
    assert initial.particles == (
        ExplicitParticle(position=(1.0, 2.0, 3.0)),
        ExplicitParticle(position=(4.0, 5.0, 6.0), velocity=(0.5, 0.0, -1.0), mass=7.0, fixed=True),
    )
    assert all(isinstance(c, float) for p in initial.particles for c in p.position)
    assert system.has_fixed_particles


def test_explicit_particles_without_count() -> None:
    system = loads('{"initialParticles": {"particles": [{"position": [0, 0, 0]}]}}')
    assert system.initial_particles.count == 1
    assert system.initial_particles.particles[0].mass == 1.0
    assert not system.has_fixed_particles


def test_many_explicit_particles_stay_fast_and_are_checked() -> None:
    particles: list[dict[str, Any]] = [{"position": [i, 0, 0], "mass": 1} for i in range(5000)]
    assert loads(json.dumps({"initialParticles": {"particles": particles}})).initial_particles.total
    particles[4321] = {"position": [1, 2, 3], "mass": -1}
    with pytest.raises(SceneError) as info:
        loads(json.dumps({"initialParticles": {"particles": particles}}))
    assert info.value.json_path == "initialParticles.particles[4321].mass"


@pytest.mark.parametrize(
    "item",
    [
        {"position": [1, 2, 3]},
        {"position": [1.5, 2, 3], "velocity": [0, 0, 0], "mass": 0, "fixed": False},
        {"position": [1, 2]},
        {"position": [1, 2, True]},
        {"position": [1, 2, 3], "mass": -1},
        {"position": [1, 2, 3], "mass": True},
        {"position": [1, 2, 3], "fixed": 1},
        {"position": [1, 2, 3], "velocity": [1, 2, 3, 4]},
        {"position": [1, 2, 3], "extra": 1},
        {"velocity": [1, 2, 3]},
        [1, 2, 3],
    ],
)
def test_cheap_particle_check_never_accepts_what_the_schema_rejects(item: Any) -> None:
    particle_schema = {**schema(), "$ref": "#/$defs/explicitParticle"}
    for key in ("type", "properties", "additionalProperties"):
        del particle_schema[key]
    valid = jsonschema.Draft202012Validator(particle_schema).is_valid(item)
    cheap = plainly_valid_particle(item)
    assert valid or not cheap
    # The common, well-formed case must take the cheap path.
    assert cheap or not (valid and item == {"position": [1, 2, 3]})


def test_box_and_mass_range() -> None:
    system = loads(
        '{"initialParticles": {"count": 10, "box": {"min": [-1, -2, -3], "max": [1, 2, 3]},'
        ' "massRange": [1, 2]}}'
    )
    initial = system.initial_particles
    assert initial.count == 10
    assert initial.box_min == (-1.0, -2.0, -3.0)
    assert initial.box_max == (1.0, 2.0, 3.0)
    assert initial.mass_range == (1.0, 2.0)
    assert initial.particles == ()


def test_render_block() -> None:
    system = loads(
        '{"render": {"mode": "cloudy", "epsilon": 0.05, "exposure": 2.5,'
        ' "resolution": [640, 480], "center": [1, -1], "width": 4}}'
    )
    assert system.render == Render(
        mode="cloudy",
        epsilon=0.05,
        exposure=2.5,
        resolution=(640, 480),
        center=(1.0, -1.0),
        width=4.0,
    )
    assert system.render.pixel_size == 4 / 640


def test_integration_and_seed() -> None:
    system = loads(
        '{"integration": {"kernel": "verlet", "timestep": 0.01, "substeps": 4,'
        ' "precision": "float32"}, "seed": 9223372036854775807}'
    )
    assert system.integration == Integration(timestep=0.01, substeps=4)
    assert system.integration.frame_dt == pytest.approx(0.04)
    assert system.seed == 2**63 - 1


def test_boids_weights_and_emitter_mass() -> None:
    system = loads(
        '{"forces": [{"kernel": "boids", "cohesion": 0.5, "separation": 2,'
        ' "separationRadius": 0.25, "alignment": 0}],'
        ' "emitters": [{"mass": 3, "lifetime": 100, "lifetimeNoise": 5}]}'
    )
    boids = system.forces[0]
    assert (boids.cohesion, boids.separation, boids.separation_radius, boids.alignment) == (
        0.5, 2.0, 0.25, 0.0)
    assert system.emitters[0].mass == 3.0
    assert system.emitters[0].lifetime == 100.0
    assert system.has_mortal_particles


def test_ignored_original_keys_are_accepted() -> None:
    system = loads(
        '{"forces": [{"kernel": "wind", "particle": {"x": 1, "fixed": true, "lifetime": 3,'
        ' "enabled": 1}}], "emitters": [{"particle": {"enabled": false, "lifetime": -1}}]}'
    )
    assert system.forces[0].position == (1.0, 0.0, 0.0)
    assert system.emitters[0].position == (0.0, 0.0, 0.0)


def test_from_dict_accepts_tuples_and_is_equal_to_loads() -> None:
    data = {"initialParticles": {"particles": ({"position": (1, 2, 3)},)}, "seed": 3}
    assert from_dict(data) == loads(
        '{"initialParticles": {"particles": [{"position": [1, 2, 3]}]}, "seed": 3}'
    )


# --------------------------------------------------------------------------- framing


FRAMING_SCENES = {
    "gravity": (SYSTEMS / "gravity.psys").read_text(),
    "figure-2": FIGURE_2,
    "wide image": '{"initialParticles": {"count": 5}, "render": {"resolution": [1600, 200]}}',
    "tall image": '{"emitters": [{"particle": {"x": -3, "y": 7}}, {"particle": {"x": 2}}],'
    ' "render": {"resolution": [100, 900], "epsilon": 0.5}}',
    "box": '{"initialParticles": {"count": 5, "box": {"min": [-10, 3, 0], "max": [-4, 4, 0]}}}',
    "explicit": '{"initialParticles": {"particles": [{"position": [5, 5, 0]},'
    ' {"position": [9, -1, 2]}]}}',
    "one emitter": '{"emitters": [{"particle": {"x": 100, "y": -50}}]}',
}


def frame_points(system: System) -> list[tuple[float, float]]:
    initial = system.initial_particles
    points = [p.position[:2] for p in initial.particles]
    if initial.count and not initial.particles:
        points += [
            initial.box_min[:2],
            initial.box_max[:2],
            (initial.box_min[0], initial.box_max[1]),
            (initial.box_max[0], initial.box_min[1]),
        ]
    points += [f.position[:2] for f in system.forces if f.kernel in ("gravity", "normal")]
    points += [e.position[:2] for e in system.emitters]
    return points


@pytest.mark.parametrize("name", FRAMING_SCENES)
def test_auto_framing_contains_the_scene(name: str) -> None:
    system = loads(FRAMING_SCENES[name])
    points = frame_points(system)
    assert points
    assert_in_view(system.render, points)
    # Tight: the padded box touches the view on at least one axis.
    x0, x1, y0, y1 = view_bounds(system.render)
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    pad = 0.1 * max(max(xs) - min(xs), max(ys) - min(ys)) + system.render.epsilon
    assert math.isclose(x1 - x0, max(xs) - min(xs) + 2 * pad) or math.isclose(
        y1 - y0, max(ys) - min(ys) + 2 * pad
    )


def test_gravity_framing_numbers() -> None:
    render = load(SYSTEMS / "gravity.psys").render
    # xy extent 2.4 x 2.4 (emitters at x=-1.2, wells up to 1.2): pad 0.24 + 0.1 per side.
    assert render.center == pytest.approx((0.0, 0.0))
    assert render.width == pytest.approx(2.4 + 2 * 0.34)


def test_framing_ignores_wind_nbody_and_boids_points() -> None:
    far = {"x": 1000, "y": 1000}
    forces = [{"kernel": kernel, "particle": far} for kernel in ("wind", "nbody", "boids")]
    assert loads(json.dumps({"forces": forces})).render == loads("{}").render


def test_user_center_and_width_are_kept() -> None:
    render = loads(
        FIGURE_2.replace(
            '"integration"', '"render": {"center": [7, 8], "width": 0.5}, "integration"'
        )
    ).render
    assert render.center == (7.0, 8.0)
    assert render.width == 0.5


def test_user_center_only_gets_a_width_that_still_fits() -> None:
    system = loads(FIGURE_2.replace('"integration"', '"render": {"center": [3, 0]}, "integration"'))
    assert system.render.center == (3.0, 0.0)
    assert_in_view(system.render, frame_points(system))


def test_user_width_only_gets_the_framed_center() -> None:
    auto = loads(FIGURE_2).render
    render = loads(
        FIGURE_2.replace('"integration"', '"render": {"width": 9}, "integration"')
    ).render
    assert render.width == 9.0
    assert render.center == auto.center


# --------------------------------------------------------------------------- errors


def scene(**blocks: Any) -> str:
    return json.dumps(blocks, indent=2)


GOOD_FORCE = {"kernel": "normal"}

#: (id, file text, expected json_path, substrings the message must contain)
BROKEN: list[tuple[str, str, str, tuple[str, ...]]] = [
    (
        "syntax",
        '{\n  "initialParticles": {\n    "count": 1,\n  }\n}',
        "(top level)",
        ("invalid JSON", "line 4", "column 3"),
    ),
    ("empty file", "", "(top level)", ("invalid JSON", "line 1")),
    (
        "nan",
        '{\n  "forces": [{"kernel": "normal", "strength": NaN}]\n}',
        "forces[0].strength",
        ("not a finite number", "line 2", "got NaN"),
    ),
    (
        "infinity",
        '{"integration": {"timestep": Infinity}}',
        "integration.timestep",
        ("got Infinity", "finite"),
    ),
    (
        "minus infinity",
        '{"emitters": [{"birthRate": -Infinity}]}',
        "emitters[0].birthRate",
        ("got -Infinity",),
    ),
    (
        "overflowing float",
        '{"forces": [{"kernel": "normal", "mass": 1e999}]}',
        "forces[0].mass",
        ("got 1e999",),
    ),
    ("duplicate key", '{"seed": 1, "seed": 2}', "seed", ("duplicate key",)),
    (
        "negative count",
        scene(initialParticles={"count": -5}),
        "initialParticles.count",
        ("too small", "got -5", "expected an integer >= 0"),
    ),
    (
        "fractional count",
        scene(initialParticles={"count": 2.5}),
        "initialParticles.count",
        ("wrong type", "got 2.5", "integer"),
    ),
    (
        "string count",
        scene(initialParticles={"count": "10"}),
        "initialParticles.count",
        ('got "10" (a string)',),
    ),
    (
        "zero timestep",
        scene(integration={"timestep": 0}),
        "integration.timestep",
        ("too small", "got 0", "expected a number > 0"),
    ),
    (
        "negative timestep",
        scene(integration={"timestep": -0.1}),
        "integration.timestep",
        ("got -0.1", "> 0"),
    ),
    ("zero substeps", scene(integration={"substeps": 0}), "integration.substeps", (">= 1",)),
    (
        "unknown integrator",
        scene(integration={"kernel": "runge-kutta"}),
        "integration.kernel",
        ("unknown kernel", "verlet", "leapfrog", "rk4"),
    ),
    (
        "unknown precision",
        scene(integration={"precision": "float16"}),
        "integration.precision",
        ("float32",),
    ),
    (
        "negative birth rate",
        scene(emitters=[{}, {"birthRate": -1}]),
        "emitters[1].birthRate",
        ("too small", "got -1", ">= 0"),
    ),
    (
        "falloff min > max",
        scene(forces=[{"kernel": "normal", "falloff": {"min": 5, "max": 2}}]),
        "forces[0].falloff.min",
        ("greater than max", "got 5", "<= falloff max (2)"),
    ),
    (
        "falloff min > default max",
        scene(forces=[{"kernel": "normal", "falloff": {"min": 20000}}]),
        "forces[0].falloff.min",
        ("got 20000",),
    ),
    (
        "negative falloff max",
        scene(forces=[{"kernel": "wind", "falloff": {"max": -1}}]),
        "forces[0].falloff.max",
        ("too small",),
    ),
    (
        "unknown kernel",
        scene(forces=[GOOD_FORCE, {"kernel": "magnet"}]),
        "forces[1].kernel",
        ('unknown kernel: got "magnet"', ", ".join(sorted(FORCE_KERNELS))),
    ),
    (
        "missing kernel",
        scene(forces=[{"strength": 2}]),
        "forces[0].kernel",
        ('missing required key "kernel"', "gravity"),
    ),
    (
        "unknown top-level key",
        scene(initialParticles={}, gravity=1),
        "gravity",
        ('unknown key: got "gravity"',
         "initialParticles, forces, emitters, colliders, integration, render"),
    ),
    (
        "unknown nested key",
        scene(forces=[GOOD_FORCE, {"kernel": "normal", "falloff": {"maxx": 3}}]),
        "forces[1].falloff.maxx",
        ('unknown key: got "maxx"', "strength, min, max", 'did you mean "max"'),
    ),
    ("key with a space", '{"render": {"exp osure": 1}}', 'render["exp osure"]', ("unknown key",)),
    (
        "string strength",
        scene(forces=[{"kernel": "normal", "strength": "strong"}]),
        "forces[0].strength",
        ('wrong type: got "strong" (a string); expected a number',),
    ),
    (
        "boolean number",
        scene(forces=[{"kernel": "normal", "noise": True}]),
        "forces[0].noise",
        ("got true (a boolean)", "expected a number >= 0"),
    ),
    (
        "boolean count",
        scene(initialParticles={"count": False}),
        "initialParticles.count",
        ("got false (a boolean)",),
    ),
    (
        "2-component position",
        scene(initialParticles={"particles": [{"position": [0, 0, 0]}, {"position": [1, 2]}]}),
        "initialParticles.particles[1].position",
        ("got [1, 2]", "3 numbers [x, y, z]"),
    ),
    (
        "missing position",
        scene(initialParticles={"particles": [{"mass": 2}]}),
        "initialParticles.particles[0].position",
        ('missing required key "position"',),
    ),
    (
        "count != len(particles)",
        scene(initialParticles={"count": 3, "particles": [{"position": [0, 0, 0]}]}),
        "initialParticles.count",
        ("got 3", "expected 1 (the length of particles)"),
    ),
    (
        "box with particles",
        scene(initialParticles={"box": {"min": [0, 0, 0], "max": [1, 1, 1]}, "particles": []}),
        "initialParticles.box",
        ("not allowed together",),
    ),
    (
        "massRange with particles",
        scene(initialParticles={"particles": [], "massRange": [0, 1]}),
        "initialParticles.massRange",
        ("not allowed together",),
    ),
    (
        "box min > max",
        scene(initialParticles={"box": {"min": [0, 0, 2], "max": [1, 1, 1]}}),
        "initialParticles.box.min[2]",
        ("axis z", "got 2"),
    ),
    (
        "massRange reversed",
        scene(initialParticles={"massRange": [5, 1]}),
        "initialParticles.massRange[0]",
        ("got 5",),
    ),
    (
        "negative mass range",
        scene(initialParticles={"massRange": [-1, 1]}),
        "initialParticles.massRange[0]",
        ("too small",),
    ),
    (
        "zero resolution",
        scene(render={"resolution": [0, 512]}),
        "render.resolution[0]",
        ("too small", "got 0", "from 1 to 16384"),
    ),
    (
        "huge resolution",
        scene(render={"resolution": [512, 20000]}),
        "render.resolution[1]",
        ("too large",),
    ),
    (
        "bad render mode",
        scene(render={"mode": "glow"}),
        "render.mode",
        ('unknown mode: got "glow"', "smooth, cloudy"),
    ),
    ("zero width", scene(render={"width": 0}), "render.width", ("> 0",)),
    (
        "lifetime -2",
        scene(emitters=[{"lifetime": -2}]),
        "emitters[0].lifetime",
        ("got -2", "-1 (forever) or a number of frames >= 0"),
    ),
    ("zero emitter mass", scene(emitters=[{"mass": 0}]), "emitters[0].mass", ("> 0",)),
    (
        "boids key on gravity",
        scene(forces=[{"kernel": "gravity", "cohesion": 1}]),
        "forces[0].cohesion",
        ('only allowed on "boids" forces',),
    ),
    (
        "zero separation radius",
        scene(forces=[{"kernel": "boids", "separationRadius": 0}]),
        "forces[0].separationRadius",
        ("> 0",),
    ),
    ("negative seed", scene(seed=-1), "seed", ("0 to 2**63 - 1",)),
    ("seed too large", scene(seed=2**63), "seed", ("too large",)),
    (
        "top level is a list",
        "[1, 2, 3]",
        "(top level)",
        ("wrong type: got [1, 2, 3] (a list)", "object"),
    ),
    ("forces not a list", scene(forces={"kernel": "normal"}), "forces", ("a list of force",)),
]


@pytest.mark.parametrize(
    ("text", "json_path", "needles"), [b[1:] for b in BROKEN], ids=[b[0] for b in BROKEN]
)
def test_broken_files(tmp_path: Path, text: str, json_path: str, needles: tuple[str, ...]) -> None:
    path = tmp_path / "broken-scene.psys"
    path.write_text(text)
    with pytest.raises(SceneError) as info:
        load(path)
    err = info.value
    message = str(err)
    assert err.json_path == json_path
    assert err.path == str(path)
    assert message.startswith(f"{path}: {json_path}: ")
    assert "broken-scene.psys" in message
    assert re.search(r": got .+; expected .+\.$", message), message
    assert "\n" not in message
    assert err.expected and err.expected in message
    for needle in needles:
        assert needle in message


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "no-such-scene.psys"
    with pytest.raises(SceneError) as info:
        load(path)
    err = info.value
    assert err.json_path == "(top level)"
    assert err.path == str(path)
    assert str(err).startswith(f"{path}: (top level): cannot read the file")
    assert "no-such-scene.psys" in str(err)


def test_directory_is_not_a_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="cannot read the file"):
        load(tmp_path)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.psys"
    path.write_bytes('{"seed": "\xe9"}'.encode("latin-1"))
    with pytest.raises(SceneError, match="not UTF-8"):
        load(path)


def test_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.psys"
    path.write_bytes(b"\xef\xbb\xbf{}")
    assert load(path).source == path


def test_nan_located_in_nested_list() -> None:
    with pytest.raises(SceneError) as info:
        loads('{\n"initialParticles": {"particles": [\n {"position": [0, NaN, 0]}]}}', "x.psys")
    assert info.value.json_path == "initialParticles.particles[0].position[1]"
    assert "line 3, column 19" in str(info.value)


def test_nan_inside_a_string_is_text() -> None:
    with pytest.raises(SceneError) as info:
        loads('{"render": {"mode": "NaN Infinity"}}')
    assert info.value.json_path == "render.mode"


def test_from_dict_errors_name_the_source() -> None:
    with pytest.raises(SceneError) as info:
        from_dict({"forces": [{"kernel": "normal", "strength": float("nan")}]}, source="api")
    assert str(info.value).startswith("api: forces[0].strength: not a finite number")
    with pytest.raises(SceneError, match=r"^<dict>: \(top level\): wrong type"):
        from_dict([1])  # type: ignore[arg-type]
    with pytest.raises(SceneError, match="not a JSON value"):
        from_dict({"seed": object()})


def test_first_error_in_file_order_is_reported() -> None:
    with pytest.raises(SceneError) as info:
        loads(scene(emitters=[{"birthRate": -1}], initialParticles={"count": -1}))
    assert info.value.json_path == "emitters[0].birthRate"
    # A typo beats the missing key it was meant to be.
    with pytest.raises(SceneError) as info:
        loads(scene(forces=[{"kernal": "gravity"}]))
    assert info.value.json_path == "forces[0].kernal"
    assert 'did you mean "kernel"' in str(info.value)


def test_error_attributes() -> None:
    with pytest.raises(SceneError) as info:
        loads(scene(forces=[{"kernel": "normal", "falloff": {"max": -3}}]), "s.psys")
    err = info.value
    assert isinstance(err, ValueError)
    assert (err.path, err.json_path, err.value) == ("s.psys", "forces[0].falloff.max", -3)
    assert err.expected == "a number >= 0"
    assert str(err) == "s.psys: forces[0].falloff.max: too small: got -3; expected a number >= 0."


# --------------------------------------------------------------------------- the model and schema


def test_loaded_system_is_frozen() -> None:
    system = load(SYSTEMS / "gravity.psys")
    with pytest.raises(dataclasses.FrozenInstanceError):
        system.seed = 1  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        system.forces[0].strength = 2.0  # type: ignore[misc]
    assert isinstance(system.forces, tuple)


def test_schema_is_valid_and_enums_come_from_the_model() -> None:
    root = schema()
    jsonschema.Draft202012Validator.check_schema(root)
    defs = root["$defs"]
    assert defs["force"]["properties"]["kernel"]["enum"] == list(FORCE_KERNELS)
    assert defs["integration"]["properties"]["kernel"]["enum"] == list(INTEGRATORS)
    assert defs["integration"]["properties"]["precision"]["enum"] == list(PRECISIONS)
    assert defs["render"]["properties"]["mode"]["enum"] == list(RENDER_MODES)
    assert schema() is not schema()


def test_schema_file_leaves_enums_to_the_model() -> None:
    text = (REPO / "src" / "particles" / "scene" / "psys.schema.json").read_text()
    assert '"enum"' not in text


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)([A-Z])", r"_\1", name).lower()


@pytest.mark.parametrize(
    ("definition", "cls", "skip"),
    [
        ("falloff", Falloff, set()),
        ("emitter", Emitter, {"particle"}),
        ("integration", Integration, set()),
        ("render", Render, {"center", "width"}),
    ],
)
def test_schema_defaults_match_the_dataclasses(definition: str, cls: type, skip: set[str]) -> None:
    properties = schema()["$defs"][definition]["properties"]
    instance = cls()
    for key, sub in properties.items():
        if key in skip:
            continue
        value = getattr(instance, _snake(key))
        if "default" not in sub:  # an optional key: absent means None in the model
            assert value is None, key
            continue
        default = sub["default"]
        if isinstance(default, list):
            default = tuple(tuple(d.values()) if isinstance(d, dict) else d for d in default)
        assert default == value, key


@pytest.mark.parametrize("kind", FORCE_KERNELS)
def test_schema_defaults_of_every_force_kind_match_the_model(kind: str) -> None:
    """Each kind's definition (generated from its registry entry) has a default for every
    plain key, equal to what Force(kind) holds (an optional key without one is None);
    object keys default to their classes'."""
    properties = schema()["$defs"][f"force-{kind}"]["properties"]
    force = Force(kernel=kind)
    for key, sub in properties.items():
        if key == "kernel":
            continue
        attr = "position" if key == "particle" else _snake(key)
        value = getattr(force, attr)
        if key == "particle":  # the point object: every coordinate defaults to 0
            assert value == (0.0, 0.0, 0.0)
            continue
        if "$ref" in sub and "default" in sub:  # a vector (the axis)
            assert tuple(sub["default"]) == value, key
            continue
        if "$ref" in sub:  # an object: its own definition's defaults, tested above
            assert value == type(value)(), key
            continue
        if "default" not in sub:  # an optional key: absent means None in the model
            assert value is None, key
            continue
        assert sub["default"] == value, key


@pytest.mark.parametrize(
    ("text", "json_path"),
    [
        ('{"forces": [{"kernel": "normal", "softening": {"law": "plummer"}}]}',
         "forces[0].softening"),
        ('{"forces": [{"kernel": "nbody", "softening": {"law": "plumer"}}]}',
         "forces[0].softening.law"),
        ('{"forces": [{"kernel": "nbody", "softening": {"epsilon": 0.1}}]}',
         "forces[0].softening.epsilon"),
        ('{"forces": [{"kernel": "gravity", "softening": {"law": "plummer", "epsilon": -1}}]}',
         "forces[0].softening.epsilon"),
    ],
)
def test_bad_softening_is_reported_where_it_is(text: str, json_path: str) -> None:
    with pytest.raises(SceneError) as info:
        loads(text, source="soft.psys")
    assert info.value.json_path == json_path
    assert f"soft.psys: {json_path}:" in str(info.value)


def test_softening_loads() -> None:
    system = loads('{"forces": [{"kernel": "nbody", "softening": {"law": "plummer", '
                   '"epsilon": 0.05}}, {"kernel": "gravity"}]}')
    assert system.forces[0].softening.plummer and system.forces[0].softening.epsilon == 0.05
    assert system.forces[1].softening.law == "paper"
