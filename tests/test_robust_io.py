"""What a run promises when its files misbehave (docs/robustness.md): only regular,
bounded input files are read; outputs are checked before anything is simulated, a
failure while writing stops the run with whole files and no gap; SIGINT and SIGTERM
stop it at a frame boundary; one run at a time writes into a folder; every message is
one bounded paragraph naming the path.

Small scenes and few frames; the tests that need a child process are POSIX only.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from PIL import Image

from particles.checkpoint import CHECKPOINT_NAME
from particles.checkpoint import read as read_checkpoint
from particles.cli import MESSAGE_LIMIT, main
from particles.errors import OutputError, SceneError
from particles.frames import run_frames
from particles.scene import load, loader
from particles.scene.model import Emitter, Integration, Render, System
from particles.simulation import Simulation
from particles.sinks import STATE, FrameOutput
from particles.sinks.atomic import PROBE_PREFIX
from particles.sinks.energy_log import EnergyLogSink
from particles.sinks.lock import LOCK_NAME
from particles.sinks.outputs import build_sinks

posix = pytest.mark.skipif(os.name != "posix", reason="POSIX files and signals")


def scene() -> System:
    return System(emitters=(Emitter(birth_rate=12, initial_velocity=1.5),),
                  integration=Integration("verlet", 0.01),
                  render=Render(resolution=(33, 21), width=1.2, center=(0.0, 0.0)))


@pytest.fixture
def scene_file(tmp_path) -> Path:
    path = tmp_path / "small.psys"
    path.write_text(json.dumps(scene().to_json()))
    return path


def one_paragraph(err: str) -> str:
    """The one line of stderr, checked to be a bounded paragraph without a traceback."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert len(lines[0]) <= MESSAGE_LIMIT + len("particles-sim: "), len(lines[0])
    return lines[0]


def hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*"))


def frame_names(*numbers: int, prefix: str = "frame", ext: str = "png") -> list[str]:
    return [f"{prefix}_{n:04d}.{ext}" for n in numbers]


def in_thread(call, seconds: float = 20):
    """``call()`` in a thread: its result, failing the test if it blocks."""
    box: dict = {}

    def target():
        try:
            box["value"] = call()
        except BaseException as exc:
            box["error"] = exc

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    worker.join(seconds)
    assert not worker.is_alive(), f"{call} blocked"
    if "error" in box:
        raise box["error"]
    return box["value"]


# -- inputs ---------------------------------------------------------------------------


def _special(kind: str, path: Path) -> Path:
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "directory":
        path.mkdir()
    elif kind == "socket":
        server = socket.socket(socket.AF_UNIX)
        server.bind(str(path))
        server.close()
    elif kind == "device":
        return Path("/dev/zero")
    return path


KINDS = ["fifo", "directory", "socket", "device"]


@posix
@pytest.mark.parametrize("kind", KINDS)
def test_a_scene_that_is_not_a_regular_file_is_refused_without_blocking(
        tmp_path, monkeypatch, capsys, kind):
    path = _special(kind, tmp_path / "scene.psys")
    with pytest.raises(SceneError, match="expected a regular file") as info:
        in_thread(lambda: load(path))
    assert str(path) in str(info.value)
    monkeypatch.chdir(tmp_path)
    assert in_thread(lambda: main(["run", str(path), "-n", "1", "-o", "out"])) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert str(path) in line and "expected a regular file" in line
    assert not (tmp_path / "out").exists()


@posix
@pytest.mark.parametrize("kind", KINDS)
def test_a_curve_file_that_is_not_a_regular_file_is_refused(tmp_path, capsys, kind):
    curve = _special(kind, tmp_path / "rate.json")
    path = tmp_path / "scene.psys"
    # A device cannot be made inside the scene's folder without root: /dev/zero is
    # refused for being outside it, before its type is looked at.
    name = str(curve) if kind == "device" else curve.name
    path.write_text(json.dumps({"emitters": [{"birthRate": {"curve": name}}]}))
    assert in_thread(lambda: main(["run", str(path), "-n", "1", "-o",
                                   str(tmp_path / "out")])) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert "emitters[0].birthRate.curve" in line and str(curve.name) in line
    assert ("must be inside the scene's folder" if kind == "device"
            else "expected a regular file") in line
    assert not (tmp_path / "out").exists()


SECRET = "hunter2-do-not-show"


