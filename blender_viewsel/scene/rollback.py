# SPDX-License-Identifier: GPL-3.0-or-later
"""A failed run leaves the file as it was: what it made removed, the selection put back (operators and API)."""

import contextlib

import bpy

from .volume import Selection

# What an operator makes, in the order a failed run removes it: objects first, so their data lose their users.
_MADE_KINDS = (
    "objects", "collections", "cameras", "lights", "meshes", "curves", "volumes", "materials", "images",
    "node_groups", "actions", "worlds",
)  # fmt: skip


@contextlib.contextmanager
def kept_on_error(context):
    """On any error in the block, remove the datablocks it made and put the selection and active object back.

    NOTE: for work done in one go: between a modal run's steps the user may make things of their own,
    so a job removes only what it made itself (``Job.cleanup``).
    """
    before = {kind: {block.as_pointer() for block in getattr(bpy.data, kind)} for kind in _MADE_KINDS}
    selection = Selection(getattr(context, "view_layer", None))
    try:
        yield
    except BaseException:
        # NOTE: the selection first, while every object it sees is still there: Blender 4.5 crashes iterating
        # a view layer whose objects were removed a moment ago.
        selection.restore()
        for kind in _MADE_KINDS:
            blocks = getattr(bpy.data, kind)
            for block in [b for b in blocks if b.as_pointer() not in before[kind]]:
                try:
                    blocks.remove(block)
                except Exception as error:  # noqa: BLE001 - putting back must not hide the error being reported
                    print(f"ViewSel: cannot remove {block!r} after a failed run: {error}")
        raise
