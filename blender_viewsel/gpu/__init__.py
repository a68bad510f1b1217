# SPDX-License-Identifier: GPL-3.0-or-later
"""The visibility backends, the CPU ones included, behind the core's contract (``core.backend``).

NOTE: the name is historical: this package holds every backend, not only the GPU ones. ``numpy_backend`` is
the portable CPU reference (on the compiled numba kernels of ``cpu_kernels`` where numba loads);
``moderngl_backend`` and ``blender_backend`` are the GL ones (their shared host side in ``common``, their
GLSL in ``shaders/``). ``select_backend(name)`` gives a backend and a one-line reason for it; it is the
one place a backend is chosen, numpy for perspective views included where the one asked for cannot see
them. A GPU backend comes wrapped in ``FallbackBackend``: if it fails to start or fails mid-run, the run
goes on on numpy after a one-line warning, and ``backend.name`` says which backend actually ran. Nothing
here imports bpy or moderngl until a backend is asked for; the core never imports this package.

A new backend is one new module implementing ``core.backend.VisibilityBackend`` plus its registration: a
line in ``core.backend.BACKEND_CHOICES`` and, for a GPU one that ``auto`` may pick, a starter in
``_GPU_STARTERS`` here.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from ..core.backend import BACKENDS, ViewSummary, VisibilityBackend, VolumeFields
from ..core.errors import ViewselError
from .common import VolumeTooLargeForGPU, is_software_renderer
from .numpy_backend import NumpyBackend

__all__ = [
    "FallbackBackend",
    "NumpyBackend",
    "ViewSummary",
    "VisibilityBackend",
    "VolumeFields",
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
        self._opened: VolumeFields | None = None

    @property
    def name(self) -> str:
        """The backend that actually ran (``numpy`` after a fallback)."""
        return self.active.name

    @property
    def supports_samples(self) -> bool:
        """The primary's say (numpy, after a fallback, supports samples too)."""
        return self.primary.supports_samples

    @property
    def supports_perspective(self) -> bool:
        return self.primary.supports_perspective

    @property
    def renderer(self) -> str | None:
        return self.active.renderer

    @property
    def is_software(self) -> bool:
        return self.active.is_software

    def _fall_back(self, error: BaseException, when: str) -> None:
        self.failure = f"{self.primary.name} backend failed {when}: {_one_line(error)}"
        self.log(f"warning: {self.failure}; continuing on numpy")
        # The GPU is already in trouble: a failure to free it must not stop numpy from going on.
        with contextlib.suppress(Exception):
            self.primary.close()
        self.active = NumpyBackend()
        if self._opened is not None:
            self.active.open(self._opened)

    def host_bytes(self, shape: tuple[int, int, int]) -> int:
        """The most the primary or numpy holds: the run may go on on numpy."""
        return max(self.primary.host_bytes(shape), NumpyBackend.host_bytes(shape))

    def max_resolution(self, block: int | None = None) -> int | None:
        """Longest axis the active backend takes (None: no limit)."""
        try:
            return self.active.max_resolution(block)
        except Exception as error:  # noqa: BLE001
            self._fall_back(error, "to start")
            return None

    def open(self, fields: VolumeFields) -> None:
        self._opened = fields
        try:
            self.active.open(fields)
        except Exception as error:
            if self.active is not self.primary:
                raise
            self._fall_back(error, "to start")

    def _call(self, method: Callable[[VisibilityBackend], object]):
        """``method`` of the active backend; once on numpy if the primary fails it."""
        if self.active is self.primary:
            try:
                return method(self.active)
            except Exception as error:  # noqa: BLE001
                self._fall_back(error, "mid-run")
        return method(self.active)

    def visibility(self, direction) -> np.ndarray:
        return self._call(lambda backend: backend.visibility(direction))

    def summary(self, direction) -> ViewSummary:
        return self._call(lambda backend: backend.summary(direction))

    def sweep_order(self, directions) -> np.ndarray:
        return self.active.sweep_order(directions)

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

    def js_matrix_steps(self, probabilities: np.ndarray):
        """The active backend's JS matrix; if the GPU fails at it, ``core.measures``' (the run stays on the GPU)."""
        try:
            return (yield from self.active.js_matrix_steps(probabilities))
        except Exception as error:  # noqa: BLE001
            if self.active is not self.primary:
                raise
            self.log(f"warning: JS matrix on {self.active.name} failed ({_one_line(error)}); computing it on numpy")
        return (yield from super().js_matrix_steps(probabilities))

    def close(self) -> None:
        for backend in {id(b): b for b in (self.primary, self.active)}.values():
            backend.close()


