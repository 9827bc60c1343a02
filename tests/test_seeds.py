"""The scene's seed is 64 bits wide, and all of them reach every random stream.

The kernels' streams (force noise, turbulence) get the seed as two uint32 halves
(``step_params.seed_lo``/``seed_hi``, kernels/common.h) and key themselves with
``stream_seed``, which hashes the high half into the low one: seeds that differ only
above bit 31 (5 and 2**32 + 5) give different streams, and seeds sharing their low half
never share a key. The host streams (initial particles, emitters) are NumPy
SeedSequences of the whole seed. The same seed always gives the same bytes.
"""

from __future__ import annotations

import numpy as np
import pytest

from particles.emitters import emitter_rng
from particles.errors import SceneError
from particles.forces import turbulence
from particles.params import step_bytes, step_dtype
from particles.scene import from_dict
from particles.scene.model import ExplicitParticle, Force, InitialParticles, Integration, System
from particles.simulation import Simulation

LOW = 5
HIGH = 2**32 + 5  # the same low 32 bits as LOW
MAX = 2**63 - 1

#: A scene whose only randomness is force noise: a well pulling particles at rest.
NOISY = {"initialParticles": {"particles": [{"position": [0.1 * i, 0.3, -0.2]}
                                            for i in range(1, 33)]},
         "forces": [{"kernel": "gravity", "strength": 1.0, "noise": 0.8, "mass": 1e10,
                     "particle": {"fixed": True, "x": 0.0, "y": 0.0, "z": 0.0}}]}


def noisy_positions(runtime, seed: int, steps: int = 4) -> bytes:
    sim = Simulation(from_dict(NOISY), runtime=runtime, seed=seed)
    sim.step(steps)
    return sim.download("particle_pos").tobytes()


@pytest.mark.parametrize(("a", "b"), [(LOW, HIGH), (0, 2**62), (MAX, MAX - 2**32),
                                      (2**40, 2**41)])
def test_seeds_differing_only_in_their_high_half_give_different_noise(runtime, a, b):
    assert (a ^ b) & 0xFFFFFFFF == 0
    assert noisy_positions(runtime, a) != noisy_positions(runtime, b)


@pytest.mark.parametrize("seed", [LOW, HIGH, MAX])
def test_the_same_seed_gives_the_same_bytes(runtime, seed):
    assert noisy_positions(runtime, seed) == noisy_positions(runtime, seed)


def test_the_scene_seed_and_the_argument_are_the_same_stream(runtime):
    scene = from_dict({**NOISY, "seed": HIGH})
    sim = Simulation(scene, runtime=runtime)
    sim.step(4)
    assert sim.download("particle_pos").tobytes() == noisy_positions(runtime, HIGH)


def test_seeds_up_to_2_63_minus_1_are_accepted_and_no_further(runtime):
    system = from_dict(NOISY)
    assert Simulation(system, runtime=runtime, seed=MAX).seed == MAX
    assert Simulation(system, runtime=runtime, seed=np.uint64(MAX)).seed == MAX
    assert from_dict({**NOISY, "seed": MAX}).seed == MAX
    with pytest.raises(ValueError, match=r"2\*\*63 - 1"):
        Simulation(system, runtime=runtime, seed=2**63)
    with pytest.raises(SceneError, match="seed"):
        from_dict({**NOISY, "seed": 2**63})


def test_the_step_parameters_carry_both_halves():
    for seed in (0, LOW, HIGH, MAX, 0xDEADBEEF_01234567):
        for real in (np.float32, np.float64):
            raw = step_bytes(real, dt=0.1, dt_prev=0.1, time=0.0, step_index=3, frame=0,
                             seed=seed)
            assert len(raw) == step_dtype(real).itemsize
            step = np.frombuffer(raw, step_dtype(real))[0]
            assert int(step["seed_lo"]) | int(step["seed_hi"]) << 32 == seed


def test_stream_keys_of_seeds_sharing_their_low_half_are_all_distinct():
    """stream_seed is lo ^ hash(hi ^ c) with a bijective hash: for one low half, every
    high half gives its own key (the streams of such seeds never coincide)."""
    keys = {turbulence.stream_seed((hi << 32) | LOW) for hi in range(4096)}
    assert len(keys) == 4096
    assert turbulence.stream_seed(LOW) != turbulence.stream_seed(HIGH)


def _signed_unit(key: int, particle: np.ndarray, step: int, k: int) -> np.ndarray:
    """kernels/lanes.h's lane_signed_unit on the host."""
    h = turbulence.hash_u32
    per_step = h(np.uint32(step) ^ h(np.uint32(k)))
    bits = h(np.uint32(key) ^ h(particle.astype(np.uint32) ^ per_step))
    return (bits >> np.uint32(8)).astype(np.float64) / 8388608.0 - 1.0


@pytest.mark.parametrize("seed", [LOW, HIGH, MAX])
def test_device_noise_is_the_documented_hash_of_the_whole_seed(runtime, seed):
    """The noise factor each particle gets is 1 + noise * u, u the hash of
    stream_seed(seed) (both halves), the particle, the step and the force's record."""
    if not runtime.has_fp64:
        pytest.skip("needs float64 for an exact comparison")
    wind = Force("wind", strength=1.0, noise=0.5, position=(1.0, 2.0, -0.5))
    pos = np.random.default_rng(0).uniform(-1, 1, (64, 3))
    system = System(initial_particles=InitialParticles(particles=tuple(
        ExplicitParticle(tuple(map(float, p))) for p in pos)), forces=(wind,),
        integration=Integration(precision="float64"), seed=seed)
    sim = Simulation(system, runtime=runtime)
    sim.step(2)
    got = sim.accelerations()
    offset = sim.build.params.point_groups[0].offset  # the force's record: its stream
    step = sim.state.clock.step_index
    u = _signed_unit(turbulence.stream_seed(seed), np.arange(64), step, offset)
    want = np.asarray(wind.position)[None, :] * (1 + 0.5 * u)[:, None]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)


def test_host_streams_take_the_whole_seed(runtime):
    assert not np.array_equal(emitter_rng(LOW, 0).random(8), emitter_rng(HIGH, 0).random(8))
    assert not np.array_equal(emitter_rng(LOW, 0, "jet").random(8),
                              emitter_rng(HIGH, 0, "jet").random(8))
    boxed = from_dict({"initialParticles": {"count": 16}})
    a = Simulation(boxed, runtime=runtime, seed=LOW).positions
    b = Simulation(boxed, runtime=runtime, seed=HIGH).positions
    c = Simulation(boxed, runtime=runtime, seed=HIGH).positions
    assert not np.array_equal(a, b)
    assert np.array_equal(b, c)
