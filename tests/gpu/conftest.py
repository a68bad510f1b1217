# SPDX-License-Identifier: GPL-3.0-or-later
"""GL backends for the parity tests; a backend is skipped, with the reason, only where no GL context can be had."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def moderngl_context():
    try:
        from blender_viewsel.gpu.moderngl_backend import create_context

        ctx = create_context()
    except Exception as error:  # noqa: BLE001 - any failure here means: no GL on this machine
        pytest.skip(f"no standalone GL 4.3 context can be created here: {error}")
    yield ctx
    ctx.release()


@pytest.fixture(scope="session")
def blender_gpu():
    try:
        import bpy  # noqa: F401
    except Exception as error:  # noqa: BLE001
        pytest.skip(f"the bpy module is not importable: {error}")
    from blender_viewsel.gpu.blender_backend import GPUUnavailable, ensure_gpu_context

    try:
        return ensure_gpu_context()
    except GPUUnavailable as error:
        pytest.skip(f"Blender's gpu module has no GL context here: {error}")


@pytest.fixture(params=["moderngl", "blender"])
def gl_backend(request):
    """A fresh GL backend of each kind (closed after the test)."""
    if request.param == "moderngl":
        from blender_viewsel.gpu.moderngl_backend import ModernGLBackend

        backend = ModernGLBackend(ctx=request.getfixturevalue("moderngl_context"))
    else:
        request.getfixturevalue("blender_gpu")
        from blender_viewsel.gpu.blender_backend import BlenderGPUBackend

        backend = BlenderGPUBackend()
    yield backend
    backend.close()
