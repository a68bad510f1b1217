# SPDX-License-Identifier: GPL-3.0-or-later
"""What every format module shares: the ``Format`` record it declares, and the checks every volume passes.

A format's reader returns a ``Frame`` (the array as the file holds it, with its spacing and origin);
the registry then runs ``finish_volume`` on it, so size, type and NaN checks are the same for all.
Checks that only make sense for one format (its header, its layout on disk) live in that format's module.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..chunked import ChunkedVolume, chunked_bytes
from ..errors import ViewselError
from ..options import OPTION_MARK, OptionError
from ..paths import check_file, user_path  # noqa: F401 -- every format module takes them from here
from ..volume import VolumeData

ORIENTATION_NOTE = "the file's orientation (axis flips or rotation) is not applied; axes follow the voxel index order"


@dataclass(frozen=True)
class ReadOptions:
    """What the caller said about a file: a VDB grid or NetCDF variable, a .raw file's layout, NaN handling."""

    grid: str | None = None
    shape: object = None
    dtype: object = None
    nan_as_zero: bool = False
    channel: int | None = None  # of a Zarr or TIFF with channels (None: the first)
    level: int | None = None  # of an OME-Zarr pyramid (None: the finest, or the coarsest at least max_resolution)
    max_resolution: int | None = None  # a reader that can gives a ``ChunkedVolume``, downsampled as it is read


@dataclass(frozen=True)
class Frame:
    """One 3D array as a format's reader found it, before the checks every volume passes."""

    data: np.ndarray | ChunkedVolume  # a ChunkedVolume is read densely or downsampled by the registry
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    step: int | None = None  # the step taken from a 4D file; None for a 3D one


# read(path, step, options, notes) -> Frame: one volume, or one step of a 4D file; notes collects what to tell.
Reader = Callable[[Path, int | None, ReadOptions, list[str]], Frame]
# time_steps(path) -> the length of the file's time axis from its header only, or None for one 3D volume.
StepCounter = Callable[[Path], int | None]
# read_series(path, options) -> every step of a file that holds a whole time series.
SeriesReader = Callable[[Path, ReadOptions], list[VolumeData]]


@dataclass(frozen=True)
class Format:
    """One file format, as the registry sees it.

    A format holds a time series in one file when it has ``time_steps`` (a 4D file, read a step at a
    time) or ``read_series`` (the file is a series, read whole). Without ``read`` it is never read as
    one volume; a series of files of any format with ``read`` is the series module's business.
    """

    name: str  # for people: "NRRD"
    extensions: tuple[str, ...]  # lower case with the dot; the longest match over all formats wins
    library: str  # the package that reads it: its warnings and log messages become the volume's notes
    read: Reader | None = None
    time_steps: StepCounter | None = None
    read_series: SeriesReader | None = None
    store: Callable[[Path], bool] | None = None  # whether a folder is one volume of this format (a Zarr store)
    chunked: bool = False  # its reader downsamples as it reads at --max-resolution (``ChunkedVolume``)


def option_error(name: str, message: str, path) -> OptionError:
    """The error of reading option ``name`` (a ``ReadingOptions`` one, or ``max_resolution``), named in ``message``
    by ``OPTION_MARK``: each front end names it as it shows it (``--nan-as-zero``, "NaN as Empty" in the panel).
    """
    # NOTE: imported here, so that reading a file does not import the settings and what they describe.
    from ..settings import ReadingOptions, Settings

    options = Settings if name == "max_resolution" else ReadingOptions
    return OptionError(options.described_option(name), message, path)


def describe_error(e: BaseException) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def as_numeric(data: np.ndarray, path: Path) -> np.ndarray:
    check_real(data.dtype, path)
    return data


def check_real(dtype: np.dtype, path: Path) -> None:
    # Only bool/int/float convert to float32 without losing meaning (complex would drop its imaginary part).
    if dtype.kind not in "biuf":
        raise ViewselError(f"voxel type {dtype} is not a real number type", path)


def shape_text(shape) -> str:
    return "x".join(str(int(n)) for n in shape)


