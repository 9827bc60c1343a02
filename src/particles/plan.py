"""What a scene compiles, launches and transfers each frame, decided before anything runs.

The plan is derived from the scene alone, and :class:`particles.simulation.Simulation`
executes exactly this plan (it dispatches the launches listed here), so what
``particles-sim plan`` prints is what a run does. A scene pays only for what it
contains: no pair-force kernel without ``nbody``/``boids``, no spawn kernel and no
per-frame upload without emitters, no copy back in a frame that writes nothing.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

from particles.forces import Define, pair_force_defines, point_force_params
from particles.integrators import INTEGRATORS
from particles.scene.model import GRAVITATIONAL_CONSTANT, System


@dataclass(frozen=True)
class ProgramBuild:
    """One ``.cl`` file built with one set of ``-D`` defines."""

    source: str
    defines: dict[str, Define]
    when: str = "at start"


@dataclass(frozen=True)
class Launch:
    """A kernel enqueued once ``per`` start, frame, substep or written frame.

    ``pair_at``: for ``pair_forces``, the positions it reads (``pos`` or ``stage_pos``);
    ``cached``: skipped when the previous step left valid pairwise forces behind;
    ``rk_stage``: the stage argument of ``rk4_stage``.
    """

    kernel: str
    source: str
    per: str  # "start", "frame", "substep" or "written frame"
    work_items: str
    pair_at: str | None = None
    cached: bool = False
    rk_stage: int | None = None

    @property
    def note(self) -> str:
        notes = []
        if self.pair_at == "stage_pos":
            notes.append("at the stage positions")
        if self.cached:
            notes.append("only on the first step and after births")
        return f" [{'; '.join(notes)}]" if notes else ""


@dataclass(frozen=True)
class Transfer:
    """Bytes crossing between host and device, on average, each frame."""

    what: str
    direction: str  # "host->device" or "device->host"
    bytes_per_frame: float
    when: str


@dataclass(frozen=True)
class FramePlan:
    system: System = field(repr=False)
    real_bytes: int
    programs: tuple[ProgramBuild, ...]
    launches: tuple[Launch, ...]
    transfers: tuple[Transfer, ...]
    bytes_per_particle: int

    def source_defines(self, source: str) -> dict[str, Define]:
        return next(p.defines for p in self.programs if p.source == source)

    @property
    def kernels(self) -> tuple[str, ...]:
        """Kernels launched every frame, in order (those of start and output aside)."""
        return tuple(lc.kernel for lc in self.launches if lc.per in ("frame", "substep"))

    def launches_per_frame(self, steady: bool = True) -> dict[str, int]:
        """Launches of each kernel in a frame without output (``steady``: cached ones skipped)."""
        substeps = self.system.integration.substeps
        counts: dict[str, int] = {}
        for lc in self.launches:
            if lc.per not in ("frame", "substep") or (steady and lc.cached):
                continue
            counts[lc.kernel] = counts.get(lc.kernel, 0) + (substeps if lc.per == "substep" else 1)
        return counts

    def bytes_per_frame(self, direction: str, writing: bool) -> float:
        return sum(
            t.bytes_per_frame
            for t in self.transfers
            if t.direction == direction and (writing or t.when != "written frames only")
        )

    def to_dict(self) -> dict:
        return {
            "scene": str(self.system.source) if self.system.source else None,
            "precision": self.system.integration.precision,
            "bytes_per_particle": self.bytes_per_particle,
            "programs": [asdict(p) for p in self.programs],
            "launches": [asdict(lc) for lc in self.launches],
            "transfers": [asdict(t) for t in self.transfers],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def describe(self) -> str:
        s = self.system
        lines = [
            f"scene: {s.source or '<in memory>'}",
            f"particles at start: {s.initial_particles.total}; emitters: {len(s.emitters)}; "
            f"forces: {', '.join(f.kernel for f in s.forces) or 'none'}",
            f"integration: {s.integration.kernel}, timestep {s.integration.timestep}, "
            f"{s.integration.substeps} substep(s) per frame, {s.integration.precision}",
            "",
            "compiled:",
        ]
        for p in self.programs:
            flags = " ".join(
                f"-D{k}" if v is True or v is None else f"-D{k}={v}"
                for k, v in sorted(p.defines.items())
            )
            lines.append(f"  {p.source:<24} {p.when:<26} {flags}")
        lines += ["", "launched:"]
        substeps = self.system.integration.substeps
        for lc in self.launches:
            times = f"{substeps} x" if lc.per == "substep" else "1 x"
            lines.append(f"  {times} {lc.kernel:<12} per {lc.per:<13} ({lc.source}) over "
                         f"{lc.work_items}{lc.note}")
        lines += ["", "host <-> device per frame:"]
        if not self.transfers:
            lines.append("  nothing")
        for t in self.transfers:
            lines.append(
                f"  {t.direction}  {t.bytes_per_frame:>12,.0f} B  {t.what} ({t.when})"
            )
        lines.append(
            f"  total without output: {self.bytes_per_frame('host->device', False):,.0f} B up, "
            f"{self.bytes_per_frame('device->host', False):,.0f} B down"
        )
        return "\n".join(lines)


def shared_defines(system: System) -> dict[str, Define]:
    """Defines every program of this scene shares: precision and who is alive."""
    defines: dict[str, Define] = {}
    if system.integration.precision == "float64":
        defines["PRECISION_DOUBLE"] = True
    if system.has_mortal_particles:
        defines["HAS_LIFETIME"] = True
    return defines


def plan_frame(system: System) -> FramePlan:
    """The plan for ``system``: see the module docstring."""
    real_bytes = 8 if system.integration.precision == "float64" else 4
    shared = shared_defines(system)
    _, point_defines = point_force_params(system, np.float64)
    pair_defines = pair_force_defines(system)

    step_defines = dict(shared) | point_defines
    if point_defines:
        step_defines["GRAVITATIONAL_CONSTANT"] = GRAVITATIONAL_CONSTANT
    if pair_defines:
        step_defines["HAS_PAIR_FORCES"] = True
    if system.has_fixed_particles:
        step_defines["HAS_FIXED"] = True
    integrator = INTEGRATORS[system.integration.kernel]
    verlet = integrator.motion == "previous"
    state_bytes = 4 * real_bytes

    programs = []
    launches = []
    transfers = []
    if system.emitters:
        programs.append(ProgramBuild("spawn.cl", dict(shared)))
        launches.append(Launch("spawn", "spawn.cl", "frame", "the particles born this frame"))
        births = sum(e.birth_rate for e in system.emitters)
        per_particle = 2 * state_bytes + 2 * 4  # pos+mass, prev pos or velocity, (slot, death)
        what = "previous position" if verlet else "velocity"
        transfers.append(
            Transfer(
                f"newborn particles ({per_particle} B each: position+mass, {what}, slot+death;"
                f" {births:g} per frame)",
                "host->device",
                births * per_particle,
                "frames with births",
            )
        )
    if pair_defines:
        motion = {"VELOCITY_FROM_PREV": True} if verlet else {}
        programs.append(ProgramBuild("pairwise.cl", dict(shared) | pair_defines | motion))
    programs.append(ProgramBuild(integrator.source, step_defines))
    pair_work = "slots in use, each over all slots"
    if verlet:
        if pair_defines:
            launches.append(Launch("pair_forces", "pairwise.cl", "start", pair_work, "pos"))
        launches.append(Launch("verlet_start", integrator.source, "start",
                               "slots in use (second-order start from the velocities)"))
    for stage in integrator.stages:
        if pair_defines:
            launches.append(Launch("pair_forces", "pairwise.cl", "substep", pair_work,
                                   stage.pair_at, cached=stage.reuses_pairs))
        launches.append(Launch(stage.kernel, integrator.source, "substep", "slots in use",
                               rk_stage=stage.rk_stage))
    programs.append(ProgramBuild("check.cl", dict(shared), "on the first check"))
    launches.append(Launch("check_state", "check.cl", "written frame",
                           "slots in use (non-finite or exploded positions)"))
    transfers.append(Transfer("state check flags", "device->host", 8, "written frames only"))
    w, h = system.render.resolution
    programs.append(ProgramBuild("render.cl", dict(shared), "on the first written frame"))
    transfers.append(Transfer("rendered image (float32)", "device->host", w * h * 4 + 4,
                              "written frames only"))

    bytes_per_particle = 2 * state_bytes + real_bytes  # pos, prev pos or velocity, mass
    if pair_defines:
        bytes_per_particle += state_bytes
    if integrator.needs_rk_buffers:
        bytes_per_particle += 4 * state_bytes
    if system.has_mortal_particles:
        bytes_per_particle += 4
    if system.has_fixed_particles:
        bytes_per_particle += 1
    return FramePlan(
        system=system,
        real_bytes=real_bytes,
        programs=tuple(programs),
        launches=tuple(launches),
        transfers=tuple(transfers),
        bytes_per_particle=bytes_per_particle,
    )
