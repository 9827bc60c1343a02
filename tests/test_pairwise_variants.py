"""Every layout of kernels/pairwise.cl against the NumPy reference, on random inputs.

The layouts (PAIR_VARIANT 0, 1, 2, the last with 1, 2 or 4 particles i per work item; see
the top of pairwise.cl and particles.runtime.tuning) must compute the same sums up to
rounding, at counts around work-group, vector and items-per-work-group sizes, with dead
slots skipped, for every law: the paper's, Plummer, Newtonian, boids and n-body plus
boids. Tolerances are relative to the largest acceleration: float64
1e-12 (summation order only), float32 1e-4 (a few thousand float32 terms).

Boids' separation is discontinuous at its radius: a neighbour whose distance lies within
rounding of the radius is inside in one precision and outside in the other, a jump of
separation * r in the force. Particles with such a neighbour (|d - radius| within
AMBIGUOUS of the radius: float32 rounding of d^2 and of radius^2 moves the decision by
at most ~2.5e-7 of it) are left out of the comparison; they are ~1 in 10^4 (at most
0.3% in 120 draws), so the rest still tests every sum.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from particles.params import layout, pack, step_params
from particles.reference import physics as ref
from particles.runtime.tuning import pair_layout
from particles.scene.model import Force, Softening, System

COUNTS = (1, 63, 64, 65, 1000, 4097)
TOL = {"float32": 1e-4, "float64": 1e-12}
AMBIGUOUS = 1e-6
DT_PREV = 0.01

BOIDS = Force("boids", strength=1.0, cohesion=0.5, separation=2.0, separation_radius=0.2,
              alignment=0.3)
LAWS = {
    "paper": (Force("nbody", strength=1.5),),
    "plummer": (Force("nbody", softening=Softening("plummer", 0.05)),),
    "newton": (Force("nbody", softening=Softening("plummer", 0.0)),),
    "boids": (BOIDS,),
    "nbody+boids": (Force("nbody"), BOIDS),
}

LAYOUTS = {
    "plain": {"PAIR_VARIANT": 0},
    "lanes-16x1": {"PAIR_VARIANT": 1, "PAIR_VW": 16, "PAIR_I": 1},
    "lanes-8x2": {"PAIR_VARIANT": 1, "PAIR_VW": 8, "PAIR_I": 2, "PARTICLES_SQRT_BUILTIN": False},
    "lanes-4x2": {"PAIR_VARIANT": 1, "PAIR_VW": 4, "PAIR_I": 2},
    "tiled-128": {"PAIR_VARIANT": 2, "PAIR_TILE": 128, "PAIR_UNROLL": 8},
    "tiled-96": {"PAIR_VARIANT": 2, "PAIR_TILE": 96, "PAIR_UNROLL": 4},
    "tiled-128-i2": {"PAIR_VARIANT": 2, "PAIR_TILE": 128, "PAIR_UNROLL": 8, "PAIR_I_PER_ITEM": 2},
    "tiled-96-i4": {"PAIR_VARIANT": 2, "PAIR_TILE": 96, "PAIR_UNROLL": 4, "PAIR_I_PER_ITEM": 4},
    "tiled-256-i2": {"PAIR_VARIANT": 2, "PAIR_TILE": 256, "PAIR_UNROLL": 16,
                     "PAIR_I_PER_ITEM": 2},
    # NVIDIA only (inline PTX): native arithmetic in its flush-to-zero forms.
    "tiled-128-ptx": {"PAIR_VARIANT": 2, "PAIR_TILE": 128, "PAIR_UNROLL": 8,
                      "PAIR_NATIVE": True, "PAIR_PTX_FTZ": True},
    "tiled-256-i2-ptx": {"PAIR_VARIANT": 2, "PAIR_TILE": 256, "PAIR_UNROLL": 16,
                         "PAIR_I_PER_ITEM": 2, "PAIR_NATIVE": True, "PAIR_PTX_FTZ": True},
}


def law_defines(forces) -> dict:
    """The defines a scene with ``forces`` builds pairwise.cl with (from the registry)."""
    system = System(forces=forces)
    return {"VELOCITY_FROM_PREV": True} | layout(system).pair_defines(system)


def reference(forces, pos, prev, mass, alive):
    """What the kernel must give at every live slot (dead slots are left out of the sums)."""
    out = np.zeros_like(pos)
    p, q, m = pos[alive], prev[alive], mass[alive]
    for f in forces:
        if f.kernel == "nbody":
            out[alive] += ref.nbody_accel(p, m, f.strength, f.softening)
        else:
            out[alive] += ref.boids_accel(p, q, DT_PREV, f)
    return out


def ambiguous(forces, pos, alive) -> np.ndarray:
    """Particles with a live neighbour at the boids separation radius, up to rounding."""
    out = np.zeros(len(pos), bool)
    for f in forces:
        if f.kernel == "boids":
            radius = f.separation_radius
            d = np.sqrt(((pos[None, :, :] - pos[:, None, :]) ** 2).sum(axis=2))
            out |= ((np.abs(d - radius) < AMBIGUOUS * radius) & alive[None, :]).any(axis=1)
    return out


def run_kernel(runtime, defines, pos, prev, mass, death, frame, local_size, forces):
    real = np.float64 if defines.get("PRECISION_DOUBLE") else np.float32
    n = len(pos)
    ctx, queue = runtime.context, runtime.queue
    kernel = cl.Kernel(runtime.program("pairwise.cl", defines), "pair_forces")

    def buf(host):
        return cl.Buffer(ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=host)

    p4 = np.zeros((n, 4), real)
    p4[:, :3] = pos
    q4 = np.zeros((n, 4), real)
    q4[:, :3] = prev
    out = np.full((n, 4), np.nan, real)  # poisoned: every slot must be written
    out_buf = cl.Buffer(ctx, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR, hostbuf=out)
    global_size = -(-n // local_size) * local_size
    params = pack(System(forces=forces)).astype(real)
    step = step_params(real, dt=DT_PREV, dt_prev=DT_PREV, time=0.0, step_index=0, frame=frame,
                       seed=0)
    kernel(queue, (global_size,), (local_size,), buf(p4), buf(q4), buf(mass.astype(real)),
           buf(death), out_buf, buf(params), np.uint32(n), step)
    cl.enqueue_copy(queue, out, out_buf)
    return out


def random_inputs(rng, n, coincident=True):
    pos = rng.uniform(-0.5, 0.5, (n, 3))
    if coincident and n > 3:
        pos[1] = pos[0]  # coincident pairs must contribute 0, never NaN
        pos[3] = pos[2]
    prev = pos - rng.normal(0, 0.02, (n, 3))
    mass = rng.uniform(0.5, 2.0, n) * 1e9
    # Dead slots: death frame in the past; alive ones immortal (-1) or dying later.
    death = np.where(rng.random(n) < 0.25, rng.integers(0, 5, n),
                     np.where(rng.random(n) < 0.5, -1, 10)).astype(np.int32)
    return pos, prev, mass, death


def check(runtime, layout, law, precision, counts, seed, lifetime=True, local_size=None,
          spread=1.0):
    if precision == "float64" and not runtime.has_fp64:
        pytest.skip("no float64 on this device")
    if layout.get("PAIR_PTX_FTZ") and not runtime.traits.is_nvidia:
        pytest.skip("PAIR_PTX_FTZ is inline PTX: NVIDIA only")
    rng = np.random.default_rng(seed)
    forces = LAWS[law]
    defines = law_defines(forces) | layout
    if precision == "float64":
        defines["PRECISION_DOUBLE"] = True
    if lifetime:
        defines["HAS_LIFETIME"] = True
    real = np.float64 if precision == "float64" else np.float32
    frame = 5
    for n in counts:
        pos, prev, mass, death = random_inputs(rng, n)
        pos, prev = pos * spread, prev * spread
        if not lifetime:
            death[:] = -1
        # The kernel sees float32-rounded inputs in float32 builds: so does the reference.
        pos, prev, mass = (x.astype(real).astype(np.float64) for x in (pos, prev, mass))
        alive = (death < 0) | (frame < death)
        got = run_kernel(runtime, defines, pos, prev, mass, death, frame,
                         local_size or runtime.work_group_size, forces)
        assert np.isfinite(got).all(), f"seed {seed}, n {n}: non-finite accelerations"
        assert (got[:, 3] == 0).all()
        want = reference(forces, pos, prev, mass, alive)
        scale = max(float(np.abs(want[alive]).max()) if alive.any() else 0.0, 1e-30)
        compared = alive & ~ambiguous(forces, pos, alive)
        assert compared.sum() >= alive.sum() - max(2, alive.sum() // 100), f"seed {seed}, n {n}"
        err = float(np.abs(got[compared, :3] - want[compared]).max()) if compared.any() else 0.0
        assert err <= TOL[precision] * scale, (
            f"seed {seed}, n {n}: max error {err:.3g} vs scale {scale:.3g} ({precision})")


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("layout", ["plain", "lanes-16x1", "tiled-128", "tiled-128-i2"])
def test_layouts_match_numpy(runtime, seed, layout, law, precision):
    check(runtime, LAYOUTS[layout], law, precision, COUNTS, seed)


@pytest.mark.parametrize("layout", ["lanes-4x2", "lanes-8x2", "tiled-96", "tiled-96-i4"])
def test_other_layout_parameters(runtime, seed, layout):
    check(runtime, LAYOUTS[layout], "nbody+boids", "float32", COUNTS, seed)


@pytest.mark.parametrize("layout", ["lanes-16x1", "tiled-128", "tiled-256-i2", "tiled-96-i4",
                                    "tiled-128-ptx", "tiled-256-i2-ptx"])
def test_native_arithmetic_layouts(runtime, seed, layout):
    check(runtime, LAYOUTS[layout] | {"PAIR_NATIVE": True}, "paper", "float32", COUNTS, seed)
    check(runtime, LAYOUTS[layout] | {"PAIR_NATIVE": True}, "nbody+boids", "float32", COUNTS,
          seed)


@pytest.mark.parametrize("native", [False, True])
@pytest.mark.parametrize("scale", [1e13, 1e-13])
@pytest.mark.parametrize("layout", ["lanes-16x1", "tiled-128", "tiled-128-i2", "tiled-128-ptx"])
def test_far_and_near_scales_keep_float32_precision(runtime, seed, layout, scale, native):
    """The fast forms keep every factor in range where the plain one does."""
    layout = LAYOUTS[layout] | ({"PAIR_NATIVE": True} if native else {})
    check(runtime, layout, "paper", "float32", (65, 1000), seed, spread=scale)


@pytest.mark.parametrize("layout", ["lanes-16x1", "tiled-128", "tiled-96-i4"])
def test_immortal_scenes_and_other_work_group_sizes(runtime, seed, layout):
    check(runtime, LAYOUTS[layout], "nbody+boids", "float32", (1, 65, 1000), seed,
          lifetime=False, local_size=32)


@pytest.mark.parametrize("local_size", [None, 32])
@pytest.mark.parametrize("items", [2, 4])
def test_items_per_work_item_at_their_group_edges(runtime, seed, items, local_size):
    """Several i per work item: a work-group covers items * local_size slots, so counts
    just around multiples of that (and of the tile) must leave no slot unwritten and
    write none past the count; the groups without slots return whole."""
    ls = local_size or runtime.work_group_size
    edge = items * ls
    counts = (edge - 1, edge, edge + 1, 2 * edge + 1, 3 * edge - 1)
    layout = {"PAIR_VARIANT": 2, "PAIR_TILE": 96, "PAIR_UNROLL": 4, "PAIR_I_PER_ITEM": items}
    check(runtime, layout, "nbody+boids", "float32", counts, seed, local_size=local_size)
    check(runtime, layout | {"PAIR_NATIVE": True}, "paper", "float32", counts, seed,
          local_size=local_size)


@pytest.mark.parametrize("items", [2, 4])
def test_items_per_work_item_are_deterministic(runtime, seed, items):
    """The same inputs give the same bits on every launch, and each i's sum is the one
    a single i per work item computes (same j order, same operations)."""
    rng = np.random.default_rng(seed)
    forces = LAWS["nbody+boids"]
    n = 1000
    pos, prev, mass, death = random_inputs(rng, n)
    base = law_defines(forces) | {"HAS_LIFETIME": True, "PAIR_VARIANT": 2, "PAIR_TILE": 128,
                                  "PAIR_UNROLL": 8}
    for native in (False, True):
        one = base | ({"PAIR_NATIVE": True} if native else {})
        several = one | {"PAIR_I_PER_ITEM": items}
        runs = [run_kernel(runtime, several, pos, prev, mass, death, 5,
                           runtime.work_group_size, forces) for _ in range(3)]
        for other in runs[1:]:
            np.testing.assert_array_equal(other, runs[0])
        single = run_kernel(runtime, one, pos, prev, mass, death, 5, runtime.work_group_size,
                            forces)
        np.testing.assert_array_equal(runs[0], single)


def test_tuned_layout_of_this_device(runtime, seed):
    layout = pair_layout(runtime.device, double=False).defines()
    check(runtime, layout, "nbody+boids", "float32", COUNTS, seed)
    if runtime.has_fp64:
        layout = pair_layout(runtime.device, double=True).defines()
        check(runtime, layout, "paper", "float64", COUNTS, seed)


@pytest.mark.parametrize("native", [False, True])
@pytest.mark.parametrize("layout", ["plain", "lanes-16x1", "tiled-128", "tiled-128-i2",
                                    "tiled-128-ptx"])
def test_coincident_and_overflowing_pairs_stay_finite(runtime, layout, native):
    """d = 0 contributes 0, and a d^2 that overflows float32 gives 0 (the law's limit)."""
    if LAYOUTS[layout].get("PAIR_PTX_FTZ") and not runtime.traits.is_nvidia:
        pytest.skip("PAIR_PTX_FTZ is inline PTX: NVIDIA only")
    defines = law_defines(LAWS["nbody+boids"]) | LAYOUTS[layout]
    if native:
        defines["PAIR_NATIVE"] = True
    pos = np.array([[0.5, 0.5, 0.5]] * 3 + [[0.7, 0.5, 0.5], [1e20, 0, 0], [-1e20, 0, 0]])
    mass = np.full(len(pos), 1e10)
    death = np.full(len(pos), -1, np.int32)
    got = run_kernel(runtime, defines, pos, pos.copy(), mass, death, 0, runtime.work_group_size,
                     LAWS["nbody+boids"])
    assert np.isfinite(got).all()
    np.testing.assert_array_equal(got[0], got[1])  # coincident ones feel the same pulls
