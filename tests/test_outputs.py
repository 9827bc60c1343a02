"""Every output of ``run`` read back with its format's own library, and the rules they share.

Each format (USD through usd-core, video through imageio-ffmpeg's ffmpeg, PLY through
plyfile, EXR through OpenEXR, 16-bit PNG through Pillow) is written from a small scene
and compared with the simulation's own state, recorded frame by frame during the same
run by a sink of the test's. Then: the registries, the CLI's choices, the extras and the
docs agree; a missing extra is refused before anything is simulated; nothing existing
is replaced without --overwrite; an interrupted run leaves whole files only.
"""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import REPO
from particles.checkpoint import CHECKPOINT_NAME
from particles.cli import build_parser, main
from particles.errors import OptionalDependencyError, ParticlesError, SceneError
from particles.frames import run_frames
from particles.scene.model import Emitter, Integration, Render, System
from particles.simulation import Simulation
from particles.sinks import DEPTH, IMAGE, STATE, FrameOutput
from particles.sinks.outputs import (
    CACHE_FORMATS,
    CONTAINERS,
    FORMATS,
    build_sinks,
    cache_format_for,
    optional_dependencies,
)
from particles.sinks.png import to_pixels

#: An odd size: the video pads it to 34 x 22.
RESOLUTION = (33, 21)


def scene(colored: bool = True, **render) -> System:
    """Two emitters (one mortal, so that the count changes; one coloured or not)."""
    emitters = (
        Emitter(birth_rate=12, initial_velocity=1.5, lifetime=3, name="short",
                color=(1.0, 0.5, 0.25) if colored else None),
        Emitter(birth_rate=6, initial_velocity=0.8, position=(0.3, -0.2, 0.1), name="long"),
    )
    settings = {"resolution": RESOLUTION, "width": 1.2, "center": (0.0, 0.0), **render}
    return System(emitters=emitters, integration=Integration("verlet", 0.01, 2),
                  render=Render(**settings))


class Recorder:
    """A sink of the test's: what the simulation showed at every written frame."""

    wants_initial = False

    def __init__(self, needs=frozenset({STATE})) -> None:
        self.needs = frozenset(needs)
        self.frames: dict[int, dict] = {}

    def check(self, sim, first, last): pass
    def paths(self): return ()
    def claims(self, path): return False
    def open(self, sim, first, last): pass
    def close(self, completed): pass
    def summary(self): return "recorded"

    def write(self, out: FrameOutput) -> None:
        snap = out.snapshot
        self.frames[out.frame] = {
            "positions": snap.positions, "velocities": snap.velocities, "ids": snap.ids,
            "ages": snap.ages, "colors": snap.colors, "emitters": snap.emitter_indices,
            "image": out.image, "depth": out.depth}


class Boom(Recorder):
    """Stops the run at frame ``at`` with ``error``."""

    def __init__(self, at: int, error: BaseException) -> None:
        super().__init__()
        self.at, self.error = at, error

    def write(self, out: FrameOutput) -> None:
        if out.frame == self.at:
            raise self.error


def hidden_files(folder: Path) -> list[Path]:
    """Temporary files (every one this package writes is a dot-file beside its target;
    a run's checkpoint is a dot-file too, but not a temporary one)."""
    return [p for p in folder.rglob(".*") if p.name != CHECKPOINT_NAME]


# -- the registries, the CLI, the extras and the docs agree ---------------------------


def _run_option(dest: str):
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    (action,) = [a for a in run._actions if a.dest == dest]
    return action


def test_cli_choices_are_the_registries():
    assert list(_run_option("format").choices) == list(FORMATS)
    assert list(_run_option("cache_format").choices) == list(CACHE_FORMATS)
    for suffix in CONTAINERS:
        assert suffix in _run_option("video").help
    for fmt in CACHE_FORMATS.values():
        for suffix in fmt.suffixes:
            assert suffix in _run_option("cache").help


