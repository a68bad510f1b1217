// SPDX-License-Identifier: GPL-3.0-or-later
// Per-atom sums of one layer (Blender path): each texel of the atom atlas strip adds up one block's tile.
//
// The strip for a layer is `tiles.y` texels per view wide and `tiles.x` high, from atlas texel `origin`.
// Declared by the create-info: sampler state (the last slice target), push constants slice_shape, tiles,
// origin, block; output result = (sum of u, sum of u log2 u, 0, 0).

void main()
{
    ivec2 local = ivec2(gl_FragCoord.xy) - origin;
    int v = local.x / tiles.y;
    ivec2 tile = ivec2(local.y, local.x - v * tiles.y);
    ivec2 lo = tile * block;
    ivec2 hi = min(lo + block, slice_shape);
    vec2 sums = vec2(0.0);
    for (int a = lo.x; a < hi.x; ++a) {
        for (int b = lo.y; b < hi.y; ++b) {
            sums += texelFetch(state, ivec2(v * slice_shape.y + b, a), 0).gb;
        }
    }
    result = vec4(sums, 0.0, 0.0);
}
