/* Gravity well at a fixed point.
 *
 * The paper's law (its published gravity kernel), softened by "+ 1":
 *     a = strength * G * mass * dir / (d + 1)^2
 * or, with "softening": {"law": "plummer", "epsilon": eps}, Plummer's softened
 * Newtonian gravity (Newtonian for eps = 0):
 *     a = strength * G * mass * r / (d^2 + eps^2)^(3/2)
 * d the distance to the well, r the vector toward it, dir = r / d. A particle exactly
 * on the well feels nothing under either law, never a NaN. When d^2 overflows, both
 * laws give 0, which is also the limit of the exact law.
 * Parameters, GRAVITY_STRIDE reals per force (packed by particles/forces.py):
 *     x, y, z, strength, mass, noise, plummer (0 or 1), eps^2
 */
#define GRAVITY_STRIDE 8

inline real4 gravity_accel(real4 p, __constant const real *f)
{
    const real4 r = (real4)(f[0] - p.x, f[1] - p.y, f[2] - p.z, R(0));
    const real gm = f[3] * R(GRAVITATIONAL_CONSTANT) * f[4];
    const real d2 = dot(r, r);
    if (f[6] != R(0)) {
        const real s2 = d2 + f[7];
        return s2 > R(0) ? r * (gm / (s2 * sqrt(s2))) : (real4)(R(0));
    }
    const real d = sqrt(d2);
    const real d1 = d + R(1);
    return unit_or_zero(r, d) * (gm / (d1 * d1));
}
