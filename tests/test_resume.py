"""Checkpoints and ``run --resume`` (docs/robustness.md): a run stopped anywhere (at a
clean stop, or killed after its last checkpoint) and resumed ends with the same bytes
in every frame as a run never stopped; a checkpoint of another scene, seed, device or
version, a damaged one, or an output that cannot be resumed is refused at once.

The round trips compare whole frame files (and energy logs) byte for byte with an
uninterrupted run of the same scene on the same device; the scenes are the shipped ones
shrunk (few particles, a small image), keeping every force, emitter, collider, camera
and look, with each integrator family (position Verlet, leapfrog's reused pair forces,
rk4's stages).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from particles import checkpoint as checkpoints
from particles.checkpoint import CHECKPOINT_NAME, Checkpointer
from particles.cli import main
from particles.engine.build import plan_frame
from particles.errors import CheckpointError, OutputError, SceneError
from particles.plan import CHECKPOINT
from particles.resources import systems_dir
from particles.scene import from_dict, load
from particles.simulation import Simulation
from particles.state import ATTRIBUTES, HOST_BYTES_PER_CHECKPOINT_SLOT, persistent_attributes

posix = pytest.mark.skipif(os.name != "posix", reason="POSIX signals")

FRAMES = 12
#: Where the "killed" runs stop: after frame KILLED, their last checkpoint at frame 5.
EVERY, KILLED = 5, 8


def shrunk(name: str, kernel: str | None = None, particles: int = 300) -> dict:
    doc = json.loads((systems_dir() / name).read_text())
    initial = doc.get("initialParticles", {})
    if "count" in initial:
        initial["count"] = min(int(initial["count"]), particles)
    if "particles" in initial:
        initial["particles"] = initial["particles"][:particles]
    doc.setdefault("render", {})["resolution"] = [64, 48]
    if kernel is not None:
        doc.setdefault("integration", {})["kernel"] = kernel
    return doc


def frames_of(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir()) if p.name.startswith("frame_")}


def run_killed_after(system, frames: int, out: Path, monkeypatch, *,
                     folder_is_cache: bool = False, **kw) -> None:
    """A run of FRAMES frames that dies after frame ``frames`` with its last checkpoint
    at the last multiple of EVERY (the checkpoints after it, and the one at the end,
    never made); ``out`` is its frame folder (or, ``folder_is_cache``, its PLY cache's).
    It runs ``frames`` frames, its pre-roll that of the FRAMES-frame shot (an exposure
    "auto" is measured over the whole shot)."""
    real = Checkpointer._write
    last = frames - frames % EVERY

    def write(self, meta, arrays):
        if meta["frame"] <= last:
            real(self, meta, arrays)

    with monkeypatch.context() as m:
        m.setattr(Checkpointer, "_write", write)
        where = {"out": None, "cache": out} if folder_is_cache else {"out": out}
        sim = Simulation(system)
        sim.shot_length = FRAMES
        sim.choose_view()
        sim.run(frames, checkpoint_every=EVERY, **where, **kw)
    assert checkpoints.read(out / CHECKPOINT_NAME, arrays=False).frame == last


CASES = [("fountain.psys", None), ("fountain.psys", "rk4"), ("flock.psys", None),
         ("n-body.psys", "leapfrog"), ("smoke.psys", None), ("pulse.psys", None),
         ("swirl.psys", None), ("sweep.psys", "leapfrog"), ("two-forces.psys", "rk4"),
         ("orbits.psys", None), ("streams.psys", None)]


@pytest.mark.parametrize(("name", "kernel"), CASES)
def test_a_killed_run_resumed_writes_the_same_frames(tmp_path, monkeypatch, name, kernel):
    system = from_dict(shrunk(name, kernel))
    Simulation(system).run(FRAMES, out=tmp_path / "whole")
    run_killed_after(system, KILLED, tmp_path / "resumed", monkeypatch)
    summary = Simulation(system).run(FRAMES, out=tmp_path / "resumed", resume=True,
                                     checkpoint_every=EVERY)
    assert summary.frames == FRAMES - (KILLED - KILLED % EVERY)
    whole, resumed = frames_of(tmp_path / "whole"), frames_of(tmp_path / "resumed")
    assert len(whole) == FRAMES
    assert resumed == whole


def kill_scene() -> dict:
    """Emitters whose particles a kill collider takes (slots freed from the device and
    reused), with lifetimes, a burst, noise and a colour by age: the host's bookkeeping
    in every form."""
    doc = shrunk("fountain.psys")
    doc["colliders"] = [{"shape": "plane", "point": [0, -0.05, 0], "normal": [0, 1, 0],
                         "action": "kill"}]
    doc["emitters"][0]["bursts"] = [{"frame": 3, "count": 40}]
    return doc


def test_a_kill_collider_scene_resumes_exactly(tmp_path, monkeypatch):
    system = from_dict(kill_scene())
    whole = Simulation(system)
    whole.run(FRAMES, out=tmp_path / "whole")
    assert whole.emitters.slots._free or whole.emitters.slots._dying  # reuse happened
    run_killed_after(system, KILLED, tmp_path / "resumed", monkeypatch)
    resumed = Simulation(system)
    resumed.run(FRAMES, out=tmp_path / "resumed", resume=True)
    assert frames_of(tmp_path / "resumed") == frames_of(tmp_path / "whole")
    np.testing.assert_array_equal(resumed.ids, whole.ids)
    np.testing.assert_array_equal(resumed.positions, whole.positions)


def test_the_comparison_sees_a_stream_left_unrestored(tmp_path, monkeypatch):
    """The round trip is sensitive: a resumed run whose emitter stream is one draw off
    writes other frames."""
    system = from_dict(shrunk("fountain.psys"))
    Simulation(system).run(FRAMES, out=tmp_path / "whole")
    run_killed_after(system, KILLED, tmp_path / "resumed", monkeypatch)
    real = checkpoints.restore

    def restore_then_draw(sim, saved):
        real(sim, saved)
        sim.emitters.streams[0].random()

    monkeypatch.setattr(checkpoints, "restore", restore_then_draw)
    Simulation(system).run(FRAMES, out=tmp_path / "resumed", resume=True)
    assert frames_of(tmp_path / "resumed") != frames_of(tmp_path / "whole")


def test_restore_puts_back_every_piece_of_state(tmp_path):
    """The state a checkpoint restores equals the one saved, piece by piece."""
    system = from_dict(kill_scene())
    sim = Simulation(system)
    sim.step(8)
    sim.timestep = sim.timestep * 0.5  # dt and dt_prev now differ
    sim.save_checkpoint(tmp_path / "c.npz")
    other = Simulation(system)
    other.restore_checkpoint(tmp_path / "c.npz")
    for attr in ("frame", "time", "timestep", "count"):
        assert getattr(other, attr) == getattr(sim, attr), attr
    for attr in ("pairs_current", "healthy_frame"):
        assert getattr(other.state, attr) == getattr(sim.state, attr), attr
    assert other.state.clock == sim.state.clock
    assert other.dt == sim.dt and other.dt_prev == sim.dt_prev and sim.dt != sim.dt_prev
    assert other.state.capacity == sim.state.capacity
    for name in other.state.buffers.attributes:
        if other.state.buffers.attributes[name].persistent:
            np.testing.assert_array_equal(other.state.download(name),
                                          sim.state.download(name), err_msg=name)
    a, b = sim.emitters.slots, other.emitters.slots
    for field in a.ARRAYS:
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    # The file's host bytes per slot are the allocator's arrays (the plan counts them).
    assert HOST_BYTES_PER_CHECKPOINT_SLOT == sum(getattr(a, f).itemsize for f in a.ARRAYS)
    assert (a._free, a._dying, a.next_id) == (b._free, b._dying, b.next_id)
    assert [s.bit_generator.state for s in sim.emitters.streams] == [
        s.bit_generator.state for s in other.emitters.streams]
    np.testing.assert_array_equal(sim.emitters._accumulated, other.emitters._accumulated)
    sim.step(3)
    other.step(3)
    np.testing.assert_array_equal(other.positions, sim.positions)


def test_scratch_attributes_are_not_saved_and_the_rest_are():
    """The registry decides what a checkpoint holds: every attribute but rk4's stages
    and the kill list, which a step fills before it reads them."""
    scratch = {a.name for a in ATTRIBUTES if not a.persistent}
    assert scratch == {"particle_stage_pos", "particle_stage_vel", "particle_rk_dx",
                       "particle_rk_dv", "particle_kill_list"}
    system = from_dict({**kill_scene(), "integration": {"kernel": "rk4", "timestep": 0.01}})
    names = {a.name for a in persistent_attributes(system)}
    assert not names & scratch and {"particle_pos", "particle_vel", "particle_mass"} <= names


def test_a_stopped_run_keeps_an_energy_log_that_resumes_exactly(tmp_path, monkeypatch):
    doc = {"seed": 4, "initialParticles": {"count": 50},
           "emitters": [{"birthRate": 3, "initialVelocity": 0.4, "lifetime": 6}],
           "forces": [{"kernel": "gravity", "strength": 0.05,
                       "particle": {"x": 0.5, "y": 0.5, "z": 0.5}}],
           "render": {"resolution": [32, 32]}}
    system = from_dict(doc)
    Simulation(system).run(FRAMES, out=tmp_path / "a", energy_log=tmp_path / "a.csv")
    # Killed: the log never reached its path (its rows are in the checkpoint).
    run_killed_after(system, KILLED, tmp_path / "b", monkeypatch, energy_log=tmp_path / "b.csv")
    (tmp_path / "b.csv").unlink()
    Simulation(system).run(FRAMES, out=tmp_path / "b", energy_log=tmp_path / "b.csv",
                           resume=True)
    assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "a.csv").read_bytes()
    assert frames_of(tmp_path / "b") == frames_of(tmp_path / "a")


def test_a_finished_run_extends_to_more_frames(tmp_path):
    system = from_dict(shrunk("fountain.psys"))
    Simulation(system).run(FRAMES, out=tmp_path / "whole")
    Simulation(system).run(7, out=tmp_path / "grown")
    done = Simulation(system).run(7, out=tmp_path / "grown", resume=True)
    assert done.frames == 0 and "nothing to do" in done.line()
    Simulation(system).run(FRAMES, out=tmp_path / "grown", resume=True)
    assert frames_of(tmp_path / "grown") == frames_of(tmp_path / "whole")


# -- refusals --------------------------------------------------------------------------


@pytest.fixture
def saved(tmp_path) -> tuple[dict, Path]:
    doc = shrunk("fountain.psys")
    Simulation(from_dict(doc)).run(6, out=tmp_path / "out", checkpoint_every=3)
    return doc, tmp_path / "out"


def test_a_checkpoint_of_another_seed_scene_device_or_version_is_refused(saved, monkeypatch):
    doc, out = saved
    with pytest.raises(CheckpointError, match="seed 7, and this run's is 8"):
        Simulation(from_dict(doc), seed=8).run(10, out=out, resume=True)
    changed = json.loads(json.dumps(doc))
    changed["emitters"][0]["birthRate"] = 151
    with pytest.raises(CheckpointError, match=r"the scene .* has changed"):
        Simulation(from_dict(changed)).run(10, out=out, resume=True)
    monkeypatch.setattr(Simulation, "device_name", property(lambda self: "Another GPU"))
    with pytest.raises(CheckpointError, match=r"device .*Another GPU"):
        Simulation(from_dict(doc)).run(10, out=out, resume=True)
    monkeypatch.undo()
    monkeypatch.setattr("particles.version.__version__", "9.9")
    with pytest.raises(CheckpointError, match="particles version"):
        Simulation(from_dict(doc)).run(10, out=out, resume=True)
    # Nothing was touched by the refusals.
    assert len(frames_of(out)) == 6


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "not ours", "folder"])
def test_a_damaged_checkpoint_is_refused_with_one_paragraph(saved, damage, capsys):
    doc, out = saved
    path = out / CHECKPOINT_NAME
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "not ours":
        np.savez(path, meta=np.frombuffer(b'{"format": "other"}', np.uint8))
    else:
        path.unlink()
        path.mkdir()
    scene = out.parent / "scene.psys"
    scene.write_text(json.dumps(doc))
    code = main(["run", str(scene), "-o", str(out), "--resume", "-q"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert CHECKPOINT_NAME in err


def test_the_cli_refuses_what_resume_cannot_do(saved, tmp_path, capsys):
    doc, out = saved
    scene = tmp_path / "scene.psys"
    scene.write_text(json.dumps(doc))
    cases = {
        ("--overwrite",): "--resume and --overwrite contradict",
        ("--video", str(tmp_path / "v.mp4")): "cannot continue the video",
        ("-n", "4"): "past the 4 frames asked for",
    }
    for options, message in cases.items():
        code = main(["run", str(scene), "-o", str(out), "--resume", "-q", *options])
        err = capsys.readouterr().err
        assert code == 2 and message in err, err
    code = main(["run", str(scene), "-o", str(tmp_path / "new"), "--resume", "-q"])
    assert code == 2 and "there is no checkpoint" in capsys.readouterr().err
    # Without --resume, an earlier run's checkpoint is not silently replaced.
    code = main(["run", str(scene), "-o", str(out), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "Pass --resume to continue that run" in err, err
    assert not (tmp_path / "new").exists()


def test_overwrite_starts_again_and_zero_writes_no_checkpoint(saved, tmp_path):
    doc, out = saved
    first = checkpoints.read(out / CHECKPOINT_NAME, arrays=False).meta
    earlier = frames_of(out)
    Simulation(from_dict(doc)).run(4, out=out, overwrite=True, checkpoint_every=0)
    assert not (out / CHECKPOINT_NAME).exists()  # the earlier run's went: it started again
    # Frames 1..4 are this run's; 5 and 6 are no names it writes, so they are left.
    assert sorted(frames_of(out)) == sorted(earlier)
    assert {n: frames_of(out)[n] for n in ("frame_0005.png", "frame_0006.png")} == {
        n: earlier[n] for n in ("frame_0005.png", "frame_0006.png")}
    Simulation(from_dict(doc)).run(4, out=out, overwrite=True)
    assert checkpoints.read(out / CHECKPOINT_NAME, arrays=False).frame == 4 != first["frame"]


def test_a_checkpoint_that_cannot_be_written_stops_the_run_and_keeps_the_last(
        saved, tmp_path, monkeypatch):
    doc, _ = saved

    def full(path, meta, arrays):
        if meta["frame"] > 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, meta, arrays)

    real = checkpoints.write_arrays
    monkeypatch.setattr(checkpoints, "write_arrays", full)
    with pytest.raises(OutputError, match=r"cannot write the checkpoint: No space left on "
                                          r"device \(ENOSPC\). The checkpoint of frame 3"):
        Simulation(from_dict(doc)).run(10, out=tmp_path / "full", checkpoint_every=3)
    assert checkpoints.read(tmp_path / "full" / CHECKPOINT_NAME, arrays=False).frame == 3
    assert not [p for p in (tmp_path / "full").iterdir() if ".tmp" in p.name]


def test_plan_shows_what_a_checkpoint_copies(tmp_path):
    system = load(systems_dir() / "two-forces.psys")
    plan = plan_frame(system)
    (transfer,) = [t for t in plan.transfers if t.per == CHECKPOINT]
    assert transfer.bytes == system.initial_particles.total * 36  # pos, prev, mass
    assert "every 10 frames" in transfer.what and "36 B per slot" in transfer.what
    assert "per checkpoint" in plan.describe()


def test_api_misuse(saved):
    doc, out = saved
    sim = Simulation(from_dict(doc))
    sim.step(1)
    with pytest.raises(ValueError, match="new Simulation"):
        sim.run(10, out=out, resume=True)
    with pytest.raises(ValueError, match="checkpoint_every"):
        Simulation(from_dict(doc)).run(3, out=out / "x", checkpoint_every=-1)
    with pytest.raises(SceneError, match="writes no frame folder"):
        Simulation(from_dict(doc)).run(3, out=None, resume=True)
    with pytest.raises(TypeError):
        Simulation(from_dict(doc)).run(3, out=out, resume="yes")


# -- the command line, killed and stopped for real ---------------------------------------


def _start(scene: Path, *options: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "particles", "run", str(scene), "-q",
                             *options], cwd=scene.parent, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for(child: subprocess.Popen, ready, seconds: float = 120) -> None:
    deadline = time.monotonic() + seconds
    while not ready():
        assert child.poll() is None, child.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)


def _checkpoint_frame(path: Path) -> int:
    try:
        return checkpoints.read(path, arrays=False).frame
    except CheckpointError:
        return -1


@posix
@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM"])
def test_the_cli_resumes_a_killed_or_stopped_run(tmp_path, how):
    doc = shrunk("fountain.psys")
    scene = tmp_path / "scene.psys"
    scene.write_text(json.dumps(doc))
    frames = 150
    assert main(["run", str(scene), "-n", str(frames), "-o", str(tmp_path / "whole"),
                 "-q"]) == 0
    whole = frames_of(tmp_path / "whole")
    out = tmp_path / "out"
    child = _start(scene, "-n", str(frames), "-o", "out", "--checkpoint-every", "5")
    try:
        _wait_for(child, lambda: _checkpoint_frame(out / CHECKPOINT_NAME) >= 10
                  and (out / "frame_0013.png").exists())
        child.send_signal(getattr(signal, how))
        err = child.communicate(timeout=60)[1]
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    if how == "SIGTERM":
        assert child.returncode == 143, err
        assert "(--resume continues)" in err and CHECKPOINT_NAME in err
        n = int(err.split("interrupted at frame ")[1].split(";")[0])
        assert _checkpoint_frame(out / CHECKPOINT_NAME) == n  # saved at the stop itself
    else:
        assert child.returncode == -signal.SIGKILL
    assert len(frames_of(out)) < frames
    done = subprocess.run([sys.executable, "-m", "particles", "run", str(scene), "-q",
                           "-o", "out", "--resume"], cwd=tmp_path, capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr
    assert frames_of(out) == whole
    assert not [p.name for p in out.iterdir() if p.name.startswith(".") and ".tmp" in p.name]


def test_a_ply_cache_alone_keeps_the_checkpoint_and_resumes(tmp_path, monkeypatch):
    pytest.importorskip("plyfile")
    system = from_dict(shrunk("fountain.psys"))
    Simulation(system).run(FRAMES, out=None, cache=tmp_path / "whole", cache_format="ply")
    run_killed_after(system, KILLED, tmp_path / "resumed", monkeypatch, cache_format="ply",
                     folder_is_cache=True)
    Simulation(system).run(FRAMES, out=None, cache=tmp_path / "resumed", cache_format="ply",
                           resume=True)

    def points(folder):
        return {p.name: p.read_bytes() for p in sorted(folder.glob("points_*.ply"))}

    assert len(points(tmp_path / "whole")) >= FRAMES
    assert points(tmp_path / "resumed") == points(tmp_path / "whole")


def test_a_resumed_run_removes_the_temporary_checkpoint_a_killed_run_left(saved, tmp_path):
    doc, out = saved
    stale = out / f".{CHECKPOINT_NAME}.abcd1234.tmp"
    stale.write_bytes(b"half a checkpoint")
    old = time.time() - 60
    os.utime(stale, (old, old))
    Simulation(from_dict(doc)).run(8, out=out, resume=True)
    assert not stale.exists()
    assert checkpoints.read(out / CHECKPOINT_NAME, arrays=False).frame == 8


def test_a_run_without_folders_checkpoints_where_told(tmp_path, monkeypatch, capsys):
    """--no-output with an energy log keeps no checkpoint unless --checkpoint names one;
    with it, a killed run resumes to the same log."""
    doc = {"seed": 2, "initialParticles": {"count": 40},
           "forces": [{"kernel": "gravity", "strength": 0.05,
                       "particle": {"x": 0.5, "y": 0.5, "z": 0.5}}]}
    system = from_dict(doc)
    Simulation(system).run(FRAMES, out=None, energy_log=tmp_path / "a.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]  # no checkpoint
    saved = tmp_path / "state" / "run.npz"
    real = Checkpointer._write

    def write(self, meta, arrays):
        if meta["frame"] <= EVERY:
            real(self, meta, arrays)

    with monkeypatch.context() as m:
        m.setattr(Checkpointer, "_write", write)
        Simulation(system).run(KILLED, out=None, energy_log=tmp_path / "b.csv",
                               checkpoint=saved, checkpoint_every=EVERY)
    (tmp_path / "b.csv").unlink()  # killed: the log never reached its path
    scene = tmp_path / "scene.psys"
    scene.write_text(json.dumps(doc))
    assert main(["run", str(scene), "--no-output", "--energy-log", str(tmp_path / "b.csv"),
                 "--checkpoint", str(saved), "--resume", "-n", str(FRAMES), "-q"]) == 0, \
        capsys.readouterr().err
    assert "resumed from frame 5" in capsys.readouterr().out
    assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "a.csv").read_bytes()
