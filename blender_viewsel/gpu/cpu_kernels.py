# SPDX-License-Identifier: GPL-3.0-or-later
"""The numpy backend's sweep and JS pair loop fused into compiled kernels (numba), where numba is installed.

``numpy_backend`` runs these when numba imports, and its own numpy passes otherwise; the two agree within a
few 1e-6 (``tests/gpu/test_cpu_kernels.py``). A kernel does in one pass over a slice what numpy does in ten:
the bilinear look-back, the transmittance, u = v / W and its sums, the masses of the atoms asked for and the
sampled voxels. The views of a batch are dealt out to Python threads, one run per core (the kernels release
the GIL), each sweeping its views slice by slice so that a slice of the fields is read once per core; the JS
pair loop deals out chunks of atoms the same way. Python threads rather than numba's own pool: two runs at
once (a Dask worker's tasks, a second script thread) are then safe.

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
    rows, columns, sample_weight, bounds = samples
    atom_rows, atom_columns, places, layers = atoms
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
            _add(layer[k], visible, iw, block)
            sigma[v] += slice_sigma
            u_log_u[v] += slice_u_log_u
            for q in range(bounds[s], bounds[s + 1]):
                sample_mass[v, q] = visible[rows[q] * width + columns[q]] * sample_weight[q]
            last_of_layer = s % block == 0 if reverse else (s + 1) % block == 0 or s == count - 1
            if last_of_layer:
                at = layers[s // block : s // block + 2]
                _add_atoms(layer[k], n2, block, atom_rows[at[0] : at[1]], atom_columns[at[0] : at[1]],
                           places[at[0] : at[1]], atom_mass[v])  # fmt: skip
                layer[k] = 0.0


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
def _add(layer, visible, inverse, block):
    """Add u = v / W of each row of a flat slice into its row of blocks in ``layer`` (b1, width)."""
    width = layer.shape[1]
    for i in range(len(visible) // width):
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
