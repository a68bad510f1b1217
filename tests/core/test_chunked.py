# SPDX-License-Identifier: GPL-3.0-or-later
"""The copy scored at --max-resolution, made box by box as a block mean: its numbers, its memory, every chunked
reader agreeing with the in-memory copy, the scoring it feeds (full grid, full value range), and a cluster run."""

from __future__ import annotations

import sys
import tracemalloc
from pathlib import Path

import nibabel
import nrrd
import numpy as np
import pytest
import tifffile

from blender_viewsel import api
from blender_viewsel.core import chunked
from blender_viewsel.core.formats import common, read_volume
from blender_viewsel.core.options import OptionError
from blender_viewsel.core.volume import VolumeData, downsample

sys.path.insert(0, str(Path(__file__).parent / "formats"))
from stores import write_ome_zarr, write_slices  # noqa: E402

RNG = np.random.default_rng(27)
VOLUME = (RNG.random((23, 17, 30)) * 1000).astype(np.float32)  # [x, y, z], no axis a multiple of the copy's


def test_block_mean_is_the_area_weighted_mean():
    shape = chunked.downsampled_shape(VOLUME.shape, 12)
    assert shape == (9, 7, 12)
    got, extremes = chunked.block_mean(chunked.array_volume(VOLUME.astype(np.float64)), shape, False, None)
    weights = [chunked.axis_weights(n, m).toarray() for n, m in zip(VOLUME.shape, shape, strict=True)]
    for w in weights:  # each coarse voxel a mean: rows sum to 1, each fine voxel given out whole
        np.testing.assert_allclose(w.sum(axis=1), 1.0)
        np.testing.assert_allclose(w.sum(axis=0) * w.shape[1] / w.shape[0], 1.0)
    want = np.einsum("ai,bj,ck,ijk->abc", *weights, VOLUME.astype(np.float64))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert extremes.low == VOLUME.min() and extremes.high == VOLUME.max()


def test_an_integer_factor_is_the_plain_block_mean_whatever_the_boxes():
    data = RNG.random((16, 8, 24))
    want = data.reshape(4, 4, 2, 4, 6, 4).mean(axis=(1, 3, 5))
    whole = chunked.array_volume(data)
    small = chunked.ChunkedVolume(data.shape, data.dtype, (3, 5, 2), lambda b: data[tuple(slice(*r) for r in b)])
    assert len(small.boxes(40)) > 20
    for volume in (whole, small):
        np.testing.assert_allclose(chunked.block_mean(volume, (4, 2, 6), False, None)[0], want, rtol=1e-12)


def test_voxels_without_a_value_are_left_out_or_refused():
    data = VOLUME.astype(np.float64)
    data[:9, :9, :8] = np.nan  # all of coarse voxel [0, 0, 0] (x 0..7.7, y 0..8.5, z 0..7.5), part of its neighbours
    volume = chunked.array_volume(data)
    sums, extremes = chunked.block_mean(volume, (3, 2, 4), True, None)
    assert np.isnan(sums[0, 0, 0]) and np.isfinite(sums.ravel()[1:]).all()
    assert extremes.not_finite == 648
    weights = [chunked.axis_weights(n, m).toarray() for n, m in zip(data.shape, (3, 2, 4), strict=True)]
    finite = np.isfinite(data)
    values = np.einsum("ai,bj,ck,ijk->abc", *weights, np.where(finite, data, 0.0))
    share = np.einsum("ai,bj,ck,ijk->abc", *weights, finite.astype(float))
    with np.errstate(invalid="ignore"):  # coarse voxel [0, 0, 0] has none
        mean = values / share
    np.testing.assert_allclose(sums.ravel()[1:], mean.ravel()[1:], rtol=1e-12)  # the finite voxels' mean
    with pytest.raises(ValueError, match="648"):
        chunked.block_mean(volume, (3, 2, 4), False, lambda count, box: ValueError(count))