def check_claimed_size(shape, dtype: np.dtype, available: int, path: Path, packed: str = "") -> None:
    """Refuse a header whose voxels need more bytes than its file can hold, before anything is allocated.

    ``available`` is the most bytes the data can unpack to; ``packed`` names its compression, if any.
    """
    needed = math.prod(int(n) for n in shape) * dtype.itemsize
    if needed > available:
        holds = f"its {packed} data unpacks to at most {available} bytes" if packed else f"it holds {available}"
        raise ViewselError(
            f"the header says {shape_text(shape)} {dtype} voxels ({needed} bytes), but {holds}: truncated or damaged",
            path,
        )


# Deflate (gzip) packs at most 1032 bytes into one: the bound on what a compressed file can unpack to.
DEFLATE_MAX_RATIO = 1032
# A dense copy bigger than this (4 GiB of float32) is almost surely a mistake, not a volume to score.
MAX_DENSE_VOXELS = 1 << 30


def available_memory() -> int | None:
    """Bytes of memory free for new allocations (MemAvailable on Linux), or None where it cannot be told."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def dense_read_bytes(voxels: int, held_bytes: int) -> int:
    """The peak bytes of reading ``voxels`` stored in ``held_bytes`` each (tests/core/test_misuse.py measures it).

    NOTE: every copy at once: the array as the file stores it, a second one (the buffer a gzip stream or
    nibabel unpacks into, or pynrrd's reordered copy), the float32 copy, and three masks of one byte a voxel
    (the finite voxels, their inverse, the empty ones kept); and 16 MiB for the readers' own buffers (a
    compressed stream's pieces).
    """
    return voxels * (2 * held_bytes + 4 + 3) + (16 << 20)


def check_dense_read(shape, held_bytes: int, path: Path, what: str = "the volume", chunked: bool = False) -> None:
    """Refuse, before reading, a volume whose dense float32 copy cannot fit; ``held_bytes`` per voxel are
    what the reader holds besides it (the array as the file stores it).

    ``chunked``: the format is read chunk by chunk at --max-resolution, and the message says what that costs;
    otherwise (a VDB grid, a NetCDF variable) the file is read whole first, and the message says so.
    """
    voxels = math.prod(int(n) for n in shape)
    if voxels > MAX_DENSE_VOXELS and not chunked:
        raise ViewselError(f"{what} spans {shape_text(shape)} voxels, too many to read densely", path)
    needed = dense_read_bytes(voxels, held_bytes)
    free = available_memory()
    if voxels <= MAX_DENSE_VOXELS and (free is None or needed <= free):
        return
    have = f"{size_text(needed)} to read, {size_text(free)} free" if free is not None else "too many voxels"
    if chunked:
        edges = [e for e in (1024, 768, 512, 384, 256, 192, 128, 96, 64, 48, 32, 16) if e < max(shape)] or [2]
        edge = next((e for e in edges if free is None or chunked_bytes(shape, e) < free), edges[-1])
        advice = (
            f"{OPTION_MARK} {edge} reads it chunk by chunk into a copy {edge} voxels long, in about "
            f"{size_text(chunked_bytes(shape, edge))} (the copy scored plus a few chunks)"
        )
    else:
        advice = (
            f"{OPTION_MARK} cannot help, as this file is read whole before it is downsampled: crop it or resample it"
        )
    raise option_error(
        "max_resolution", f"{what} spans {shape_text(shape)} voxels: {have}, too large to read densely; {advice}", path
    )


def size_text(count: float) -> str:
    """Bytes for people: GiB from 1 GiB, else MiB."""
    return f"{count / 2**30:.1f} GiB" if count >= 2**30 else f"{count / 2**20:.1f} MiB"


def check_chunked_read(shape, max_resolution: int, path: Path) -> None:
    """Refuse, before reading, a copy at ``max_resolution`` whose making would not fit in free memory."""
    needed, free = chunked_bytes(shape, max_resolution), available_memory()
    if free is not None and needed > free:
        raise option_error(
            "max_resolution",
            f"a copy of {shape_text(shape)} voxels at {OPTION_MARK} {max_resolution} needs about "
            f"{size_text(needed)} (the copy plus a few chunks), {size_text(free)} is free: give a smaller one",
            path,
        )


@contextlib.contextmanager
def library_messages(notes: list[str], library: str):
    """Fold what ``library`` says while it reads (Python warnings, its ``logging`` records) into ``notes``.

    NOTE: nibabel logs to its own stderr handler, and numpy warns on casts: either would break the
    one-line rule on the command line, so each becomes a note on the volume ("nibabel: ...").
    """
    said: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record):
            said.append(record.getMessage())

    known = list(logging.root.manager.loggerDict.items())
    children = [log for name, log in known if name.startswith(library + ".") and isinstance(log, logging.Logger)]
    loggers = [logging.getLogger(library), *children]
    saved = [(log, log.handlers, log.propagate) for log in loggers]
    for log in children:  # everything goes up to the library's own logger, and stops there
        log.handlers, log.propagate = [], True
    loggers[0].handlers, loggers[0].propagate = [Collect()], False
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            yield
        said.extend(str(w.message) for w in caught)
    finally:
        for log, handlers, propagate in saved:
            log.handlers, log.propagate = handlers, propagate
    for message in dict.fromkeys(" ".join(m.split()) for m in said if m.strip()):
        notes.append(f"{library}: {message}")


def pick_channel(options: ReadOptions, count: int, path: Path, notes: list[str]) -> int:
    """The channel to read of ``count`` (``options.channel``, else the first, said in a note when there are more)."""
    index = 0 if options.channel is None else int(options.channel)
    if not 0 <= index < max(count, 1):
        have = f"{count} channels (0..{count - 1})" if count > 1 else "one channel"
        raise option_error("channel", f"{OPTION_MARK} {index} is out of range: the file has {have}", path)
    if count > 1 and options.channel is None:
        notes.append(f"channel 0 of {count} read; --channel (Channel) picks another")
    return index


def step_index(shape: tuple[int, ...], step: int | None, path: Path, axis: int = 3) -> int | None:
    """The step to take along ``axis`` of a 4D ``shape`` (None for a 3D one), or the error ``step`` earns."""
    if len(shape) == 3:
        if step not in (None, 0):
            raise option_error(
                "step", f"{OPTION_MARK} {step} given, but the file holds one 3D volume, not a time series", path
            )
        return None
    if len(shape) == 4:
        count = shape[axis]
        index = 0 if step is None else int(step)
        if count == 0:
            raise ViewselError(f"empty time series (shape {shape})", path)
        if index >= count:
            raise option_error(
                "step", f"{OPTION_MARK} {index} is out of range: the file has {count} steps (0..{count - 1})", path
            )
        return index
    raise ViewselError(f"expected a 3D volume or a 4D time series, got shape {shape}", path)


def pick_step(data: np.ndarray, step: int | None, path: Path, axis: int | None) -> tuple[np.ndarray, int | None]:
    """Return (3D frame, step) for a 3D or 4D array; ``axis`` is the time axis of a 4D one (default last)."""
    axis = 3 if axis is None else axis
    index = step_index(tuple(data.shape), step, path, axis)
    if index is None:
        return data, None
    return np.take(data, index, axis=axis), index


def finish_volume(
    data: np.ndarray, path: Path, nan_as_zero: bool, notes: list[str]
) -> tuple[np.ndarray, np.ndarray | None]:
    """Check size and finiteness; return C-contiguous float32 and the mask of empty (NaN/Inf) voxels or None."""
    if data.ndim != 3:
        raise ViewselError(f"expected a 3D volume, got shape {tuple(data.shape)}", path)
    if data.size == 0:
        raise ViewselError(f"empty volume (shape {tuple(data.shape)})", path)
    source = as_numeric(data, path)
    with np.errstate(over="ignore", invalid="ignore"):  # values beyond float32 are told apart below
        data = np.ascontiguousarray(source, dtype=np.float32)
    finite = np.isfinite(data)
    bad = int(data.size - np.count_nonzero(finite))
    if bad:
        _check_float32_range(source, finite, path)
        if not nan_as_zero:
            raise option_error("nan_as_zero", f"{bad} voxels are NaN or Inf; {OPTION_MARK} treats them as empty", path)
        if bad == data.size:
            raise ViewselError("every voxel is NaN or Inf", path)
        # The lowest finite value keeps the transfer function's range intact; 0 could lie outside the data's
        # range. The returned mask gives these voxels zero opacity and keeps them out of the histogram.
        low = float(data[finite].min())
        if data is source or not data.flags.writeable or not data.flags.owndata:  # never the caller's array
            data = data.copy()
        data[~finite] = low
        notes.append(f"{bad} NaN/Inf voxels treated as 0 opacity")
        return data, ~finite
    return data, None


def _check_float32_range(source: np.ndarray, finite: np.ndarray, path: Path) -> None:
    """Refuse finite values that float32 cannot hold, rather than calling them NaN or Inf.

    NOTE: refused, not rescaled: the scoring, the .vdb written for Blender and its material all work in
    float32 data values, and --tf-range is given in the file's values; a silent scale would break both.
    """
    if source.dtype.kind != "f" or source.dtype.itemsize <= 4:
        return
    lost = source[~finite]
    beyond = lost[np.isfinite(lost)]
    if beyond.size:
        largest = float(np.abs(beyond).max())
        raise ViewselError(
            f"{beyond.size} voxels are beyond float32's range (magnitude up to {largest:.3g}; float32 holds "
            f"{float(np.finfo(np.float32).max):.3g}): rescale the data to use it",
            path,
        )


def clean_spacing(values, path: Path, notes: list[str]) -> tuple[float, float, float]:
    out = []
    for v in values:
        v = float(v)
        out.append(v if math.isfinite(v) and v > 0 else None)
    if any(v is None for v in out):
        notes.append(f"voxel spacing missing or invalid in {path.name}; using 1 on those axes")
    return tuple(1.0 if v is None else v for v in out)


# Metres per unit of length, by the names OME (NGFF's UDUNITS names, OME-XML's symbols) and ImageJ use.
LENGTH_UNITS = {
    "kilometer": 1e3, "km": 1e3, "meter": 1.0, "m": 1.0, "centimeter": 1e-2, "cm": 1e-2, "millimeter": 1e-3,
    "mm": 1e-3, "micrometer": 1e-6, "micron": 1e-6, "µm": 1e-6, "μm": 1e-6, "um": 1e-6, "nanometer": 1e-9,
    "nm": 1e-9, "angstrom": 1e-10, "å": 1e-10, "picometer": 1e-12, "pm": 1e-12,
}  # fmt: skip


def physical_spacing(values, units, path: Path, notes: list[str]) -> tuple[float, float, float]:
    """Spacing from the pixel sizes along x, y, z (None where not given) and their length units (None: unknown),
    all in the unit of the first axis that names one; a note says which."""
    sizes = [None if v is None else float(v) for v in values]
    known = [None if u is None else LENGTH_UNITS.get(str(u).strip().lower()) for u in units]
    unit = next((u for u, m in zip(units, known, strict=True) if m is not None), None)
    if unit is not None:
        base = LENGTH_UNITS[str(unit).strip().lower()]
        sizes = [s if s is None or m is None else s * m / base for s, m in zip(sizes, known, strict=True)]
        notes.append(f"spacing in {unit} (the file's pixel sizes)")
    return clean_spacing([1.0 if s is None else s for s in sizes], path, notes)


def is_axis_aligned(matrix: np.ndarray) -> bool:
    """True when the 3x3 direction matrix (rows = axes) is diagonal with positive entries."""
    diag = np.diag(matrix)
    off = matrix - np.diag(diag)
    scale = max(float(np.abs(diag).max()), 1e-30)
    return bool(np.all(diag > 0) and np.abs(off).max() <= 1e-6 * scale)
