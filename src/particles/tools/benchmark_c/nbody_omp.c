/* The C/OpenMP reference for the n-body benchmark: what a careful C programmer gets
 * from this CPU with the machine's compiler, the stand-in for "the CPU" in figure 7.
 *
 * The paper's law, float32, all pairs (self and coincident pairs contribute 0):
 *     a_i = G * strength * sum_j m_j * dir_ij / (d_ij + 1)^2
 * Structure of arrays, the i loop split over threads (OpenMP), the j loop vectorised
 * (omp simd reduction). Built by particles.tools.bench at benchmark time with
 *     cc -O3 -march=native -fopenmp
 * and no fast-math: sqrt and division are IEEE, as in the OpenCL kernel.
 *
 * Usage: nbody_omp N FRAMES [SEED [dump]]. Prints one line:
 *     n=N frames=F seconds=S cpu_seconds=P interactions_per_s=R checksum=C threads=T
 * where seconds is the median wall time over FRAMES timed evaluations (after one
 * warm-up) and cpu_seconds the mean processor time (all threads) of one evaluation.
 * With "dump" it prints "x y z m ax ay az" for every particle instead (for the tests,
 * which check the law against the NumPy reference).
 */
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define G 6.673e-11f /* particles.scene.model.GRAVITATIONAL_CONSTANT */

static void accel(int n, const float *restrict x, const float *restrict y,
                  const float *restrict z, const float *restrict m, float *restrict ax,
                  float *restrict ay, float *restrict az, float scale)
{
#pragma omp parallel for schedule(static)
    for (int i = 0; i < n; ++i) {
        const float xi = x[i], yi = y[i], zi = z[i];
        float sx = 0.0f, sy = 0.0f, sz = 0.0f;
#pragma omp simd reduction(+ : sx, sy, sz)
        for (int j = 0; j < n; ++j) {
            const float rx = x[j] - xi, ry = y[j] - yi, rz = z[j] - zi;
            const float d = sqrtf(rx * rx + ry * ry + rz * rz);
            const float d1 = d + 1.0f;
            /* m_j / (d (d+1)^2): the unit vector and the pull in one factor; 0 at d = 0. */
            const float w = d > 0.0f ? m[j] / (d * d1 * d1) : 0.0f;
            sx += rx * w;
            sy += ry * w;
            sz += rz * w;
        }
        ax[i] = sx * scale;
        ay[i] = sy * scale;
        az[i] = sz * scale;
    }
}

static float unit_random(unsigned *seed) /* a small LCG: uniform in [0, 1) */
{
    *seed = *seed * 1664525u + 1013904223u;
    return (float)(*seed >> 8) * (1.0f / 16777216.0f);
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    if (argc < 3) {
        fprintf(stderr, "usage: %s N FRAMES [SEED]\n", argv[0]);
        return 2;
    }
    const int n = atoi(argv[1]);
    const int frames = atoi(argv[2]);
    unsigned seed = argc > 3 ? (unsigned)atoi(argv[3]) : 1u;
    if (n < 1 || frames < 1)
        return 2;
    float *buf = malloc(sizeof(float) * 7 * (size_t)n);
    if (!buf)
        return 1;
    float *x = buf, *y = x + n, *z = y + n, *m = z + n, *ax = m + n, *ay = ax + n, *az = ay + n;
    for (int i = 0; i < n; ++i) { /* uniform in the unit box, masses in [0.5, 2] x 1e9 */
        x[i] = unit_random(&seed);
        y[i] = unit_random(&seed);
        z[i] = unit_random(&seed);
        m[i] = 1e9f * (0.5f + 1.5f * unit_random(&seed));
    }
    if (n > 1) { /* a coincident pair: it must contribute 0, not a NaN */
        x[1] = x[0];
        y[1] = y[0];
        z[1] = z[0];
    }
    accel(n, x, y, z, m, ax, ay, az, G); /* warm-up: threads started, pages touched */
    if (argc > 4 && strcmp(argv[4], "dump") == 0) {
        for (int i = 0; i < n; ++i)
            printf("%.9g %.9g %.9g %.9g %.9g %.9g %.9g\n", x[i], y[i], z[i], m[i], ax[i], ay[i],
                   az[i]);
        free(buf);
        return 0;
    }
    double *times = malloc(sizeof(double) * frames);
    struct timespec c0, c1;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c0);
    for (int f = 0; f < frames; ++f) {
        double t0 = omp_get_wtime();
        accel(n, x, y, z, m, ax, ay, az, G);
        times[f] = omp_get_wtime() - t0;
    }
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c1);
    const double cpu =
        ((double)(c1.tv_sec - c0.tv_sec) + 1e-9 * (double)(c1.tv_nsec - c0.tv_nsec)) / frames;
    qsort(times, frames, sizeof(double), cmp);
    const double med = times[frames / 2];
    double checksum = 0.0;
    for (int i = 0; i < n; ++i)
        checksum += fabs((double)ax[i]) + fabs((double)ay[i]) + fabs((double)az[i]);
    printf("n=%d frames=%d seconds=%.9g cpu_seconds=%.9g interactions_per_s=%.6g checksum=%.9g "
           "threads=%d\n", n, frames, med, cpu, (double)n * (double)n / med, checksum,
           omp_get_max_threads());
    free(times);
    free(buf);
    return 0;
}