def _files(folder: Path) -> dict[str, tuple[Path, dict]]:
    """The same volume in every format read in chunks: (path, read_volume keywords)."""
    zyx = VOLUME.transpose(2, 1, 0)
    np.save(folder / "v.npy", VOLUME)
    VOLUME.ravel(order="F").tofile(folder / "v.raw")
    nrrd.write(str(folder / "v.nrrd"), VOLUME)
    nrrd.write(str(folder / "g.nrrd"), VOLUME, {"encoding": "gzip"})
    nibabel.save(nibabel.Nifti1Image(VOLUME, np.eye(4)), str(folder / "v.nii"))
    nibabel.save(nibabel.Nifti1Image(VOLUME, np.eye(4)), str(folder / "g.nii.gz"))
    tifffile.imwrite(folder / "v.tif", zyx, photometric="minisblack")
    write_slices(folder / "slices", zyx)
    write_ome_zarr(folder / "v.zarr", [zyx], scale=(1.0, 1.0, 1.0), chunks=(7, 5, 6))
    write_ome_zarr(folder / "v3.zarr", [zyx], version="0.5", scale=(1.0, 1.0, 1.0), chunks=(7, 5, 6))
    names = ["v.npy", "v.nrrd", "g.nrrd", "v.nii", "g.nii.gz", "v.tif", "slices", "v.zarr", "v3.zarr"]
    found = {name: (folder / name, {}) for name in names}
    found["v.raw"] = (folder / "v.raw", {"shape": "23,17,30", "dtype": "float32"})
    return found


def test_every_chunked_reader_gives_the_in_memory_copy(tmp_path):
    want = downsample(VolumeData(VOLUME), 12)
    for name, (path, keywords) in _files(tmp_path).items():
        copy = read_volume(path, max_resolution=12, **keywords)
        assert copy.shape == want.shape and copy.full.shape == VOLUME.shape, name
        np.testing.assert_allclose(copy.data, want.data, rtol=1e-6, err_msg=name)
        np.testing.assert_allclose(copy.spacing, want.spacing, err_msg=name)
        np.testing.assert_allclose(copy.origin, want.origin, err_msg=name)
        assert copy.full.extremes == (float(VOLUME.min()), float(VOLUME.max())), name
        assert copy.original().shape == VOLUME.shape and copy.original().spacing == (1.0, 1.0, 1.0)
        assert "(a block mean, read chunk by chunk)" in copy.notes[-1], name


def test_peak_memory_is_the_copy_and_a_few_boxes(tmp_path, monkeypatch):
    big = np.zeros((256, 128, 64), dtype=np.uint16)  # 4 MiB on disk; its float32 copy would be 8 MiB
    big[::3, ::5, ::7] = 4000
    np.save(tmp_path / "big.npy", big)
    big.ravel(order="F").tofile(tmp_path / "big.raw")
    nrrd.write(str(tmp_path / "big.nrrd"), big, {"encoding": "gzip"})
    tifffile.imwrite(tmp_path / "big.tif", big.transpose(2, 1, 0))
    write_ome_zarr(tmp_path / "big.zarr", [big.transpose(2, 1, 0)], chunks=(8, 32, 32))
    monkeypatch.setattr(chunked, "BOX_VOXELS", 1 << 15)  # 64 KiB boxes of uint16
    for name, keywords in [("big.npy", {}), ("big.raw", {"shape": "256,128,64", "dtype": "uint16"}),
                           ("big.nrrd", {}), ("big.tif", {}), ("big.zarr", {})]:  # fmt: skip
        read_volume(tmp_path / name, max_resolution=32, **keywords)  # a first read imports its codecs: not counted
        tracemalloc.start()
        copy = read_volume(tmp_path / name, max_resolution=32, **keywords)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert copy.shape == (32, 16, 8)
        # The copy (4096 voxels: 48 KiB of sums and copies) and a box or two of 32K voxels, not the volume.
        assert peak < 2 << 20, f"{name}: {peak / 2**20:.1f} MiB"


