"""What a scene compiles, launches and transfers, decided before anything runs.

The plan is derived from the scene and the device's traits alone
(:class:`~particles.runtime.traits.DeviceTraits`), and
:class:`particles.simulation.Simulation` executes exactly this plan: it builds the
programs listed here with exactly these defines and dispatches the launches listed
here, its renderer runs the written-frame launches its rasteriser listed, so what
``particles-sim plan`` prints is what a run does (tests/test_plan.py compares them on
every scene in ``systems/``). A scene pays only for what it contains: no pair-force
kernel without ``nbody``/``boids``, no spawn kernel and no per-frame upload without
emitters, no upload of force parameters after the start while nothing changes over
time, no copy back in a frame that writes nothing.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

from particles.messages import shown
from particles.runtime.defines import Define, define_flags
from particles.scene.model import System

#: When a launch or a transfer happens.
START, FRAME, SUBSTEP, WRITTEN = "start", "frame", "substep", "written frame"
#: A transfer of a run's checkpoints (particles.checkpoint): every few frames of a run.
CHECKPOINT = "checkpoint"
#: When check.cl is built: written frames check the state on the projection's pass.
CHECK_ONLY = "on a check without a frame"
#: What a launch does in the step, which says how the stepper runs it
#: (particles.engine.stepper): the frame's births, one launch of an evaluation of the
#: pairwise forces, an integrator stage, the integrator's start; the renderer's own.
SPAWN, PAIRS, STAGE, STARTUP, RENDER = "spawn", "pairs", "stage", "startup", "render"


@dataclass(frozen=True)
class Footprint:
    """The memory a part of a run holds at once: bytes on the device, bytes of the
    host's, and the largest single device buffer (devices cap one allocation)."""

    device: int = 0
    host: int = 0
    largest: int = 0

    def __add__(self, other: Footprint) -> Footprint:
        return Footprint(self.device + other.device, self.host + other.host,
                         max(self.largest, other.largest))

    @classmethod
    def buffers(cls, *sizes: int, host: int = 0) -> Footprint:
        """Device buffers of ``sizes`` bytes, and ``host`` bytes of the host's."""
        return cls(sum(sizes), host, max(sizes, default=0))


@dataclass(frozen=True)
class ProgramBuild:
    """One ``.cl`` file built with one set of ``-D`` defines (the device's choices
    included: exactly what is built)."""

    source: str
    defines: dict[str, Define]
    when: str = "at start"


@dataclass(frozen=True)
class Launch:
    """A kernel enqueued ``times`` times per start, frame, substep or written frame.

    ``pair_at``: for ``pair_forces``, the positions it reads (``pos`` or ``stage_pos``);
    ``cached``: skipped when the previous step left valid pairwise forces behind;
    ``rk_stage``: the stage argument of ``rk4_stage``; ``condition``: when a launch
    listed here is skipped (said in words; counted by the tests); ``role``: what it
    does in the step (:data:`SPAWN`, :data:`PAIRS`, :data:`STAGE`, :data:`STARTUP`,
    :data:`RENDER`)."""

    kernel: str
    source: str
    per: str
    work_items: str
    pair_at: str | None = None
    cached: bool = False
    rk_stage: int | None = None
    times: int = 1
    condition: str = ""
    #: The last launch of an evaluation of the pairwise forces.
    closes_pairs: bool = False
    role: str = RENDER
    #: An integrator stage that changes positions (the pairwise forces go stale).
    moves_positions: bool = True

    @property
    def note(self) -> str:
        notes = []
        if self.pair_at == "stage_pos":
            notes.append("at the stage positions")
        if self.cached:
            notes.append("only on the first step and after births")
        if self.condition:
            notes.append(self.condition)
        return f" [{'; '.join(notes)}]" if notes else ""


@dataclass(frozen=True)
class Transfer:
    """Bytes crossing between host and device: once ``per`` start, or on average each
    frame (``per`` frame: every frame; written frame: frames that write output)."""

    what: str
    direction: str  # "host->device" or "device->host"
    bytes: float
    per: str
    when: str = ""


@dataclass(frozen=True)
class PlanPart:
    """What one stage of the pipeline (a rasteriser, say) adds to the plan."""

    programs: tuple[ProgramBuild, ...] = ()
    launches: tuple[Launch, ...] = ()
    transfers: tuple[Transfer, ...] = ()


