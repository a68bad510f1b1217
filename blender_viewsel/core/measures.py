# SPDX-License-Identifier: GPL-3.0-or-later
"""View measures of Bordoloi & Shen (2005): entropy, JS distance, likelihood, instability.

The JS matrix is computed over *atoms*: voxels, or blocks of voxels whose
q-masses are summed per view when the voxels are too many. With one-voxel
atoms it is exact; blocks are much faster, and ``corrected_block_js`` adds
back, from a lattice of sampled blocks, what merging lost, and says how
exact that is. Atoms that hold no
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
# Most atoms per pass: the (V, chunk) float32 temporaries stay in a core's L2 cache (at 16384 they were
# 8 MiB, and the pair loop ran at half the speed).
_CHUNK = 1 << 10
# Fewest chunks: a chunk's sums are float32, whose rounding grows with the share of the mass in one chunk.
_MIN_CHUNKS = 16
UNSEEN = 1e-10  # a view's mass in a chunk below which it sits out the chunk's pair loop
_VIEW_BLOCK = 16  # views per side of the blocks of pairs that one numpy call covers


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
    chunks of atoms run on a thread pool (numpy releases the GIL). The sums
    are float32 within a chunk and float64 over chunks: JS within a few 1e-6
    bits.
    """
    p = probabilities
    size = chunk_size(p.shape[1])
    starts = list(range(0, p.shape[1], size))
    workers = max(1, min(threads or os.cpu_count() or 1, len(starts)))
    parts = []
    with ThreadPoolExecutor(workers) as pool:
        # One chunk per worker between yields: stopping the generator waits for those alone.
        for first in range(0, len(starts), workers):
            # NOTE: each chunk is copied, floored and float32, to be contiguous: its rows would otherwise lie
            # a whole row of p apart. The copy is the chunk's only: p itself is never copied whole.
            chunk = starts[first : first + workers]
            parts += pool.map(lambda start: _pair_terms(_floored(p[:, start : start + size])), chunk)
            yield min(1.0, (first + workers) / len(starts))
    return js_from_sums(sum(part[0] for part in parts), sum(part[1] for part in parts))


