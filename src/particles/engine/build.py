"""The compile step: a scene and a device become one immutable :class:`Build`.

Everything a run executes is decided here, before anything is allocated: the frame plan
(:mod:`particles.plan`: every program with its ``-D`` defines, every launch with its
role, every transfer), the parameter layout (:mod:`particles.params`) and the
integrator. The stepper and the renderer execute the build; they do not re-derive it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from particles.emitters import EmitterManager
from particles.integrators import INTEGRATORS, Integrator
from particles.look import look_of, tint_defines
from particles.params import ParamLayout, layout, varies_in_time
from particles.plan import (
    CHECK_ONLY,
    CHECKPOINT,
    FRAME,
    GRID_KERNELS,
    PAIRS,
    SPAWN,
    STAGE,
    START,
    STARTUP,
    SUBSTEP,
    FramePlan,
    Launch,
    ProgramBuild,
    Transfer,
)
from particles.render.auto import PREROLL_FRAMES, needs_view, preroll_frames
from particles.render.pipeline import render_plan
from particles.runtime import Runtime
from particles.runtime.defines import Define
from particles.runtime.traits import GENERIC_CPU, DeviceTraits
from particles.runtime.tuning import tuned_defines
from particles.scene.model import System, most
from particles.state import (
    DEFAULT_CHECKPOINT_EVERY,
    HOST_BYTES_PER_CHECKPOINT_SLOT,
    bytes_per_particle,
    checkpoint_bytes_per_slot,
    persistent_attributes,
)

#: The range limit of positions, by bytes per real: past it a coordinate's square
#: overflows (float32) or nearly so, so forces on the particle and its image are
#: meaningless. A live particle beyond it is an error (particles.engine.verdict).
EXPLOSION_LIMIT = {4: 1e18, 8: 1e150}


@dataclass(frozen=True)
class Build:
    """One scene compiled for one device: what never changes while it runs."""

    system: System = field(repr=False)
    plan: FramePlan = field(repr=False)
    integrator: Integrator
    params: ParamLayout = field(repr=False)
    #: Whether a force's numbers change over time (then they are uploaded every substep).
    animated: bool

    @property
    def real(self) -> type:
        """The reals of the device state (np.float32 or np.float64)."""
        return np.float64 if self.plan.real_bytes == 8 else np.float32

    @property
    def limit(self) -> float:
        return EXPLOSION_LIMIT[self.plan.real_bytes]

    @cached_property
    def defines(self) -> Mapping[str, Mapping[str, Define]]:
        """Each program's defines, by source: exactly what is built."""
        return {p.source: p.defines for p in self.plan.programs}

    @cached_property
    def shared(self) -> Mapping[str, Define]:
        """The defines every program of the plan was made from (:func:`shared_defines`):
        the renderer's programs outside the plan (the depth pass) take them too."""
        return shared_defines(self.system)

    def launches(self, per: str) -> tuple[Launch, ...]:
        """The plan's launches of one :data:`~particles.plan.START`, ``FRAME`` or
        ``SUBSTEP``, in order."""
        return tuple(lc for lc in self.plan.launches if lc.per == per)

    @cached_property
    def at_start(self) -> tuple[Launch, ...]:
        return self.launches(START)

    @cached_property
    def per_substep(self) -> tuple[Launch, ...]:
        return self.launches(SUBSTEP)

    @cached_property
    def per_frame(self) -> tuple[Launch, ...]:
        return self.launches(FRAME)

    def lanes(self, source: str) -> int:
        """Slots each work item of ``source``'s kernels covers (kernels/lanes.h)."""
        return int(self.defines[source].get("LANES", 1))

    def builds(self, source: str) -> bool:
        return source in self.defines


# -- the frame plan -----------------------------------------------------------------------


def _preroll_lines(system: System) -> tuple[str, ...]:
    frames = preroll_frames(system)
    if not frames:
        return ()
    why = " and ".join(w for w, on in (
        ("the default view (no render.center, width or camera)", needs_view(system)),
        ('exposure "auto"', system.render.auto_exposure)) if on)
    if system.render.auto_exposure and system.render.exposure_frames is None:
        # The exposure's samples span the run's length, which the scene does not give.
        why += (f" (of a {PREROLL_FRAMES}-frame run: the exposure samples the whole "
                f"shot, so a run of N frames simulates N for it)")
    return (f"pre-roll: {frames} frames simulated once before the first written frame, "
            f"for {why} (particles.preroll)",)


