# SPDX-License-Identifier: GPL-3.0-or-later
"""The numpy backend's sweep and JS pair loop fused into compiled kernels (numba), where numba is installed.

``numpy_backend`` runs these when numba imports, and its own numpy passes otherwise; the two agree within a
few 1e-6 (``tests/gpu/test_cpu_kernels.py``). A kernel does in one pass over a slice what numpy does in ten:
the bilinear look-back, the transmittance, u = v / W and its sums, the masses of the atoms asked for and the
sampled voxels. The views of a batch are dealt out to Python threads, one run per core (the kernels release
the GIL), each sweeping its views slice by slice so that a slice of the fields is read once per core; the JS
pair loop deals out chunks of atoms the same way. Python threads rather than numba's own pool: two runs at
once (a Dask worker's tasks, a second script thread) are then safe.

A perspective view (a camera at a finite distance) runs on its own kernel over the same padded fields and the
same frame of ones, sharing the orthographic sweep's arithmetic and its tally of samples and atoms: each voxel
looks back by its own offset and lets through its own step length, in the same one pass a slice. A view is
one run, so its rows are split between two cores (``_row_parts``), and it can sum only the voxels inside a
camera's frame.

log2 and exp2 are computed here from the float's bits, so that the loops stay SIMD (LLVM has no vector libm
to call): within 2e-7 relative, against float32 rounding of 6e-8.

The kernels compile on first use (about 2 s here) and are cached (numba's ``cache=True``) in ``CACHE_FOLDER``,
never beside this file: inside Blender the extension's user folder (``bpy.utils.extension_path_user``, which
an uninstall removes; the extension's own folder may be read-only and is emptied by an upgrade), elsewhere
``NUMBA_CACHE_DIR`` or the user's cache folder. A later process loads them, with numba itself, in about 0.4 s.
Where no cache folder can be written, importing this module raises OSError (``numpy_backend`` then runs
numpy's passes and the Result says why).
"""

from __future__ import annotations

import functools
import math
import os
import tempfile
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from llvmlite import ir
from numba.core import caching, types
from numba.extending import intrinsic

from ..core import measures

# NOTE: no nnan/ninf: -inf (the log of a fully opaque voxel's transmittance) must stay -inf through max().
_FASTMATH = {"reassoc", "contract", "nsz", "arcp"}
# Visibility below this is set to 0: behind opaque matter it would otherwise sink through the float32
# subnormals, on which arithmetic is some 50 times slower (as numpy's FLUSH).
_FLUSH_BELOW = np.float32(1e-30)
VERSION = f"numba {numba.__version__}"


def _cache_folder() -> str:
    """Where numba caches the kernels (see the module's docstring); OSError where it cannot be written."""
    package = __package__.rpartition(".")[0]  # the add-on: bl_ext.REPOSITORY.blender_viewsel inside Blender
    folder = ""
    if package.startswith("bl_ext."):
        import bpy

        # NOTE: create=False: where it cannot create the folder Blender prints a traceback and returns "";
        # makedirs says why in one line instead.
        folder = bpy.utils.extension_path_user(package, path="numba")
    if not folder:
        from numba.misc.appdirs import AppDirs

        user_cache = os.path.join(AppDirs("blender_viewsel", appauthor=False).user_cache_dir, "numba")
        folder = os.environ.get("NUMBA_CACHE_DIR") or user_cache
    try:
        os.makedirs(folder, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as error:
        raise OSError(f"no writable cache folder for them ({folder}: {error.strerror or error})") from error
    return folder


CACHE_FOLDER = _cache_folder()


class _UserFolderLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """numba's cache locator for the kernels of this file: in ``CACHE_FOLDER``, never beside the file; where
    that fails the kernels do not load (numba's own locators would fall back to this folder)."""

    source = os.path.abspath(__file__)

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = os.path.join(CACHE_FOLDER, self.get_suitable_cache_subpath(py_file))

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        if os.path.abspath(py_file) != cls.source:
            return None  # another module's function: numba's own locators
        locator = cls(py_func, py_file)
        locator.ensure_cache_path()
        return locator


# Ahead of numba's own locators, before any kernel below is decorated; a locator this file put there before
# (the add-on reloaded) is replaced.
caching.CacheImpl._locator_classes[:] = [_UserFolderLocator] + [
    c for c in caching.CacheImpl._locator_classes if getattr(c, "source", None) != _UserFolderLocator.source
]


@intrinsic
def _float_bits(typingctx, x):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))

    return types.int32(types.float32), codegen


