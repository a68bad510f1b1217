# SPDX-License-Identifier: GPL-3.0-or-later
"""Looks: how a scored volume is shown. Colours, lights, a world and render settings, as plain data.

A look never touches opacity: the colours go on a colour ramp of their own beside the transfer
function's ramp, whose alpha alone is scored. ``scene/looks.py`` applies a look to a scene, where
the user can then edit every part of it (the ramp, the lights, the world, the render settings).

Lights are suns (their strength is an irradiance, so a look reads the same at any scene scale) whose
directions are given in the camera's frame: +X right, +Y up, +Z back toward the camera. The rig
follows the camera, so every viewpoint is lit the same way: key from the upper left, fill from the
right, rim from behind.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .colour_maps import srgb_to_linear, stops

DEFAULT_LOOK = "bone"
SUPPORT_THRESHOLD = 1e-3  # opacity under which a value shows nothing: the colour map spans the rest


@dataclass(frozen=True)
class Light:
    """A sun of the look's rig: where it comes from (camera frame), how strong (W/m^2), its colour and size."""

    role: str
    direction: tuple[float, float, float]
    strength: float
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)  # linear RGB
    angle: float = 10.0  # degrees across: soft shadows from a larger sun


@dataclass(frozen=True)
class Look:
    """Everything but the opacity: colour map, glow, lights, world, and the colour management that reads well."""

    name: str
    label: str
    help: str
    colour_map: str
    lights: tuple[Light, ...]
    glow: float  # emission as a fraction of the colour: 1 glows flat (no lights needed), 0 only scatters
    ambient: float  # strength of the world's soft light
    ambient_colour: tuple[float, float, float]  # linear RGB
    backdrop: tuple[float, float, float]  # sRGB: the background the camera sees
    anisotropy: float = 0.0  # of the volume's scattering: > 0 forward, which makes the rim light glow
    exposure: float = 0.0
    view_transform: str = "AgX"
    contrast: str = "AgX - Medium High Contrast"  # the view transform's look
    volume_bounces: int = 1  # Cycles: light scattered once more inside the volume fills the shadows
    # The colour map starts where the opacity reaches this share of its peak (0: wherever it shows at all), so
    # that a scan's opaque part (bone) spans the whole map and the faint tissue before it takes its first colour.
    opaque_share: float = 0.0

    def ramp_stops(self, points) -> list[tuple[float, tuple[float, float, float]]]:
        """(position, linear RGB) colour-ramp stops: the colour map spread over the values the opacity shows
        (from where it reaches ``opaque_share`` of its peak)."""
        peak = max(float(a) for _, a in points)
        lo, hi = opacity_support(points, max(SUPPORT_THRESHOLD, self.opaque_share * peak))
        table = stops(self.colour_map)
        positions = np.linspace(lo, hi, len(table))
        colours = srgb_to_linear(table)
        return [(float(p), tuple(float(c) for c in rgb)) for p, rgb in zip(positions, colours, strict=True)]


def opacity_support(points, threshold: float = SUPPORT_THRESHOLD) -> tuple[float, float]:
    """The span of normalised values whose opacity reaches ``threshold`` (all of [0, 1] when none does)."""
    positions, alphas = (np.asarray(v, dtype=np.float64) for v in zip(*sorted(points), strict=True))
    grid = np.linspace(0.0, 1.0, 1025)
    shown = grid[np.interp(grid, positions, alphas) >= threshold]
    if len(shown) < 2 or shown[-1] - shown[0] < 1e-6:
        return 0.0, 1.0
    return float(shown[0]), float(shown[-1])


_STUDIO = (
    Light("key", (-0.55, 0.60, 0.58), 10.0, (1.0, 0.96, 0.90), 6.0),
    Light("fill", (0.80, -0.10, 0.59), 1.0, (0.85, 0.92, 1.0), 30.0),
    Light("rim", (0.30, 0.55, -0.78), 6.0, (1.0, 1.0, 1.0), 4.0),
)
_SOFT = (Light("key", (-0.35, 0.70, 0.62), 1.5, (1.0, 0.97, 0.92), 40.0),)
_GLOW = (Light("key", (-0.55, 0.60, 0.58), 1.0, (1.0, 0.9, 0.8), 20.0),)

LOOKS: dict[str, Look] = {
    look.name: look
    for look in (
        Look("bone", "Bone", "Ivory tones, studio key, fill and rim lights: CT and other scans", "bone", _STUDIO,
             glow=0.02, ambient=0.1, ambient_colour=(0.75, 0.82, 1.0), backdrop=(0.05, 0.06, 0.08),
             anisotropy=0.2, opaque_share=0.25),
        Look("viridis", "Viridis", "Perceptually even colours, studio lights: measured or simulated fields",
             "viridis", _STUDIO, glow=0.25, ambient=0.1, ambient_colour=(1.0, 1.0, 1.0),
             backdrop=(0.08, 0.08, 0.09)),
        Look("magma", "Magma", "Dark to fiery colours that glow: fire, smoke, densities", "magma", _GLOW,
             glow=0.8, ambient=0.05, ambient_colour=(1.0, 1.0, 1.0), backdrop=(0.02, 0.02, 0.03),
             contrast="AgX - Punchy"),
        Look("coolwarm", "Cool-Warm", "Blue through grey to red under a soft sky: signed fields", "coolwarm",
             _SOFT, glow=0.05, ambient=1.0, ambient_colour=(1.0, 1.0, 1.0), backdrop=(0.16, 0.16, 0.17),
             contrast="AgX - Base Contrast"),
    )
}  # fmt: skip
