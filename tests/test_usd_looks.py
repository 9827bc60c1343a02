"""The USD cache of a scene with emitter looks: its ``displayColor``, ``displayOpacity``
and ``widths`` against :func:`particles.look.looks_reference` on the same frame, what is
written once, and a render from the cache against the run's own frames."""

from __future__ import annotations

import numpy as np
import pytest

from particles.cli import main
from particles.look import looks_reference, ramp_colors
from particles.scene.loader import from_dict
from particles.scene.model import parse_color
from particles.scene.modes import MODES
from particles.simulation import Simulation
from particles.sinks.usd import (
    GROUP_BLENDS_ATTRIBUTE,
    GROUP_NAMES_ATTRIBUTE,
    LOOKS_ATTRIBUTE,
    PRIM,
)

pytest.importorskip("pxr")

from test_render_cache import read_exr, run_then_render, write_scene

#: Every look number kind: sizes over life and drawn per particle, an intensity past 1
#: over life, a colour over life, fades in and out, an "over" group with an opacity
#: over life and the emitter's own colour, a group without a look, initial particles.
LOOKS = [
    {"size": 0.03, "sizeRange": [0.5, 1.5],
     "intensity": {"overLife": {"keys": [[0, 4.0], [1, 0.5]]}},
     "color": {"overLife": [[0, "#fff0c0"], [1, "#ff3000"]]},
     "fade": {"in": 2, "out": 3}},
    {"blend": "over", "size": {"overLife": {"keys": [[0, 0.04], [1, 0.12]],
                                            "interpolation": "smooth"}},
     "opacity": {"overLife": {"keys": [[0, 0.0], [0.3, 0.6], [1, 0.0]]}}},
    None,
]


def look_doc(render: dict | None = None, looks=LOOKS) -> dict:
    emitters = []
    for k, look in enumerate(looks):
        e = {"name": f"e{k}", "particle": {"x": -0.4 + 0.4 * k, "y": -0.3, "z": 0.1 * k},
             "birthRate": 300, "lifetime": 6, "lifetimeNoise": 2, "initialVelocity": 1.0,
             "initialVelocityNoise": 0.3, "direction": [0, 1, 0], "spread": 0.6}
        if k == 1:
            e["color"] = "#40a0ff"
        if look is not None:
            e["look"] = look
        emitters.append(e)
    return {"seed": 5, "initialParticles": {"count": 40},
            "integration": {"kernel": "leapfrog", "timestep": 0.01, "substeps": 2},
            "forces": [{"kernel": "wind", "strength": 0.5,
                        "particle": {"x": 0.2, "y": -1, "z": 0.0}}],
            "emitters": emitters,
            "render": {"mode": "smooth", "resolution": [96, 64], "epsilon": 0.02,
                       "exposure": 0.5, "center": [0.0, 0.0], "width": 2.6,
                       "method": "auto", **(render or {})}}


def cached(runtime, tmp_path, doc: dict, frames: int = 5):
    """The scene run ``frames`` frames into a USD cache: the simulation (at its last
    frame), the cache's points prim and its stage (held while the prim is read)."""
    from pxr import Usd, UsdGeom

    sim = Simulation(from_dict(doc), runtime=runtime)
    sim.run(frames, None, cache=tmp_path / "looks.usdc")
    stage = Usd.Stage.Open(str(tmp_path / "looks.usdc"))
    return sim, UsdGeom.Points(stage.GetPrimAtPath(PRIM)), stage


