# SPDX-License-Identifier: GPL-3.0-or-later
"""Pictures without bpy: PNG writing, a tiny bitmap font, a colour map, and the equal-area sphere map.

Images are float arrays [row, column, RGB(A)] in [0, 1], row 0 at the top.
NOTE: a built-in font keeps labels working in background mode and on every platform, with no
font file or text object to render.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core import png
from ..core.errors import ViewselError

# 5 x 7 glyphs, one string of 7 rows per character ("#" pixel on).
_GLYPHS = {
    "0": ("01110", "10001", "10011", "10101", "11001", "10001", "01110"),
    "1": ("00100", "01100", "00100", "00100", "00100", "00100", "01110"),
    "2": ("01110", "10001", "00001", "00010", "00100", "01000", "11111"),
    "3": ("11111", "00010", "00100", "00010", "00001", "10001", "01110"),
    "4": ("00010", "00110", "01010", "10010", "11111", "00010", "00010"),
    "5": ("11111", "10000", "11110", "00001", "00001", "10001", "01110"),
    "6": ("00110", "01000", "10000", "11110", "10001", "10001", "01110"),
    "7": ("11111", "00001", "00010", "00100", "01000", "01000", "01000"),
    "8": ("01110", "10001", "10001", "01110", "10001", "10001", "01110"),
    "9": ("01110", "10001", "10001", "01111", "00001", "00010", "01100"),
    ".": ("00000", "00000", "00000", "00000", "00000", "01100", "01100"),
    "#": ("01010", "01010", "11111", "01010", "11111", "01010", "01010"),
    "H": ("10001", "10001", "10001", "11111", "10001", "10001", "10001"),
    "=": ("00000", "00000", "11111", "00000", "11111", "00000", "00000"),
    "-": ("00000", "00000", "00000", "11111", "00000", "00000", "00000"),
    " ": ("00000",) * 7,
}
_GLYPH_BITS = {c: np.array([[ch == "1" for ch in row] for row in rows]) for c, rows in _GLYPHS.items()}

# Viridis, sampled at nine points: readable in grey and for colour-blind readers.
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


def view_colours(result, by: str = "entropy") -> np.ndarray:
    """(V, 3) colours of the views: by entropy (normalised to its range) or by region."""
    if by == "region":
        return region_colours([v.partition for v in result.views])
    entropy = np.array([v.entropy for v in result.views])
    span = entropy.max() - entropy.min()
    return colour_map((entropy - entropy.min()) / span if span > 0 else np.full_like(entropy, 0.5))


def draw_text(image: np.ndarray, text: str, row: int, col: int, colour=(1.0, 1.0, 1.0), scale: int = 1) -> None:
    """Draw ``text`` with its top-left corner at (row, col), clipped to the image."""
    colour = np.asarray(colour, dtype=image.dtype)[: image.shape[2]]
    for k, char in enumerate(text):
        bits = _GLYPH_BITS.get(char, _GLYPH_BITS[" "])
        if scale > 1:
            bits = np.kron(bits, np.ones((scale, scale), dtype=bool))
        r0, c0 = row, col + 6 * scale * k
        r1, c1 = min(r0 + bits.shape[0], image.shape[0]), min(c0 + bits.shape[1], image.shape[1])
        if r1 <= max(r0, 0) or c1 <= max(c0, 0):
            continue
        sub = bits[max(0, -r0) : r1 - r0, max(0, -c0) : c1 - c0]
        region = image[max(r0, 0) : r1, max(c0, 0) : c1]
        region[sub] = colour


def write_png(path, image: np.ndarray) -> Path:
    """Write a float [0, 1] RGB or RGBA image as an 8-bit PNG (``core.png`` encodes it)."""
    path = Path(path)
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] not in (3, 4):
        raise ValueError(f"expected an (H, W, 3|4) image, got {array.shape}")
    pixels = np.full(array.shape[:2] + (4,), 255, dtype=np.uint8)
    pixels[..., : array.shape[2]] = (np.clip(array, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ViewselError(f"cannot make the image's folder ({error.strerror})", path.parent) from None
    png.write_png(path, pixels)
    return path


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


def sphere_map_image(result, width: int = 720, by: str = "entropy") -> np.ndarray:
    """An equal-area (Hammer) map of the view sphere: each point coloured as its nearest view.

    Longitude is the angle about the object's Z axis from +X, latitude the elevation toward +Z.
    Representatives are marked with a ring and their rank.
    """
    height = width // 2
    directions = np.array([v.direction for v in result.views], dtype=np.float64)
    colours = view_colours(result, by)
    cols = (np.arange(width) + 0.5) / width
    rows = (np.arange(height) + 0.5) / height
    x = (cols[None, :] * 2.0 - 1.0) * 2.0 * np.sqrt(2)
    y = (1.0 - rows[:, None] * 2.0) * np.sqrt(2)
    lon, lat, inside = hammer_inverse(np.broadcast_to(x, (height, width)), np.broadcast_to(y, (height, width)))
    points = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
    nearest = np.argmax(points.reshape(-1, 3) @ directions.T, axis=1).reshape(height, width)
    image = np.full((height, width, 3), 0.08)
    image[inside] = colours[nearest[inside]]
    scale = max(1, width // 360)
    for rank, index in enumerate(result.representatives, 1):
        dx, dy, dz = directions[index]
        px, py = hammer_forward(np.arctan2(dy, dx), np.arcsin(np.clip(dz, -1, 1)))
        c = int((px / (2 * np.sqrt(2)) + 1) / 2 * width)
        r = int((1 - py / np.sqrt(2)) / 2 * height)
        rr, cc = np.ogrid[:height, :width]
        ring = np.abs(np.hypot(rr - r, cc - c) - 4 * scale) < 0.8 * scale
        image[ring] = 1.0
        draw_text(image, str(rank), r - 3 * scale, c + 6 * scale, (1, 1, 1), scale)
    if by == "entropy":
        entropy = [v.entropy for v in result.views]
        draw_text(image, f"H {min(entropy):.3f}-{max(entropy):.3f}", height - 9 * scale, 2 * scale, (1, 1, 1), scale)
    return image


def contact_sheet(stills: list[np.ndarray], labels: list[str], columns: int | None = None) -> np.ndarray:
    """Stills side by side (rows of ``columns``), each with its label in a strip below it."""
    if not stills:
        raise ViewselError("no stills to put on a contact sheet")
    columns = columns or min(len(stills), 4)
    h = max(s.shape[0] for s in stills)
    w = max(s.shape[1] for s in stills)
    scale = 2 if w >= 192 else 1
    strip = 7 * scale + 6
    pad = 4
    rows = -(-len(stills) // columns)
    sheet = np.full((rows * (h + strip + pad) + pad, columns * (w + pad) + pad, 3), 0.12)
    for k, (still, label) in enumerate(zip(stills, labels, strict=True)):
        r0 = pad + (k // columns) * (h + strip + pad)
        c0 = pad + (k % columns) * (w + pad)
        sheet[r0 : r0 + still.shape[0], c0 : c0 + still.shape[1]] = still[..., :3]
        draw_text(sheet, label, r0 + h + 3, c0 + 2, (1.0, 1.0, 1.0), scale)
    return sheet
