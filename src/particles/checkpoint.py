"""Checkpoints: the whole state of a run at a frame boundary, to resume it from.

A checkpoint holds everything the frames after it depend on, so that a run resumed from
it writes the same bytes as one that was never stopped (same scene, seed, device and
package version):

- the device state of every slot in use, the attributes that carry over from step to
  step (:func:`particles.state.persistent_attributes`; rk4's stages and the kill list
  are scratch a step fills first), at the capacity the run had (the neighbour grid's
  table size follows it);
- the host's bookkeeping: each slot's death frame, id, birth time and emitter, the free
  and dying heaps in their order, the next id, the growth count;
- every emitter's random stream (its bit generator's state) and birth phase;
- the clock: frame, simulated time, step index, the current and previous timestep,
  whether the pairwise forces match the positions (leapfrog's reuse), the last frame
  found healthy;
- what a resumable output needs of the frames before it (the energy log's rows).

A checkpoint is one ``.npz`` file (NumPy's zip of arrays, read without pickle), its
metadata a JSON document inside it, written atomically (:func:`~particles.sinks.atomic.
write_atomic`: a temporary file flushed to disk and renamed), so a run killed while
writing one leaves the previous one. Resuming checks that the checkpoint was written by
this package version for this scene (a digest of the scene as loaded), seed and device,
and refuses it, naming what differs, otherwise.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
import zipfile
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from particles.errors import CheckpointError, SceneError
from particles.sinks.atomic import (
    OneFile,
    _unlink_quietly,
    check_destination,
    check_writable_folder,
    output_error,
    reason,
    shown,
    write_atomic,
)

if TYPE_CHECKING:
    from particles.scene.model import System
    from particles.simulation import Simulation

#: The checkpoint file of a run, in its frame folder (or PLY cache folder).
CHECKPOINT_NAME = ".particles-sim.checkpoint.npz"
#: Frames between checkpoints of a run, unless ``--checkpoint-every`` says otherwise.
DEFAULT_EVERY = 10
#: What the metadata's ``format`` says, and the layout's version.
FORMAT = "particles-sim checkpoint"
VERSION = 1
#: Host bytes a checkpoint stores per slot of capacity: the slot allocator's arrays
#: (particles.emitters.SlotAllocator.ARRAYS: death, id, birth time, emitter).
HOST_BYTES_PER_SLOT = 24


def scene_digest(system: System) -> str:
    """A digest of the scene as loaded (every value, curves and initial particles
    included; not where the file was read from)."""
    data = pickle.dumps(dataclasses.replace(system, source=None), protocol=4)
    return hashlib.sha256(data).hexdigest()


def device_bytes_per_slot(system: System) -> int:
    """Device bytes a checkpoint copies back per slot in use."""
    from particles.state import persistent_attributes

    real_bytes = system.integration.real_bytes
    return sum(a.item_bytes(real_bytes) for a in persistent_attributes(system))


def identity(sim: Simulation) -> dict[str, Any]:
    """What a checkpoint must agree on with the simulation resuming it."""
    from particles import __version__

    return {"package": __version__, "scene": sim.scene_digest, "seed": int(sim.seed),
            "device": sim.device_name}


# -- capture and restore ---------------------------------------------------------------


def capture(sim: Simulation, outputs: dict[str, Any] | None = None, last: int | None = None
            ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and arrays of ``sim``'s state now (at a frame boundary); ``last``: the
    last frame of the run that saves it (what ``--resume`` continues to)."""
    state = sim.state
    slots = state.slots
    n = slots.count
    arrays: dict[str, np.ndarray] = {}
    for name, attribute in state.buffers.attributes.items():
        if attribute.persistent:
            arrays[f"state/{name}"] = state.buffers.download(name, n)
    cap = slots.capacity
    for name in slots.ARRAYS:
        arrays[f"slots/{name}"] = getattr(slots, name)[:cap].copy()
    arrays["slots/free"] = np.asarray(slots._free, dtype=np.int64)
    arrays["slots/dying"] = np.asarray(slots._dying, dtype=np.int64).reshape(-1, 2)
    arrays["emitters/accumulated"] = state.emitters._accumulated.copy()
    meta = {
        "format": FORMAT, "version": VERSION, **identity(sim),
        "scene_name": str(sim.scene_source or "<scene>"),
        **state.clock.to_meta(),
        "pairs_current": bool(state.pairs_current),
        "healthy_frame": state.healthy_frame,
        "capacity": int(state.capacity), "count": int(n),
        "slot_capacity": int(cap), "grow_events": int(slots.grow_events),
        "next_id": int(slots.next_id),
        "streams": [stream.bit_generator.state for stream in state.emitters.streams],
        "outputs": outputs or {},
        "last": last,
    }
    return meta, arrays


