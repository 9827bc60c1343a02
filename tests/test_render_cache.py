"""``particles-sim render CACHE SCENE``: a point cache's frames drawn without simulating
(particles.cached), compared with the run's own frames of the same scene."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from particles.cli import main
from particles.engine.stepper import Stepper

#: Frames of every run here.
FRAMES = 4


def scene_doc(**render) -> dict:
    """A float32 colour scene of mortal particles: emitters with colours (a USD cache
    holds them as displayColor), births through the frames (ages), a fade in, an
    orthographic view given (no pre-roll)."""
    return {
        "seed": 11,
        "initialParticles": {"count": 300},
        "emitters": [{"birthRate": 400, "lifetime": 3, "initialVelocity": 1.5,
                      "direction": [0, 1, 0], "spread": 0.4, "color": "#ff9040",
                      "particle": {"x": -0.3, "y": -0.5, "z": 0.0}},
                     {"birthRate": 300, "initialVelocity": 1.0, "direction": [1, 0, 0],
                      "spread": 0.6, "color": "#60a0ff",
                      "particle": {"x": 0.0, "y": 0.3, "z": 0.0}}],
        "forces": [{"kernel": "wind", "strength": 0.8,
                    "particle": {"x": 0.0, "y": -1.0, "z": 0.0}}],
        "integration": {"kernel": "leapfrog", "timestep": 0.01, "substeps": 3},
        "render": {"mode": "smooth", "epsilon": 0.03, "exposure": 1.0,
                   "resolution": [96, 64], "center": [0.0, 0.0], "width": 3.0,
                   "fade": {"in": 2}, **render},
    }


def write_scene(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture(scope="module")
def cached_run(tmp_path_factory):
    """One run of the scene writing 16-bit PNG frames, a USD cache and a PLY cache."""
    root = tmp_path_factory.mktemp("cached_run")
    scene = write_scene(root / "scene.psys", scene_doc())
    for cache, fmt in (("points.usdc", "exr"), ("ply", "png8")):
        code = main(["run", str(scene), "-n", str(FRAMES), "-q", "-o", str(root / f"run_{fmt}"),
                     "--format", fmt, "--cache", str(root / cache), "--overwrite"])
        assert code == 0
    return root


def read_exr(path: Path) -> np.ndarray:
    """A frame's linear light (h, w, channels) and depth (h, w)."""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        channels = {name: c.pixels.copy() for name, c in f.channels().items()}
    light = [channels[c] for c in ("R", "G", "B", "Y") if c in channels]
    return np.stack(light, axis=-1), channels["Z"]