def primvars_at(points, frame: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """displayColor (flattened), displayOpacity and widths at ``frame``, float64."""
    color = points.GetDisplayColorPrimvar()
    opacity = points.GetDisplayOpacityPrimvar()
    return (np.asarray(color.ComputeFlattened(frame), np.float64),
            np.asarray(opacity.Get(frame), np.float64),
            np.asarray(points.GetWidthsAttr().Get(frame), np.float64))


def test_look_primvars_are_the_looks_of_the_frame(runtime, tmp_path):
    """On the run's last frame, from the simulation's own arrays: widths / 2 are the
    looks' disc sizes, displayOpacity is an "over" particle's alpha (opacity times
    fade; the same product for "add"), and displayColor times displayOpacity times the
    smooth mode's size factor is the weight looks_reference gives (colour, HDR
    intensity and fade). float32 storage: 1e-6 relative."""
    from pxr import UsdGeom

    sim, points, _stage = cached(runtime, tmp_path, look_doc())
    system, now = sim.system, float(sim.frame)
    emitters = sim.emitter_indices
    weights, alpha, size = looks_reference(system, now, emitters=emitters, ages=sim.ages,
                                           deaths=sim.deaths, ids=sim.ids)
    color, opacity, widths = primvars_at(points, now)
    n = len(sim.ids)
    assert color.shape == (n, 3) and opacity.shape == (n,) and widths.shape == (n,)
    assert points.GetWidthsInterpolation() == UsdGeom.Tokens.vertex
    assert points.GetDisplayOpacityPrimvar().GetInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_allclose(widths / 2, size, rtol=1e-6)
    over = emitters == 1
    assert over.any() and (~over).any()
    np.testing.assert_allclose(opacity[over], alpha[over], rtol=1e-6, atol=1e-7)
    eps = system.render.epsilon
    assert MODES["smooth"].peak(2.0) != MODES["smooth"].peak(1.0)  # the size factor
    m = np.where(over, 1.0 / eps, size / eps)
    np.testing.assert_allclose(color * (opacity * m)[:, None], weights, rtol=2e-6,
                               atol=1e-6 * weights.max())
    # HDR: the sparks-like group's intensity takes its colour past 1.
    assert color.max() > 1.5
    # The group without a look and the initial particles: white or their emitter's
    # colour, opacity 1, epsilon's disc.
    plain = (emitters == 2) | (emitters == -1)
    assert plain.any()
    np.testing.assert_array_equal(color[plain], 1.0)
    np.testing.assert_array_equal(opacity[plain], 1.0)
    np.testing.assert_allclose(widths[plain], 2 * eps, rtol=1e-7)
    # The extent holds every disc.
    lo, hi = np.asarray(points.GetExtentAttr().Get(now))
    p = sim.positions
    assert (lo <= p.min(axis=0) - size.max() * (1 - 1e-6)).all()
    assert (hi >= p.max(axis=0) + size.max() * (1 - 1e-6)).all()


def test_what_does_not_vary_is_written_once(runtime, tmp_path):
    """Looks of one constant size: one width, constant interpolation, no time samples;
    which groups composite "over" and their names, once; displayColor indexed, so the
    colour that every particle of a constant-colour group shares is stored once a
    frame."""
    from pxr import UsdGeom

    looks = [{"size": 0.03, "color": "#ff8000", "intensity": 2.0},
             {"size": 0.03, "blend": "over", "opacity": 0.5}]
    doc = look_doc(looks=looks)
    doc["initialParticles"]["look"] = {"size": 0.03}
    sim, points, _stage = cached(runtime, tmp_path, doc, frames=3)
    assert points.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    assert points.GetWidthsAttr().GetTimeSamples() == []
    np.testing.assert_allclose(np.asarray(points.GetWidthsAttr().Get()), [0.06], rtol=1e-7)
    prim = points.GetPrim()
    assert prim.GetAttribute(LOOKS_ATTRIBUTE).Get() is True
    assert list(prim.GetAttribute(GROUP_NAMES_ATTRIBUTE).Get()) == ["initial", "e0", "e1"]
    assert list(prim.GetAttribute(GROUP_BLENDS_ATTRIBUTE).Get()) == ["add", "add", "over"]
    for name in (LOOKS_ATTRIBUTE, GROUP_NAMES_ATTRIBUTE, GROUP_BLENDS_ATTRIBUTE):
        assert prim.GetAttribute(name).GetTimeSamples() == []
    color = points.GetDisplayColorPrimvar()
    now = float(sim.frame)
    assert color.IsIndexed()
    distinct = np.asarray(color.Get(now))
    # Three colours: the initial particles' white, e0's orange times 2, e1's blue.
    assert len(distinct) == 3, distinct
    flat = np.asarray(color.ComputeFlattened(now), np.float64)
    e = sim.emitter_indices
    np.testing.assert_allclose(flat[e == 0], np.tile(2 * np.asarray(parse_color("#ff8000")),
                                                     ((e == 0).sum(), 1)), rtol=1e-6)
    np.testing.assert_allclose(flat[e == 1], np.tile(np.asarray(parse_color("#40a0ff")),
                                                     ((e == 1).sum(), 1)), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(points.GetDisplayOpacityPrimvar().Get(now))[e == 1],
                               0.5)


def test_a_ramp_by_age_tints_display_color(runtime, tmp_path):
    """render.color (by age here) multiplies the looks' colour as the tint pass does."""
    ramp = {"by": "age", "range": [0, 4], "ramp": [[0, "#ffffff"], [1, "#2040ff"]]}
    (tmp_path / "ramp").mkdir()
    (tmp_path / "plain").mkdir()
    sim, points, _stage = cached(runtime, tmp_path / "ramp", look_doc({"color": ramp}),
                                 frames=4)
    _, base, _base_stage = cached(runtime, tmp_path / "plain", look_doc(), frames=4)
    now = float(sim.frame)
    color, _, _ = primvars_at(points, now)
    base_color, _, _ = primvars_at(base, now)
    tint = ramp_colors(sim.system, sim.ages)
    assert tint.min() < 0.9  # the ramp does tint
    np.testing.assert_allclose(color, base_color * tint, rtol=2e-6, atol=1e-7)


def test_a_look_scene_renders_from_its_cache_as_in_the_run(tmp_path, capsys):
    """particles-sim render of the cache: the run's frames ("add" and "over", sizes of
    their own, fades), to the existing cache tests' float32 round-off (1e-5 of the
    peak). The looks are recomputed from the scene and the cache's emitter, id, age and
    deathFrame: the stored displayColor is not read."""
    scene = write_scene(tmp_path / "looks.psys", look_doc())
    for ours, theirs in run_then_render(tmp_path, capsys, scene, "c.usdc", 4):
        assert theirs.max() > 0
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-5 * theirs.max())


