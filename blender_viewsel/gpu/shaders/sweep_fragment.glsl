// SPDX-License-Identifier: GPL-3.0-or-later
// One slice of a batch of views as a fragment pass (Blender path, ping-pong between two RGBA32F targets).
//
// Views of one batch share the sweep axis and direction sign and sit side by side along x: texel
// (view * n2 + j, i) is slice texel (i, j) of that view. A target texel holds (visibility * transmittance,
// this layer's u sum, this layer's u log2 u sum, visibility).
// Declared by the create-info: samplers volume (3D: log(1 - a), 1 / W), previous (2D: the last slice),
// params (2D: per view (f1, f2, w1, w2), (exponent, -, -, -), the eye and the ratio of vs_aim); push constants
// slice_shape, axis, slice, first, fresh; output result.

float vs_previous(int view, ivec2 p)
{
    return texelFetch(previous, ivec2(view * slice_shape.y + p.y, p.x), 0).r;
}

#include "sweep_common.glsl"

void main()
{
    ivec2 frag = ivec2(gl_FragCoord.xy);
    int v = frag.x / slice_shape.y;
    ivec2 ij = ivec2(frag.y, frag.x - v * slice_shape.y);
    vec4 offset = texelFetch(params, ivec2(v, 0), 0);
    float exponent = texelFetch(params, ivec2(v, 1), 0).r;
    ivec2 f = ivec2(offset.xy);
    vec2 w = offset.zw;
    vs_aim(texelFetch(params, ivec2(v, 2), 0), texelFetch(params, ivec2(v, 3), 0).xy, slice, ij, f, w, exponent);
    float vis = first != 0 ? 1.0 : vs_lookback(v, ij, slice_shape, f, w);
    ivec3 x = vs_voxel(axis, slice, ij);
    vec2 texel = texelFetch(volume, x.zyx, 0).rg;
    vec2 sums = fresh != 0 ? vec2(0.0) : texelFetch(previous, frag, 0).gb;
    result = vec4(vis * vs_transmit(texel.x, exponent), sums + vs_terms(vis * texel.y), vis);
}