def restore(sim: Simulation, checkpoint: Checkpoint) -> None:
    """Put ``checkpoint``'s state into ``sim`` (built for the same scene, seed and
    device; :meth:`Checkpoint.verify` first)."""
    from particles.state import ParticleState

    meta = checkpoint.meta
    state = sim.state
    slots = state.slots
    n, cap, capacity = meta["count"], meta["slot_capacity"], meta["capacity"]
    sim.preflight_memory(capacity)
    slots.capacity = cap
    slots.count = n
    slots.grow_events = meta["grow_events"]
    slots.next_id = meta["next_id"]
    for name in slots.ARRAYS:
        dtype = getattr(slots, name).dtype
        setattr(slots, name, checkpoint.array(f"slots/{name}", dtype, (cap,)))
    slots._free = [int(v) for v in checkpoint.array("slots/free", np.int64)]
    slots._dying = [(int(d), int(s)) for d, s in checkpoint.array("slots/dying", np.int64)]
    accumulated = checkpoint.array("emitters/accumulated", np.float64,
                                   (len(state.emitters.emitters),))
    state.emitters._accumulated = accumulated
    if len(meta["streams"]) != len(state.emitters.streams):
        raise checkpoint.damaged("its emitters' random streams do not match the scene's")
    for stream, saved in zip(state.emitters.streams, meta["streams"], strict=True):
        try:
            stream.bit_generator.state = saved
        except (TypeError, ValueError, KeyError) as exc:
            raise checkpoint.damaged(f"an emitter's random stream cannot be restored ({exc})"
                                     ) from None
    # The fresh simulation's buffers go before the saved ones come.
    old, state.buffers = state.buffers, None
    del old
    runtime = sim.runtime
    buffers = ParticleState(runtime.context, runtime.queue, sim.system, capacity)
    for name, attribute in buffers.attributes.items():
        if not attribute.persistent:
            continue
        width = (n, attribute.width) if attribute.width > 1 else (n,)
        data = checkpoint.array(f"state/{name}", attribute.dtype(buffers.real), width)
        if n:
            buffers.upload(name, data)
    runtime.queue.finish()
    state.buffers = buffers
    state.clock.restore(meta)
    state.pairs_current = bool(meta["pairs_current"])
    state.healthy_frame = meta["healthy_frame"]
    state.broken = None


# -- the file ----------------------------------------------------------------------------