def _checkpoint_transfer(system: System) -> Transfer:
    """What a run's checkpoint copies back (particles.checkpoint), at the start's slots."""
    per_slot = checkpoint_bytes_per_slot(system)
    host = HOST_BYTES_PER_CHECKPOINT_SLOT
    # At the slots first allocated: the initial particles and the emitters' headroom.
    slots = EmitterManager.initial_capacity(system.emitters, system.initial_particles.total)
    names = ", ".join(a.name.removeprefix("particle_") for a in persistent_attributes(system))
    return Transfer(
        f"a run's checkpoint ({per_slot} B per slot in use: {names}; and the host's "
        f"{host} B per slot allocated), written to the frame folder every "
        f"{DEFAULT_CHECKPOINT_EVERY} frames (run --checkpoint-every N, 0: none), at a stop "
        f"and at the end",
        "device->host", slots * per_slot, CHECKPOINT,
        f"at the {slots:,} slots first allocated (a file of about "
        f"{slots * (per_slot + host) / 1e6:.1f} MB), growing with the slots "
        f"in use; the file is written off the simulation's thread")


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
    if system.uses_groups:
        step_defines["GROUPS"] = True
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
        if system.uses_groups:
            spawn_defines["GROUPS"] = True
        programs.append(build("spawn.cl", spawn_defines))
        launches.append(Launch("spawn", "spawn.cl", FRAME,
                               "the particles born during the frame, after its steps",
                               condition="frames without births skip it", role=SPAWN))
        births = sum(most(e.birth_rate) for e in system.emitters)
        animated_rate = any(not isinstance(e.birth_rate, float) for e in system.emitters)
        # pos+mass, prev pos or velocity, (slot, death), and what the look keeps.
        per_particle = 2 * state_bytes + 2 * 4 + look_bytes + (4 if system.uses_groups else 0)
        transfers.append(Transfer(
            f"newborn particles ({per_particle} B each: position+mass, {motion}, slot+death"
            f"{', ' + look_words if look_words else ''}"
            f"{', emitter group' if system.uses_groups else ''};"
            f" {births:g} per frame{' at the highest rate' if animated_rate else ''})",
            "host->device", births * per_particle, FRAME,
            "frames with births"))
    if any(c.action == "kill" for c in system.colliders):
        transfers.append(Transfer(
            "collider kills (4 B, and 4 B per particle a kill collider took: their slots)",
            "device->host", 4, FRAME, "plus 4 B per killed particle"))
    # Kinds that find their neighbours through the grid (grid.cl: boids with a
    # perception radius) leave pairwise.cl, which then sums only the others, if any,
    # and the grid adds to them.
    grid_kinds = params.grid_kinds(system)
    grid = bool(grid_kinds)
    on_grid = {f"{m}{suffix}" for m in grid_kinds for suffix in ("", "_PARAMS")}
    velocity = {"VELOCITY_FROM_PREV": True} if verlet else {}
    pairwise = {k: v for k, v in pair_defines.items() if k.removeprefix("HAS_") not in on_grid}
    if any(k.startswith("HAS_") for k in pairwise):
        programs.append(build("pairwise.cl", dict(shared) | pairwise | velocity))
    else:
        pairwise = {}
    if grid:
        grid_defines = dict(shared) | velocity | {f"{m}_PARAMS": pair_defines[f"{m}_PARAMS"]
                                                  for m in grid_kinds}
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
    render = render_plan(system.render.static, traits, shared, look, tint_defines(system, shared))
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
        preroll=_preroll_lines(system),
    )


def compile_build(system: System, runtime: Runtime) -> Build:
    """``system`` compiled for ``runtime``'s device. Every program is checked in a child
    process first; one that crashes the device's compiler narrows the vectors and the
    plan is made again (:meth:`Runtime.settle`)."""
    plan = runtime.settle(lambda traits: plan_frame(system, traits))
    return Build(system, plan, INTEGRATORS[system.integration.kernel], layout(system),
                 varies_in_time(system))
