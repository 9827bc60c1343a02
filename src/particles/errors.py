"""One exception class per kind of failure, each subclassing the built-in it refines.

The CLI turns :class:`SceneError` (a user's bad scene or arguments) into a one-paragraph
message on stderr and exit code 2; the other classes exit with 1. None of them is shown
as a traceback to a user.
"""

from __future__ import annotations

#: The ``json_path`` of errors about the document as a whole.
TOP_LEVEL = "(top level)"


class ParticlesError(Exception):
    """Base class of every error this package raises on purpose."""


class SceneError(ParticlesError, ValueError):
    """A ``.psys`` file (or a scene built in Python) is missing, malformed or impossible.

    ``path`` is the file, ``json_path`` the place inside it (``forces[2].falloff.max``),
    ``value`` the offending value and ``expected`` what would have been accepted.
    Errors built by :func:`particles.scene.validation.scene_error` also keep
    ``problem`` and ``got``, the parts of their one-paragraph message, so that an error
    found inside one object of a scene can be re-issued at its place in the whole file
    (:meth:`at`).
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        json_path: str | None = None,
        value: object = None,
        expected: str | None = None,
        problem: str | None = None,
        got: str | None = None,
        path_elements: tuple[str | int, ...] | None = None,
    ) -> None:
        self.path = path
        self.json_path = json_path
        self.value = value
        self.expected = expected
        self.problem = problem
        self.got = got
        self.path_elements = path_elements
        super().__init__(message)


class CheckpointError(SceneError):
    """A run cannot be resumed from a checkpoint: there is none, it is not whole, or it
    is of another scene, seed, device or package version (``run --resume``)."""


class DeviceError(ParticlesError, RuntimeError):
    """No usable OpenCL device, or the requested one does not exist or lacks a feature."""


class KernelBuildError(ParticlesError, RuntimeError):
    """An OpenCL program failed to compile; the message carries the build log."""


class SimulationError(ParticlesError, ArithmeticError):
    """The simulated state became non-finite or exploded; no frame is written from it."""


class OptionalDependencyError(ParticlesError, ImportError):
    """A feature needs an optional extra that is not installed (``pip install "particles[X]"``)."""


class PrecisionWarning(UserWarning):
    """The scene lies so far from the origin that float32 cannot resolve its motion."""


class OutputError(ParticlesError, OSError):
    """Writing an output failed during the run (a full disk, an I/O error, a permission
    taken away): the message names the file and the operating system's reason, and says
    what was kept. ``errno``, ``strerror`` and ``filename`` are those of the failure."""

    def __init__(self, message: str, *, errno: int | None = None, strerror: str | None = None,
                 filename: str | None = None) -> None:
        super().__init__(message)
        self.errno = errno
        self.strerror = strerror
        self.filename = filename

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT (Ctrl-C) or SIGTERM, at a frame boundary.

    A :class:`KeyboardInterrupt` (so that ``except Exception`` never swallows it);
    ``signal`` is the signal's number, :attr:`exit_code` the CLI's exit code (128 + it),
    ``frame`` the last frame every output had when the run stopped (None: it stopped
    before its first frame) and ``written`` what is on disk, in words (one item per
    output that kept files)."""

    def __init__(self, signal: int = 2, frame: int | None = None,
                 written: tuple[str, ...] = ()) -> None:
        super().__init__(signal)
        self.signal = signal
        self.frame = frame
        self.written = tuple(written)

    @property
    def exit_code(self) -> int:
        return 128 + self.signal

    def __str__(self) -> str:
        where = ("before the first frame" if self.frame is None
                 else f"at frame {self.frame}")
        kept = "; ".join(self.written) if self.written else "nothing written"
        return f"interrupted {where}; {kept}"
