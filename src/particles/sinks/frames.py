"""Frame sequences: ``frame_0001.png`` (8- or 16-bit PNG) or ``frame_0001.exr`` ... into
a folder, one image per frame, encoded off the simulation's thread.

One sink, :class:`FrameSequenceSink`, parametrised by a :class:`FrameFormat` (file
extension, encoder, what it reads from the device); the folder rules (numbering,
atomic files, never replacing an earlier run's frames without ``overwrite``, and with
it leaving exactly this run's sequence) are :mod:`particles.sinks.sequence`'s.

- ``png8`` (the default): 8-bit PNG through the scene's tonemap; greyscale (``L``) for
  a grey scene, RGB for a colour one.
- ``png16``: the same at 16 bits per sample.
- ``exr``: OpenEXR, linear float32 ``Y`` or ``R``, ``G``, ``B``, plus ``Z`` (depth) when
  the simulation renders depth, and ``A`` (premultiplied alpha) in a scene composited
  "over" (:mod:`particles.sinks.exr`; the ``exr`` extra).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from particles.errors import SceneError
from particles.messages import shown
from particles.resources import require
from particles.sinks.base import ALPHA, DEPTH, IMAGE, FrameOutput
from particles.sinks.sequence import MAX_PENDING_FRAMES as MAX_PENDING_FRAMES
from particles.sinks.sequence import NumberedFilesSink, numbered_name

if TYPE_CHECKING:
    from particles.scene.model import System


def _png(bits: int, path: Path, image, depth, alpha, tonemap: str, replace: bool = True
         ) -> None:
    from particles.sinks.png import write_png

    write_png(path, image, bits=bits, tonemap=tonemap, replace=replace)


def _exr(path: Path, image, depth, alpha, tonemap: str, replace: bool = True) -> None:
    from particles.sinks.exr import write_exr

    write_exr(path, image, depth, alpha, replace=replace)


@dataclass(frozen=True)
class FrameFormat:
    """How one frame becomes one file."""

    name: str
    extension: str
    #: encode(path, image, depth, alpha, tonemap, replace): write the file whole (atomically;
    #: replace=False: never over an existing file, FileExistsError then).
    encode: Callable[..., None]
    needs: frozenset[str] = frozenset({IMAGE})
    #: (module, extra) of an optional dependency, or None.
    requires: tuple[str, str] | None = None
    #: A few words for the summary ("16-bit PNG frames").
    label: str = "frames"


#: The frame formats, by the name ``run --format`` takes.
FORMATS: dict[str, FrameFormat] = {
    "png8": FrameFormat("png8", "png", partial(_png, 8)),
    "png16": FrameFormat("png16", "png", partial(_png, 16), label="16-bit PNG frames"),
    "exr": FrameFormat("exr", "exr", _exr, frozenset({IMAGE, DEPTH, ALPHA}), ("OpenEXR", "exr"),
                       label="EXR frames"),
}


def frame_format(name: str) -> FrameFormat:
    """The :class:`FrameFormat` called ``name``; a SceneError naming the choices else."""
    if name not in FORMATS:
        raise SceneError(f"format: got {name!r}; expected one of {', '.join(FORMATS)}.",
                         value=name, expected=f"one of {', '.join(FORMATS)}")
    return FORMATS[name]


def require_format(fmt: FrameFormat) -> None:
    """A one-line OptionalDependencyError when ``fmt``'s extra is not installed."""
    if fmt.requires is not None:
        module, extra = fmt.requires
        require(module, extra, f"--format {fmt.name}")


def frame_name(number: int, extension: str = "png") -> str:
    """``frame_0001.png``: zero-padded to four digits, more only past 9999."""
    return numbered_name("frame", number, extension)


class FrameSequenceSink(NumberedFilesSink):
    """One image per frame into ``folder``, in ``format`` (a name of :data:`FORMATS`)."""

    prefix = "frame"
    what = "frames"
    option = "-o DIR"

    def __init__(self, folder: Path, format: str = "png8", *, overwrite: bool = False) -> None:
        self.format = frame_format(format)
        require_format(self.format)
        self.extension = self.format.extension
        self.needs = self.format.needs
        self._tonemap = "clip"
        super().__init__(folder, overwrite=overwrite)

    def check(self, system: System, first: int, last: int) -> None:
        require_format(self.format)
        super().check(system, first, last)

    def open(self, system: System, first: int, last: int) -> None:
        self._tonemap = system.render.tonemap
        super().open(system, first, last)

    def payload(self, out: FrameOutput):
        assert out.image is not None
        return out.image, out.depth, out.alpha

    def encode(self, path: Path, payload) -> None:
        image, depth, alpha = payload
        self.format.encode(path, image, depth, alpha, self._tonemap, self.overwrite)

    def summary(self) -> str:
        return f"{self.format.label} in {shown(self.folder)}"
