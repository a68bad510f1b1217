# SPDX-License-Identifier: GPL-3.0-or-later
"""Every picture the add-on draws, without bpy: the view-sphere map, the contact sheet, the entropy plot.

Built on Pillow: one font (Pillow's bundled default, antialiased, the same on every platform and in
background mode) and one PNG writer. Pictures are ``PIL.Image`` objects, row 0 at the top; colours
for the scene (the view-sphere mesh) are float RGB arrays in [0, 1].
"""

from __future__ import annotations

import contextlib
import os
import uuid
from functools import cache
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .errors import ViewselError
from .result import Result, conditional_entropies, path_views

# ----------------------------------------------------------------------------- font and PNG


@cache
def font(size: int) -> ImageFont.FreeTypeFont:
    """Pillow's bundled default font at ``size`` pixels."""
    return ImageFont.load_default(size=size)


def write_png(path, image: Image.Image) -> Path:
    """Write ``image`` as a PNG, making its folder; a failed write leaves no broken file behind.

    NOTE: written to a temporary file in the same folder, then renamed over ``path`` (atomic on one
    file system), so a reader never sees half a PNG.
    """
    path = Path(path)
    # NOTE: opened by name (not tempfile's 0600 files) so the PNG gets the user's usual permissions.
    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    created = False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(temporary, "xb") as out:
            created = True
            image.save(out, format="PNG")
        os.replace(temporary, path)
    except OSError as error:
        if created:
            with contextlib.suppress(OSError):
                temporary.unlink()
        raise ViewselError(f"cannot write PNG ({error.strerror or error})", path) from None
    return path