def chunk_size(atoms: int) -> int:
    """Atoms per chunk of the pair loop (``_CHUNK``, fewer where there would be under ``_MIN_CHUNKS``)."""
    return max(64, min(_CHUNK, -(-atoms // _MIN_CHUNKS)))


def js_from_sums(s_log_s: np.ndarray, mass_plus_x_log_x: np.ndarray) -> np.ndarray:
    """The JS matrix from sum(s log2 s) over the atoms, s = p_i + p_j (upper triangle read), and sum(p + p log2 p)."""
    js = mass_plus_x_log_x[:, None] + mass_plus_x_log_x[None, :] - s_log_s
    js = np.triu(js, 1)
    return np.clip(js + js.T, 0.0, 2.0)


def _floored(part: np.ndarray) -> np.ndarray:
    out = np.empty(part.shape, dtype=np.float32)
    return np.maximum(part, _FLOOR, out=out, casting="unsafe")


def _pair_terms(block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Over one chunk of atoms: sum(s log2 s), s = p_i + p_j (upper triangle), and sum(p + p log2 p) per row.

    Views with next to no mass in the chunk (below ``UNSEEN``) are left out of the pair loop: for them s log2 s
    is the other view's p log2 p (the JS error is below ``UNSEEN`` * log2(atoms / UNSEEN) a chunk). Where
    atoms are stored by place (``atoms.TILE``), a chunk that few views see costs the pairs of those few.
    """
    mass = block.sum(axis=1, dtype=np.float64)
    x_log_x = np.einsum("va,va->v", block, np.log2(block)).astype(np.float64)  # float32 sums, as the pairs'
    seen = np.flatnonzero(mass > UNSEEN)
    out = x_log_x[:, None] + x_log_x[None, :]
    if len(seen) > 1:
        out[np.ix_(seen, seen)] = _seen_pairs(block[seen] if len(seen) < len(block) else block)
    return out, mass + x_log_x


def _seen_pairs(block: np.ndarray) -> np.ndarray:
    """sum(s log2 s), s = p_i + p_j, for i < j (upper triangle; the rest is not to be read).

    In blocks of ``_VIEW_BLOCK`` x ``_VIEW_BLOCK`` pairs: each numpy call covers a block of pairs over the chunk
    (about 1 MiB), which threads share well; blocks on the diagonal do their lower half too.
    """
    views = block.shape[0]
    out = np.zeros((views, views))
    s = np.empty((_VIEW_BLOCK, _VIEW_BLOCK, block.shape[1]), dtype=np.float32)
    logs = np.empty_like(s)
    for i in range(0, views, _VIEW_BLOCK):
        rows = block[i : i + _VIEW_BLOCK, None, :]
        for j in range(i, views, _VIEW_BLOCK):
            cols = block[None, j : j + _VIEW_BLOCK, :]
            pair, log_pair = s[: rows.shape[0], : cols.shape[1]], logs[: rows.shape[0], : cols.shape[1]]
            np.add(rows, cols, out=pair)
            np.log2(pair, out=log_pair)
            out[i : i + _VIEW_BLOCK, j : j + _VIEW_BLOCK] = np.einsum("ija,ija->ij", pair, log_pair)
    return out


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
    voxel_groups: np.ndarray,
    block_groups: np.ndarray,
    js=js_matrix_steps,
):
    """JS over voxel blocks, plus an estimate of what merging voxels into blocks lost; and its standard error.

    Merging voxels only lowers JS; the loss is a sum over blocks of (sum over the block's voxels of f)
    - (f of the block). It is measured exactly on a lattice of sampled blocks, whose voxels the backend
    reports one by one, and scaled up by a ratio estimator: the sampled blocks' loss over their share of
    the two views' mass (the loss follows the visible mass, which a lattice may over- or under-sample).
    The lattice is cut into groups (``voxel_groups`` per sampled voxel, ``block_groups`` per sampled
    block, 0..K-1): the spread of their estimates gives the standard error (random-group method).

    All inputs are (V, n) masses already divided by each view's total. A generator like
    ``js_matrix_steps`` (``js`` is one such): it yields the share done and returns (matrix, error), the
    error the largest standard error over the pairs, in bits.
    """
    groups = int(block_groups.max()) + 1 if len(block_groups) else 0
    parts = [blocks]
    for k in range(groups):
        parts += [_columns_of(sample_voxels, voxel_groups, k), _columns_of(sample_blocks, block_groups, k)]
    total = sum(part.shape[1] for part in parts)
    done, matrices = 0.0, []
    for part in parts:
        share = part.shape[1] / total
        matrices.append((yield from relay(js(part), lambda f, done=done, share=share: done + share * f)))
        done += share
    if groups == 0:
        return matrices[0], 0.0
    losses = np.stack(matrices[1::2]) - np.stack(matrices[2::2])
    # Each group's share of a pair's mass: the mean of the two views' shares of it.
    shares = np.stack(
        [_columns_of(sample_blocks, block_groups, k).sum(axis=1, dtype=np.float64) for k in range(groups)]
    )
    shares = (shares[:, :, None] + shares[:, None, :]) / 2
    loss, share = losses.sum(axis=0), shares.sum(axis=0)
    ratio = np.divide(loss, share, out=np.zeros_like(loss), where=share > 0)
    spread = ((losses - ratio * shares) ** 2).sum(axis=0) * groups / max(1, groups - 1)
    error = np.sqrt(np.divide(spread, share**2, out=np.zeros_like(spread), where=share > 0))
    estimate = matrices[0] + ratio
    np.fill_diagonal(estimate, 0.0)
    return np.clip(estimate, 0.0, 2.0), float(error.max())


def _columns_of(masses: np.ndarray, groups: np.ndarray, group: int) -> np.ndarray:
    """The columns of ``masses`` in ``group``: a view when ``groups`` is sorted (no copy), else a copy."""
    if len(groups) < 2 or np.all(groups[1:] >= groups[:-1]):
        lo, hi = np.searchsorted(groups, [group, group + 1])
        return masses[:, lo:hi]
    return masses[:, groups == group]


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
