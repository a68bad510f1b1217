# SPDX-License-Identifier: GPL-3.0-or-later
"""Time series of volumes: which inputs are one, and reading them as a list of steps.

(Scoring the steps once read is ``timevarying``'s job; the scene's series state is ``scene.series``.)

A series is any of: several files given together, a folder of volume files,
a numbered sequence (``smoke_0001.vdb`` with its siblings ``smoke_0002.vdb``
..., or the pattern ``smoke_####.vdb`` / ``smoke_%04d.vdb``, the way Blender
names volume sequences), a 4D file, or a file that holds a whole series (a
NetCDF variable with a time dimension; ``--grid`` names the variable): the
format registry (``formats``) says which formats hold which. ``read_series`` gives
one ``VolumeData`` per step (``step`` = its position, 0-based); every step has
the same grid shape, and a series has at least two steps.
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import asdict, dataclass
from pathlib import Path

from . import formats
from .errors import ViewselError
from .formats import ReadOptions, read_volume, volume_extension
from .paths import file_status, os_error, user_path
from .volume import VolumeData, cropped

# The last run of digits in a file name is its frame number (Blender's rule for sequences too).
_NUMBERED = re.compile(r"^(.*?)(\d+)(\D*)$")
_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%0?(\d*)d")


def natural_key(name: str) -> list:
    """Sort key that orders ``step_2`` before ``step_10``."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _split_number(path: Path) -> tuple[str, str, str] | None:
    """(prefix, digits, suffix) of a file name whose stem ends in a frame number, else None."""
    ext = volume_extension(path)
    stem = path.name[: len(path.name) - len(ext)] if ext else path.name
    match = _NUMBERED.match(stem)
    if not match or match.group(3):
        return None
    return match.group(1), match.group(2), ext


def _pattern(path: Path) -> tuple[str, str] | None:
    """(prefix, suffix) of ``name_####.ext`` or ``name_%04d.ext``, else None."""
    name = path.name
    for regex in (_HASHES, _PRINTF):
        found = list(regex.finditer(name))
        if len(found) == 1:
            return name[: found[0].start()], name[found[0].end() :]
    return None


def _list_folder(folder: Path) -> list[str]:
    try:
        return sorted(os.listdir(folder))
    except OSError as error:
        raise os_error(error, folder, "cannot list the folder") from None


def _is_regular(path: Path) -> bool:
    """Whether ``path`` is a regular file; a FIFO or device in a folder is passed over, never opened."""
    status = file_status(path)
    return status is not None and stat.S_ISREG(status.st_mode)


def _numbered_siblings(folder: Path, prefix: str, suffix: str) -> dict[int, Path]:
    """Frame number -> file for every ``prefix<digits>suffix`` in ``folder``."""
    regex = re.compile(re.escape(prefix) + r"(\d+)" + re.escape(suffix) + "$")
    frames: dict[int, Path] = {}
    for entry in _list_folder(folder):
        match = regex.match(entry)
        if match and _is_regular(folder / entry):
            number = int(match.group(1))
            if number in frames:  # s_1 and s_01: neither may be dropped in silence
                raise ViewselError(
                    f"{frames[number].name} and {entry} both number frame {number}: rename or move one", folder
                )
            frames[number] = folder / entry
    return frames


def _siblings(path: Path) -> dict[int, Path] | None:
    """The numbered sequence a file's own frame number puts it in (itself included), or None without one."""
    parts = _split_number(path)
    if parts is None:
        return None
    prefix, _, suffix = parts
    return _numbered_siblings(path.parent, prefix, suffix)


def sequence_files(path) -> list[Path]:
    """The files of the numbered sequence ``path`` belongs to (or names by a pattern), in frame order.

    A gap in the frame numbers is an error that names ``path`` and the first missing frame's file.
    """
    path = user_path(path)
    folder = path.parent
    pattern = _pattern(path)
    if pattern is not None:
        prefix, suffix = pattern
    else:
        parts = _split_number(path)
        if parts is None:
            raise ViewselError("not a numbered sequence (the file name has no frame number)", path)
        prefix, _, suffix = parts
    frames = _numbered_siblings(folder, prefix, suffix)
    if not frames:
        raise ViewselError("no files of this sequence exist", path)
    numbers = sorted(frames)
    missing = sorted(set(range(numbers[0], numbers[-1] + 1)) - set(numbers))
    if missing:
        width = len(frames[numbers[0]].name) - len(prefix) - len(suffix)
        name = f"{prefix}{missing[0]:0{width}d}{suffix}"
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise ViewselError(
            f"frame {missing[0]} of the numbered sequence {numbers[0]}..{numbers[-1]} in {folder} is missing: "
            f"no {name}{more}",
            path,
        )
    return [frames[n] for n in numbers]


def frame_number(path) -> int | None:
    """The frame number at the end of a file's stem (``smoke_0012.vdb`` -> 12), else None."""
    parts = _split_number(Path(os.fspath(path)))
    return None if parts is None else int(parts[1])


def _folder_files(folder: Path) -> list[Path]:
    files = [
        folder / entry
        for entry in _list_folder(folder)
        if volume_extension(folder / entry) in formats.SUPPORTED_EXTENSIONS and _is_regular(folder / entry)
    ]
    if not files:
        raise ViewselError(f"no volume files ({', '.join(formats.SUPPORTED_EXTENSIONS)}) in the folder", folder)
    kinds = sorted({volume_extension(f) for f in files})
    if len(kinds) > 1:
        raise ViewselError(f"the folder mixes volume formats ({', '.join(kinds)}); keep one per series", folder)
    return sorted(files, key=lambda f: natural_key(f.name))


