"""The video: every written frame encoded while the run goes, ``.mp4`` or ``.webm``.

Each frame goes through the scene's tonemap to 8-bit display values (as an 8-bit PNG
frame does, :func:`particles.sinks.png.to_pixels`), as RGB (a grey frame's one channel
three times), to an ``ffmpeg`` process reading raw frames on its standard input: the
binary that ``imageio-ffmpeg`` bundles (the ``video`` extra), so that no system ffmpeg
is needed. One video frame per simulated frame, at ``fps`` frames per second.

- ``.mp4``: H.264 (libx264, ``-crf 18``, preset ``medium``), ``+faststart``;
- ``.webm``: VP9 (libvpx-vp9, ``-crf 31``, constant quality).

Both are 4:2:0 (``yuv420p``, what every player decodes), BT.709 limited range and
tagged so. 4:2:0 needs an even width and height: an odd one gets one black column (on
the right) or row (at the bottom), never a rescaled picture. The encoder runs in its own
process group (Ctrl-C reaches this process only, which then stops the encoder), and the
file is in place only when the run ended well (:mod:`particles.sinks.whole`).
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from particles.errors import OptionalDependencyError, ParticlesError, SimulationError
from particles.messages import shown
from particles.resources import require
from particles.sinks.base import IMAGE, FrameOutput
from particles.sinks.whole import WholeFileSink

if TYPE_CHECKING:
    from particles.scene.model import System

FEATURE = "a video (--video)"
#: Bytes of the encoder's own messages kept for an error report.
LOG_TAIL = 2000


@dataclass(frozen=True)
class Container:
    """How a video of one extension is encoded: ffmpeg's muxer, encoder and options."""

    muxer: str
    codec: str
    options: tuple[str, ...]


#: The video formats, by the extension ``run --video`` takes.
CONTAINERS: dict[str, Container] = {
    ".mp4": Container("mp4", "libx264",
                      ("-preset", "medium", "-crf", "18", "-movflags", "+faststart")),
    ".webm": Container("webm", "libvpx-vp9",
                       ("-crf", "31", "-b:v", "0", "-deadline", "good", "-cpu-used", "4",
                        "-row-mt", "1")),
}


def even_size(width: int, height: int) -> tuple[int, int]:
    """The video's size for frames of ``width`` x ``height``: each rounded up to even."""
    return width + width % 2, height + height % 2


def video_frame(image: np.ndarray, tonemap: str, size: tuple[int, int]) -> np.ndarray:
    """One frame as the encoder reads it: (h, w, 3) uint8 RGB of ``size`` (w, h), the
    image through ``tonemap`` at its top left, black in a padding column or row."""
    from particles.sinks.png import to_pixels

    img = np.asarray(image)
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValueError(f"a frame must be (h, w) greyscale or (h, w, 3) RGB, got shape "
                         f"{img.shape}")
    pixels = to_pixels(img, 8, tonemap)
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[:, :, None], 3, axis=2)
    w, h = size
    if pixels.shape[0] > h or pixels.shape[1] > w:
        raise ValueError(f"a {pixels.shape[1]} x {pixels.shape[0]} frame does not fit the "
                         f"{w} x {h} video")
    if pixels.shape[:2] != (h, w):
        pixels = np.pad(pixels, ((0, h - pixels.shape[0]), (0, w - pixels.shape[1]), (0, 0)))
    return np.ascontiguousarray(pixels)


def ffmpeg_exe() -> str:
    """The ffmpeg binary imageio-ffmpeg bundles (or the one IMAGEIO_FFMPEG_EXE names)."""
    require("imageio_ffmpeg", "video", FEATURE)
    import imageio_ffmpeg

    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as exc:  # a platform without a bundled binary, and none installed
        raise OptionalDependencyError(f"{FEATURE} needs ffmpeg, which imageio-ffmpeg did not "
                                      f"find: {exc}".replace("\n", " ")) from None


