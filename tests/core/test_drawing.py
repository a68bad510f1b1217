# SPDX-License-Identifier: GPL-3.0-or-later
"""The pictures without bpy: the view-sphere map, the contact sheet, and the PNG writer."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from blender_viewsel.core import drawing
from blender_viewsel.core.errors import ViewselError
from blender_viewsel.core.pipeline import evaluate, run
from blender_viewsel.core.settings import Settings
from blender_viewsel.core.transfer_function import parse_transfer_function
from blender_viewsel.core.view_sphere import parse_sphere
from blender_viewsel.core.volume import VolumeData
from blender_viewsel.gpu import NumpyBackend


@pytest.fixture(scope="module")
def result():
    x, y, z = np.meshgrid(*[np.arange(12.0)] * 3, indexing="ij")
    data = np.exp(-((x - 5.5) ** 2 + (y - 5.5) ** 2 + (z - 5.5) ** 2) / 9.0) + 1.5 * ((x - 8) ** 2 + (y - 3) ** 2 < 4)
    volume = VolumeData(data.astype(np.float32), source="blob.npy")
    sphere = parse_sphere("octahedron:1")
    return run(
        evaluate(volume, parse_transfer_function("ramp"), sphere, NumpyBackend(threads=1), Settings(partitions=3))
    )


def test_contact_sheet_lays_out_the_stills_and_labels_them():
    stills = [np.full((20, 30, 4), k / 10) for k in range(5)]
    sheet = drawing.contact_sheet(stills, [f"#{k} H=1.234" for k in range(1, 6)])
    pixels = np.asarray(sheet)
    assert sheet.mode == "RGB" and sheet.size == (4 * (30 + 4) + 4, 2 * (20 + 13 + 4) + 4)
    assert tuple(pixels[4 + 10, 4 + 34 * 2 + 15]) == (51, 51, 51)  # the third still, 0.2 grey
    strip = pixels[4 + 20 : 4 + 20 + 13, 4 : 4 + 30]
    assert strip.max() > 200  # the white label text is there (antialiased)
    with pytest.raises(ViewselError, match="no stills"):
        drawing.contact_sheet([], [])


def test_sphere_map_colours_views_and_marks_the_representatives(result):
    image = drawing.sphere_map_image(result, width=360, by="region")
    pixels = np.asarray(image)
    assert image.size == (360, 180) and image.mode == "RGB"
    assert tuple(pixels[0, 0]) == (20, 20, 20)  # outside the ellipse
    regions = {tuple(np.rint(c * 255).astype(int)) for c in drawing.region_colours(range(3))}
    inside = {tuple(int(v) for v in p) for p in pixels[60:120:7, 90:270:7].reshape(-1, 3)}
    assert len(regions & inside) >= 2  # regions show as their colours
    assert (pixels == 255).all(axis=2).sum() > 3 * len(result.representatives)  # white rings and ranks
    by_entropy = np.asarray(drawing.sphere_map_image(result, width=360))
    assert not np.array_equal(by_entropy, pixels)


def test_view_colours_span_the_colour_map(result):
    colours = drawing.view_colours(result)
    entropy = np.array([v.entropy for v in result.views])
    np.testing.assert_allclose(colours[np.argmin(entropy)], drawing.colour_map(0.0))
    np.testing.assert_allclose(colours[np.argmax(entropy)], drawing.colour_map(1.0))


def test_write_png_round_trips_and_makes_the_folder(tmp_path):
    image = Image.fromarray(np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3), "RGB")
    path = drawing.write_png(tmp_path / "new" / "picture.png", image)
    np.testing.assert_array_equal(np.asarray(Image.open(path)), np.asarray(image))


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "picture.png"
    drawing.write_png(path, Image.new("RGB", (3, 2), (1, 2, 3)))
    before = path.read_bytes()
    with pytest.raises(ViewselError, match="cannot write PNG"):
        drawing.write_png(path, Image.new("CMYK", (3, 2)))  # PNG has no CMYK: the encoder refuses
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["picture.png"]
    (tmp_path / "taken").write_text("a file where the folder should be")
    with pytest.raises(ViewselError, match="cannot write PNG"):
        drawing.write_png(tmp_path / "taken" / "picture.png", Image.new("RGB", (3, 2)))
