"""End to end: the ``particles-sim`` command as a user runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import SYSTEMS


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run the CLI in a child process, exactly as a user would (entry point module)."""
    return subprocess.run([sys.executable, "-m", "particles", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300, env=os.environ.copy())


@pytest.fixture(scope="module")
def gravity_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("frames") / "out"
    result = cli("run", str(SYSTEMS / "simple-gravity.psys"), "--frames", "12", "-o", str(out))
    return result, out


def test_run_writes_numbered_png_frames(gravity_run):
    result, out = gravity_run
    assert result.returncode == 0, result.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == [".particles-sim.checkpoint.npz",
                     *(f"frame_{i:04d}.png" for i in range(1, 13))]
    img = Image.open(out / "frame_0012.png")
    assert img.mode == "L" and img.size == (512, 512)
    pixels = np.asarray(img)
    assert pixels.max() > 0, "the emitted particles must show"
    assert (pixels == 0).mean() > 0.5, "most of the sky is dark"


def test_run_prints_one_summary_line(gravity_run):
    result, _ = gravity_run
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    assert "12 frames" in lines[0] and "live particles" in lines[0] and "frames/s" in lines[0]
    assert "481 live particles" in lines[0]  # 1 initial + 2 emitters x 20 x 12 frames


def test_frames_are_deterministic(gravity_run, tmp_path):
    _, first = gravity_run
    again = tmp_path / "again"
    result = cli("run", str(SYSTEMS / "simple-gravity.psys"), "--frames", "12", "-o", str(again),
                 "-q")
    assert result.returncode == 0, result.stderr
    for name in ("frame_0001.png", "frame_0012.png"):
        assert (first / name).read_bytes() == (again / name).read_bytes()


def test_frame_names_are_four_digits_and_widen_only_past_9999():
    """ffmpeg's %04d and Blender's #### read every frame of a long run: frame 7 of a
    12,345-frame run is frame_0007.png, frame 12,345 is frame_12345.png."""
    from particles.frames import frame_name

    assert frame_name(1) == "frame_0001.png"
    assert frame_name(7) == "frame_0007.png"
    assert frame_name(9999) == "frame_9999.png"
    assert frame_name(12345) == "frame_12345.png"


def test_bad_scene_exits_2_with_a_message_and_writes_nothing(tmp_path):
    scene = tmp_path / "broken.psys"
    scene.write_text('{"forces": [{"kernel": "gravity", "falloff": {"min": 5, "max": 1}}]}')
    original = scene.read_bytes()
    out = tmp_path / "out"
    result = cli("run", str(scene), "--frames", "3", "-o", str(out))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "broken.psys" in result.stderr and "forces[0].falloff" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()
    assert scene.read_bytes() == original


def test_missing_scene_exits_2(tmp_path):
    result = cli("run", str(tmp_path / "nope.psys"))
    assert result.returncode == 2 and "nope.psys" in result.stderr
    assert "Traceback" not in result.stderr


def test_usage_errors_exit_2():
    assert cli("run").returncode == 2
    result = cli("run", str(SYSTEMS / "figure-2.psys"), "--frames", "0")
    assert result.returncode == 2 and "Traceback" not in result.stderr


def test_earlier_frames_are_never_overwritten_by_default(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    keep = out / "frame_0002.png"
    keep.write_bytes(b"precious")
    result = cli("run", str(SYSTEMS / "figure-2.psys"), "--frames", "3", "-o", str(out), "-q")
    assert result.returncode == 2 and "--overwrite" in result.stderr
    assert keep.read_bytes() == b"precious"
    assert sorted(p.name for p in out.iterdir()) == ["frame_0002.png"]
    result = cli("run", str(SYSTEMS / "figure-2.psys"), "--frames", "3", "-o", str(out), "-q",
                 "--overwrite")
    assert result.returncode == 0, result.stderr
    assert keep.read_bytes().startswith(b"\x89PNG")


def test_unknown_device_is_a_clear_error():
    result = cli("run", str(SYSTEMS / "figure-2.psys"), "--device", "no-such-device-xyz",
                 "--no-output")
    assert result.returncode == 1
    assert "no-such-device-xyz" in result.stderr and "Traceback" not in result.stderr


def test_plan_command_reports_kernels_and_bytes():
    result = cli("plan", str(SYSTEMS / "two-forces.psys"))
    assert result.returncode == 0, result.stderr
    assert "integrate" in result.stdout and "pair_forces" not in result.stdout
    assert "NORMAL_FALLOFF_POW=2" in result.stdout
    data = json.loads(cli("plan", str(SYSTEMS / "n-body.psys"), "--json").stdout)
    per_step = [lc["kernel"] for lc in data["launches"] if lc["per"] == "substep"]
    assert per_step == ["pair_forces", "integrate"]


def test_devices_lists_the_default():
    result = cli("devices")
    assert result.returncode == 0, result.stderr
    marked = [line for line in result.stdout.splitlines() if line.startswith("* ")]
    assert len(marked) == 1, result.stdout  # exactly one device line carries the mark


def test_scene_too_big_for_the_device_is_refused_before_allocating(tmp_path):
    scene = tmp_path / "huge.psys"
    # A million million: the check must come before the emitter manager's host arrays.
    scene.write_text('{"initialParticles": {"count": 1000000000000}}')
    result = cli("run", str(scene), "--frames", "1", "-o", str(tmp_path / "out"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "huge.psys: initialParticles.count" in result.stderr
    assert "expected at most" in result.stderr
    assert not (tmp_path / "out").exists()


def test_energy_log_is_csv(tmp_path):
    log = tmp_path / "energy.csv"
    result = cli("run", str(SYSTEMS / "orbits.psys"), "--frames", "5", "--no-output", "-q",
                 "--energy-log", str(log))
    assert result.returncode == 0, result.stderr
    rows = [line.split(",") for line in log.read_text().splitlines()]
    assert rows[0] == ["frame", "time", "kinetic", "potential", "total", "Lx", "Ly", "Lz"]
    assert [int(r[0]) for r in rows[1:]] == [0, 1, 2, 3, 4, 5]
    totals = np.array([float(r[4]) for r in rows[1:]])
    assert np.isfinite(totals).all()
    assert np.abs(totals / totals[0] - 1).max() < 1e-3  # Verlet, small steps: near-constant


def test_version():
    from particles import __version__

    result = cli("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"particles-sim {__version__}"


def test_plan_into_a_closed_pipe_ends_quietly():
    """``particles-sim plan X | head -1``: no BrokenPipeError traceback."""
    result = subprocess.run(
        f"{sys.executable} -m particles plan {SYSTEMS / 'n-body.psys'} | head -1",
        shell=True, capture_output=True, text=True, timeout=120)
    assert result.stdout.startswith("scene:")
    assert result.stderr == "", result.stderr


def test_progress_bar_only_on_a_terminal(tmp_path):
    import fcntl
    import pty
    import struct
    import termios

    scene = str(SYSTEMS / "figure-2.psys")
    piped = cli("run", scene, "--frames", "3", "--no-output")
    assert piped.returncode == 0 and piped.stderr == "", piped.stderr
    main, tty = pty.openpty()
    # A terminal of 80 columns (a fresh pty has none, and a bar of no width is not drawn).
    fcntl.ioctl(tty, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen([sys.executable, "-m", "particles", "run", scene, "--frames", "3",
                             "--no-output"], stdout=subprocess.PIPE, stderr=tty)
    os.close(tty)
    shown = b""
    try:
        while True:
            try:
                chunk = os.read(main, 4096)
            except OSError:  # the terminal's other end closed: all is read
                break
            if not chunk:
                break
            shown += chunk
    finally:
        os.close(main)
        proc.wait(timeout=300)
    assert proc.returncode == 0
    assert b"frame" in shown, shown


def test_overwrite_replaces_only_the_names_this_run_writes(tmp_path):
    out = tmp_path / "out"
    scene = str(SYSTEMS / "figure-2.psys")
    assert cli("run", scene, "--frames", "12", "-o", str(out), "-q").returncode == 0
    (out / "notes.txt").write_text("mine")
    # The scene's exposure is "auto", measured over the whole shot: frame 3 of a 5-frame
    # run is a 5-frame run's (the 12-frame run's measured a longer shot).
    five = tmp_path / "five"
    assert cli("run", scene, "--frames", "5", "-o", str(five), "-q").returncode == 0
    earlier = (five / "frame_0003.png").read_bytes()
    (out / "frame_0003.png").write_bytes(b"stale")
    result = cli("run", scene, "--frames", "5", "-o", str(out), "-q", "--overwrite")
    assert result.returncode == 0, result.stderr
    # Frames 1..5 are this run's; 6..12 are no name it writes, so they stay.
    assert sorted(p.name for p in out.iterdir()) == [
        ".particles-sim.checkpoint.npz", *(f"frame_{i:04d}.png" for i in range(1, 13)),
        "notes.txt"]
    assert (out / "frame_0003.png").read_bytes() == earlier
    # The checkpoint is this run's (the earlier run's went with its frames).
    from particles.checkpoint import read

    assert read(out / ".particles-sim.checkpoint.npz", arrays=False).frame == 5


def test_energy_log_of_a_scene_without_potential_creates_nothing(tmp_path):
    log = tmp_path / "logs" / "energy.csv"
    (tmp_path / "logs").mkdir()
    out = tmp_path / "frames"
    result = cli("run", str(SYSTEMS / "sample.psys"), "--frames", "2", "-o", str(out),
                 "--energy-log", str(log))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "boids" in result.stderr and "potential" in result.stderr
    assert not log.exists() and not out.exists()


def test_energy_log_never_replaces_a_file_without_overwrite(tmp_path):
    log = tmp_path / "energy.csv"
    log.write_text("precious")
    args = ("run", str(SYSTEMS / "orbits.psys"), "--frames", "2", "--no-output", "-q",
            "--energy-log", str(log))
    result = cli(*args)
    assert result.returncode == 2 and "--overwrite" in result.stderr
    assert log.read_text() == "precious"
    assert cli(*args, "--overwrite").returncode == 0
    assert log.read_text().startswith("frame,time")
