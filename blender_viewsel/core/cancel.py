# SPDX-License-Identifier: GPL-3.0-or-later
"""Ctrl-C through code that must not be interrupted half-way: importing bpy, a render, a save.

Blender's C code runs Python (the render engine, its start-up scripts) and prints and drops an exception
raised there: a KeyboardInterrupt raised inside a Cycles render is swallowed, and one raised inside
importing bpy can crash the process. Inside ``deferred()`` a SIGINT is only noted; the KeyboardInterrupt
comes when the block ends, so the run cancels the ordinary way (``cancelled``, exit 130, nothing half
written). No bpy here: the core and the scene code share it.
"""

from __future__ import annotations

import contextlib
import signal
import threading


@contextlib.contextmanager
def deferred():
    """Run the block with Ctrl-C held back: a SIGINT during it raises KeyboardInterrupt when it ends.

    NOTE: a render in progress finishes first (Blender's own break flag cannot be set from Python).
    Outside the main thread (where signals cannot be handled) the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: noted.append(number))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if noted and previous is not signal.SIG_IGN:
        raise KeyboardInterrupt
