"""One exception class per kind of failure, each subclassing the built-in it refines.

The CLI turns :class:`SceneError` (a user's bad scene or arguments) into a one-paragraph
message on stderr and exit code 2; the other classes exit with 1. None of them is shown
as a traceback to a user.
"""

from __future__ import annotations


class ParticlesError(Exception):
    """Base class of every error this package raises on purpose."""


class SceneError(ParticlesError, ValueError):
    """A ``.psys`` file (or a scene built in Python) is missing, malformed or impossible.

    ``path`` is the file, ``json_path`` the place inside it (``forces[2].falloff.max``),
    ``value`` the offending value and ``expected`` what would have been accepted.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        json_path: str | None = None,
        value: object = None,
        expected: str | None = None,
    ) -> None:
        self.path = path
        self.json_path = json_path
        self.value = value
        self.expected = expected
        super().__init__(message)


class DeviceError(ParticlesError, RuntimeError):
    """No usable OpenCL device, or the requested one does not exist or lacks a feature."""


class KernelBuildError(ParticlesError, RuntimeError):
    """An OpenCL program failed to compile; the message carries the build log."""


class SimulationError(ParticlesError, ArithmeticError):
    """The simulated state became non-finite or exploded; no frame is written from it."""


class PrecisionWarning(UserWarning):
    """The scene lies so far from the origin that float32 cannot resolve its motion."""