@dataclass(frozen=True)
class FramePlan:
    system: System = field(repr=False)
    device: str
    real_bytes: int
    programs: tuple[ProgramBuild, ...]
    launches: tuple[Launch, ...]
    transfers: tuple[Transfer, ...]
    bytes_per_particle: int
    #: The rasteriser written frames use (``exact`` or ``splat``) and why.
    render_method: str = "exact"
    render_reason: str = ""
    #: What the run simulates once before its first written frame, in words (none: ()).
    preroll: tuple[str, ...] = ()

    def source_defines(self, source: str) -> dict[str, Define]:
        return next(p.defines for p in self.programs if p.source == source)

    @property
    def kernels(self) -> tuple[str, ...]:
        """Kernels launched every frame, in order (those of start and output aside)."""
        return tuple(lc.kernel for lc in self.launches if lc.per in (FRAME, SUBSTEP))

    def launches_per_frame(self, steady: bool = True) -> dict[str, int]:
        """Launches of each kernel in a frame without output (``steady``: cached ones skipped)."""
        substeps = self.system.integration.substeps
        counts: dict[str, int] = {}
        for lc in self.launches:
            if lc.per not in (FRAME, SUBSTEP) or (steady and lc.cached):
                continue
            n = lc.times * (substeps if lc.per == SUBSTEP else 1)
            counts[lc.kernel] = counts.get(lc.kernel, 0) + n
        return counts

    def launches_per_written_frame(self) -> dict[str, int]:
        """Launches of each kernel that writing a frame adds (check and render)."""
        counts: dict[str, int] = {}
        for lc in self.launches:
            if lc.per == WRITTEN:
                counts[lc.kernel] = counts.get(lc.kernel, 0) + lc.times
        return counts

    def bytes_per_frame(self, direction: str, writing: bool) -> float:
        """Bytes one frame moves in ``direction`` (``writing``: a frame that is written)."""
        substeps = self.system.integration.substeps
        total = 0.0
        for t in self.transfers:
            if t.direction != direction:
                continue
            if t.per == FRAME or (writing and t.per == WRITTEN):
                total += t.bytes
            elif t.per == SUBSTEP:
                total += t.bytes * substeps
        return total

    def bytes_at_start(self, direction: str) -> float:
        return sum(t.bytes for t in self.transfers if t.direction == direction and t.per == START)

    def to_dict(self) -> dict:
        return {
            "scene": str(self.system.source) if self.system.source else None,
            "device": self.device,
            "precision": self.system.integration.precision,
            "bytes_per_particle": self.bytes_per_particle,
            "render_method": self.render_method,
            "programs": [asdict(p) for p in self.programs],
            "launches": [asdict(lc) for lc in self.launches],
            "transfers": [asdict(t) for t in self.transfers],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def describe(self) -> str:
        s = self.system
        substeps = s.integration.substeps
        lines = [
            f"scene: {shown(s.source) if s.source else '<in memory>'}",
            f"device: {self.device}",
            f"particles at start: {s.initial_particles.total}; emitters: {len(s.emitters)}; "
            f"forces: {', '.join(f.kernel for f in s.forces) or 'none'}",
            f"integration: {s.integration.kernel}, timestep {s.integration.timestep}, "
            f"{substeps} substep(s) per frame, {s.integration.precision}; "
            f"{self.bytes_per_particle} B of device state per particle",
            f"rendering: {self.render_method} ({self.render_reason})",
            *self.preroll,
            "",
            "compiled:",
        ]
        for p in self.programs:
            lines.append(f"  {p.source:<24} {p.when:<26} {' '.join(define_flags(p.defines))}")
        lines += ["", "launched:"]
        for lc in self.launches:
            if lc.per == SUBSTEP:
                count = lc.times * substeps
                per = "per frame" + (f" ({lc.times} per substep)" if substeps > 1 else "")
            else:
                count, per = lc.times, f"per {lc.per}"
            lines.append(f"  {count} x {lc.kernel:<14} {per:<26} ({lc.source}) over "
                         f"{lc.work_items}{lc.note}")
        lines += ["", "host <-> device:"]
        for t in self.transfers:
            per = {START: "once, at start", FRAME: "per frame", SUBSTEP: "per substep",
                   WRITTEN: "per written frame", CHECKPOINT: "per checkpoint"}[t.per]
            when = f"; {t.when}" if t.when else ""
            lines.append(f"  {t.direction}  {t.bytes:>12,.0f} B  {per}: {t.what}{when}")
        down, up = "device->host", "host->device"
        written = self.bytes_per_frame(down, True) - self.bytes_per_frame(down, False)
        lines.append(
            f"  each frame without output: {self.bytes_per_frame(up, False):,.0f} B up, "
            f"{self.bytes_per_frame(down, False):,.0f} B down; a written frame adds "
            f"{written:,.0f} B down"
        )
        return "\n".join(lines)



#: The kernels that compute pairwise forces, in the order a pair evaluation runs them.
GRID_KERNELS = ("grid_count", "grid_scan", "grid_scatter", "grid_sort", "grid_boids")
PAIR_KERNELS = ("pair_forces", *GRID_KERNELS)
