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
import sys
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


_WRITTEN_STRAIGHT = (
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
)
_REFUSED = (
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)
# The shell's names for the process's own descriptors: written into that descriptor, as ``> /dev/stdout`` would.
_DESCRIPTORS = {"/dev/stdin": 0, "/dev/stdout": 1, "/dev/stderr": 2}


def _descriptor(path: Path) -> int | None:
    """The descriptor that ``/dev/stdout``, ``/dev/fd/N`` or ``/proc/self/fd/N`` names, or None."""
    text = os.path.normpath(str(path))
    if text in _DESCRIPTORS:
        return _DESCRIPTORS[text]
    for prefix in ("/dev/fd/", "/proc/self/fd/", f"/proc/{os.getpid()}/fd/"):
        number = text[len(prefix) :]
        if text.startswith(prefix) and number.isascii() and number.isdigit():
            return int(number)
    return None


def output_target(path, what: str) -> tuple[str, Path | int]:
    """How an output reaches ``path``, decided before any work, as the shell's ``>`` would:
    ``("descriptor", fd)`` for ``/dev/stdout`` and its kin, ``("stream", path)`` for a character device
    or a FIFO (written straight into), ``("file", target)`` for a regular or new file (a symbolic link
    followed to its file, which is replaced and the link kept). A block device or a socket is refused."""
    path = user_path(path)
    fd = _descriptor(path)
    if fd is not None:
        try:
            os.fstat(fd)
        except OSError:
            raise ViewselError(f"cannot write {what}: descriptor {fd} is not open", path) from None
        return "descriptor", fd
    status = file_status(path)
    if status is not None:
        kind = next((name for test, name in _REFUSED if test(status.st_mode)), None)
        if kind is not None:
            raise ViewselError(f"cannot write {what}: the path is {kind}", path)
        if any(test(status.st_mode) for test, _ in _WRITTEN_STRAIGHT):
            return "stream", path
    try:
        target = Path(os.path.realpath(path)) if os.path.islink(path) else path
    except (OSError, ValueError):
        target = path
    return "file", target


def _name_limit(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def temporary_name(path: Path, suffix: str = ".tmp") -> Path:
    """A temporary file's path beside ``path``, its own to this call, no longer than the folder allows.

    NOTE: the name is shortened, not the limit exceeded: a legal name near 255 bytes must not fail at the
    end of a run because its temporary file's name is 18 bytes longer.
    """
    tag = f".{uuid.uuid4().hex[:12]}{suffix}"
    room = max(1, _name_limit(path.parent if path.parent.exists() else Path(".")) - len(tag) - 1)
    stem = os.fsencode(path.name)[:room].decode("utf-8", errors="ignore") or "out"
    return path.with_name(f".{stem}{tag}")


def check_output(text: str | None, option: str, inputs: Iterable = (), folder: bool = False) -> None:
    """Refuse an output path before any work: empty, a folder (or a file, for ``folder``), below a file,
    one of the ``inputs``, a block device or a socket. ``text`` None means the option was not given."""
    if text is None:
        return
    if not str(text).strip():
        raise ViewselError(f"{option} is empty: give a {'folder' if folder else 'file'} name")
    if not folder and str(text).endswith(("/", os.sep)):
        raise ViewselError(f"{option} names a folder (it ends in /): give a file name", text)
    kind, target = output_target(text, option)
    if kind != "file":
        return
    path = target
    status = file_status(path)
    if status is not None and stat.S_ISDIR(status.st_mode) != folder:
        wanted, found = ("folder", "file") if folder else ("file", "folder")
        raise ViewselError(f"{option} needs a {wanted}, not a {found}", path)
    parent = _check_folders(path, f"cannot write {option}")
    if parent is not None and not os.access(parent, os.W_OK | os.X_OK):
        raise ViewselError(f"cannot write {option}: {parent} is not writable", path)
    if len(os.fsencode(path.name)) > _name_limit(parent or Path(".")):
        raise ViewselError(f"{option}: file name too long", path)
    for source in inputs:
        if source is not None and _same_file(path, user_path(source)):
            raise ViewselError(f"{option} would overwrite an input", path)


def check_distinct(outputs: Iterable[tuple[str, str | None]]) -> None:
    """Refuse two outputs on one path (``--json x --map x``): the second would replace the first."""
    seen: dict[str, str] = {}
    for option, text in outputs:
        if text is None:
            continue
        key = os.path.abspath(user_path(text))
        if key in seen:
            raise ViewselError(f"{seen[key]} and {option} name the same file: give each its own", text)
        seen[key] = option


def _write_stream(kind: str, target, write: Callable[[BinaryIO], None]) -> None:
    """Write into a descriptor, a character device or a FIFO, as the shell's ``>`` would (a FIFO waits for
    its reader; Ctrl-C stops the wait)."""
    if kind == "descriptor":
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError, AttributeError):
                stream.flush()
        handle = os.fdopen(os.dup(target), "wb")
    else:
        handle = open(target, "wb")  # noqa: SIM115 -- closed below
    with handle:
        write(handle)
        handle.flush()


def write_atomically(path, write: Callable[[BinaryIO], None], what: str) -> Path:
    """Write an output through ``write(handle)``, making its folder; a failed write leaves ``path`` as it was.

    NOTE: a file is written to a temporary file in the same folder, flushed to disk, then renamed over its
    target (atomic on one file system; a symbolic link is followed, so the link stays). Opened by name, not
    with tempfile's 0600 files, so the output gets the user's usual permissions. A character device, a FIFO
    or ``/dev/stdout`` is written straight into (``output_target``).
    """
    path = user_path(path)
    kind, target = output_target(path, what)
    if kind != "file":
        try:
            _write_stream(kind, target, write)
        except OSError as error:
            raise os_error(error, path, f"cannot write {what}") from None
        return path
    _check_folders(target, f"cannot write {what}")
    temporary = temporary_name(target)
    created = False
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(temporary, "xb") as handle:
            created = True
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    except BaseException as error:
        if created:
            with contextlib.suppress(OSError):
                temporary.unlink()
        if isinstance(error, OSError):
            raise os_error(error, path, f"cannot write {what}") from None
        raise
    return path


def claim_free_name(folder: Path, names: Iterable[str]) -> Path | None:
    """The first of ``names`` free in ``folder``, made there as an empty file so that no other run takes it
    (None when every one is taken).

    NOTE: made with O_EXCL, not tested with ``exists()``: two runs into one folder get two names.
    The caller replaces the empty file with the real one (``os.replace``) or removes it on failure, and
    tells any other OSError (a folder it cannot write) as its own.
    """
    for name in names:
        try:
            with open(folder / name, "xb"):
                return folder / name
        except FileExistsError:
            continue
    return None
