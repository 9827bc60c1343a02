/* Wind, as in the original program's wind kernel: a push along the vector given by
 * the force's point, weakened by the distance to that point:
 *
 *     a = strength * point / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]
 *
 * Parameters, WIND_STRIDE reals per force:
 *     x, y, z, strength, falloff.strength, falloff.min, falloff.max, noise
 */
#define WIND_STRIDE 8

inline pvec wind_accel(pvec p, __constant const real *f)
{
    const lane dx = f[0] - p.x, dy = f[1] - p.y, dz = f[2] - p.z;
    const lane d = LANE_SQRT(dx * dx + dy * dy + dz * dz);
#ifdef WIND_FALLOFF_POW
    lane fall = (lane)(R(1));
#pragma unroll
    for (int k = 0; k < WIND_FALLOFF_POW; ++k)
        fall *= d + R(1);
#else
    const lane fall = powr(d + R(1), (lane)(f[4]));
#endif
    /* d + 1 >= 1, so the division is safe; lanes outside the range get 0. */
    const lane scale = LANE_SELECT((lane)(R(0)), f[3] / fall, LANE_MASK((d >= f[5]) & (d <= f[6])));
    return pvec_of(scale * f[0], scale * f[1], scale * f[2], (lane)(R(0)));
}
