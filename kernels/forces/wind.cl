/* Wind, as in the original program's wind kernel: a push along the vector given by
 * the force's point, weakened by the distance to that point:
 *
 *     a = strength * point / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]
 *
 * Parameters, WIND_STRIDE reals per force:
 *     x, y, z, strength, falloff.strength, falloff.min, falloff.max, noise
 */
#define WIND_STRIDE 8

inline real4 wind_accel(real4 p, __constant const real *f)
{
    real4 v = (real4)(f[0], f[1], f[2], R(0));
    real d = length(v - (real4)(p.x, p.y, p.z, R(0)));
    if (d < f[5] || d > f[6])
        return (real4)(R(0));
#ifdef WIND_FALLOFF_POW
    real scale = R(1) / ipow(d + R(1), WIND_FALLOFF_POW);
#else
    real scale = R(1) / powr(d + R(1), f[4]);
#endif
    return v * (f[3] * scale);
}