@pytest.fixture
def private(tmp_path) -> Path:
    """A scene folder ``scenes/`` beside a private file, and links from inside it to
    outside; a private text file and a private JSON file inside it too."""
    outside = tmp_path / "private"
    outside.mkdir()
    (outside / "key.json").write_text(json.dumps({"keys": [[0, 1], [1, 2]], "x": SECRET}))
    scenes = tmp_path / "scenes"
    (scenes / "curves").mkdir(parents=True)
    (scenes / "curves" / "ok.json").write_text('{"keys": [[0, 1], [10, 2]]}')
    (scenes / "notes.txt").write_text(SECRET + "\n")
    (scenes / "token.json").write_text(json.dumps({"token": SECRET}))
    (scenes / "list.json").write_text(json.dumps([SECRET]))
    if os.name == "posix":
        (scenes / "curves" / "link.json").symlink_to(outside / "key.json")
        (scenes / "elsewhere").symlink_to(outside)
    return scenes


def _with_curve(scenes: Path, name: str) -> Path:
    path = scenes / "scene.psys"
    path.write_text(json.dumps({"initialParticles": {"count": 4},
                                "forces": [{"kernel": "wind", "strength": {"curve": name}}]}))
    return path


OUTSIDE = ["{private}/key.json", "../private/key.json", "curves/../../private/key.json"]
LINKS = ["curves/link.json", "elsewhere/key.json"]


@pytest.mark.parametrize("name", OUTSIDE + (LINKS if os.name == "posix" else []))
def test_a_curve_file_outside_the_scenes_folder_is_refused(private, capsys, name):
    name = name.format(private=private.parent / "private")
    path = _with_curve(private, name)
    with pytest.raises(SceneError) as info:
        load(path)
    message = str(info.value)
    assert f"{path}: forces[0].strength.curve: a curve file must be inside the scene's " \
           f"folder: got {json.dumps(name)[:20]}" in message
    assert SECRET not in message
    assert main(["run", str(path), "-n", "1", "--no-output"]) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert "forces[0].strength.curve" in line and SECRET not in line


@pytest.mark.parametrize(("name", "words"), [
    ("notes.txt", "notes.txt: (top level): invalid JSON at line 1, column 1"),
    ("token.json", "token.json: token: unknown key: got a string (not shown)"),
    ("list.json", "list.json: (top level): wrong type: got a list (not shown)"),
])
def test_a_curve_files_content_is_never_quoted(private, name, words):
    with pytest.raises(SceneError) as info:
        load(_with_curve(private, name))
    message = str(info.value)
    assert words in message and SECRET not in message, message


def test_curve_files_inside_the_folder_are_read(private):
    assert load(_with_curve(private, "curves/ok.json")).forces[0].strength(5) == 1.5
    assert load(_with_curve(private, "curves/../curves/ok.json")).forces[0].strength(10) == 2


def test_a_scene_without_a_file_reads_curve_files_only_from_a_folder_it_names(private):
    from particles.scene import from_dict, loads

    doc = {"forces": [{"kernel": "wind", "strength": {"curve": "curves/ok.json"}}]}
    with pytest.raises(SceneError, match="needs a scene file to be relative to"):
        from_dict(doc)
    assert from_dict(doc, folder=private).forces[0].strength(0) == 1
    assert loads(json.dumps(doc), folder=private).forces[0].strength(0) == 1
    doc["forces"][0]["strength"]["curve"] = "../private/key.json"
    for build in (lambda: from_dict(doc, folder=private),
                  lambda: loads(json.dumps(doc), folder=private)):
        with pytest.raises(SceneError, match="must be inside the scene's folder"):
            build()


def test_scene_and_curve_files_have_a_size_limit(tmp_path, monkeypatch, capsys):
    assert loader.SCENE_FILE_LIMIT == 256 * 2**20 and loader.CURVE_FILE_LIMIT == 64 * 2**20
    curve = tmp_path / "rate.json"
    curve.write_text(json.dumps({"keys": [[0, 1], [10, 2]]}) + " " * 4000)
    path = tmp_path / "scene.psys"
    path.write_text(json.dumps({"emitters": [{"birthRate": {"curve": "rate.json"}}]}))
    monkeypatch.setattr(loader, "CURVE_FILE_LIMIT", 2 * 2**20)
    load(path)  # within the limits
    monkeypatch.setattr(loader, "CURVE_FILE_LIMIT", 1000)
    with pytest.raises(SceneError, match="over the limit of 0 MiB for a curve file"):
        load(path)
    monkeypatch.setattr(loader, "SCENE_FILE_LIMIT", 20)
    assert main(["run", str(path), "-n", "1", "-o", str(tmp_path / "out")]) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert str(path) in line and "over the limit of 0 MiB for a scene file" in line