def run_then_render(tmp_path: Path, capsys, scene: Path, cache: str, frames: int
                    ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Run ``scene`` writing EXR frames and ``cache``, render the cache with the same
    scene, and pair each frame: (from the cache, from the run)."""
    assert main(["run", str(scene), "-n", str(frames), "-q", "-o", str(tmp_path / "run"),
                 "--format", "exr", "--cache", str(tmp_path / cache)]) == 0
    assert main(["render", str(tmp_path / cache), str(scene), "-o", str(tmp_path / "r"),
                 "--format", "exr"]) == 0, capsys.readouterr().err
    return [(read_exr(tmp_path / "r" / f"frame_{n:04d}.exr")[0],
             read_exr(tmp_path / "run" / f"frame_{n:04d}.exr")[0])
            for n in range(1, frames + 1)]


@pytest.mark.parametrize("cache", ["points.usdc", "ply"])
def test_frames_from_a_cache_are_the_runs_frames(cached_run, tmp_path, cache, capsys):
    """Each frame drawn from the cache is the run's own EXR frame (linear light and
    depth). Positions are stored in float32, so for a float32 scene they are exact, and
    so are the colours (displayColor) and the births (frame - age). The tolerance is
    float32 round-off, 1e-5 of the image's peak: a birth computed back from a stored age
    (frame - (frame - birth)) can differ from the run's birth in its last bit, which the
    fade in carries into a particle's weight. The PLY cache has no colours, so it is
    drawn for the grey scene (emitters without colours, run here)."""
    root = cached_run
    if cache == "ply":
        scene = write_scene(tmp_path / "grey.psys", grey_doc())
        run_out = tmp_path / "run"
        assert main(["run", str(scene), "-n", str(FRAMES), "-q", "-o", str(run_out),
                     "--format", "exr", "--cache", str(tmp_path / "ply")]) == 0
        cache_path = tmp_path / "ply"
    else:
        scene = root / "scene.psys"
        run_out = root / "run_exr"
        cache_path = root / cache
    out = tmp_path / "from_cache"
    code = main(["render", str(cache_path), str(scene), "-o", str(out), "--format", "exr"])
    assert code == 0, capsys.readouterr().err
    names = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert names == [f"frame_{n:04d}.exr" for n in range(1, FRAMES + 1)]
    for name in names:
        (ours, our_depth), (theirs, their_depth) = read_exr(out / name), read_exr(run_out / name)
        assert ours.shape == theirs.shape
        assert theirs.max() > 0
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-5 * theirs.max(),
                                   err_msg=name)
        np.testing.assert_array_equal(our_depth, their_depth, err_msg=name)


#: A colour ramp by speed, and motion blur: both read the velocities.
SPEED = {"color": {"by": "speed", "range": [0, 2], "ramp": [[0, "#ffffff"], [1, "#ff0000"]]},
         "motionBlur": {"shutter": 0.5, "samples": 4}}


@pytest.mark.parametrize(("kernel", "cache", "tolerance"), [
    # USD stores v * velocity_scale in float32, divided back on reading: a relative
    # round-off of about 1e-7 in each velocity, which the ramp and the blurred positions
    # carry into the image (5e-8 of the peak measured).
    ("leapfrog", "c.usdc", 1e-6),
    # PLY stores the velocities themselves in float32: exact for a float32 scene.
    ("leapfrog", "c", 1e-5),
    # Position Verlet: the run draws with (p - p_prev) / dt_prev, the cache holds the
    # run's second-order velocity estimate (Simulation.velocities), drawn with the
    # velocity convention: they differ by O(dt) of the acceleration (1e-3 measured).
    ("verlet", "c.usdc", 1e-2),
])
def test_velocities_round_trip_within_tolerance(tmp_path, capsys, kernel, cache, tolerance):
    doc = grey_doc(**SPEED) if cache == "c" else scene_doc(**SPEED)
    doc["integration"]["kernel"] = kernel
    scene = write_scene(tmp_path / "s.psys", doc)
    for ours, theirs in run_then_render(tmp_path, capsys, scene, cache, 3):
        assert theirs.max() > 0
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=tolerance * theirs.max())


def test_a_fade_out_is_drawn_from_a_usd_caches_death_frames(tmp_path, capsys):
    """A scene whose particles die writes deathFrame into its USD cache, so a fade out
    (render.fade.out) draws from it as in the run, to float32 round-off."""
    scene = write_scene(tmp_path / "s.psys", scene_doc(fade={"in": 1, "out": 2}))
    pairs = run_then_render(tmp_path, capsys, scene, "c.usda", FRAMES)
    assert "deathFrame" in (tmp_path / "c.usda").read_text()
    for ours, theirs in pairs:
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-5 * theirs.max())


def test_auto_exposure_is_chosen_from_the_caches_sample_frames(tmp_path, capsys):
    """exposure "auto" is chosen from the light of its sample frames, which the run's
    pre-roll simulates and the cache holds: the same exposure, the same frames."""
    scene = write_scene(tmp_path / "s.psys", scene_doc(exposure="auto",
                                                       exposureFrames=[1, 3]))
    for ours, theirs in run_then_render(tmp_path, capsys, scene, "c.usdc", FRAMES):
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-5 * theirs.max())
    # By default the whole shot's frames, which a cache of the run holds: 1 to its last.
    whole = write_scene(tmp_path / "whole.psys", scene_doc(exposure="auto"))
    (tmp_path / "whole").mkdir()
    for ours, theirs in run_then_render(tmp_path / "whole", capsys, whole, "c.usdc", FRAMES):
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-5 * theirs.max())
    # Sample frames past the cache's: refused, naming the key.
    later = write_scene(tmp_path / "later.psys", scene_doc(exposure="auto",
                                                           exposureFrames=[1, 9]))
    refused(capsys, [str(tmp_path / "c.usdc"), str(later), "-o", str(tmp_path / "x")],
            "render.exposure", "c.usdc")


def grey_doc(**render) -> dict:
    """The scene without emitter colours (what a PLY cache can draw)."""
    doc = scene_doc(**render)
    for e in doc["emitters"]:
        del e["color"]
    return doc


def test_a_changed_look_renders_without_simulating(cached_run, tmp_path, monkeypatch,
                                                   no_simulation):
    """Exposure doubled, a larger epsilon and a colour ramp by age: drawn from the cache
    with no simulation built and no step taken, and different from the run's frames as
    each change should be."""
    def no_step(*args, **kwargs):
        raise AssertionError("a step was taken")

    monkeypatch.setattr(Stepper, "step", no_step)
    root = cached_run
    cache = root / "points.usdc"
    base, _ = read_exr(root / "run_exr" / "frame_0003.exr")

    def render(name: str, **look) -> np.ndarray:
        scene = write_scene(tmp_path / f"{name}.psys", scene_doc(**look))
        out = tmp_path / name
        assert main(["render", str(cache), str(scene), "-o", str(out), "--format", "exr",
                     "--frames", "3-3"]) == 0
        return read_exr(out / "frame_0003.exr")[0]

    # Twice the light, everywhere (the renderer is linear in the exposure).
    np.testing.assert_allclose(render("exposure", exposure=2.0), 2 * base, rtol=1e-5,
                               atol=1e-6 * base.max())
    wider = render("epsilon", epsilon=0.06)
    assert (wider > 0).sum() > (base > 0).sum()  # larger discs light more pixels
    ramp = render("ramp", color={"by": "age", "range": [0, 3],
                                 "ramp": [[0, "#ffffff"], [1, "#0000ff"]]})
    # The ramp tints by age toward blue: red and green fall, blue stays.
    assert ramp[..., 0].sum() < base[..., 0].sum()
    assert ramp[..., 2].sum() > 0


def test_frames_a_b_renders_only_those(cached_run, tmp_path):
    out = tmp_path / "two"
    assert main(["render", str(cached_run / "points.usdc"), str(cached_run / "scene.psys"),
                 "-o", str(out), "--frames", "2-3"]) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "frame_0002.png", "frame_0003.png"]


def one_paragraph(err: str) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def refused(capsys, args: list[str], *named: str) -> str:
    code = main(["render", *args])
    err = one_paragraph(capsys.readouterr().err)
    assert code == 2, err
    for word in named:
        assert word in err, err
    return err


def test_errors_exit_2_naming_the_file_and_write_nothing(cached_run, tmp_path, capsys,
                                                         monkeypatch):
    root = cached_run
    scene = str(root / "scene.psys")
    out = tmp_path / "out"
    o = ["-o", str(out)]
    # A missing cache, an unreadable one, one of another format.
    refused(capsys, [str(tmp_path / "none.usdc"), scene, *o], "none.usdc")
    bad = tmp_path / "bad.usdc"
    bad.write_bytes(b"not a crate file")
    refused(capsys, [str(bad), scene, *o], "bad.usdc")
    other = tmp_path / "other.usda"
    other.write_text('#usda 1.0\ndef Xform "World" {}\n')
    refused(capsys, [str(other), scene, *o], "other.usda", "/World/particles")
    refused(capsys, [str(tmp_path / "points.json"), scene, *o], "points.json")
    empty = tmp_path / "empty"
    empty.mkdir()
    refused(capsys, [str(empty), scene, *o], "empty")
    # Frames outside the cache's.
    refused(capsys, [str(root / "points.usdc"), scene, *o, "--frames", "3-9"],
            "points.usdc", "1-4")
    refused(capsys, [str(root / "ply"), scene, *o, "--frames", "0-2"], "--frames")
    # A look the cache cannot draw: emitters' colours from a PLY cache, a fade out of
    # mortal particles (the death frame is not stored), a pre-roll's view.
    refused(capsys, [str(root / "ply"), scene, *o], "emitters[0].color", "ply")
    fade = write_scene(tmp_path / "fade.psys", grey_doc(fade={"out": 2}))
    refused(capsys, [str(root / "ply"), str(fade), *o], "render.fade", "ply")
    doc = scene_doc()
    del doc["render"]["center"], doc["render"]["width"]
    auto = write_scene(tmp_path / "auto.psys", doc)
    refused(capsys, [str(root / "points.usdc"), str(auto), *o], "render.center")
    # A missing extra.
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a, **k: None if name == "pxr" else real(name, *a, **k))
    refused(capsys, [str(root / "points.usdc"), scene, *o], "particles[usd]", "points.usdc")
    monkeypatch.undo()
    assert not out.exists()  # nothing half-written: not even the folder


def test_existing_frames_are_not_replaced_without_overwrite(cached_run, tmp_path, capsys):
    out = tmp_path / "taken"
    args = [str(cached_run / "points.usdc"), str(cached_run / "scene.psys"), "-o", str(out),
            "--frames", "1-1"]
    assert main(["render", *args]) == 0
    before = (out / "frame_0001.png").read_bytes()
    refused(capsys, args, "frame_0001.png", "--overwrite")
    assert (out / "frame_0001.png").read_bytes() == before
    assert main(["render", *args, "--overwrite"]) == 0