def test_a_look_cache_draws_a_scene_without_looks_from_its_emitters(tmp_path, capsys):
    """The looks taken out of the scene (a look change): its emitters' colours are
    then the scene's, by each particle's emitter, not the cache's displayColor (the
    looks' colour). The looks do not move particles, so the frames are that scene's
    run's."""
    looks = write_scene(tmp_path / "looks.psys", look_doc())
    plain = write_scene(tmp_path / "plain.psys", look_doc(looks=[None, None, None]))
    assert main(["run", str(looks), "-n", "3", "-q", "--no-png",
                 "--cache", str(tmp_path / "c.usdc")]) == 0
    assert main(["run", str(plain), "-n", "3", "-q", "-o", str(tmp_path / "run"),
                 "--format", "exr"]) == 0
    assert main(["render", str(tmp_path / "c.usdc"), str(plain), "-o", str(tmp_path / "r"),
                 "--format", "exr"]) == 0, capsys.readouterr().err
    for n in (1, 2, 3):
        ours = read_exr(tmp_path / "r" / f"frame_{n:04d}.exr")[0]
        theirs = read_exr(tmp_path / "run" / f"frame_{n:04d}.exr")[0]
        assert theirs.max() > 0
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-5 * theirs.max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_indexed_colours_are_the_rows_bit_for_bit(seed):
    """displayColor's distinct rows and indices (sinks.usd._indexed) on fresh random
    rows, many repeated: flattened back bit for bit, each distinct row once, in the
    order rows first occur (np.unique's rows, reordered)."""
    from particles.sinks.usd import _indexed

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5000))
    pool = rng.normal(size=(int(rng.integers(1, 50)), 3)).astype(np.float32)
    rows = np.where(rng.random((n, 1)) < 0.7, pool[rng.integers(0, len(pool), n)],
                    rng.normal(size=(n, 3)).astype(np.float32))
    rows[rng.random(n) < 0.05, 2] = -0.0  # bit patterns, not values: -0 is its own row
    distinct, indices = _indexed(rows)
    assert indices.dtype == np.int32
    np.testing.assert_array_equal(distinct[indices].view(np.uint32), rows.view(np.uint32))
    _, first = np.unique(rows.view(np.uint32), axis=0, return_index=True)
    np.testing.assert_array_equal(distinct.view(np.uint32), rows[np.sort(first)].view(np.uint32))
    seen = np.maximum.accumulate(indices)
    assert indices[0] == 0 and (indices <= np.concatenate([[0], seen[:-1] + 1])).all()
    assert _indexed(np.zeros((0, 3), np.float32))[1].shape == (0,)