def test_the_size_limit_holds_while_reading(tmp_path, monkeypatch):
    """A file that grows between its stat and its read is refused too."""
    path = tmp_path / "scene.psys"
    path.write_text(json.dumps({"seed": 1}) + " " * 5000)
    real = os.stat

    def shrunk(p, *args, **kwargs):
        info = real(p, *args, **kwargs)
        if Path(p) == path:
            fields = list(info)
            fields[6] = 10  # st_size
            return os.stat_result(fields)
        return info

    monkeypatch.setattr(loader, "SCENE_FILE_LIMIT", 100)
    monkeypatch.setattr(loader.os, "stat", shrunk)
    with pytest.raises(SceneError, match="larger than that, over the limit"):
        load(path)


# -- outputs: checked before anything is simulated ------------------------------------


OUTPUTS = {
    "frames": ["-o", "{bad}/frames"],
    "video": ["--no-png", "--video", "{bad}/m.mp4"],
    "usd": ["--no-png", "--cache", "{bad}/c.usdc"],
    "ply": ["--no-png", "--cache", "{bad}/points", "--cache-format", "ply"],
    "energy log": ["--no-output", "--energy-log", "{bad}/e.csv"],
}


@pytest.mark.parametrize("output", list(OUTPUTS))
def test_a_path_under_a_file_is_refused_before_simulating(
        scene_file, tmp_path, monkeypatch, capsys, no_simulation, output):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a-file").write_text("mine")
    options = [o.format(bad="a-file") for o in OUTPUTS[output]]
    energy = ["--energy-log", "e.csv"] if output == "frames" else []
    assert main(["run", str(scene_file), "-n", "2", "-q", *options, *energy]) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert "a-file" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "small.psys"]


@pytest.mark.parametrize("output", list(OUTPUTS))
def test_a_folder_that_refuses_new_files_is_found_before_simulating(
        scene_file, tmp_path, monkeypatch, capsys, no_simulation, output):
    """What os.access does not see (a read-only mount; root ignores permissions): the
    probe file the check creates is refused."""
    import particles.sinks.atomic as atomic

    monkeypatch.chdir(tmp_path)
    (tmp_path / "ro").mkdir()
    real = atomic.tempfile.mkstemp

    def read_only(*args, **kwargs):
        if kwargs.get("prefix") == PROBE_PREFIX:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        return real(*args, **kwargs)

    monkeypatch.setattr(atomic.tempfile, "mkstemp", read_only)
    options = [o.format(bad="ro") for o in OUTPUTS[output]]
    assert main(["run", str(scene_file), "-n", "2", "-q", *options]) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert "ro/" in line and "Read-only file system" in line
    assert list((tmp_path / "ro").iterdir()) == []


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_a_read_only_folder_is_refused_before_simulating(scene_file, tmp_path, capsys,
                                                         no_simulation):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert main(["run", str(scene_file), "-n", "2", "-q", "-o", str(folder)]) == 2
    finally:
        folder.chmod(0o755)
    assert str(folder) in one_paragraph(capsys.readouterr().err)


def test_a_frame_path_that_is_a_folder_is_found_before_simulating(
        scene_file, tmp_path, capsys, no_simulation):
    out = tmp_path / "out"
    (out / "frame_0002.png").mkdir(parents=True)
    assert main(["run", str(scene_file), "-n", "3", "-q", "-o", str(out), "--overwrite"]) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert "frame_0002.png" in line and "not a regular file" in line
    assert [p.name for p in out.iterdir()] == ["frame_0002.png"]


@pytest.mark.parametrize("frames", ["3", "8"])
def test_an_energy_log_among_the_frames_is_a_clash(scene_file, tmp_path, capsys,
                                                   no_simulation, frames):
    out = tmp_path / "out"
    args = ["run", str(scene_file), "-n", frames, "-q", "-o", str(out),
            "--energy-log", str(out / "frame_0005.png")]
    assert main(args) == 2
    assert "two outputs of this run would write the same file" in one_paragraph(
        capsys.readouterr().err)
    assert not out.exists()


def test_an_existing_or_special_energy_log_is_never_replaced(scene_file, tmp_path, capsys,
                                                             no_simulation):
    log = tmp_path / "e.csv"
    log.write_text("precious")
    args = ["run", str(scene_file), "-n", "2", "-q", "--no-output", "--energy-log"]
    assert main([*args, str(log)]) == 2
    assert "--overwrite" in one_paragraph(capsys.readouterr().err)
    assert log.read_text() == "precious"
    if os.path.exists("/dev/full"):  # a device is no log file, with --overwrite or not
        assert main([*args, "/dev/full", "--overwrite"]) == 2
        assert "/dev/full" in one_paragraph(capsys.readouterr().err)