@intrinsic
def _bits_float(typingctx, x):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.FloatType())

    return types.float32(types.int32), codegen


def _jit(**options):
    return numba.njit(fastmath=_FASTMATH, error_model="numpy", cache=True, nogil=True, **options)


_ONE, _HALF, _ROOT2 = np.float32(1.0), np.float32(0.5), np.float32(math.sqrt(2.0))
_LOG2E, _LN2, _LOWEST = np.float32(1.0 / math.log(2.0)), np.float32(math.log(2.0)), np.float32(-126.0)
_MANTISSA, _EXPONENT_ONE, _BIAS = np.int32(0x7FFFFF), np.int32(0x3F800000), np.int32(127)
# 1/3, 1/5, 1/7, 1/9: ln's odd series in t; 1/k! for k = 2..6: e^x's
_ODD3, _ODD5, _ODD7, _ODD9 = (np.float32(1.0 / k) for k in (3, 5, 7, 9))
_E2, _E3, _E4, _E5, _E6 = (np.float32(1.0 / math.factorial(k)) for k in range(2, 7))


@_jit(inline="always")
def _log2(x):
    """log2 of a float32 >= 0 (-127 at 0): the exponent, and ln of the mantissa in [1/sqrt2, sqrt2)."""
    bits = _float_bits(x)
    e = np.float32((bits >> 23) - _BIAS)
    m = _bits_float(np.int32((bits & _MANTISSA) | _EXPONENT_ONE))
    if m > _ROOT2:
        m *= _HALF
        e += _ONE
    t = (m - _ONE) / (m + _ONE)
    t2 = t * t
    ln = (t + t) * (_ONE + t2 * (_ODD3 + t2 * (_ODD5 + t2 * (_ODD7 + t2 * _ODD9))))
    return e + ln * _LOG2E


@_jit(inline="always")
def _exp2(y):
    """2^y for a float32 y <= 0 (2^-126 for y below -126): 2^k times a Taylor series of 2^f, |f| <= 1/2."""
    y = max(y, _LOWEST)
    k = np.floor(y + _HALF)
    x = (y - k) * _LN2
    p = _ONE + x * (_ONE + x * (_E2 + x * (_E3 + x * (_E4 + x * (_E5 + x * _E6)))))
    return p * _bits_float(np.int32((np.int32(k) + _BIAS) << 23))


