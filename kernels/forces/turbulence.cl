/* turbulence: curl noise (Bridson, Hourihan and Nordenstam 2007, "Curl-noise for procedural
 * fluid flow"; particles/forces/turbulence.py is the same field in NumPy):
 *
 *     a = strength * (curl Psi)(p / size, flow * t) * F
 *
 * Psi = (Psi_x, Psi_y, Psi_z), three independent smooth gradient-noise fields seeded
 * from the scene's seed; the curl of any smooth field has no divergence, so neither has
 * a (up to rounding: the derivatives are analytic, not differenced). The curl is taken
 * with respect to Psi's own argument x = p / size, so `size` sets the features' length
 * and `strength` the flow's speed; F is the falloff of every point force (forces.h).
 *
 * Noise: gradient noise on the integer lattice of x, each corner's gradient three
 * numbers in [-1, 1) from a counter-based hash of (field, octave, time slice, corner),
 * weighted by the quintic fade 6t^5 - 15t^4 + 10t^3 (C2: the acceleration is C1). Time:
 * tau = flow * t runs through slices at the integers; Psi is the fade-weighted blend of
 * the slices floor(tau) and floor(tau) + 1. Octaves o = 0 .. octaves-1 add
 * 4^-o N(2^o x): each one adds detail at half the previous one's speed.
 */
#define TURBULENCE_INV_SIZE (F_PARAMS + 0) /* 1 / size */
#define TURBULENCE_FLOW (F_PARAMS + 1)
#define TURBULENCE_OCTAVES (F_PARAMS + 2)

#define TURB_MAX_OCTAVES 8
/* Lattice coordinates are clamped here (a particle that far away sees a constant field). */
#define TURB_CLAMP R(1.0e8)

inline lane turb_fade(lane t) { return t * t * t * (t * (t * R(6) - R(15)) + R(10)); }
inline lane turb_dfade(lane t)
{
    const lane u = t * (t - R(1));
    return R(30) * u * u;
}

/* The hash of one lattice coordinate along one axis (a multiplier per axis, so that the
 * axes' hashes combine by XOR without symmetries). */
inline lane_uint turb_axis_hash(lane_int i, uint axis_mul)
{
    return lane_hash_u32(LANE_AS_UINT(i) * axis_mul);
}

/* Accumulates the gradient (dx, dy, dz) of one noise field at fractional position
 * (fx, fy, fz) of the cell whose corner hashes along the axes are hx*, hy*, hz*, under the
 * field's key, times `amp`. */
inline void turb_noise_gradient(lane fx, lane fy, lane fz,
                                lane_uint hx0, lane_uint hx1, lane_uint hy0, lane_uint hy1,
                                lane_uint hz0, lane_uint hz1, uint key, lane amp,
                                lane *dx, lane *dy, lane *dz)
{
    const lane sx1 = turb_fade(fx), sy1 = turb_fade(fy), sz1 = turb_fade(fz);
    const lane sx0 = R(1) - sx1, sy0 = R(1) - sy1, sz0 = R(1) - sz1;
    const lane dsx = turb_dfade(fx), dsy = turb_dfade(fy), dsz = turb_dfade(fz);
    const real inv = R(1.0 / 511.5);
#pragma unroll
    for (int c = 0; c < 8; ++c) {
        const int cx = c & 1, cy = (c >> 1) & 1, cz = (c >> 2) & 1;
        const lane_uint h = lane_hash_u32((cx ? hx1 : hx0) ^ (cy ? hy1 : hy0) ^ (cz ? hz1 : hz0)
                                          ^ key);
        const lane gx = LANE_UINT_TO_REAL(h & 0x3ffu) * inv - R(1);
        const lane gy = LANE_UINT_TO_REAL((h >> 10) & 0x3ffu) * inv - R(1);
        const lane gz = LANE_UINT_TO_REAL((h >> 20) & 0x3ffu) * inv - R(1);
        const lane ox = fx - (real)cx, oy = fy - (real)cy, oz = fz - (real)cz;
        const lane dot = gx * ox + gy * oy + gz * oz;
        const lane wx = cx ? sx1 : sx0, wy = cy ? sy1 : sy0, wz = cz ? sz1 : sz0;
        const lane ex = cx ? dsx : -dsx, ey = cy ? dsy : -dsy, ez = cz ? dsz : -dsz;
        const lane w = wx * wy * wz;
        *dx += amp * (ex * wy * wz * dot + w * gx);
        *dy += amp * (wx * ey * wz * dot + w * gy);
        *dz += amp * (wx * wy * ez * dot + w * gz);
    }
}

