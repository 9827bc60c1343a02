"""The integrators give the same bits whatever LANES (particles per work item) is.

CPUs run the integrator kernels with a vector of particles per work item, GPUs with
one (kernels/lanes.h, particles.runtime.tuning.lane_width); the NumPy-reference tests
of test_kernels.py and test_integrators.py run with the device's own choice. Here each
width is compared with LANES = 1 on scenes that use every code path of the lanes:
every point force (both gravity laws, normal with an integer and a general exponent
and a distance range, wind), noise, fixed particles, mortal emitted particles (dead
slots in the middle of the range) and n-body pair forces, at counts that leave a
partial group at the end. Every lane does the operations of LANES = 1 in the same
order, so the frames must be equal bit for bit, not merely close.
"""

from __future__ import annotations

import numpy as np
import pytest

from particles.scene.model import (
    Emitter,
    ExplicitParticle,
    Falloff,
    Force,
    InitialParticles,
    Integration,
    Softening,
    System,
)
from particles.simulation import Simulation

INTEGRATORS = ["verlet", "euler", "symplectic-euler", "leapfrog", "rk4"]
WIDTHS = (4, 8, 16)

POINT_FORCES = (
    Force("gravity", mass=2e9, position=(0.2, 0.1, 0.0)),
    Force("gravity", mass=1e9, position=(-0.3, 0.0, 0.1), noise=0.3,
          softening=Softening("plummer", 0.05)),
    Force("normal", strength=0.5, falloff=Falloff(2.0), position=(0.0, 0.3, 0.0)),
    Force("normal", strength=0.2, falloff=Falloff(1.5, 0.1, 0.8), position=(0.1, -0.2, 0.2)),
    Force("wind", strength=0.1, falloff=Falloff(1.0), position=(1.0, 0.5, 0.0)),
)


def scene(seed: int, kernel: str, precision: str, n: int, pairs: bool) -> System:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-0.5, 0.5, (n, 3))
    pos[0] = POINT_FORCES[0].position  # on a well: the d = 0 lanes
    vel = rng.normal(0, 0.1, (n, 3))
    fixed = rng.random(n) < 0.1
    particles = tuple(ExplicitParticle(tuple(map(float, p)), tuple(map(float, v)),
                                       float(m), bool(f))
                      for p, v, m, f in zip(pos, vel, rng.uniform(1e7, 5e7, n), fixed,
                                            strict=True))
    forces = POINT_FORCES + ((Force("nbody", softening=Softening("plummer", 0.05)),)
                             if pairs else ())
    return System(
        initial_particles=InitialParticles(particles=particles),
        forces=forces,
        # Mortal newborns: slots die and are reused in the middle of the range.
        emitters=(Emitter(birth_rate=7, lifetime=3, lifetime_noise=0.5, initial_velocity=0.3,
                          initial_velocity_noise=0.5, position=(0.05, 0.0, 0.0)),),
        integration=Integration(kernel, 0.004, 2, precision),
        seed=seed,
    )


def frames(runtime, monkeypatch, system: System, lanes: int) -> list[np.ndarray]:
    monkeypatch.setenv("PARTICLES_LANES", str(lanes))
    sim = Simulation(system, runtime=runtime)
    assert sim.stepper.lane_items(sim.state) == -(-sim.count // lanes)
    out = []
    for _ in range(5):
        sim.step()
        out += [sim.positions, sim.velocities]
    return out


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("kernel", INTEGRATORS)
@pytest.mark.parametrize(("n", "pairs"), [(61, True), (1000, False)])
def test_every_width_gives_the_bits_of_one_lane(runtime, monkeypatch, seed, kernel, precision,
                                                n, pairs):
    if precision == "float64" and not runtime.has_fp64:
        pytest.skip(f"{runtime.device_name} has no fp64")
    system = scene(seed, kernel, precision, n, pairs)
    expected = frames(runtime, monkeypatch, system, 1)
    assert all(np.isfinite(a).all() for a in expected)
    for lanes in WIDTHS:
        got = frames(runtime, monkeypatch, system, lanes)
        for k, (a, b) in enumerate(zip(got, expected, strict=True)):
            np.testing.assert_array_equal(
                a, b, err_msg=f"seed {seed}, LANES={lanes}, frame {k // 2}, "
                              f"{'velocities' if k % 2 else 'positions'}")


@pytest.mark.parametrize("via", ["check", "render"])
@pytest.mark.parametrize("lanes", (1, *WIDTHS))
@pytest.mark.parametrize("n", [1, 63, 200])
def test_check_counts_every_broken_particle_at_every_width(runtime, monkeypatch, seed, lanes,
                                                           n, via):
    """kernels/check.cl (Simulation.check) and the projection of a written frame
    (project.cl, Simulation.render) take LANES particles per work item too: each
    non-finite or exploded live particle is counted once, wherever it sits in its group,
    and a broken state draws nothing."""
    import pyopencl as cl

    from particles.errors import SimulationError

    monkeypatch.setenv("PARTICLES_LANES", str(lanes))
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (n, 3))
    sim = Simulation(System(initial_particles=InitialParticles(particles=tuple(
        ExplicitParticle(tuple(map(float, p))) for p in pos))), runtime=runtime)
    sim.check()  # healthy: no error
    state = np.zeros((sim.state.capacity, 4), np.float32)
    cl.enqueue_copy(sim.runtime.queue, state, sim.state.buffers.particle_pos)
    broken = rng.choice(n, size=min(n, 7), replace=False)
    kinds = rng.integers(0, 4, len(broken))  # NaN, +inf, -inf in one axis; far in one axis
    values = (np.nan, np.inf, -np.inf, 1e30)
    for i, k in zip(broken, kinds, strict=True):
        state[i, rng.integers(0, 3)] = values[k]
    state[n:, :3] = np.nan  # slots past the count are never counted
    cl.enqueue_copy(sim.runtime.queue, sim.state.buffers.particle_pos, state)
    nonfinite, exploded = int((kinds < 3).sum()), int((kinds == 3).sum())
    with pytest.raises(SimulationError) as err:
        sim.check() if via == "check" else sim.render()
    text = str(err.value)
    assert (f"{nonfinite:,} particle(s) with non-finite" in text) == bool(nonfinite), text
    assert (f"{exploded:,} particle(s) beyond" in text) == bool(exploded), text
