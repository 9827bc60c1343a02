"""The force registry, the schema and kernels/forces/*.cl agree, and a kind is one place.

Every force kind is a module of ``particles.forces`` declaring ``KIND``; point kinds
also have ``kernels/forces/<name>.cl``. These tests fail when the lists disagree (a
``.cl`` file without a kind, a kind without its file, a parameter the kernel does not
name where the module packs it, a schema that lags the registry), and show that adding
a kind takes exactly its module and its ``.cl`` file: a test-only kind is added that
way, then loaded from a scene, run, compared with its own NumPy reference and planned.
"""

from __future__ import annotations

import re
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import particles.forces
from conftest import REPO
from particles.engine.build import plan_frame
from particles.forces import PAIR, POINT, kinds
from particles.params import GROUP_HEADER, POINT_HEADER, layout, pack
from particles.runtime import programs
from particles.scene import loads, schema
from particles.scene.model import ExplicitParticle, InitialParticles, Integration, System
from particles.simulation import Simulation

KERNELS = REPO / "kernels"


def _param_defines(text: str, macro: str, base: str) -> list[str]:
    """The names ``<MACRO>_<NAME>`` defined as ``(base + k)``, in order of k."""
    found = re.findall(rf"#define {macro}_([A-Z0-9_]+)\s+\(?{base}\s*\+\s*(\d+)\)?", text)
    by_index = sorted((int(k), name) for name, k in found)
    assert [k for k, _ in by_index] == list(range(len(by_index))), by_index
    return [name for _, name in by_index]


def test_every_point_kind_takes_the_keys_of_every_point_force():
    from particles.forces.keys import POINT_KEYS

    for kind in kinds().values():
        if kind.role == POINT:
            assert [k.json for k in kind.keys if any(k is p for p in POINT_KEYS)] == [
                p.json for p in POINT_KEYS], kind.name


@pytest.mark.parametrize("name", sorted(k.name for k in kinds().values() if k.role == POINT))
def test_every_point_kind_applies_the_shared_falloff(name):
    """Through forces.h's FALLOFF_OVER (sharing the law's division) or FALLOFF_FACTOR."""
    text = (KERNELS / kinds()[name].source).read_text()
    macro = kinds()[name].macro
    assert f"FALLOFF_OVER({macro}," in text or f"FALLOFF_FACTOR({macro}," in text


def test_every_point_kind_has_its_kernel_file_and_every_file_its_kind():
    point = {k.name for k in kinds().values() if k.role == POINT}
    files = {p.stem for p in (KERNELS / "forces").glob("*.cl")}
    assert point == files
    for kind in kinds().values():
        if kind.role == POINT:
            assert kind.source == f"forces/{kind.name}.cl"


@pytest.mark.parametrize("name", sorted(k.name for k in kinds().values() if k.role == POINT))
def test_point_kind_kernel_names_what_the_module_packs(name):
    kind = kinds()[name]
    text = (KERNELS / kind.source).read_text()
    signature = (rf"inline pvec {name}_accel\(pvec p, pvec v, __constant const real \*f,"
                 r"\s*real time,\s*uint seed\)")
    assert re.search(signature, text), f"{kind.source}: no {name}_accel(p, v, f, time, seed)"
    assert _param_defines(text, kind.macro, "F_PARAMS") == list(kind.param_names)
    for force in kind.samples(np.random.default_rng(1)).values():
        assert len(kind.params(force)) == len(kind.param_names)


@pytest.mark.parametrize("name", sorted(k.name for k in kinds().values() if k.role == PAIR))
def test_pair_kind_is_summed_by_pairwise_cl(name):
    kind = kinds()[name]
    text = (KERNELS / "pairwise.cl").read_text()
    assert kind.source == "pairwise.cl"
    assert f"HAS_{kind.macro}" in text and f"{kind.macro}_PARAMS" in text
    named = re.findall(rf"#define {kind.macro}_([A-Z0-9_]+) (\d+)", text)
    assert [n for n, _ in sorted(named, key=lambda x: int(x[1]))] == list(kind.param_names)
    forces = list(kind.samples(np.random.default_rng(1)).values())
    assert len(kind.params(forces)) == len(kind.param_names)


