"""Read a ``.psys`` scene: parse JSON strictly, validate against the schema, build a ``System``.

Three stages, each reporting the first problem as one :class:`~particles.errors.SceneError`:

1. *Parse* (``load``/``loads``): strict JSON. NaN, Infinity, numbers that overflow a double
   and duplicate keys are rejected, because Python's ``json`` would silently accept them.
2. *Validate* (``from_dict``): the JSON Schema (:mod:`particles.scene.schema`, with the
   force kinds, integrators and render modes from their registries), errors in file order.
3. *Build*: the scene objects of :mod:`particles.scene.model`, which check the rules the
   schema cannot say (falloff min <= max...) themselves; their errors are re-issued at
   their place in the file. Defaults come from the model (the single source of truth
   for defaults) and the render view is framed automatically when the file gives none.
"""

from __future__ import annotations

import errno
import json
import math
import os
import stat
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path, PureWindowsPath
from typing import Any

from particles.errors import TOP_LEVEL, SceneError
from particles.messages import shown
from particles.scene.curves import Curve, number_from_json
from particles.scene.model import (
    CameraSpec,
    Collider,
    ColorRamp,
    Emitter,
    ExplicitParticle,
    Fade,
    Force,
    InitialParticles,
    Integration,
    Light,
    MotionBlur,
    ParticleLook,
    Render,
    System,
)
from particles.scene.schema import definition_validator, schema, schema_root, validator
from particles.scene.validation import (
    BadNumber,
    JsonPath,
    TinyNumber,
    first_error,
    format_value,
    json_type,
    normalise,
    plainly_valid_particle,
    relocate,
    scene_error,
)

__all__ = ["TOP_LEVEL", "from_dict", "load", "loads", "schema"]

# --------------------------------------------------------------------------- parsing


class _JsonObject(dict[str, Any]):
    """A parsed JSON object that had a key twice (``json`` would keep the last silently)."""

    duplicate: str


def _object_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    obj = dict(pairs)
    if len(obj) == len(pairs):
        return obj
    marked = _JsonObject(obj)
    seen: set[str] = set()
    for key, _ in pairs:
        if key in seen:
            marked.duplicate = key
            break
        seen.add(key)
    return marked


def _parse_float(token: str) -> float | BadNumber:
    value = float(token)
    if not math.isfinite(value):
        return BadNumber(token)
    if value == 0.0 and any(c in "123456789" for c in token.lower().split("e")[0]):
        return TinyNumber(token)  # 1e-400 is not 0: refused, not silently zeroed
    return value


_DECODER = json.JSONDecoder(
    object_pairs_hook=_object_pairs, parse_float=_parse_float, parse_constant=BadNumber
)


#: What an error about a curve file says instead of the file's text: a reference may
#: name any file of the scene's folder, so its content is never echoed (a scene handed
#: to someone must not make them show their files in a message).
UNQUOTED = "text that is not shown (a curve file's content is never quoted)"


def _parse(text: str, source: str, quote: bool = True) -> Any:
    """``text`` parsed strictly; ``quote=False`` (a curve file): errors never quote it."""
    try:
        return _DECODER.decode(text)
    except json.JSONDecodeError as exc:
        rest = exc.doc[exc.pos :].split("\n", 1)[0].strip()
        got = format_value(rest[:30]) if rest else "the end of the file"
        if not quote:
            rest, got = None, UNQUOTED if rest else got
        raise scene_error(
            source, TOP_LEVEL, f"invalid JSON at line {exc.lineno}, column {exc.colno} ({exc.msg})",
            value=rest, got=got,
            expected="well-formed JSON (double-quoted keys and strings, commas between items,"
            " no trailing commas, no comments)",
        ) from None
    except RecursionError:
        raise scene_error(source, TOP_LEVEL, "invalid JSON (nested too deeply)", value=None,
                          got="more nested lists or objects than Python can parse",
                          expected="a scene nested a few levels deep") from None
    except ValueError:
        # int() refuses integer literals of more than ~4300 digits.
        raise scene_error(source, TOP_LEVEL, "number out of range", value=None,
                          got="an integer literal thousands of digits long",
                          expected="a number a double can hold (below 1.8e308)") from None


# --------------------------------------------------------------------------- curve files


class _CurveFromFile(dict[str, Any]):
    """A curve read from its own file: ``source`` names the file in later errors."""

    source: str