def _inside_blender() -> bool:
    """Whether this is Blender itself, not a plain Python process that imported the bpy module.

    NOTE: reading a .vdb imports the bpy module for its openvdb: that is no reason to pick Blender's gpu.
    """
    bpy = sys.modules.get("bpy")
    return bpy is not None and not bpy.app.module


def _start_blender(asked: bool):
    """A started BlenderGPUBackend (its GPU context checked), or raise; ``auto`` uses it only inside Blender."""
    if not asked and not _inside_blender():
        raise RuntimeError("not running inside Blender")
    import bpy  # noqa: F401 - the bpy module (or Blender itself) provides gpu

    from .blender_backend import BlenderGPUBackend

    backend = BlenderGPUBackend()
    backend.renderer  # noqa: B018 - sets up and checks the GPU context
    return backend


def _start_moderngl(asked: bool):
    from .moderngl_backend import ModernGLBackend

    backend = ModernGLBackend()
    try:
        backend.renderer  # noqa: B018 - creates the context
    except Exception:
        backend.close()
        raise
    return backend


# How to start each GPU backend (``asked``: the user named it), in the order ``auto`` tries them.
_GPU_STARTERS: dict[str, Callable[[bool], VisibilityBackend]] = {"blender": _start_blender, "moderngl": _start_moderngl}


def select_backend(
    name: str = "auto", *, perspective: bool = False, log: Callable[[str], None] = print
) -> tuple[VisibilityBackend, str]:
    """(backend, one-line reason). ``log`` gets the one-line warnings; showing the reason is the caller's.

    ``auto``: a real GPU first (Blender's ``gpu`` module when running inside Blender, else a standalone
    moderngl context), numpy when there is none or the only GL is a software renderer. ``perspective``: the
    views are seen from a camera at a finite distance; numpy scores them where the backend cannot.
    """
    backend, reason = _started(name, log)
    if not perspective or backend.supports_perspective:
        return backend, reason
    note = f"the {backend.name} backend has no perspective visibility: numpy scores the views"
    log(f"warning: {note}")
    backend.close()
    return _numpy(note)


def _started(name: str, log: Callable[[str], None]) -> tuple[VisibilityBackend, str]:
    """(backend, reason) of ``select_backend``, whatever the projection."""
    name = (name or "auto").lower()
    if name not in BACKENDS:
        raise ViewselError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if name == "numpy":
        return _numpy("asked for")
    if name != "auto":
        try:
            backend = _GPU_STARTERS[name](True)
        except Exception as error:  # noqa: BLE001
            log(f"warning: the {name} backend could not start ({_one_line(error)}); continuing on numpy")
            return _numpy(f"the {name} backend could not start ({_one_line(error)})")
        reason = f"{name}: asked for, on {backend.renderer}"
        if backend.is_software:
            reason += " (a software renderer: slower than numpy)"
        return FallbackBackend(backend, log), reason
    notes = []
    software = []
    for candidate, start in _GPU_STARTERS.items():
        try:
            backend = start(False)
        except Exception as error:  # noqa: BLE001
            notes.append(f"{candidate}: {_one_line(error)}")
            continue
        renderer = backend.renderer
        if not backend.is_software:
            return FallbackBackend(backend, log), f"{candidate}: a GPU is here ({renderer})"
        software.append(renderer)
        backend.close()
    if software:
        return _numpy(f"the only GL here is {software[0]} (software), slower than numpy")
    return _numpy(f"no GPU backend could start ({'; '.join(notes)})")


def _numpy(why: str) -> tuple[NumpyBackend, str]:
    """The numpy backend, and the reason for it: ``why`` and what it runs on."""
    backend = NumpyBackend()
    return backend, f"numpy ({backend.renderer}): {why}"
