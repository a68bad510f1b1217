// SPDX-License-Identifier: GPL-3.0-or-later
// The whole front-to-back sweep of one view per work group (moderngl compute path, GLSL 4.30).
//
// NOTE: one work group walks all slices of its view, with a barrier between slices: a slice depends on its
// neighbours' previous values, and a barrier inside one work group is far cheaper than a dispatch per slice.
// The backend prepends "#version 430" and "#define LOCAL_SIZE n".

layout(local_size_x = LOCAL_SIZE) in;

uniform sampler3D volume;  // (log(1 - opacity), 1 / W) at GL texel (z, y, x)
uniform ivec3 shape;       // volume shape [x, y, z]
uniform ivec3 blocks;      // atom block grid shape
uniform int block;         // atom block edge
uniform int mode;          // 0: per-atom (u, u log2 u) sums; 1: visibility of every voxel
uniform int slice_stride;  // floats per slice buffer (the largest slice)
uniform int out_stride;    // output floats per view
uniform int sample_out;    // where in a view's output u at the sampled voxels starts (after the atom sums)
uniform int sampled;       // 1: write u at the sampled voxels (buffers 4 and 5 are bound)

struct View {
    ivec4 i;      // axis, reverse, floor of the look-back offset (2)
    vec4 f;       // fractional look-back offset (2), transmittance exponent, unused
    vec4 eye;     // perspective: the eye across the slice (2) and along the axis, 1; orthographic: 0
    vec4 ratio;   // perspective: spacing across over spacing along the axis (2), unused (2)
};

layout(std430, binding = 0) readonly buffer Views { View views[]; };
layout(std430, binding = 1) coherent buffer State { float state[]; };       // 2 ping-pong slices per view
layout(std430, binding = 2) coherent buffer Layer { vec2 layer_sums[]; };   // this layer's (u, u log u) per texel
layout(std430, binding = 3) writeonly buffer Out { float out_values[]; };
// The sampled voxels sorted by slice, per axis one after the other: slice s along `axis` holds entries
// sample_offsets[sample_axis_base + s] .. [.. + s + 1], each (texel in the slice, index in the samples).
layout(std430, binding = 4) readonly buffer SampleOffsets { int sample_offsets[]; };
layout(std430, binding = 5) readonly buffer SampleEntries { ivec2 sample_entries[]; };

int g_previous;  // start of the previous slice in `state`
int g_width;     // texels per slice row

float vs_previous(int view, ivec2 p)
{
    return state[g_previous + p.x * g_width + p.y];
}

#include "sweep_common.glsl"

void main()
{
    int v = int(gl_WorkGroupID.x);
    int lid = int(gl_LocalInvocationID.x);
    int axis = views[v].i.x;
    bool reverse = views[v].i.y != 0;
    ivec2 f = views[v].i.zw;
    vec2 w = views[v].f.xy;
    float exponent = views[v].f.z;
    vec4 eye = views[v].eye;
    vec2 ratio = views[v].ratio.xy;

    ivec2 n = vs_slice_shape(axis, shape);
    int count = shape[axis];
    int texels = n.x * n.y;
    int base = v * 2 * slice_stride;
    int lbase = v * slice_stride;
    int obase = v * out_stride;
    ivec2 tiles = (n + block - 1) / block;
    int ntiles = tiles.x * tiles.y;
    g_width = n.y;
    int sample_axis_base = axis == 0 ? 0 : (axis == 1 ? shape.x + 1 : shape.x + shape.y + 2);

    for (int k = 0; k < count; ++k) {
        int s = reverse ? count - 1 - k : k;
        int current = base + (k & 1) * slice_stride;
        g_previous = base + ((k + 1) & 1) * slice_stride;
        int layer = s / block;
        bool fresh = k == 0 || (reverse ? s + 1 : s - 1) / block != layer;
        bool closing = k == count - 1 || (reverse ? s - 1 : s + 1) / block != layer;
        for (int t = lid; t < texels; t += LOCAL_SIZE) {
            int row = t / n.y;
            ivec2 ij = ivec2(row, t - row * n.y);
            ivec2 fv = f;
            vec2 wv = w;
            float ev = exponent;
            vs_aim(eye, ratio, s, ij, fv, wv, ev);
            float vis = k == 0 ? 1.0 : vs_lookback(v, ij, n, fv, wv);
            ivec3 x = vs_voxel(axis, s, ij);
            vec2 texel = texelFetch(volume, x.zyx, 0).rg;
            state[current + t] = vis * vs_transmit(texel.x, ev);
            if (mode == 1) {
                out_values[obase + (x.x * shape.y + x.y) * shape.z + x.z] = vis;
            } else {
                vec2 sums = fresh ? vec2(0.0) : layer_sums[lbase + t];
                layer_sums[lbase + t] = sums + vs_terms(vis * texel.y);
            }
        }
        if (sampled != 0) {
            // The previous slice is whole since the last barrier and is not written in this step: the
            // look-back recomputed here is the one the loop above did for this texel.
            int hi = sample_offsets[sample_axis_base + s + 1];
            for (int e = sample_offsets[sample_axis_base + s] + lid; e < hi; e += LOCAL_SIZE) {
                ivec2 entry = sample_entries[e];
                int row = entry.x / n.y;
                ivec2 ij = ivec2(row, entry.x - row * n.y);
                ivec2 fv = f;
                vec2 wv = w;
                float ev = exponent;
                vs_aim(eye, ratio, s, ij, fv, wv, ev);
                float vis = k == 0 ? 1.0 : vs_lookback(v, ij, n, fv, wv);
                float inverse = texelFetch(volume, vs_voxel(axis, s, ij).zyx, 0).g;
                out_values[obase + sample_out + entry.y] = vis * inverse;
            }
        }
        memoryBarrierBuffer();
        barrier();
        if (mode == 0 && closing) {
            for (int t = lid; t < ntiles; t += LOCAL_SIZE) {
                int row = t / tiles.y;
                ivec2 tile = ivec2(row, t - row * tiles.y);
                ivec2 lo = tile * block;
                ivec2 hi = min(lo + block, n);
                vec2 sums = vec2(0.0);
                for (int a = lo.x; a < hi.x; ++a) {
                    for (int b = lo.y; b < hi.y; ++b) {
                        sums += layer_sums[lbase + a * n.y + b];
                    }
                }
                int atom = vs_atom(axis, layer, tile, blocks);
                out_values[obase + 2 * atom] = sums.x;
                out_values[obase + 2 * atom + 1] = sums.y;
            }
            memoryBarrierBuffer();
            barrier();
        }
    }
}