def _decode(raw: bytes, source: str, quote: bool = True) -> str:
    """A file's bytes as text (utf-8-sig: editors on Windows like to prepend a byte-order
    mark), or the error naming the first byte that is not UTF-8 (``quote=False``: where
    it is, not what it is)."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        bad = raw[exc.start : exc.end]
        raise scene_error(source, TOP_LEVEL, f"not UTF-8 text (byte {exc.start} on line {line})",
                          value=bad if quote else None, got=repr(bad) if quote else UNQUOTED,
                          expected="a UTF-8 encoded JSON file") from None


#: The largest scene file read (a million explicit particles take about 150 MB).
SCENE_FILE_LIMIT = 256 * 2**20
#: The largest curve file read (``{"curve": "file.json"}``).
CURVE_FILE_LIMIT = 64 * 2**20

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a named pipe (FIFO)"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"))


def _it(named: str | None) -> str:
    return shown(named) if named is not None else "it"


def _not_regular(mode: int, it: str) -> OSError:
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    code = errno.EISDIR if stat.S_ISDIR(mode) else errno.EINVAL
    return OSError(code, f"{it} is {kind}; expected a regular file")


def _too_large(size: int | None, limit: int, what: str, it: str) -> OSError:
    told = f"{size / 2**20:.1f} MiB" if size is not None else "larger than that"
    return OSError(errno.EFBIG, f"{it} is {told}, over the limit of {limit // 2**20} MiB "
                                f"for {what}")


def _read_bytes(path: Path, limit: int, what: str, *, named: str | None = None) -> bytes:
    """The bytes of ``path``, a regular file (``what``, for messages) of at most ``limit``
    bytes, or an OSError whose strerror says why not (naming it ``named``, if given).

    Only a regular file is read: a FIFO, a device (``/dev/zero``), a socket or a folder
    is refused from its ``stat``, before it is opened, and it is opened non-blocking, so
    that even one swapped in meanwhile cannot block; its type is checked again on the
    open file. The size is checked from the ``stat`` and while reading (at most ``limit``
    + 1 bytes are read), so that a file growing meanwhile is refused too."""
    it = _it(named)
    info = os.stat(path)
    if not stat.S_ISREG(info.st_mode):
        raise _not_regular(info.st_mode, it)
    if info.st_size > limit:
        raise _too_large(info.st_size, limit, what, it)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)
    try:
        opened = os.fstat(fd)
        if not stat.S_ISREG(opened.st_mode):
            raise _not_regular(opened.st_mode, it)
        chunks, left = [], limit + 1
        while left > 0:
            chunk = os.read(fd, min(left, 2**24))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    finally:
        os.close(fd)
    if left <= 0:
        raise _too_large(None, limit, what, it)
    return b"".join(chunks)


def _read_json(path: Path, source: str) -> Any:
    """A curve file parsed as strictly as a scene (OSError when it cannot be read: not a
    regular file, over :data:`CURVE_FILE_LIMIT`, or the system's reason); its errors
    never quote it (:func:`_unquoted`)."""
    text = _decode(_read_bytes(path, CURVE_FILE_LIMIT, "a curve file", named=source), source,
                   quote=False)
    try:
        return normalise(_parse(text, source, quote=False), source, text)
    except SceneError as exc:
        raise _unquoted(exc) from None


def _unquoted(error: SceneError) -> SceneError:
    """``error`` (about a curve file) quoting numbers, booleans and null as the file has
    them, anything else by its JSON type only: a curve is numbers, so this loses nothing
    a curve's author needs, and a file that is not a curve shows nothing of itself."""
    if error.problem is None or error.path_elements is None:
        return error
    value = error.value
    if value is None or isinstance(value, (bool, int, float)):
        return error
    return scene_error(error.path, error.path_elements, error.problem, value=None,
                       expected=error.expected or "", got=f"{json_type(value)} (not shown)")


def _inside(folder: Path, name: str) -> Path | None:
    """The file a curve reference ``name`` names in ``folder``, with every link resolved,
    or None when it is not inside ``folder``: an absolute path, a ``..`` that leaves it,
    or a link (the file's or a folder's on the way) that resolves outside it. Checked on
    the resolved path, which is also the path read, so that no link is followed after
    the check."""
    if (not name or "\0" in name or os.path.isabs(name)
            or PureWindowsPath(name).drive or PureWindowsPath(name).root):
        return None
    base = os.path.realpath(folder)
    target = os.path.realpath(os.path.join(base, name))
    if target == base or os.path.commonpath([base, target]) != base:
        return None
    return Path(target)


def _resolve_curve_files(node: Any, folder: Path | None, source: str, path: JsonPath = ()
                         ) -> tuple[Any, dict[JsonPath, str]]:
    """``node`` with every ``{"curve": "file.json"}`` replaced by the curve in that file
    (relative to ``folder``, the scene's, and inside it: :func:`_inside`), and where each
    came from, by JSON path.

    A reference outside the folder, or a file that cannot be read, is an error at the
    reference (``...strength.curve``); errors inside one are reported in that file's
    terms by :func:`_in_curve_file`, never quoting its text."""
    files: dict[JsonPath, str] = {}

    def walk(item: Any, at: JsonPath) -> Any:
        if isinstance(item, dict):
            if set(item) == {"curve"} and isinstance(item["curve"], str):
                name = item["curve"]
                if folder is None:
                    raise scene_error(source, (*at, "curve"),
                                      "a curve file needs a scene file to be relative to",
                                      value=name, expected="the curve inline, a scene "
                                      "loaded from a file, or the folder its curve files "
                                      "are in (folder=...)")
                file = _inside(folder, name)
                if file is None:
                    raise scene_error(source, (*at, "curve"),
                                      "a curve file must be inside the scene's folder",
                                      value=name, expected="a path relative to the scene's "
                                      f"folder ({shown(folder)}) that stays inside it: not "
                                      "absolute, no '..' out of it, no link to outside it")
                shown_as = str(folder / name)  # as the scene names it, not resolved
                try:
                    content = _read_json(file, shown_as)
                except OSError as exc:
                    reason = exc.strerror or type(exc).__name__
                    raise scene_error(source, (*at, "curve"),
                                      f"cannot read the curve file ({reason})", value=name,
                                      expected="a readable curve file, relative to the "
                                               f"scene's folder ({shown(folder)})") from None
                if not isinstance(content, dict):
                    raise scene_error(shown_as, TOP_LEVEL, "wrong type", value=None,
                                      got=f"{json_type(content)} (not shown)",
                                      expected='a curve {"keys": [[frame, value], ...]}')
                files[at] = shown_as
                marked = _CurveFromFile(content)
                marked.source = shown_as
                return marked
            return {k: walk(v, (*at, k)) for k, v in item.items()}
        if isinstance(item, list):
            return [walk(v, (*at, i)) for i, v in enumerate(item)]
        return item

    return walk(node, path), files


def _in_curve_file(error: SceneError, files: Mapping[JsonPath, str]) -> SceneError:
    """An error inside a curve read from its own file, named by that file and the path
    inside it (``curves/rate.json: keys[2][0]: ...``)."""
    where = error.path_elements
    if where is None or error.problem is None:
        return error
    for prefix, file in files.items():
        if tuple(where[: len(prefix)]) == prefix:
            return _unquoted(scene_error(file, where[len(prefix):], error.problem,
                                         value=error.value, expected=error.expected or "",
                                         got=error.got))
    return error


# --------------------------------------------------------------------------- validating


def _validate(data: Any, source: str) -> None:
    # Explicit particles are checked apart (each one through the schema only when the
    # cheap check is not enough), their errors in the same file-ordered pool as the rest.
    checks: list[tuple[Any, JsonPath, Any]] = [(data, (), validator())]
    initial = data.get("initialParticles") if isinstance(data, dict) else None
    if isinstance(initial, dict) and isinstance(initial.get("particles"), list):
        particles = initial["particles"]
        prefix: JsonPath = ("initialParticles", "particles")
        checks[0] = ({**data, "initialParticles": {**initial, "particles": []}}, (), validator())
        item_validator = definition_validator("explicitParticle")
        checks += [(item, (*prefix, i), item_validator) for i, item in enumerate(particles)
                   if not plainly_valid_particle(item)]
    error = first_error(checks, data, source, schema_root())
    if error is not None:
        raise error


# --------------------------------------------------------------------------- building


_MISSING = object()


def _value_at(document: Any, path: Sequence[Any]) -> Any:
    node = document
    for elem in path:
        if isinstance(node, dict) and isinstance(elem, str) and elem in node:
            node = node[elem]
        elif isinstance(node, list) and isinstance(elem, int) and 0 <= elem < len(node):
            node = node[elem]
        else:
            return _MISSING
    return node


def _built(source: str, path: JsonPath, make: Callable[[], Any], document: Any = None) -> Any:
    """``make()``, with a scene object's own error re-issued at ``path`` in ``source``,
    quoting the value as the file has it (``5``, not the model's ``5.0``)."""
    try:
        return make()
    except SceneError as exc:
        error = relocate(exc, source, path)
        if document is not None and error.path_elements is not None and exc.got is None:
            written = _value_at(document, error.path_elements)
            if written is not _MISSING and written == error.value:
                error = scene_error(source, error.path_elements, error.problem or "",
                                    value=written, expected=error.expected or "")
        raise error from None


def _vec3(values: Sequence[float]) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


def _build_initial(block: Mapping[str, Any], source: str, document: Any = None
                   ) -> InitialParticles:
    base: JsonPath = ("initialParticles",)
    if "particles" in block:
        for key in ("box", "massRange"):
            if key in block:
                raise scene_error(
                    source, (*base, key), "not allowed together with an explicit particles list",
                    value=block[key],
                    expected=f"either {key} (for count random particles) or particles, not both")
        particles = tuple(
            ExplicitParticle(
                position=_vec3(p["position"]),
                **({"velocity": _vec3(p["velocity"])} if "velocity" in p else {}),
                **({"mass": float(p["mass"])} if "mass" in p else {}),
                **({"fixed": bool(p["fixed"])} if "fixed" in p else {}),
            )
            for p in block["particles"]
        )
        count = int(block["count"]) if "count" in block else 0
        look = _initial_look(source, base, block, document)
        return _built(source, base,
                      lambda: InitialParticles(count=count, particles=particles, look=look),
                      document)
    kwargs: dict[str, Any] = {"look": _initial_look(source, base, block, document)}
    if "count" in block:
        kwargs["count"] = int(block["count"])
    if "box" in block:
        kwargs["box_min"], kwargs["box_max"] = (_vec3(block["box"]["min"]),
                                                _vec3(block["box"]["max"]))
    if "massRange" in block:
        kwargs["mass_range"] = tuple(float(v) for v in block["massRange"])
    return _built(source, base, lambda: InitialParticles(**kwargs), document)


def _initial_look(source, base, block, document) -> ParticleLook | None:
    if "look" not in block:
        return None
    return _built(source, (*base, "look"), lambda: ParticleLook.from_json(block["look"]),
                  document)


#: Frames an animated position is sampled at, between its first and last key, for framing.
PATH_SAMPLES = 64


def _path(point: Sequence[Any]) -> list[tuple[float, float]]:
    """The (x, y) places an animated point passes through (one place if it stands still)."""
    curves = [c for c in point[:2] if isinstance(c, Curve)]
    if not curves:
        return [(float(point[0]), float(point[1]))]
    lo = min(c.frames[0] for c in curves)
    hi = max(c.frames[1] for c in curves)
    out = []
    for k in range(PATH_SAMPLES + 1):
        t = lo + (hi - lo) * k / PATH_SAMPLES
        out.append(tuple(float(c(t)) if isinstance(c, Curve) else float(c) for c in point[:2]))
    return out


def _frame_points(initial: InitialParticles, forces: Iterable[Force],
                  emitters: Iterable[Emitter]) -> list[tuple[float, float]]:
    points = [(p.position[0], p.position[1]) for p in initial.particles]
    if not initial.particles and initial.count > 0:
        points += [initial.box_min[:2], initial.box_max[:2]]
    for f in forces:
        if f.kind.has_place:
            points += _path(f.position)
    for e in emitters:
        points += _path(e.position)
    return points or [(0.0, 0.0), (1.0, 1.0)]


def _build_render(block: Mapping[str, Any], points: Sequence[tuple[float, float]],
                  source: str) -> Render:
    from particles.scene.camera import OrthographicCamera

    kwargs: dict[str, Any] = {k: float(block[k]) for k in ("epsilon",) if k in block}
    if "exposure" in block:
        exposure = block["exposure"]
        kwargs["exposure"] = exposure if isinstance(exposure, str) else _built(
            source, ("render",), lambda: number_from_json(exposure, ("exposure",)))
    kwargs.update({k: block[k] for k in ("mode", "method", "tonemap") if k in block})
    if "resolution" in block:
        kwargs["resolution"] = (int(block["resolution"][0]), int(block["resolution"][1]))
    if "exposureFrames" in block:
        frames = block["exposureFrames"]
        if block.get("exposure") != "auto":
            raise scene_error(source, ("render", "exposureFrames"), "frames to choose an "
                              "exposure from, but the exposure is not \"auto\"", value=frames,
                              expected='exposure "auto" with exposureFrames, or no '
                                       'exposureFrames')
        kwargs["exposure_frames"] = (frames[0], frames[1]) if isinstance(frames, list) \
            and len(frames) == 2 else frames  # anything else: refused by the schema
    for key, field_name, cls in (("camera", "camera", CameraSpec), ("color", "color", ColorRamp),
                                 ("fade", "fade", Fade),
                                 ("motionBlur", "motion_blur", MotionBlur)):
        if key in block:
            kwargs[field_name] = _built(source, ("render", key),
                                        lambda b=block[key], c=cls: c.from_json(b))
    if isinstance(block.get("lights"), list):
        kwargs["lights"] = tuple(
            _built(source, ("render", "lights", i), lambda b=b: Light.from_json(b))
            if isinstance(b, dict) else b for i, b in enumerate(block["lights"]))
    if "ambient" in block:
        kwargs["ambient"] = block["ambient"]
    if "camera" in block:
        for key in ("center", "width"):
            if key in block:
                raise scene_error(source, ("render", key), "a camera replaces center and "
                                  "width", value=block[key], expected="either camera, or "
                                  "center and width")
        return _built(source, ("render",), lambda: Render(**kwargs))
    defaults = _built(source, ("render",), lambda: Render(**kwargs))
    view = OrthographicCamera.framing(
        points, defaults.resolution, defaults.epsilon,
        center=(float(block["center"][0]), float(block["center"][1])) if "center" in block
        else None,
        width=float(block["width"]) if "width" in block else None)
    auto_view = "center" not in block and "width" not in block
    return _built(source, ("render",), lambda: Render(**{**kwargs, "center": view.center,
                                                         "width": view.width,
                                                         "auto_view": auto_view}))


def _build(data: Mapping[str, Any], source: str) -> System:
    initial = _build_initial(data.get("initialParticles", {}), source, data)
    forces = tuple(_built(source, ("forces", i), lambda b=block: Force.from_json(b), data)
                   for i, block in enumerate(data.get("forces", [])))
    emitters = tuple(_built(source, ("emitters", i), lambda b=block: Emitter.from_json(b),
                            data)
                     for i, block in enumerate(data.get("emitters", [])))
    colliders = tuple(_built(source, ("colliders", i), lambda b=block: Collider.from_json(b),
                             data)
                      for i, block in enumerate(data.get("colliders", [])))
    block = data.get("integration", {})
    integration = _built(source, ("integration",), lambda: Integration(
        **{k: str(block[k]) for k in ("kernel", "precision") if k in block},
        **({"timestep": float(block["timestep"])} if "timestep" in block else {}),
        **({"substeps": int(block["substeps"])} if "substeps" in block else {}),
    ))
    render = _build_render(data.get("render", {}), _frame_points(initial, forces, emitters),
                           source)
    return _built(source, (), lambda: System(
        initial_particles=initial, forces=forces, emitters=emitters, colliders=colliders,
        integration=integration,
        render=render, **({"seed": int(data["seed"])} if "seed" in data else {})), data)


# --------------------------------------------------------------------------- public API


def _from_parsed(data: Any, source: str, text: str | None, folder: Path | None = None
                 ) -> System:
    plain = normalise(data, source, text)
    plain, files = _resolve_curve_files(plain, folder, source)
    try:
        _validate(plain, source)
        return _build(plain, source)
    except SceneError as exc:
        if files:
            raise _in_curve_file(exc, files) from None
        raise


def from_dict(data: dict[str, Any], source: str | None = None,
              folder: str | os.PathLike[str] | None = None) -> System:
    """Validate an already-parsed scene (camelCase keys, as in the file) and build it.

    ``source`` names the scene in error messages (``"<dict>"`` when omitted). Tuples are
    accepted where the file has lists. ``folder``: where its curve files are, each of
    which must be inside it as for a scene file's folder (default: none may be used; a
    dict has no folder of its own, and the current directory is an accident of where a
    program runs, so it is never assumed). Raises :class:`SceneError` on any problem.
    """
    return _from_parsed(data, source if source is not None else "<dict>", None,
                        Path(folder) if folder is not None else None)


def loads(text: str, source: str = "<string>", folder: str | os.PathLike[str] | None = None
          ) -> System:
    """Parse ``.psys`` JSON text and build it; ``source`` names it in error messages,
    ``folder`` is where its curve files are, each inside it (default: none may be
    used, as for :func:`from_dict`)."""
    if not isinstance(text, str):
        raise scene_error(source, TOP_LEVEL, "not text", value=text, got=json_type(text),
                          expected="a str of JSON text")
    return _from_parsed(_parse(text, source), source, text,
                        Path(folder) if folder is not None else None)


def load(path: str | os.PathLike[str]) -> System:
    """Read a ``.psys`` file; the returned ``System.source`` is its path."""
    file = Path(path)
    source = str(path)
    try:
        raw = _read_bytes(file, SCENE_FILE_LIMIT, "a scene file")
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise scene_error(source, TOP_LEVEL, f"cannot read the file ({reason})", value=source,
                          got=format_value(source),
                          expected="an existing, readable .psys file") from None
    return replace(loads(_decode(raw, source), source, folder=file.parent), source=file)
