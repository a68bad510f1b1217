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
    for still in stills:
        still[..., 3] = 1.0
    sheet = drawing.contact_sheet(stills, [f"#{k}  H 1.234 bits" for k in range(1, 6)])
    pixels = np.asarray(sheet)
    w = drawing.MIN_TILE_WIDTH  # small stills are enlarged, so that their labels stay readable
    h, pad = round(20 * w / 30), w // 60
    strip = round(1.25 * 16) + 6  # one line of 16 px text
    assert sheet.mode == "RGB" and sheet.size == (4 * (w + pad) + pad, 2 * (h + strip + pad) + pad)
    assert tuple(pixels[pad + h // 2, pad + (w + pad) * 2 + w // 2]) == (51, 51, 51)  # the third still, 0.2 grey
    assert pixels[pad + h : pad + h + strip, pad : pad + w].max() > 200  # the white label text is there
    with pytest.raises(ViewselError, match="no stills"):
        drawing.contact_sheet([], [])


def test_contact_sheet_shrinks_big_stills_shows_alpha_and_takes_the_map(result):
    big = np.zeros((540, 960, 4))
    big[100:200, 100:200] = (1.0, 0.0, 0.0, 1.0)  # a red square; the rest transparent
    labels = ["#1  H 14.141 bits\nregion 0 (41 views)", "#2  H 14.130 bits\nregion 1 (39 views)"]
    plain = drawing.contact_sheet([big, big], labels)
    inset = drawing.sphere_map_image(result, 360)
    sheet = drawing.contact_sheet([big, big], labels, inset=inset)
    tile = drawing.TILE_WIDTH
    assert plain.width == 2 * tile + 3 * (tile // 60) and sheet.width == 3 * tile + 4 * (tile // 60)
    pixels = np.asarray(sheet)
    pad = tile // 60
    assert tuple(pixels[pad + 5, pad + 5]) == (30, 30, 32)  # transparent: the sheet shows through
    assert tuple(pixels[pad + 75, pad + 75]) == (255, 0, 0)  # the red square, at half size
    map_cell = pixels[pad : pad + 270, 2 * (tile + pad) + pad : 3 * (tile + pad)]
    assert len({tuple(p) for p in map_cell.reshape(-1, 3)[::13]}) > 20  # the map's many colours are there


def test_sphere_map_colours_views_and_marks_the_representatives(result):
    image = drawing.sphere_map_image(result, width=360, by="region")
    pixels = np.asarray(image)
    assert image.size[0] == 360 and image.mode == "RGB" and image.size[1] > 180  # the map and its key below
    assert tuple(pixels[0, 0]) == (20, 20, 20)  # outside the ellipse
    regions = {tuple(np.rint(c * 255).astype(int)) for c in drawing.region_colours(range(3))}
    inside = {tuple(int(v) for v in p) for p in pixels[60:120:7, 90:270:7].reshape(-1, 3)}
    assert len(regions & inside) >= 2  # regions show as their colours
    assert (pixels == 255).all(axis=2).sum() > 3 * len(result.representatives)  # white rings and ranks
    legend = pixels[190 + 13 :, :]  # below the map (under its title)
    assert len(regions & {tuple(int(v) for v in p) for p in legend.reshape(-1, 3)}) == 3  # a swatch per region
    by_entropy = np.asarray(drawing.sphere_map_image(result, width=360))
    assert not np.array_equal(by_entropy, pixels)


def test_sphere_map_has_a_labelled_colour_bar_and_axis_marks(result):
    pixels = np.asarray(drawing.sphere_map_image(result, width=720)).astype(int)
    margin, top = 14, 14 + 26  # the map starts below its title
    map_height = (720 - 2 * margin) // 2
    bar_top = top + map_height + 22
    row = pixels[bar_top + 6, round(0.3 * 720) + 2 : round(0.9 * 720) - 2]
    viridis = np.rint(drawing.colour_map(np.linspace(0, 1, len(row))) * 255).astype(int)
    assert np.abs(row - viridis).max() <= 3  # the bar runs through the colour map, low to high
    assert pixels[bar_top + 14 : bar_top + 30, round(0.3 * 720) : round(0.9 * 720)].max() > 200  # tick labels
    assert pixels[bar_top : bar_top + 12, 40 : round(0.3 * 720) - 10].max() > 200  # its title
    # The axes' ends are marked: "+X" at the map's centre, "+Z" at its top.
    centre = (top + map_height // 2, 360)
    assert pixels[centre[0] - 16 : centre[0], centre[1] - 12 : centre[1] + 12].min(axis=2).max() > 200
    assert pixels[top : top + 20, 350:372].min(axis=2).max() > 200


def test_nice_ticks():
    assert drawing.nice_ticks(13.116, 14.141) == pytest.approx([13.2, 13.4, 13.6, 13.8, 14.0])
    assert drawing.nice_ticks(0, 6, 7) == pytest.approx([0, 1, 2, 3, 4, 5, 6])
    assert drawing.nice_ticks(2.0, 2.0) == [2.0]
    ticks = drawing.nice_ticks(0.0, 1.0, 5)
    assert [drawing._tick_text(t, ticks) for t in ticks] == ["0.00", "0.25", "0.50", "0.75", "1.00"]


def test_view_colours_span_the_colour_map(result):
    colours = drawing.view_colours(result)
    entropy = np.array([v.entropy for v in result.views])
    np.testing.assert_allclose(colours[np.argmin(entropy)], drawing.colour_map(0.0))
    np.testing.assert_allclose(colours[np.argmax(entropy)], drawing.colour_map(1.0))


def test_write_png_round_trips_and_makes_the_folder(tmp_path):
    image = Image.fromarray(np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3), "RGB")
    path = drawing.write_png(tmp_path / "new" / "picture.png", image)
    np.testing.assert_array_equal(np.asarray(Image.open(path)), np.asarray(image))
    pixels = drawing.read_png(path)
    assert pixels.shape == (4, 6, 4) and pixels[..., 3].min() == 1.0
    np.testing.assert_allclose(pixels[..., :3] * 255, np.asarray(image))
    with pytest.raises(ViewselError, match="cannot read PNG"):
        drawing.read_png(tmp_path / "missing.png")


def test_a_transparent_png_laid_on_a_colour(tmp_path):
    rgba = np.zeros((2, 2, 4), dtype=np.uint8)
    rgba[0, 0] = (255, 255, 255, 255)
    rgba[1, 1] = (255, 0, 0, 128)
    path = tmp_path / "still.png"
    Image.fromarray(rgba, "RGBA").save(path)
    drawing.lay_on_colour(path, (0, 0, 255))
    flat = np.asarray(Image.open(path))
    assert flat.shape == (2, 2, 3)
    assert tuple(flat[0, 0]) == (255, 255, 255) and tuple(flat[0, 1]) == (0, 0, 255)
    assert tuple(flat[1, 1]) == (128, 0, 127)  # half red over blue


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


def test_the_map_has_a_title_a_caption_and_the_regions_borders(result):
    image = np.asarray(drawing.sphere_map_image(result, 720, "region")).astype(int)
    margin = 14
    title_band = image[margin : margin + 20, margin:360]
    assert title_band.max() > 200  # the title's white text above the map
    assert image[-40:, 200:520].max() > 150  # the caption's two lines below the legend
    dark = np.all(image[40:400, 20:700] < 30, axis=-1)
    assert dark.sum() > 200  # the borders between the regions (drawn dark over their colours)
    edges = drawing._borders(np.array([[0, 0, 1], [0, 0, 1], [2, 2, 2]]))
    assert edges.tolist() == [[False, True, False], [True, True, True], [False, False, False]]