def ffmpeg_command(exe: str, target: Path, size: tuple[int, int], fps: float,
                   container: Container) -> list[str]:
    """The encoder's command line: raw RGB frames of ``size`` on stdin into ``target``."""
    rate = str(Fraction(fps).limit_denominator(10_000))
    w, h = size
    return [exe, "-hide_banner", "-loglevel", "error", "-y",
            "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-framerate", rate,
            "-i", "pipe:0", "-an",
            "-vf", "scale=out_color_matrix=bt709:out_range=tv,format=yuv420p,setparams="
                   "range=tv:colorspace=bt709:color_primaries=bt709:color_trc=bt709",
            "-c:v", container.codec, *container.options,
            "-r", rate, "-f", container.muxer, str(target)]


class VideoSink(WholeFileSink):
    """Every written frame into one video, ``path`` (``.mp4`` or ``.webm``), at ``fps``."""

    needs = frozenset({IMAGE})
    what = "the video"
    label = "video"
    option = "--video"
    suffixes = tuple(CONTAINERS)

    def __init__(self, path: Path, *, fps: float = 24.0, overwrite: bool = False) -> None:
        require("imageio_ffmpeg", "video", FEATURE)
        super().__init__(path, overwrite=overwrite)
        self.fps = float(fps)
        self.size = (0, 0)
        self._tonemap = "clip"
        self._process: subprocess.Popen | None = None
        self._log = None

    def check(self, system: System, first: int, last: int) -> None:
        ffmpeg_exe()
        super().check(system, first, last)

    def start(self, system: System, tmp: Path, first: int, last: int) -> None:
        self.size = even_size(*system.render.resolution)
        self._tonemap = system.render.tonemap
        command = ffmpeg_command(ffmpeg_exe(), tmp, self.size, self.fps,
                                 CONTAINERS[self.path.suffix.lower()])
        self._log = tempfile.TemporaryFile()
        # Its own process group: Ctrl-C interrupts the run, which then stops the encoder,
        # rather than reaching the encoder too (which would finish a file of its own).
        group = ({"creationflags": subprocess.CREATE_NEW_PROCESS_GROUP} if os.name == "nt"
                 else {"start_new_session": True})
        try:
            self._process = subprocess.Popen(command, stdin=subprocess.PIPE,
                                             stdout=subprocess.DEVNULL, stderr=self._log,
                                             **group)
        except OSError as exc:
            raise ParticlesError(f"{shown(self.path)}: cannot start ffmpeg ({command[0]}) for the "
                                 f"video: {exc.strerror}.") from None

    def write(self, out: FrameOutput) -> None:
        assert self._process is not None and out.image is not None
        try:
            frame = video_frame(out.image, self._tonemap, self.size)
        except ValueError as exc:
            raise SimulationError(f"frame {out.frame}: {exc}") from None
        try:
            self._process.stdin.write(memoryview(frame).cast("B"))
        except (BrokenPipeError, OSError):
            self._process.wait()
            raise self._failure() from None

    def finish(self) -> None:
        assert self._process is not None
        try:
            self._process.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        code = self._process.wait()
        if code != 0:
            raise self._failure()
        self._process = None
        self._close_log()

    def abort(self) -> None:
        process, self._process = self._process, None
        if process is not None:
            if process.poll() is None:
                process.kill()
            try:
                process.stdin.close()
            except (BrokenPipeError, OSError):
                pass
            process.wait()
        self._close_log()

    def _failure(self) -> ParticlesError:
        code = self._process.returncode if self._process is not None else None
        said = ""
        if self._log is not None:
            self._log.seek(0)
            said = self._log.read().decode("utf-8", "replace").strip()[-LOG_TAIL:]
        said = " ".join(said.split()) or "no message"
        return ParticlesError(f"{shown(self.path)}: ffmpeg failed encoding the video (exit code "
                              f"{code}): {said}")

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None
