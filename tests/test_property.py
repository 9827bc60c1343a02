"""Every scene the schema accepts runs, or is refused with the project's own error.

Scenes are drawn from the JSON Schema itself (hypothesis-jsonschema): each force kind's,
each collider shape's, the emitter's, the integration's, the render's and the initial
particles' schemas, combined into documents of a few entries each. Each document is
loaded, simulated for two frames and rendered; anything raised other than a
:class:`particles.errors.ParticlesError` (a ``SceneError`` at a JSON path, a
``SimulationError`` for an unstable draw...) fails the test with the document.

Bounded so that the suite keeps its time: a fixed derandomised stream of examples, small
sizes (the drawn particle counts, birth rates and images are capped after drawing, which
keeps a document valid), and curves left out (each animatable number is drawn as a
number; tests/test_curves.py covers curves). Huge sizes are the memory checks' part
(tests/test_limits.py).
"""

from __future__ import annotations

import copy
import json
import warnings
from functools import cache

import pytest

hypothesis = pytest.importorskip("hypothesis")
pytest.importorskip("hypothesis_jsonschema")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis_jsonschema import from_schema  # noqa: E402

from particles.errors import ParticlesError  # noqa: E402
from particles.scene import schema as scene_schema  # noqa: E402
from particles.scene.loader import from_dict  # noqa: E402
from particles.simulation import Simulation  # noqa: E402

EXAMPLES = 40
MAX_COUNT = 48
MAX_RATE = 12.0
MAX_PIXELS = 48


def _plain(node, defs, depth=0):
    """A schema node with its references inlined, its annotations dropped and every
    number-or-curve choice reduced to the number (curves are drawn elsewhere)."""
    if isinstance(node, list):
        return [_plain(v, defs, depth) for v in node]
    if not isinstance(node, dict):
        return node
    if "$ref" in node:
        target = copy.deepcopy(defs[node["$ref"].split("/")[-1]])
        rest = {k: v for k, v in node.items() if k != "$ref"}
        return _plain({**target, **rest}, defs, depth + 1)
    if node.get("if") == {"type": "object"} and "else" in node:
        # An animatable number: {"if": object, "then": a curve, "else": the number}.
        rest = {k: v for k, v in node.items() if k not in ("if", "then", "else")}
        return _plain({**rest, **node["else"]}, defs, depth)
    out = {}
    for key, value in node.items():
        if key.startswith("x-") or key in ("$defs", "$schema", "$id", "default",
                                           "description"):
            continue
        out[key] = _plain(value, defs, depth)
    return out


@cache
def _strategies():
    sch = scene_schema()
    defs = sch["$defs"]
    kinds = [k for k in defs if k.startswith("force-")]
    shapes = [k for k in defs if k.startswith("collider-")]
    force = st.one_of([from_schema(_plain(defs[k], defs)) for k in kinds])
    collider = st.one_of([from_schema(_plain(defs[k], defs)) for k in shapes])
    parts = {
        "initialParticles": from_schema(_plain(defs["initialParticles"], defs)),
        "forces": st.lists(force, max_size=3),
        "emitters": st.lists(from_schema(_plain(defs["emitter"], defs)), max_size=2),
        "colliders": st.lists(collider, max_size=2),
        "integration": from_schema(_plain(defs["integration"], defs)),
        "render": from_schema(_plain(defs["render"], defs)),
        "seed": st.integers(0, 2**63 - 1),
    }
    return st.fixed_dictionaries({}, optional=parts)


def _small(doc: dict) -> dict:
    doc = json.loads(json.dumps(doc))
    initial = doc.get("initialParticles")
    if isinstance(initial, dict):
        if "count" in initial:
            initial["count"] = min(initial["count"], MAX_COUNT)
        if "particles" in initial:
            initial["particles"] = initial["particles"][:MAX_COUNT]
    for emitter in doc.get("emitters", []):
        if "birthRate" in emitter:
            emitter["birthRate"] = min(emitter["birthRate"], MAX_RATE)
        for burst in emitter.get("bursts", []):
            if isinstance(burst, dict) and "count" in burst:
                burst["count"] = min(burst["count"], MAX_COUNT)
            elif isinstance(burst, list) and len(burst) == 2:
                burst[1] = min(burst[1], MAX_COUNT)
    render = doc.get("render")
    if isinstance(render, dict) and "resolution" in render:
        render["resolution"] = [min(int(x), MAX_PIXELS) for x in render["resolution"]]
    integration = doc.get("integration")
    if isinstance(integration, dict) and "substeps" in integration:
        integration["substeps"] = min(integration["substeps"], 4)
    return doc


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(st.data())
def test_every_schema_valid_scene_runs_or_is_refused_by_the_project(runtime, data):
    doc = _small(data.draw(_strategies()))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            system = from_dict(doc)
            sim = Simulation(system, runtime=runtime)
            sim.step(2)
            sim.render()
    except ParticlesError:
        return
    except Exception as exc:  # the point of the test: nothing else may escape
        pytest.fail(f"{type(exc).__name__}: {exc}\nfrom the schema-valid scene\n"
                    f"{json.dumps(doc)[:4000]}")
