# SPDX-License-Identifier: GPL-3.0-or-later
"""Small OME-Zarr stores and TIFF stacks, written with the field's own libraries (zarr, tifffile), for the tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def ngff_axes(time: bool = False, channel: bool = False, units=("micrometer", "micrometer", "micrometer")):
    """NGFF axes (t, c, z, y, x) with units for z, y, x."""
    axes = [{"name": "t", "type": "time"}] if time else []
    axes += [{"name": "c", "type": "channel"}] if channel else []
    return axes + [{"name": n, "type": "space", "unit": u} for n, u in zip("zyx", units, strict=True)]


def write_ome_zarr(
    path: Path,
    levels: list[np.ndarray],
    *,
    version: str = "0.4",
    scale=(2.0, 0.5, 0.5),
    chunks=(4, 8, 8),
    time: bool = False,
    channel: bool = False,
    units=("micrometer", "micrometer", "micrometer"),
    translation=None,
) -> Path:
    """An OME-Zarr image whose levels are ``levels`` (each [..., z, y, x], finest first; each level twice as coarse in
    space), NGFF 0.4 on Zarr v2 or 0.5 on Zarr v3, every chunk written."""
    import zarr

    fmt = 3 if version == "0.5" else 2
    group = zarr.open_group(str(path), mode="w", zarr_format=fmt)
    datasets = []
    lead = int(time) + int(channel)
    for index, data in enumerate(levels):
        array = group.create_array(
            str(index), shape=data.shape, chunks=(1,) * lead + tuple(chunks), dtype=data.dtype,
            config={"write_empty_chunks": True},
        )  # fmt: skip
        array[...] = data
        factor = 2**index
        transforms = [{"type": "scale", "scale": [1.0] * lead + [s * factor for s in scale]}]
        if translation is not None:
            transforms.append({"type": "translation", "translation": [0.0] * lead + list(translation)})
        datasets.append({"path": str(index), "coordinateTransformations": transforms})
    multiscales = [{"axes": ngff_axes(time, channel, units), "datasets": datasets, "name": path.stem}]
    if fmt == 2:
        multiscales[0]["version"] = version
        group.attrs["multiscales"] = multiscales
    else:
        group.attrs["ome"] = {"version": version, "multiscales": multiscales}
    return path


def pyramid(volume_zyx: np.ndarray, count: int) -> list[np.ndarray]:
    """``count`` levels of a [z, y, x] volume, each a 2x2x2 block mean of the one before (cut to even sizes)."""
    levels = [volume_zyx]
    for _ in range(count - 1):
        z, y, x = (n // 2 * 2 for n in levels[-1].shape)
        top = levels[-1][:z, :y, :x].astype(np.float64)
        levels.append(top.reshape(z // 2, 2, y // 2, 2, x // 2, 2).mean(axis=(1, 3, 5)).astype(volume_zyx.dtype))
    return levels


def write_slices(folder: Path, volume_zyx: np.ndarray, name: str = "slice_{:04d}.tif", start: int = 0) -> list[Path]:
    """One 2D TIFF per z slice of ``volume_zyx``."""
    import tifffile

    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for k, plane in enumerate(volume_zyx):
        files.append(folder / name.format(start + k))
        tifffile.imwrite(files[-1], plane)
    return files
