# SPDX-License-Identifier: GPL-3.0-or-later
"""Visibility through Blender's own ``gpu`` module: fragment passes that ping-pong between two float targets.

Works on every GPU backend Blender has (OpenGL, Metal, Vulkan). Views that share a sweep axis and sign run
as one batch, side by side in the targets: one draw per slice advances all of them. After each layer of
atom blocks a second pass adds up the layer's tiles into an atom atlas, and after each slice holding sampled
voxels (``samples``, sorted by slice per sweep axis on the host) a third pass copies u at those voxels into a
sample target, so one read-back of each per batch gives every view's summary.

NOTE: no compute-shader path. The brief allows one only where it is shown faster, and no real GPU was at hand
to show it; Blender's Python ``gpu`` module also has no storage buffers or coherent images, so a compute sweep
would need a dispatch per slice just like this pass. The fragment path runs on every Blender GPU backend.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from ..core.backend import ViewSummary, VolumeFields
from ..core.cancel import deferred
from ..core.visibility import block_shape
from . import shaders
from .common import (
    DEFAULT_MEMORY_BUDGET,
    GLBackend,
    VolumeTooLargeForGPU,
    is_software_renderer,
    js_from_partials,
    sample_slices,
    summaries_from_atoms,
    view_parameters,
)

_PREFIX = "__viewsel_gpu_setup"
_CHUNK_VIEWS = 128  # directions grouped per pass of `summaries` (results still stream in order)


class GPUUnavailable(RuntimeError):
    """Blender's ``gpu`` module cannot draw here."""


def _probe() -> None:
    import gpu

    offscreen = gpu.types.GPUOffScreen(4, 4, format="RGBA32F")
    offscreen.free()


def ensure_gpu_context() -> str:
    """Make Blender's ``gpu`` module usable (background mode needs a render first); say how it got there.

    WORKAROUND: in background mode every ``gpu`` call raises "GPU functions for drawing are not available
    in background mode" until a render has set up the GPU context (checked on the bpy 4.5 and 5.x wheels).
    A tiny Workbench render of a temporary scene does it; the datablocks it made are removed again, the
    user's scene is left as it was.
    """
    import bpy

    try:
        _probe()
        return "gpu context ready"
    except Exception as error:
        if not bpy.app.background:
            raise GPUUnavailable(f"Blender's gpu module cannot draw: {error}") from error
    had_render_result = "Render Result" in bpy.data.images
    scene = bpy.data.scenes.new(_PREFIX)
    camera_data = bpy.data.cameras.new(_PREFIX)
    camera = bpy.data.objects.new(_PREFIX, camera_data)
    try:
        scene.collection.objects.link(camera)
        scene.camera = camera
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = scene.render.resolution_y = 4
        scene.render.resolution_percentage = 100
        scene.render.filepath = os.path.join(tempfile.gettempdir(), _PREFIX)
        with deferred():
            bpy.ops.render.render(write_still=False, scene=scene.name)
    except Exception as error:
        raise GPUUnavailable(f"the set-up render for Blender's gpu module failed: {error}") from error
    finally:
        bpy.data.objects.remove(camera)
        bpy.data.cameras.remove(camera_data)
        bpy.data.scenes.remove(scene)
        if not had_render_result and "Render Result" in bpy.data.images:
            bpy.data.images.remove(bpy.data.images["Render Result"])
    try:
        _probe()
    except Exception as error:
        raise GPUUnavailable(f"Blender's gpu module still cannot draw after the set-up render: {error}") from error
    return "gpu context set up by a Workbench render (background mode)"


def _to_numpy(buffer, shape) -> np.ndarray:
    # WORKAROUND: np.asarray of a multi-dimensional gpu Buffer has wrong strides; its flat buffer is right.
    return np.asarray(buffer).ravel(order="K").reshape(shape)


def _float_buffer(array: np.ndarray):
    import gpu

    flat = np.ascontiguousarray(array, dtype=np.float32).ravel()  # Buffer('FLOAT') reads float32 only
    return gpu.types.Buffer("FLOAT", flat.size, flat)