def test_the_header_of_every_point_force_matches_forces_h():
    text = (KERNELS / "forces.h").read_text()
    for k, field in enumerate(POINT_HEADER):
        assert re.search(rf"#define F_{field} {k}\b", text), field
    assert re.search(rf"#define F_PARAMS {len(POINT_HEADER)}\b", text)
    # With emitter groups the mask follows the common header.
    for k, field in enumerate(GROUP_HEADER, start=len(POINT_HEADER)):
        assert re.search(rf"#define F_{field} {k}\b", text), field
    assert re.search(rf"#define F_PARAMS {len(POINT_HEADER) + len(GROUP_HEADER)}\b", text)
    slots = len(re.findall(r"#if POINT_FORCE_KINDS > \d+\n#include", text))
    assert slots >= len([k for k in kinds().values() if k.role == POINT])


def test_schema_lists_every_kind_with_exactly_its_keys():
    defs = schema()["$defs"]
    assert defs["force"]["properties"]["kernel"]["enum"] == list(kinds())
    for name, kind in kinds().items():
        # "emitters" (emitter groups) is every force's; pair kinds refuse it by name.
        assert set(defs[f"force-{name}"]["properties"]) == {"kernel", "emitters",
                                                             *(k.json for k in kind.keys)}


def test_every_kind_refuses_the_keys_it_does_not_take():
    taken = {name: {k.json for k in kind.keys} for name, kind in kinds().items()}
    every = set().union(*taken.values())
    for name, keys in taken.items():
        for key in sorted(every - keys):
            block = {"kernel": name, key: 1}
            with pytest.raises(particles.SceneError) as info:
                loads(f'{{"forces": [{__import__("json").dumps(block)}]}}', "k.psys")
            assert info.value.json_path == f"forces[0].{key}", (name, key)


def test_an_unknown_kind_built_in_python_is_refused():
    """Today's bug: Force("vortex") used to run and apply no force."""
    with pytest.raises(particles.SceneError, match="unknown kernel"):
        particles.scene.Force("no_such_kind")


# -- a kind added as its module and its .cl file, nothing else ----------------------------

SPRING_MODULE = '''
"""spring_test: a damped spring to the force's point (a test-only kind).

    a = strength * (-stiffness * (p - c) - damping * v) * F
"""
import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff
from particles.forces.kind import POINT, ForceKind, Key


def accel(pos, vel, force):
    r = pos - np.asarray(force.position, dtype=np.float64)
    fall = falloff(r, force)[:, None]
    return force.strength * (-force.stiffness * r - force.damping * vel) * fall


def potential_energy(pos, mass, force):
    r = pos - np.asarray(force.position, dtype=np.float64)
    return float(np.sum(mass * 0.5 * force.strength * force.stiffness * (r * r).sum(axis=1)))


def params(force):
    return [force.stiffness, force.damping]


def samples(rng):
    from particles.scene.model import Force

    from particles.scene.model import Falloff

    return {"damped": Force("spring_test", stiffness=rng.uniform(1, 3),
                            damping=rng.uniform(0.5, 1), position=tuple(rng.uniform(-1, 1, 3)),
                            falloff=Falloff(1.0, 0.0, 1.5, "tube"), axis=(0.0, 1.0, 0.0))}


KIND = ForceKind(
    name="spring_test",
    summary="a damped spring to the force's point",
    role=POINT,
    keys=(*keys.POINT_KEYS,
          Key("stiffness", "stiffness", {"type": "number", "default": 1}, 1.0),
          Key("damping", "damping", {"type": "number", "minimum": 0, "default": 0}, 0.0)),
    source="forces/spring_test.cl",
    accel=accel,
    potential_energy=potential_energy,
    params=params,
    param_names=("STIFFNESS", "DAMPING"),
    needs_velocity=True,
    samples=samples,
)
'''

SPRING_KERNEL = '''
/* spring_test: a damped spring to the force's point (a test-only kind). */
#define SPRING_TEST_STIFFNESS (F_PARAMS + 0)
#define SPRING_TEST_DAMPING (F_PARAMS + 1)

inline pvec spring_test_accel(pvec p, pvec v, __constant const real *f, real time, uint seed)
{
    const real k = f[SPRING_TEST_STIFFNESS], c = f[SPRING_TEST_DAMPING];
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const lane len = LANE_SQRT(rx * rx + ry * ry + rz * rz);
    const lane fall = FALLOFF_OVER(SPRING_TEST, FALLOFF_DISTANCE(SPRING_TEST, rx, ry, rz, len, f),
                                   (lane)(R(1)), f) * f[F_STRENGTH];
    return pvec_of((-k * rx - c * v.x) * fall, (-k * ry - c * v.y) * fall,
                   (-k * rz - c * v.z) * fall, (lane)(R(0)));
}
'''