@dataclass
class Checkpoint:
    """A checkpoint read from ``path``: its metadata, and its arrays by name."""

    path: Path
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]

    @property
    def frame(self) -> int:
        return int(self.meta["frame"])

    def damaged(self, why: str) -> CheckpointError:
        return CheckpointError(
            f"{shown(self.path)}: cannot resume from this checkpoint: {why}. Start the run "
            f"again without --resume (with --overwrite to replace its frames).",
            path=str(self.path), expected="a whole checkpoint of this run")

    def array(self, name: str, dtype, shape: tuple[int, ...] | None = None) -> np.ndarray:
        """The array ``name``, checked for its type and (where given) shape."""
        data = self.arrays.get(name)
        if data is None:
            raise self.damaged(f"it has no {name!r}")
        if data.dtype != np.dtype(dtype) or (shape is not None and data.shape != shape):
            raise self.damaged(f"its {name!r} is {data.dtype}{list(data.shape)}, expected "
                               f"{np.dtype(dtype)}{list(shape or data.shape)}")
        return np.array(data)

    def verify(self, sim: Simulation) -> None:
        """Refuse a checkpoint ``sim`` cannot continue (another scene, seed, device or
        package version), naming what differs."""
        mine = identity(sim)
        words = {"package": "particles version", "scene": "scene", "seed": "seed",
                 "device": "device"}
        for key, what in words.items():
            theirs = self.meta.get(key)
            if theirs != mine[key]:
                if key == "scene":
                    detail = (f"the scene {self.meta.get('scene_name', '?')} as it was when "
                              f"the run began, and it has changed since (its file, a curve "
                              f"file it reads, or --preview), or another scene is given")
                else:
                    detail = f"{what} {theirs!r}, and this run's is {mine[key]!r}"
                raise CheckpointError(
                    f"{shown(self.path)}: the checkpoint is of a run with {detail}; resuming "
                    f"needs the same scene, seed, device and particles version, so that "
                    f"the frames come out as one uninterrupted run's would. Start the run "
                    f"again without --resume (with --overwrite to replace its frames).",
                    path=str(self.path), value=theirs, expected=f"this run's {what}")


def read(path: str | os.PathLike[str], *, arrays: bool = True) -> Checkpoint:
    """The checkpoint at ``path`` (a :class:`~particles.errors.CheckpointError` when it
    is missing, not a regular file or not a whole checkpoint); ``arrays=False``: its
    metadata only."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(
            f"{shown(path)}: there is no checkpoint to resume from (a run writes one every "
            f"few frames into its frame folder, --checkpoint-every); expected an "
            f"interrupted run's folder. Run without --resume to start.", path=str(path),
            expected="a checkpoint")
    if not path.is_file():
        raise CheckpointError(f"{shown(path)}: is not a regular file; expected a checkpoint.",
                              path=str(path), expected="a regular file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            names = npz.files if arrays else [n for n in npz.files if n == "meta"]
            data = {name: npz[name] for name in names}
    except OSError as exc:
        raise CheckpointError(f"{shown(path)}: cannot read the checkpoint: {reason(exc)}.",
                              path=str(path), expected="a readable checkpoint") from None
    except (ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise CheckpointError(
            f"{shown(path)}: is not a whole checkpoint ({type(exc).__name__}: {exc}); "
            f"expected one a run wrote. Start the run again without --resume (with "
            f"--overwrite to replace its frames).", path=str(path),
            expected="a checkpoint") from None
    raw = data.pop("meta", None)
    try:
        meta = json.loads(bytes(raw).decode("utf-8")) if raw is not None else None
    except (UnicodeDecodeError, ValueError):
        meta = None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{shown(path)}: is not a particles-sim checkpoint; expected "
                              f"one a run wrote.", path=str(path), expected="a checkpoint")
    if meta.get("version") != VERSION:
        raise CheckpointError(
            f"{shown(path)}: is a checkpoint of layout version {meta.get('version')!r}; this "
            f"particles reads version {VERSION}. Resume with the version that wrote it, or "
            f"start the run again.", path=str(path), value=meta.get("version"),
            expected=f"version {VERSION}")
    return Checkpoint(path, meta, data)


def write(path: str | os.PathLike[str], sim: Simulation,
          outputs: dict[str, Any] | None = None, last: int | None = None) -> int:
    """Write ``sim``'s checkpoint to ``path`` atomically; returns its size in bytes."""
    return write_arrays(path, *capture(sim, outputs, last))