def test_the_energy_log_is_written_whole(scene_file, tmp_path, monkeypatch):
    """Rows go to a temporary file renamed into place at the end; never a half log."""
    monkeypatch.chdir(tmp_path)
    seen = []
    real_write = EnergyLogSink.write

    def write(self, out):
        real_write(self, out)
        seen.append((self.path.exists(), sorted(p.name for p in tmp_path.glob(".e.*"))))

    monkeypatch.setattr(EnergyLogSink, "write", write)
    assert main(["run", str(scene_file), "-n", "3", "-q", "--no-output", "--energy-log",
                 "e.csv"]) == 0
    assert all(not exists and len(temps) == 1 for exists, temps in seen), seen
    assert len((tmp_path / "e.csv").read_text().splitlines()) == 5
    assert hidden(tmp_path) == []


# -- outputs: failures while writing --------------------------------------------------


def _full_disk(monkeypatch, module: str, name: str, slow: float = 0.0) -> None:
    """Make ``module``'s atomic writes fail with ENOSPC for the file called ``name``,
    after writing part of it (and, ``slow``, after a while: later frames finish first)."""
    import importlib

    target = importlib.import_module(module)
    real = target.write_atomic

    def write_atomic(path, write, **kwargs):
        if Path(path).name != name:
            return real(path, write, **kwargs)

        def half(f):
            f.write(b"\x89PNG half a frame")
            time.sleep(slow)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        return real(path, half, **kwargs)

    monkeypatch.setattr(target, "write_atomic", write_atomic)


@pytest.mark.parametrize("slow", [0.0, 0.5])
def test_a_full_disk_stops_the_run_leaving_a_sequence_without_a_gap(
        scene_file, tmp_path, monkeypatch, capsys, slow):
    _full_disk(monkeypatch, "particles.sinks.png", "frame_0004.png", slow)
    out = tmp_path / "out"
    assert main(["run", str(scene_file), "-n", "12", "-q", "-o", str(out)]) == 1
    line = one_paragraph(capsys.readouterr().err)
    assert str(out / "frame_0004.png") in line and "No space left on device" in line
    assert "frames 1..3 are in" in line
    # Beside them, frame 0's checkpoint: the run can be resumed.
    assert sorted(p.name for p in out.iterdir()) == [CHECKPOINT_NAME, *frame_names(1, 2, 3)]
    assert read_checkpoint(out / CHECKPOINT_NAME, arrays=False).frame == 0
    for path in out.glob("frame_*"):
        Image.open(path).load()


def test_a_full_disk_stops_a_ply_cache_too(scene_file, tmp_path, monkeypatch, capsys):
    _full_disk(monkeypatch, "particles.sinks.ply", "points_0003.ply", 0.3)
    cache = tmp_path / "points"
    assert main(["run", str(scene_file), "-n", "10", "-q", "--no-png", "--cache",
                 str(cache)]) == 1
    line = one_paragraph(capsys.readouterr().err)
    assert "points_0003.ply" in line and "No space left on device" in line
    assert sorted(p.name for p in cache.iterdir()) == [
        CHECKPOINT_NAME, *frame_names(1, 2, prefix="points", ext="ply")]


def test_a_full_disk_under_the_energy_log_leaves_no_log(scene_file, tmp_path, monkeypatch,
                                                       capsys):
    class Full:
        def __init__(self, file):
            self.file, self.rows = file, 0

        def write(self, text):
            self.rows += 1
            if self.rows == 4:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return self.file.write(text)

        def flush(self):
            self.file.flush()

        def close(self):
            self.file.close()

    real_open = EnergyLogSink.open

    def open_full(self, sim, first, last):
        real_open(self, sim, first, last)
        self._file = Full(self._file)

    monkeypatch.setattr(EnergyLogSink, "open", open_full)
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(scene_file), "-n", "6", "-q", "-o", "out", "--energy-log",
                 "e.csv"]) == 1
    line = one_paragraph(capsys.readouterr().err)
    assert "e.csv: cannot write the energy log: No space left on device" in line
    assert not (tmp_path / "e.csv").exists()
    assert hidden(tmp_path) == [CHECKPOINT_NAME]  # frame 0's (its rows are in it), no temporary


def test_any_os_error_while_writing_is_one_paragraph(scene_file, tmp_path, monkeypatch,
                                                    capsys):
    import particles.sinks.png as png

    def failing(path, image, **kwargs):
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(png, "write_png", failing)
    out = tmp_path / "out"
    assert main(["run", str(scene_file), "-n", "4", "-q", "-o", str(out)]) == 1
    line = one_paragraph(capsys.readouterr().err)
    assert "frame_0001.png: cannot write the frames: Input/output error (EIO)" in line
    assert [p.name for p in out.iterdir()] == [CHECKPOINT_NAME]  # frame 0's, no frame