inline pvec turbulence_accel(pvec p, pvec v, __constant const real *f, real time, uint seed)
{
    const real inv_size = f[TURBULENCE_INV_SIZE];
    const real tau = f[TURBULENCE_FLOW] * time;
    const real slice = floor(tau);
    const real st = tau - slice;
    const real s1 = st * st * st * (st * (st * R(6) - R(15)) + R(10));
    const int t0 = (int)fmax(fmin(slice, R(2.0e9)), R(-2.0e9));
    const int octaves = (int)f[TURBULENCE_OCTAVES];
    /* The gradients of Psi_x, Psi_y and Psi_z (the curl needs six of their nine parts). */
    lane gxx = (lane)(R(0)), gxy = gxx, gxz = gxx, gyx = gxx, gyy = gxx, gyz = gxx,
         gzx = gxx, gzy = gxx, gzz = gxx;
    real scale = R(1), amp = R(1);
    for (int o = 0; o < TURB_MAX_OCTAVES; ++o) {
        if (o >= octaves)
            break;
        const lane x = fmin(fmax(p.x * (inv_size * scale), -TURB_CLAMP), TURB_CLAMP);
        const lane y = fmin(fmax(p.y * (inv_size * scale), -TURB_CLAMP), TURB_CLAMP);
        const lane z = fmin(fmax(p.z * (inv_size * scale), -TURB_CLAMP), TURB_CLAMP);
        const lane_int ix = LANE_FLOOR_INT(x), iy = LANE_FLOOR_INT(y), iz = LANE_FLOOR_INT(z);
        const lane fx = x - LANE_INT_TO_REAL(ix), fy = y - LANE_INT_TO_REAL(iy),
                   fz = z - LANE_INT_TO_REAL(iz);
        const lane_uint hx0 = turb_axis_hash(ix, 0x9e3779b1u), hx1 = turb_axis_hash(ix + 1, 0x9e3779b1u);
        const lane_uint hy0 = turb_axis_hash(iy, 0x85ebca77u), hy1 = turb_axis_hash(iy + 1, 0x85ebca77u);
        const lane_uint hz0 = turb_axis_hash(iz, 0xc2b2ae3du), hz1 = turb_axis_hash(iz + 1, 0xc2b2ae3du);
        /* A gradient of Psi is scale * amp times the noise's (chain rule on 2^o x). */
        const real weight = amp * scale;
        for (int k = 0; k < 3; ++k) {
            for (int ts = 0; ts < 2; ++ts) {
                const uint key = hash_u32(seed ^ hash_u32((uint)(o * 3 + k) ^
                                                          hash_u32((uint)(t0 + ts))));
                const lane a = (lane)(weight * (ts ? s1 : R(1) - s1));
                lane dx = (lane)(R(0)), dy = dx, dz = dx;
                turb_noise_gradient(fx, fy, fz, hx0, hx1, hy0, hy1, hz0, hz1, key, a,
                                    &dx, &dy, &dz);
                if (k == 0) { gxx += dx; gxy += dy; gxz += dz; }
                else if (k == 1) { gyx += dx; gyy += dy; gyz += dz; }
                else { gzx += dx; gzy += dy; gzz += dz; }
            }
        }
        scale *= R(2);
        amp *= R(0.25);
    }
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const lane len = LANE_SQRT(rx * rx + ry * ry + rz * rz);
    const lane s = FALLOFF_OVER(TURBULENCE, FALLOFF_DISTANCE(TURBULENCE, rx, ry, rz, len, f),
                                (lane)(R(1)), f) * f[F_STRENGTH];
    return pvec_of((gzy - gyz) * s, (gxz - gzx) * s, (gyx - gxy) * s, (lane)(R(0)));
}
