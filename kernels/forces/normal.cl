/* Normal force: pushes away from a point, with falloff (the paper's figure 4):
 *
 *     a = strength * dir_away / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]
 *
 * When every normal force of the scene has the same small integer exponent the host
 * defines NORMAL_FALLOFF_POW=n and the power becomes n multiplications; otherwise powr.
 * Parameters, NORMAL_STRIDE reals per force:
 *     x, y, z, strength, falloff.strength, falloff.min, falloff.max, noise
 */
#define NORMAL_STRIDE 8

inline real4 normal_accel(real4 p, __constant const real *f)
{
    real4 r = (real4)(p.x - f[0], p.y - f[1], p.z - f[2], R(0));
    real d = length(r);
    if (d < f[5] || d > f[6])
        return (real4)(R(0));
#ifdef NORMAL_FALLOFF_POW
    real scale = R(1) / ipow(d + R(1), NORMAL_FALLOFF_POW);
#else
    real scale = R(1) / powr(d + R(1), f[4]);
#endif
    return unit_or_zero(r, d) * (f[3] * scale);
}
