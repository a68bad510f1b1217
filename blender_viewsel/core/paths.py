# SPDX-License-Identifier: GPL-3.0-or-later
"""Paths a user gives: inputs checked before they are opened, outputs checked before any work and written whole.

Every failure is a ViewselError naming the path: a missing file, a symbolic link loop, a name too long,
a folder without permission, an unknown ``~user``. Only regular files are read (a FIFO or a device
would block a reader forever). Outputs are written to a temporary file in their own folder and renamed
over the target, so a failed write (disk full, a file size limit, Ctrl-C) leaves the earlier file as it
was, never half a file.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import BinaryIO

from .errors import ViewselError

_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def user_path(path) -> Path:
    """``path`` as a Path with ``~`` and ``~user`` expanded."""
    path = Path(os.fspath(path))
    try:
        return path.expanduser()
    except RuntimeError:  # pathlib's answer to an unknown ~user (or no home at all)
        user = path.parts[0] if path.parts else "~"
        raise ViewselError(f"cannot expand {user!r}: no such user (or no home folder)", path) from None


def os_error(error: OSError, path, doing: str = "") -> ViewselError:
    """The one-line ViewselError for an OSError about ``path``; ``doing`` says what failed (``cannot read``)."""
    if error.errno == errno.ELOOP:
        return ViewselError("symbolic link loop (too many levels of symbolic links)", path)
    if error.errno == errno.ENAMETOOLONG:
        return ViewselError("file name too long", path)
    if error.errno in (errno.EACCES, errno.EPERM):
        return ViewselError(f"{doing}: permission denied" if doing else "permission denied", path)
    return ViewselError(f"{doing or 'cannot open'} ({error.strerror or error})", path)


def file_status(path: Path) -> os.stat_result | None:
    """``os.stat(path)``, or None when nothing is there; any other failure is a ViewselError."""
    try:
        return os.stat(path)
    except (FileNotFoundError, NotADirectoryError):  # NotADirectory: a file where a folder should be
        return None
    except OSError as error:
        raise os_error(error, path) from None
    except ValueError:  # an embedded NUL byte
        raise ViewselError("not a valid file name", path) from None


def not_a_file(path: Path) -> str | None:
    """Why ``path`` is not an existing regular file (``no such file``, ``is a directory, not a file``), or None."""
    status = file_status(path)
    if status is None:
        return "broken symbolic link (its target does not exist)" if os.path.islink(path) else "no such file"
    if stat.S_ISDIR(status.st_mode):
        return "is a directory, not a file"
    if not stat.S_ISREG(status.st_mode):
        kind = next((name for test, name in _KINDS if test(status.st_mode)), "not a regular file")
        return f"is {kind}: only regular files are read"
    return None


def check_file(path: Path) -> None:
    """Refuse anything but an existing regular file."""
    problem = not_a_file(path)
    if problem is not None:
        raise ViewselError(problem, path)


# ----------------------------------------------------------------------------- outputs


def _check_folders(path: Path, doing: str) -> Path | None:
    """The nearest existing folder above ``path``, which must be a folder (``afile/r.json`` cannot be made)."""
    for parent in path.parents:
        status = file_status(parent)
        if status is None:
            continue
        if not stat.S_ISDIR(status.st_mode):
            raise ViewselError(f"{doing}: {parent} is a file, not a folder", path)
        return parent
    return None


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return os.path.abspath(a) == os.path.abspath(b)


def check_output(text: str | None, option: str, inputs: Iterable = (), folder: bool = False) -> None:
    """Refuse an output path before any work: empty, a folder (or a file, for ``folder``), below a file,
    or one of the ``inputs``. ``text`` None means the option was not given."""
    if text is None:
        return
    if not str(text).strip():
        raise ViewselError(f"{option} is empty: give a {'folder' if folder else 'file'} name")
    path = user_path(text)
    status = file_status(path)
    if status is not None and stat.S_ISDIR(status.st_mode) != folder:
        wanted, found = ("folder", "file") if folder else ("file", "folder")
        raise ViewselError(f"{option} needs a {wanted}, not a {found}", path)
    parent = _check_folders(path, f"cannot write {option}")
    if parent is not None and not os.access(parent, os.W_OK | os.X_OK):
        raise ViewselError(f"cannot write {option}: {parent} is not writable", path)
    for source in inputs:
        if source is not None and _same_file(path, user_path(source)):
            raise ViewselError(f"{option} would overwrite an input", path)


def write_atomically(path, write: Callable[[BinaryIO], None], what: str) -> Path:
    """Write a file through ``write(handle)``, making its folder; a failed write leaves ``path`` as it was.

    NOTE: written to a temporary file in the same folder, flushed to disk, then renamed over ``path``
    (atomic on one file system). Opened by name, not with tempfile's 0600 files, so the output gets the
    user's usual permissions.
    """
    path = user_path(path)
    _check_folders(path, f"cannot write {what}")
    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    created = False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(temporary, "xb") as handle:
            created = True
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException as error:
        if created:
            with contextlib.suppress(OSError):
                temporary.unlink()
        if isinstance(error, OSError):
            raise os_error(error, path, f"cannot write {what}") from None
        raise
    return path
