"""What a run writes: the registries of output formats, and :func:`build_sinks`.

One registry per choice a user makes, each the single list that ``particles-sim run``'s
choices, :meth:`Simulation.run` and ``docs/outputs.md`` follow (``tests/test_outputs.py``
checks that they agree):

- :data:`~particles.sinks.frames.FORMATS`: the frame files (``--format``);
- :data:`~particles.sinks.video.CONTAINERS`: the video, by extension (``--video``);
- :data:`CACHE_FORMATS`: the point caches (``--cache-format``).

An output with an optional dependency names it as ``(module, extra)``; a missing one
is a one-line :class:`~particles.errors.OptionalDependencyError` naming the extra,
raised when the sink is built, before anything is simulated.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from particles.errors import SceneError
from particles.messages import shown
from particles.sinks.base import Sink
from particles.sinks.energy_log import EnergyLogSink
from particles.sinks.frames import FORMATS, FrameSequenceSink, frame_format
from particles.sinks.usd import SUFFIXES as USD_SUFFIXES
from particles.sinks.video import CONTAINERS, VideoSink

PathLike = str | os.PathLike[str]


def _usd(path: Path, fps: float, overwrite: bool) -> Sink:
    from particles.sinks.usd import UsdCacheSink

    return UsdCacheSink(path, fps=fps, overwrite=overwrite)


def _ply(path: Path, fps: float, overwrite: bool) -> Sink:
    from particles.sinks.ply import PlyCacheSink

    return PlyCacheSink(path, overwrite=overwrite)


@dataclass(frozen=True)
class CacheFormat:
    """One kind of point cache (``--cache-format``)."""

    name: str
    #: The extensions of a cache of this format (lower case); empty: it is a folder.
    suffixes: tuple[str, ...]
    #: make(path, fps, overwrite): the sink.
    make: Callable[[Path, float, bool], Sink]
    #: (module, extra) of its optional dependency.
    requires: tuple[str, str]
    #: What it writes, for messages.
    description: str


#: The point caches, by the name ``run --cache-format`` takes.
CACHE_FORMATS: dict[str, CacheFormat] = {
    "usd": CacheFormat("usd", USD_SUFFIXES, _usd, ("pxr", "usd"),
                       "one USD file (.usd, .usdc, .usda)"),
    "ply": CacheFormat("ply", (), _ply, ("plyfile", "ply"),
                       "a folder of points_0001.ply ..."),
}

#: The video's optional dependency, (module, extra).
VIDEO_REQUIRES = ("imageio_ffmpeg", "video")


def optional_dependencies() -> dict[str, str]:
    """Every extra an output can need, with the module it provides."""
    found = [f.requires for f in FORMATS.values() if f.requires is not None]
    found += [f.requires for f in CACHE_FORMATS.values()] + [VIDEO_REQUIRES]
    return {extra: module for module, extra in sorted(found, key=lambda r: r[1])}


def _file_suffixes() -> set[str]:
    return {s for f in CACHE_FORMATS.values() for s in f.suffixes} | {".ply"}


def cache_format_for(path: PathLike, name: str | None = None) -> CacheFormat:
    """The cache format of ``path``: ``name`` when given (checked against the path),
    else from the extension (``.usd``, ``.usdc``, ``.usda``: usd); a path without one,
    or an existing folder, is a PLY cache folder. Anything else is refused."""
    path = Path(path)
    suffix = path.suffix.lower()
    if name is not None:
        if name not in CACHE_FORMATS:
            raise SceneError(f"cache format: got {name!r}; expected one of "
                             f"{', '.join(CACHE_FORMATS)}.", value=name,
                             expected=f"one of {', '.join(CACHE_FORMATS)}")
        fmt = CACHE_FORMATS[name]
        if fmt.suffixes and suffix not in fmt.suffixes:
            raise SceneError(
                f"{shown(path)}: a {name} cache is {fmt.description}; expected a path ending in "
                f"{' or '.join(fmt.suffixes)}.", path=str(path), value=path.suffix,
                expected=" or ".join(fmt.suffixes))
        if not fmt.suffixes and suffix in _file_suffixes() and not path.is_dir():
            raise SceneError(
                f"{shown(path)}: a {name} cache is {fmt.description}; expected a folder name, "
                f"not a file's (--cache DIR).", path=str(path), expected="a folder")
        return fmt
    for fmt in CACHE_FORMATS.values():
        if suffix in fmt.suffixes:
            return fmt
    if not suffix or path.is_dir():
        return CACHE_FORMATS["ply"]
    raise SceneError(
        f"{shown(path)}: cannot tell the cache format from {path.suffix!r}; expected a USD file "
        f"({', '.join(USD_SUFFIXES)}) or a folder, or --cache-format "
        f"({', '.join(CACHE_FORMATS)}).", path=str(path), value=path.suffix,
        expected="a .usd/.usdc/.usda file, a folder or --cache-format")


def checked_fps(fps: object) -> float:
    """``fps`` as a float, refused unless finite and > 0."""
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (
            math.isfinite(fps) and fps > 0):
        raise SceneError(f"fps: got {fps!r}; expected a finite number of frames per second "
                         f"> 0.", value=fps, expected="a finite number > 0")
    return float(fps)


def build_sinks(out: PathLike | None = None, *, format: str = "png8",
                video: PathLike | None = None, fps: float = 24.0,
                cache: PathLike | None = None, cache_format: str | None = None,
                overwrite: bool = False, energy_log: PathLike | None = None,
                resume: bool = False) -> list[Sink]:
    """The sinks of a run (the arguments of :meth:`Simulation.run`): frame files into
    folder ``out`` (None: none) in ``format``; a ``video``; a point ``cache``; an
    ``energy_log``; ``resume``: they continue an interrupted run (particles.checkpoint;
    an output that cannot is refused). Raises, before anything is created, on a bad
    choice or a missing optional dependency."""
    fps = checked_fps(fps)
    frame_format(format)
    sinks: list[Sink] = []
    if out is not None:
        if str(out) == "":
            raise ValueError("run(out=...) needs a folder name (None: write no frames)")
        sinks.append(FrameSequenceSink(Path(out), format, overwrite=overwrite))
    if video is not None:
        sinks.append(VideoSink(Path(video), fps=fps, overwrite=overwrite))
    if cache is not None:
        fmt = cache_format_for(cache, cache_format)
        sinks.append(fmt.make(Path(cache), fps, overwrite))
    elif cache_format is not None:
        raise SceneError(f"cache format {cache_format!r} given without a cache; expected "
                         f"--cache PATH (cache=...) too.", value=cache_format,
                         expected="a cache path")
    if energy_log is not None:
        sinks.append(EnergyLogSink(Path(energy_log), overwrite=overwrite))
    if resume:
        resumable_or_refuse(sinks)
        for sink in sinks:
            sink.resume = True
    return sinks


def checkpoint_folder(sinks: list[Sink]) -> Path | None:
    """Where a run keeps its checkpoint by default: its first folder of numbered files
    (the frames, else a PLY cache); None when it writes none."""
    for sink in sinks:
        if getattr(sink, "resumable", False) and getattr(sink, "folder", None) is not None:
            return Path(sink.folder)
    return None


__all__ = ["CACHE_FORMATS", "CONTAINERS", "FORMATS", "CacheFormat", "build_sinks",
           "cache_format_for", "checked_fps", "checkpoint_folder", "optional_dependencies"]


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
