/* drag: air resistance (particles/forces/drag.py):
 *
 *     a = -strength * (linear * v + quadratic * |v| * v) * F
 *
 * v the integrator's velocity estimate, F the falloff measured from the force's point
 * (forces.h).
 */
#define DRAG_LINEAR (F_PARAMS + 0)
#define DRAG_QUADRATIC (F_PARAMS + 1)

inline pvec drag_accel(pvec p, pvec v, __constant const real *f, real time, uint seed)
{
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const lane len2 = rx * rx + ry * ry + rz * rz;
    const lane fall = FALLOFF_FACTOR(DRAG, rx, ry, rz, len2, f);
    /* The speed only where there is a quadratic part (the same for every particle). */
    lane coeff = (lane)(f[DRAG_LINEAR]);
    if (f[DRAG_QUADRATIC] != R(0))
        coeff += f[DRAG_QUADRATIC] * LANE_SQRT(v.x * v.x + v.y * v.y + v.z * v.z);
    const lane k = -coeff * fall * f[F_STRENGTH];
    return pvec_of(v.x * k, v.y * k, v.z * k, (lane)(R(0)));
}
