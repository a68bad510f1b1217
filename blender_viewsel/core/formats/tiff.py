# SPDX-License-Identifier: GPL-3.0-or-later
"""TIFF stacks (tifffile): a multi-page ``.tif``, an OME-TIFF or ImageJ hyperstack, or a folder of numbered 2D slices.

Each page is a z slice (y rows, x columns); the volume is read a few pages at a time, so a stack larger than
memory is scored at --max-resolution (``chunked``). An OME-TIFF or ImageJ file says its axes (time, channel, z)
and its physical pixel sizes: the time axis is a series, ``channel`` picks a channel (the first by default),
and the pixel sizes are the spacing. Any other multi-page file is a z stack of same-size pages.

A folder of 2D TIFFs named with a slice number (``slice_0000.tif``, ``slice_0001.tif`` ...) is one volume,
not a series: every slice must be there, of one size and type, under one name pattern.
"""

from __future__ import annotations

import math
import os
import re
import warnings
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..chunked import ChunkedVolume
from ..errors import ViewselError
from .common import (
    Format,
    Frame,
    ReadOptions,
    check_real,
    describe_error,
    physical_spacing,
    pick_channel,
    shape_text,
    step_index,
)

EXTENSIONS = (".tif", ".tiff")
_SLICE = re.compile(r"^(.*?)(\d+)(\.tiff?)$", re.IGNORECASE)
# Axes that tifffile names for a sequence of pages of no known meaning: they are z here, where no Z is.
_PAGE_SEQUENCE = "QIR"


@dataclass(frozen=True)
class _Pages:
    """A stack as pages: ``read(k)`` gives page k as (y, x); ``lead`` the axes (T, C, Z) over the pages in C order."""

    count: int
    lead: dict[str, int]  # axis letter -> its length, in the pages' order
    plane: tuple[int, int]  # (y, x)
    dtype: np.dtype
    read: object
    channels_in_page: int = 0  # RGB samples within each page (a channel axis inside the page)


def _tifffile():
    import tifffile

    return tifffile


def _page_array(page, path: Path, name: str, out=None) -> np.ndarray:
    try:
        return page.asarray(out=out)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read {name} ({describe_error(e)})", path) from None


# The most bytes one byte of compressed page data unpacks to (LZW's longest string is 4096 bytes; deflate ~1032).
_UNPACK_RATIO = 4096


def check_page_data(page, index: int, size: int, path: Path, name: str = "page") -> None:
    """Refuse a page whose data lie past the end of its file (``size`` bytes), or whose pixels need more bytes than
    its data can unpack to: before tifffile allocates what its header claims."""
    counts, offsets = page.databytecounts, page.dataoffsets
    if any(o + c > size for o, c in zip(offsets, counts, strict=False)):
        raise ViewselError(f"{name} {index}'s data lie past the end of the file ({size} bytes): truncated or damaged",
                           path)  # fmt: skip
    compressed = getattr(page, "keyframe", page).compression != 1
    held = sum(counts) * (_UNPACK_RATIO if compressed else 1)
    needed = math.prod(page.shape) * np.dtype(page.dtype).itemsize
    if needed > held:
        raise ViewselError(
            f"{name} {index} claims {shape_text(page.shape)} pixels ({needed} bytes), but its data hold at most "
            f"{held}: truncated or damaged",
            path,
        )


def _stack_pages(tif, path: Path) -> _Pages:
    """The pages of a TIFF file, with the axes its OME or ImageJ metadata give, else a z stack of all its pages."""
    series = tif.series[0]
    if tif.is_ome or tif.is_imagej or len(series.pages) == len(tif.pages):
        pages, axes, shape = list(series.pages), series.axes, tuple(series.shape)
    else:  # pages tifffile did not group into one series: a stack of every page, which must then agree
        pages = list(tif.pages)
        first = pages[0]
        for index, page in enumerate(pages):
            if page.shape != first.shape or page.dtype != first.dtype:
                raise ViewselError(
                    f"page {index} is {shape_text(page.shape)} {page.dtype}, but page 0 is "
                    f"{shape_text(first.shape)} {first.dtype}: every page of a stack must be one size and type",
                    path,
                )
        axes, shape = "Z" + series.axes, (len(pages), *first.shape)
    plane_axes = axes[-len(pages[0].shape) :] if pages and pages[0] is not None else axes[-2:]
    lead_axes = axes[: len(axes) - len(plane_axes)]
    lead = dict(zip(lead_axes, shape[: len(lead_axes)], strict=True))
    if math.prod(lead.values()) != len(pages) or any(p is None for p in pages):
        raise ViewselError(
            f"the metadata say {shape_text(shape)} ({axes}), but the file holds {len(pages)} pages", path
        )
    size = path.stat().st_size
    for index, page in enumerate(pages):
        check_page_data(page, index, size, path)
    samples = next((n for a, n in zip(plane_axes, shape[-len(plane_axes) :], strict=True) if a == "S"), 0)
    y, x = (shape[len(lead_axes) + plane_axes.index(a)] for a in "YX")
    return _Pages(len(pages), lead, (y, x), np.dtype(series.dtype),
                  lambda k, out=None: _page_array(pages[k], path, f"page {k}", out), samples)  # fmt: skip


