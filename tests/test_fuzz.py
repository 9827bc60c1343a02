"""Mutated shipped scenes never end in a traceback, and no frame holds NaN or infinity.

Each seed of :data:`SEEDS` mutates one scene of ``systems/`` deterministically (random.Random
of the seed): numbers scaled by huge, tiny or negative factors, number tokens replaced by
what JSON parsers accept and a scene must not (NaN, Infinity, 1e999, 1e-400), values of
other types put in, keys dropped or added, curve references pointed out of the folder. Every
mutation is loaded: it builds, or it is refused with the project's SceneError. Some of those
that build are shrunk (a few hundred particles, a 48 x 32 image) and run for two frames through
the API, rendered, every image checked finite; some run through the command line, where a
refusal is exit 2 and one paragraph. The seeds are fixed, so the test cannot fail by chance;
``PARTICLES_FUZZ_SEEDS=N`` runs N seeds instead (each a new mutation), to look for more.
"""

from __future__ import annotations

import copy
import json
import math
import os
import random
import re
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from conftest import SYSTEMS
from particles.cli import main
from particles.errors import ParticlesError, SceneError
from particles.scene import loads
from particles.scene.model import most
from particles.simulation import Simulation

SCENES = sorted(SYSTEMS.glob("*.psys"))
#: The seeds CI runs (about 150 mutations; well under a minute on 2 cores).
SEEDS = range(int(os.environ.get("PARTICLES_FUZZ_SEEDS", "150")))
#: Every RUN_EVERY-th mutation that loads is shrunk and run through the API ...
RUN_EVERY = 6
#: ... and every CLI_EVERY-th mutation (of any outcome) goes through the command line.
CLI_EVERY = 15

FACTORS = [1e40, 1e-40, -1.0, -1e6, 1e300, 1e-300, 0.0, 2.0**31, 2.0**53, 1e20, 1e-20,
           3.5e38, 1e6, 1e-6, -1e-30]
REPLACEMENTS: list[Any] = ["x", "", [], {}, True, False, None, -1, 0, 1.5, [1, 2],
                           [1e30, -1e30, 0], {"curve": "../../etc/passwd"},
                           {"curve": "/etc/hostname"}, {"keys": []},
                           {"keys": [[0, 1e30], [1, -1e30]], "interpolation": "smooth"},
                           2**63, -(2**63), 10**30]
TOKENS = ["NaN", "Infinity", "-Infinity", "1e999", "-1e-400", "1e400", "0e-400"]


