"""``particles-sim accuracy``: the quick run end to end, and its errors ranking as physics says.

No timing is asserted anywhere: the time columns depend on the machine and its load.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import math

import numpy as np
import pytest

from particles import cli
from particles.reference.orbits import kepler_position
from particles.reference.plummer import plummer_energy, plummer_sphere
from particles.tools import accuracy

#: --plot needs matplotlib; without it the rest of the quick run is still tested.
HAVE_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None


@pytest.fixture(scope="module")
def quick_run(runtime, tmp_path_factory):
    """One ``accuracy --quick`` through the CLI's parser and the tool's ``main``, on the
    test device: what it printed, its files, its CSV rows."""
    out = tmp_path_factory.mktemp("accuracy")
    paths = {k: out / f"accuracy.{k}" for k in ("csv", "png", "md")}
    plot = ["--plot", str(paths["png"])] if HAVE_MATPLOTLIB else []
    args = cli.build_parser().parse_args(["accuracy", "--quick", "-q", "--csv",
                                          str(paths["csv"]), *plot, "--markdown",
                                          str(paths["md"])])
    args.device = runtime  # the tool accepts an open Runtime as well as a device spec
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = accuracy.main(args)
    assert code == 0
    with open(paths["csv"], newline="") as f:
        rows = list(csv.DictReader(f))
    return printed.getvalue(), paths, rows


def test_quick_run_writes_tables_csv_and_markdown(quick_run):
    printed, paths, rows = quick_run
    assert rows and tuple(rows[0]) == accuracy.CSV_COLUMNS
    problems = {r["problem"] for r in rows}
    assert problems == set(accuracy.PROBLEM_NAMES)
    configs = {(r["problem"], r["integrator"], r["precision"], r["timestep"]) for r in rows}
    precisions = len({r["precision"] for r in rows})
    for problem in accuracy.make_problems(quick=True):
        n = sum(1 for c in configs if c[0] == problem.name)
        assert n == len(accuracy.INTEGRATORS) * precisions * len(problem.timesteps)
        assert {r["measure"] for r in rows if r["problem"] == problem.name} == \
            set(problem.measures)
        # Every problem's table is printed: a heading, a header and a row per configuration.
        table = printed.split(f"{problem.name}: ", 1)[1].split("\n\n", 1)[0].splitlines()
        assert all(m in table[1] for m in problem.measures) and "ms / time unit" in table[1]
        assert len(table) == 3 + n
    for r in rows:
        assert float(r["ms_per_time_unit"]) > 0
        assert float(r["relative_cost"]) >= 1.0 - 1e-12
        assert float(r["error"]) >= 0
    # Exactly one configuration of each problem is the cheapest.
    for problem in problems:
        cheapest = {(r["integrator"], r["precision"], r["timestep"]) for r in rows
                    if r["problem"] == problem and float(r["relative_cost"]) == 1.0}
        assert len(cheapest) == 1
    md = paths["md"].read_text()
    assert md.count("### ") == len(problems) and "| integrator | precision |" in md
    # The CSV reads back into the same results (to re-plot or re-tabulate a run).
    again = accuracy.read_csv(paths["csv"])
    assert [r.error for r in again] == [float(r["error"]) for r in rows]
    titles = {p.name: p.title for p in accuracy.make_problems(quick=True)}
    assert accuracy.format_markdown(again, titles) in md


@pytest.mark.skipif(not HAVE_MATPLOTLIB, reason="--plot needs matplotlib")
def test_quick_run_writes_a_png_plot(quick_run):
    _, paths, _ = quick_run
    data = paths["png"].read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 10_000


def _errors(quick_run) -> dict[tuple[str, str, str, str, float], float]:
    _, _, rows = quick_run
    return {(r["problem"], r["measure"], r["integrator"], r["precision"],
             float(r["timestep"])): float(r["error"]) for r in rows}


ANALYTIC = ["kepler-circular", "kepler-eccentric", "kepler-ensemble", "spring"]


@pytest.mark.parametrize("problem", ANALYTIC)
def test_analytic_errors_rank_as_the_orders_say(quick_run, problem):
    """At one dt: rk4 < verlet < euler (float64); halving dt gains about 2^order; and for
    one particle, float64 no worse than float32 for rk4 at the smallest dt, where its
    truncation error is well below float32's rounding."""
    errors = _errors(quick_run)
    measure = accuracy.make_problems(quick=True, names=[problem])[0].measures[0]
    dts = sorted({k[4] for k in errors if k[0] == problem})
    for dt in dts:
        e = {name: errors[(problem, measure, name, "float64", dt)]
             for name in ("rk4", "verlet", "euler")}
        assert e["rk4"] < e["verlet"] < e["euler"], (dt, e)
    if "float32" in {k[3] for k in errors} and problem in ANALYTIC[:2]:
        dt = dts[0]
        assert errors[(problem, measure, "rk4", "float64", dt)] <= \
            errors[(problem, measure, "rk4", "float32", dt)]
    coarse, fine = dts[-1], dts[0]
    # Loose bounds (2^2 = 4 and 2^4 = 16 asymptotically): the orbits are pre-asymptotic.
    for name, gain in (("verlet", 3.0), ("leapfrog", 3.0), ("rk4", 8.0)):
        ratio = errors[(problem, measure, name, "float64", coarse)] / \
            errors[(problem, measure, name, "float64", fine)]
        assert ratio > gain, (name, ratio)


