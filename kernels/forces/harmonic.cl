/* harmonic: a spring to the force's point (particles/forces/harmonic.py):
 *
 *     a = -strength * r * F - damping * v
 *
 * r = p - c, v the integrator's velocity estimate, F the falloff (forces.h).
 */
#define HARMONIC_DAMPING (F_PARAMS + 0)

inline pvec harmonic_accel(pvec p, pvec v, __constant const real *f, real time, uint seed)
{
    const lane rx = p.x - f[F_X], ry = p.y - f[F_Y], rz = p.z - f[F_Z];
    const lane len2 = rx * rx + ry * ry + rz * rz;
    const lane fall = FALLOFF_FACTOR(HARMONIC, rx, ry, rz, len2, f);
    const lane k = -fall * f[F_STRENGTH];
    const real c = f[HARMONIC_DAMPING];
    return pvec_of(rx * k - c * v.x, ry * k - c * v.y, rz * k - c * v.z, (lane)(R(0)));
}
