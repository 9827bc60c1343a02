/* The vector probe: built-in functions on vectors of PROBE_BITS bits, against NumPy.
 *
 * A kernel library of the wrong ABI passes wide vectors in memory on one side of a call
 * and in registers on the other (PyPI's PoCL 3.0 on a CPU newer than its LLVM, which
 * builds kernels for one CPU and links the built-ins compiled for another: see
 * docs/robustness.md). Its built-ins then return wrong values, crash the compiler or
 * hang it, and only for vectors wider than the ABI the two sides share. This kernel
 * calls the built-ins the engine's kernels call on their lane vectors (kernels/lanes.h,
 * forces.h, render.cl) on ints, longs, floats and doubles of PROBE_BITS bits; the host
 * (particles.runtime.worker) compares each result with NumPy's, exactly except sqrt.
 *
 * Outputs, per work item, in order: int max, min, clamp; long max, min; float fmax,
 * fmin, fabs, floor, sqrt, select; and the same five for double where PROBE_DOUBLE.
 */
#define PROBE_CAT_(a, b) a##b
#define PROBE_CAT(a, b) PROBE_CAT_(a, b)
#if PROBE_BITS == 512
#define PROBE_NI 16
#define PROBE_NL 8
#elif PROBE_BITS == 256
#define PROBE_NI 8
#define PROBE_NL 4
#elif PROBE_BITS == 128
#define PROBE_NI 4
#define PROBE_NL 2
#else
#error "PROBE_BITS must be 512, 256 or 128"
#endif

typedef PROBE_CAT(int, PROBE_NI) vint;
typedef PROBE_CAT(float, PROBE_NI) vfloat;
typedef PROBE_CAT(long, PROBE_NL) vlong;
#ifdef PROBE_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef PROBE_CAT(double, PROBE_NL) vdouble;
#endif

__kernel void probe_vectors(__global const int *ia, __global const int *ib,
                            __global const long *la, __global const long *lb,
                            __global const float *fa, __global const float *fb,
                            __global const double *da, __global const double *db,
                            __global int *iout, __global long *lout,
                            __global float *fout, __global double *dout)
{
    const size_t g = get_global_id(0);
    const vint a = ((__global const vint *)ia)[g], b = ((__global const vint *)ib)[g];
    __global vint *io = (__global vint *)iout + 3 * g;
    io[0] = max(a, b);
    io[1] = min(a, b);
    io[2] = clamp(a, (vint)(-100), (vint)(100));

    const vlong c = ((__global const vlong *)la)[g], d = ((__global const vlong *)lb)[g];
    __global vlong *lo = (__global vlong *)lout + 2 * g;
    lo[0] = max(c, d);
    lo[1] = min(c, d);

/* The five real built-ins, on vectors of type T read from a and b, into out. */
#define PROBE_REALS(T, a, b, out, per)                                           \
    {                                                                           \
        const T x = ((__global const T *)(a))[g], y = ((__global const T *)(b))[g]; \
        __global T *o = (__global T *)(out) + (per) * g;                        \
        o[0] = fmax(x, y);                                                      \
        o[1] = fmin(x, y);                                                      \
        o[2] = fabs(x);                                                         \
        o[3] = floor(x);                                                        \
        o[4] = sqrt(fabs(y));                                                   \
    }
    PROBE_REALS(vfloat, fa, fb, fout, 6)
    {
        const vfloat x = ((__global const vfloat *)fa)[g], y = ((__global const vfloat *)fb)[g];
        ((__global vfloat *)fout)[6 * g + 5] = select(x, y, x < y);
    }
#ifdef PROBE_DOUBLE
    PROBE_REALS(vdouble, da, db, dout, 5)
#endif
}
