# SPDX-License-Identifier: GPL-3.0-or-later
"""Every picture the add-on draws, without bpy: the view-sphere map, the contact sheet, the entropy plot;
and how much a rendered still shows (``interior_variation``).

Built on Pillow: one font (Pillow's bundled default, antialiased, the same on every platform and in
background mode), one PNG reader and one writer. Pictures are ``PIL.Image`` objects, row 0 at the
top; colours for the scene (the view-sphere mesh) are float RGB arrays in [0, 1].
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .colour_maps import colour_map, srgb_to_linear
from .errors import ViewselError
from .paths import write_atomically
from .result import Result, conditional_entropies, path_views

# ----------------------------------------------------------------------------- font and PNG


@cache
def font(size: int) -> ImageFont.FreeTypeFont:
    """Pillow's bundled default font at ``size`` pixels."""
    return ImageFont.load_default(size=size)


def write_png(path, image: Image.Image) -> Path:
    """Write ``image`` as a PNG, making its folder; a failed write leaves no broken file behind."""
    return write_atomically(path, lambda handle: image.save(handle, format="PNG"), "PNG")


def _to_image(pixels: np.ndarray) -> Image.Image:
    """An 8-bit image of a float [0, 1] RGB array."""
    return Image.fromarray((np.clip(pixels[..., :3], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8), "RGB")


def read_png(path) -> np.ndarray:
    """A PNG as float RGBA in [0, 1] (row 0 at the top), or a clear error."""
    try:
        with Image.open(path) as image:
            return np.asarray(image.convert("RGBA"), dtype=np.float64) / 255.0
    except (OSError, ValueError) as error:
        raise ViewselError(f"cannot read PNG ({getattr(error, 'strerror', None) or error})", path) from None


def lay_on_colour(path, colour: tuple[int, int, int]) -> Path:
    """Put a PNG with alpha on an opaque background ``colour`` (8-bit sRGB), in place."""
    pixels = read_png(path)
    alpha = pixels[..., 3:]
    flat = pixels[..., :3] * alpha + np.asarray(colour, dtype=np.float64) / 255.0 * (1.0 - alpha)
    return write_png(path, _to_image(flat))


def _outlined(draw: ImageDraw.ImageDraw, xy, text: str, size: int, fill=(255, 255, 255), anchor: str = "mm") -> None:
    """Text with a dark outline, readable on any colour."""
    draw.text(
        xy, text, fill=fill, font=font(size), anchor=anchor, stroke_width=max(1, size // 8), stroke_fill=(0, 0, 0)
    )


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """Round values (1, 2, 2.5 or 5 times a power of ten apart) over ``lo`` to ``hi``, about ``count`` of them."""
    if not hi > lo:
        return [lo]
    power = 10.0 ** math.floor(math.log10((hi - lo) / max(count - 1, 1)))

    def ticks(step: float) -> list[float]:
        first = math.ceil(lo / step - 1e-9) * step
        return [first + k * step for k in range(int((hi - first) / step + 1e-9) + 1)]

    candidates = [ticks(m * power) for m in (1.0, 2.0, 2.5, 5.0, 10.0)]
    return min(candidates, key=lambda t: (abs(len(t) - count), len(t)))


def _tick_text(value: float, ticks: list[float]) -> str:
    """A tick's value with as many decimals as the ticks' spacing needs (0.25 apart: two)."""
    step = ticks[1] - ticks[0] if len(ticks) > 1 else 1.0
    decimals = next((d for d in range(7) if abs(round(step, d) - step) <= 1e-9 * max(1.0, abs(step))), 6)
    return f"{value:.{decimals}f}"


# ----------------------------------------------------------------------------- colours of views

_REGION_COLOURS = np.array(
    [[0.894, 0.102, 0.110], [0.216, 0.494, 0.722], [0.302, 0.686, 0.290], [0.596, 0.306, 0.639],
     [1.000, 0.498, 0.000], [1.000, 1.000, 0.200], [0.651, 0.337, 0.157], [0.969, 0.506, 0.749],
     [0.600, 0.600, 0.600], [0.400, 0.761, 0.647], [0.988, 0.553, 0.384], [0.553, 0.627, 0.796]]
)  # fmt: skip


def region_colours(labels) -> np.ndarray:
    return _REGION_COLOURS[np.asarray(labels, dtype=int) % len(_REGION_COLOURS)]


def view_colours(result: Result, by: str = "entropy") -> np.ndarray:
    """(V, 3) colours of the views: by entropy (viridis over its range) or by region."""
    if by == "region":
        return region_colours([v.partition for v in result.views])
    entropy = np.array([v.entropy for v in result.views])
    span = entropy.max() - entropy.min()
    return colour_map((entropy - entropy.min()) / span if span > 0 else np.full_like(entropy, 0.5))


# ----------------------------------------------------------------------------- the view-sphere map


def hammer_inverse(x: np.ndarray, y: np.ndarray):
    """Longitude, latitude and inside-mask of Hammer (equal-area) map points, x in [-2√2, 2√2], y in [-√2, √2]."""
    z2 = 1.0 - (x / 4.0) ** 2 - (y / 2.0) ** 2
    inside = (x / (2 * np.sqrt(2))) ** 2 + (y / np.sqrt(2)) ** 2 <= 1.0
    z = np.sqrt(np.clip(z2, 0.0, None))
    lon = 2.0 * np.arctan2(z * x, 2.0 * (2.0 * z**2 - 1.0))
    lat = np.arcsin(np.clip(z * y, -1.0, 1.0))
    return lon, lat, inside


def hammer_forward(lon, lat):
    d = np.sqrt(1.0 + np.cos(lat) * np.cos(lon / 2.0))
    return 2.0 * np.sqrt(2) * np.cos(lat) * np.sin(lon / 2.0) / d, np.sqrt(2) * np.sin(lat) / d


_MAP_BACKGROUND = (20, 20, 20)


def _text_size(size: float, scale: float) -> int:
    """A text size for a map drawn at ``scale`` times 720 pixels wide: never under 10 pixels, to stay readable."""
    return max(10, round(size * scale))


# Where the object's axes meet the sphere, as (longitude, latitude) in degrees: longitude from +X about +Z.
_AXIS_MARKS = (("+X", 0, 0), ("+Y", 90, 0), ("-Y", -90, 0), ("-X", 180, 0), ("-X", -180, 0), ("+Z", 0, 90),
               ("-Z", 0, -90))  # fmt: skip


class _MapFrame:
    """Pixel positions on a Hammer map of ``width`` x ``width / 2`` pixels whose top left is at ``origin``."""

    def __init__(self, width: int, origin: tuple[int, int]):
        self.width, self.height, self.origin = width, width // 2, origin

    def pixel(self, lon, lat) -> tuple[np.ndarray, np.ndarray]:
        """Pixel (column, row) of points given in radians."""
        px, py = hammer_forward(np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64))
        return (self.origin[0] + (px / (2 * np.sqrt(2)) + 1) / 2 * self.width,
                self.origin[1] + (1 - py / np.sqrt(2)) / 2 * self.height)  # fmt: skip

    def direction_pixel(self, direction) -> tuple[float, float]:
        dx, dy, dz = direction
        column, row = self.pixel(np.arctan2(dy, dx), np.arcsin(np.clip(dz, -1, 1)))
        return float(column), float(row)


def _nearest_view_pixels(directions: np.ndarray, colours: np.ndarray, width: int, height: int) -> np.ndarray:
    """Float RGB of the map: each point inside the ellipse coloured as its nearest view, the background outside."""
    cols = (np.arange(width) + 0.5) / width
    rows = (np.arange(height) + 0.5) / height
    x = (cols[None, :] * 2.0 - 1.0) * 2.0 * np.sqrt(2)
    y = (1.0 - rows[:, None] * 2.0) * np.sqrt(2)
    lon, lat, inside = hammer_inverse(np.broadcast_to(x, (height, width)), np.broadcast_to(y, (height, width)))
    points = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
    nearest = np.argmax(points.reshape(-1, 3) @ directions.T, axis=1).reshape(height, width)
    pixels = np.empty((height, width, 3))
    pixels[...] = np.asarray(_MAP_BACKGROUND) / 255.0
    pixels[inside] = colours[nearest[inside]]
    return pixels


def _borders(regions: np.ndarray) -> np.ndarray:
    """Pixels (bool, the map's shape) where the region (a number per pixel) changes to the right or below."""
    edge = np.zeros(regions.shape, dtype=bool)
    edge[:, :-1] |= regions[:, :-1] != regions[:, 1:]
    edge[:-1, :] |= regions[:-1, :] != regions[1:, :]
    return edge


def _graticule(image: Image.Image, frame: _MapFrame, scale: float) -> None:
    """Faint meridians every 90 degrees and parallels every 45, and the axes' marks, on the map."""
    overlay = Image.new("RGBA", image.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    line = (255, 255, 255, 70)
    along = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 91)
    for lon in np.radians([-90, 0, 90]):
        draw.line(list(zip(*(c.tolist() for c in frame.pixel(np.full_like(along, lon), along)), strict=True)),
                  fill=line, width=1)  # fmt: skip
    around = np.linspace(-np.pi, np.pi, 181)
    for lat in np.radians([-45, 0, 45]):
        draw.line(list(zip(*(c.tolist() for c in frame.pixel(around, np.full_like(around, lat))), strict=True)),
                  fill=line, width=1)  # fmt: skip
    image.paste(Image.alpha_composite(image.convert("RGBA"), overlay).convert("RGB"))
    draw = ImageDraw.Draw(image)
    size = _text_size(12, scale)
    for label, lon, lat in _AXIS_MARKS:
        column, row = (float(c) for c in frame.pixel(math.radians(lon), math.radians(lat)))
        dot = max(1.5, 2 * scale)
        draw.ellipse((column - dot, row - dot, column + dot, row + dot), fill=(235, 235, 235))
        column += {180: -1, -180: 1}.get(lon, 0) * 1.1 * size  # inside the ellipse's edge
        row += {90: 1, -90: -1}.get(lat, 0) * 0.9 * size if lat else -0.75 * size  # above the equator
        _outlined(draw, (column, row), label, size, fill=(235, 235, 235))


def _entropy_bar(draw: ImageDraw.ImageDraw, box: tuple[int, int, int, int], result: Result, scale: float) -> None:
    """A labelled viridis colour bar of view entropy in ``box``, the representatives' entropies marked by rank."""
    left, top, right, bottom = box
    entropy = [v.entropy for v in result.views]
    lo, hi = min(entropy), max(entropy)
    span = hi - lo if hi > lo else 1.0
    colours = (colour_map(np.linspace(0.0, 1.0, right - left)) * 255 + 0.5).astype(int)
    for k, colour in enumerate(colours):
        draw.line([(left + k, top), (left + k, bottom)], fill=tuple(colour.tolist()))
    draw.rectangle(box, outline=(200, 200, 200))
    text = font(_text_size(12, scale))
    ticks = nice_ticks(lo, hi, 5)
    for value in ticks:
        x = left + (value - lo) / span * (right - left)
        draw.line([(x, bottom), (x, bottom + 3 * scale)], fill=(220, 220, 220), width=max(1, round(scale)))
        draw.text((x, bottom + 4 * scale), _tick_text(value, ticks), fill=(220, 220, 220), font=text, anchor="mt")
    labelled: list[float] = []  # where rank numbers went: a number too close to one of them is left out
    for rank, index in enumerate(result.representatives, 1):
        x = left + (result.views[index].entropy - lo) / span * (right - left)
        tip = max(4.0, 5 * scale)
        draw.polygon([(x, top - 1), (x - tip, top - 1.6 * tip), (x + tip, top - 1.6 * tip)], fill=(255, 255, 255))
        if all(abs(x - other) > text.getlength("00") for other in labelled):
            draw.text((x, top - 1.8 * tip), str(rank), fill=(255, 255, 255), font=text, anchor="mb")
            labelled.append(x)
    draw.text((left - 8 * scale, (top + bottom) / 2), "view entropy (bits)", fill=(230, 230, 230), font=text,
              anchor="rm")  # fmt: skip


def _region_legend(draw: ImageDraw.ImageDraw, top: int, width: int, result: Result, scale: float) -> None:
    """A swatch per region with its number and how many views it holds, in a row centred under the map."""
    text = font(_text_size(12, scale))
    box = max(8.0, 12 * scale)
    title = "regions (views):"
    labels = [f"{k} ({count})" for k, count in enumerate(result.region_sizes(), 1)]  # from 1, as the ranks
    spans = [round(box + 4 + text.getlength(label) + 12 * scale) for label in labels]
    x = max(2, round((width - sum(spans) - text.getlength(title) - 8) / 2))
    draw.text((x, top + box / 2), title, fill=(230, 230, 230), font=text, anchor="lm")
    x += round(text.getlength(title)) + 8
    for k, (label, span) in enumerate(zip(labels, spans, strict=True)):
        colour = tuple((region_colours([k])[0] * 255 + 0.5).astype(int).tolist())
        draw.rectangle((x, top, x + box, top + box), fill=colour, outline=(200, 200, 200))
        draw.text((x + box + 4, top + box / 2), label, fill=(230, 230, 230), font=text, anchor="lm")
        x += span


def sphere_map_image(result: Result, width: int = 720, by: str = "entropy") -> Image.Image:
    """An equal-area (Hammer) map of the view sphere, each point coloured as its nearest view, with its key.

    Longitude is the angle about the object's Z axis from +X, latitude the elevation toward +Z; the
    axes' ends are marked (+X, -Y, +Z, ...) on a faint graticule. Representatives are ringed and
    numbered by rank. Below the map: a labelled colour bar of entropy (the representatives marked on
    it), or a legend of the regions.
    """
    scale = width / 720
    margin = round(14 * scale)
    top = margin + round(26 * scale)  # the title
    frame = _MapFrame(width - 2 * margin, (margin, top))
    height = top + frame.height + round(92 * scale) + max(0, 2 * _text_size(12, scale) - round(24 * scale))
    image = Image.new("RGB", (width, height), _MAP_BACKGROUND)
    directions = np.array([v.direction for v in result.views], dtype=np.float64)
    pixels = _nearest_view_pixels(directions, view_colours(result, by), frame.width, frame.height)
    regions = _nearest_view_pixels(directions, np.array([[v.partition] * 3 for v in result.views], float),
                                   frame.width, frame.height)[..., 0]  # fmt: skip
    pixels[_borders(regions)] = 0.08  # the regions' borders, dark
    image.paste(_to_image(pixels), frame.origin)
    _graticule(image, frame, scale)
    draw = ImageDraw.Draw(image)
    what = "entropy of each view (bits)" if by == "entropy" else "regions of similar views"
    draw.text((margin, margin), f"View sphere of {Path(result.source).name}: {what}", fill=(240, 240, 240),
              font=font(_text_size(17, scale)))  # fmt: skip
    caption = ("A point is a camera's direction from the volume centre (object axes).\n"
               "Rings: the regions' cameras, by rank. Dark lines: the regions' borders.")  # fmt: skip
    draw.multiline_text((width / 2, top + frame.height + round(50 * scale)), caption, fill=(200, 200, 200),
                        font=font(_text_size(12, scale)), anchor="ma", align="center")  # fmt: skip
    for rank, index in enumerate(result.representatives, 1):
        column, row = frame.direction_pixel(directions[index])
        outer = max(4.0, 6.5 * scale)
        draw.ellipse((column - outer, row - outer, column + outer, row + outer), outline=(0, 0, 0),
                     width=max(1, round(3.2 * scale)))  # fmt: skip
        draw.ellipse((column - outer, row - outer, column + outer, row + outer), outline=(255, 255, 255),
                     width=max(1, round(1.6 * scale)))  # fmt: skip
        _outlined(draw, (column + outer + 2, row + outer), str(rank), _text_size(14, scale), anchor="ls")
    below = top + frame.height + round(22 * scale)
    if by == "region":
        _region_legend(draw, below, width, result, scale)
    else:
        _entropy_bar(draw, (round(0.3 * width), below, round(0.9 * width), below + round(12 * scale)), result, scale)
    return image


# ----------------------------------------------------------------------------- the contact sheet

TILE_WIDTH = 480  # stills wider than this are shrunk on the sheet (a 1920 px still is one file of its own)
MIN_TILE_WIDTH = 320  # narrower stills are enlarged, so that their labels are readable beside them
_SHEET_BACKGROUND = (30, 30, 32)


def _tile(still, width: int) -> Image.Image:
    """A still (float [0, 1] RGB or RGBA array, row 0 at the top) on the sheet's background, at most ``width`` wide
    and at least ``MIN_TILE_WIDTH``."""
    still = np.asarray(still, dtype=np.float64)
    rgb = still[..., :3]
    if still.shape[-1] == 4:
        alpha = still[..., 3:]
        rgb = rgb * alpha + np.asarray(_SHEET_BACKGROUND) / 255.0 * (1.0 - alpha)
    image = _to_image(rgb)
    target = min(width, max(image.width, MIN_TILE_WIDTH))
    if image.width != target:
        image = image.resize((target, max(1, round(image.height * target / image.width))), Image.Resampling.LANCZOS)
    return image


def contact_sheet(stills, labels: list[str], columns: int | None = None, inset: Image.Image | None = None,
                  tile_width: int = TILE_WIDTH, title: str | None = None) -> Image.Image:  # fmt: skip
    """Stills side by side in rows of ``columns``, each with its label (lines split at ``\\n``) below it.

    ``inset`` (the view-sphere map, say) takes the next cell, shrunk to fit it; ``title`` lines above them all.
    """
    if not len(stills):
        raise ViewselError("no stills to put on a contact sheet")
    tiles = [_tile(s, tile_width) for s in stills]
    cells = len(tiles) + (inset is not None)
    columns = columns or min(cells, 4)
    w, h = max(t.width for t in tiles), max(t.height for t in tiles)
    size = 20 if w >= 420 else 16  # px: readable beside a tile at least MIN_TILE_WIDTH wide
    lines = max(label.count("\n") + 1 for label in labels)
    strip = lines * round(1.25 * size) + 6
    pad = max(4, w // 60)
    rows = -(-cells // columns)
    top = 0 if title is None else (title.count("\n") + 1) * round(1.25 * size) + round(0.35 * size) + pad
    sheet = Image.new("RGB", (columns * (w + pad) + pad, top + rows * (h + strip + pad) + pad), _SHEET_BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    if title is not None:
        draw.multiline_text((pad + 2, pad), title, fill=(255, 255, 255), font=font(size), spacing=round(0.25 * size))
    for k, (tile, label) in enumerate(zip(tiles, labels, strict=True)):
        r0, c0 = top + pad + (k // columns) * (h + strip + pad), pad + (k % columns) * (w + pad)
        sheet.paste(tile, (c0, r0))
        draw.multiline_text((c0 + 2, r0 + h + 3), label, fill=(255, 255, 255), font=font(size),
                            spacing=round(0.25 * size))  # fmt: skip
    if inset is not None:
        k = len(tiles)
        r0, c0 = top + pad + (k // columns) * (h + strip + pad), pad + (k % columns) * (w + pad)
        fit = min(w / inset.width, (h + strip) / inset.height)
        shrunk = inset.convert("RGB").resize((round(inset.width * fit), round(inset.height * fit)),
                                             Image.Resampling.LANCZOS)  # fmt: skip
        sheet.paste(shrunk, (c0 + (w - shrunk.width) // 2, r0 + (h + strip - shrunk.height) // 2))
    return sheet


# ----------------------------------------------------------------------------- how much a picture shows


def luminance(pixels) -> np.ndarray:
    """Relative luminance (Rec. 709, linear light) of float sRGB [0, 1] pixels (..., 3 or 4)."""
    return srgb_to_linear(np.asarray(pixels, dtype=np.float64)[..., :3]) @ np.array([0.2126, 0.7152, 0.0722])


def interior_variation(pixels, edge: float = 0.03, blur: float = 1.0, tolerance: float = 0.02) -> float:
    """How much shading and structure a rendered object shows: the coefficient of variation (std / mean) of its
    lightly blurred luminance over its interior.

    ``pixels`` are float sRGB [0, 1], RGB or RGBA (row 0 at the top). The object is where the alpha
    exceeds 1/2 in a picture with a transparent background, else where the luminance differs from
    the background's (the median of the border pixels) by more than ``tolerance``. Its soft edge is
    left out: the mask shrinks by ``edge`` times the picture's shorter side (and twice the blur). The
    luminance is blurred by a Gaussian of ``blur`` pixels, so that render noise does not count as structure.
    A flat, evenly lit silhouette gives about 0; shading, depth cues and inner structure raise it.
    """
    from scipy import ndimage

    pixels = np.asarray(pixels, dtype=np.float64)
    y = luminance(pixels)
    if pixels.shape[-1] == 4 and pixels[..., 3].min() < 0.99:
        mask = pixels[..., 3] > 0.5
    else:
        border = np.concatenate([y[0], y[-1], y[:, 0], y[:, -1]])
        mask = np.abs(y - np.median(border)) > tolerance
    # The blur mixes in what lies within about two of its widths: shrink by that much more.
    inner = ndimage.binary_erosion(mask, iterations=max(1, round(edge * min(y.shape))) + math.ceil(2 * blur))
    if inner.sum() < 16:
        raise ViewselError("the picture shows no object to measure (or only its edge)")
    values = ndimage.gaussian_filter(y, blur)[inner]
    return float(values.std() / values.mean())


# ----------------------------------------------------------------------------- the entropy plot of a series

PLOT_SIZE = (720, 360)
_MARGIN = (58, 16, 30, 40)  # left, right, top (the legend), bottom (ticks and the axis title)
_TEXT_SIZE = 13  # capitals about 10 pixels tall
_BACKGROUND = (255, 255, 255, 255)
_AXES = (60, 60, 60, 255)
_GRID = (225, 225, 225, 255)
_FIXED = (31, 119, 180, 255)
_PATH = (214, 39, 40, 255)
_OTHERS = ((150, 150, 150, 255), (44, 160, 44, 255), (148, 103, 189, 255), (255, 127, 14, 255))


def _plot_lines(result: Result, others: int) -> list[tuple[str, np.ndarray, tuple, int]]:
    """(label, entropy per step, colour, width) of each line: the best fixed view, up to ``others``
    region representatives, and the camera path last (drawn on top)."""
    entropy = conditional_entropies(result)
    fixed = result.series.best_fixed.view
    lines = [(f"best fixed view {fixed}", entropy[:, fixed], _FIXED, 6)]  # wide: the path often runs on it
    extra_views = [v for v in result.representatives if v != fixed][:others]
    lines += [(f"view {v}", entropy[:, v], _OTHERS[n % len(_OTHERS)], 2) for n, v in enumerate(extra_views)]
    lines.append(("camera path", entropy[np.arange(len(entropy)), path_views(result)], _PATH, 2))
    return lines


def _value_span(lines) -> tuple[float, float]:
    """The plotted range of entropies: their span with 5% to spare (a flat line gets one bit)."""
    values = np.concatenate([line[1] for line in lines])
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    pad = 0.05 * (hi - lo)
    return lo - pad, hi + pad


def _vertical_text(image: Image.Image, centre: tuple[int, int], text: str, fill) -> None:
    """``text`` turned a quarter to the left (reading upward), centred on ``centre``."""
    face = font(_TEXT_SIZE)
    box = face.getbbox(text)
    label = Image.new("RGBA", (box[2] + 4, box[3] + 4), (0, 0, 0, 0))
    ImageDraw.Draw(label).text((2, 2), text, fill=fill, font=face)
    turned = label.rotate(90, expand=True)
    image.alpha_composite(turned, (centre[0] - turned.width // 2, centre[1] - turned.height // 2))


def _plot_axes(image: Image.Image, steps: int, lo: float, hi: float) -> None:
    """Grid lines, ticks with their values on both axes, and the axes' titles."""
    width, height = image.size
    left, right, top, bottom = _MARGIN
    plot_w, plot_h = width - left - right, height - top - bottom
    draw = ImageDraw.Draw(image)
    text = font(_TEXT_SIZE)
    y_ticks = nice_ticks(lo, hi, 5)
    for value in y_ticks:
        y = top + (hi - value) / (hi - lo) * (plot_h - 1)
        draw.line([(left, y), (left + plot_w - 1, y)], fill=_GRID)
        draw.line([(left - 4, y), (left, y)], fill=_AXES)
        draw.text((left - 6, y), _tick_text(value, y_ticks), fill=_AXES, font=text, anchor="rm")
    x_ticks = [t for t in nice_ticks(0, max(steps - 1, 1), min(steps, 8)) if t == int(t)]
    for value in x_ticks:
        x = left + value * (plot_w - 1) / max(steps - 1, 1)
        draw.line([(x, top), (x, top + plot_h - 1)], fill=_GRID)
        draw.line([(x, top + plot_h), (x, top + plot_h + 4)], fill=_AXES)
        draw.text((x, top + plot_h + 6), str(int(value)), fill=_AXES, font=text, anchor="mt")
    draw.line([(left, top), (left, top + plot_h - 1)], fill=_AXES)
    draw.line([(left, top + plot_h - 1), (left + plot_w - 1, top + plot_h - 1)], fill=_AXES)
    draw.text((left + plot_w / 2, height - 3), "step", fill=_AXES, font=text, anchor="md")
    _vertical_text(image, (10, top + plot_h // 2), "H(t | t-1) (bits)", _AXES)


def entropy_plot(result: Result, others: int = 3, size: tuple[int, int] = PLOT_SIZE) -> Image.Image:
    """RGBA image of conditional entropy over time: the best fixed view (blue), up to ``others`` region
    representatives (grey, green, ...), and the camera path (red, on top, a dot per step), with labelled axes;
    a dotted line marks each step where the path switches view, named at its top."""
    lines = _plot_lines(result, others)
    steps = len(lines[0][1])
    width, height = size
    left, right, top, bottom = _MARGIN
    plot_w, plot_h = width - left - right, height - top - bottom
    lo, hi = _value_span(lines)
    image = Image.new("RGBA", size, _BACKGROUND)
    _plot_axes(image, steps, lo, hi)
    draw = ImageDraw.Draw(image)
    text = font(_TEXT_SIZE)
    xs = (left + np.arange(steps) * (plot_w - 1) / max(steps - 1, 1)).tolist()
    views = path_views(result)
    for step in (i for i in range(1, steps) if views[i] != views[i - 1]):  # where the path switches view
        for y in range(top, top + plot_h, 6):
            draw.line((xs[step], y, xs[step], min(y + 3, top + plot_h)), fill=_PATH)
        draw.text((xs[step] + 3, top + 2), f"view {views[step]}", fill=_PATH, font=text, anchor="lt")
    for _, series, colour, line_width in lines:
        y = top + (hi - series) / (hi - lo) * (plot_h - 1)
        draw.line(list(zip(xs, y.tolist(), strict=True)), fill=colour, width=line_width, joint="curve")
    path_y = top + (hi - lines[-1][1]) / (hi - lo) * (plot_h - 1)
    for x, y in zip(xs, path_y.tolist(), strict=True):  # a dot per step: the path shows where it runs on another
        draw.ellipse((x - 3, y - 3, x + 3, y + 3), fill=_PATH)
    x = left
    for label, _, colour, _ in lines:  # the legend along the top
        draw.rectangle((x, 10, x + 14, 18), fill=colour)
        draw.text((x + 19, 14), label, fill=_AXES, font=text, anchor="lm")
        x += 19 + round(text.getlength(label)) + 16
    return image


def write_entropy_plot(result: Result, png_path) -> Path:
    """Write ``entropy_plot`` of a series Result as a PNG."""
    return write_png(png_path, entropy_plot(result))
