"""``particles-sim accuracy``: what accuracy costs in time, per integrator, timestep and precision.

Each reference problem is run for every integrator x timestep x precision; each run
reports one or more error measures and its cost, wall milliseconds per simulated time
unit (build and compile first, ``queue.finish()`` on both sides of the timed region,
diagnostics outside it). Problems:

``kepler-circular``, ``kepler-eccentric``
    One test particle about a fixed Newtonian well (G M = 1, semi-major axis 1), e = 0
    and e = 0.5, against the analytic orbit (:func:`particles.reference.orbits.kepler_position`).
    With one particle, the time column measures the cost of a kernel launch (Python
    dispatch plus PoCL, about 0.1 ms), not arithmetic.
``kepler-ensemble``
    Many independent test particles on the same well, with random eccentricities in
    [0, 0.5], phases and orbit planes, in one simulation (a fixed well does not couple
    them): the same physics with enough work per launch for the time column to include
    arithmetic and memory traffic, not launches alone.
``spring``
    Test particles on circular orbits in a stiff spring-like well (a ``normal`` force
    pulling with ``k (d + 1)``), against the exact circles, with ``omega dt`` swept up to
    near position Verlet's stability limit.
``plummer``
    A softened self-gravitating Plummer sphere (G M = 1, scale radius 1): the relative
    energy drift, and the RMS position difference from a float64 RK4 run with a tiny step.
``two-forces``
    The paper's two-forces scene (``systems/two-forces.psys``) with fewer particles:
    the RMS position difference from a float64 RK4 run with a tiny step.

The module imports no OpenCL at import time (the CLI imports it to build its parser).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from particles.errors import SceneError
from particles.integrators import INTEGRATORS
from particles.reference.orbits import kepler_position, periapsis_state
from particles.reference.plummer import plummer_sphere
from particles.resources import require, systems_dir
from particles.runtime import Runtime
from particles.scene import load
from particles.scene.model import (
    GRAVITATIONAL_CONSTANT,
    PRECISIONS,
    ExplicitParticle,
    Falloff,
    Force,
    InitialParticles,
    Integration,
    Softening,
    System,
)
from particles.simulation import Simulation

if TYPE_CHECKING:
    from particles.runtime import Runtime
    from particles.simulation import Simulation

Log = Callable[[str], None]

#: Orbits of the Kepler problems: a whole number and a bit, because after exactly a
#: whole number of orbits some first-order methods (symplectic Euler) close the orbit
#: to second order by symmetry, which would flatter them; 0.3 ends away from both
#: periapsis and apoapsis.
KEPLER_ORBITS = 10.3
#: The reference runs' step, as a fraction of the problem's smallest step. RK4's error
#: goes as dt^4, so this makes the reference's truncation error about 4^4 = 256 (or
#: 8^4 = 4096) times smaller than that of the most accurate configuration measured.
REFERENCE_REFINEMENT = {"plummer": 4, "two-forces": 8}
#: Timed runs shorter than this are repeated (on a fresh simulation, best time kept),
#: at most TIMING_REPEATS times, because a shared machine's noise is large at that scale.
TIMING_MIN_SECONDS = 0.5
TIMING_REPEATS = 3
#: Passes over all configurations of a problem, each timing every one again (best kept).
TIMING_PASSES = 2

#: The name of the paper's two-forces scene among the shipped scenes.
TWO_FORCES_NAME = "two-forces.psys"


@dataclass(frozen=True)
class Result:
    """One error measure of one configuration (integrator, timestep, precision) of a problem."""

    problem: str
    measure: str
    integrator: str
    precision: str
    timestep: float
    steps: int
    simulated_time: float
    particles: int
    error: float
    #: Wall milliseconds of the timed steps (best of the repeats and passes).
    wall_ms: float
    #: wall_ms / simulated_time.
    ms_per_time_unit: float
    #: ms_per_time_unit over that of the problem's cheapest configuration (1 = cheapest).
    relative_cost: float = 1.0


CSV_COLUMNS = tuple(f.name for f in dataclasses.fields(Result))


# -- analytic orbits, vectorised ---------------------------------------------------------


def kepler_states(t: float, e: np.ndarray, mean0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities, (n, 3), in the orbit plane (periapsis on +x) at time ``t``.

    Orbits of semi-major axis 1 about G M = 1 (mean motion 1); ``mean0`` is each orbit's
    mean anomaly at t = 0. Kepler's equation by Newton's method, as in
    :func:`particles.reference.orbits.kepler_position` but for many orbits at once.
    """
    e = np.asarray(e, dtype=np.float64)
    mean = np.mod(np.asarray(mean0, dtype=np.float64) + t, 2.0 * math.pi)
    ecc = np.where(e < 0.8, mean, math.pi)
    for _ in range(100):
        step = (ecc - e * np.sin(ecc) - mean) / (1.0 - e * np.cos(ecc))
        ecc = ecc - step
        if np.abs(step).max(initial=0.0) < 1e-15:
            break
    root = np.sqrt(1.0 - e * e)
    rate = 1.0 / (1.0 - e * np.cos(ecc))  # dE/dt for mean motion 1
    zero = np.zeros_like(e)
    pos = np.stack([np.cos(ecc) - e, root * np.sin(ecc), zero], axis=1)
    vel = np.stack([-np.sin(ecc) * rate, root * np.cos(ecc) * rate, zero], axis=1)
    return pos, vel


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` rotation matrices (n, 3, 3), uniform over rotations (from unit quaternions)."""
    q = rng.normal(size=(n, 4))
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1),
    ], axis=1)


def explicit_particles(pos: np.ndarray, vel: np.ndarray,
                       mass: float = 1.0) -> tuple[ExplicitParticle, ...]:
    return tuple(ExplicitParticle(tuple(map(float, p)), tuple(map(float, v)), mass)
                 for p, v in zip(pos, vel, strict=True))


# -- problems ----------------------------------------------------------------------------


class Problem:
    """A reference problem: a scene per integration, and what its error is."""

    name: str
    title: str
    measures: tuple[str, ...]
    duration: float
    timesteps: tuple[float, ...]
    particles: int
    #: Whether it compares against a float64 reference run (so needs fp64 on the device).
    needs_reference: bool = False

    def system(self, integration: Integration) -> System:
        raise NotImplementedError

    def prepare(self, runtime: Runtime, log: Log) -> None:
        """Build what every configuration shares (initial state, reference run)."""

    def at_start(self, sim: Simulation) -> Any:
        """What the error needs from the initial state (outside the timed region)."""
        return None

    def errors(self, sim: Simulation, start: Any) -> dict[str, float]:
        raise NotImplementedError

    def steps(self, timestep: float) -> int:
        return max(1, round(self.duration / timestep))


#: A well with G * M = 1 at the origin, Newtonian (Plummer softening with epsilon 0).
UNIT_WELL = Force("gravity", mass=1.0 / GRAVITATIONAL_CONSTANT,
                  softening=Softening("plummer", 0.0))


class KeplerProblem(Problem):
    """Test particles about a fixed unit well, against the analytic orbits."""

    def __init__(self, name: str, *, eccentricity: float | None, count: int = 1,
                 orbits: float = KEPLER_ORBITS, steps_per_orbit: Sequence[int] = (),
                 seed: int = 7) -> None:
        self.name = name
        self.eccentricity = eccentricity
        self.particles = count
        self.orbits = orbits
        self.seed = seed
        period = 2.0 * math.pi
        self.duration = orbits * period
        self.timesteps = tuple(period / s for s in steps_per_orbit)
        if count == 1:
            self.title = (f"one particle on a fixed Newtonian well, e = {eccentricity:g}, "
                          f"{orbits:g} orbits (T = {self.duration:.4g}); error: distance "
                          f"from the analytic position; time: kernel-launch overhead")
            self.measures = ("position error",)
        else:
            self.title = (f"{count:,} independent test particles on a fixed Newtonian well, "
                          f"e uniform in [0, 0.5], random phases and planes, {orbits:g} "
                          f"orbits (T = {self.duration:.4g}); error: RMS distance from the "
                          f"analytic positions")
            self.measures = ("rms position error",)
        self._initial: tuple[ExplicitParticle, ...] = ()

    def prepare(self, runtime: Runtime, log: Log) -> None:
        if self.particles == 1:
            e = float(self.eccentricity or 0.0)
            pos, vel = periapsis_state(e)
            self._initial = explicit_particles(pos[None], vel[None])
            self._exact = kepler_position(self.duration, e)[None]
            return
        rng = np.random.default_rng(self.seed)
        e = rng.uniform(0.0, 0.5, self.particles)
        mean0 = rng.uniform(0.0, 2.0 * math.pi, self.particles)
        rot = random_rotations(rng, self.particles)
        pos, vel = kepler_states(0.0, e, mean0)
        end, _ = kepler_states(self.duration, e, mean0)
        self._initial = explicit_particles(np.einsum("nij,nj->ni", rot, pos),
                                           np.einsum("nij,nj->ni", rot, vel))
        self._exact = np.einsum("nij,nj->ni", rot, end)

    def system(self, integration: Integration) -> System:
        return System(initial_particles=InitialParticles(particles=self._initial),
                      forces=(UNIT_WELL,), integration=integration)

    def errors(self, sim: Simulation, start: Any) -> dict[str, float]:
        miss = np.linalg.norm(sim.positions - self._exact, axis=1)
        return {self.measures[0]: float(np.sqrt(np.mean(miss**2)))}


class SpringProblem(Problem):
    """Test particles on circular orbits in a stiff spring-like well, against the exact circles.

    The well is a ``normal`` force of strength ``-k`` and falloff exponent ``-1``, which
    pulls with ``k (d + 1)`` toward its point (the stability test's spring): a circular
    orbit of radius ``r`` turns at ``omega = sqrt(k (r + 1) / r)``, so the problem sweeps
    ``omega dt`` up to near position Verlet's stability limit of 2.
    """

    name = "spring"
    measures = ("rms position error",)

    def __init__(self, *, count: int, duration: float, timesteps: Sequence[float],
                 stiffness: float = 100.0, seed: int = 13) -> None:
        self.particles = count
        self.duration = duration
        self.timesteps = tuple(timesteps)
        self.stiffness = stiffness
        self.seed = seed
        lo, hi = self.omega_range
        self.title = (f"{count:,} particles on circular orbits in a stiff spring-like well "
                      f"(a normal force of strength -{stiffness:g}, falloff exponent -1: "
                      f"a = {stiffness:g} (d + 1) toward it), radii in [0.5, 2], so omega = "
                      f"{lo:.3g} to {hi:.3g} and omega dt = {lo * min(timesteps):.2g} to "
                      f"{hi * max(timesteps):.2g}; T = {duration:g}; error: RMS distance "
                      f"from the exact circles")

    @property
    def omega_range(self) -> tuple[float, float]:
        k = self.stiffness
        return math.sqrt(k * 3.0 / 2.0), math.sqrt(k * 1.5 / 0.5)  # r = 2 and r = 0.5

    def _circles(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact positions and velocities at time ``t``."""
        phase = self._phase + self._omega * t
        r, w, zero = self._radius, self._omega, np.zeros_like(phase)
        flat = np.stack([r * np.cos(phase), r * np.sin(phase), zero], axis=1)
        turning = np.stack([-r * w * np.sin(phase), r * w * np.cos(phase), zero], axis=1)
        return (np.einsum("nij,nj->ni", self._rotation, flat),
                np.einsum("nij,nj->ni", self._rotation, turning))

    def prepare(self, runtime: Runtime, log: Log) -> None:
        rng = np.random.default_rng(self.seed)
        n = self.particles
        self._radius = rng.uniform(0.5, 2.0, n)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, n)
        self._rotation = random_rotations(rng, n)
        self._omega = np.sqrt(self.stiffness * (self._radius + 1.0) / self._radius)
        self._initial = explicit_particles(*self._circles(0.0))
        self._exact = self._circles(self.duration)[0]
        self._force = Force("normal", strength=-self.stiffness, falloff=Falloff(-1.0, 0.0, 1e30))

    def system(self, integration: Integration) -> System:
        return System(initial_particles=InitialParticles(particles=self._initial),
                      forces=(self._force,), integration=integration)

    def errors(self, sim: Simulation, start: Any) -> dict[str, float]:
        miss = np.linalg.norm(sim.positions - self._exact, axis=1)
        return {self.measures[0]: float(np.sqrt(np.mean(miss**2)))}


class ReferenceProblem(Problem):
    """A problem whose truth is a float64 RK4 run with a much smaller step."""

    needs_reference = True

    def prepare(self, runtime: Runtime, log: Log) -> None:
        self._build()
        dt = min(self.timesteps) / REFERENCE_REFINEMENT[self.name]
        steps = self.steps(dt)
        system = self.system(Integration("rk4", self.duration / steps, steps, "float64"))
        sim = Simulation(system, runtime=runtime)
        began = time.perf_counter()
        sim.step(1)
        self._reference = sim.positions
        log(f"{self.name}: reference run, rk4 float64, dt = {self.duration / steps:.4g} "
            f"({steps:,} steps): {time.perf_counter() - began:.1f} s")

    def _build(self) -> None:
        raise NotImplementedError

    def rms_difference(self, sim: Simulation) -> float:
        miss = np.linalg.norm(sim.positions - self._reference, axis=1)
        return float(np.sqrt(np.mean(miss**2)))


class PlummerProblem(ReferenceProblem):
    """A softened Plummer sphere, G M_total = 1, scale radius 1, equal masses."""

    name = "plummer"
    measures = ("energy drift", "rms position vs reference")

    def __init__(self, *, count: int, duration: float, timesteps: Sequence[float],
                 epsilon: float = 0.05, seed: int = 11) -> None:
        self.particles = count
        self.duration = duration
        self.timesteps = tuple(timesteps)
        self.epsilon = epsilon
        self.seed = seed
        self.title = (f"softened Plummer sphere, {count:,} bodies, G M = 1, scale radius 1, "
                      f"Plummer softening {epsilon:g}, T = {duration:g}; errors: |E(T)/E(0) - 1| "
                      f"and RMS distance from a float64 RK4 run with step "
                      f"{min(timesteps) / REFERENCE_REFINEMENT['plummer']:g}")

    def _build(self) -> None:
        pos, vel = plummer_sphere(self.particles, np.random.default_rng(self.seed))
        mass = 1.0 / (GRAVITATIONAL_CONSTANT * self.particles)  # G * sum(m) = 1
        self._initial = explicit_particles(pos, vel, mass)
        self._force = Force("nbody", softening=Softening("plummer", self.epsilon))

    def system(self, integration: Integration) -> System:
        return System(initial_particles=InitialParticles(particles=self._initial),
                      forces=(self._force,), integration=integration)

    def at_start(self, sim: Simulation) -> float:
        return sim.energy()

    def errors(self, sim: Simulation, start: Any) -> dict[str, float]:
        return {"energy drift": abs(sim.energy() / start - 1.0),
                "rms position vs reference": self.rms_difference(sim)}


class TwoForcesProblem(ReferenceProblem):
    """The paper's two-forces scene, with ``count`` particles instead of 1,048,576."""

    name = "two-forces"
    measures = ("rms position vs reference",)

    def __init__(self, *, count: int, duration: float, timesteps: Sequence[float]) -> None:
        self.particles = count
        self.duration = duration
        self.timesteps = tuple(timesteps)
        self.title = (f"the paper's two-forces scene (systems/two-forces.psys) with {count:,} "
                      f"particles, T = {duration:g}; error: RMS distance from a float64 RK4 "
                      f"run with step {min(timesteps) / REFERENCE_REFINEMENT['two-forces']:g}")

    def _build(self) -> None:
        base = load(systems_dir() / TWO_FORCES_NAME)
        self._base = dataclasses.replace(
            base, initial_particles=dataclasses.replace(base.initial_particles,
                                                        count=self.particles))

    def system(self, integration: Integration) -> System:
        return dataclasses.replace(self._base, integration=integration)

    def errors(self, sim: Simulation, start: Any) -> dict[str, float]:
        return {"rms position vs reference": self.rms_difference(sim)}


PROBLEM_NAMES = ("kepler-circular", "kepler-eccentric", "kepler-ensemble", "spring", "plummer",
                 "two-forces")


def make_problems(quick: bool = False, names: Iterable[str] | None = None) -> list[Problem]:
    """The problems named (all by default), sized for a full run or a ``quick`` one."""
    names = list(PROBLEM_NAMES if names is None else names)
    unknown = [n for n in names if n not in PROBLEM_NAMES]
    if unknown:
        raise SceneError(f"accuracy: unknown problem {unknown[0]!r}; expected one of "
                         f"{', '.join(PROBLEM_NAMES)}.", value=unknown[0],
                         expected=", ".join(PROBLEM_NAMES))
    if quick:
        # Fewer orbits and finer steps than the full run: at 800 steps per orbit RK4's
        # truncation error is well below float32's rounding, so float64 must win there.
        steps, orbits = (400, 800), 0.7
        made = {
            "kepler-circular": lambda: KeplerProblem(
                "kepler-circular", eccentricity=0.0, orbits=orbits, steps_per_orbit=steps),
            "kepler-eccentric": lambda: KeplerProblem(
                "kepler-eccentric", eccentricity=0.5, orbits=orbits, steps_per_orbit=steps),
            "kepler-ensemble": lambda: KeplerProblem(
                "kepler-ensemble", eccentricity=None, count=1024, orbits=orbits,
                steps_per_orbit=(100, 200)),
            "plummer": lambda: PlummerProblem(count=128, duration=0.5, timesteps=(0.02, 0.01)),
            "spring": lambda: SpringProblem(count=512, duration=0.5, timesteps=(0.02, 0.01)),
            "two-forces": lambda: TwoForcesProblem(count=2048, duration=0.5,
                                                   timesteps=(0.02, 0.01)),
        }
    else:
        steps = (50, 100, 200, 400, 800)
        made = {
            "kepler-circular": lambda: KeplerProblem(
                "kepler-circular", eccentricity=0.0, steps_per_orbit=steps),
            "kepler-eccentric": lambda: KeplerProblem(
                "kepler-eccentric", eccentricity=0.5, steps_per_orbit=steps),
            "kepler-ensemble": lambda: KeplerProblem(
                "kepler-ensemble", eccentricity=None, count=16384, steps_per_orbit=steps),
            "plummer": lambda: PlummerProblem(count=1024, duration=2.0,
                                              timesteps=(0.04, 0.02, 0.01, 0.005)),
            "spring": lambda: SpringProblem(
                count=4096, duration=2.0, timesteps=(0.1, 0.05, 0.025, 0.0125, 0.00625)),
            "two-forces": lambda: TwoForcesProblem(
                count=16384, duration=2.0, timesteps=(0.04, 0.02, 0.01, 0.005, 0.0025)),
        }
    return [made[n]() for n in names]


# -- running -----------------------------------------------------------------------------


def _warm_up(system: System, runtime: Runtime) -> None:
    """Build the programs (the runtime caches them) and launch every kernel once, since
    PoCL finishes compiling a kernel for its work-group size at its first launch."""

    warm = Simulation(dataclasses.replace(
        system, integration=dataclasses.replace(system.integration, substeps=2)),
        runtime=runtime)
    warm.step(1)
    runtime.queue.finish()


def _timed_runs(problem: Problem, system: System, runtime: Runtime,
                repeats: int) -> tuple[float, Simulation, Any]:
    """Best wall seconds of the steps over up to ``repeats`` fresh runs (stopping once
    TIMING_MIN_SECONDS are spent), with the last run's simulation and start data."""

    queue = runtime.queue
    best, spent = math.inf, 0.0
    for _ in range(repeats):
        sim = Simulation(system, runtime=runtime)
        start = problem.at_start(sim)
        queue.finish()
        began = time.perf_counter()
        sim.step(1)  # one frame of `steps` substeps: one Python call for the whole run
        queue.finish()
        elapsed = time.perf_counter() - began
        best = min(best, elapsed)
        spent += elapsed
        if spent >= TIMING_MIN_SECONDS:
            break
    return best, sim, start


def _stderr_log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _open_runtime(device: str | Runtime | None) -> Runtime:

    return device if isinstance(device, Runtime) else Runtime(device)


def run_accuracy(problems: Iterable[str] | None = None, integrators: Iterable[str] | None = None,
                 precisions: Iterable[str] | None = None, quick: bool = False,
                 device: str | Runtime | None = None, log: Log | None = None) -> list[Result]:
    """Run every problem x integrator x timestep x precision; one Result per error measure.

    ``device``: a name substring, ``platform:device`` index or an open ``Runtime``.
    float64 is left out where the device has no fp64, and so are the problems that
    need a float64 reference run. ``log`` gets one line per configuration (default: none).
    """
    log = log or (lambda _message: None)
    chosen = list(INTEGRATORS if integrators is None else integrators)
    for name in chosen:
        if name not in INTEGRATORS:
            raise SceneError(f"accuracy: unknown integrator {name!r}; expected one of "
                             f"{', '.join(INTEGRATORS)}.", value=name,
                             expected=", ".join(INTEGRATORS))
    wanted = list(PRECISIONS if precisions is None else precisions)
    runtime = _open_runtime(device)
    if not runtime.has_fp64 and "float64" in wanted:
        log(f"{runtime.device_name} has no fp64: float64 configurations left out")
        wanted.remove("float64")
    repeats, passes = (1, 1) if quick else (TIMING_REPEATS, TIMING_PASSES)
    results: list[Result] = []
    for problem in make_problems(quick, problems):
        if problem.needs_reference and not runtime.has_fp64:
            log(f"{problem.name}: left out (its reference run needs float64)")
            continue
        began = time.perf_counter()
        problem.prepare(runtime, log)
        configs = [(integrator, precision, dt) for integrator in chosen for precision in wanted
                   for dt in problem.timesteps]
        if not configs:  # e.g. only float64 asked for on a device without it
            continue
        best: dict[tuple[str, str, float], float] = {}
        errors: dict[tuple[str, str, float], dict[str, float]] = {}
        for index in range(passes):
            if index:
                log(f"{problem.name}: timing pass {index + 1} of {passes}")
            # Every other pass runs backwards, so that a configuration timed during a busy
            # spell of a shared machine in one pass is timed at another moment in the next.
            for config in configs if index % 2 == 0 else configs[::-1]:
                integrator, precision, dt = config
                steps = problem.steps(dt)
                system = problem.system(Integration(integrator, problem.duration / steps,
                                                    steps, precision))
                with warnings.catch_warnings():
                    # A well-posed problem may still trip the float32 resolution warning
                    # at its smallest steps; the error column shows the effect.
                    warnings.simplefilter("ignore")
                    if index == 0:
                        _warm_up(system, runtime)
                    seconds, sim, start = _timed_runs(problem, system, runtime, repeats)
                best[config] = min(best.get(config, math.inf), seconds)
                if index == 0:
                    # Every run is the same deterministic computation: errors once.
                    with np.errstate(all="ignore"):  # a blown-up state is a result too
                        found = problem.errors(sim, start)
                    errors[config] = {k: v if math.isfinite(v) else math.inf
                                      for k, v in found.items()}
                    shown = ", ".join(f"{k} {v:.3g}" for k, v in found.items())
                    log(f"{problem.name}: {integrator} {precision} dt="
                        f"{system.integration.timestep:.4g} ({steps:,} steps): "
                        f"{1e3 * seconds / problem.duration:.4g} ms/time unit, {shown}")
                del sim
        rows = []
        for config in configs:
            integrator, precision, dt = config
            steps = problem.steps(dt)
            ms = 1e3 * best[config]
            rows += [Result(problem.name, measure, integrator, precision,
                            problem.duration / steps, steps, problem.duration,
                            problem.particles, errors[config][measure], ms,
                            ms / problem.duration) for measure in problem.measures]
        log(f"{problem.name}: {len(configs)} configurations in "
            f"{time.perf_counter() - began:.0f} s")
        cheapest = min(r.ms_per_time_unit for r in rows)
        results += [dataclasses.replace(r, relative_cost=r.ms_per_time_unit / cheapest)
                    for r in rows]
    return results


# -- reporting -----------------------------------------------------------------------------


def environment(device: str | Runtime | None = None) -> dict[str, str]:
    """Where the numbers were measured: CPU, cores, OpenCL device and platform versions."""
    import pyopencl as cl

    runtime = _open_runtime(device)
    from particles.tools.machine import cpu_model

    cpu = cpu_model()
    dev = runtime.device
    return {
        "cpu": cpu,
        "logical cores": str(os.cpu_count()),
        "device": runtime.device_name,
        "device version": dev.version.strip(),
        "driver version": dev.driver_version.strip(),
        "platform version": dev.platform.version.strip(),
        "compute units": str(dev.max_compute_units),
        "fp64": "yes" if runtime.has_fp64 else "no",
        # The machine may be shared: the load when the run began qualifies its timings.
        "load average (1 min) at start": (f"{os.getloadavg()[0]:.2f}"
                                          if hasattr(os, "getloadavg") else "n/a"),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pyopencl": cl.VERSION_TEXT,
    }


def _configurations(results: Sequence[Result], problem: str) -> list[tuple[Result, ...]]:
    """The problem's configurations in order, each as its results (one per measure)."""
    grouped: dict[tuple[str, str, float], list[Result]] = {}
    for r in results:
        if r.problem == problem:
            grouped.setdefault((r.integrator, r.precision, r.timestep), []).append(r)
    order = {name: i for i, name in enumerate(INTEGRATORS)}
    keys = sorted(grouped, key=lambda k: (order.get(k[0], 99), k[1], -k[2]))
    return [tuple(grouped[k]) for k in keys]


def _problems_in(results: Sequence[Result]) -> list[str]:
    return list(dict.fromkeys(r.problem for r in results))


def table_rows(results: Sequence[Result], problem: str) -> tuple[list[str], list[list[str]]]:
    """Header and formatted rows of one problem's table."""
    configs = _configurations(results, problem)
    measures = [r.measure for r in configs[0]] if configs else []
    header = ["integrator", "precision", "dt", "steps", *measures, "ms / time unit",
              "x cheapest"]
    rows = []
    for group in configs:
        first = group[0]
        rows.append([first.integrator, first.precision, f"{first.timestep:.4g}",
                     f"{first.steps:,}", *(f"{r.error:.2e}" for r in group),
                     f"{first.ms_per_time_unit:.4g}", f"{first.relative_cost:.3g}"])
    return header, rows


def _aligned(cells: Sequence[str], widths: Sequence[int], left: int = 2) -> str:
    """One table line: the first ``left`` columns (names) left-aligned, numbers right."""
    return "  ".join(c.ljust(w) if i < left else c.rjust(w)
                     for i, (c, w) in enumerate(zip(cells, widths, strict=True)))


def format_tables(results: Sequence[Result], titles: dict[str, str] | None = None) -> str:
    """Plain-text tables, one per problem, columns aligned."""
    titles = titles or {}
    out = []
    for problem in _problems_in(results):
        header, rows = table_rows(results, problem)
        widths = [max(len(c) for c in col) for col in zip(header, *rows, strict=True)]
        out.append(f"{problem}: {titles[problem]}" if problem in titles else problem)
        out.append(_aligned(header, widths))
        out.append("  ".join("-" * w for w in widths))
        out += [_aligned(r, widths) for r in rows]
        out.append("")
    return "\n".join(out)


def format_markdown(results: Sequence[Result], titles: dict[str, str] | None = None,
                    env: dict[str, str] | None = None) -> str:
    """The same tables as markdown, under a list of where they were measured."""
    titles = titles or {}
    out = []
    if env:
        out += [f"- {k}: {v}" for k, v in env.items()]
        out.append("")
    for problem in _problems_in(results):
        header, rows = table_rows(results, problem)
        out.append(f"### {problem}")
        out.append("")
        if problem in titles:
            out += [titles[problem][0].upper() + titles[problem][1:] + ".", ""]
        out.append("| " + " | ".join(header) + " |")
        out.append("|" + "|".join("---" if i < 2 else "---:" for i in range(len(header))) + "|")
        out += ["| " + " | ".join(r) + " |" for r in rows]
        out.append("")
    return "\n".join(out)


def write_csv(results: Sequence[Result], path: str | os.PathLike[str]) -> None:
    """One row per result (configuration x error measure), columns CSV_COLUMNS."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_COLUMNS)
        for r in results:
            writer.writerow([repr(v) if isinstance(v, float) else v
                             for v in dataclasses.astuple(r)])


def read_csv(path: str | os.PathLike[str]) -> list[Result]:
    """Results back from a file :func:`write_csv` wrote (to re-plot or re-tabulate a run)."""
    types = {f.name: f.type for f in dataclasses.fields(Result)}
    convert = {"str": str, "int": int, "float": float}
    with open(path, newline="") as f:
        return [Result(**{k: convert[types[k]](v) for k, v in row.items()})
                for row in csv.DictReader(f)]


def _require_matplotlib() -> None:

    require("matplotlib", "plot", "accuracy --plot")


def plot(results: Sequence[Result], path: str | os.PathLike[str],
         titles: dict[str, str] | None = None) -> None:
    """Log-log error against ms per time unit, one panel per problem and error measure,
    one line per integrator (solid float64, dashed float32). Needs matplotlib."""
    _require_matplotlib()
    from matplotlib import ticker
    from matplotlib.figure import Figure  # no pyplot: no global backend state (Agg renders)

    panels = list(dict.fromkeys((r.problem, r.measure) for r in results))
    cols = min(3, len(panels))
    rows = max(1, -(-len(panels) // cols))
    fig = Figure(figsize=(5.2 * cols, 4.2 * rows + 0.6), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    colours = dict(zip(INTEGRATORS, ("C0", "C3", "C2", "C1", "C4"), strict=True))
    markers = dict(zip(INTEGRATORS, "osD^v", strict=True))
    for ax, (problem, measure) in zip(axes, panels, strict=False):
        for integrator in INTEGRATORS:
            for precision, style in (("float64", "-"), ("float32", "--")):
                # In timestep order (largest first), not cost order: where timing noise
                # makes a smaller step look cheaper, the line shows it by doubling back.
                pts = sorted((-r.timestep, r.ms_per_time_unit, r.error) for r in results
                             if (r.problem, r.measure, r.integrator, r.precision)
                             == (problem, measure, integrator, precision)
                             and math.isfinite(r.error) and r.error > 0)
                if pts:
                    _, cost, error = zip(*pts, strict=True)
                    ax.loglog(cost, error, style, marker=markers[integrator],
                              color=colours[integrator], ms=4,
                              label=f"{integrator} {precision}")
        ax.set_title(f"{problem}: {measure}", fontsize=10)
        ax.set_xlabel("ms per simulated time unit")
        ax.set_ylabel(measure)
        ax.grid(True, which="major", alpha=0.3)
        # Plain numbers at 1, 2 and 5 per decade: a panel may span less than one decade.
        ax.xaxis.set_minor_locator(ticker.LogLocator(subs=(2.0, 5.0)))
        for axis in (ax.xaxis.set_major_formatter, ax.xaxis.set_minor_formatter):
            axis(ticker.FuncFormatter(lambda v, _pos: f"{v:g}"))
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fig.suptitle("particles-sim accuracy: error against time cost (solid float64, dashed "
                 "float32; one point per timestep)", fontsize=11)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=5, fontsize=8)
    fig.savefig(path, dpi=100)


# -- command line --------------------------------------------------------------------------


def _names(allowed: Sequence[str]) -> Callable[[str], list[str]]:
    def parse(text: str) -> list[str]:
        names = [n.strip() for n in text.split(",") if n.strip()]
        bad = [n for n in names if n not in allowed]
        if bad or not names:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated names from {', '.join(allowed)}; got {text!r}")
        return names
    return parse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="small sizes and few configurations (seconds, for tests)")
    parser.add_argument("--problems", type=_names(PROBLEM_NAMES), metavar="LIST",
                        help=f"comma-separated subset of {', '.join(PROBLEM_NAMES)}")
    parser.add_argument("--integrators", type=_names(INTEGRATORS), metavar="LIST",
                        help=f"comma-separated subset of {', '.join(INTEGRATORS)}")
    parser.add_argument("--precisions", type=_names(PRECISIONS), metavar="LIST",
                        help="comma-separated subset of float32, float64 (default: both "
                             "where the device has fp64)")
    parser.add_argument("--csv", metavar="PATH", help="write the results as CSV")
    parser.add_argument("--plot", metavar="PATH",
                        help="write a log-log plot of error against time as PNG (matplotlib)")
    parser.add_argument("--markdown", metavar="PATH", help="write the tables as markdown")
    parser.add_argument("--quiet", "-q", action="store_true",
                        help="no progress lines on stderr")
    parser.add_argument("--device", metavar="DEV",
                        help="OpenCL device: a name substring or 'platform:device' index "
                             "(default: PYOPENCL_CTX, else the PoCL CPU device)")


def main(args: argparse.Namespace) -> int:
    if args.plot:
        _require_matplotlib()  # before minutes of running, not after
    runtime = _open_runtime(args.device)
    env = environment(runtime)
    log = (lambda _m: None) if args.quiet else _stderr_log
    log(f"accuracy on {env['device']}, {env['platform version']}; CPU {env['cpu']}, "
        f"{env['logical cores']} logical cores")
    problems = make_problems(args.quick, args.problems)
    titles = {p.name: p.title for p in problems}
    results = run_accuracy([p.name for p in problems], args.integrators, args.precisions,
                           quick=args.quick, device=runtime, log=log)
    print(format_tables(results, titles))
    if args.csv:
        write_csv(results, args.csv)
    if args.markdown:
        Path(args.markdown).write_text(format_markdown(results, titles, env))
    if args.plot:
        plot(results, args.plot, titles)
    return 0
