"""The compile step: a scene and a device become one immutable :class:`Build`.

Everything a run executes is decided here, before anything is allocated: the frame plan
(:mod:`particles.plan`: every program with its ``-D`` defines, every launch with its
role, every transfer), the parameter layout (:mod:`particles.params`) and the
integrator. The stepper and the renderer execute the build; they do not re-derive it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from particles.integrators import INTEGRATORS, Integrator
from particles.params import ParamLayout, layout, varies_in_time
from particles.plan import FRAME, START, SUBSTEP, FramePlan, Launch, plan_frame
from particles.runtime import Runtime
from particles.runtime.defines import Define
from particles.scene.model import System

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


def compile_build(system: System, runtime: Runtime) -> Build:
    """``system`` compiled for ``runtime``'s device. Every program is checked in a child
    process first; one that crashes the device's compiler narrows the vectors and the
    plan is made again (:meth:`Runtime.settle`)."""
    plan = runtime.settle(lambda traits: plan_frame(system, traits))
    return Build(system, plan, INTEGRATORS[system.integration.kernel], layout(system),
                 varies_in_time(system))
