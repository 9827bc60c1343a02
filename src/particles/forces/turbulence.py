"""``turbulence``: divergence-free curl noise (kernels/forces/turbulence.cl).

    a = strength * (curl Psi)(p / size, flow * t) * F

(Bridson, Hourihan and Nordenstam 2007, "Curl-noise for procedural fluid flow".) Psi is
three independent gradient-noise fields seeded from the scene's seed; the curl is taken
with respect to Psi's argument, so ``size`` is the features' length and ``strength`` the
speed; ``flow`` is how fast the field evolves (0: frozen), ``octaves`` how many finer
layers of detail it has (each at half the speed of the previous); F is the falloff every
point force has. This module evaluates the same field in NumPy (float64), with the
kernel's hash, gradients, fade and octaves (see the kernel's comment), for the tests.
The field is evaluated at the time a step starts (all of rk4's stages see one field).
"""

from __future__ import annotations

import numpy as np

from particles.forces import keys
from particles.forces._laws import falloff
from particles.forces.kind import POINT, ForceKind, Key

MAX_OCTAVES = 8
_AXIS_MUL = (0x9E3779B1, 0x85EBCA77, 0xC2B2AE3D)
_CLAMP = 1.0e8


def hash_u32(x):
    """kernels/common.h's hash_u32 on uint32 arrays (or a Python int)."""
    x = np.asarray(x, dtype=np.uint32).copy()
    x ^= x >> np.uint32(16)
    x *= np.uint32(0x7FEB352D)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x846CA68B)
    x ^= x >> np.uint32(16)
    return x


def stream_seed(seed: int) -> int:
    """kernels/common.h's stream_seed: the 32-bit key of the scene's 64-bit seed."""
    lo, hi = seed & 0xFFFFFFFF, (seed >> 32) & 0xFFFFFFFF
    return int(np.uint32(lo) ^ hash_u32(np.uint32(hi) ^ np.uint32(0x9E3779B9)))


def _fade(t):
    return t * t * t * (t * (t * 6 - 15) + 10)


def _dfade(t):
    u = t * (t - 1)
    return 30 * u * u


def _noise_gradient(f, hx, hy, hz, key: int) -> np.ndarray:
    """The gradient (n, 3) of one noise field inside the cells (see the kernel)."""
    s1 = _fade(f)
    s0 = 1 - s1
    ds = _dfade(f)
    out = np.zeros_like(f)
    for c in range(8):
        bits = (c & 1, (c >> 1) & 1, (c >> 2) & 1)
        h = hash_u32(hx[bits[0]] ^ hy[bits[1]] ^ hz[bits[2]] ^ np.uint32(key))
        g = np.stack([(h & 0x3FF), (h >> 10) & 0x3FF, (h >> 20) & 0x3FF], axis=1)
        g = g.astype(np.float64) / 511.5 - 1.0
        offset = f - np.asarray(bits, dtype=np.float64)
        dot = (g * offset).sum(axis=1)
        w = [s1[:, j] if bits[j] else s0[:, j] for j in range(3)]
        e = [ds[:, j] if bits[j] else -ds[:, j] for j in range(3)]
        weight = w[0] * w[1] * w[2]
        out[:, 0] += e[0] * w[1] * w[2] * dot + weight * g[:, 0]
        out[:, 1] += w[0] * e[1] * w[2] * dot + weight * g[:, 1]
        out[:, 2] += w[0] * w[1] * e[2] * dot + weight * g[:, 2]
    return out


def psi_gradients(pos: np.ndarray, inv_size: float, flow: float, octaves: int, time: float,
                  seed: int) -> np.ndarray:
    """The gradients of Psi_x, Psi_y, Psi_z at ``pos``: (3, n, 3), [field, particle, axis]."""
    key_seed = stream_seed(seed)
    tau = flow * time
    slice_ = np.floor(tau)
    st = tau - slice_
    s1 = st * st * st * (st * (st * 6 - 15) + 10)
    t0 = int(max(min(slice_, 2.0e9), -2.0e9))
    grads = np.zeros((3, len(pos), 3))
    scale, amp = 1.0, 1.0
    for o in range(min(octaves, MAX_OCTAVES)):
        x = np.clip(np.asarray(pos, dtype=np.float64) * (inv_size * scale), -_CLAMP, _CLAMP)
        i = np.floor(x).astype(np.int64)
        f = x - i
        hashes = []
        for axis in range(3):
            mul = np.uint32(_AXIS_MUL[axis])
            lo = (i[:, axis].astype(np.int64) & 0xFFFFFFFF).astype(np.uint32)
            hashes.append((hash_u32(lo * mul), hash_u32((lo + np.uint32(1)) * mul)))
        weight = amp * scale
        for k in range(3):
            for ts in range(2):
                slice_key = hash_u32(np.uint32((t0 + ts) & 0xFFFFFFFF))
                key = int(hash_u32(np.uint32(key_seed) ^ hash_u32(np.uint32(o * 3 + k)
                                                                  ^ slice_key)))
                a = weight * (s1 if ts else 1 - s1)
                grads[k] += a * _noise_gradient(f, *hashes, key)
        scale *= 2.0
        amp *= 0.25
    return grads


def curl(pos: np.ndarray, force, time: float, seed: int) -> np.ndarray:
    """(curl Psi)(p / size, flow * t) for the force's size, flow and octaves."""
    g = psi_gradients(pos, 1.0 / force.size, force.flow, force.octaves, time, seed)
    return np.stack([g[2][:, 1] - g[1][:, 2], g[0][:, 2] - g[2][:, 0],
                     g[1][:, 0] - g[0][:, 1]], axis=1)


def accel(pos: np.ndarray, vel: np.ndarray, force, time: float = 0.0, seed: int = 0
          ) -> np.ndarray:
    r = pos - np.asarray(force.position, dtype=np.float64)
    return curl(pos, force, time, seed) * (force.strength * falloff(r, force))[:, None]


def params(force) -> list[float]:
    return [1.0 / force.size, force.flow, float(force.octaves)]


def samples(rng) -> dict:
    from particles.scene.model import Falloff, Force

    return {
        "fine": Force("turbulence", strength=rng.uniform(0.5, 2), size=rng.uniform(0.2, 0.5)),
        "octaves-flow-sphere": Force("turbulence", size=rng.uniform(0.5, 1.0), flow=0.7,
                                     octaves=3, position=tuple(rng.uniform(-1, 1, 3)),
                                     falloff=Falloff(1.0, 0.0, 2.0)),
    }


KIND = ForceKind(
    name="turbulence",
    summary="divergence-free curl noise: a smoke-like flow that swirls without sources",
    role=POINT,
    keys=(*keys.POINT_KEYS,
          Key("size", "size", {"type": "number", "exclusiveMinimum": 0, "default": 1}, 1.0,
              doc="the features' length, in scene units"),
          Key("flow", "flow", {"type": "number", "minimum": 0, "default": 0}, 0.0,
              doc="how fast the field evolves (0: frozen)"),
          Key("octaves", "octaves",
              {"type": "integer", "minimum": 1, "maximum": MAX_OCTAVES, "default": 1,
               "x-expected": f"an integer from 1 to {MAX_OCTAVES}"}, 1, from_json=int,
              doc="layers of detail, each at twice the frequency and half the speed")),
    source="forces/turbulence.cl",
    accel=accel,
    params=params,
    param_names=("INV_SIZE", "FLOW", "OCTAVES"),
    needs_time=True,
    samples=samples,
)
