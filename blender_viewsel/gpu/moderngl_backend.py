# SPDX-License-Identifier: GPL-3.0-or-later
"""Visibility on a standalone GL 4.3 context (EGL first): for GPU servers and scripts without Blender's ``gpu``.

One compute dispatch per batch of views: a work group per view walks all of its slices, keeping two
ping-pong slices and this layer's per-texel sums in storage buffers, and writes per-atom (u, u log2 u)
sums and u at the sampled voxels (``samples``; sorted by slice per sweep axis on the host, so that each slice
looks up its own few). Only those (or, for ``visibility``, the volume) come back.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Iterable, Iterator

import numpy as np

from ..core.backend import ViewSummary, VolumeFields
from ..core.visibility import block_shape
from . import shaders
from .common import (
    DEFAULT_MEMORY_BUDGET,
    GLBackend,
    atom_count,
    is_software_renderer,
    js_from_partials,
    sample_slices,
    slice_texels,
    summaries_from_atoms,
    view_parameters,
)

_NVX_CURRENT_AVAILABLE = 0x9049  # GL_GPU_MEMORY_INFO_CURRENT_AVAILABLE_VIDMEM_NVX, in KiB
_ATI_TEXTURE_FREE = 0x87FC  # GL_TEXTURE_FREE_MEMORY_ATI, 4 ints, the first in KiB


def create_context():
    """A standalone GL 4.3 context: headless EGL, else whatever moderngl's default standalone gives."""
    import moderngl

    try:
        return moderngl.create_standalone_context(backend="egl", require=430)
    except Exception:  # noqa: BLE001 - any failure of EGL means: try the default window-system binding
        return moderngl.create_standalone_context(require=430)