def _axes(pages: _Pages, path: Path) -> tuple[str | None, str | None, str]:
    """(time axis, channel axis, z axis) among the pages' leading axes; any other axis must have length 1."""
    lead = pages.lead
    z = "Z" if "Z" in lead else next((a for a in _PAGE_SEQUENCE if a in lead), None)
    if z is None:
        raise ViewselError(f"one {shape_text(pages.plane)} image, not a stack of slices", path)
    channel = "C" if lead.get("C", 1) > 1 else None
    time = "T" if lead.get("T", 1) > 1 else None
    for axis, n in lead.items():
        if axis not in (z, channel, time) and n > 1:
            raise ViewselError(f"axis {axis!r} of length {n} is not one this reads (time T, channel C, z Z)", path)
    return time, channel, z


def pages_volume(pages: _Pages, path: Path, step: int | None, options: ReadOptions, notes: list[str]):
    """(the ``ChunkedVolume`` of one step and channel, the step used or None)."""
    check_real(pages.dtype, path)
    time, channel_axis, z = _axes(pages, path)
    steps = pages.lead.get(time, 1)
    used = step_index((1, 1, 1, steps) if time else (1, 1, 1), step, path)
    channels = pages.lead.get(channel_axis, 0) or pages.channels_in_page
    chosen = pick_channel(options, channels, path, notes)
    names = list(pages.lead)
    depth = pages.lead[z]
    y, x = pages.plane

    def page_into(k: int, out: np.ndarray) -> None:
        where = {time: used or 0, channel_axis: chosen, z: k}
        index = int(np.ravel_multi_index([where.get(a, 0) for a in names], list(pages.lead.values())))
        if not pages.channels_in_page:  # decoded straight into the box
            pages.read(index, out=out)
            return
        plane = pages.read(index)[..., chosen]
        if plane.shape != (y, x):
            raise ViewselError(f"slice {k} is {shape_text(plane.shape)}, not {y}x{x} as the others", path)
        out[...] = plane

    def read(box) -> np.ndarray:
        (x0, x1), (y0, y1), (z0, z1) = box  # whole pages: a box is whole chunks, and a chunk is a page
        stack = np.empty((z1 - z0, y, x), dtype=pages.dtype)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # see _read_file
            for k in range(z0, z1):
                page_into(k, stack[k - z0])
        return stack.transpose(2, 1, 0)[x0:x1, y0:y1]  # (z, y, x) as read -> [x, y, z]

    return ChunkedVolume((x, y, depth), pages.dtype, (x, y, 1), read), (used if time else None)


# ----------------------------------------------------------------------------- physical sizes


def _ome_spacing(tif, path: Path, notes: list[str]):
    try:
        root = ElementTree.fromstring(tif.ome_metadata)
    except ElementTree.ParseError:
        notes.append(f"the OME metadata of {path.name} cannot be parsed; using spacing 1")
        return (1.0, 1.0, 1.0)
    pixels = next((e for e in root.iter() if e.tag.endswith("Pixels")), None)
    if pixels is None:
        return (1.0, 1.0, 1.0)
    values = [pixels.get(f"PhysicalSize{a}") for a in "XYZ"]
    units = [pixels.get(f"PhysicalSize{a}Unit", "µm") for a in "XYZ"]
    return physical_spacing(values, units, path, notes)


def _imagej_spacing(tif, path: Path, notes: list[str]):
    page, meta = tif.pages[0], tif.imagej_metadata or {}

    def per_pixel(tag: str):
        value = page.tags.get(tag)
        if value is None:
            return None
        numerator, denominator = value.value
        return denominator / numerator if numerator else None

    unit = str(meta.get("unit", "")).replace("\\u00B5", "µ") or None
    values = [per_pixel("XResolution"), per_pixel("YResolution"), meta.get("spacing")]
    return physical_spacing(values, [unit] * 3, path, notes)


def _spacing(tif, path: Path, notes: list[str]):
    if tif.is_ome:
        return _ome_spacing(tif, path, notes)
    if tif.is_imagej:
        return _imagej_spacing(tif, path, notes)
    return (1.0, 1.0, 1.0)


# ----------------------------------------------------------------------------- a multi-page file


def _open(path: Path):
    try:
        return _tifffile().TiffFile(path)
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        raise ViewselError(f"cannot read as TIFF ({describe_error(e)})", path) from None