def _to_image(pixels: np.ndarray) -> Image.Image:
    """An 8-bit image of a float [0, 1] RGB array."""
    return Image.fromarray((np.clip(pixels[..., :3], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8), "RGB")


# ----------------------------------------------------------------------------- colours of views

# Viridis, sampled at eleven points: readable in grey and for colour-blind readers.
_VIRIDIS = np.array(
    [[0.267, 0.005, 0.329], [0.283, 0.141, 0.458], [0.254, 0.265, 0.530], [0.207, 0.372, 0.553],
     [0.164, 0.471, 0.558], [0.128, 0.567, 0.551], [0.135, 0.659, 0.518], [0.267, 0.749, 0.441],
     [0.478, 0.821, 0.318], [0.741, 0.873, 0.150], [0.993, 0.906, 0.144]]
)  # fmt: skip
_REGION_COLOURS = np.array(
    [[0.894, 0.102, 0.110], [0.216, 0.494, 0.722], [0.302, 0.686, 0.290], [0.596, 0.306, 0.639],
     [1.000, 0.498, 0.000], [1.000, 1.000, 0.200], [0.651, 0.337, 0.157], [0.969, 0.506, 0.749],
     [0.600, 0.600, 0.600], [0.400, 0.761, 0.647], [0.988, 0.553, 0.384], [0.553, 0.627, 0.796]]
)  # fmt: skip


def colour_map(values: np.ndarray) -> np.ndarray:
    """RGB for values in [0, 1]."""
    t = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    lo = np.floor(t).astype(int).clip(0, len(_VIRIDIS) - 2)
    f = (t - lo)[..., None]
    return _VIRIDIS[lo] * (1 - f) + _VIRIDIS[lo + 1] * f


def region_colours(labels) -> np.ndarray:
    return _REGION_COLOURS[np.asarray(labels, dtype=int) % len(_REGION_COLOURS)]


def view_colours(result: Result, by: str = "entropy") -> np.ndarray:
    """(V, 3) colours of the views: by entropy (normalised to its range) or by region."""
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


def _nearest_view_pixels(directions: np.ndarray, colours: np.ndarray, width: int, height: int) -> np.ndarray:
    """Float RGB of the map: each point inside the ellipse coloured as its nearest view, dark outside."""
    cols = (np.arange(width) + 0.5) / width
    rows = (np.arange(height) + 0.5) / height
    x = (cols[None, :] * 2.0 - 1.0) * 2.0 * np.sqrt(2)
    y = (1.0 - rows[:, None] * 2.0) * np.sqrt(2)
    lon, lat, inside = hammer_inverse(np.broadcast_to(x, (height, width)), np.broadcast_to(y, (height, width)))
    points = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
    nearest = np.argmax(points.reshape(-1, 3) @ directions.T, axis=1).reshape(height, width)
    pixels = np.full((height, width, 3), 0.08)
    pixels[inside] = colours[nearest[inside]]
    return pixels


def sphere_map_image(result: Result, width: int = 720, by: str = "entropy") -> Image.Image:
    """An equal-area (Hammer) map of the view sphere: each point coloured as its nearest view.

    Longitude is the angle about the object's Z axis from +X, latitude the elevation toward +Z.
    Representatives are marked with a ring and their rank.
    """
    height = width // 2
    directions = np.array([v.direction for v in result.views], dtype=np.float64)
    image = _to_image(_nearest_view_pixels(directions, view_colours(result, by), width, height))
    draw = ImageDraw.Draw(image)
    scale = max(1, width // 360)
    text = font(10 * scale)
    white = (255, 255, 255)
    for rank, index in enumerate(result.representatives, 1):
        dx, dy, dz = directions[index]
        px, py = hammer_forward(np.arctan2(dy, dx), np.arcsin(np.clip(dz, -1, 1)))
        c = int((px / (2 * np.sqrt(2)) + 1) / 2 * width)
        r = int((1 - py / np.sqrt(2)) / 2 * height)
        outer = round(4.8 * scale)
        draw.ellipse((c - outer, r - outer, c + outer, r + outer), outline=white, width=max(1, round(1.6 * scale)))
        draw.text((c + 6 * scale, r + 4 * scale), str(rank), fill=white, font=text, anchor="ls")
    if by == "entropy":
        entropy = [v.entropy for v in result.views]
        label = f"H {min(entropy):.3f}-{max(entropy):.3f}"
        draw.text((2 * scale, height - 2 * scale), label, fill=white, font=text, anchor="ls")
    return image


# ----------------------------------------------------------------------------- the contact sheet


def contact_sheet(stills: list[np.ndarray], labels: list[str], columns: int | None = None) -> Image.Image:
    """Stills (float [0, 1] RGB(A) arrays, row 0 at the top) side by side in rows of ``columns``, each
    with its label in a strip below it."""
    if not stills:
        raise ViewselError("no stills to put on a contact sheet")
    columns = columns or min(len(stills), 4)
    h = max(s.shape[0] for s in stills)
    w = max(s.shape[1] for s in stills)
    scale = 2 if w >= 192 else 1
    strip = 7 * scale + 6
    pad = 4
    rows = -(-len(stills) // columns)
    pixels = np.full((rows * (h + strip + pad) + pad, columns * (w + pad) + pad, 3), 0.12)
    corners = []
    for k, still in enumerate(stills):
        r0 = pad + (k // columns) * (h + strip + pad)
        c0 = pad + (k % columns) * (w + pad)
        pixels[r0 : r0 + still.shape[0], c0 : c0 + still.shape[1]] = still[..., :3]
        corners.append((r0, c0))
    sheet = _to_image(pixels)
    draw = ImageDraw.Draw(sheet)
    for (r0, c0), label in zip(corners, labels, strict=True):
        draw.text((c0 + 2, r0 + h + 3 + 7 * scale), label, fill=(255, 255, 255), font=font(10 * scale), anchor="ls")
    return sheet


# ----------------------------------------------------------------------------- the entropy plot of a series

PLOT_SIZE = (720, 360)
_MARGIN = (44, 14, 16, 22)  # left, right, top, bottom
_TEXT_SIZE = 13  # capitals about 10 pixels tall
_BACKGROUND = (255, 255, 255, 255)
_AXES = (60, 60, 60, 255)
_FIXED = (31, 119, 180, 255)
_PATH = (214, 39, 40, 255)
_OTHERS = ((150, 150, 150, 255), (44, 160, 44, 255), (148, 103, 189, 255), (255, 127, 14, 255))


def _plot_lines(result: Result, others: int) -> list[tuple[str, np.ndarray, tuple, int]]:
    """(label, entropy per step, colour, width) of each line: the best fixed view, up to ``others``
    region representatives, and the camera path last (drawn on top)."""
    entropy = conditional_entropies(result)
    fixed = result.series.best_fixed.view
    lines = [(f"FIXED V{fixed}", entropy[:, fixed], _FIXED, 6)]  # wide: the path often runs on it
    extra_views = [v for v in result.representatives if v != fixed][:others]
    lines += [(f"V{v}", entropy[:, v], _OTHERS[n % len(_OTHERS)], 2) for n, v in enumerate(extra_views)]
    lines.append(("PATH", entropy[np.arange(len(entropy)), path_views(result)], _PATH, 2))
    return lines


def _value_span(lines) -> tuple[float, float]:
    """The plotted range of entropies: their span with 5% to spare (a flat line gets one bit)."""
    values = np.concatenate([line[1] for line in lines])
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    pad = 0.05 * (hi - lo)
    return lo - pad, hi + pad


def entropy_plot(result: Result, others: int = 3, size: tuple[int, int] = PLOT_SIZE) -> Image.Image:
    """RGBA image of conditional entropy over time: the best fixed view (blue), up to ``others`` region
    representatives (grey, green, ...), and the camera path (red, on top)."""
    lines = _plot_lines(result, others)
    steps = len(lines[0][1])
    width, height = size
    left, right, top, bottom = _MARGIN
    plot_w, plot_h = width - left - right, height - top - bottom
    lo, hi = _value_span(lines)
    image = Image.new("RGBA", size, _BACKGROUND)
    draw = ImageDraw.Draw(image)
    text = font(_TEXT_SIZE)

    def x_of(step) -> np.ndarray:
        return left + np.asarray(step) * (plot_w - 1) / max(steps - 1, 1)

    draw.line([(left, top), (left, top + plot_h - 1)], fill=_AXES)
    draw.line([(left, top + plot_h - 1), (left + plot_w - 1, top + plot_h - 1)], fill=_AXES)
    for x in np.round(x_of(np.arange(steps))).astype(int):  # a tick per step
        draw.line([(x, top + plot_h), (x, top + plot_h + 2)], fill=_AXES)
    draw.text((2, top + 10), f"{hi:.2f}", fill=_AXES, font=text, anchor="ls")
    draw.text((2, top + plot_h), f"{lo:.2f}", fill=_AXES, font=text, anchor="ls")
    draw.text((left, height - 2), "0", fill=_AXES, font=text, anchor="ls")
    draw.text((left + plot_w, height - 2), str(steps - 1), fill=_AXES, font=text, anchor="rs")
    for _, series, colour, line_width in lines:
        y = top + (hi - series) / (hi - lo) * (plot_h - 1)
        draw.line(list(zip(x_of(np.arange(steps)).tolist(), y.tolist(), strict=True)), fill=colour,
                  width=line_width, joint="curve")  # fmt: skip
    x = left + 10
    for label, _, colour, _ in lines:  # the legend along the top
        draw.rectangle((x, top + 2, x + 11, top + 7), fill=colour)
        draw.text((x + 16, top + 11), label, fill=colour, font=text, anchor="ls")
        x += 16 + round(text.getlength(label)) + 14
    return image


def write_entropy_plot(result: Result, png_path) -> Path:
    """Write ``entropy_plot`` of a series Result as a PNG."""
    return write_png(png_path, entropy_plot(result))
