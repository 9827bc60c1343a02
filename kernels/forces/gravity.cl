/* Gravity well at a fixed point, as in the paper's published gravity kernel:
 *
 *     a = strength * G * mass * dir / (d + 1)^2
 *
 * d the distance to the well, dir the unit vector toward it. The "+ 1" is the
 * paper's softening; a particle exactly on the well feels nothing (unit_or_zero).
 * Parameters, GRAVITY_STRIDE reals per force (packed by particles/forces.py):
 *     x, y, z, strength, mass, noise
 */
#define GRAVITY_STRIDE 6

inline real4 gravity_accel(real4 p, __constant const real *f)
{
    real4 r = (real4)(f[0] - p.x, f[1] - p.y, f[2] - p.z, R(0));
    real d = length(r);
    real d1 = d + R(1);
    real k = f[3] * R(GRAVITATIONAL_CONSTANT) * f[4] / (d1 * d1);
    return unit_or_zero(r, d) * k;
}