def test_a_frame_that_appears_during_the_run_is_not_replaced(runtime, tmp_path):
    out = tmp_path / "out"

    class Intruder:
        needs, wants_initial = frozenset({STATE}), False

        def check(self, sim, first, last): pass
        def paths(self): return ()
        def claims(self, path): return False
        def open(self, sim, first, last): pass
        def close(self, completed): pass
        def summary(self): return ""

        def write(self, out_: FrameOutput) -> None:
            if out_.frame == 2:
                (out / "frame_0003.png").write_bytes(b"theirs")

    sim = Simulation(scene(), runtime=runtime)
    with pytest.raises(OutputError, match=r"frame_0003\.png: was created by something else"):
        run_frames(sim, 6, [*build_sinks(out), Intruder()])
    assert (out / "frame_0003.png").read_bytes() == b"theirs"
    assert sorted(p.name for p in out.iterdir()) == frame_names(1, 2, 3)


def test_overwrite_leaves_only_this_runs_frames_even_when_it_stops(
        scene_file, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    assert main(["run", str(scene_file), "-n", "8", "-q", "-o", str(out)]) == 0
    _full_disk(monkeypatch, "particles.sinks.png", "frame_0004.png")
    assert main(["run", str(scene_file), "-n", "8", "-q", "-o", str(out),
                 "--overwrite"]) == 1
    capsys.readouterr()
    # This run's checkpoint of frame 0, not the earlier run's (of frame 8).
    assert sorted(p.name for p in out.iterdir()) == [CHECKPOINT_NAME, *frame_names(1, 2, 3)]
    assert read_checkpoint(out / CHECKPOINT_NAME, arrays=False).frame == 0


# -- signals --------------------------------------------------------------------------


def _start(scene_file: Path, *options: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "particles", "run", str(scene_file),
                             "-q", *options], cwd=scene_file.parent, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for(child: subprocess.Popen, ready, what: str, seconds: float = 120) -> None:
    deadline = time.monotonic() + seconds
    while not ready():
        assert child.poll() is None, child.communicate()
        assert time.monotonic() < deadline, f"no {what}"
        time.sleep(0.01)


def _finish(child: subprocess.Popen) -> str:
    try:
        return child.communicate(timeout=60)[1]
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


@posix
@pytest.mark.parametrize(("name", "code"), [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_signal_stops_the_run_at_a_frame_boundary(scene_file, tmp_path, name, code):
    out = tmp_path / "out"
    child = _start(scene_file, "-n", "400", "-o", "out", "--energy-log", "e.csv")
    try:
        _wait_for(child, (out / "frame_0003.png").exists, "frames")
        child.send_signal(getattr(signal, name))
    finally:
        err = _finish(child)
    assert child.returncode == code, err
    line = one_paragraph(err)
    prefix = "particles-sim: interrupted at frame "
    assert line.startswith(prefix), line
    n = int(line[len(prefix):].split(";")[0])
    assert f"; frames 1..{n} written to out; energy log of frames 0..{n} in e.csv" in line
    assert 3 <= n < 400
    assert sorted(p.name for p in out.iterdir()) == [CHECKPOINT_NAME,
                                                     *frame_names(*range(1, n + 1))]
    for path in out.glob("frame_*.png"):
        Image.open(path).load()
    assert read_checkpoint(out / CHECKPOINT_NAME, arrays=False).frame == n  # at the stop
    rows = (tmp_path / "e.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(n + 1))
    assert hidden(tmp_path) == [CHECKPOINT_NAME]


def _catches_sigterm(pid: int) -> bool:
    """Whether the process has installed its SIGTERM handler (the CLI's first step)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = next(int(line.split()[1], 16) for line in status.splitlines()
                if line.startswith("SigCgt:"))
    return bool(mask >> (signal.SIGTERM - 1) & 1)


def test_the_signal_handlers_come_before_numpy_and_opencl():
    """The CLI installs its handlers importing only the standard library and the
    package's light modules (particles.stopping), so the window in which a signal gets
    Python's own traceback is the interpreter's start-up, not NumPy's and pyopencl's
    imports (measured: handlers at about 40 ms, against 270 ms before)."""
    code = ("import sys, particles.cli as cli; cli._catch_signals(); "
            "print(sorted(m for m in ('numpy', 'pyopencl', 'jsonschema', 'particles.frames') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]", out


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="Linux /proc")
@pytest.mark.parametrize(("name", "code"), [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_while_the_run_sets_up_is_one_line(scene_file, tmp_path, name, code):
    """Ctrl-C as soon as the command starts (arguments, imports, the scene, the device,
    the compiler): exit code, one line, no traceback, nothing written."""
    child = _start(scene_file, "-n", "400", "-o", "out")
    try:
        _wait_for(child, lambda: _catches_sigterm(child.pid), "signal handler", 60)
        child.send_signal(getattr(signal, name))
    finally:
        err = _finish(child)
    assert child.returncode == code, err
    assert one_paragraph(err).startswith("particles-sim: interrupted")
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []


@posix
def test_a_later_run_removes_what_a_killed_run_left(scene_file, tmp_path):
    out = tmp_path / "out"
    child = _start(scene_file, "-n", "100000", "-o", "out")
    try:
        _wait_for(child, (out / "frame_0003.png").exists, "frames")
        child.kill()
    finally:
        _finish(child)
    # What SIGKILL can leave: half-written frames, the lock file (no longer held).
    stale = [".frame_0002.png.abcd1234.tmp", ".frame_0009.x1y2z3w4.tmp.png",
             f"{PROBE_PREFIX}q1w2e3r4"]
    # Not this run's temporary files: kept results, others' files, another format's.
    keep = [".frame_0002.png.abcd1234.kept", ".notes", ".frame_0002.png.tmp",
            ".frame_0009.x1y2z3w4.tmp.exr"]
    for name in stale + keep:
        (out / name).write_bytes(b"partial")
        os.utime(out / name, (time.time() - 60, time.time() - 60))
    (out / LOCK_NAME).touch()
    result = subprocess.run([sys.executable, "-m", "particles", "run", str(scene_file), "-q",
                             "-n", "2", "-o", "out", "--overwrite"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    names = sorted(p.name for p in out.iterdir())
    # The killed run's frames past this run's last are no names this run writes: kept.
    theirs = [n for n in names if n.startswith("frame_") and n not in frame_names(1, 2)]
    assert theirs == frame_names(*range(3, 3 + len(theirs))) and len(theirs) >= 1
    assert sorted(set(names) - set(theirs)) == sorted([*frame_names(1, 2), *keep,
                                                       CHECKPOINT_NAME])


def test_stale_temporaries_of_a_video_are_removed_only_where_the_run_is_alone(
        scene_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    old = time.time() - 60
    for name in (".e.abcd1234.tmp.csv", ".other.abcd1234.tmp.csv"):
        (tmp_path / name).write_text("1,2\n")
        os.utime(tmp_path / name, (old, old))
    assert main(["run", str(scene_file), "-n", "2", "-q", "--no-output", "--energy-log",
                 "e.csv"]) == 0
    assert hidden(tmp_path) == [".other.abcd1234.tmp.csv"]  # not this run's file


# -- one run per folder ---------------------------------------------------------------


def _hold(folder: Path, how: int = fcntl.LOCK_EX):
    folder.mkdir(parents=True, exist_ok=True)
    f = open(folder / LOCK_NAME, "w")
    fcntl.flock(f, how | fcntl.LOCK_NB)
    return f


@posix
def test_a_second_run_into_a_folder_is_refused_before_touching_it(scene_file, tmp_path,
                                                                  capsys):
    out = tmp_path / "out"
    assert main(["run", str(scene_file), "-n", "3", "-q", "-o", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert LOCK_NAME not in before  # removed by the run that held it
    with _hold(out):
        code = main(["run", str(scene_file), "-n", "2", "-q", "-o", str(out), "--overwrite"])
    assert code == 2
    line = one_paragraph(capsys.readouterr().err)
    assert str(out.resolve()) in line and "another particles-sim run" in line
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.name != LOCK_NAME}
    assert after == before


@posix
def test_runs_may_share_a_folder_for_single_files_but_not_with_frames(scene_file, tmp_path,
                                                                      capsys):
    shared = tmp_path / "shots"
    with _hold(shared, fcntl.LOCK_SH):  # another run writing a video there
        assert main(["run", str(scene_file), "-n", "2", "-q", "--no-output",
                     "--energy-log", str(shared / "e.csv")]) == 0
        assert main(["run", str(scene_file), "-n", "2", "-q", "-o", str(shared)]) == 2
        assert "another particles-sim run" in capsys.readouterr().err
    assert sorted(p.name for p in shared.iterdir()) == [LOCK_NAME, "e.csv"]
    with _hold(shared):  # another run writing frames there
        assert main(["run", str(scene_file), "-n", "2", "-q", "--no-output",
                     "--energy-log", str(shared / "f.csv")]) == 2
    assert "another particles-sim run" in capsys.readouterr().err
    assert not (shared / "f.csv").exists()


@posix
def test_a_run_that_is_refused_a_lock_removes_the_folders_it_made(runtime, tmp_path):
    taken = tmp_path / "taken"
    sim = Simulation(scene(), runtime=runtime)
    with _hold(taken):
        with pytest.raises(SceneError, match="another particles-sim run"):
            run_frames(sim, 2, build_sinks(tmp_path / "new" / "frames",
                                           energy_log=taken / "e.csv"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
    assert sim.frame == 0


# -- messages -------------------------------------------------------------------------


def test_long_paths_and_messages_are_bounded(scene_file, tmp_path, monkeypatch, capsys):
    from particles.errors import DeviceError

    (tmp_path / "a-file").write_text("")
    deep = tmp_path / "a-file" / "/".join(["x" * 200] * 10)
    assert main(["run", str(scene_file), "-n", "1", "-q", "-o", str(deep)]) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert "..." in line and len(line) < 600

    def unwell(self, *args, **kwargs):
        raise DeviceError("the device said:\n" + "a long complaint\n" * 2000)

    monkeypatch.setattr(Simulation, "__init__", unwell)
    assert main(["run", str(scene_file), "-n", "1", "-q", "-o", str(tmp_path / "o")]) == 1
    line = one_paragraph(capsys.readouterr().err)
    assert "characters left out" in line


# -- writers from Python ----------------------------------------------------------------


SPECIAL = ["/dev/full", "/dev/null"]


@posix
@pytest.mark.parametrize("target", SPECIAL)
def test_save_checkpoint_refuses_a_device_as_the_command_line_does(runtime, target):
    """As root, renaming the checkpoint over /dev/full replaced the device by a zip."""
    if not os.path.exists(target):
        pytest.skip(f"no {target}")
    before = os.stat(target)
    sim = Simulation(scene(), runtime=runtime)
    sim.step(1)
    with pytest.raises(SceneError, match="not a regular file"):
        sim.save_checkpoint(target)
    after = os.stat(target)
    assert (after.st_ino, after.st_mode, after.st_rdev) == (before.st_ino, before.st_mode,
                                                           before.st_rdev)


@posix
def test_every_atomic_writer_refuses_what_is_not_a_regular_file(tmp_path):
    import numpy as np

    from particles.sinks.atomic import atomic_path, publish, write_atomic
    from particles.sinks.png import write_png

    fifo = tmp_path / "pipe.png"
    os.mkfifo(fifo)
    folder = tmp_path / "folder.png"
    folder.mkdir()
    image = np.zeros((4, 4), np.float32)
    for target in (fifo, folder, *(Path(p) for p in SPECIAL if os.path.exists(p))):
        calls = [lambda t=target: write_atomic(t, lambda f: f.write(b"x")),
                 lambda t=target: write_png(t, image)]
        for call in calls:
            with pytest.raises(SceneError, match=r"folder|not a regular file"):
                call()
        with pytest.raises(SceneError), atomic_path(target):
            pass
        tmp = tmp_path / "t.tmp"
        tmp.write_bytes(b"x")
        with pytest.raises(SceneError):
            publish(tmp, target)
    assert fifo.exists() and folder.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.png", "pipe.png", "t.tmp"]


# -- paths the system cannot name; what a refused run leaves ----------------------------


LONG = {"a path over PATH_MAX": "/".join(["d" * 200] * 25),
        "a name over NAME_MAX": "n" * 300,
        "a name whose temporary names are over NAME_MAX": "m" * 250}


FILE_OPTIONS = ["--energy-log {}.csv", "--video {}.mp4", "--checkpoint {}.npz",
                "--cache {}.usdc"]


# A folder's own name has no temporary names: only the first two lengths apply to -o.
@pytest.mark.parametrize(("option", "long"), [
    *(("-o {}", long) for long in list(LONG)[:2]),
    *((option, long) for option in FILE_OPTIONS for long in LONG)])
def test_a_path_the_system_cannot_name_is_refused_before_anything(
        scene_file, tmp_path, monkeypatch, capsys, no_simulation, option, long):
    monkeypatch.chdir(tmp_path)
    flag, value = option.split()
    path = f"new/{value.format(LONG[long])}"
    others = {"-o": [], "--checkpoint": ["-o", "out"],
              "--energy-log": ["--no-output"], "--video": ["--no-png"],
              "--cache": ["--no-png"]}[flag]
    assert main(["run", str(scene_file), "-n", "1", "-q", *others, flag, path]) == 2
    line = one_paragraph(capsys.readouterr().err)
    assert "PATH_MAX" in line or "NAME_MAX" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.psys"]


def test_a_run_refused_after_it_made_its_folders_removes_them(runtime, tmp_path):
    class Refusing:
        needs, wants_initial = frozenset({STATE}), False

        def check(self, sim, first, last): pass
        def paths(self): return ()
        def claims(self, path): return False
        def close(self, completed): pass
        def summary(self): return ""
        def write(self, out): pass

        def open(self, sim, first, last):
            raise SceneError("refused while opening")

    sim = Simulation(scene(), runtime=runtime)
    sinks = [*build_sinks(tmp_path / "a" / "b" / "frames",
                          energy_log=tmp_path / "logs" / "e.csv"), Refusing()]
    with pytest.raises(SceneError, match="refused while opening"):
        run_frames(sim, 2, sinks)
    assert list(tmp_path.iterdir()) == [] and sim.frame == 0


# -- control characters in paths -------------------------------------------------------


NASTY = "evil\x1b[2J\x1b]0;owned\x07\nline\r\x9b31m"
ESCAPED = "evil\\x1b[2J\\x1b]0;owned\\x07\\nline\\r\\x9b31m"


@posix
def test_paths_in_messages_have_their_control_characters_escaped(tmp_path, monkeypatch,
                                                                 capsys):
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / f"{NASTY}.psys"
    bad.write_text("{nope")
    assert main(["run", str(bad), "-n", "1", "--no-output"]) == 2
    err = capsys.readouterr().err
    assert ESCAPED in err and not any(c in err[:-1] for c in "\x1b\x07\r\n\x9b"), repr(err)
    # An output's path, refused and written: stderr and the summary line on stdout.
    good = tmp_path / "small.psys"
    good.write_text(json.dumps(scene().to_json()))
    out = tmp_path / NASTY
    out.mkdir()
    (out / "frame_0001.png").write_text("theirs")
    assert main(["run", str(good), "-n", "1", "-q", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert ESCAPED in err and not any(c in err[:-1] for c in "\x1b\x07\r\n\x9b"), repr(err)
    assert main(["run", str(good), "-n", "1", "-q", "-o", str(out / "more")]) == 0
    printed = capsys.readouterr().out
    assert ESCAPED in printed and not any(c in printed[:-1] for c in "\x1b\x07\r\n\x9b")


def test_the_one_helper_escapes_every_control_character():
    from particles.messages import printable, shown

    assert printable("a\tb\x00c\x7fd\u2028é") == "a\\tb\\x00c\\x7fd\\u2028é"
    assert shown("x" * 100 + "\n" + "y" * 100).count("\\n") <= 1
    assert "\n" not in shown("x" * 100 + "\n" + "y" * 100)


def test_overwrite_removes_only_the_exact_names_of_this_runs_sequence(scene_file, tmp_path,
                                                                      capsys):
    out = tmp_path / "out"
    out.mkdir()
    theirs = ["frame_00005.png", "frame_99999.png", "frame_0004.PNG", "frame_5.png",
              "points_0001.ply", "frame_0001.png.bak"]
    for name in theirs:
        (out / name).write_text("theirs")
    (out / "frame_0002.png").write_text("an earlier run's")
    # Without --overwrite only a name this run writes is taken (frame_00005.png is not).
    once = ["run", str(scene_file), "-q", "-o", str(out), "--checkpoint-every", "0"]
    assert main([*once, "-n", "1"]) == 0
    assert main([*once, "-n", "3"]) == 2
    assert "already holds frame_0001.png" in one_paragraph(capsys.readouterr().err)
    (out / "frame_0001.png").unlink()
    assert main(["run", str(scene_file), "-n", "3", "-q", "-o", str(out), "--overwrite"]) == 0
    assert all((out / name).read_text() == "theirs" for name in theirs)
    assert (out / "frame_0002.png").read_bytes().startswith(b"\x89PNG")
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [".particles-sim.checkpoint.npz", *theirs, *frame_names(1, 2, 3)])


# -- the last resort --------------------------------------------------------------------


@pytest.mark.parametrize("error", [ZeroDivisionError("division by zero"), MemoryError(),
                                   RecursionError("maximum recursion depth exceeded"),
                                   KeyError("x")])
def test_any_other_exception_is_one_paragraph_with_exit_1(scene_file, monkeypatch, capsys,
                                                          error):
    def fail(self, *args, **kwargs):
        raise error

    monkeypatch.setattr(Simulation, "__init__", fail)
    assert main(["run", str(scene_file), "-n", "1", "--no-output"]) == 1
    line = one_paragraph(capsys.readouterr().err)
    assert line.startswith("particles-sim: error: unexpected error")
    assert type(error).__name__ in line and "particles-sim --version" in line


def test_the_last_resort_leaves_interrupts_alone(scene_file, monkeypatch, capsys):
    from particles.errors import Interrupted

    def stop(self, *args, **kwargs):
        raise Interrupted(signal.SIGTERM)

    monkeypatch.setattr(Simulation, "__init__", stop)
    assert main(["run", str(scene_file), "-n", "1", "--no-output"]) == 143
    assert "unexpected" not in capsys.readouterr().err