def test_docs_describe_every_choice():
    text = (REPO / "docs" / "outputs.md").read_text()
    for name in FORMATS:
        assert f"`--format {name}`" in text, name
    for name in CACHE_FORMATS:
        assert f"`--cache-format {name}`" in text, name
    for suffix in CONTAINERS:
        assert f"`{suffix}`" in text, suffix
    for extra in optional_dependencies():
        assert f'particles[{extra}]' in text, extra


def test_every_optional_dependency_is_an_extra_and_in_the_test_extra():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    needed = optional_dependencies()
    assert set(needed) == {"exr", "ply", "usd", "video"}
    for extra, module in needed.items():
        assert extras.get(extra), f"no [{extra}] extra in pyproject.toml"
        for requirement in extras[extra]:
            assert requirement in extras["test"], (extra, requirement)
        assert importlib.util.find_spec(module) is not None, (
            f"{module} (the {extra} extra) is not installed; the tests install it")


# -- USD ------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".usdc", ".usda", ".usd"])
def test_usd_cache_holds_every_frame_of_the_state(runtime, tmp_path, monkeypatch, suffix):
    from pxr import Usd, UsdGeom

    if suffix == ".usdc":  # saved into the file after every frame, as a long run is
        monkeypatch.setattr("particles.sinks.usd.FLUSH_BYTES", 1)
    sim = Simulation(scene(colored=True), runtime=runtime)
    sim.step(1)  # a run that goes on from frame 1: its time codes are 2..5
    path = tmp_path / f"points{suffix}"
    sinks = build_sinks(None, cache=path, fps=30)
    sizes = []

    class Watch(Recorder):
        def write(self, out):
            super().write(out)
            sizes.append(sinks[0].temporary.stat().st_size)

    record = Watch()
    run_frames(sim, 4, [*sinks, record])
    if suffix == ".usdc":
        assert 0 < sizes[0] < sizes[1] < sizes[2] < sizes[3], sizes
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]

    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetFramesPerSecond() == 30
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (2, 5)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetPath() == "/World"
    points = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    assert points
    assert points.GetPointsAttr().GetTimeSamples() == [2.0, 3.0, 4.0, 5.0]
    # One width for the run, written once (not per point per frame).
    assert points.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    assert points.GetWidthsAttr().GetTimeSamples() == []
    np.testing.assert_array_equal(np.asarray(points.GetWidthsAttr().Get()),
                                  np.array([0.2], np.float32))
    primvars = UsdGeom.PrimvarsAPI(points)
    age, color = primvars.GetPrimvar("age"), points.GetDisplayColorPrimvar()
    emitter = primvars.GetPrimvar("emitter")
    assert emitter.GetInterpolation() == UsdGeom.Tokens.vertex
    # The ids again as the primvar Blender's importer reads (it skips the schema's).
    blender_id = primvars.GetPrimvar("id")
    assert blender_id.GetInterpolation() == UsdGeom.Tokens.vertex
    assert blender_id.GetTypeName() == "int[]"
    scale = 0.01 * 2 * 30  # timestep x substeps x fps
    counts = set()
    for frame, want in record.frames.items():
        n = len(want["ids"])
        counts.add(n)
        got = np.asarray(points.GetPointsAttr().Get(frame))
        np.testing.assert_array_equal(got, want["positions"].astype(np.float32))
        np.testing.assert_array_equal(np.asarray(points.GetIdsAttr().Get(frame)), want["ids"])
        np.testing.assert_array_equal(np.asarray(emitter.Get(frame)), want["emitters"])
        np.testing.assert_array_equal(np.asarray(blender_id.Get(frame)),
                                      want["ids"].astype(np.int32))
        np.testing.assert_allclose(np.asarray(points.GetVelocitiesAttr().Get(frame)),
                                   want["velocities"] * scale, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(np.asarray(age.Get(frame)), want["ages"], rtol=1e-6)
        # An indexed primvar: each distinct colour stored once a frame.
        assert len(color.Get(frame)) < n
        np.testing.assert_array_equal(np.asarray(color.ComputeFlattened(frame)),
                                      want["colors"].astype(np.float32))
        lo, hi = np.asarray(points.GetExtentAttr().Get(frame))
        np.testing.assert_allclose(lo, want["positions"].min(axis=0) - 0.1, rtol=1e-5)
        np.testing.assert_allclose(hi, want["positions"].max(axis=0) + 0.1, rtol=1e-5)
    assert len(counts) > 1, "the particle count changes through the run"
    assert color.GetInterpolation() == age.GetInterpolation() == UsdGeom.Tokens.vertex


def test_usd_cache_of_a_grey_scene_has_no_colour(runtime, tmp_path):
    from pxr import Usd, UsdGeom

    sim = Simulation(scene(colored=False), runtime=runtime)
    sim.run(2, None, cache=tmp_path / "grey.usda")
    stage = Usd.Stage.Open(str(tmp_path / "grey.usda"))
    points = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    assert not points.GetDisplayColorPrimvar().HasAuthoredValue()
    assert points.GetPointsAttr().GetTimeSamples() == [1.0, 2.0]


# -- video ----------------------------------------------------------------------------


def _decode(path: Path):
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return meta, [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in reader]


@pytest.mark.parametrize("suffix", list(CONTAINERS))
@pytest.mark.parametrize("colored", [False, True])
def test_video_has_one_frame_per_simulated_frame(runtime, tmp_path, suffix, colored):
    sim = Simulation(scene(colored=colored, exposure=3.0), runtime=runtime)
    path = tmp_path / f"movie{suffix}"
    record = Recorder({IMAGE})
    run_frames(sim, 5, [*build_sinks(None, video=path, fps=12), record])
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    meta, frames = _decode(path)
    assert len(frames) == 5
    assert tuple(meta["size"]) == (34, 22)  # 33 x 21, padded to even for 4:2:0
    assert meta["fps"] == 12
    for got, want in zip(frames, (record.frames[f]["image"] for f in range(1, 6)), strict=True):
        pixels = to_pixels(want, 8).astype(float)
        if pixels.ndim == 2:
            pixels = np.repeat(pixels[:, :, None], 3, axis=2)
        assert np.abs(got[:21, :33].astype(float) - pixels).mean() < 4  # lossy, but close
        assert got[:, 33].max() <= 24 and got[21].max() <= 24  # the padding is black-ish


def test_a_failing_encoder_leaves_no_video(runtime, tmp_path, monkeypatch):
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", "false")  # exits at once, with status 1
    sim = Simulation(scene(), runtime=runtime)
    with pytest.raises(ParticlesError, match="ffmpeg"):
        sim.run(3, None, video=tmp_path / "movie.mp4")
    assert list(tmp_path.iterdir()) == []


# -- PLY, EXR, PNG16 ------------------------------------------------------------------


def test_ply_cache_holds_every_frame_of_the_state(runtime, tmp_path):
    from plyfile import PlyData

    sim = Simulation(scene(), runtime=runtime)
    record = Recorder()
    run_frames(sim, 3, [*build_sinks(None, cache=tmp_path / "points"), record])
    names = sorted(p.name for p in (tmp_path / "points").iterdir())
    assert names == ["points_0001.ply", "points_0002.ply", "points_0003.ply"]
    for frame, want in record.frames.items():
        ply = PlyData.read(str(tmp_path / "points" / f"points_{frame:04d}.ply"))
        assert not ply.text and ply.byte_order == "<"
        vertex = ply["vertex"].data
        assert vertex.dtype.names == ("x", "y", "z", "vx", "vy", "vz", "id", "age")
        for i, axis in enumerate("xyz"):
            np.testing.assert_array_equal(vertex[axis], want["positions"][:, i].astype("f4"))
            np.testing.assert_array_equal(vertex[f"v{axis}"],
                                          want["velocities"][:, i].astype("f4"))
        np.testing.assert_array_equal(vertex["id"], want["ids"])
        np.testing.assert_array_equal(vertex["age"], want["ages"].astype("f4"))


@pytest.mark.parametrize("colored", [False, True])
def test_exr_frames_are_the_linear_image_with_depth(runtime, tmp_path, monkeypatch, colored):
    import OpenEXR

    if not hasattr(Simulation, "render_depth"):  # until the renderer has it: a stand-in
        def fake_depth(self):
            depth = np.full(self.system.render.resolution[::-1], 2.5, np.float32)
            depth[0, 0] = np.inf
            return depth

        monkeypatch.setattr(Simulation, "render_depth", fake_depth, raising=False)
    sim = Simulation(scene(colored=colored, exposure=4.0), runtime=runtime)
    record = Recorder({IMAGE, DEPTH})
    run_frames(sim, 2, [*build_sinks(tmp_path / "f", format="exr"), record])
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == [
        "frame_0001.exr", "frame_0002.exr"]
    for frame, want in record.frames.items():
        assert want["depth"] is not None
        with OpenEXR.File(str(tmp_path / "f" / f"frame_{frame:04d}.exr"),
                          separate_channels=True) as f:
            channels = {name: c.pixels for name, c in f.channels().items()}
        image = want["image"]
        assert set(channels) == ({"R", "G", "B", "Z"} if colored else {"Y", "Z"})
        assert image.max() > 1, "values past 1 are kept (no tonemap)"
        if colored:
            got = np.stack([channels[c] for c in "RGB"], axis=2)
        else:
            got = channels["Y"]
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, image)
        np.testing.assert_array_equal(channels["Z"], want["depth"])


