"""``particles-sim bench --quick``: the table has its rows and columns, ratios are finite.

No timing is asserted anywhere (speed is measured, never tested); this checks that the
tool runs end to end on the test device and that what it reports is well formed.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from particles.cli import main as cli_main
from particles.reference import physics as ref
from particles.scene.model import GRAVITATIONAL_CONSTANT
from particles.tools import bench


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory, runtime):
    out = tmp_path_factory.mktemp("bench")
    argv = ["bench", "--quick", "--devices", _spec(runtime), "--csv", str(out / "bench.csv"),
            "--out-md", str(out / "bench.md"), "--chart", str(out / "figure7.png")]
    assert cli_main(argv) == 0
    return out


def _spec(runtime) -> str:
    from particles.runtime.device import all_devices

    for pi, di, _, device in all_devices():
        if device == runtime.device:
            return f"{pi}:{di}"
    return runtime.device.name.strip()


def test_table_has_every_scene_and_column(quick_run, capsys):
    rows, machine = bench.read_csv(quick_run / "bench.csv")
    lines = bench.table_rows(rows)
    scenes = [line[0] for line in lines]
    for scene in ("n-body", "simple-gravity", bench.GROWN, bench.FIRST_RUN, "two-forces",
                  bench.RENDER):
        assert scene in scenes, scene
    assert all(len(line) == len(bench.TABLE_COLUMNS) for line in lines)
    assert {"cpu", "os", "pyopencl", "devices"} <= set(machine)
    kinds = {r.kind for r in rows}
    assert {"opencl", "numpy", "copy", "render", "paper"} <= kinds
    assert "c" in kinds  # a row even where no compiler exists (then with a message)


def test_measurements_and_ratios_are_finite(quick_run):
    rows, _ = bench.read_csv(quick_run / "bench.csv")
    for r in rows:
        if r.kind == "c" and r.fps is None:
            assert "skipped" in r.note
            continue
        assert r.fps is not None and math.isfinite(r.fps) and r.fps > 0, r
        if r.rate is not None:
            assert math.isfinite(r.rate) and r.rate > 0, r
    for line in bench.table_rows(rows):
        for cell in (line[7], line[9]):  # vs NumPy, vs ceiling
            if cell:
                value = float(cell.rstrip("x").replace(",", ""))
                assert math.isfinite(value) and value > 0, line
    nbody = [line for line in bench.table_rows(rows) if line[0] == "n-body"]
    assert nbody and nbody[0][7], "n-body has a NumPy ratio"
    two = [line for line in bench.table_rows(rows) if line[0] == "two-forces"]
    assert two and two[0][9], "two-forces has a copy-kernel ratio"


def test_report_chart_and_redraw_from_csv(quick_run, tmp_path, capsys):
    md = (quick_run / "bench.md").read_text()
    assert "<!-- bench:results begin -->" in md and "| scene | device |" in md
    chart = quick_run / "figure7.png"
    assert chart.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # the test extra has matplotlib
    # Redrawing from the CSV measures nothing and keeps the hand-written part of a report.
    report = tmp_path / "report.md"
    report.write_text("# Notes\n\nkept\n\n<!-- bench:results begin -->\nSTALE-RESULTS\n"
                      "<!-- bench:results end -->\n\ntail kept\n")
    assert cli_main(["bench", "--from-csv", str(quick_run / "bench.csv"),
                     "--out-md", str(report)]) == 0
    text = report.read_text()
    assert "kept" in text and "tail kept" in text and "STALE-RESULTS" not in text
    assert re.search(r"\| n-body \| .* \| 1,024 \|", text)
    assert "| n-body |" in capsys.readouterr().out


def test_numpy_steps_match_the_reference():
    rng = np.random.default_rng(3)
    pos = rng.random((200, 3))
    pos[1] = pos[0]  # a coincident pair contributes nothing
    mass = rng.uniform(1e7, 5e7, 200)
    want = ref.nbody_accel(pos, mass, 1.5)
    got = bench.numpy_nbody_accel(pos, mass, 1.5 * GRAVITATIONAL_CONSTANT, 0, 200)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    part = bench.numpy_nbody_accel(pos, mass, 1.5 * GRAVITATIONAL_CONSTANT, 50, 90)
    np.testing.assert_allclose(part, want[50:90], rtol=1e-10, atol=1e-12 * np.abs(want).max())


def test_bad_arguments_are_one_line_errors(capsys):
    assert cli_main(["bench", "--quick", "--frames", "0"]) == 2
    assert "--frames" in capsys.readouterr().err


def test_c_reference_obeys_the_papers_law(tmp_path):
    """The C/OpenMP loop computes what physics.nbody_accel does (coincident pair: 0)."""
    exe, why = bench.build_c()
    if exe is None:
        pytest.skip(why)
    import subprocess

    out = subprocess.run([str(exe), "300", "1", "7", "dump"], capture_output=True, text=True,
                         check=True).stdout
    data = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    pos, mass, got = data[:, :3], data[:, 3], data[:, 4:]
    assert (pos[0] == pos[1]).all() and np.isfinite(got).all()
    want = ref.nbody_accel(pos, mass)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-4 * np.abs(want).max())


def test_a_chart_without_matplotlib_is_refused_before_measuring(monkeypatch, capsys):
    """The plot extra is optional: without it, --chart is a one-line error naming the
    extra (exit 2), before anything is measured."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "matplotlib" else real(name, *a))
    monkeypatch.setattr(bench, "measure", lambda *a: pytest.fail("measured before refusing"))
    assert cli_main(["bench", "--quick", "--chart", "never.png"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'pip install "particles[plot]"' in err


def test_effects_tables_have_every_variant_against_its_reference(runtime, tmp_path, capsys):
    """``bench --effects --quick``: every force and collider variant is timed beside the
    bare step, every boids count by both methods; the numbers are finite and positive."""
    import csv

    from particles.tools import effects_bench

    path = tmp_path / "effects.csv"
    assert cli_main(["bench", "--effects", "--quick", "--devices", _spec(runtime),
                     "--csv", str(path)]) == 0
    text = capsys.readouterr().out
    rows = list(csv.DictReader(path.open()))
    variants = {r["variant"] for r in rows if r["table"] in ("forces", "colliders")}
    assert variants == set(effects_bench.force_variants())
    for r in rows:
        if r["table"] != "boids" or r["ms_per_step"]:
            assert float(r["ms_per_step"]) > 0, r
        if r["variant"] != "bare step" and r["table"] != "boids":
            assert math.isfinite(float(r["ratio"])) and float(r["ratio"]) > 0, r
    boids = [(r["variant"], int(r["particles"])) for r in rows if r["table"] == "boids"]
    assert {m for m, _ in boids} == {"grid (radius)", "all pairs"}
    assert len({n for _, n in boids}) == 2
    for table in ("**forces**", "**colliders**", "**boids**"):
        assert table in text


@pytest.fixture(scope="module")
def shots_quick(runtime, tmp_path_factory):
    """One ``bench --shots --quick`` run (its CSV rows and printed tables) for the tests
    of its tables: the run is the slow part."""
    import contextlib
    import csv
    import io

    path = tmp_path_factory.mktemp("shots") / "shots.csv"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert cli_main(["bench", "--shots", "--quick", "--devices", _spec(runtime),
                         "--csv", str(path)]) == 0
    return list(csv.DictReader(path.open())), printed.getvalue()


def test_shots_tables_time_colour_preview_and_outputs_beside_their_references(shots_quick):
    """``bench --shots --quick``: colour beside grey for both rasterisers, the preview
    beside the exact frame, and each output beside the PNG run, all finite and positive."""
    rows, text = shots_quick
    tables = {r["table"] for r in rows}
    assert tables == {"colour", "preview", "outputs", "looks"}
    for r in rows:
        if r["ms"]:
            assert float(r["ms"]) > 0, r
    colour = [r for r in rows if r["table"] == "colour" and "colour" in r["variant"]]
    assert len(colour) == 2 and all(float(r["ratio"]) > 0 for r in colour)
    assert {r["variant"] for r in rows if r["table"] == "outputs"} == {
        "no output", "PNG frames", "video, no PNG", "PNG frames + video"}
    for table in ("**colour**", "**preview**", "**outputs**", "**looks**"):
        assert table in text


def test_shots_looks_rows_have_their_ratios_and_targets(shots_quick):
    """``bench --shots --quick``'s looks: motion blur untinted and tinted, depth of field,
    "over" compositing, a light and the USD cache, each case beside its baseline with a
    positive, finite ratio and its target (the cache row is a note where usd-core is
    missing). No timing is asserted."""
    import importlib.util

    looks = [r for r in shots_quick[0] if r["table"] == "looks"]
    cases = {r["variant"].split(", ")[0]: [] for r in looks}
    for r in looks:
        cases[r["variant"].split(", ")[0]].append(r)
    assert set(cases) == {"motion blur", "depth of field", '"over" compositing',
                          "a light with shadows", "USD cache"}
    blur = [r for r in cases["motion blur"] if r["ratio"]]
    assert [r["variant"].split(", ")[-1] for r in blur] == [
        "untinted: 8 samples", "tinted by age: 8 samples"]
    if importlib.util.find_spec("pxr") is None:
        assert "usd-core" in cases.pop("USD cache")[0]["note"]
    for rows in cases.values():
        for base, case in zip(rows[::2], rows[1::2], strict=True):
            assert base["note"] == "baseline" and not base["ratio"]
            assert float(base["ms"]) > 0 and float(case["ms"]) > 0
            ratio = float(case["ratio"])
            assert math.isfinite(ratio) and ratio > 0, case
            assert re.fullmatch(r"target <= [0-9.]+x: (met|not met)", case["note"]), case


def test_checkpoint_table_times_save_and_restore_beside_a_frame(runtime, tmp_path, capsys):
    """``bench --checkpoints --quick``: a save and a restore beside a frame of the same
    scene, for both scenes, and a run with checkpoints beside one without."""
    import csv

    path = tmp_path / "checkpoints.csv"
    assert cli_main(["bench", "--checkpoints", "--quick", "--devices", _spec(runtime),
                     "--csv", str(path)]) == 0
    rows = list(csv.DictReader(path.open()))
    saves = [r for r in rows if r["save_ms"]]
    assert {r["case"] for r in saves} == {"verlet, gravity", "rk4, coloured emitter"}
    for r in saves:
        assert float(r["frame_ms"]) > 0 and float(r["save_ms"]) > 0
        assert float(r["restore_ms"]) > 0 and float(r["megabytes"]) > 0
        assert math.isclose(float(r["ratio"]), float(r["save_ms"]) / float(r["frame_ms"]),
                            rel_tol=1.0)  # a median of ratios, near the ratio of medians
    runs = [r for r in rows if r["case"].startswith("run")]
    assert len(runs) == 2 and float(runs[1]["ratio"]) > 0
    assert "checkpoint every 10" in capsys.readouterr().out


def test_layouts_table_has_every_limit_and_case_with_its_layout(runtime, tmp_path, capsys,
                                                                 monkeypatch):
    """``bench --layouts --quick``: every case under every vector limit, each limit's
    layout narrower than the one before it, scalars at 64 bits, the no-limit row the
    reference of its ratios; ``PARTICLES_VECTOR_BITS`` is as it was after."""
    import csv
    import os

    from particles.tools import layouts_bench

    monkeypatch.setenv("PARTICLES_VECTOR_BITS", "512")
    path = tmp_path / "layouts.csv"
    assert cli_main(["bench", "--layouts", "--quick", "--devices", _spec(runtime),
                     "--csv", str(path)]) == 0
    assert os.environ["PARTICLES_VECTOR_BITS"] == "512"
    text = capsys.readouterr().out
    rows = list(csv.DictReader(path.open()))
    limits = [layouts_bench.limit_name(b) for b in layouts_bench.LIMITS]
    assert [(r["limit"], r["case"]) for r in rows] == [
        (limit, case) for case in layouts_bench.CASES for limit in limits]
    for r in rows:
        assert float(r["ms"]) > 0 and math.isfinite(float(r["ratio"])), r
        if r["limit"] == "none":
            assert float(r["ratio"]) == 1.0
    by_limit = {r["limit"]: r for r in rows if r["case"] == "exact render"}
    lanes = [int(by_limit[limit]["lanes"]) for limit in limits]
    pixels = [int(by_limit[limit]["pixel_vec"]) for limit in limits]
    assert lanes == sorted(lanes, reverse=True) and pixels == sorted(pixels, reverse=True)
    scalars = by_limit["64 (scalars)"]
    assert (scalars["lanes"], scalars["pair_vw"], scalars["pixel_vec"]) == ("1", "scalar", "1")
    assert int(by_limit["256"]["lanes"]) <= 8 and int(by_limit["128"]["pixel_vec"]) <= 2
    lines = [line for line in text.splitlines() if line.startswith("|")]
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    assert head[:5] == list(layouts_bench.LAYOUT_COLUMNS)
    assert len(head) == 5 + 2 * len(layouts_bench.CASES)
    assert len(lines) == 2 + len(limits)
    assert all(len(line.strip("|").split("|")) == len(head) for line in lines)
