/* Pure data movement, the memory-bandwidth ceiling that particles-sim bench sets
 * beside a step of a memory-bound scene (two-forces: each step reads and writes
 * pos and prev, 2 x 2 x 16 bytes per particle in float32).
 *
 * copy:     dst[i] = src[i] over n float4s: n x 16 B read, n x 16 B written.
 * exchange: a[i] <-> b[i] over n float4s: the step's own access pattern (two
 *           streams read, the same two written back in place), 2n x 16 B each way.
 * The bench times both and takes the faster as the ceiling.
 */
__kernel void copy(__global const float4 *src, __global float4 *dst, const uint n)
{
    const uint i = get_global_id(0);
    if (i < n)
        dst[i] = src[i];
}

__kernel void exchange(__global float4 *a, __global float4 *b, const uint n)
{
    const uint i = get_global_id(0);
    if (i < n) {
        const float4 x = a[i];
        a[i] = b[i];
        b[i] = x;
    }
}