def test_plummer_and_two_forces_errors_shrink_with_dt(quick_run):
    errors = _errors(quick_run)
    for problem, measure in (("plummer", "energy drift"),
                             ("plummer", "rms position vs reference"),
                             ("two-forces", "rms position vs reference")):
        dts = sorted({k[4] for k in errors if k[0] == problem})
        for name in ("verlet", "leapfrog", "rk4", "euler"):
            assert errors[(problem, measure, name, "float64", dts[0])] < \
                errors[(problem, measure, name, "float64", dts[-1])], (problem, measure, name)
        # Euler is first order and not symplectic: the worst energy keeper of the lot.
        dt = dts[0]
        assert errors[(problem, measure, "euler", "float64", dt)] > \
            errors[(problem, measure, "verlet", "float64", dt)]


def test_vectorised_kepler_matches_the_reference_orbit():
    rng = np.random.default_rng(3)
    e = rng.uniform(0, 0.7, 20)
    t = 5.3
    pos, vel = accuracy.kepler_states(t, e, np.zeros(20))
    for i in range(20):
        np.testing.assert_allclose(pos[i], kepler_position(t, e[i]), atol=1e-12)
    # Velocity is the time derivative of position, and energy is -1/2 (a = 1, G M = 1).
    h = 1e-6
    ahead, _ = accuracy.kepler_states(t + h, e, np.zeros(20))
    behind, _ = accuracy.kepler_states(t - h, e, np.zeros(20))
    np.testing.assert_allclose(vel, (ahead - behind) / (2 * h), atol=1e-8)
    energy = 0.5 * (vel**2).sum(1) - 1 / np.linalg.norm(pos, axis=1)
    np.testing.assert_allclose(energy, -0.5, atol=1e-12)


def test_random_rotations_are_rotations():
    r = accuracy.random_rotations(np.random.default_rng(0), 50)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def test_plummer_sphere_is_a_plummer_sphere():
    """Half the mass inside r = 1.305 a, and in virial equilibrium, 2K ~ |W|."""
    n = 2000
    pos, vel = plummer_sphere(n, np.random.default_rng(5))
    assert pos.shape == vel.shape == (n, 3)
    np.testing.assert_allclose(pos.mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(vel.mean(0), 0, atol=1e-12)
    r = np.linalg.norm(pos, axis=1)
    half = 1.0 / math.sqrt(2 ** (2 / 3) - 1)  # r with M(r) = M/2: 1.305
    assert abs(np.mean(r < half) - 0.5) < 0.04
    m = 1.0 / n
    kinetic = 0.5 * m * (vel**2).sum()
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    iu = np.triu_indices(n, 1)
    potential = -m * m * (1.0 / d[iu]).sum()
    assert abs(2 * kinetic / -potential - 1.0) < 0.1
    # The truncation at r = 10 and sampling noise move E a few percent off the analytic.
    assert abs((kinetic + potential) / plummer_energy() - 1.0) < 0.1


def test_two_forces_problem_reads_the_shipped_scene():
    """The reduced two-forces problem is systems/two-forces.psys, found through the
    installed package (the scenes ship in the wheel), with fewer particles."""
    from particles.resources import systems_dir
    from particles.scene import load

    scene = load(systems_dir() / accuracy.TWO_FORCES_NAME)
    problem = next(p for p in accuracy.make_problems(quick=True) if p.name == "two-forces")
    problem._build()
    built = problem.system(scene.integration)
    assert built.forces == scene.forces
    assert built.initial_particles.count < scene.initial_particles.count