@dataclass(frozen=True, eq=False)
class _Batch:
    """One batch of views that share a sweep axis and sign, laid out on the GPU.

    ``slice_shape`` is a slice's (n1, n2); ``tiles`` the atom blocks per slice; the atom atlas (of
    ``atlas_size``) holds a strip per layer of blocks, ``per_column`` strips to a column. ``params`` is
    the (4, views, 4) table of look-back offsets, exponents, eyes and ratios (``common.ViewParameters``);
    ``samples`` (width, rows, table texture, offsets, order) where the sampled voxels are read.
    """

    axis: int
    reverse: bool
    views: int
    slices: int
    slice_shape: tuple[int, int]
    tiles: tuple[int, int]
    per_column: int
    atlas_size: tuple[int, int]
    params: np.ndarray
    samples: tuple | None = None

    def strip_origin(self, layer: int) -> tuple[int, int]:
        """Where a layer's strip of atom sums starts in the atlas (x, y)."""
        return (layer // self.per_column) * self.views * self.tiles[1], (layer % self.per_column) * self.tiles[0]


class BlenderGPUBackend(GLBackend):
    """Fragment-pass backend on Blender's ``gpu`` module (import bpy/gpu happen inside methods)."""

    name = "blender"

    def __init__(self, max_batch: int = 64, memory_budget: int = DEFAULT_MEMORY_BUDGET):
        self.max_batch = int(max_batch)
        self.memory_budget = int(memory_budget)
        self._shaders: dict[str, object] = {}
        self._volume = None
        self._sample_tables: dict[int, tuple] = {}  # axis -> (table texture, offsets, order), see open
        self.setup_note = None
        self.shape = None

    # -- context and limits ---------------------------------------------------------------------------------------

    def _ready(self) -> None:
        if self.setup_note is None:
            self.setup_note = ensure_gpu_context()

    @property
    def renderer(self) -> str:
        import gpu

        self._ready()
        return f"{gpu.platform.renderer_get()} ({gpu.platform.backend_type_get()})"

    @property
    def is_software(self) -> bool:
        return is_software_renderer(self.renderer)

    @property
    def max_texture_size(self) -> int:
        import gpu

        self._ready()
        return int(gpu.capabilities.max_texture_size_get())

    def _fits(self, shape, block: int | None) -> bool:
        # NOTE: Blender's Python API has no 3D-texture limit query; GL, Metal and Vulkan all guarantee 2048.
        limit = min(2048, self.max_texture_size)
        if max(shape) > limit or 8 * int(np.prod(shape)) > self.memory_budget:
            return False
        # Without a block edge, check with blocks as large as a slice (atoms assumed few: an atom budget).
        edge = max(shape) if block is None else block
        return all(self._batch_layout(shape, edge, axis, 1) is not None for axis in range(3))

    def _batch_layout(self, shape, block: int, axis: int, views: int):
        """(slice shape, tiles, strips per column, atlas width, height) for ``views`` views, None when too big."""
        others = [a for a in range(3) if a != axis]
        n1, n2 = shape[others[0]], shape[others[1]]
        layers, b1, b2 = (block_shape(shape, block)[a] for a in (axis, *others))
        size = self.max_texture_size
        if views * n2 > size or n1 > size or b1 > size:
            return None
        per_column = size // b1
        columns = -(-layers // per_column)
        width, height = columns * views * b2, min(layers, per_column) * b1
        if width > size or 16 * (2 * views * n1 * n2 + width * height) > self.memory_budget:
            return None
        return (n1, n2), (b1, b2), per_column, width, height

    def _sample_layout(self, views: int) -> tuple[int, int] | None:
        """(width, rows) per view of the R32F sample target for ``views`` views, None when it does not fit."""
        # NOTE: as narrow as the texture limit allows: a slice's pass covers its entries' rows across all views,
        # about views * (entries + 2 * width) fragments.
        count, size = self.sample_count, self.max_texture_size
        width = max(1, -(-count // size))
        rows = -(-count // width)
        if views * width > size or 4 * views * width * rows > self.memory_budget // 4:
            return None
        return width, rows

    def _views_per_batch(self, axis: int) -> int:
        count = self.max_batch

        def fits(views):
            layout = self._batch_layout(self.shape, self.block, axis, views)
            return layout is not None and (not self.sample_count or self._sample_layout(views) is not None)

        while count > 1 and not fits(count):
            count //= 2
        return count

    # -- shaders --------------------------------------------------------------------------------------------------

    def _shader(self, name: str):
        # NOTE: built lazily on first use, never at import or register time.
        if name in self._shaders:
            return self._shaders[name]
        import gpu

        info = gpu.types.GPUShaderCreateInfo()
        info.vertex_in(0, "VEC2", "pos")
        info.push_constant("VEC4", "rect")
        info.fragment_out(0, "VEC4", "result")
        if name == "sweep":
            info.sampler(0, "FLOAT_3D", "volume")
            info.sampler(1, "FLOAT_2D", "previous")
            info.sampler(2, "FLOAT_2D", "params")
            for kind, constant in (("IVEC2", "slice_shape"), ("INT", "axis"), ("INT", "slice")):
                info.push_constant(kind, constant)
            info.push_constant("INT", "first")
            info.push_constant("INT", "fresh")
            source = "sweep_fragment.glsl"
        elif name == "sample":
            info.sampler(0, "FLOAT_2D", "state")
            info.sampler(1, "FLOAT_2D", "table")
            for kind, constant in (("IVEC2", "slice_shape"), ("IVEC2", "entry_range")):
                info.push_constant(kind, constant)
            info.push_constant("INT", "width")
            info.push_constant("INT", "table_width")
            source = "sample_fragment.glsl"
        elif name == "reduce":
            info.sampler(0, "FLOAT_2D", "state")
            for kind, constant in (("IVEC2", "slice_shape"), ("IVEC2", "tiles"), ("IVEC2", "origin")):
                info.push_constant(kind, constant)
            info.push_constant("INT", "block")
            source = "reduce_fragment.glsl"
        else:
            info.sampler(0, "FLOAT_2D", "probabilities")
            for constant in ("atoms", "chunks", "chunk", "width", "rows"):
                info.push_constant("INT", constant)
            source = "js_fragment.glsl"
        info.vertex_source(shaders.load("quad_vertex.glsl"))
        info.fragment_source(shaders.load(source))
        shader = gpu.shader.create_from_info(info)
        self._shaders[name] = shader
        return shader

    def _quad(self, shader):
        from gpu_extras.batch import batch_for_shader

        return batch_for_shader(shader, "TRI_STRIP", {"pos": [(0, 0), (1, 0), (0, 1), (1, 1)]})

    @staticmethod
    def _draw(framebuffer, shader, batch, rect=(-1.0, -1.0, 1.0, 1.0)) -> None:
        shader.uniform_float("rect", rect)
        # NOTE: binding sets the viewport to the whole target; viewport_set is broken in 5.0 (takes no arguments).
        with framebuffer.bind():
            batch.draw(shader)

    # -- the interface --------------------------------------------------------------------------------------------

    def open(self, fields: VolumeFields) -> None:
        import gpu

        self._ready()
        self.close_volume()
        packed = self.begin_open(fields)
        x, y, z = self.shape
        self._volume = gpu.types.GPUTexture((z, y, x), format="RG32F", data=_float_buffer(packed))
        count = self.sample_count
        if count:
            # Per axis an RG32F table of the sorted entries: (texel in the slice, exact as a float below 2^24; 1/W).
            weights = packed[..., 1].ravel()[self.samples]
            width = min(count, self.max_texture_size)
            rows = -(-count // width)
            for axis in range(3):
                offsets, texels, order = sample_slices(self.samples, self.shape, axis)
                table = np.zeros((rows * width, 2), dtype=np.float32)
                table[:count, 0] = texels
                table[:count, 1] = weights[order]
                texture = gpu.types.GPUTexture((width, rows), format="RG32F", data=_float_buffer(table))
                self._sample_tables[axis] = (texture, offsets, order)

    def close_volume(self) -> None:
        if self._volume is not None:
            self._volume = None  # GPUTexture has no free(): dropping the last reference frees it
        self._sample_tables = {}

    def close(self) -> None:
        self.close_volume()
        self._shaders = {}

    def visibility(self, direction) -> np.ndarray:
        axis = view_parameters(direction, self.spacing, self.shape).axis
        n1, n2 = (self.shape[a] for a in range(3) if a != axis)
        out = np.empty((self.shape[axis], n1, n2), dtype=np.float32)

        def keep(index, state):
            out[index] = _to_numpy(state.read(), (n1, n2, 4))[:, :, 3]

        self._sweep([direction], on_slice=keep)
        return np.moveaxis(out, 0, axis)

    def summaries(self, directions: Iterable) -> Iterator[ViewSummary]:
        self.require_weights()
        directions = list(directions)
        for start in range(0, len(directions), _CHUNK_VIEWS):
            chunk = directions[start : start + _CHUNK_VIEWS]
            groups: dict[tuple[int, bool], list[int]] = {}
            for index, direction in enumerate(chunk):
                view = view_parameters(direction, self.spacing, self.shape)
                groups.setdefault((view.axis, view.reverse), []).append(index)
            results: list[ViewSummary | None] = [None] * len(chunk)
            for (axis, _), members in groups.items():
                size = self._views_per_batch(axis)
                for first in range(0, len(members), size):
                    batch = members[first : first + size]
                    for index, summary in zip(batch, self._sweep([chunk[i] for i in batch]), strict=True):
                        results[index] = summary
            yield from results

    # -- the sweep ------------------------------------------------------------------------------------------------

    def _sweep(self, directions, on_slice=None) -> list[ViewSummary]:
        """One batch of views sharing axis and sign; summaries, or ``on_slice(index, state)`` per slice."""
        import gpu

        if self._volume is None:
            raise RuntimeError("open() the backend first")
        batch = self._plan_batch(directions, sampled=on_slice is None and self.sample_count > 0)
        passes = None
        try:
            passes = self._passes(batch)
            order = range(batch.slices - 1, -1, -1) if batch.reverse else range(batch.slices)
            for k, s in enumerate(order):
                state = self._step_pass(passes, batch, k, s)
                if on_slice is not None:
                    on_slice(s, state)
                    continue
                if batch.samples is not None:
                    self._sample_pass(passes, batch, s, state)
                following = s - 1 if batch.reverse else s + 1
                if k == batch.slices - 1 or following // self.block != s // self.block:
                    self._reduce_pass(passes, batch, s // self.block, state)
            if on_slice is not None:
                return []
            image, sample_mass = self._read_back(passes, batch)
        finally:
            gpu.shader.unbind()
            passes = None  # GPUTexture has no free(): dropping the references frees them
        return self._summaries_of(image, sample_mass, batch)

    def _plan_batch(self, directions, sampled: bool) -> _Batch:
        """The layout of one batch on the GPU, or raise when it does not fit."""
        params = [view_parameters(d, self.spacing, self.shape) for d in directions]
        axis, reverse = params[0].axis, params[0].reverse
        views = len(directions)
        layout = self._batch_layout(self.shape, self.block, axis, views)
        if layout is None:
            raise VolumeTooLargeForGPU("batch does not fit the GPU", self.max_resolution(self.block))
        slice_shape, tiles, per_column, atlas_w, atlas_h = layout
        samples = None
        if sampled:
            sample_layout = self._sample_layout(views)
            if sample_layout is None:
                raise VolumeTooLargeForGPU("the sampled voxels of a batch do not fit the GPU", 0)
            samples = (*sample_layout, *self._sample_tables[axis])
        table = np.zeros((4, views, 4), dtype=np.float32)
        for v, view in enumerate(params):
            table[0, v] = (*view.floor, *view.weight)
            table[1, v, 0] = view.exponent
            table[2, v] = view.eye
            table[3, v, :2] = view.ratio
        return _Batch(axis, reverse, views, self.shape[axis], slice_shape, tiles, per_column, (atlas_w, atlas_h),
                      table, samples)  # fmt: skip

    def _passes(self, batch: _Batch) -> dict:
        """The batch's targets (two ping-pong states, the atom atlas, the sample target) and its shaders,
        with the uniforms that stay the same over the sweep."""
        import gpu

        (n1, n2), (atlas_w, atlas_h) = batch.slice_shape, batch.atlas_size
        params = gpu.types.GPUTexture((batch.views, 4), format="RGBA32F", data=_float_buffer(batch.params))
        passes = {"params": params}
        passes["states"] = [gpu.types.GPUTexture((batch.views * n2, n1), format="RGBA32F") for _ in range(2)]
        passes["atlas"] = gpu.types.GPUTexture((atlas_w, atlas_h), format="RGBA32F")
        passes["targets"] = [gpu.types.GPUFrameBuffer(color_slots=(t,)) for t in (*passes["states"], passes["atlas"])]
        if batch.samples is not None:
            sample_w, sample_rows, table = batch.samples[:3]
            passes["sampled"] = gpu.types.GPUTexture((batch.views * sample_w, sample_rows), format="R32F")
            passes["targets"].append(gpu.types.GPUFrameBuffer(color_slots=(passes["sampled"],)))
            pick = passes["pick"] = self._shader("sample")
            passes["pick_quad"] = self._quad(pick)
            pick.bind()
            pick.uniform_int("slice_shape", (n1, n2))
            pick.uniform_int("width", sample_w)
            pick.uniform_int("table_width", int(table.width))
        step, reduce = passes["step"], passes["reduce"] = self._shader("sweep"), self._shader("reduce")
        passes["step_quad"], passes["reduce_quad"] = self._quad(step), self._quad(reduce)
        gpu.state.blend_set("NONE")
        gpu.state.depth_test_set("NONE")
        step.bind()
        step.uniform_sampler("volume", self._volume)
        step.uniform_sampler("params", passes["params"])
        step.uniform_int("slice_shape", (n1, n2))
        step.uniform_int("axis", batch.axis)
        reduce.bind()
        reduce.uniform_int("slice_shape", (n1, n2))
        reduce.uniform_int("tiles", batch.tiles)
        reduce.uniform_int("block", self.block)
        return passes

    def _step_pass(self, passes: dict, batch: _Batch, k: int, s: int):
        """Advance every view of the batch to slice ``s`` (the ``k``-th of the sweep); returns the new state."""
        step, states = passes["step"], passes["states"]
        previous = None if k == 0 else (s + 1 if batch.reverse else s - 1)
        step.bind()
        # NOTE: texture slots are global state, shared by the passes: the reduce and sample passes bind
        # their "state" to slot 0, where GL keeps the 3D volume apart from it but Metal and Vulkan do not.
        step.uniform_sampler("volume", self._volume)
        step.uniform_sampler("previous", states[(k + 1) & 1])
        step.uniform_int("slice", s)
        step.uniform_int("first", int(k == 0))
        step.uniform_int("fresh", int(previous is None or previous // self.block != s // self.block))
        self._draw(passes["targets"][k & 1], step, passes["step_quad"])
        return states[k & 1]

    def _sample_pass(self, passes: dict, batch: _Batch, s: int, state) -> None:
        """Copy u at the sampled voxels of slice ``s`` (if it holds any) into the sample target."""
        sample_w, sample_rows, table, offsets, _ = batch.samples
        if offsets[s + 1] <= offsets[s]:
            return
        lo, hi = int(offsets[s]), int(offsets[s + 1])
        r0, r1 = lo // sample_w, (hi - 1) // sample_w + 1
        pick = passes["pick"]
        pick.bind()
        # The step pass has bound "previous" to the table's slot since.
        pick.uniform_sampler("table", table)
        pick.uniform_sampler("state", state)
        pick.uniform_int("entry_range", (lo, hi))
        rect = (-1.0, 2.0 * r0 / sample_rows - 1.0, 1.0, 2.0 * r1 / sample_rows - 1.0)
        self._draw(passes["targets"][3], pick, passes["pick_quad"], rect)

    def _reduce_pass(self, passes: dict, batch: _Batch, layer: int, state) -> None:
        """Add up the finished layer's tiles into its strip of the atom atlas."""
        (b1, b2), (atlas_w, atlas_h) = batch.tiles, batch.atlas_size
        x0, y0 = batch.strip_origin(layer)
        rect = (
            2.0 * x0 / atlas_w - 1.0,
            2.0 * y0 / atlas_h - 1.0,
            2.0 * (x0 + batch.views * b2) / atlas_w - 1.0,
            2.0 * (y0 + b1) / atlas_h - 1.0,
        )
        reduce = passes["reduce"]
        reduce.bind()
        reduce.uniform_sampler("state", state)
        reduce.uniform_int("origin", (x0, y0))
        self._draw(passes["targets"][2], reduce, passes["reduce_quad"], rect)

    def _read_back(self, passes: dict, batch: _Batch) -> tuple[np.ndarray, np.ndarray | None]:
        """The atom atlas, and each view's u at the sampled voxels in ``samples`` order."""
        atlas_w, atlas_h = batch.atlas_size
        image = _to_numpy(passes["atlas"].read(), (atlas_h, atlas_w, 4))
        if batch.samples is None:
            return image, None if self.samples is None else np.zeros((batch.views, 0), dtype=np.float32)
        sample_w, sample_rows, _, _, sample_order = batch.samples
        picked = _to_numpy(passes["sampled"].read(), (sample_rows, batch.views, sample_w))
        picked = picked.transpose(1, 0, 2).reshape(batch.views, -1)[:, : self.sample_count]
        sample_mass = np.empty_like(picked)
        sample_mass[:, sample_order] = picked
        return image, sample_mass

    def _summaries_of(self, image: np.ndarray, sample_mass, batch: _Batch) -> list[ViewSummary]:
        """Each view's summary from the atom atlas: its strips in the original [x, y, z] block order."""
        (b1, b2), views = batch.tiles, batch.views
        layers = block_shape(self.shape, self.block)[batch.axis]
        sums = np.empty((views, layers, b1, b2, 2), dtype=np.float32)
        for layer in range(layers):
            x0, y0 = batch.strip_origin(layer)
            strip = image[y0 : y0 + b1, x0 : x0 + views * b2, :2]
            sums[:, layer] = strip.reshape(b1, views, b2, 2).transpose(1, 0, 2, 3)
        # Block grid in sweep-axis order -> the original [x, y, z] block grid, flattened in C order.
        sums = np.moveaxis(sums, 1, 1 + batch.axis).reshape(views, -1, 2)
        return summaries_from_atoms(sums, self.fields, sample_mass)

    # -- JS matrix ------------------------------------------------------------------------------------------------

    def js_matrix(self, probabilities: np.ndarray) -> np.ndarray:
        """JS(i, j) in bits between the rows of ``probabilities`` (V, A), as ``core.measures.js_matrix``."""
        import gpu

        self._ready()
        p = np.asarray(probabilities, dtype=np.float32)
        count, atoms = p.shape
        size = self.max_texture_size
        width = min(atoms, size)
        rows = -(-atoms // width)
        chunks = max(1, min(-(-atoms // 256), size // count))
        chunk = -(-atoms // chunks)
        if count * rows > size or count > size:
            raise VolumeTooLargeForGPU(f"{count} views x {atoms} atoms do not fit a GPU texture", 0)
        packed = np.zeros((count, rows * width), dtype=np.float32)
        packed[:, :atoms] = p
        owned = []
        try:
            source = gpu.types.GPUTexture((width, count * rows), format="R32F", data=_float_buffer(packed))
            target = gpu.types.GPUTexture((count * chunks, count), format="RGBA32F")
            owned = [source, target]
            framebuffer = gpu.types.GPUFrameBuffer(color_slots=(target,))
            shader = self._shader("js")
            gpu.state.blend_set("NONE")
            shader.bind()
            shader.uniform_sampler("probabilities", source)
            for name, value in (("atoms", atoms), ("chunks", chunks), ("chunk", chunk), ("width", width)):
                shader.uniform_int(name, value)
            shader.uniform_int("rows", rows)
            self._draw(framebuffer, shader, self._quad(shader))
            image = _to_numpy(target.read(), (count, count * chunks, 4))
        finally:
            gpu.shader.unbind()
            owned.clear()  # GPUTexture has no free(): dropping the references frees them
        return js_from_partials(image[:, :, 0].reshape(count, count, chunks))
