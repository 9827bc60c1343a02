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
from dataclasses import asdict, dataclass, field, replace

from particles.messages import shown
from particles.runtime.defines import Define, define_flags
from particles.runtime.traits import GENERIC_CPU, DeviceTraits
from particles.scene.model import System, most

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
            *self._preroll_lines(),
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

    def _preroll_lines(self) -> list[str]:
        from particles.render.auto import needs_view, preroll_frames

        frames = preroll_frames(self.system)
        if not frames:
            return []
        why = " and ".join(w for w, on in (
            ("the default view (no render.center, width or camera)", needs_view(self.system)),
            ('exposure "auto"', self.system.render.auto_exposure)) if on)
        return [f"pre-roll: {frames} frames simulated once before the first written frame, "
                f"for {why} (particles.render.auto)"]


def _checkpoint_transfer(system: System) -> Transfer:
    """What a run's checkpoint copies back (particles.checkpoint), at the start's slots."""
    from particles.checkpoint import (
        DEFAULT_EVERY,
        HOST_BYTES_PER_SLOT,
        device_bytes_per_slot,
    )
    from particles.emitters import EmitterManager
    from particles.state import persistent_attributes

    per_slot = device_bytes_per_slot(system)
    # At the slots first allocated: the initial particles and the emitters' headroom.
    slots = EmitterManager.initial_capacity(system.emitters, system.initial_particles.total)
    names = ", ".join(a.name.removeprefix("particle_") for a in persistent_attributes(system))
    return Transfer(
        f"a run's checkpoint ({per_slot} B per slot in use: {names}; and the host's "
        f"{HOST_BYTES_PER_SLOT} B per slot allocated), written to the frame folder every "
        f"{DEFAULT_EVERY} frames (run --checkpoint-every N, 0: none), at a stop and at the end",
        "device->host", slots * per_slot, CHECKPOINT,
        f"at the {slots:,} slots first allocated (a file of about "
        f"{slots * (per_slot + HOST_BYTES_PER_SLOT) / 1e6:.1f} MB), growing with the slots "
        f"in use; the file is written off the simulation's thread")


#: The kernels that compute pairwise forces, in the order a pair evaluation runs them.
GRID_KERNELS = ("grid_count", "grid_scan", "grid_scatter", "grid_sort", "grid_boids")
PAIR_KERNELS = ("pair_forces", *GRID_KERNELS)


def _pair_launches(pair_defines, pairwise: dict, grid: bool):
    """The launches of one evaluation of the pairwise forces: pairwise.cl's all pairs,
    then the grid's neighbours; the last one closes the evaluation."""
    def launches(per: str, at: str | None, cached: bool) -> list[Launch]:
        out: list[Launch] = []
        if pairwise:
            out.append(Launch("pair_forces", "pairwise.cl", per,
                              "slots in use, each over all slots", at, cached=cached,
                              role=PAIRS))
        if grid:
            work = {"grid_count": "slots in use (their cells' buckets)",
                    "grid_scan": "one work-group (the buckets' offsets)",
                    "grid_scatter": "slots in use (into their buckets)",
                    "grid_sort": "every bucket (its slots in order: one sum order)",
                    "grid_boids": "slots in use, each over the 27 cells around it"}
            out += [Launch(k, "grid.cl", per, work[k], at, cached=cached, role=PAIRS)
                    for k in GRID_KERNELS]
        if out:
            out[-1] = replace(out[-1], closes_pairs=True)
        return out
    return launches


def shared_defines(system: System) -> dict[str, Define]:
    """Defines every program of this scene shares: precision and who is alive."""
    defines: dict[str, Define] = {}
    if system.integration.precision == "float64":
        defines["PRECISION_DOUBLE"] = True
    if system.has_mortal_particles:
        defines["HAS_LIFETIME"] = True
    return defines


