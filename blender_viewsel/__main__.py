# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m blender_viewsel``."""

import contextlib
import logging
import os
import signal
import sys

from .cli import EXIT_CANCELLED, main

try:
    # The package ended the run quietly on a Ctrl-C while it was imported; from here on main() says
    # "cancelled" and cleans up, and this catches one that comes before its own handler does.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    status = main()
except KeyboardInterrupt:
    with contextlib.suppress(OSError, ValueError):
        print("cancelled", file=sys.stderr)
    status = EXIT_CANCELLED
# NOTE: by now every output is written and closed, clusters and threads shut down: what the interpreter would
# do next is tear down the modules it imported (numba's LLVM among them), 0.1 s of a 1.3 s run on the bench.
# An error raised by main() still takes the ordinary way out, with its traceback.
logging.shutdown()
try:
    sys.stdout.flush()
except (OSError, ValueError):
    status = status or 120  # what Python's own exit gives when its last flush of stdout fails
with contextlib.suppress(OSError, ValueError):
    sys.stderr.flush()
os._exit(status or 0)