def test_png_frames_never_ask_for_depth(runtime, tmp_path, monkeypatch):
    def no_depth(self):
        raise AssertionError("no sink needs the depth")

    monkeypatch.setattr(Simulation, "render_depth", no_depth, raising=False)
    Simulation(scene(), runtime=runtime).run(1, tmp_path / "f")
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == [CHECKPOINT_NAME,
                                                                  "frame_0001.png"]


@pytest.mark.parametrize("colored", [False, True])
def test_png16_frames_are_the_quantised_image(runtime, tmp_path, colored):
    sim = Simulation(scene(colored=colored, exposure=2.0, tonemap="filmic"), runtime=runtime)
    record = Recorder({IMAGE})
    run_frames(sim, 2, [*build_sinks(tmp_path / "f", format="png16"), record])
    for frame, want in record.frames.items():
        path = tmp_path / "f" / f"frame_{frame:04d}.png"
        assert path.read_bytes()[24] == 16  # IHDR bit depth
        expected = to_pixels(want["image"], 16, "filmic")
        picture = Image.open(path)
        assert picture.size == RESOLUTION
        if colored:  # Pillow reads 16-bit RGB as 8-bit RGB: the high byte of each sample
            assert picture.mode == "RGB"
            np.testing.assert_array_equal(np.asarray(picture), expected >> 8)
        else:
            assert picture.mode == "I;16"
            np.testing.assert_array_equal(np.asarray(picture), expected)
        assert expected.max() > 255


