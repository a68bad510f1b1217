# SPDX-License-Identifier: GPL-3.0-or-later
"""Visibility backends behind one interface (see ``base.VisibilityBackend``).

``select_backend(name)`` gives a backend and a one-line reason for it. A GPU backend comes wrapped in
``FallbackBackend``: if it fails to start or fails mid-run, the run goes on on numpy after a one-line
warning, and ``backend.name`` says which backend actually ran. Nothing here imports bpy or moderngl
until a backend is asked for.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from ..core.errors import ViewselError
from .base import ViewSummary, VisibilityBackend
from .common import VolumeTooLargeForGPU, is_software_renderer
from .numpy_backend import NumpyBackend

BACKENDS = ("auto", "numpy", "blender", "moderngl")

__all__ = [
    "BACKENDS",
    "FallbackBackend",
    "NumpyBackend",
    "ViewSummary",
    "VisibilityBackend",
    "VolumeTooLargeForGPU",
    "is_software_renderer",
    "select_backend",
]


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= 160 else text[:157] + "..."


class FallbackBackend(VisibilityBackend):
    """A GPU backend that hands over to numpy, with a one-line warning, when it fails to start or mid-run."""

    def __init__(self, primary: VisibilityBackend, log: Callable[[str], None] = print):
        self.primary = primary
        self.log = log
        self.active: VisibilityBackend = primary
        self.failure: str | None = None  # why it fell back, for the run's record
        self._opened = None

    @property
    def name(self) -> str:
        """The backend that actually ran (``numpy`` after a fallback)."""
        return self.active.name

    @property
    def supports_samples(self) -> bool:
        """Whether u at single voxels (``samples``) can be asked for: the primary's say (numpy, after a
        fallback, supports them too)."""
        return bool(getattr(self.primary, "supports_samples", False))

    @property
    def renderer(self) -> str | None:
        return getattr(self.active, "renderer", None)

    def _fall_back(self, error: BaseException, when: str) -> None:
        self.failure = f"{self.primary.name} backend failed {when}: {_one_line(error)}"
        self.log(f"warning: {self.failure}; continuing on numpy")
        # The GPU is already in trouble: a failure to free it must not stop numpy from going on.
        with contextlib.suppress(Exception):
            self.primary.close()
        self.active = NumpyBackend()
        if self._opened is not None:
            self._open(self.active)

    def max_resolution(self, block: int | None = None) -> int | None:
        """Longest axis the active backend takes (None: no limit)."""
        limit = getattr(self.active, "max_resolution", None)
        if limit is None:
            return None
        try:
            return limit(block)
        except Exception as error:  # noqa: BLE001
            self._fall_back(error, "to start")
            return None

    def _open(self, backend: VisibilityBackend) -> None:
        *fields, samples = self._opened
        # NOTE: ``samples`` only where asked for: a backend without sample support need not take the argument.
        if samples is None:
            backend.open(*fields)
        else:
            backend.open(*fields, samples=samples)

    def open(
        self,
        opacity: np.ndarray,
        spacing,
        inverse_weight: np.ndarray | None = None,
        block: int = 1,
        samples: np.ndarray | None = None,
    ) -> None:
        self._opened = (opacity, spacing, inverse_weight, block, samples)
        try:
            self._open(self.active)
        except Exception as error:
            if self.active is not self.primary:
                raise
            self._fall_back(error, "to start")

    def _call(self, method: str, *args):
        if self.active is self.primary:
            try:
                return getattr(self.active, method)(*args)
            except Exception as error:  # noqa: BLE001
                self._fall_back(error, "mid-run")
        return getattr(self.active, method)(*args)

    def visibility(self, direction) -> np.ndarray:
        return self._call("visibility", direction)

    def summary(self, direction) -> ViewSummary:
        return self._call("summary", direction)

    def summaries(self, directions: Iterable) -> Iterator[ViewSummary]:
        directions = list(directions)
        done = 0
        if self.active is self.primary:
            try:
                for summary in self.active.summaries(directions):
                    yield summary
                    done += 1
                return
            except Exception as error:  # noqa: BLE001
                self._fall_back(error, "mid-run")
        yield from self.active.summaries(directions[done:])

    def js_matrix(self, probabilities: np.ndarray) -> np.ndarray:
        """The JS matrix on the GPU where the active backend can, else (or if that fails) ``core.measures``'."""
        gpu_js = getattr(self.active, "js_matrix", None)
        if gpu_js is not None:
            try:
                return gpu_js(probabilities)
            except Exception as error:  # noqa: BLE001
                self.log(f"warning: JS matrix on {self.active.name} failed ({_one_line(error)}); computing it on numpy")
        from ..core.measures import js_matrix

        return js_matrix(probabilities)

    def close(self) -> None:
        for backend in {id(b): b for b in (self.primary, self.active)}.values():
            backend.close()


def _start_blender(import_bpy: bool):
    """A started BlenderGPUBackend (its GPU context checked), or raise."""
    if not import_bpy and "bpy" not in sys.modules:
        raise RuntimeError("not running inside Blender")
    import bpy  # noqa: F401 - the bpy module (or Blender itself) provides gpu

    from .blender_backend import BlenderGPUBackend

    backend = BlenderGPUBackend()
    backend.renderer  # noqa: B018 - sets up and checks the GPU context
    return backend


def _start_moderngl():
    from .moderngl_backend import ModernGLBackend

    backend = ModernGLBackend()
    try:
        backend.renderer  # noqa: B018 - creates the context
    except Exception:
        backend.close()
        raise
    return backend


def select_backend(name: str = "auto", *, log: Callable[[str], None] = print) -> tuple[VisibilityBackend, str]:
    """(backend, one-line reason). ``log`` gets the one-line warnings; showing the reason is the caller's.

    ``auto``: a real GPU first (Blender's ``gpu`` module when running inside Blender, else a standalone
    moderngl context), numpy when there is none or the only GL is a software renderer.
    """
    name = (name or "auto").lower()
    if name not in BACKENDS:
        raise ViewselError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if name == "numpy":
        return NumpyBackend(), "numpy: asked for"
    starters = {"blender": lambda: _start_blender(name == "blender"), "moderngl": _start_moderngl}
    if name != "auto":
        try:
            backend = starters[name]()
        except Exception as error:  # noqa: BLE001
            log(f"warning: the {name} backend could not start ({_one_line(error)}); continuing on numpy")
            return NumpyBackend(), f"numpy: the {name} backend could not start ({_one_line(error)})"
        reason = f"{name}: asked for, on {backend.renderer}"
        if backend.is_software:
            reason += " (a software renderer: slower than numpy)"
        return FallbackBackend(backend, log), reason
    notes = []
    software = []
    for candidate in ("blender", "moderngl"):
        try:
            backend = starters[candidate]()
        except Exception as error:  # noqa: BLE001
            notes.append(f"{candidate}: {_one_line(error)}")
            continue
        renderer = backend.renderer
        if not backend.is_software:
            return FallbackBackend(backend, log), f"{candidate}: a GPU is here ({renderer})"
        software.append(renderer)
        backend.close()
    if software:
        return NumpyBackend(), f"numpy: the only GL here is {software[0]} (software), slower than numpy"
    return NumpyBackend(), f"numpy: no GPU backend could start ({'; '.join(notes)})"
