# SPDX-License-Identifier: GPL-3.0-or-later
"""blender_viewsel: suggest camera views for volume rendering (Bordoloi & Shen 2005).

Only ``register()`` and ``unregister()`` live here: the add-on's classes (``addon``) and the ``viewsel``
command line. Nothing heavy is imported at module level, so ``python -m blender_viewsel`` and the core's
tests need no bpy, and enabling the add-on is cheap.
"""

import sys as _sys


def _cancelled_at_start(signum, frame):
    """Ctrl-C while ``python -m blender_viewsel`` starts: nothing is done yet, so end as a cancelled run would."""
    import os

    try:
        os.write(2, b"cancelled\n")
    finally:
        os._exit(130)


if _sys.argv[:1] == ["-m"]:  # NOTE: what runpy sets while it imports this package for ``python -m``
    import signal as _signal

    _signal.signal(_signal.SIGINT, _cancelled_at_start)  # ``__main__`` hands Ctrl-C back to the run

from . import addon  # noqa: E402  (after the handler: Ctrl-C while it imports ends as a cancelled run)

__version__ = "0.1.0"

_cli_command = None


def register() -> None:
    global _cli_command
    import bpy

    from .cli import blender_command

    addon.register()  # undoes itself when it fails: Blender does not call unregister() then
    try:
        _cli_command = bpy.utils.register_cli_command("viewsel", blender_command)
    except BaseException:
        addon.unregister()
        raise


def unregister() -> None:
    global _cli_command
    import sys

    import bpy

    if _cli_command is not None:
        bpy.utils.unregister_cli_command(_cli_command)
        _cli_command = None
    addon.unregister()
    kernels = sys.modules.get(f"{__name__}.gpu.numpy_backend")  # only where a run loaded them
    if kernels is not None:
        kernels.finish_loading_kernels()