# -- the CLI's rules ------------------------------------------------------------------


@pytest.fixture
def scene_file(tmp_path) -> Path:
    path = tmp_path / "small.psys"
    path.write_text(json.dumps(scene().to_json()))
    return path


MISSING = [
    (["--video", "movie.mp4"], "imageio_ffmpeg", "video"),
    (["--cache", "points.usdc"], "pxr", "usd"),
    (["--cache", "points", "--cache-format", "ply"], "plyfile", "ply"),
    (["--format", "exr"], "OpenEXR", "exr"),
]


@pytest.mark.parametrize(("options", "module", "extra"), MISSING)
def test_a_missing_extra_is_one_line_and_exit_2_before_simulating(
        tmp_path, scene_file, monkeypatch, capsys, no_simulation, options, module, extra):
    real = importlib.util.find_spec

    def find_spec(name, *args, **kwargs):
        return None if name == module else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    monkeypatch.chdir(tmp_path)
    code = main(["run", str(scene_file), "-n", "2", "-q", *options])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert f'particles[{extra}]' in err and module in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.psys"]
    with pytest.raises(OptionalDependencyError):
        build_sinks(**_api_options(options))


def _api_options(options: list[str]) -> dict:
    keys = {"--video": "video", "--cache": "cache", "--cache-format": "cache_format",
            "--format": "format"}
    api = {keys[options[i]]: options[i + 1] for i in range(0, len(options), 2)}
    if "format" in api:
        return {**api, "out": "frames"}
    return api


