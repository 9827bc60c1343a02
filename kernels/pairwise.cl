/* Forces between every pair of live particles, summed into particle_pair_accel
 * before the integrator runs (it needs every position of the same instant).
 *
 * HAS_NBODY: the paper's n-body law, each particle pulled by every other one's mass:
 *     a_i = NBODY_STRENGTH * G * sum_j m_j * dir_ij / (d_ij + 1)^2
 * or, with NBODY_PLUMMER, Plummer softening (Newtonian for NBODY_EPS2 = 0):
 *     a_i = NBODY_STRENGTH * G * sum_j m_j * r_ij / (d_ij^2 + eps^2)^(3/2)
 * Coincident particles (d = 0) contribute nothing instead of a NaN.
 *
 * HAS_BOIDS: Reynolds' flocking rules as accelerations (the original's boids kernel,
 * with its weights as parameters):
 *     cohesion   * (centroid of the others - p_i)
 *   + separation * sum over neighbours closer than BOIDS_RADIUS of (p_i - p_j)
 *   + alignment  * (mean velocity of the others - v_i)
 * where velocities come from particle_motion: the previous positions, v = (p - p_prev)
 * / dt_prev, for position Verlet (VELOCITY_FROM_PREV), else the velocities themselves.
 */
#include "common.h"

#ifdef VELOCITY_FROM_PREV
#define VELOCITY(k, p) (((p) - particle_motion[k]) / dt_prev)
#else
#define VELOCITY(k, p) (particle_motion[k])
#endif

__kernel void pair_forces(__global const real4 *particle_pos,
                          __global const real4 *particle_motion,
                          __global const real *particle_mass,
                          __global const int *particle_death,
                          __global real4 *particle_pair_accel,
                          const uint count,
                          const int frame,
                          const real dt_prev)
{
    const uint gid = get_global_id(0);
    if (gid >= count)
        return;
    const real4 pi = particle_pos[gid];
#ifdef HAS_NBODY
    real4 a_grav = (real4)(R(0));
#endif
#ifdef HAS_BOIDS
    const real4 vi = VELOCITY(gid, pi);
    real4 centroid = (real4)(R(0));
    real4 push = (real4)(R(0));
    real4 mean_v = (real4)(R(0));
    int others = 0;
#endif
    for (uint j = 0; j < count; ++j) {
        if (!PARTICLE_ALIVE(particle_death, j, frame))
            continue;
        const real4 pj = particle_pos[j];
        const real4 r = (real4)(pj.x - pi.x, pj.y - pi.y, pj.z - pi.z, R(0));
        const real d = length(r);
#ifdef HAS_NBODY
#ifdef NBODY_PLUMMER
        const real s2 = d * d + R(NBODY_EPS2);
        if (s2 > R(0))
            a_grav += r * (particle_mass[j] / (s2 * sqrt(s2)));
#else
        const real d1 = d + R(1);
        a_grav += unit_or_zero(r, d) * (particle_mass[j] / (d1 * d1));
#endif
#endif
#ifdef HAS_BOIDS
        if (j != gid) {
            centroid += pj;
            mean_v += VELOCITY(j, pj);
            others += 1;
            if (d < R(BOIDS_RADIUS))
                push -= r;
        }
#endif
    }
    real4 a = (real4)(R(0));
#ifdef HAS_NBODY
    a += a_grav * (R(NBODY_STRENGTH) * R(GRAVITATIONAL_CONSTANT));
#endif
#ifdef HAS_BOIDS
    if (others > 0) {
        const real inv = R(1) / (real)others;
        a += (centroid * inv - pi) * R(BOIDS_COHESION);
        a += (mean_v * inv - vi) * R(BOIDS_ALIGNMENT);
    }
    a += push * R(BOIDS_SEPARATION);
#endif
    a.w = R(0);
    particle_pair_accel[gid] = a;
}
