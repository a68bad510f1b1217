// SPDX-License-Identifier: GPL-3.0-or-later
// The sweep step and its reductions, shared by every GL backend.
//
// The including backend defines, before this text:
//   float vs_previous(int view, ivec2 p)  previous slice's visibility * transmittance at slice texel p
//                                          (p inside the slice; p.x along the first other axis, p.y the second)
// Everything here is plain GLSL 3.30+ so that Blender can translate it for Metal and Vulkan.

// Visibility * transmittance of the previous slice, with texels outside the slice counting as visible.
float vs_fetch(int view, ivec2 p, ivec2 n)
{
    if (p.x < 0 || p.y < 0 || p.x >= n.x || p.y >= n.y) {
        return 1.0;
    }
    return vs_previous(view, p);
}

// Bilinear look-back at (i + f1 + w1, j + f2 + w2), in the order of the numpy reference: rows first, then columns.
// NOTE: done by hand with four exact fetches: GL_LINEAR filtering keeps only ~8 bits of sub-texel weight on GPUs.
float vs_lookback(int view, ivec2 ij, ivec2 n, ivec2 f, vec2 w)
{
    ivec2 p = ij + f;
    float a = vs_fetch(view, p, n);
    float b = vs_fetch(view, p + ivec2(1, 0), n);
    float c = vs_fetch(view, p + ivec2(0, 1), n);
    float d = vs_fetch(view, p + ivec2(1, 1), n);
    float r0 = a + w.x * (b - a);
    float r1 = c + w.x * (d - c);
    return r0 + w.y * (r1 - r0);
}

// A perspective view's look-back at texel ij of slice s, toward the eye (`eye.xy` across the slice, `eye.z` along
// the axis, in index coordinates): sets the floor `f` and fraction `w` of the offset and the step's `exponent`
// (the ray's step length over the reference length; `ratio`: spacing across over spacing along the axis).
// An orthographic view (`eye.w` 0) keeps its own, the same for every texel.
void vs_aim(vec4 eye, vec2 ratio, int s, ivec2 ij, inout ivec2 f, inout vec2 w, inout float exponent)
{
    if (eye.w == 0.0) {
        return;
    }
    vec2 o = (eye.xy - vec2(ij)) / abs(eye.z - float(s));
    vec2 lower = floor(o);
    f = ivec2(lower);
    w = o - lower;
    vec2 across = ratio * o;
    exponent = exponent * sqrt(1.0 + dot(across, across));
}

// Transmittance of one step from log(1 - opacity), corrected for the step length.
float vs_transmit(float log_transmit, float exponent)
{
    return exp(log_transmit * exponent);
}

// The voxel [x, y, z] of slice s along `axis` at slice texel ij (the two other axes in increasing order).
ivec3 vs_voxel(int axis, int s, ivec2 ij)
{
    if (axis == 0) {
        return ivec3(s, ij.x, ij.y);
    }
    if (axis == 1) {
        return ivec3(ij.x, s, ij.y);
    }
    return ivec3(ij.x, ij.y, s);
}

// Extent of a slice across `axis` (the two other axes in increasing order).
ivec2 vs_slice_shape(int axis, ivec3 shape)
{
    if (axis == 0) {
        return shape.yz;
    }
    if (axis == 1) {
        return shape.xz;
    }
    return shape.xy;
}

// (u, u log2 u) of one kept voxel, with 0 log 0 = 0.
vec2 vs_terms(float u)
{
    return u > 0.0 ? vec2(u, u * log2(u)) : vec2(0.0);
}

// Flat C-order index of the atom block holding the slice's tile `tile` (block coordinates across the axis).
int vs_atom(int axis, int layer, ivec2 tile, ivec3 blocks)
{
    ivec3 c = vs_voxel(axis, layer, tile);
    return (c.x * blocks.y + c.y) * blocks.z + c.z;
}
