# SPDX-License-Identifier: GPL-3.0-or-later
"""What a headless render tells its user: progress within each still (samples, time left), an estimate of the
whole run with faster settings when it is long, and none of Blender's own lines unless asked for.

In the UI Blender shows its progress itself: there only the estimate and the warnings are said.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
import time

import bpy

PROGRESS_EVERY = 10.0  # seconds between two progress lines of one still
LONG_RUN = 120.0  # seconds: a run estimated longer is said so, with settings that would be faster
_SAMPLE = re.compile(r"Sample (\d+)/(\d+)")
_REMAINING = re.compile(r"Remaining: ([\d:.]+)")
# Held-back Blender lines that still reach the user: errors (but not the missing CUDA library of a CPU machine).
_KEPT = re.compile(r"error", re.IGNORECASE)
_NOISE = re.compile(r"CUEW initialization failed|nanobind")


class Progress:
    """Says how a run of ``count`` renders goes: once its first has shown its pace, the whole run's estimate."""

    def __init__(self, count: int, faster: str, log):
        self.count, self.faster, self.log = count, faster, log
        self.estimated = False

    def on_stats(self, what: str, started: float):
        """A ``render_stats`` handler for the render of ``what``, begun at ``started`` (``time.monotonic``)."""
        said = [started]

        def handler(text, *_):
            sample, now = _SAMPLE.search(str(text)), time.monotonic()
            if sample is None or int(sample.group(1)) == 0:
                return
            done, total = int(sample.group(1)), int(sample.group(2))
            elapsed = now - started
            left = _REMAINING.search(str(text))
            if not self.estimated and elapsed > 3.0 and done >= min(2, total):
                self._estimate(elapsed * total / done)
            if now - said[0] >= PROGRESS_EVERY:
                said[0] = now
                self.log(
                    f"  {what}: sample {done}/{total}, {elapsed:.0f} s" + (f", {left.group(1)} left" if left else "")
                )

        return handler

    def _estimate(self, per_render: float) -> None:
        self.estimated = True
        total = per_render * self.count
        if total > LONG_RUN:
            self.log(f"note: about {_duration(per_render)} a render here, {_duration(total)} for all {self.count}; "
                     f"faster: {self.faster}")  # fmt: skip


def software_gpu() -> str | None:
    """What draws instead of a GPU (Mesa's llvmpipe, say), or None where a GPU draws or it cannot be told."""
    try:
        import gpu

        renderer = gpu.platform.renderer_get()
    except Exception:  # noqa: BLE001 -- background mode before any render: no GPU context to ask
        renderer = ""
    if any(name in renderer.lower() for name in ("llvmpipe", "softpipe", "swiftshader", "software")):
        return renderer
    if not renderer and sys.platform.startswith("linux"):
        devices = [p for p in ("/dev/dri", "/dev/nvidia0") if os.path.exists(p)]
        return None if devices else "no GPU device in /dev"
    return None


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


@contextlib.contextmanager
def rendering(progress: Progress, what: str, blender_lines: bool = False):
    """One render, its progress said through ``progress``; in the background Blender's own lines are held back
    (unless ``blender_lines``) and only its errors shown afterwards."""
    handler = progress.on_stats(what, time.monotonic())
    bpy.app.handlers.render_stats.append(handler)
    try:
        if blender_lines or not bpy.app.background:
            yield
        else:
            with held_back(progress.log):
                yield
    finally:
        bpy.app.handlers.render_stats.remove(handler)


def quietly(log=print, python_too: bool = False):
    """``held_back`` in the background (where Blender's lines would reach the terminal), nothing in the UI."""
    return held_back(log, python_too) if bpy.app.background else contextlib.nullcontext()


@contextlib.contextmanager
def held_back(log=print, python_too: bool = False):
    """Blender's output (file descriptors 1 and 2) into a temporary file while Python's goes on as before
    (``python_too``: Python's too, where Blender reports through it, as an operator's "Info:" lines)."""
    _flush()
    try:
        kept = [os.dup(1), os.dup(2)]
    except OSError:  # no descriptors to redirect (an embedded interpreter): Blender's lines stay
        yield
        return
    streams = sys.stdout, sys.stderr
    with tempfile.TemporaryFile() as held:
        if not python_too:
            sys.stdout = os.fdopen(os.dup(kept[0]), "w", buffering=1, closefd=True)
            sys.stderr = os.fdopen(os.dup(kept[1]), "w", buffering=1, closefd=True)
        try:
            os.dup2(held.fileno(), 1)
            os.dup2(held.fileno(), 2)
            yield
        finally:
            _flush()
            if not python_too:
                with contextlib.suppress(OSError):
                    sys.stdout.close()
                    sys.stderr.close()
            sys.stdout, sys.stderr = streams
            os.dup2(kept[0], 1)
            os.dup2(kept[1], 2)
            for fd in kept:
                os.close(fd)
            held.seek(0)
            for line in held.read().decode("utf-8", "replace").splitlines():
                if _KEPT.search(line) and not _NOISE.search(line):
                    log(f"blender: {line.strip()}")


def _flush() -> None:
    """Python's streams and C's (Blender prints through stdio's buffers, written out after the block otherwise)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, OSError, ValueError):
            stream.flush()
    with contextlib.suppress(OSError, AttributeError, TypeError):
        import ctypes

        ctypes.CDLL(None).fflush(None)
