# SPDX-License-Identifier: GPL-3.0-or-later
"""How much each voxel matters: opacity times the information of its value."""

from __future__ import annotations

import numpy as np

from .errors import ViewselError
from .transfer_function import value_index

DEFAULT_BINS = 256
# 2^16 bins tell every value of 16-bit data apart; the add-on's Bins property stops there too.
MAX_BINS = 1 << 16
DEFAULT_OPACITY_THRESHOLD = 1e-3
IMPORTANCE_MODES = ("multiply", "replace")


def check_bins(bins: int) -> None:
    """Refuse a histogram too coarse to tell values apart, or finer than any value's information needs."""
    if bins < 2:
        raise ViewselError(f"--bins must be at least 2, got {bins}")
    if bins > MAX_BINS:
        raise ViewselError(f"--bins must be at most {MAX_BINS} (2^16, one bin per value of 16-bit data), got {bins}")


def value_information(data: np.ndarray, bins: int = DEFAULT_BINS, empty: np.ndarray | None = None) -> np.ndarray:
    """I_j = -log2(count(bin of x_j) / J) over a ``bins``-bin histogram of all values.

    ``empty`` voxels (no value) stay out of the histogram and get I = 0.
    """
    check_bins(bins)
    valued = data if empty is None else data[~empty]
    if valued.size == 0:
        return np.zeros(data.shape, dtype=np.float32)
    lo, hi = float(np.min(valued)), float(np.max(valued))
    if hi <= lo:
        return np.zeros(data.shape, dtype=np.float32)
    index = value_index(data, lo, hi, bins, bins, np.floor)
    counts = np.bincount(index.ravel() if empty is None else index[~empty], minlength=bins)
    with np.errstate(divide="ignore"):
        information = -np.log2(counts / valued.size)
    information = information.astype(np.float32)[index]
    if empty is not None:
        information[empty] = 0.0
    return information


def noteworthiness(
    opacity: np.ndarray,
    information: np.ndarray,
    importance: np.ndarray | None = None,
    mode: str = "multiply",
) -> np.ndarray:
    """W_j = a_j * I_j, optionally multiplied by or replaced with an importance volume."""
    if mode not in IMPORTANCE_MODES:
        raise ViewselError(f"--importance-mode must be one of {', '.join(IMPORTANCE_MODES)}, got {mode!r}")
    weight = opacity * information
    if importance is not None:
        weight = weight * importance if mode == "multiply" else importance.astype(np.float32, copy=True)
    return weight.astype(np.float32, copy=False)


def inverse_noteworthiness(
    opacity: np.ndarray, weight: np.ndarray, threshold: float = DEFAULT_OPACITY_THRESHOLD
) -> np.ndarray:
    """1 / W_j on the voxels that take part in the sums (opacity >= threshold, W > 0); 0 elsewhere."""
    kept = (opacity >= threshold) & (weight > 0)
    inverse = np.zeros(weight.shape, dtype=np.float32)
    np.divide(1.0, weight, out=inverse, where=kept)
    return inverse
