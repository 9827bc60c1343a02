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

/* The gradient of one corner's term of a noise field: the corner's random gradient g
 * (three numbers in [-1, 1) from the hash h), its offset o to the point, the fade weights
 * w = wx wy wz and their derivatives (ex wy wz, wx ey wz, wx wy ez): d/dx (w * g.o). */
#define TURB_CORNER_GRADIENT(h, a, gx_, gy_, gz_)                                         \
    do {                                                                                \
        const lane cgx = LANE_UINT_TO_REAL((h) & 0x3ffu) * inv - R(1);                   \
        const lane cgy = LANE_UINT_TO_REAL(((h) >> 10) & 0x3ffu) * inv - R(1);           \
        const lane cgz = LANE_UINT_TO_REAL(((h) >> 20) & 0x3ffu) * inv - R(1);           \
        const lane dot = (cgx * ox + cgy * oy + cgz * oz) * (a);                         \
        gx_ += dwx * dot + w * (a) * cgx;                                                \
        gy_ += dwy * dot + w * (a) * cgy;                                                \
        gz_ += dwz * dot + w * (a) * cgz;                                                \
    } while (0)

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
        /* A gradient of Psi is scale * amp times the noise's (chain rule on 2^o x); the
         * two time slices are weighted 1 - s1 and s1 (a slice of weight 0 is skipped: the
         * same for every particle, and exactly what adding its zero would give). */
        const real weight = amp * scale;
        const real a0 = weight * (R(1) - s1), a1 = weight * s1;
        const int slices = s1 != R(0) ? 2 : 1;
        uint key[3][2];
        for (int k = 0; k < 3; ++k)
            for (int ts = 0; ts < 2; ++ts)
                key[k][ts] = hash_u32(seed ^ hash_u32((uint)(o * 3 + k) ^
                                                      hash_u32((uint)(t0 + ts))));
        const lane sx1 = turb_fade(fx), sy1 = turb_fade(fy), sz1 = turb_fade(fz);
        const lane sx0 = R(1) - sx1, sy0 = R(1) - sy1, sz0 = R(1) - sz1;
        const lane dsx = turb_dfade(fx), dsy = turb_dfade(fy), dsz = turb_dfade(fz);
        const real inv = R(1.0 / 511.5);
        /* Corner by corner: its weights and hash once, for the three fields' two slices. */
#pragma unroll
        for (int c = 0; c < 8; ++c) {
            const int cx = c & 1, cy = (c >> 1) & 1, cz = (c >> 2) & 1;
            const lane_uint corner = (cx ? hx1 : hx0) ^ (cy ? hy1 : hy0) ^ (cz ? hz1 : hz0);
            const lane ox = fx - (real)cx, oy = fy - (real)cy, oz = fz - (real)cz;
            const lane wx = cx ? sx1 : sx0, wy = cy ? sy1 : sy0, wz = cz ? sz1 : sz0;
            const lane ex = cx ? dsx : -dsx, ey = cy ? dsy : -dsy, ez = cz ? dsz : -dsz;
            const lane w = wx * wy * wz;
            const lane dwx = ex * wy * wz, dwy = wx * ey * wz, dwz = wx * wy * ez;
            for (int ts = 0; ts < slices; ++ts) {
                const real a = ts ? a1 : a0;
                const lane_uint h0 = lane_hash_u32(corner ^ key[0][ts]);
                TURB_CORNER_GRADIENT(h0, a, gxx, gxy, gxz);
                const lane_uint h1 = lane_hash_u32(corner ^ key[1][ts]);
                TURB_CORNER_GRADIENT(h1, a, gyx, gyy, gyz);
                const lane_uint h2 = lane_hash_u32(corner ^ key[2][ts]);
                TURB_CORNER_GRADIENT(h2, a, gzx, gzy, gzz);
            }
        }
        scale *= R(2);
        amp *= R(0.25);
    }
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const lane len2 = rx * rx + ry * ry + rz * rz;
    const lane s = FALLOFF_FACTOR(TURBULENCE, rx, ry, rz, len2, f) * f[F_STRENGTH];
    return pvec_of((gzy - gyz) * s, (gxz - gzx) * s, (gyx - gxy) * s, (lane)(R(0)));
}
