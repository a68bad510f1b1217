# SPDX-License-Identifier: GPL-3.0-or-later
"""Looks as data (colour maps, lights, worlds), the stills' options, and the still measure, without bpy."""

from __future__ import annotations

import numpy as np
import pytest

from blender_viewsel.core import colour_maps, drawing, looks
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.options import OptionError
from blender_viewsel.core.settings import LookOptions, StillsOptions, TourOptions
from blender_viewsel.core.transfer_function import PRESETS


def test_every_look_is_complete_and_listed():
    assert looks.DEFAULT_LOOK in looks.LOOKS
    assert LookOptions.described_option("look").values == tuple(looks.LOOKS)
    for name, look in looks.LOOKS.items():
        assert look.name == name and look.colour_map in colour_maps.COLOUR_MAPS
        assert 0.0 <= look.glow <= 1.0 and look.ambient >= 0.0 and -1.0 < look.anisotropy < 1.0
        assert all(0.0 <= c <= 1.0 for c in look.backdrop + look.ambient_colour)
        # Lit looks have a key light; glowing ones show without lights.
        assert any(light.role == "key" for light in look.lights) or look.glow >= 0.5
        for light in look.lights:
            assert light.strength > 0 and np.linalg.norm(light.direction) > 0


def test_colour_maps_span_their_published_ends():
    assert colour_maps.colour_map(0.0) == pytest.approx([0.267, 0.005, 0.329])  # viridis, Matplotlib's first
    assert colour_maps.colour_map(1.0, "magma") == pytest.approx([0.987053, 0.991438, 0.749504])
    assert colour_maps.colour_map(0.5, "coolwarm") == pytest.approx([0.865395, 0.86541, 0.865396])  # grey middle
    values = colour_maps.colour_map(np.linspace(-1, 2, 31), "bone")
    assert values.shape == (31, 3) and values.min() >= 0 and values.max() <= 1  # clipped outside [0, 1]
    assert colour_maps.srgb_to_linear([0.0, 0.5, 1.0]) == pytest.approx([0.0, 0.214041, 1.0], abs=1e-6)
    with pytest.raises(ViewselError, match="unknown colour map 'jet'"):
        colour_maps.stops("jet")


@pytest.mark.parametrize("name", ["ramp", "tent", "step", "high", "opaque"])
def test_the_colour_map_spreads_over_what_the_opacity_shows(name):
    points = PRESETS[name](0.6)
    lo, hi = looks.opacity_support(points)
    shown = [p for p, a in points if a >= looks.SUPPORT_THRESHOLD]
    assert lo <= min(shown) + 1e-3 and hi >= max(shown) - 1e-3
    stops = looks.LOOKS["viridis"].ramp_stops(points)
    assert stops[0][0] == pytest.approx(lo) and stops[-1][0] == pytest.approx(hi)
    assert len(stops) == len(colour_maps.COLOUR_MAPS["viridis"])
    assert all(0 <= c <= 1 for _, rgb in stops for c in rgb)
    assert stops[0][1] == pytest.approx(tuple(colour_maps.srgb_to_linear(colour_maps.COLOUR_MAPS["viridis"][0])))


def test_the_bone_look_spans_its_colours_over_the_opaque_part():
    """The README's tooth: faint soft tissue from 0.45, the opaque enamel and dentine from about 0.8."""
    points = ((0.45, 0.0), (0.55, 0.015), (0.75, 0.03), (0.85, 0.7), (1.0, 0.9))
    stops = looks.LOOKS["bone"].ramp_stops(points)
    assert 0.77 < stops[0][0] < 0.8 and stops[-1][0] == pytest.approx(1.0)  # where opacity reaches 0.225
    assert looks.LOOKS["viridis"].ramp_stops(points)[0][0] < 0.46  # a field's colour map keeps every value shown


def test_support_of_a_band_and_of_nothing():
    assert looks.opacity_support(((0.0, 0.0), (0.4, 0.0), (0.5, 1.0), (0.6, 0.0), (1.0, 0.0))) == pytest.approx(
        (0.4, 0.6), abs=2e-3
    )
    assert looks.opacity_support(((0.0, 0.0), (1.0, 0.0))) == (0.0, 1.0)


def test_stills_options_size_aspect_and_background():
    assert StillsOptions().size() == (1280, 720)  # CPU-suited by default; --quality full gives 1920 x 1080
    assert StillsOptions(resolution=512, aspect="4:3").size() == (512, 384)
    assert StillsOptions(resolution=100, aspect="9:16").size() == (100, 178)
    assert StillsOptions(resolution=8, aspect="4:1").size() == (8, 8)  # never under 8 pixels
    assert StillsOptions(background="#FF8000").background_colour() == (255, 128, 0)
    assert StillsOptions(background="transparent").background_colour() is None
    for bad, flag in ((dict(aspect="wide"), "--aspect"), (dict(aspect="16:0"), "--aspect"),
                      (dict(background="orange"), "--background"), (dict(background="#12345"), "--background"),
                      (dict(denoise="maybe"), "--denoise")):  # fmt: skip
        with pytest.raises(OptionError, match=flag):
            StillsOptions(**bad).check_values()
    with pytest.raises(OptionError, match="--tour-hold must be at least 1"):
        TourOptions(tour_hold=0).check_values()


def _disc(shading) -> np.ndarray:
    """A 96 px picture of a disc (luminance per pixel from ``shading(x, y)``) on a dark background."""
    y, x = np.mgrid[0:96, 0:96] / 95.0 * 2 - 1
    inside = x**2 + y**2 < 0.7**2
    pixels = np.full((96, 96, 3), 0.05)
    pixels[inside] = np.clip(shading(x, y)[inside], 0, 1)[:, None]
    return pixels


def test_interior_variation_tells_flat_from_shaded():
    flat = drawing.interior_variation(_disc(lambda x, y: np.full_like(x, 0.8)))
    shaded = drawing.interior_variation(_disc(lambda x, y: 0.25 + 0.6 * np.clip(0.5 - 0.6 * x - 0.4 * y, 0, 1)))
    assert flat < 0.01 and shaded > 0.15
    # Its soft edge does not count: a flat disc with a dark rim is still flat.
    rimmed = _disc(lambda x, y: np.where(x**2 + y**2 > 0.66**2, 0.2, 0.8))
    assert drawing.interior_variation(rimmed) < 0.01
    # With a transparent background, alpha says where the object is.
    rgba = np.concatenate([_disc(lambda x, y: np.full_like(x, 0.6)), np.zeros((96, 96, 1))], axis=2)
    rgba[..., 3] = (rgba[..., 0] > 0.1).astype(float)
    assert drawing.interior_variation(rgba) < 0.01
    with pytest.raises(ViewselError, match="no object"):
        drawing.interior_variation(np.full((40, 40, 3), 0.3))
