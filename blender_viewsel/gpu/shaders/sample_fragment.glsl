// SPDX-License-Identifier: GPL-3.0-or-later
// u at the sampled voxels of one slice (Blender path): one texel per (view, sampled voxel of this slice).
//
// The sample target holds view v's sorted entry e at texel (v * width + e % width, e / width); this slice's
// entries are entry_range.x .. entry_range.y - 1, and the other texels under the quad are left as they are.
// Declared by the create-info: samplers state (the slice target just drawn, .a = visibility) and table (per
// sorted entry e, at (e % table_width, e / table_width): its texel in the slice, its 1 / W); push constants
// slice_shape, entry_range, width, table_width; output result.

void main()
{
    ivec2 frag = ivec2(gl_FragCoord.xy);
    int v = frag.x / width;
    int e = frag.y * width + (frag.x - v * width);
    if (e < entry_range.x || e >= entry_range.y) {
        discard;
    }
    int row = e / table_width;
    vec2 entry = texelFetch(table, ivec2(e - row * table_width, row), 0).rg;
    int t = int(entry.x);
    int i = t / slice_shape.y;
    float vis = texelFetch(state, ivec2(v * slice_shape.y + (t - i * slice_shape.y), i), 0).a;
    result = vec4(vis * entry.y, 0.0, 0.0, 0.0);
}