def test_the_refusal_names_the_copy_that_fits(tmp_path, monkeypatch):
    np.save(tmp_path / "v.npy", VOLUME)
    monkeypatch.setattr(common, "available_memory", lambda: 30_000)
    with pytest.raises(OptionError) as info:
        read_volume(tmp_path / "v.npy")
    text = str(info.value)
    assert "too large to read densely" in text and "reads it chunk by chunk into a copy" in text
    assert "--max-resolution 16" in text and "the copy scored plus a few chunks" in text
    with pytest.raises(OptionError, match=r"needs about 0.3 MiB \(the copy plus a few chunks\), 0.0 MiB is free"):
        read_volume(tmp_path / "v.npy", max_resolution=16)
    monkeypatch.undo()
    assert read_volume(tmp_path / "v.npy", max_resolution=16).shape == (12, 9, 16)


def test_nan_voxels_in_a_chunked_read(tmp_path):
    data = VOLUME.copy()
    data[3, 4, 5] = np.nan
    np.save(tmp_path / "nan.npy", data)
    with pytest.raises(
        OptionError, match=r"1 voxels are NaN or Inf \(in the box x 0..22 y 0..16 z 0..29\); --nan-as-zero"
    ):
        read_volume(tmp_path / "nan.npy", max_resolution=12)
    copy = read_volume(tmp_path / "nan.npy", max_resolution=12, nan_as_zero=True)
    assert copy.empty is None and np.isfinite(copy.data).all()


def test_scoring_a_copy_read_in_chunks_is_scoring_the_copy_made_in_memory(tmp_path):
    np.save(tmp_path / "v.npy", VOLUME)
    settings = api.Settings(max_resolution=12, partitions=3)
    from_file = api.evaluate(tmp_path / "v.npy", "tent:0.5", views=32, settings=settings, backend="numpy")
    in_memory = api.evaluate(VolumeData(VOLUME), "tent:0.5", views=32, settings=settings, backend="numpy")
    assert from_file.shape == in_memory.shape == [23, 17, 30]  # the full grid, though it was never held
    assert from_file.scored_shape == in_memory.scored_shape == [9, 7, 12]
    assert from_file.representatives == in_memory.representatives
    np.testing.assert_allclose([v.entropy for v in from_file.views], [v.entropy for v in in_memory.views], atol=1e-5)


def test_on_a_cluster_the_workers_read_their_chunks(tmp_path):
    pytest.importorskip("distributed")
    store = write_ome_zarr(tmp_path / "v.zarr", [VOLUME.transpose(2, 1, 0)], chunks=(7, 5, 6))
    settings = api.Settings(max_resolution=12, partitions=3)
    local = api.evaluate(store, "tent:0.5", views=32, settings=settings, backend="numpy")
    remote = api.evaluate(store, "tent:0.5", views=32, settings=settings, backend="numpy", cluster="local:2")
    assert remote.shape == [23, 17, 30] and remote.representatives == local.representatives
    np.testing.assert_allclose([v.entropy for v in remote.views], [v.entropy for v in local.views], rtol=0, atol=1e-9)
    assert any("read chunk by chunk" in note for note in remote.notes)


def test_progress_is_told_per_box_and_can_stop_the_read(tmp_path, monkeypatch):
    np.save(tmp_path / "v.npy", VOLUME)
    monkeypatch.setattr(chunked, "BOX_VOXELS", 17 * 30 * 2)  # boxes of 2 x slabs of the C-order array: 12
    told = []
    read_volume(tmp_path / "v.npy", max_resolution=12, progress=lambda done, total: told.append((done, total)))
    assert told == [(k, 12) for k in range(1, 13)]

    class Stop(Exception):
        pass

    def stop(done, total):  # what Import Volume's Esc does on its reading thread
        told.append(done)
        raise Stop

    told.clear()
    with pytest.raises(Stop):
        read_volume(tmp_path / "v.npy", max_resolution=12, progress=stop)
    assert told == [1]
