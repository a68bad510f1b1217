# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m blender_viewsel``."""

import contextlib
import logging
import os
import signal
import sys

from .cli import EXIT_BAD_INPUT, EXIT_CANCELLED, main


class _Messages:
    """stderr for a run: a message that cannot be written (``2>/dev/full``) is dropped, and the run goes on
    to write its outputs and give its exit code."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text: str) -> int:
        with contextlib.suppress(OSError, ValueError):
            return self._stream.write(text)
        return len(text)

    def flush(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._stream.flush()

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _closed(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return True
    return False


stdout_closed = _closed(1)  # ``>&-``: the table is lost, so the run cannot end with 0
if sys.stderr is not None:
    sys.stderr = _Messages(sys.stderr)
interrupted = []


def _interrupt(number, frame):
    interrupted.append(number)
    raise KeyboardInterrupt


try:
    # The package ended the run quietly on a Ctrl-C while it was imported; from here on main() says
    # "cancelled" and cleans up. NOTE: a KeyboardInterrupt inside a C extension's import comes out as
    # another error (numpy 1.26: an ImportError): the run was cancelled all the same.
    signal.signal(signal.SIGINT, _interrupt)
    status = main()
except BaseException:
    if not interrupted:
        raise
    status = None
if interrupted and status != EXIT_CANCELLED:
    print("cancelled", file=sys.stderr)
    status = EXIT_CANCELLED
if stdout_closed and not status:
    print("error: cannot write to standard output (it is closed)", file=sys.stderr)
    status = EXIT_BAD_INPUT
# NOTE: by now every output is written and closed, clusters and threads shut down: what the interpreter would
# do next is tear down the modules it imported (numba's LLVM among them), 0.1 s of a 1.3 s run on the bench.
# An error raised by main() still takes the ordinary way out, with its traceback.
logging.shutdown()
try:
    sys.stdout.flush()
except (OSError, ValueError):
    status = status or 120  # what Python's own exit gives when its last flush of stdout fails
sys.stderr.flush()
os._exit(status or 0)
