// SPDX-License-Identifier: GPL-3.0-or-later
// A quad over `rect` (x0, y0, x1, y1 in normalised device coordinates) from the unit square (Blender path).

void main()
{
    gl_Position = vec4(mix(rect.xy, rect.zw, pos), 0.0, 1.0);
}
