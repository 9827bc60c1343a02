"""Forged checkpoints (docs/robustness.md): the identity of a checkpoint is public, so
every one is forged here with the right identity (the real writer on a tiny scene, then
its metadata or arrays edited and rewritten with ``checkpoint.write_arrays``). Each must
be a CheckpointError, exit 2 from the command line in one paragraph, never a traceback,
and a zip bomb must be refused from its headers, without inflating it.

Also the order of a resume and the folder's lock (a resume racing an --overwrite on one
folder cannot leave it mixing two runs) and a run killed before its first checkpoint of
the every-10 kind (frame 0's is there), resumed to the bytes of an uninterrupted run.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from particles import checkpoint as checkpoints
from particles.checkpoint import CHECKPOINT_NAME
from particles.cli import main
from particles.errors import CheckpointError, SceneError
from particles.scene import from_dict
from particles.simulation import Simulation
from particles.sinks.lock import FolderLocks

FRAMES = 6
DOC = {"seed": 3, "initialParticles": {"count": 20},
       "emitters": [{"birthRate": 6, "initialVelocity": 0.3, "lifetime": 2,
                     "bursts": [{"frame": 2, "count": 40}],
                     "particle": {"x": 0.5, "y": 0.5, "z": 0.5}}],
       "forces": [{"kernel": "gravity", "strength": 0.05,
                   "particle": {"x": 0.5, "y": 0.5, "z": 0.5}}],
       "render": {"resolution": [32, 24]}}


def frames_of(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir()) if p.name.startswith("frame_")}


def unpacked(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(path, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    return json.loads(arrays.pop("meta").tobytes()), arrays


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[Path, bytes]:
    """A finished run's folder and its checkpoint's bytes (frame FRAMES, slots freed
    and dying: lifetimes of 2 frames)."""
    out = tmp_path_factory.mktemp("written") / "out"
    Simulation(from_dict(DOC)).run(FRAMES, out=out, checkpoint_every=3)
    arrays = unpacked(out / CHECKPOINT_NAME)[1]
    assert len(arrays["slots/free"]) and len(arrays["slots/dying"])
    return out, (out / CHECKPOINT_NAME).read_bytes()


@pytest.fixture
def forged(written, tmp_path) -> Callable[..., Path]:
    """forge(edit): a copy of the run's folder whose checkpoint ``edit(meta, arrays)``
    changed; the folder is returned."""
    source, data = written

    def forge(edit: Callable[[dict, dict], None]) -> Path:
        out = tmp_path / "out"
        out.mkdir()
        for p in source.iterdir():
            (out / p.name).write_bytes(p.read_bytes())
        (out / CHECKPOINT_NAME).write_bytes(data)
        meta, arrays = unpacked(out / CHECKPOINT_NAME)
        edit(meta, arrays)
        checkpoints.write_arrays(out / CHECKPOINT_NAME, meta, arrays)
        return out

    return forge


def _set(key, value):
    def edit(meta, arrays):
        meta[key] = value
    return edit


def _array(name, change):
    def edit(meta, arrays):
        arrays[name] = change(arrays[name].copy(), meta)
    return edit


def _at(index, value):
    def change(a, meta):
        a[index] = value
        return a
    return change


FORGERIES = {
    "free slot -5": (_array("slots/free", lambda a, m: np.array([-5])), "free slot"),
    "free slot past count": (_array("slots/free", lambda a, m: np.array([m["count"]])),
                             "free slot"),
    "free slot twice": (_array("slots/free", lambda a, m: np.array([a[0], a[0]])),
                        "listed twice"),
    "dying slot past count": (_array("slots/dying", lambda a, m: np.array(
        [[4, m["count"] + 3]])), "dying slot"),
    "dying slot -1": (_array("slots/dying", lambda a, m: np.array([[4, -1]])), "dying slot"),
    "frame -5": (_set("frame", -5), "'frame'"),
    "frame true": (_set("frame", True), "'frame'"),
    "frame 1.5": (_set("frame", 1.5), "'frame'"),
    "time nan": (_set("time", float("nan")), "'time'"),
    "dt inf": (_set("dt", float("inf")), "'dt'"),
    "dt 0": (_set("dt", 0.0), "'dt'"),
    "dt_prev negative": (_set("dt_prev", -0.01), "'dt_prev'"),
    "timestep text": (_set("timestep", "0.01"), "'timestep'"),
    "step -1": (_set("step_index", -1), "'step_index'"),
    "last text": (_set("last", "12"), "'last'"),
    "last before frame": (_set("last", 2), "'last'"),
    "last 2**40": (_set("last", 2**40), "'last'"),
    "accumulator 1e12": (_array("emitters/accumulated", _at(0, 1e12)), "birth phase"),
    "accumulator -3": (_array("emitters/accumulated", _at(0, -3.0)), "birth phase"),
    "accumulator nan": (_array("emitters/accumulated", _at(0, np.nan)), "birth phase"),
    "count past slot capacity": (lambda m, a: m.update(count=m["slot_capacity"] + 1),
                                 "'count'"),
    "slot capacity past capacity": (lambda m, a: m.update(slot_capacity=m["capacity"] + 1),
                                    "'slot_capacity'"),
    "capacity 2**40": (_set("capacity", 2**40), "'capacity'"),
    "emitter 7": (_array("slots/slot_emitter", _at(0, 7)), "emitter"),
    "emitter -2": (_array("slots/slot_emitter", _at(0, -2)), "emitter"),
    "id past next_id": (_array("slots/slot_id", lambda a, m: a + m["next_id"]), "id"),
    "next_id -1": (_set("next_id", -1), "'next_id'"),
    "grow_events -1": (_set("grow_events", -1), "'grow_events'"),
    "death -7": (_array("slots/slot_death", _at(0, -7)), "death frame"),
    "healthy frame ahead": (lambda m, a: m.update(healthy_frame=m["frame"] + 1),
                            "'healthy_frame'"),
    "stream of another generator": (lambda m, a: m["streams"][0].update(
        bit_generator="MT19937"), "random stream"),
    "stream state text": (lambda m, a: m["streams"][0].update(state="x"), "random stream"),
    "streams missing": (_set("streams", []), "random streams"),
    "position nan": (_array("state/particle_pos", _at(0, np.nan)), "particle_pos"),
    "position as float64": (_array("state/particle_pos", lambda a, m: a.astype(np.float64)),
                            "particle_pos"),
    "unknown member": (lambda m, a: a.update(extra=np.zeros(3)), "'extra'"),
    "member missing": (lambda m, a: a.pop("slots/free"), "slots/free"),
    "version 1": (_set("version", 1), "written by an older particles"),
    "other outputs": (_set("writes", ["frames exr"]), "outputs frames exr"),
    "outputs not a table": (_set("outputs", [1]), "'outputs'"),
}


@pytest.mark.parametrize("name", list(FORGERIES))
def test_a_forged_checkpoint_is_refused(forged, name, capsys):
    edit, message = FORGERIES[name]
    out = forged(edit)
    before = frames_of(out)
    with pytest.raises(CheckpointError, match=CHECKPOINT_NAME) as caught:
        Simulation(from_dict(DOC)).run(10, out=out, resume=True)
    assert message in str(caught.value)
    scene = out.parent / "scene.psys"
    scene.write_text(json.dumps(DOC))
    code = main(["run", str(scene), "-o", str(out), "--resume", "-q", "-n", "10"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert message in err
    assert frames_of(out) == before  # nothing written from it


def test_validate_is_a_pure_function_of_what_it_is_given(written):
    out, _ = written
    sim = Simulation(from_dict(DOC))
    facts = checkpoints.facts_of(sim)
    meta, arrays = unpacked(out / CHECKPOINT_NAME)
    checkpoints.validate(meta, arrays, facts)  # the real one passes
    with pytest.raises(ValueError, match="free slot"):
        checkpoints.validate(meta, {**arrays, "slots/free": np.array([-5])}, facts)


def test_restore_checks_a_checkpoint_read_elsewhere(written):
    """A Checkpoint object handed to restore_checkpoint is checked too."""
    out, _ = written
    sim = Simulation(from_dict(DOC))
    saved = checkpoints.read(out / CHECKPOINT_NAME, checkpoints.facts_of(sim))
    saved.arrays["slots/free"] = np.array([-5])
    with pytest.raises(CheckpointError, match="free slot"):
        sim.restore_checkpoint(saved)


def test_a_forged_output_state_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    Simulation(from_dict(DOC)).run(4, out=out, energy_log=tmp_path / "e.csv",
                                   checkpoint_every=2)
    meta, arrays = unpacked(out / CHECKPOINT_NAME)
    meta["outputs"]["energy_log"]["rows"] = ["not,a,row", 7]
    checkpoints.write_arrays(out / CHECKPOINT_NAME, meta, arrays)
    scene = tmp_path / "scene.psys"
    scene.write_text(json.dumps(DOC))
    code = main(["run", str(scene), "-o", str(out), "--energy-log", str(tmp_path / "e.csv"),
                 "--resume", "-q", "-n", "8"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and "'energy_log'" in err, err


# -- sizes, before anything is inflated --------------------------------------------------


def _refusal(path: Path) -> tuple[str, int]:
    """The refusal of the checkpoint at ``path`` and the most memory it took."""
    facts = checkpoints.facts_of(Simulation(from_dict(DOC)))
    tracemalloc.start()
    try:
        with pytest.raises(CheckpointError, match=CHECKPOINT_NAME) as caught:
            checkpoints.read(path, facts)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return str(caught.value), peak


def test_a_zip_bomb_is_refused_from_its_headers(forged):
    """A deflated member of 256 MB of zeros (256 kB on disk) is refused before a byte
    of it is inflated."""
    out = forged(lambda meta, arrays: arrays.pop("state/particle_pos"))
    path = out / CHECKPOINT_NAME
    size = 256 << 20
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as archive:
        info = zipfile.ZipInfo("state/particle_pos.npy")
        info.compress_type = zipfile.ZIP_DEFLATED
        with archive.open(info, "w", force_zip64=True) as f:
            chunk = bytes(1 << 20)
            for _ in range(size >> 20):
                f.write(chunk)
    assert path.stat().st_size < size // 100
    start = time.perf_counter()
    message, peak = _refusal(path)
    assert time.perf_counter() - start < 5
    assert peak < size // 100, peak
    assert "compressed" in message


def test_a_member_larger_than_its_metadata_allows_is_refused_unread(forged):
    """Stored (as a checkpoint's are), 64 MB where the metadata allows a few kB."""
    def bigger(meta, arrays):
        arrays["state/particle_pos"] = np.zeros((4 << 20, 4), np.float32)

    message, peak = _refusal(forged(bigger) / CHECKPOINT_NAME)
    assert peak < 1 << 20, peak
    assert "more than the" in message and "particle_pos" in message


def _with_member(path: Path, name: str, data: bytes) -> None:
    """Rewrite the zip at ``path`` with member ``name`` holding ``data`` (stored, its
    CRC right: only the ``.npy`` inside is forged)."""
    with zipfile.ZipFile(path) as archive:
        members = {i.filename: archive.read(i) for i in archive.infolist()}
    members[name] = data
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as archive:
        for member, content in members.items():
            archive.writestr(member, content)


def _npy(shape: tuple[int, ...], data: bytes) -> bytes:
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": "<f4", "fortran_order": False, "shape": shape})
    return buffer.getvalue() + data  # the header, its magic included, then the data


@pytest.mark.parametrize(("shape", "message"), [
    ((2**40, 4), "not the float32 array its metadata says"),
    (None, "says it holds more data than it does")])
def test_a_header_claiming_more_than_there_is_is_refused_unread(forged, shape, message):
    """A ``.npy`` header may claim any shape: nothing is allocated from it unchecked."""
    path = forged(lambda meta, arrays: None) / CHECKPOINT_NAME
    n = unpacked(path)[0]["count"]
    _with_member(path, "state/particle_pos.npy", _npy(shape or (n, 4), bytes(16)))
    found, peak = _refusal(path)
    assert message in found and peak < 1 << 20, found


# -- identity: outputs, scene digest -----------------------------------------------------


def test_resume_in_another_format_is_refused(written, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    for p in written[0].iterdir():
        (out / p.name).write_bytes(p.read_bytes())
    scene = tmp_path / "scene.psys"
    scene.write_text(json.dumps(DOC))
    before = frames_of(out)
    for options in (["--format", "png16"], ["--energy-log", str(tmp_path / "e.csv")]):
        code = main(["run", str(scene), "-o", str(out), "--resume", "-q", "-n", "10",
                     *options])
        err = capsys.readouterr().err
        assert code == 2 and "outputs frames png8" in err and "Traceback" not in err, err
    assert frames_of(out) == before


def test_the_scene_digest_is_of_canonical_json():
    a = from_dict(DOC)
    b = from_dict(json.loads(json.dumps(DOC).replace("0.05", "5e-2")))
    c = from_dict({**DOC, "seed": 4})
    assert checkpoints.scene_digest(a) == checkpoints.scene_digest(b)
    assert checkpoints.scene_digest(a) != checkpoints.scene_digest(c)
    text = checkpoints.canonical_scene(a)
    assert json.loads(text) and "pickle" not in text and text == checkpoints.canonical_scene(b)


# -- the folder lock ---------------------------------------------------------------------


def _killed_after(doc: dict, frames: int, out: Path, monkeypatch, last: int) -> None:
    """A run of ``doc`` into ``out`` that dies after frame ``frames``, its checkpoint at
    ``last`` (no later one written)."""
    real = checkpoints.Checkpointer._write

    def write(self, meta, arrays):
        if meta["frame"] <= last:
            real(self, meta, arrays)

    with monkeypatch.context() as m:
        m.setattr(checkpoints.Checkpointer, "_write", write)
        Simulation(from_dict(doc)).run(frames, out=out, checkpoint_every=last)


def test_an_overwrite_between_a_resumes_look_and_its_lock_cannot_mix_runs(
        tmp_path, monkeypatch):
    """The resume looked at run A's checkpoint; then a run of another seed (B) with
    --overwrite ran whole in the folder; then the resume takes the lock: it reads the
    checkpoint again, finds B's and is refused, so the folder is B's alone."""
    other = {**DOC, "seed": 9}
    Simulation(from_dict(other)).run(FRAMES, out=tmp_path / "b")
    out = tmp_path / "out"
    _killed_after(DOC, 4, out, monkeypatch, 3)
    real = FolderLocks.acquire
    raced = []

    def acquire(self, wanted):
        if not raced:
            raced.append(True)
            Simulation(from_dict(other)).run(FRAMES, out=out, overwrite=True)
        return real(self, wanted)

    monkeypatch.setattr(FolderLocks, "acquire", acquire)
    with pytest.raises(CheckpointError, match="the checkpoint is of a run with the scene"):
        Simulation(from_dict(DOC)).run(FRAMES, out=out, resume=True)
    assert raced and frames_of(out) == frames_of(tmp_path / "b")


def test_an_overwrite_while_a_resume_holds_the_folder_is_refused(tmp_path, monkeypatch):
    """The other order: the resume holds the lock, so the overwrite is refused, and the
    folder ends as run A's, whole."""
    Simulation(from_dict(DOC)).run(FRAMES, out=tmp_path / "a")
    out = tmp_path / "out"
    _killed_after(DOC, 4, out, monkeypatch, 3)
    real = checkpoints.Checkpointer.restore_into
    refused = []

    def restore_into(self, sim, sinks):
        real(self, sim, sinks)
        with pytest.raises(SceneError, match="is writing into this folder"):
            Simulation(from_dict({**DOC, "seed": 9})).run(FRAMES, out=out, overwrite=True)
        refused.append(True)

    monkeypatch.setattr(checkpoints.Checkpointer, "restore_into", restore_into)
    Simulation(from_dict(DOC)).run(FRAMES, out=out, resume=True)
    assert refused and frames_of(out) == frames_of(tmp_path / "a")


# -- a run killed before its first checkpoint ----------------------------------------------


def test_a_run_that_fails_before_frame_10_resumes_from_frame_0(tmp_path, monkeypatch):
    from particles.sinks.sequence import NumberedFilesSink

    Simulation(from_dict(DOC)).run(12, out=tmp_path / "whole")
    real = NumberedFilesSink.write

    def write(self, out):
        if out.frame == 4:
            raise RuntimeError("the disk went away")
        real(self, out)

    with monkeypatch.context() as m:
        m.setattr(NumberedFilesSink, "write", write)
        with pytest.raises(RuntimeError):
            Simulation(from_dict(DOC)).run(12, out=tmp_path / "out")
    assert checkpoints.read(tmp_path / "out" / CHECKPOINT_NAME, arrays=False).frame == 0
    summary = Simulation(from_dict(DOC)).run(12, out=tmp_path / "out", resume=True)
    assert summary.frames == 12
    assert frames_of(tmp_path / "out") == frames_of(tmp_path / "whole")


SLOW_RUN = """
import sys, time
from particles.sinks.sequence import NumberedFilesSink
real = NumberedFilesSink.write
def write(self, out):
    real(self, out)
    time.sleep(0.3)  # slow enough to be killed between frame 3 and frame 10
NumberedFilesSink.write = write
from particles.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
def test_a_run_sigkilled_before_frame_10_resumes_exactly(tmp_path):
    scene = tmp_path / "scene.psys"
    scene.write_text(json.dumps(DOC))
    assert main(["run", str(scene), "-n", "14", "-o", str(tmp_path / "whole"), "-q"]) == 0
    script = tmp_path / "slow.py"
    script.write_text(SLOW_RUN)
    out = tmp_path / "out"
    child = subprocess.Popen([sys.executable, str(script), "run", str(scene), "-q", "-n",
                              "14", "-o", str(out)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "frame_0003.png").exists():
            assert child.poll() is None, child.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.01)
        child.send_signal(signal.SIGKILL)
        child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    assert checkpoints.read(out / CHECKPOINT_NAME, arrays=False).frame == 0
    assert not (out / "frame_0010.png").exists()
    assert main(["run", str(scene), "-n", "14", "-o", str(out), "--resume", "-q"]) == 0
    assert frames_of(out) == frames_of(tmp_path / "whole")
