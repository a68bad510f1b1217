# SPDX-License-Identifier: GPL-3.0-or-later
"""View measures of Bordoloi & Shen (2005): entropy, JS distance, likelihood, instability.

The JS matrix is computed over *atoms*: blocks of voxels whose q-masses are
summed per view. With one-voxel atoms it is exact; larger atoms make it
coarser (never larger than the exact value) and much faster. Atoms that hold
no visible mass in any view are dropped first, which changes nothing.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

# Probabilities are clipped up to this before taking logs: x log x stays 0 at 0
# and the error is below 1e-30 * atom count bits.
_FLOOR = 1e-30
_CHUNK = 1 << 14  # atoms per pass: keeps the (V, chunk) temporaries small


def atom_probabilities(masses: np.ndarray, drop_below: float = 1e-9) -> np.ndarray:
    """Normalise per-view atom masses (V, A) into probabilities, dropping atoms that never matter.

    An atom is dropped when its probability is below ``drop_below`` in every
    view; the mass so dropped is bounded by ``drop_below * A`` per view and
    bounds the JS error (each dropped unit of mass changes JS by at most one bit).
    """
    totals = masses.sum(axis=1, keepdims=True)
    probabilities = masses / np.where(totals > 0, totals, 1.0)
    kept = probabilities.max(axis=0) >= drop_below
    return np.ascontiguousarray(probabilities[:, kept])


def entropies(probabilities: np.ndarray) -> np.ndarray:
    """H(p) in bits for each row of a (V, A) probability array."""
    p = np.maximum(probabilities, _FLOOR)
    return -np.einsum("va,va->v", p, np.log2(p))


def js_matrix(probabilities: np.ndarray, threads: int | None = None) -> np.ndarray:
    """JS(i, j) = 2 H((p_i + p_j) / 2) - H(p_i) - H(p_j) in bits, for all pairs of rows.

    Uses H((p+q)/2) = 1 - sum(s log2 s) / 2 with s = p + q, so each pair costs
    one log per atom. Chunks of atoms run on a thread pool (numpy releases the
    GIL); float32 inside, float64 sums.
    """
    views = probabilities.shape[0]
    p = np.maximum(probabilities, _FLOOR).astype(np.float32)
    starts = range(0, p.shape[1], _CHUNK)
    workers = max(1, min(threads or os.cpu_count() or 1, len(starts)))
    with ThreadPoolExecutor(workers) as pool:
        s_log_s = sum(pool.map(lambda start: _pair_s_log_s(p[:, start : start + _CHUNK]), starts))
    h = entropies(probabilities)
    js = 2.0 * (1.0 - s_log_s / 2.0) - h[:, None] - h[None, :]
    js = np.triu(js, 1)
    return np.clip(js + js.T, 0.0, 2.0)


def _pair_s_log_s(block: np.ndarray) -> np.ndarray:
    """Upper triangle of sum(s log2 s), s = p_i + p_j, over one chunk of atoms."""
    views = block.shape[0]
    out = np.zeros((views, views))
    s = np.empty((views - 1, block.shape[1]), dtype=np.float32)
    logs = np.empty_like(s)
    for i in range(views - 1):
        rest, log_rest = s[: views - 1 - i], logs[: views - 1 - i]
        np.add(block[i], block[i + 1 :], out=rest)
        np.log2(rest, out=log_rest)
        log_rest *= rest
        out[i, i + 1 :] = log_rest.sum(axis=1, dtype=np.float64)
    return out


def likelihood(js: np.ndarray, threshold: float) -> np.ndarray:
    """Fraction of all view samples (itself included) within ``threshold`` bits of each view."""
    return (js < threshold).mean(axis=1)


def instability(js: np.ndarray, neighbours: list[np.ndarray]) -> np.ndarray:
    """Largest JS to a neighbour on the view sphere; NaN for a view without neighbours."""
    out = np.full(len(js), np.nan)
    for i, n in enumerate(neighbours):
        if len(n):
            out[i] = js[i, n].max()
    return out


def auto_threshold(js: np.ndarray, quantile: float = 0.1) -> float:
    """A data-relative JS threshold: the ``quantile`` of the distances between distinct views."""
    upper = js[np.triu_indices(len(js), 1)]
    if not len(upper):
        return 0.0
    return float(np.quantile(upper, quantile))
