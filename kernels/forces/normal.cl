/* Normal force: pushes away from a point, with falloff (the paper's figure 4):
 *
 *     a = strength * dir_away / (d + 1)^falloff.strength,   0 outside [falloff.min, falloff.max]
 *
 * When every normal force of the scene has the same small integer exponent the host
 * defines NORMAL_FALLOFF_POW=n and the power becomes n multiplications; otherwise powr.
 * Parameters, NORMAL_STRIDE reals per force:
 *     x, y, z, strength, falloff.strength, falloff.min, falloff.max, noise
 *
 * Evaluated as (r * s) * strength with s = 1 / (d (d + 1)^n), s = 0 at d = 0 or
 * outside the range: one square root and one division per force (the unit vector and
 * the falloff share the division; |r s| <= 1, so it overflows no sooner than the
 * original's), since this runs once per particle per force and is most of a
 * memory-bound step's arithmetic. With PARTICLES_SQRT_BUILTIN (set by
 * particles.tuning for clang-based CPU compilers) the square root is the compiler's
 * inline instruction instead of a library call; the result is the same IEEE sqrt.
 */
#define NORMAL_STRIDE 8

#ifdef PARTICLES_SQRT_BUILTIN
#ifdef PRECISION_DOUBLE
#define NORMAL_SQRT(x) __builtin_sqrt(x)
#else
#define NORMAL_SQRT(x) __builtin_sqrtf(x)
#endif
#else
#define NORMAL_SQRT(x) sqrt(x)
#endif

/* (d + 1)^n for the compile-time exponent, unrolled here (a loop the compiler keeps
 * would serialise the multiplications of every particle). */
inline real normal_falloff(real x, __constant const real *f)
{
#ifdef NORMAL_FALLOFF_POW
    real r = R(1);
#pragma unroll
    for (int k = 0; k < NORMAL_FALLOFF_POW; ++k)
        r *= x;
    return r;
#else
    return powr(x, f[4]);
#endif
}

inline real4 normal_accel(real4 p, __constant const real *f)
{
    const real rx = p.x - f[0], ry = p.y - f[1], rz = p.z - f[2];
    const real d = NORMAL_SQRT(rx * rx + ry * ry + rz * rz);
    const real den = d * normal_falloff(d + R(1), f);
    /* Selects, not branches: no early exit keeps the loop over forces straight-line. */
    const int inside = d >= f[5] && d <= f[6] && d > R(0);
    const real s = inside ? R(1) / den : R(0);
    return (real4)(rx * s, ry * s, rz * s, R(0)) * f[3];
}