class ModernGLBackend(GLBackend):
    """GL compute backend on its own context; ``ctx`` may be shared, else one is created on first use."""

    name = "moderngl"

    def __init__(self, ctx=None, local_size: int | None = None, max_batch: int = 128, memory_budget: int | None = None):
        self._ctx = ctx
        self._own_ctx = ctx is None
        self._local_size = local_size
        self.max_batch = int(max_batch)
        self._memory_budget = memory_budget
        self._programs: dict[str, object] = {}
        self._volume = None
        self._sample_buffers = None  # (offsets, entries) storage buffers of the sampled voxels, all three axes
        self.shape = None

    # -- context and limits ---------------------------------------------------------------------------------------

    @property
    def ctx(self):
        if self._ctx is None:
            self._ctx = create_context()
        return self._ctx

    @property
    def renderer(self) -> str:
        return str(self.ctx.info.get("GL_RENDERER", "unknown"))

    @property
    def is_software(self) -> bool:
        return is_software_renderer(self.renderer)

    @property
    def local_size(self) -> int:
        """Invocations per work group (one work group per view)."""
        if self._local_size is None:
            # NOTE: 256 measured fastest on llvmpipe (64: 14.6, 256: 12.9, 1024: 17.2 ms/view at 64^3); a real GPU
            # wants every lane of an SM busy with one view, and GL 4.3 guarantees 1024.
            self._local_size = 256 if self.is_software else 1024
        return int(self._local_size)

    @property
    def max_3d_texture_size(self) -> int:
        return int(self.ctx.info["GL_MAX_3D_TEXTURE_SIZE"])

    @property
    def max_buffer_size(self) -> int:
        return int(self.ctx.info["GL_MAX_SHADER_STORAGE_BLOCK_SIZE"])

    def memory_budget(self) -> int:
        """Bytes this backend may allocate: half the free video memory where the driver tells, else a default."""
        if self._memory_budget is None:
            free = _free_video_memory(self.ctx)
            self._memory_budget = free // 2 if free else DEFAULT_MEMORY_BUDGET
        return self._memory_budget

    def _fits(self, shape, block: int | None) -> bool:
        texels = int(np.prod(shape))
        atoms_fit = block is None or 8 * atom_count(shape, block) <= self.max_buffer_size
        return (
            max(shape) <= self.max_3d_texture_size
            and 8 * texels <= self.memory_budget()
            and 16 * slice_texels(shape) <= self.max_buffer_size
            and atoms_fit
        )

    # -- programs -------------------------------------------------------------------------------------------------

    def _program(self, name: str, defines: dict[str, int]):
        # NOTE: built on first use, never at import or register time.
        if name not in self._programs:
            header = "#version 430\n" + "".join(f"#define {k} {v}\n" for k, v in defines.items())
            self._programs[name] = self.ctx.compute_shader(header + shaders.load(name))
        return self._programs[name]

    # -- the interface --------------------------------------------------------------------------------------------

    def open(self, fields: VolumeFields) -> None:
        import moderngl

        self.close_volume()
        packed = self.begin_open(fields)
        x, y, z = self.shape
        # numpy [x, y, z] in C order is GL (width, height, depth) = (z, y, x).
        self._volume = self.ctx.texture3d((z, y, x), 2, np.ascontiguousarray(packed).tobytes(), dtype="f4")
        self._volume.filter = (moderngl.NEAREST, moderngl.NEAREST)  # complete without mipmaps; texelFetch only
        self._volume.repeat_x = self._volume.repeat_y = self._volume.repeat_z = False
        if self.sample_count:
            # Per axis a: offsets[a] (slice -> first entry, count + 1 ints, absolute) and entries[a] (texel in the
            # slice, index in samples), the axes one after the other.
            offsets, entries = [], []
            for axis in range(3):
                starts, texels, order = sample_slices(self.samples, self.shape, axis)
                offsets.append(starts + axis * self.sample_count)
                entries.append(np.stack([texels, order.astype(np.int32)], axis=1))
            self._sample_buffers = (
                self.ctx.buffer(np.concatenate(offsets).astype("<i4").tobytes()),
                self.ctx.buffer(np.concatenate(entries).astype("<i4").tobytes()),
            )

    def close_volume(self) -> None:
        if self._volume is not None:
            self._volume.release()
            self._volume = None
        for buffer in self._sample_buffers or ():
            buffer.release()
        self._sample_buffers = None

    def close(self) -> None:
        self.close_volume()
        for program in self._programs.values():
            program.release()
        self._programs = {}
        if self._own_ctx and self._ctx is not None:
            self._ctx.release()
            self._ctx = None

    def visibility(self, direction) -> np.ndarray:
        (out,) = self._run([direction], mode=1)
        return out.reshape(self.shape)

    def summaries(self, directions: Iterable) -> Iterator[ViewSummary]:
        self.require_weights()
        directions = list(directions)
        batch = self._batch_size(mode=0)
        atoms = atom_count(self.shape, self.block)
        samples = self.samples is not None
        for start in range(0, len(directions), batch):
            out = self._run(directions[start : start + batch], mode=0)
            sums = out[:, : 2 * atoms].reshape(len(out), atoms, 2)
            yield from summaries_from_atoms(sums, self.fields, out[:, 2 * atoms :] if samples else None)

    # -- the sweep ------------------------------------------------------------------------------------------------

    def _out_floats(self, mode: int) -> int:
        if mode == 1:
            return int(np.prod(self.shape))
        return 2 * atom_count(self.shape, self.block) + self.sample_count

    def _batch_size(self, mode: int) -> int:
        stride = slice_texels(self.shape)
        per_view = {"state": 8 * stride, "layer": 8 * stride, "out": 4 * self._out_floats(mode)}
        batch = min(self.max_batch, *(self.max_buffer_size // b for b in per_view.values()))
        # NOTE: at most ~2^30 voxel steps per dispatch, so that one dispatch stays well under a display
        # driver's watchdog (about 2 s on Windows) even on a small GPU.
        batch = min(batch, max(1, (1 << 30) // int(np.prod(self.shape))))
        batch = min(batch, max(1, (self.memory_budget() - 8 * int(np.prod(self.shape))) // sum(per_view.values())))
        return max(1, batch)

    def _run(self, directions, mode: int) -> np.ndarray:
        """Sweep a batch of views in one dispatch; returns (views, out floats) float32."""
        if self._volume is None:
            raise RuntimeError("open() the backend first")
        views = np.zeros(
            len(directions), dtype=[("i", "<i4", 4), ("f", "<f4", 4), ("eye", "<f4", 4), ("ratio", "<f4", 4)]
        )
        for row, direction in zip(views, directions, strict=True):
            view = view_parameters(direction, self.spacing, self.shape)
            row["i"] = (view.axis, int(view.reverse), *view.floor)
            row["f"] = (*view.weight, view.exponent, 0.0)
            row["eye"] = view.eye
            row["ratio"] = (*view.ratio, 0.0, 0.0)
        stride = slice_texels(self.shape)
        out_floats = self._out_floats(mode)
        program = self._program("sweep_compute.glsl", {"LOCAL_SIZE": self.local_size})
        program["shape"] = self.shape
        program["blocks"] = block_shape(self.shape, self.block)
        program["block"] = self.block
        program["mode"] = mode
        program["slice_stride"] = stride
        program["out_stride"] = out_floats
        program["sample_out"] = 2 * atom_count(self.shape, self.block)
        program["sampled"] = int(mode == 0 and self._sample_buffers is not None)
        program["volume"] = 0
        count = len(directions)
        buffers = []
        try:
            buffers = [
                self.ctx.buffer(views.tobytes()),
                self.ctx.buffer(reserve=8 * stride * count),
                self.ctx.buffer(reserve=8 * stride * count),
                self.ctx.buffer(reserve=4 * out_floats * count),
            ]
            for binding, buffer in enumerate(buffers):
                buffer.bind_to_storage_buffer(binding)
            if self._sample_buffers is not None:
                for binding, buffer in enumerate(self._sample_buffers, start=4):
                    buffer.bind_to_storage_buffer(binding)
            self._volume.use(location=0)
            program.run(count, 1, 1)
            return np.frombuffer(buffers[3].read(), dtype=np.float32).reshape(count, out_floats)
        finally:
            for buffer in buffers:
                buffer.release()

    # -- JS matrix ------------------------------------------------------------------------------------------------

    def js_matrix(self, probabilities: np.ndarray, chunk: int = 256) -> np.ndarray:
        """JS(i, j) in bits between the rows of ``probabilities`` (V, A), as ``core.measures.js_matrix``."""
        p = np.ascontiguousarray(probabilities, dtype=np.float32)
        count, atoms = p.shape
        chunks = -(-atoms // chunk)
        program = self._program("js_compute.glsl", {"CHUNK": chunk})
        program["views"] = count
        program["atoms"] = atoms
        program["chunks"] = chunks
        buffers = []
        try:
            buffers = [self.ctx.buffer(p.tobytes()), self.ctx.buffer(reserve=4 * count * count * chunks)]
            buffers[1].clear()  # the lower triangle is never written
            for binding, buffer in enumerate(buffers):
                buffer.bind_to_storage_buffer(binding)
            program.run(-(-chunks // 64), count, count)
            partials = np.frombuffer(buffers[1].read(), dtype=np.float32).reshape(count, count, chunks)
        finally:
            for buffer in buffers:
                buffer.release()
        return js_from_partials(partials)


def _free_video_memory(ctx) -> int:
    """Free video memory in bytes from the NVX / ATI queries, or 0 when the driver offers neither."""
    extensions = ctx.extensions
    query = _NVX_CURRENT_AVAILABLE if "GL_NVX_gpu_memory_info" in extensions else None
    if query is None and "GL_ATI_meminfo" in extensions:
        query = _ATI_TEXTURE_FREE
    if query is None:
        return 0
    try:
        # NOTE: moderngl has no raw glGetIntegerv; the context is current on this thread, so libGL's entry works.
        name = ctypes.util.find_library("OpenGL") or ctypes.util.find_library("GL")
        get = ctypes.CDLL(name).glGetIntegerv
        values = (ctypes.c_int * 4)()
        get(ctypes.c_uint(query), values)
        return max(0, int(values[0])) * 1024
    except Exception:  # noqa: BLE001 - a missing entry point only costs the default budget
        return 0