def write_arrays(path: str | os.PathLike[str], meta: dict[str, Any],
                 arrays: dict[str, np.ndarray]) -> int:
    """Write a captured checkpoint (:func:`capture`) to ``path`` atomically."""
    arrays = dict(arrays)
    text = json.dumps(meta, separators=(",", ":"))
    arrays["meta"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    write_atomic(path, lambda f: np.savez(f, **arrays), what="the checkpoint")
    return os.path.getsize(path)


# -- a run's checkpoints -----------------------------------------------------------------


class Checkpointer(OneFile):
    """A run's checkpoints into ``path``: every ``every`` frames (0: never), at a clean
    stop and at the end; ``resume``: the run continues the checkpoint already there.

    The frame loop (:func:`particles.frames.run_frames`) treats it as a one-file output
    for its clash checks, locks and stale temporary files (:class:`~particles.sinks.
    atomic.OneFile`), and has it save the state every few frames (:meth:`schedule`) and
    at a stop and the end (:meth:`save`)."""

    def __init__(self, path: str | os.PathLike[str], every: int = DEFAULT_EVERY, *,
                 resume: bool = False, overwrite: bool = False) -> None:
        from particles.scene.limits import MAX_FRAMES, whole_count

        self.path = Path(path)
        # 0: none; a Python int, so that frame % every cannot wrap.
        self.every = whole_count(every, "checkpoint_every", 0, MAX_FRAMES)
        self.resume = resume
        self.overwrite = overwrite
        #: The frame of the last checkpoint this run wrote (None: none yet).
        self.saved: int | None = None
        #: The frame of the last checkpoint taken (being written, or written).
        self._taken: int | None = None
        self._pool: ThreadPoolExecutor | None = None
        self._job: Future | None = None
        #: The run's last frame (set by the frame loop).
        self.last: int | None = None
        self.bytes = 0

    def check(self, sim: Simulation | None = None) -> None:
        """Refuse a checkpoint path that is taken by something else, or one of an
        earlier run that this run would silently replace (it belongs to that run's
        frames: --resume continues it, --overwrite starts again). A checkpoint ``sim``
        itself saved at the frame it stands at is its own: a Simulation that ran k
        frames runs on from there, into the same folder."""
        path = self.path
        check_destination(path, "the run's checkpoint", "--checkpoint FILE")
        if self.resume:
            return
        if path.exists() and not self.overwrite and self.every and not self._own(sim):
            raise SceneError(
                f"{shown(path)}: holds the checkpoint of an earlier run into this folder; "
                f"expected none. Pass --resume to continue that run, --overwrite to start "
                f"again, or choose another folder.", path=str(path),
                expected="no earlier checkpoint")
        if self.every:
            check_writable_folder(path.parent, "the checkpoint", path)

    def _own(self, sim: Simulation | None) -> bool:
        digest = getattr(sim, "scene_digest", None)
        if digest is None or not getattr(sim, "frame", 0):
            return False
        try:
            meta = read(self.path, arrays=False).meta
        except CheckpointError:
            return False
        return (meta.get("scene"), meta.get("seed"), meta.get("frame")) == (
            digest, int(sim.seed), sim.frame)

    def open(self) -> None:
        """A run that starts again (``--overwrite``) removes the earlier run's checkpoint
        first: it would otherwise outlive the frames it belongs to."""
        if not self.resume and self.overwrite:
            try:
                _unlink_quietly(self.path)
            except OSError as exc:
                raise output_error(self.path, "the checkpoint (removing an earlier run's, "
                                   "--overwrite)", exc) from None
        self.saved = self._taken = None

    def due(self, frame: int) -> bool:
        return bool(self.every) and frame % self.every == 0 and frame != self._taken

    def _capture(self, sim: Simulation, sinks: Sequence[object]) -> tuple[dict, dict]:
        if sim.count and sim.state.healthy_frame != sim.frame:
            sim.check()  # a broken state is never saved (the run stops on it instead)
        outputs = {}
        for sink in sinks:
            state = getattr(sink, "checkpoint_state", None)
            if state is not None:
                outputs[sink.checkpoint_key] = state()
        self._taken = sim.frame
        return capture(sim, outputs, self.last)

    def schedule(self, sim: Simulation, sinks: Sequence[object]) -> None:
        """The checkpoint of ``sim`` now, written off the simulation's thread once every
        frame the sinks still have in flight is on disk (a checkpoint stands for the
        frames before it), so that the run does not wait for the writers. Its state is
        copied back now; a failure to write it stops the run at the next checkpoint or
        at the end."""
        if not self.every or sim.frame == self._taken:
            return
        self.finish()  # one at a time, in order
        meta, arrays = self._capture(sim, sinks)
        waits = [f for sink in sinks for f in getattr(sink, "in_flight", list)()]
        failed = [getattr(sink, "failed", lambda: False) for sink in sinks]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="checkpoint")
        self._job = self._pool.submit(self._write_after, waits, failed, meta, arrays)

    def _write_after(self, waits, failed, meta, arrays) -> None:
        for future in waits:
            future.exception()  # wait; a frame's own failure is the sink's to report
        if any(f() for f in failed):
            return  # a frame before it is missing: the checkpoint would skip it
        self._write(meta, arrays)

    def _write(self, meta: dict, arrays: dict) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.bytes = write_arrays(self.path, meta, arrays)
        except OSError as exc:
            kept = (f"The checkpoint of frame {self.saved} is still in place."
                    if self.saved is not None else "")
            raise output_error(self.path, "the checkpoint", exc, kept) from None
        self.saved = int(meta["frame"])

    def save(self, sim: Simulation, sinks: Sequence[object]) -> None:
        """The checkpoint of ``sim`` now, written before this returns; every sink's
        frames so far must be on disk."""
        self.finish()
        if not self.every or sim.frame == self.saved:
            return
        self._write(*self._capture(sim, sinks))

    def finish(self) -> None:
        """Wait for the checkpoint being written; raise its failure."""
        job, self._job = self._job, None
        if job is not None:
            job.result()

    def close(self) -> None:
        """Wait for the checkpoint being written, quietly (the run is ending on another
        error or stop: what was kept is what :meth:`kept` says)."""
        try:
            self.finish()
        except Exception:
            pass
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def kept(self) -> str | None:
        if self.saved is None:
            return None
        return f"checkpoint of frame {self.saved} in {shown(self.path)} (--resume continues)"


