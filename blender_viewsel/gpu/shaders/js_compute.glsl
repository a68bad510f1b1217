// SPDX-License-Identifier: GPL-3.0-or-later
// Partial Jensen-Shannon sums (moderngl compute path): one invocation per (view i, view j >= i, chunk of atoms).
// The backend prepends "#version 430" and "#define CHUNK n"; the host adds the chunks in float64.

layout(local_size_x = 64) in;

uniform int views;
uniform int atoms;
uniform int chunks;

layout(std430, binding = 0) readonly buffer P { float p[]; };          // views x atoms
layout(std430, binding = 1) writeonly buffer Out { float partial[]; };  // views x views x chunks

#include "js_common.glsl"

void main()
{
    int c = int(gl_GlobalInvocationID.x);
    int j = int(gl_GlobalInvocationID.y);
    int i = int(gl_GlobalInvocationID.z);
    if (c >= chunks || j < i) {
        return;
    }
    int lo = c * CHUNK;
    int hi = min(lo + CHUNK, atoms);
    float sum = 0.0;
    for (int a = lo; a < hi; ++a) {
        sum += js_term(p[i * atoms + a], p[j * atoms + a]);
    }
    partial[(i * views + j) * chunks + c] = sum;
}