@_jit()
def _sweep(log_transmit, inverse, n2, reverse, block, floors, weights, exponents, samples, atoms, mine, atom_mass,
           sigma, u_log_u, sample_mass):  # fmt: skip
    """Sweep the views ``mine`` of a batch of one axis and side through the slices of the padded fields
    ``log_transmit`` and ``inverse`` (count, n1, width; the first ``n2`` of a row are voxels, the rest 0), adding
    each view's sums into ``sigma``, ``u_log_u`` (views,), ``atom_mass`` (views, atoms) and ``sample_mass``
    (views, samples).

    View v looks back at offset ``floors[v]`` + ``weights[v]`` (integer and fractional part, along the slice's
    two axes) and lets through t^exponents[v]. ``samples`` = (row, column, 1/W, bounds): the samples of slice s
    are bounds[s]:bounds[s + 1] of the other three. ``atoms`` = (block row, block column, place, bounds): the
    atoms of layer L of blocks are bounds[L]:bounds[L + 1], and each one's mass goes to atom_mass[:, place].

    A slice is swept as one flat run of n1 * width values, as ``numpy_backend`` does: a look-back by (f1, f2)
    is a shift by f1 * width + f2 (loops a row long spent as much time starting as running).
    """
    count, n1, width = log_transmit.shape
    size = n1 * width
    # Each view's previous and current slice (visibility times transmittance) framed by ones: a row above,
    # two below, and a value before; a row's padding frames it left and right. Voxel q of a slice is at
    # ``start + q``. Outside the slice counts as visible.
    start = width + 1
    framed = np.ones((len(mine), 2, start + size + 2 * width + 1), dtype=np.float32)
    # u summed over the slices and rows of each row of blocks of a layer: (views, b1, width)
    layer = np.zeros((len(mine), -(-n1 // block), width), dtype=np.float32)
    visible = np.empty(size, dtype=np.float32)  # the slice's visibility, for its samples
    # The transmittance of a slice is computed once for the views of one step length (they come in orbits).
    shared, which = _distinct(exponents[mine])
    transmit = np.empty((len(shared), size), dtype=np.float32)
    for step in range(count):
        s = count - 1 - step if reverse else step
        lt, iw = log_transmit[s].reshape(size), inverse[s].reshape(size)
        for e in range(len(shared)):
            _transmittance(lt, shared[e] * _LOG2E, transmit[e])
        for k in range(len(mine)):
            v = mine[k]
            previous, current = framed[k, (step + 1) % 2], framed[k, step % 2]
            if step == 0:
                visible[:] = _ONE
            else:
                shift = start + floors[v, 0] * width + floors[v, 1]
                _look_back(previous[shift : shift + size + width + 1], width, weights[v, 0], weights[v, 1],
                           visible)  # fmt: skip
            slice_sigma, slice_u_log_u = _attenuate(visible, transmit[which[k]], iw, current[start : start + size])
            for i in range(n1):  # the padding after each row: back to 1 (visible)
                current[start + i * width + n2 : start + (i + 1) * width] = _ONE
            sigma[v] += slice_sigma
            u_log_u[v] += slice_u_log_u
            _tally(s, count, reverse, block, n2, width, visible, iw, layer[k], samples, atoms, atom_mass[v],
                   sample_mass[v], 0, n1)  # fmt: skip


@_jit(inline="always")
def _tally(s, count, reverse, block, n2, width, visible, inverse, layer, samples, atoms, atom_mass, sample_mass,
           first_row, end_row):  # fmt: skip
    """What both sweeps take from rows ``first_row:end_row`` of slice ``s`` of one view, beside sigma and u log u:
    u into the layer of blocks (its atoms' masses added once the layer's last slice is in) and at the samples."""
    rows, columns, sample_weight, bounds = samples
    atom_rows, atom_columns, places, layers = atoms
    if len(places):  # NOTE: none asked for (one atom for the volume: its mass is sigma), none summed
        _add(layer, visible, inverse, block, first_row, end_row)
    for q in range(bounds[s], bounds[s + 1]):
        if first_row <= rows[q] < end_row:
            sample_mass[q] = visible[rows[q] * width + columns[q]] * sample_weight[q]
    last_of_layer = s % block == 0 if reverse else (s + 1) % block == 0 or s == count - 1
    if last_of_layer and len(places):
        at = layers[s // block : s // block + 2]
        _add_atoms(layer, n2, block, atom_rows[at[0] : at[1]], atom_columns[at[0] : at[1]], places[at[0] : at[1]],
                   atom_mass)  # fmt: skip
        layer[:] = 0.0


@_jit()
def _perspective_part(log_transmit, inverse, n2, reverse, block, eye, exponent, ratio, frame, samples, atoms,
                      part, ghosts, state, atom_mass, sums, sample_mass, seen):  # fmt: skip
    """Sweep one perspective view through steps ``part[0]:part[1]`` of the slices of the padded fields, over rows
    ``part[2]:part[3]`` of each, as ``_sweep`` does one orthographic view (the same frame of ones, the same sums):
    each voxel looks back toward the camera at ``eye`` (index coordinates: the sweep axis', then the slice's two
    axes') and lets through t^(exponent * its own step length / the axis' spacing).

    The look-back offset of a voxel along each of the slice's axes depends on that axis' index alone
    (``core.visibility.PerspectiveGeometry``): per row one pair of rows of the previous slice is read, and
    along the row the columns read come in a few runs of one shift each, swept as contiguous loops.

    Only rows ``part[4]:part[5]`` count in the sums. ``ghosts`` (steps, rows, width), with the point rows
    ``part[6]:part[7]`` it stands for: a previous slice's rows that another part computes, copied in before each
    look-back (taken from ``ghosts[step - 1]``), or, when ``part[8]``, copied out of each slice (to
    ``ghosts[step]``). ``state`` = (framed previous and current slice, visibility, layer of blocks): carried
    from one call to the next. ``frame`` (count, n1, 2): the columns [lo, hi) of each row that the camera's
    frame holds (empty: all); the others take no part in the sums (their visibility still carries on).
    ``sums`` (3,): sigma, u log u, and the kept voxels in frame. ``seen`` (count, n1, n2): each voxel's
    visibility, when not empty.
    """
    count, n1, width = log_transmit.shape
    size, start = n1 * width, width + 1
    first_step, end_step, first_row, end_row, first_sum, end_sum, first_ghost, end_ghost, gives = part
    framed, visible, layer = state
    low1, weight1, across1 = np.empty(n1, np.intp), np.empty(n1, np.float32), np.empty(n1, np.float32)
    low2, weight2, across2 = np.empty(n2, np.intp), np.empty(n2, np.float32), np.empty(n2, np.float32)
    run_start, run_shift = np.empty(n2 + 1, np.intp), np.empty(n2, np.intp)
    factor = np.float32(exponent) * _LOG2E
    for step in range(first_step, end_step):
        s = count - 1 - step if reverse else step
        gap = abs(eye[0] - s)
        _lerp_points(eye[1], gap, ratio[0], low1, weight1, across1)
        _lerp_points(eye[2], gap, ratio[1], low2, weight2, across2)
        runs = _runs(low2, run_start, run_shift)
        previous, current = framed[(step + 1) % 2], framed[step % 2]
        if step and not gives:
            for g in range(first_ghost, end_ghost):
                previous[start + g * width : start + (g + 1) * width] = ghosts[step - 1, g - first_ghost]
        lt, iw = log_transmit[s].reshape(size), inverse[s].reshape(size)
        slice_sigma, slice_u_log_u, kept = np.float32(0.0), np.float32(0.0), 0
        for i in range(first_row, end_row):
            at = i * width
            row = visible[at : at + n2]
            if step:
                above = previous[low1[i] * width :]
                for r in range(runs):
                    lo, hi = run_start[r], run_start[r + 1]
                    _look_back_run(above[lo + run_shift[r] :], width, weight1[i], weight2[lo:hi], row[lo:hi])
            lo, hi = (0, n2) if frame.shape[0] == 0 else (frame[s, i, 0], frame[s, i, 1])
            if not first_sum <= i < end_sum:
                lo = hi = 0
            row_sigma, row_u_log_u = _attenuate_row(row, lt[at : at + n2], iw[at : at + n2], factor, across1[i],
                                                    across2, lo, hi, current[start + at : start + at + n2])  # fmt: skip
            slice_sigma += row_sigma
            slice_u_log_u += row_u_log_u
            if frame.shape[0]:
                kept += _count_kept(iw[at + lo : at + hi])
            if seen.shape[0] and first_sum <= i < end_sum:
                seen[s, i] = row
        if gives:
            for g in range(first_ghost, end_ghost):
                ghosts[step, g - first_ghost] = current[start + g * width : start + (g + 1) * width]
        sums[0] += slice_sigma
        sums[1] += slice_u_log_u
        sums[2] += kept
        _tally(s, count, reverse, block, n2, width, visible, iw, layer, samples, atoms, atom_mass, sample_mass,
               first_sum, end_sum)  # fmt: skip


@_jit(inline="always")
def _lerp_points(eye, gap, ratio, low, weight, across):
    """Where each voxel of a row looks back (as ``numpy_backend._lerp_points``, whose lower index in the frame of
    ones is ``low``: rows there are at ``low * width``, columns at ``low``), and (ratio * offset)^2 for its step."""
    n = len(low)
    for k in range(n):
        offset = (eye - k) / gap
        at = min(max(k + offset + 1.0, 0.0), n + 1.0)
        low[k] = min(int(math.floor(at)), n)
        weight[k] = np.float32(at - low[k])
        across[k] = np.float32((ratio * offset) ** 2)


@_jit(inline="always")
def _runs(low, run_start, run_shift):
    """Split a row into runs of columns that look back by one shift (``low`` - column): their count, and each
    one's first column and shift."""
    runs = 0
    for k in range(len(low)):
        shift = low[k] - k
        if runs == 0 or shift != run_shift[runs - 1]:
            run_start[runs] = k
            run_shift[runs] = shift
            runs += 1
    run_start[runs] = len(low)
    return runs


@_jit(inline="always")
def _look_back_run(previous, width, w1, w2, out):
    """The bilinear look-back of a run of voxels of one row: rows first, as numpy's perspective pass."""
    for q in range(len(out)):
        a = previous[q] + w1 * (previous[q + width] - previous[q])
        b = previous[q + 1] + w1 * (previous[q + width + 1] - previous[q + 1])
        out[q] = a + w2[q] * (b - a)


@_jit(inline="always")
def _attenuate_row(visible, log_transmit, inverse, factor, across, across2, lo, hi, out):
    """As ``_attenuate`` for one row of a perspective view, whose step lengths differ voxel by voxel; only the
    voxels ``lo:hi`` count in the sums."""
    sigma, u_log_u = np.float32(0.0), np.float32(0.0)
    for q in range(len(visible)):
        u = visible[q] * inverse[q] if lo <= q < hi else np.float32(0.0)
        sigma += u
        u_log_u += u * _log2(u)
        t = visible[q] * _exp2(factor * np.sqrt(_ONE + across + across2[q]) * log_transmit[q])
        out[q] = t if t >= _FLUSH_BELOW else np.float32(0.0)
    return sigma, u_log_u


@_jit(inline="always")
def _count_kept(inverse):
    kept = 0
    for q in range(len(inverse)):
        if inverse[q] > 0:
            kept += 1
    return kept


# NOTE: each loop below writes one array: with more, LLVM gives up the SIMD loop (its checks that the arrays do
# not overlap grow past its limit).


@_jit(inline="always")
def _look_back(previous, width, w1, w2, out):
    """The bilinear look-back of each voxel of a flat slice: ``previous`` starts at the first one's low corner."""
    for q in range(len(out)):
        a = previous[q] + w2 * (previous[q + 1] - previous[q])
        b = previous[q + width] + w2 * (previous[q + width + 1] - previous[q + width])
        out[q] = a + w1 * (b - a)


@_jit(inline="always")
def _transmittance(log_transmit, exponent, out):
    """2^(exponent log t) of each voxel of a flat slice into ``out``."""
    for q in range(len(out)):
        out[q] = _exp2(exponent * log_transmit[q])


@_jit(inline="always")
def _attenuate(visible, transmit, inverse, out):
    """Visibility times transmittance into ``out``; returns sum(u) and sum(u log2 u), u = v / W."""
    sigma, u_log_u = np.float32(0.0), np.float32(0.0)
    for q in range(len(visible)):
        u = visible[q] * inverse[q]
        sigma += u
        u_log_u += u * _log2(u)
        t = visible[q] * transmit[q]
        out[q] = t if t >= _FLUSH_BELOW else np.float32(0.0)
    return sigma, u_log_u


@_jit(inline="always")
def _distinct(values):
    """The distinct values, in order of first appearance, and the index of each value among them."""
    which = np.empty(len(values), dtype=np.intp)
    distinct = np.empty(len(values), dtype=values.dtype)
    count = 0
    for k in range(len(values)):
        found = count
        for d in range(count):
            if distinct[d] == values[k]:
                found = d
        if found == count:
            distinct[count] = values[k]
            count += 1
        which[k] = found
    return distinct[:count], which


@_jit(inline="always")
def _add(layer, visible, inverse, block, first_row, end_row):
    """Add u = v / W of rows ``first_row:end_row`` of a flat slice into their rows of blocks in ``layer``
    (b1, width)."""
    width = layer.shape[1]
    for i in range(first_row, end_row):
        row, first = layer[i // block], i * width
        seen, weight = visible[first : first + width], inverse[first : first + width]
        for j in range(width):
            row[j] += seen[j] * weight[j]


@_jit(inline="always")
def _mass_and_x_log_x(x):
    mass, x_log_x = np.float32(0.0), np.float32(0.0)
    for a in range(len(x)):
        mass += x[a]
        x_log_x += x[a] * _log2(x[a])
    return mass, x_log_x


@_jit(inline="always")
def _s_log_s(x, y):
    """sum(s log2 s), s = x + y."""
    acc = np.float32(0.0)
    for a in range(len(x)):
        s = x[a] + y[a]
        acc += s * _log2(s)
    return acc


@_jit(inline="always")
def _add_atoms(layer, n2, block, rows, columns, places, out):
    """Add the mass of each atom of a layer into ``out[places]``: the run of ``block`` columns of its row of
    ``layer`` (b1, width; its first ``n2`` columns voxels), summed over the layer's slices and rows already."""
    for q in range(len(places)):
        row, first = layer[rows[q]], columns[q] * block
        total = np.float32(0.0)
        for j in range(first, min(first + block, n2)):
            total += row[j]
        out[places[q]] += total


@_jit()
def _pair_sums(p, starts, size, unseen, s_log_s, mass_plus_x_log_x):
    """Over the chunks of atoms at ``starts`` (each ``size`` long) of p (views, atoms): add sum(s log2 s),
    s = p_i + p_j, for i < j into ``s_log_s`` and sum(p + p log2 p) per view into ``mass_plus_x_log_x``.

    Float32 sums within a chunk, float64 over chunks, as ``core.measures``. A view with less than
    ``unseen`` mass in a chunk sits out its pair loop: there s log2 s is the other view's p log2 p.
    """
    views, atoms = p.shape
    x_log_x = np.zeros(views)
    seen = np.zeros(views, dtype=np.bool_)
    for lo in starts:
        hi = min(lo + size, atoms)
        for v in range(views):
            mass, xl = _mass_and_x_log_x(p[v, lo:hi])
            x_log_x[v] = xl
            mass_plus_x_log_x[v] += mass + xl
            seen[v] = mass > unseen
        for i in range(views):
            x = p[i, lo:hi]  # NOTE: 1-D slices: the loop over a 2-D p ran 3 times slower
            for j in range(i + 1, views):
                if seen[i] and seen[j]:
                    s_log_s[i, j] += _s_log_s(x, p[j, lo:hi])
                else:
                    s_log_s[i, j] += x_log_x[i] + x_log_x[j]


def _pair_sums_of(p, starts, size, threads, sums, thread):
    """``_pair_sums`` of every ``threads``-th chunk from the ``thread``-th, into that thread's ``sums``."""
    _pair_sums(p, starts[thread::threads], size, measures.UNSEEN, *sums[thread])


def _on_cores(work, parts: list) -> None:
    """``work(part)`` for each part, side by side on threads (the kernels release the GIL), the first here."""
    if len(parts) <= 1:
        for part in parts:
            work(part)
        return
    with ThreadPoolExecutor(len(parts) - 1) as pool:
        pending = [pool.submit(work, part) for part in parts[1:]]
        work(parts[0])
        for future in pending:
            future.result()


def sweep(log_transmit, inverse, n2, reverse, block, floors, weights, exponents, samples, atoms, atom_mass, sigma,
          u_log_u, sample_mass, threads):  # fmt: skip
    """``_sweep`` of a batch of views, its views dealt out to ``threads`` cores in runs (views of one step
    length stay together)."""
    runs = np.array_split(np.arange(len(exponents)), min(threads, len(exponents)))
    _on_cores(lambda mine: _sweep(log_transmit, inverse, n2, reverse, block, floors, weights, exponents, samples,
                                  atoms, mine, atom_mass, sigma, u_log_u, sample_mass), runs)  # fmt: skip


def perspective_sweep(log_transmit, inverse, n2, reverse, block, eye, exponent, ratio, frame, samples, atoms,
                      atom_mass, sums, sample_mass, seen, threads):  # fmt: skip
    """``_perspective_part`` of one whole view (``frame`` and ``seen`` None: all in frame, no visibility kept), in
    two parts of its rows on two cores where ``threads`` > 1 (``_row_parts``)."""
    count, n1, width = log_transmit.shape
    frame = _NO_FRAME if frame is None else frame
    seen = _NO_VISIBILITY if seen is None else seen
    parts, ghosts, rounds = _row_parts(eye, count, n1, width, threads)
    states = [(np.ones((2, (n1 + 3) * width + 2), np.float32), np.ones(n1 * width, np.float32),
               np.zeros((-(-n1 // block), width), np.float32)) for _ in parts]  # fmt: skip
    tallies = [(np.zeros_like(atom_mass), np.zeros(3)) for _ in parts]

    def work(k, steps):
        part = np.array([*steps, *parts[k]], dtype=np.intp)
        _perspective_part(log_transmit, inverse, n2, reverse, block, eye, exponent, ratio, frame, samples, atoms,
                          part, ghosts, states[k], tallies[k][0], tallies[k][1], sample_mass, seen)  # fmt: skip

    # The part that reads the other's rows (``ghosts``) runs a round behind it.
    lags = [1, 0] if ghosts.shape[1] else [0] * len(parts)
    with ThreadPoolExecutor(1) as pool:
        for r in range(len(rounds) + max(lags)):
            jobs = [(k, rounds[r - lag]) for k, lag in enumerate(lags) if 0 <= r - lag < len(rounds)]
            pending = [pool.submit(work, *job) for job in jobs[1:]]
            work(*jobs[0])
            for future in pending:
                future.result()
    for mass, total in tallies:
        atom_mass += mass
        sums += total


def _row_parts(eye, count: int, n1: int, width: int, threads: int):
    """How one perspective view's rows are split between two cores: (parts, ghosts, rounds of steps).

    Each part is (rows computed, rows summed, the rows ``ghosts`` stands for, whether it gives them), as
    ``_perspective_part`` takes them. A voxel looks back toward the camera's row ``eye[1]``: where the camera
    is level with some row the two sides of it read nothing of each other but the two rows about it, which
    both compute; otherwise the half nearer the camera reads nothing of the other, and the other reads a few of
    its rows, copied across (``ghosts``) a round behind it (the rounds: runs of about a twelfth of the steps).
    """
    whole = [(0, n1, 0, n1, 0, 0, 0)]
    none = np.zeros((0, 0, width), np.float32)
    if threads < 2 or n1 < 8 or count < 2:
        return whole, none, [(0, count)]
    if 0.0 <= eye[1] <= n1 - 1:
        m = min(int(math.floor(eye[1])), n1 - 2)
        return [(0, m + 2, 0, m + 1, 0, 0, 0), (m, n1, m + 1, n1, 0, 0, 0)], none, [(0, count)]
    c = n1 // 2
    near, far = ((c, n1), (0, c)) if eye[1] > n1 - 1 else ((0, c), (c, n1))
    # The rows the far half reads: the widest look-back is the second slice's, the nearest that looks back.
    gap = np.abs(eye[0] - np.arange(count)).min() + 1.0
    rows = np.arange(far[0], far[1], dtype=np.float64)
    low = np.minimum(np.floor(np.clip(rows + (eye[1] - rows) / gap + 1.0, 0.0, n1 + 1.0)), n1).astype(np.intp)
    first, end = max(near[0], int(low.min()) - 1), min(near[1], int(low.max()) + 1)
    if end - first > n1 // 4:  # a camera this near: too many rows to copy across
        return whole, none, [(0, count)]
    ghosts = np.ones((count, max(0, end - first), width), np.float32)
    size = -(-count // 12)
    rounds = [(lo, min(lo + size, count)) for lo in range(0, count, size)]
    return [(*far, *far, first, end, 0), (*near, *near, first, end, 1)], ghosts, rounds


_NO_FRAME = np.zeros((0, 0, 2), dtype=np.intp)
_NO_VISIBILITY = np.zeros((0, 0, 0), dtype=np.float32)


def js_matrix_steps(probabilities: np.ndarray, threads: int, parts: int = 16):
    """``core.measures.js_matrix_steps`` on ``_pair_sums``: in at most ``parts`` runs of chunks (at least 4 per
    core), each copied to float32."""
    views, atoms = probabilities.shape
    size = measures.chunk_size(atoms)
    chunks = -(-atoms // size)
    bounds = np.linspace(0, chunks, max(1, min(parts, chunks // (4 * threads))) + 1).astype(np.int64) * size
    sums = [(np.zeros((views, views)), np.zeros(views)) for _ in range(threads)]
    for k, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        part = np.ascontiguousarray(probabilities[:, lo:hi], dtype=np.float32)
        starts = np.arange(0, part.shape[1], size)
        work = functools.partial(_pair_sums_of, part, starts, size, threads, sums)
        _on_cores(work, list(range(min(threads, len(starts)))))
        yield (k + 1) / (len(bounds) - 1)
    return measures.js_from_sums(sum(s[0] for s in sums), sum(s[1] for s in sums))