def test_no_png_writes_only_the_video_and_the_cache(scene_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(["run", str(scene_file), "-n", "3", "-q", "--no-png", "--video", "m.webm",
                 "--cache", "c.usdc", "--fps", "10"])
    assert code == 0
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["c.usdc", "m.webm", "small.psys"]
    meta, frames = _decode(tmp_path / "m.webm")
    assert len(frames) == 3 and meta["fps"] == 10


@pytest.mark.parametrize("options", [["--video", "taken.mp4"], ["--cache", "taken.usdc"]])
def test_an_existing_video_or_cache_is_never_replaced_without_overwrite(
        scene_file, tmp_path, monkeypatch, capsys, options):
    monkeypatch.chdir(tmp_path)
    taken = tmp_path / options[1]
    taken.write_bytes(b"precious")
    code = main(["run", str(scene_file), "-n", "2", "-q", "--no-png", *options])
    err = capsys.readouterr().err
    assert code == 2 and "--overwrite" in err and "taken" in err
    assert len(err.strip().splitlines()) == 1
    assert taken.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.psys", taken.name]
    assert main(["run", str(scene_file), "-n", "2", "-q", "--no-png", "--overwrite",
                 *options]) == 0
    assert taken.read_bytes() != b"precious" and taken.stat().st_size > 100
    assert hidden_files(tmp_path) == []


def test_a_video_or_cache_folder_is_created(runtime, tmp_path):
    sim = Simulation(scene(), runtime=runtime)
    summary = sim.run(2, None, video=tmp_path / "a" / "m.mp4", cache=tmp_path / "b" / "c.usdc")
    assert (tmp_path / "a" / "m.mp4").stat().st_size > 0
    assert (tmp_path / "b" / "c.usdc").stat().st_size > 0
    assert summary.outputs == (f"video {tmp_path / 'a' / 'm.mp4'}",
                               f"USD point cache {tmp_path / 'b' / 'c.usdc'}")


def test_a_file_that_appears_during_the_run_is_not_replaced(runtime, tmp_path):
    sim = Simulation(scene(), runtime=runtime)
    path = tmp_path / "late.usda"

    class Intruder(Recorder):
        def write(self, out):
            if out.frame == 2:
                path.write_bytes(b"theirs")

    with pytest.raises(SceneError, match="kept as"):
        run_frames(sim, 2, [*build_sinks(None, cache=path), Intruder()])
    assert path.read_bytes() == b"theirs"
    (kept,) = hidden_files(tmp_path)  # the run's cache, named in the message
    assert kept.suffix == ".usda" and b"particles" in kept.read_bytes()


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_an_interrupted_run_leaves_whole_files_only(runtime, tmp_path, error):
    sim = Simulation(scene(), runtime=runtime)
    sinks = build_sinks(tmp_path / "frames", video=tmp_path / "movie.mp4",
                        cache=tmp_path / "points.usdc", energy_log=None)
    sinks += build_sinks(None, cache=tmp_path / "ply")
    with pytest.raises(type(error)):
        run_frames(sim, 6, [*sinks, Boom(3, error)])
    assert hidden_files(tmp_path) == []
    assert not (tmp_path / "movie.mp4").exists() and not (tmp_path / "points.usdc").exists()
    frames = sorted((tmp_path / "frames").iterdir())
    assert [p.name for p in frames] == [f"frame_{i:04d}.png" for i in (1, 2, 3)]
    for path in frames:
        Image.open(path).load()  # whole
    from plyfile import PlyData

    plys = sorted((tmp_path / "ply").iterdir())
    assert [p.name for p in plys] == [f"points_{i:04d}.ply" for i in (1, 2, 3)]
    for path in plys:
        PlyData.read(str(path))


@pytest.mark.skipif(not hasattr(os, "getsid"), reason="POSIX sessions")
def test_ffmpeg_does_not_see_the_interrupt(runtime, tmp_path):
    """The encoder runs in its own session, so Ctrl-C reaches the run only."""
    sim = Simulation(scene(), runtime=runtime)
    (sink,) = build_sinks(None, video=tmp_path / "m.mp4")
    sink.check(sim.system, 1, 1)
    sink.open(sim.system, 1, 1)
    try:
        assert os.getsid(sink._process.pid) != os.getsid(0)
    finally:
        sink.close(False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.name != "posix", reason="SIGINT to a child process")
def test_ctrl_c_during_a_run_leaves_no_video_cache_or_temporary(scene_file, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    child = subprocess.Popen(
        [sys.executable, "-m", "particles", "run", str(scene_file), "-n", "1000000", "-q",
         "-o", "frames", "--video", "m.mp4", "--cache", "c.usdc"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "frames" / "frame_0003.png").exists():
            assert child.poll() is None, child.communicate()
            assert time.monotonic() < deadline, "the run did not start"
            time.sleep(0.05)
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert hidden_files(tmp_path) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames", "small.psys"]
    for path in (tmp_path / "frames").glob("frame_*.png"):
        Image.open(path).load()


@pytest.mark.parametrize(("options", "message"), [
    (["--no-png", "-o", "x"], "--no-png and -o"),
    (["--no-png", "--format", "png16"], "--no-png and --format"),
    (["--no-output", "--video", "m.mp4"], "--no-output and --video"),
    (["--no-output", "--cache", "c.usdc"], "--no-output and --cache"),
    (["--cache-format", "ply"], "without a cache"),
    (["--cache", "c.abc"], "cannot tell the cache format"),
    (["--cache", "c", "--cache-format", "usd"], "expected a path ending in .usd"),
    (["--cache", "c.usdc", "--cache-format", "ply"], "expected a folder name"),
    (["--video", "m.avi"], "must end in .mp4 or .webm"),
    (["--video", "same.mp4", "--cache", "same.mp4", "--cache-format", "ply"],
     "two outputs of this run would write the same file"),
])
def test_contradictory_or_unknown_outputs_exit_2(scene_file, tmp_path, monkeypatch, capsys,
                                                options, message):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(scene_file), "-n", "2", "-q", *options]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.psys"]


def test_a_run_with_every_output_off_is_refused_before_simulating(
        scene_file, tmp_path, monkeypatch, capsys, no_simulation):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(scene_file), "-n", "2", "-q", "--no-png"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    for option in ("--no-png", "--video", "--cache", "--energy-log", "--no-output"):
        assert option in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.psys"]


def test_no_output_simulates_only_and_says_so(scene_file, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(scene_file), "-n", "2", "-q", "--no-output"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("2 frames") and "simulated only, nothing written" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.psys"]


def test_cache_format_is_guessed_from_the_path(tmp_path):
    assert cache_format_for("a.usdc").name == "usd"
    assert cache_format_for("a.USDA").name == "usd"
    assert cache_format_for("a.usd").name == "usd"
    assert cache_format_for("cache").name == "ply"
    (tmp_path / "folder.v2").mkdir()
    assert cache_format_for(tmp_path / "folder.v2").name == "ply"
    assert cache_format_for("x.v2", "ply").name == "ply"
    with pytest.raises(SceneError):
        cache_format_for("x.v2")


@pytest.mark.parametrize("fps", [0, -1, float("nan"), float("inf"), True, "24"])
def test_fps_must_be_a_positive_number(fps):
    with pytest.raises(SceneError, match="fps"):
        build_sinks(None, fps=fps)


def test_run_keeps_its_positional_out_and_png_defaults(runtime, tmp_path):
    sim = Simulation(scene(colored=False), runtime=runtime)
    summary = sim.run(2, tmp_path / "f")
    assert summary.out == tmp_path / "f"
    picture = Image.open(tmp_path / "f" / "frame_0002.png")
    assert picture.mode == "L" and picture.size == RESOLUTION
