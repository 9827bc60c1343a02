"""The clock of a run: frames, simulated time, steps and the timestep."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Clock:
    """Where a run stands in time. ``dt`` and ``dt_prev`` are in the device's reals
    (the steps the kernels take); ``time`` sums them, so it is the device's time."""

    real: type = field(repr=False)
    #: The integration step, as given (a Python float).
    timestep: float
    #: Frames simulated so far.
    frame: int = 0
    time: float = 0.0
    step_index: int = 0

    def __post_init__(self) -> None:
        self.dt = self.real(self.timestep)
        self.dt_prev = self.dt

    def set_timestep(self, value: float) -> None:
        self.timestep = float(value)
        self.dt = self.real(value)

    def stepped(self) -> None:
        """One step taken (of ``dt``)."""
        self.dt_prev = self.dt
        self.time += float(self.dt)  # the step the device took, in its precision
        self.step_index += 1

    @property
    def shown_frame(self) -> int:
        """The death index the kernels compare: the last frame a particle is seen at,
        so the state at time t shows the particles with t - 1 < death (t = frame)."""
        return self.frame - 1

    def to_meta(self) -> dict[str, float | int]:
        return {"frame": int(self.frame), "time": float(self.time),
                "step_index": int(self.step_index), "timestep": float(self.timestep),
                "dt": float(self.dt), "dt_prev": float(self.dt_prev)}

    def restore(self, meta: dict) -> None:
        """The clock of a checkpoint's metadata (checked by particles.checkpoint)."""
        self.frame = int(meta["frame"])
        self.time = float(meta["time"])
        self.step_index = int(meta["step_index"])
        self.timestep = float(meta["timestep"])
        self.dt = self.real(meta["dt"])
        self.dt_prev = self.real(meta["dt_prev"])