def _read_file(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    tif = _open(path)
    try:
        with warnings.catch_warnings():
            # NOTE: tifffile 2026.3 sets an array's shape, which numpy 2.5 deprecates: no news for a user.
            warnings.simplefilter("ignore", DeprecationWarning)
            pages = _stack_pages(tif, path)
        spacing = _spacing(tif, path, notes)
    except ViewselError:
        tif.close()
        raise
    except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
        tif.close()
        raise ViewselError(f"cannot read as TIFF ({describe_error(e)})", path) from None
    volume, used = pages_volume(pages, path, step, options, notes)
    return Frame(volume, spacing, step=used)


# ----------------------------------------------------------------------------- a folder of slices


def _tiff_names(folder: Path) -> list[str]:
    try:
        return sorted(e for e in os.listdir(folder) if e.lower().endswith(EXTENSIONS) and not e.startswith("."))
    except OSError:
        return []


def is_slice_folder(folder: Path) -> bool:
    """Whether ``folder`` holds TIFF files whose first is one 2D image: a stack of slices, one volume."""
    names = _tiff_names(folder)
    first = next((n for n in names if _SLICE.match(n)), None)
    if len(names) < 2 or first is None:
        return False
    try:
        with _tifffile().TiffFile(folder / first) as tif:
            return len(tif.pages) == 1 and set(tif.pages[0].axes) <= {"Y", "X", "S"}
    except Exception:  # noqa: BLE001 -- not a readable TIFF: the folder is not a stack of slices
        return False


def slice_files(folder: Path) -> list[Path]:
    """The slices of a folder in order; an odd one out (another name pattern) or a gap in the numbers is an error."""
    names = _tiff_names(folder)
    parts = [(n, _SLICE.match(n)) for n in names]
    first = next(match for _, match in parts if match is not None)
    prefix, suffix = first.group(1), first.group(3).lower()
    numbered: dict[int, str] = {}
    for name, match in parts:
        if match is None or match.group(1) != prefix or match.group(3).lower() != suffix:
            raise ViewselError(
                f"{name} is the odd one out: the slices are named {prefix}<number>{suffix}; move it out of the folder",
                folder,
            )
        numbered[int(match.group(2))] = name
    numbers = sorted(numbered)
    missing = sorted(set(range(numbers[0], numbers[-1] + 1)) - set(numbers))
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise ViewselError(
            f"slice {missing[0]} of the slices {numbers[0]}..{numbers[-1]} is missing{more}: a gap in the stack", folder
        )
    return [folder / numbered[n] for n in numbers]


def _slice_pages(folder: Path) -> _Pages:
    files = slice_files(folder)
    tifffile = _tifffile()
    found = []
    for file in files:  # headers only: the size and type of every slice, before any is read
        try:
            with tifffile.TiffFile(file) as tif:
                page = tif.pages[0]
                check_page_data(page, 0, file.stat().st_size, folder, f"slice {file.name}, page")
                found.append((tuple(page.shape), np.dtype(page.dtype), len(tif.pages)))
        except ViewselError:
            raise
        except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
            raise ViewselError(f"slice {file.name} cannot be read as TIFF ({describe_error(e)})", folder) from None
    shape, dtype, _ = found[0]
    for file, (other, kind, count) in zip(files, found, strict=True):
        if other != shape or kind != dtype or count != 1:
            what = f"{count} pages" if count != 1 else f"{shape_text(other)} {kind}"
            raise ViewselError(
                f"slice {file.name} is {what}, but {files[0].name} is one {shape_text(shape)} {dtype} image: "
                "the odd one out",
                folder,
            )

    def read(k: int, out=None) -> np.ndarray:
        try:
            return tifffile.imread(files[k], out=out)
        except Exception as e:  # noqa: BLE001 -- the libraries raise many types; each becomes a ViewselError
            raise ViewselError(f"slice {files[k].name} cannot be read ({describe_error(e)})", folder) from None

    samples = shape[2] if len(shape) == 3 else 0
    return _Pages(len(files), {"Z": len(files)}, shape[:2], dtype, read, samples)


def _read_folder(folder: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    volume, used = pages_volume(_slice_pages(folder), folder, step, options, notes)
    return Frame(volume, step=used)


def read(path: Path, step: int | None, options: ReadOptions, notes: list[str]) -> Frame:
    if path.is_dir():
        return _read_folder(path, step, options, notes)
    return _read_file(path, step, options, notes)


def time_steps(path: Path) -> int | None:
    if path.is_dir():
        return None
    with _open(path) as tif:
        steps = _stack_pages(tif, path).lead.get("T", 1)
    return steps if steps > 1 else None


FORMAT = Format(
    name="TIFF", extensions=(".ome.tif", ".ome.tiff", *EXTENSIONS), library="tifffile", read=read,
    time_steps=time_steps, store=is_slice_folder, chunked=True,
)  # fmt: skip