def checkpointer_for(sinks: Sequence[object], path: str | os.PathLike[str] | None = None,
                     every: int | None = None, *, resume: bool = False,
                     overwrite: bool = False) -> Checkpointer | None:
    """The :class:`Checkpointer` of a run writing ``sinks``: into ``path``, by default
    :data:`CHECKPOINT_NAME` in its first folder of numbered files (the frames, else a
    PLY cache); None for a run that writes neither and names no path (``resume``: a
    SceneError then, as there is no checkpoint to find)."""
    from particles.sinks.outputs import checkpoint_folder

    if path is None:
        folder = checkpoint_folder(list(sinks))
        if folder is None and resume:
            raise SceneError(
                "--resume: this run writes no frame folder or PLY cache to find the "
                "checkpoint in; expected the interrupted run's outputs, or --checkpoint FILE "
                "(checkpoint=...) naming its checkpoint.",
                expected="a frame folder, a PLY cache or a checkpoint path")
        if folder is None:
            return None
        path = folder / CHECKPOINT_NAME
    return Checkpointer(path, DEFAULT_EVERY if every is None else every, resume=resume,
                        overwrite=overwrite)


def resumable_or_refuse(sinks: Sequence[object]) -> None:
    """Refuse, before anything is done, an output a resumed run cannot continue."""
    for sink in sinks:
        if not getattr(sink, "resumable", False):
            what = getattr(sink, "what", type(sink).__name__)
            raise SceneError(
                f"--resume cannot continue {what} ({shown(getattr(sink, 'path', ''))}): it is "
                f"made whole by one run. Resume the frames (or a PLY cache) and make it "
                f"from them afterwards, or start the run again with --overwrite.",
                value=what, expected="frames, a PLY cache or an energy log")


__all__ = ["CHECKPOINT_NAME", "DEFAULT_EVERY", "Checkpoint", "Checkpointer", "capture",
           "checkpointer_for", "device_bytes_per_slot", "identity", "read", "restore",
           "resumable_or_refuse", "scene_digest", "write"]