def _places(node: Any, path: tuple = ()) -> list[tuple]:
    """Every path to a value in a JSON document (the root excluded)."""
    out = []
    if isinstance(node, dict):
        for key, value in node.items():
            out.append((*path, key))
            out += _places(value, (*path, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out.append((*path, i))
            out += _places(value, (*path, i))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def _set(doc: Any, path: tuple, value: Any) -> None:
    _get(doc, path[:-1])[path[-1]] = value


def mutate(seed: int) -> tuple[str, str]:
    """The scene mutated by ``seed``: its name and its JSON text."""
    rng = random.Random(seed)
    scene = rng.choice(SCENES)
    doc = json.loads(scene.read_text())
    tokens = []
    for _ in range(rng.choice([1, 1, 2, 3])):
        places = _places(doc)
        numbers = [p for p in places if isinstance(_get(doc, p), (int, float))
                   and not isinstance(_get(doc, p), bool)]
        kind = rng.choice(["scale", "scale", "scale", "replace", "drop", "add", "token"])
        if kind == "scale" and numbers:
            path = rng.choice(numbers)
            value = _get(doc, path) * rng.choice(FACTORS)
            _set(doc, path, int(value) if isinstance(_get(doc, path), int)
                 and math.isfinite(value) and value.is_integer() else value)
        elif kind == "replace" and places:
            _set(doc, rng.choice(places), copy.deepcopy(rng.choice(REPLACEMENTS)))
        elif kind == "drop" and places:
            path = rng.choice(places)
            parent = _get(doc, path[:-1])
            del parent[path[-1]]
        elif kind == "add":
            objects = [p for p in [(), *places] if isinstance(_get(doc, p), dict)]
            _get(doc, rng.choice(objects))[rng.choice(["count", "mass", "x", "seed",
                                                       "curve", "keys", "zz"])] = \
                copy.deepcopy(rng.choice(REPLACEMENTS + FACTORS))
        elif kind == "token" and numbers:
            path = rng.choice(numbers)
            marker = f"__token{len(tokens)}__"
            _set(doc, path, marker)
            tokens.append((marker, rng.choice(TOKENS)))
    text = json.dumps(doc, indent=1)
    for marker, token in tokens:
        text = text.replace(f'"{marker}"', token)
    return f"{scene.stem}-mutation-{seed}", text


def _small(system):
    """``system`` cut down to run in moments, or None where a mutation made it big in a
    way that cutting would undo (a birth rate, a burst, many substeps)."""
    if system.integration.substeps > 8 or any(
            most(e.birth_rate) * (1 + most(e.birth_rate_noise)) > 2000
            or any(count > 2000 for _, count in e.bursts) for e in system.emitters):
        return None
    initial = system.initial_particles
    if not initial.particles and initial.count > 256:
        initial = replace(initial, count=256)
    if len(initial.particles) > 256:
        return None
    return replace(system, initial_particles=initial,
                   render=replace(system.render, resolution=(48, 32)))


def _one_paragraph(err: str) -> None:
    assert "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err


@pytest.fixture(scope="module")
def outcomes() -> dict[int, tuple[str, str, object]]:
    """Each seed's mutation and what loading it gave: the System, or the SceneError."""
    found = {}
    for seed in SEEDS:
        name, text = mutate(seed)
        try:
            result: object = loads(text, source=f"{name}.psys", folder=SYSTEMS)
        except SceneError as exc:
            result = exc
        except Exception as exc:
            pytest.fail(f"seed {seed} ({name}): loading raised {type(exc).__name__}: {exc}\n"
                        f"{text}")
        found[seed] = (name, text, result)
    return found


def test_every_mutation_loads_or_is_refused_at_a_json_path(outcomes):
    refused = [r for _, _, r in outcomes.values() if isinstance(r, SceneError)]
    for error in refused:
        message = str(error)
        assert "\n" not in message and error.json_path, message
    # The mutations reach both outcomes (a test that only ever refuses finds little).
    assert refused and len(refused) < len(outcomes)


def test_mutations_that_load_run_and_render_finite_frames(outcomes, runtime):
    ran = 0
    loaded = [s for s, (_, _, r) in sorted(outcomes.items()) if not isinstance(r, Exception)]
    for seed in loaded[::RUN_EVERY]:
        name, text, system = outcomes[seed]
        try:
            small = _small(system)
            if small is None:
                continue
            sim = Simulation(small, runtime=runtime)
            for _ in range(2):
                sim.step(1)
                image, depth = sim.render(), sim.render_depth()
                # Depth is +inf where no particle is drawn (an EXR's Z), never NaN.
                assert np.isfinite(image).all() and not np.isnan(depth).any(), (
                    f"seed {seed} ({name}): a frame holds NaN or infinity\n{text}")
            ran += 1
        except ParticlesError:
            continue  # refused, or the state blew up: the project's own errors
        except Exception as exc:
            pytest.fail(f"seed {seed} ({name}): running raised {type(exc).__name__}: {exc}\n"
                        f"{text}")
    assert ran >= 3


def test_mutations_through_the_command_line_exit_0_or_2(outcomes, tmp_path, capsys):
    for seed in list(outcomes)[::CLI_EVERY]:
        name, text, result = outcomes[seed]
        if not isinstance(result, Exception) and _small(result) is None:
            continue
        scene = tmp_path / f"{name}.psys"
        scene.write_text(text)
        # Curve references stay relative to systems/, as in the shipped scenes.
        for curve in set(re.findall(r'"curve":\s*"([^"]+)"', text)):
            source = SYSTEMS / curve
            if source.is_file() and not (tmp_path / curve).exists():
                (tmp_path / curve).parent.mkdir(parents=True, exist_ok=True)
                (tmp_path / curve).write_bytes(source.read_bytes())
        args = ["run", str(scene), "-n", "1", "-q", "--no-output"]
        if not isinstance(result, Exception) and result.initial_particles.total > 4096:
            continue  # a full-size run is the API test's, shrunk
        code = main(args)
        err = capsys.readouterr().err
        # Refused by the loader: 2. Loaded: it runs (0), or its state blows up (1, the
        # project's SimulationError), or a device check refuses it (2).
        assert code == 2 if isinstance(result, Exception) else code in (0, 1, 2), (
            seed, code, err)
        if code:
            _one_paragraph(err)
            assert "unexpected error" not in err, (seed, err)
