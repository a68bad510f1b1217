# SPDX-License-Identifier: GPL-3.0-or-later
"""The one exception the core raises for bad input.

Every user-facing entry point (CLI, operators) catches ``ViewselError`` and
shows ``str(error)``: one line that names the file (when there is one) and the
problem. Anything else escaping is a bug.
"""

from __future__ import annotations


class ViewselError(Exception):
    """Bad input or an impossible request, explained in one line."""

    def __init__(self, message: str, path: str | None = None):
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


def user_error(error: Exception) -> ViewselError:
    """The one-line ViewselError for an error of ``USER_ERRORS``, to show instead of a traceback."""
    return error if isinstance(error, ViewselError) else missing_package(error)


def missing_package(error: ModuleNotFoundError) -> ViewselError:
    """The one-line explanation for a package the core imports lazily (scipy, pynrrd, nibabel) not being there."""
    package = {"nrrd": "pynrrd"}.get((error.name or "").split(".")[0], (error.name or "?").split(".")[0])
    return ViewselError(f"this needs the Python package {package!r}, which is not installed (pip install {package})")


# What a user can cause and must see explained: bad input, and a package the core imports lazily being absent.
USER_ERRORS = (ViewselError, ModuleNotFoundError)
