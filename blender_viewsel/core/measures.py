# SPDX-License-Identifier: GPL-3.0-or-later
"""View measures of Bordoloi & Shen (2005): entropy, JS distance, likelihood, instability.

The JS matrix is computed over *atoms*: voxels, or blocks of voxels whose
q-masses are summed per view when the voxels are too many. With one-voxel
atoms it is exact; blocks are much faster, and ``corrected_block_js`` adds
back, from a lattice of sampled blocks, what merging lost. Atoms that hold no
visible mass in any view are dropped first, which changes nothing.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .progress import relay, run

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
    p = np.maximum(probabilities, _FLOOR, dtype=np.float64)
    return -np.einsum("va,va->v", p, np.log2(p))


def js_matrix(probabilities: np.ndarray, threads: int | None = None) -> np.ndarray:
    """JS(i, j) = 2 H((p_i + p_j) / 2) - H(p_i) - H(p_j) in bits, for all pairs of rows (see ``js_matrix_steps``)."""
    return run(js_matrix_steps(probabilities, threads))


def js_matrix_steps(probabilities: np.ndarray, threads: int | None = None):
    """``js_matrix`` as a generator that yields the share of atoms done and returns the matrix.

    In general the sum over atoms of f(x, y) = x log2(2x / (x + y)) + y log2(2y / (x + y)),
    which is JS for normalised rows and a partial sum of it for a subset of
    atoms. Each pair costs one log per atom (the s log2 s of s = x + y);
    chunks of atoms run on a thread pool (numpy releases the GIL); float32
    inside, float64 sums.
    """
    p = np.maximum(probabilities, _FLOOR).astype(np.float32)
    starts = list(range(0, p.shape[1], _CHUNK))
    workers = max(1, min(threads or os.cpu_count() or 1, len(starts)))
    parts = []
    with ThreadPoolExecutor(workers) as pool:
        # One chunk per worker between yields: stopping the generator waits for those alone.
        for first in range(0, len(starts), workers):
            # NOTE: each chunk is copied to be contiguous: its rows would otherwise lie a whole row of p apart.
            chunk = starts[first : first + workers]
            parts += pool.map(lambda start: _pair_terms(np.ascontiguousarray(p[:, start : start + _CHUNK])), chunk)
            yield min(1.0, (first + workers) / len(starts))
    s_log_s = sum(part[0] for part in parts)
    mass_plus_x_log_x = sum(part[1] for part in parts)
    js = mass_plus_x_log_x[:, None] + mass_plus_x_log_x[None, :] - s_log_s
    js = np.triu(js, 1)
    return np.clip(js + js.T, 0.0, 2.0)


def _pair_terms(block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Over one chunk of atoms: the upper triangle of sum(s log2 s), s = p_i + p_j, and sum(p + p log2 p) per row."""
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
    wide = block.astype(np.float64)
    return out, wide.sum(axis=1) + np.einsum("va,va->v", wide, np.log2(wide))


def as_steps(js):
    """A plain ``js(p) -> matrix`` (a GPU backend's) in the form of ``js_matrix_steps``: it yields nothing."""

    def steps(probabilities):
        return js(probabilities)
        yield  # NOTE: unreachable; it makes this function a generator

    return steps


def corrected_block_js(
    blocks: np.ndarray,
    sample_voxels: np.ndarray,
    sample_blocks: np.ndarray,
    sampled_fraction: float,
    js=js_matrix_steps,
):
    """JS over voxel blocks, plus an estimate of what merging voxels into blocks lost.

    Merging voxels only lowers JS; the loss is a sum over blocks of
    (sum over the block's voxels of f) - (f of the block). It is measured
    exactly on a regular lattice of sampled blocks, whose voxels the backend
    reports one by one, and scaled up by the lattice's share of the blocks.
    The loss varies smoothly across the volume, so a systematic sample of
    1/8 to 1/64 of the blocks estimates it well (``make bench`` measures it).
    All inputs are (V, n) masses already divided by each view's total. A
    generator like ``js_matrix_steps`` (``js`` is one such): it yields the
    share done and returns the matrix.
    """
    parts = [blocks] + ([sample_voxels, sample_blocks] if sample_voxels.shape[1] else [])
    total = sum(part.shape[1] for part in parts)
    done, matrices = 0.0, []
    for part in parts:
        share = part.shape[1] / total
        matrices.append((yield from relay(js(part), lambda f, done=done, share=share: done + share * f)))
        done += share
    estimate = matrices[0]
    if len(matrices) == 3:
        estimate = estimate + (matrices[1] - matrices[2]) / sampled_fraction
    np.fill_diagonal(estimate, 0.0)
    return np.clip(estimate, 0.0, 2.0)


def likelihood(js: np.ndarray, threshold: float) -> np.ndarray:
    """Fraction of all view samples (itself included) within ``threshold`` bits of each view."""
    return (js <= threshold).mean(axis=1)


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