@pytest.fixture
def spring_kind(tmp_path, monkeypatch):
    """The test-only kind, added exactly as a new kind is: a module in particles.forces
    (here a folder on its __path__) and kernels/forces/<name>.cl (here a folder on the
    kernels' include path)."""
    modules = tmp_path / "modules"
    cl_dir = tmp_path / "kernels" / "forces"
    modules.mkdir()
    cl_dir.mkdir(parents=True)
    (modules / "spring_test.py").write_text(textwrap.dedent(SPRING_MODULE))
    (cl_dir / "spring_test.cl").write_text(textwrap.dedent(SPRING_KERNEL))
    monkeypatch.setattr(particles.forces, "__path__", [*particles.forces.__path__, str(modules)])
    monkeypatch.setattr(programs, "EXTRA_INCLUDE_DIRS", [Path(tmp_path / "kernels")])
    particles.forces.refresh()
    yield [modules / "spring_test.py", cl_dir / "spring_test.cl"]
    monkeypatch.undo()
    sys.modules.pop("particles.forces.spring_test", None)
    particles.forces.refresh()


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_a_kind_is_its_module_and_its_cl_file(runtime, spring_kind, seed, precision):
    if precision == "float64" and not runtime.has_fp64:
        pytest.skip("no float64 on this device")
    assert [p.name for p in spring_kind] == ["spring_test.py", "spring_test.cl"]
    assert "spring_test" in kinds()
    # The schema and the loader know it, with its keys and their checks.
    system = loads('{"forces": [{"kernel": "spring_test", "stiffness": 2, "damping": 0.5,'
                   ' "particle": {"x": 0.1}}]}', "spring.psys")
    with pytest.raises(particles.SceneError) as info:
        loads('{"forces": [{"kernel": "spring_test", "damping": -1}]}', "spring.psys")
    assert info.value.json_path == "forces[0].damping"
    # The plan compiles it in, with its velocity.
    defines = plan_frame(system).source_defines("integrators/verlet.cl")
    assert defines["PF_KIND_0"] == "spring_test" and defines["FORCES_NEED_VELOCITY"]
    assert len(pack(system)) == layout(system).size == len(POINT_HEADER) + 2
    assert defines["SPRING_TEST_FALLOFF_POW"] == 0 and defines["SPRING_TEST_FALLOFF_SHAPES"] == 1
    # And it runs as its reference says (position Verlet; v = (p - p_prev) / dt_prev).
    rng = np.random.default_rng(seed)
    n, dt = 100, 0.05
    pos, vel = rng.uniform(-1, 1, (n, 3)), rng.normal(0, 0.3, (n, 3))
    scene = System(
        initial_particles=InitialParticles(particles=tuple(
            ExplicitParticle(tuple(p), tuple(v)) for p, v in zip(pos, vel, strict=True))),
        forces=tuple(kinds()["spring_test"].samples(rng).values()),
        integration=Integration(timestep=dt, precision=precision))
    sim = Simulation(scene, runtime=runtime)
    sim.step()
    force = scene.forces[0]
    prev = pos - vel * dt
    prev = prev + 0.5 * dt * dt * force.kind.accel(pos, (pos - prev) / dt, force)
    want = 2 * pos - prev + force.kind.accel(pos, (pos - prev) / dt, force) * dt * dt
    tol = 1e-12 if precision == "float64" else 2e-6
    np.testing.assert_allclose(sim.positions, want, rtol=0, atol=tol)
    assert np.abs(want - pos).max() > 1e3 * tol


def test_the_format_reference_documents_every_kind_and_key():
    text = (REPO / "docs" / "psys-format.md").read_text()
    for name, kind in kinds().items():
        match = re.search(rf"^### `{name}`\n(.*?)(?=^##)", text, re.S | re.M)
        assert match, f"docs/psys-format.md has no section ### `{name}`"
        for key in kind.keys:
            assert f"`{key.json}`" in match.group(1) or f"`{key.json}`" in text.split(
                "## `forces[i]`")[1].split("### ")[0], (name, key.json)
