"""The integrators a scene can choose, and how each one is launched.

Each integrator lives in one file under ``kernels/integrators/`` whose header comment
gives the formula it implements. An integrator is a sequence of stages per step;
before a stage, scenes with pairwise forces (n-body, boids) evaluate those at the
positions the stage needs, since they depend on every particle at once.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Stage:
    """One kernel launch of a step.

    ``pair_at`` names the positions the pairwise forces are evaluated at before this
    stage (``"pos"`` or ``"stage_pos"``); ``reuses_pairs`` marks a stage whose pairwise
    forces equal those the previous step left behind (leapfrog's kick at p_next is the
    next kick-drift at p), so they are recomputed only on the first step and after births.
    ``moves_positions``: whether the stage changes positions (leapfrog's closing kick
    does not, so the pairwise forces it leaves stay valid). ``rk_stage``: a Runge-Kutta
    stage's index, passed after the stage buffers (:data:`RK_ARGS`).
    """

    kernel: str
    pair_at: str = "pos"
    reuses_pairs: bool = False
    rk_stage: int | None = None
    moves_positions: bool = True

    @property
    def extra_args(self) -> tuple[str, ...]:
        """The state buffers this stage takes after the arguments every stage takes
        (kernels/integrators/integrator.h's INTEGRATOR_ARGS), by attribute name."""
        return RK_ARGS if self.rk_stage is not None else ()


#: What a Runge-Kutta stage takes besides the common arguments (then its index).
RK_ARGS = ("particle_stage_pos", "particle_stage_vel", "particle_rk_dx", "particle_rk_dv")


@dataclass(frozen=True)
class Integrator:
    name: str
    source: str
    #: "previous": the state is (position, previous position); "velocity": (position, velocity).
    motion: str
    #: Global order of accuracy.
    order: int
    stages: tuple[Stage, ...]
    symplectic: bool
    #: The kernel launched once at the start (position Verlet's second-order start,
    #: p_prev = p - v dt + a dt^2 / 2), or None.
    start: str | None = None

    @property
    def needs_rk_buffers(self) -> bool:
        return any(s.rk_stage is not None for s in self.stages)

    @property
    def stores_velocity(self) -> bool:
        """Whether the state's second half is the velocity (else the previous position)."""
        return self.motion == "velocity"


INTEGRATORS: dict[str, Integrator] = {
    "verlet": Integrator("verlet", "integrators/verlet.cl", "previous", 2,
                         (Stage("integrate"),), True, start="verlet_start"),
    "euler": Integrator("euler", "integrators/euler.cl", "velocity", 1,
                        (Stage("integrate"),), False),
    "symplectic-euler": Integrator("symplectic-euler", "integrators/symplectic_euler.cl",
                                   "velocity", 1, (Stage("integrate"),), True),
    "leapfrog": Integrator("leapfrog", "integrators/leapfrog.cl", "velocity", 2,
                           (Stage("kick_drift", reuses_pairs=True),
                            Stage("kick", moves_positions=False)), True),
    "rk4": Integrator("rk4", "integrators/rk4.cl", "velocity", 4,
                      tuple(Stage("rk4_stage", "pos" if k == 0 else "stage_pos", rk_stage=k)
                            for k in range(4)), False),
}