def _step_count_4d(path: Path) -> int | None:
    """Number of steps of a 4D file read from its header only; None when it is 3D or unreadable."""
    try:
        return formats.time_steps(path)
    except ViewselError:  # not a volume format, or unreadable here; read_volume gives the real error later
        return None


def is_series(path, grid: str | None = None) -> bool:
    """Whether ``path`` alone names a time series (see the module docstring)."""
    path = user_path(path)
    status = file_status(path)
    if formats.is_store(path):  # a Zarr store or a folder of slices: one volume, or a series along its time axis
        return _step_count_4d(path) is not None
    if status is not None and stat.S_ISDIR(status.st_mode):
        return True
    if formats.is_series_file(path):
        return True
    if _pattern(path) is not None and status is None:
        return True
    if status is None or not stat.S_ISREG(status.st_mode):
        return False
    if _step_count_4d(path) is not None:
        return True
    return len(_siblings(path) or ()) > 1


def sequence_note(path) -> str | None:
    """What a single numbered file read as a series stands for (``scan1.npy`` beside ``scan2.npy``), or None.

    A folder, a pattern, a 4D file or several files are a series by the user's choice; a file that
    becomes one because numbered siblings lie beside it is a guess, and worth saying aloud.
    """
    path = user_path(path)
    if _pattern(path) is not None or not _is_regular(path) or _step_count_4d(path) is not None:
        return None
    frames = _siblings(path)
    if frames is None or len(frames) < 2:
        return None
    first, last = (frames[n].name for n in (min(frames), max(frames)))
    return (
        f"{path.name} has numbered siblings: read as the time series {first}..{last} in {os.path.abspath(path.parent)} "
        f"({len(frames)} steps); --no-series scores {path.name} alone"
    )


@dataclass(frozen=True)
class StepFile:
    """Where a series' step lies: a file, ``step`` of a 4D file, or (``whole``) a file that holds every step."""

    path: Path
    step: int | None = None
    whole: bool = False

    def read(self, options: ReadOptions) -> list[VolumeData]:
        """The volumes this gives: one, or (``whole``) every step of the file."""
        if self.whole:
            return formats.format_of(self.path).read_series(self.path, options)
        return [read_volume(self.path, step=self.step, **asdict(options))]


def series_files(paths) -> list[StepFile]:
    """Where each step of the series ``paths`` names lies, found from names and headers alone.

    ``paths`` is one path (folder, sequence, 4D file, NetCDF) or several files; several files, and the
    files of a folder, are taken in natural order (``t2`` before ``t10``).
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [user_path(p) for p in paths]
    if not paths:
        raise ViewselError("no volume files given")
    if len(paths) > 1:
        return [StepFile(f) for f in sorted(paths, key=lambda p: natural_key(str(p)))]
    path = paths[0]
    status = file_status(path)
    if status is not None and stat.S_ISDIR(status.st_mode) and not formats.is_store(path):
        return [StepFile(f) for f in _folder_files(path)]
    if formats.is_series_file(path):
        return [StepFile(path, whole=True)]
    if _pattern(path) is not None and status is None:
        return [StepFile(f) for f in sequence_files(path)]
    count = formats.time_steps(path)  # this one file is to be a series: its header's errors are the answer
    if count is not None:
        return [StepFile(path, i) for i in range(count)]
    if _split_number(path) is not None and not formats.is_store(path):
        return [StepFile(f) for f in sequence_files(path)]
    raise ViewselError(
        "one 3D volume is not a time series; give several files, a folder, a sequence or a 4D file", path
    )


def read_series(
    paths,
    *,
    grid: str | None = None,
    shape=None,
    dtype=None,
    nan_as_zero: bool = False,
    channel: int | None = None,
    level: int | None = None,
    max_resolution: int | None = None,
    crop: str | None = None,
) -> list[VolumeData]:
    """Read a time series (see ``series_files`` for what ``paths`` may be); ``max_resolution``: each step's copy
    downsampled as it is read, where its format can (``formats.read_volume``); ``crop`` keeps one box of every
    step (in the full steps' voxels: read whole, then cut)."""
    options = ReadOptions(grid, shape, dtype, nan_as_zero, channel, level, None if crop else max_resolution)
    return read_steps(series_files(paths), options, crop)


def read_steps(files: list[StepFile], options: ReadOptions, crop: str | None = None) -> list[VolumeData]:
    """The steps ``files`` (from ``series_files``) hold, read and checked (``check_steps``), each cut to ``crop``."""
    steps = [volume for step_file in files for volume in step_file.read(options)]
    return [cropped(step, crop) for step in check_steps(steps, files[0].path)]


def check_steps(steps: list[VolumeData], where=None) -> list[VolumeData]:
    """At least two steps on one grid shape; returns them numbered 0.. by position."""
    if len(steps) < 2:
        hint = ": score its one volume with --step 0 (reading.step), or --no-series" if steps else ""
        raise ViewselError(
            f"a time series needs at least 2 steps, got {len(steps)}{hint}", steps[0].source if steps else where
        )
    first = steps[0]
    for index, step in enumerate(steps):
        if step.shape != first.shape:
            raise ViewselError(
                f"step {index} has grid shape {'x'.join(map(str, step.shape))}, but step 0 ({first.source}) has "
                f"{'x'.join(map(str, first.shape))}: every step of a series must share one grid",
                step.source or None,
            )
    # Position in the series, whatever numbering the files used.
    return [s.with_data(s.data, step=i) if s.step != i else s for i, s in enumerate(steps)]
