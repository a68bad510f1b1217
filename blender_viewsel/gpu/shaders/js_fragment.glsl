// SPDX-License-Identifier: GPL-3.0-or-later
// Partial Jensen-Shannon sums (Blender path): target texel (j * chunks + c, i) adds the terms of chunk c of
// the atoms for views i <= j. Declared by the create-info: sampler probabilities (R32F, view v's atom a at
// (a % width, v * rows + a / width)), push constants views, atoms, chunks, chunk, width, rows; output result.

#include "js_common.glsl"

float js_p(int view, int atom)
{
    int row = atom / width;
    return texelFetch(probabilities, ivec2(atom - row * width, view * rows + row), 0).r;
}

void main()
{
    ivec2 frag = ivec2(gl_FragCoord.xy);
    int i = frag.y;
    int j = frag.x / chunks;
    int c = frag.x - j * chunks;
    float sum = 0.0;
    if (j >= i) {
        int hi = min((c + 1) * chunk, atoms);
        for (int a = c * chunk; a < hi; ++a) {
            sum += js_term(js_p(i, a), js_p(j, a));
        }
    }
    result = vec4(sum, 0.0, 0.0, 0.0);
}