def plan_frame(system: System, traits: DeviceTraits | None = None) -> FramePlan:
    """The plan for ``system`` on a device with ``traits`` (default: a generic CPU)."""
    from particles.integrators import INTEGRATORS
    from particles.params import layout, varies_in_time
    from particles.render.pipeline import render_plan
    from particles.state import bytes_per_particle
    from particles.tuning import tuned_defines

    traits = traits or GENERIC_CPU
    real_bytes = system.integration.real_bytes
    shared = shared_defines(system)
    params = layout(system)
    point_defines = params.point_defines(system)
    pair_defines = params.pair_defines(system)

    def build(source: str, defines: dict[str, Define], when: str = "at start") -> ProgramBuild:
        return ProgramBuild(source, tuned_defines(traits, source, defines), when)

    step_defines = dict(shared) | point_defines | params.collider_defines(system)
    if pair_defines:
        step_defines["HAS_PAIR_FORCES"] = True
    if system.has_fixed_particles:
        step_defines["HAS_FIXED"] = True
    integrator = INTEGRATORS[system.integration.kernel]
    verlet = integrator.motion == "previous"
    state_bytes = 4 * real_bytes

    programs: list[ProgramBuild] = []
    launches: list[Launch] = []
    n0 = system.initial_particles.total
    motion = "previous position" if verlet else "velocity"
    transfers: list[Transfer] = [
        Transfer(f"force parameters ({params.size} reals: every number of the scene's forces)",
                 "host->device", params.size * real_bytes, START),
    ]
    if varies_in_time(system):
        transfers.append(Transfer("force parameters, animated", "host->device",
                                  params.size * real_bytes, SUBSTEP))
    from particles.render.look import look_of

    look = look_of(system)
    # What the look keeps per particle (its emitter's colour and index, its birth time).
    look_bytes = (state_bytes if look.needs_color_buffer else 0) + (
        real_bytes if look.births else 0)
    look_words = ", ".join(w for w, on in (("colour", look.needs_color_buffer),
                                           ("birth time", look.births)) if on)
    if n0:
        per_initial = 2 * state_bytes + real_bytes + look_bytes
        per_initial += 4 if system.has_mortal_particles else 0
        per_initial += 1 if system.has_fixed_particles else 0
        transfers.append(Transfer(f"initial particles ({n0:,} x {per_initial} B: position, "
                                  f"{motion}, mass{', ' + look_words if look_words else ''})",
                                  "host->device", n0 * per_initial, START))
    if system.emitters:
        spawn_defines = dict(shared) | {k: v for k, v in look.defines(verlet).items()
                                        if k in ("PARTICLE_COLORS", "PARTICLE_BIRTHS")}
        programs.append(build("spawn.cl", spawn_defines))
        launches.append(Launch("spawn", "spawn.cl", FRAME,
                               "the particles born during the frame, after its steps",
                               condition="frames without births skip it", role=SPAWN))
        births = sum(most(e.birth_rate) for e in system.emitters)
        animated_rate = any(not isinstance(e.birth_rate, float) for e in system.emitters)
        # pos+mass, prev pos or velocity, (slot, death), and what the look keeps.
        per_particle = 2 * state_bytes + 2 * 4 + look_bytes
        transfers.append(Transfer(
            f"newborn particles ({per_particle} B each: position+mass, {motion}, slot+death"
            f"{', ' + look_words if look_words else ''};"
            f" {births:g} per frame{' at the highest rate' if animated_rate else ''})",
            "host->device", births * per_particle, FRAME,
            "frames with births"))
    if any(c.action == "kill" for c in system.colliders):
        transfers.append(Transfer(
            "collider kills (4 B, and 4 B per particle a kill collider took: their slots)",
            "device->host", 4, FRAME, "plus 4 B per killed particle"))
    # Boids with a perception radius find their neighbours through the grid (grid.cl);
    # pairwise.cl then sums only the n-body forces, if any, and the grid adds to them.
    grid = bool(pair_defines.pop("BOIDS_GRID", False))
    velocity = {"VELOCITY_FROM_PREV": True} if verlet else {}
    pairwise = {k: v for k, v in pair_defines.items()
                if not (grid and k in ("HAS_BOIDS", "BOIDS_PARAMS"))}
    if any(k.startswith("HAS_") for k in pairwise):
        programs.append(build("pairwise.cl", dict(shared) | pairwise | velocity))
    else:
        pairwise = {}
    if grid:
        grid_defines = dict(shared) | velocity | {"BOIDS_PARAMS": pair_defines["BOIDS_PARAMS"]}
        if pairwise:
            grid_defines["GRID_ADDS"] = True
        programs.append(build("grid.cl", grid_defines))
    programs.append(build(integrator.source, step_defines))
    pair_launches = _pair_launches(pair_defines, pairwise, grid)
    if integrator.start is not None:
        launches += pair_launches(START, "pos", False)
        launches.append(Launch(integrator.start, integrator.source, START,
                               "slots in use (second-order start from the velocities)",
                               role=STARTUP))
    for stage in integrator.stages:
        launches += pair_launches(SUBSTEP, stage.pair_at, stage.reuses_pairs)
        launches.append(Launch(stage.kernel, integrator.source, SUBSTEP, "slots in use",
                               rk_stage=stage.rk_stage, role=STAGE,
                               moves_positions=stage.moves_positions))
    # Written frames check the state on the projection's pass (render.pipeline); this
    # program serves Simulation.check() and the end of a run that writes nothing.
    programs.append(build("check.cl", dict(shared), CHECK_ONLY))
    from particles.render.look import tint_defines

    render = render_plan(system.render.static, traits, shared, look, tint_defines(system))
    programs += render.part.programs
    launches += render.part.launches
    transfers += render.part.transfers
    transfers.append(_checkpoint_transfer(system))
    return FramePlan(
        system=system,
        device=traits.label,
        real_bytes=real_bytes,
        programs=tuple(programs),
        launches=tuple(launches),
        transfers=tuple(transfers),
        bytes_per_particle=bytes_per_particle(system),
        render_method=render.method,
        render_reason=render.reason,
    )
