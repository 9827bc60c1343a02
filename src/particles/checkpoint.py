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
this package version for this scene (a digest of the scene's canonical JSON), seed,
device and outputs, and refuses it, naming what differs, otherwise.

A checkpoint is untrusted input: its identity is public, so anyone can write one that
passes it. Reading one therefore takes the metadata first, bounds every member's size
from the zip's headers by what the metadata and the scene allow before a byte of an
array is read (a member that may not be there, or larger than its array can be, is
refused: no zip bomb is inflated), reads the arrays without pickle, and checks every
value (:func:`validate`) before any reaches the simulation: whatever is wrong is a
:class:`~particles.errors.CheckpointError` naming the file and the fault.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from particles import version
from particles.errors import CheckpointError, ParticlesError, SceneError
from particles.preflight import MAX_PARTICLES
from particles.scene.digest import canonical_scene, scene_digest
from particles.scene.limits import MAX_FRAMES, REAL, whole_count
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
from particles.sinks.outputs import checkpoint_folder
from particles.state import (
    DEFAULT_CHECKPOINT_EVERY,
    ParticleState,
    persistent_attributes,
)

if TYPE_CHECKING:
    from particles.simulation import Simulation

#: The checkpoint file of a run, in its frame folder (or PLY cache folder).
CHECKPOINT_NAME = ".particles-sim.checkpoint.npz"
#: Frames between checkpoints of a run, unless ``--checkpoint-every`` says otherwise.
DEFAULT_EVERY = DEFAULT_CHECKPOINT_EVERY
#: What the metadata's ``format`` says, and the layout's version.
FORMAT = "particles-sim checkpoint"
VERSION = 2


def identity(sim: Simulation, sinks: Sequence[object] | None = None) -> dict[str, Any]:
    """What a checkpoint must agree on with the simulation resuming it; with ``sinks``,
    the outputs of the run too (:func:`outputs_written`)."""
    mine: dict[str, Any] = {"package": version.__version__, "scene": sim.scene_digest,
                            "seed": int(sim.seed), "device": sim.device_name}
    if sinks is not None:
        mine["writes"] = outputs_written(sinks)
    return mine


def outputs_written(sinks: Sequence[object]) -> list[str]:
    """What a run writes, each output's kind and format ("frames png8", "PLY point
    cache"): a resumed run must write the same, or its folder would mix formats."""
    kinds = []
    for sink in sinks:
        fmt = getattr(sink, "format", None)
        what = str(getattr(sink, "what", type(sink).__name__))
        kinds.append(f"{what} {fmt.name}" if hasattr(fmt, "name") else what)
    return sorted(kinds)


# -- what a checkpoint may hold -------------------------------------------------------------

#: The most bytes a checkpoint's metadata may take (its energy log rows are in it: about
#: 150 bytes a frame, so a million frames' log fits).
MAX_META_BYTES = 1 << 28
#: The most bytes of an array member's ``.npy`` header and magic (NumPy's own limit on
#: a header it reads, and the magic and length before it).
NPY_HEADER_BYTES = 10_000 + 16
#: The host arrays of the slot allocator, by name: their type (what capture copies).
SLOT_DTYPES: Mapping[str, np.dtype] = {"slot_death": np.dtype(np.int32),
                                      "slot_id": np.dtype(np.int64),
                                      "slot_birth": np.dtype(np.float64),
                                      "slot_emitter": np.dtype(np.int32)}
#: How far an emitter's birth phase may stray below 0: the rounding the births of a
#: frame allow (particles.emitters: floor(acc + rate + 1e-9)).
PHASE_SLACK = 1e-6


@dataclass(frozen=True)
class SceneFacts:
    """What a checkpoint of a scene is checked against: the identity it must have and
    the scene's shapes and limits (:func:`facts_of`). Plain data, so that checking a
    checkpoint (:func:`validate`) needs no simulation."""

    identity: Mapping[str, Any]
    #: The persistent device attributes: name -> (dtype, elements per particle).
    attributes: Mapping[str, tuple[np.dtype, int]]
    #: Each emitter's random stream's bit generator (its class name in numpy.random).
    bit_generators: tuple[str, ...]
    #: The last frame a run may reach.
    max_frame: int
    #: The most slots a simulation may have.
    max_capacity: int

    @property
    def emitters(self) -> int:
        return len(self.bit_generators)


def facts_of(sim: Simulation, sinks: Sequence[object] | None = None) -> SceneFacts:
    """The :class:`SceneFacts` of ``sim``'s scene (``sinks``: the run's outputs too)."""

    real = REAL[sim.system.integration.precision]
    attributes = {a.name: (a.dtype(real), a.width) for a in persistent_attributes(sim.system)}
    streams = tuple(type(s.bit_generator).__name__ for s in sim.emitters.streams)
    return SceneFacts(identity(sim, sinks), attributes, streams, MAX_FRAMES, MAX_PARTICLES)


class _Fault(ValueError):
    """What is wrong with a checkpoint's value (:func:`validate`), in a few words."""


def _int(meta: Mapping[str, Any], key: str, low: int, high: int) -> int:
    value = meta.get(key)
    if type(value) is not int:  # not a bool, a float or text
        raise _Fault(f"its {key!r} is {value!r}, expected a whole number")
    if not low <= value <= high:
        raise _Fault(f"its {key!r} is {value}, expected {low} to {high}")
    return value


def _real(meta: Mapping[str, Any], key: str, *, positive: bool) -> float:
    value = meta.get(key)
    if type(value) not in (int, float) or not math.isfinite(value) or value < 0 or (
            positive and value == 0):
        raise _Fault(f"its {key!r} is {value!r}, expected a finite number "
                     f"{'above' if positive else 'at least'} 0")
    return float(value)


def validate_meta(meta: Mapping[str, Any], facts: SceneFacts) -> None:
    """Refuse (:class:`_Fault`) metadata whose values no run of ``facts``' scene writes:
    before a byte of an array is read, as the arrays' sizes are bounded by it."""
    frame = _int(meta, "frame", 0, facts.max_frame)
    _int(meta, "step_index", 0, 2**63 - 1)
    _real(meta, "time", positive=False)
    for key in ("timestep", "dt", "dt_prev"):
        _real(meta, key, positive=True)
    if type(meta.get("pairs_current")) is not bool:
        raise _Fault(f"its 'pairs_current' is {meta.get('pairs_current')!r}, expected "
                     f"true or false")
    if meta.get("healthy_frame") is not None:
        _int(meta, "healthy_frame", 0, frame)
    if meta.get("last") is not None:
        _int(meta, "last", frame, facts.max_frame)
    capacity = _int(meta, "capacity", 0, facts.max_capacity)
    slot_capacity = _int(meta, "slot_capacity", 0, capacity)
    _int(meta, "count", 0, slot_capacity)
    _int(meta, "grow_events", 0, 2**31)
    _int(meta, "next_id", 0, 2**62)
    outputs = meta.get("outputs")
    if not isinstance(outputs, dict) or not all(isinstance(v, dict) for v in outputs.values()):
        raise _Fault("its 'outputs' is not a table of the outputs' states")
    _streams(meta.get("streams"), facts)


def _streams(saved: Any, facts: SceneFacts) -> None:
    """Each emitter's saved stream: of its bit generator's type, and one NumPy takes
    (set on a scratch generator of that type, never on the simulation's)."""
    if not isinstance(saved, list) or len(saved) != facts.emitters:
        raise _Fault(f"its random streams are not the scene's {facts.emitters} emitters'")
    for i, (state, kind) in enumerate(zip(saved, facts.bit_generators, strict=True)):
        if not isinstance(state, dict) or state.get("bit_generator") != kind:
            got = state.get("bit_generator") if isinstance(state, dict) else state
            raise _Fault(f"emitter {i}'s random stream is {got!r}, expected a {kind} state")
        try:
            getattr(np.random, kind)().state = state
        except Exception as exc:  # NumPy's own check of every field
            raise _Fault(f"emitter {i}'s random stream cannot be restored ({exc})") from None


def expected_arrays(meta: Mapping[str, Any], facts: SceneFacts
                    ) -> dict[str, tuple[np.dtype, Callable[[tuple[int, ...]], bool], int]]:
    """Every array member a checkpoint with ``meta`` (checked) holds: name -> (type, a test
    of its shape, the most data bytes it may have)."""
    n, cap, ids = meta["count"], meta["slot_capacity"], meta["next_id"]
    out: dict[str, tuple[np.dtype, Callable[[tuple[int, ...]], bool], int]] = {}
    for name, (dtype, width) in facts.attributes.items():
        shape = (n, width) if width > 1 else (n,)
        out[f"state/{name}"] = (dtype, shape.__eq__, n * width * dtype.itemsize)
    for name, dtype in SLOT_DTYPES.items():
        out[f"slots/{name}"] = (dtype, (cap,).__eq__, cap * dtype.itemsize)
    i8 = np.dtype(np.int64)
    out["slots/free"] = (i8, lambda s: len(s) == 1 and s[0] <= cap, cap * 8)
    # A slot's particle killed before its death leaves that death queued too: at most
    # one entry a particle ever born, and one a kill.
    dying = 2 * ids
    out["slots/dying"] = (i8, lambda s: len(s) == 2 and s[1] == 2 and s[0] <= dying,
                          dying * 16)
    out["emitters/accumulated"] = (np.dtype(np.float64), (facts.emitters,).__eq__,
                                   facts.emitters * 8)
    return out


def validate_arrays(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                    facts: SceneFacts) -> None:
    """Refuse (:class:`_Fault`) arrays (of the types and shapes :func:`expected_arrays`
    says) whose values the slot allocator, the emitters or the kernels would misuse: a
    slot out of range or handed out twice, an emitter that is not there, a birth phase
    no rate leaves."""
    n, ids = meta["count"], meta["next_id"]
    for name in expected_arrays(meta, facts):
        if name not in arrays:
            raise _Fault(f"it has no {name!r}")
    death = arrays["slots/slot_death"]
    if death.size and (death.min() < -1 or death.max() > facts.max_frame):
        raise _Fault(f"a slot's death frame is outside -1 to {facts.max_frame}")
    slot_id = arrays["slots/slot_id"][:n]
    if slot_id.size and (slot_id.min() < -1 or slot_id.max() >= ids):
        raise _Fault(f"a slot's particle id is outside -1 to next_id - 1 ({ids - 1})")
    if not np.all(np.isfinite(arrays["slots/slot_birth"])):
        raise _Fault("a slot's birth time is not finite")
    emitter = arrays["slots/slot_emitter"]
    if emitter.size and (emitter.min() < -1 or emitter.max() >= facts.emitters):
        raise _Fault(f"a slot's emitter is outside -1 to {facts.emitters - 1}")
    free = arrays["slots/free"]
    if free.size and (free.min() < 0 or free.max() >= n):
        raise _Fault(f"a free slot is outside 0 to count - 1 ({n - 1})")
    if len(np.unique(free)) != len(free):
        raise _Fault("a free slot is listed twice (two particles would share it)")
    _dying(arrays["slots/dying"], n, facts)
    phase = arrays["emitters/accumulated"]
    if not np.all(np.isfinite(phase)) or np.any(phase < -PHASE_SLACK) or np.any(phase > 1.0):
        raise _Fault("an emitter's birth phase is outside 0 to 1 (the fraction of a "
                     "particle carried into the next frame)")
    for name, (dtype, _) in facts.attributes.items():
        data = arrays[f"state/{name}"]
        if dtype.kind == "f" and not np.all(np.isfinite(data)):
            raise _Fault(f"its {name!r} is not finite")
    if "state/particle_death" in arrays:
        device = arrays["state/particle_death"]
        if device.size and (device.min() < -1 or device.max() > facts.max_frame):
            raise _Fault(f"a particle's death frame is outside -1 to {facts.max_frame}")


def _dying(dying: np.ndarray, n: int, facts: SceneFacts) -> None:
    """The queue of (death frame, slot) that frees slots: every slot one in use, every
    frame one a death can be. Not unique, nor apart from the free slots: the allocator
    leaves a killed particle's own death queued (SlotAllocator.kill), so a slot can be
    queued more than once, and its later entries free it again; a checkpoint keeps the
    queue as the run had it, so that a resumed run does what the run would have."""
    if not len(dying):
        return
    frames, slots = dying[:, 0], dying[:, 1]
    if slots.min() < 0 or slots.max() >= n:
        raise _Fault(f"a dying slot is outside 0 to count - 1 ({n - 1})")
    if frames.min() < 0 or frames.max() > facts.max_frame:
        raise _Fault(f"a dying slot's death frame is outside 0 to {facts.max_frame}")


def validate(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
             facts: SceneFacts) -> None:
    """Refuse (:class:`_Fault`, a ValueError) a checkpoint whose values ``facts``' scene
    cannot continue from. Pure: it reads only what it is given."""
    validate_meta(meta, facts)
    validate_arrays(meta, arrays, facts)


# -- capture and restore ---------------------------------------------------------------


def capture(sim: Simulation, outputs: dict[str, Any] | None = None, last: int | None = None,
            writes: list[str] | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and arrays of ``sim``'s state now (at a frame boundary); ``last``: the
    last frame of the run that saves it (what ``--resume`` continues to); ``writes``:
    its outputs (:func:`outputs_written`; None: saved outside a run)."""
    state_meta, arrays = sim.state.to_arrays()
    meta = {
        "format": FORMAT, "version": VERSION, **identity(sim),
        "scene_name": str(sim.scene_source or "<scene>"),
        **state_meta,
        "outputs": outputs or {},
        "last": last,
        "writes": writes,
    }
    return meta, arrays


def restore(sim: Simulation, checkpoint: Checkpoint) -> None:
    """Put ``checkpoint``'s state into ``sim`` (built for the same scene, seed and
    device; :meth:`Checkpoint.verify` first), every value checked (:func:`validate`)
    before any is set: whatever is wrong, or fails, is a CheckpointError."""
    facts = facts_of(sim)
    try:
        validate(checkpoint.meta, checkpoint.arrays, facts)
    except _Fault as fault:
        raise checkpoint.damaged(str(fault)) from None
    try:
        _apply(sim, checkpoint, facts)
    except ParticlesError:  # a capacity the device cannot hold says so itself
        raise
    except Exception as exc:
        raise checkpoint.damaged(f"restoring it failed ({type(exc).__name__}: {exc})"
                                 ) from None


def _apply(sim: Simulation, checkpoint: Checkpoint, facts: SceneFacts) -> None:
    """Restore ``checkpoint`` (validated against ``facts``): the device's memory and
    every array's type and shape checked before the state takes any of it."""
    meta = checkpoint.meta
    n, cap = meta["count"], meta["slot_capacity"]
    sim.preflight_memory(meta["capacity"])
    arrays: dict[str, np.ndarray] = {}
    for name, (dtype, width) in facts.attributes.items():
        shape = (n, width) if width > 1 else (n,)
        arrays[f"state/{name}"] = checkpoint.array(f"state/{name}", dtype, shape, copy=False)
    for name, dtype in SLOT_DTYPES.items():
        arrays[f"slots/{name}"] = checkpoint.array(f"slots/{name}", dtype, (cap,), copy=False)
    for name in ("slots/free", "slots/dying"):
        arrays[name] = checkpoint.array(name, np.int64, copy=False)
    arrays["emitters/accumulated"] = checkpoint.array(
        "emitters/accumulated", np.float64, (facts.emitters,), copy=False)
    runtime = sim.runtime

    def new_buffers(capacity: int) -> ParticleState:
        return ParticleState(runtime.context, runtime.queue, sim.system, capacity)

    sim.state.restore_arrays(meta, arrays, new_buffers)


# -- the file ----------------------------------------------------------------------------

#: What the identity's keys are called in a refusal.
_WORDS = {"package": "particles version", "scene": "scene", "seed": "seed",
          "device": "device", "writes": "outputs"}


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
        return _damaged(self.path, why)

    def array(self, name: str, dtype, shape: tuple[int, ...] | None = None, *,
              copy: bool = True) -> np.ndarray:
        """The array ``name``, checked for its type and (where given) shape; a copy
        unless ``copy`` is false (a caller that copies what it keeps, so that the
        checkpoint's largest arrays are not held twice)."""
        data = self.arrays.get(name)
        if data is None:
            raise self.damaged(f"it has no {name!r}")
        if data.dtype != np.dtype(dtype) or (shape is not None and data.shape != shape):
            raise self.damaged(f"its {name!r} is {data.dtype}{list(data.shape)}, expected "
                               f"{np.dtype(dtype)}{list(shape or data.shape)}")
        return np.array(data) if copy else data

    def verify(self, sim: Simulation, sinks: Sequence[object] | None = None) -> None:
        """Refuse a checkpoint ``sim`` cannot continue (another scene, seed, device or
        package version; with ``sinks``, other outputs), naming what differs."""
        _verify(self.path, self.meta, identity(sim, sinks))


def _damaged(path: Path, why: str) -> CheckpointError:
    return CheckpointError(
        f"{shown(path)}: cannot resume from this checkpoint: {why}. Start the run again "
        f"without --resume (with --overwrite to replace its frames).",
        path=str(path), expected="a whole checkpoint of this run")


def _verify(path: Path, meta: Mapping[str, Any], mine: Mapping[str, Any]) -> None:
    for key, what in _WORDS.items():
        if key not in mine:
            continue
        theirs = meta.get(key)
        if theirs == mine[key]:
            continue
        if key == "scene":
            detail = (f"the scene {meta.get('scene_name', '?')} as it was when the run "
                      f"began, and it has changed since (its file, a curve file it reads, "
                      f"or --preview), or another scene is given")
        elif key == "writes":
            theirs_text = ", ".join(map(str, theirs)) if isinstance(theirs, list) else (
                "outputs it did not record (saved outside a run)")
            detail = (f"outputs {theirs_text}, and this run writes "
                      f"{', '.join(mine[key]) or 'none'} (a resumed run writes what the "
                      f"interrupted one did, in its formats, or its folder mixes them)")
        else:
            detail = f"{what} {theirs!r}, and this run's is {mine[key]!r}"
        raise CheckpointError(
            f"{shown(path)}: the checkpoint is of a run with {detail}; resuming needs the "
            f"same scene, seed, device, outputs and particles version, so that the frames "
            f"come out as one uninterrupted run's would. Start the run again without "
            f"--resume (with --overwrite to replace its frames).",
            path=str(path), value=theirs, expected=f"this run's {what}")


def _missing(path: Path) -> CheckpointError:
    return CheckpointError(
        f"{shown(path)}: there is no checkpoint to resume from (a run writes one every "
        f"few frames into its frame folder, --checkpoint-every); expected an interrupted "
        f"run's folder. Run without --resume to start.", path=str(path),
        expected="a checkpoint")


def read(path: str | os.PathLike[str], facts: SceneFacts | None = None, *,
         arrays: bool = True) -> Checkpoint:
    """The checkpoint at ``path`` (a :class:`~particles.errors.CheckpointError` when it
    is missing, not a regular file, not a whole checkpoint, or not one ``facts``' scene
    can continue); ``arrays=False``: its metadata only, unchecked but for its format and
    version (a look, for a message).

    The metadata is read first; with ``facts``, the identity and every value of it are
    checked, then every member's size in the zip's headers against what that metadata
    allows, then the arrays are read (without pickle), then their values."""
    path = Path(path)
    if arrays and facts is None:
        raise TypeError("read(path) with the arrays needs the scene's facts "
                        "(checkpoint.facts_of(sim)); arrays=False reads the metadata")
    if not path.exists():
        raise _missing(path)
    if not path.is_file():
        raise CheckpointError(f"{shown(path)}: is not a regular file; expected a checkpoint.",
                              path=str(path), expected="a regular file")
    try:
        with zipfile.ZipFile(path) as archive:
            return _read(path, archive, facts if arrays else None)
    except CheckpointError:
        raise
    except OSError as exc:
        raise CheckpointError(f"{shown(path)}: cannot read the checkpoint: {reason(exc)}.",
                              path=str(path), expected="a readable checkpoint") from None
    except Exception as exc:  # whatever a damaged or forged zip raises: never a traceback
        raise CheckpointError(
            f"{shown(path)}: is not a whole checkpoint ({type(exc).__name__}: {exc}); "
            f"expected one a run wrote. Start the run again without --resume (with "
            f"--overwrite to replace its frames).", path=str(path),
            expected="a checkpoint") from None


def _read(path: Path, archive: zipfile.ZipFile, facts: SceneFacts | None) -> Checkpoint:
    members = {}
    for info in archive.infolist():
        name = info.filename.removesuffix(".npy")
        if name in members or not info.filename.endswith(".npy"):
            raise _damaged(path, f"it holds {info.filename!r}, which no checkpoint holds")
        if info.compress_type != zipfile.ZIP_STORED or info.file_size != info.compress_size:
            # np.savez stores: a compressed member could inflate to any size.
            raise _damaged(path, f"its {name!r} is compressed; a checkpoint's arrays are "
                                 f"stored as they are")
        members[name] = info
    if "meta" not in members:
        raise _not_ours(path)
    meta = _read_meta(path, archive, members.pop("meta"))
    if facts is None:
        return Checkpoint(path, meta, {})
    _verify(path, meta, facts.identity)
    try:
        validate_meta(meta, facts)
        expected = expected_arrays(meta, facts)
        for name, info in members.items():  # every size, before any array is read
            if name not in expected:
                raise _Fault(f"it holds {name!r}, which no checkpoint of this scene holds")
            if info.file_size > expected[name][2] + NPY_HEADER_BYTES:
                raise _Fault(f"its {name!r} is {info.file_size:,} bytes, more than the "
                             f"{expected[name][2]:,} its metadata allows")
        data = {name: _read_array(archive, info, *expected[name][:2])
                for name, info in members.items()}
        validate_arrays(meta, data, facts)
    except _Fault as fault:
        raise _damaged(path, str(fault)) from None
    return Checkpoint(path, meta, data)


def _not_ours(path: Path) -> CheckpointError:
    return CheckpointError(f"{shown(path)}: is not a particles-sim checkpoint; expected "
                           f"one a run wrote.", path=str(path), expected="a checkpoint")


def _read_meta(path: Path, archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> dict:
    if info.file_size > MAX_META_BYTES + NPY_HEADER_BYTES:
        raise _damaged(path, f"its metadata is {info.file_size:,} bytes, more than "
                             f"{MAX_META_BYTES:,}")
    try:
        raw = _read_array(archive, info, np.dtype(np.uint8), lambda s: len(s) == 1)
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (_Fault, UnicodeDecodeError, ValueError):
        meta = None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise _not_ours(path)
    version = meta.get("version")
    if version != VERSION:
        older = type(version) is int and version < VERSION
        raise CheckpointError(
            f"{shown(path)}: is a checkpoint of layout version {version!r}"
            + (", written by an older particles; start again without --resume (with "
               "--overwrite to replace its frames)." if older else
               f"; this particles reads version {VERSION}. Resume with the version that "
               f"wrote it, or start the run again without --resume."),
            path=str(path), value=version, expected=f"version {VERSION}")

    try:  # what a look at it reads (the command line's frames), checked already
        frame = _int(meta, "frame", 0, MAX_FRAMES)
        if meta.get("last") is not None:
            _int(meta, "last", frame, MAX_FRAMES)
    except _Fault as fault:
        raise _damaged(path, str(fault)) from None
    return meta


def _read_array(archive: zipfile.ZipFile, info: zipfile.ZipInfo, dtype: np.dtype,
                shape_ok: Callable[[tuple[int, ...]], bool]) -> np.ndarray:
    """The ``.npy`` member ``info``: its header read and checked (``dtype``, a shape
    ``shape_ok`` takes, no more data than the member holds) before its data is."""
    fmt = np.lib.format
    name = info.filename.removesuffix(".npy")
    with archive.open(info) as f:
        version = fmt.read_magic(f)
        if version not in ((1, 0), (2, 0)):
            raise _Fault(f"its {name!r} is a .npy of version {version}")
        header = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, fortran, found = header(f)
        if found != dtype or not shape_ok(tuple(shape)):
            raise _Fault(f"its {name!r} is {found}{list(shape)}, not the {dtype} array "
                         f"its metadata says")
        size = math.prod(shape) * dtype.itemsize
        if size > info.file_size:
            raise _Fault(f"its {name!r} says it holds more data than it does")
        data = f.read(size)
    if len(data) != size:
        raise _Fault(f"its {name!r} is cut short")
    order = "F" if fortran else "C"
    return np.frombuffer(data, dtype=dtype).reshape(shape, order=order).copy(order="C")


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
        #: Resuming: the frame of the checkpoint :meth:`look` found (None: not looked).
        self.start: int | None = None

    # -- resuming ----------------------------------------------------------------------

    def look(self, sim: Simulation, sinks: Sequence[object]) -> int:
        """The frame of the checkpoint to resume from, its metadata checked against
        ``sim`` and ``sinks`` (refused at once, before any folder is locked or touched).
        A look only: :meth:`restore_into` reads it again under the folder's lock."""
        saved = read(self.path, arrays=False)
        saved.verify(sim, sinks)
        try:
            validate_meta(saved.meta, facts_of(sim, sinks))
        except _Fault as fault:
            raise saved.damaged(str(fault)) from None
        self.start = saved.frame
        return self.start

    def restore_into(self, sim: Simulation, sinks: Sequence[object]) -> None:
        """Under the folder's lock (no other run writes there now): read the checkpoint
        whole, check it, and restore it into ``sim`` and the sinks that continue from
        it. Another run may have replaced it since :meth:`look` (a run with
        --overwrite that ended meanwhile): then it is checked as any other, and one
        of another frame is refused, as the run's frames were checked for that one."""
        saved = read(self.path, facts_of(sim, sinks))
        if saved.frame != self.start:
            raise CheckpointError(
                f"{shown(self.path)}: the checkpoint changed while this run started (it "
                f"was of frame {self.start}, and is of frame {saved.frame}): another run "
                f"wrote into this folder meanwhile. Resume again once it has ended.",
                path=str(self.path), value=saved.frame, expected=f"frame {self.start}")
        outputs = saved.meta["outputs"]
        for sink in sinks:
            state = getattr(sink, "restore_checkpoint_state", None)
            if state is None:
                continue
            try:
                state(outputs.get(sink.checkpoint_key), saved.frame)
            except ParticlesError:
                raise
            except Exception as exc:  # a forged output state: refused, not a traceback
                raise saved.damaged(f"its {sink.checkpoint_key!r} state cannot be "
                                    f"restored ({type(exc).__name__}: {exc})") from None
        restore(sim, saved)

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
        return capture(sim, outputs, self.last, outputs_written(sinks))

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


__all__ = ["CHECKPOINT_NAME", "DEFAULT_EVERY", "Checkpoint", "Checkpointer", "SceneFacts",
           "canonical_scene", "capture", "checkpointer_for",
           "expected_arrays", "facts_of", "identity", "outputs_written", "read", "restore",
           "scene_digest", "validate", "validate_arrays",
           "validate_meta", "write", "write_arrays"]
