"""Helpers shared by the superpixel algorithms (SLIC, SEEDS, ERS, CRS).

Stable API used by every module of :mod:`depthkey.superpixels`:

- ``validate_image(image, where)`` -- check an ``(H, W, 3)`` finite float scene-linear
  image, return it as C-contiguous float32.
- ``validate_n_segments(n, shape, where)``, ``validate_positive(value, name, where)``,
  ``validate_int(value, name, where, *, minimum=None, maximum=None)``,
  ``validate_nonneg(value, name, where)``, ``validate_fraction(value, name, where)`` -- scalar
  checks.
- ``validate_lab(lab, img, where, *, check_finite=True)`` -- the caller's L*a*b* image
  (or one converted from ``img``), checked, as C-contiguous float32.
- ``enforce_connectivity(labels, *, min_size, image=None, out=None)`` -- every label one
  4-connected region, fragments below ``min_size`` merged into the most similar
  neighbour, output int32 ``0..n-1`` (numba).
- ``connectivity_in_place(labels, min_size, feat, is_prefix=False)`` -- the same step on
  an algorithm's own int32 label map ``0..L-1``, in place, keeping labels where it can
  (rewrites only the runs that change; used by SLIC and SEEDS).
- ``label_range(labels)`` -- (min, max) of a label map in one parallel pass.
- ``relabel_sequential(labels)`` -- map label values to ``0..n-1`` int32.
- ``image_to_lab(image)`` -- scene-linear Rec.709 RGB to CIE L*a*b* float32
  (``depthkey.color.rgb_to_lab``; a local colour-science-matrix fallback if absent).

Every check raises :class:`depthkey.errors.ParameterError` with a one-line message that
starts with ``where`` and names the parameter.
"""

from __future__ import annotations

import numbers

import numba
import numpy as np
from numba import prange

from depthkey._finite import all_finite
from depthkey._parallel import chunksize
from depthkey.errors import ParameterError

__all__ = [
    "validate_image",
    "validate_n_segments",
    "validate_positive",
    "validate_int",
    "validate_nonneg",
    "validate_fraction",
    "validate_lab",
    "enforce_connectivity",
    "relabel_sequential",
    "image_to_lab",
]


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------


def validate_image(image, where: str) -> np.ndarray:
    """Check a scene-linear RGB image and return it as a C-contiguous float32 array.

    Parameters
    ----------
    image : array_like, (H, W, 3) floating point
        Scene-linear Rec.709 RGB. Any float dtype; converted to float32.
    where : str
        Name of the calling function, used in the error message
        (e.g. ``"segment"`` gives ``"segment: image must be ..."``).

    Returns
    -------
    image : (H, W, 3) float32 ndarray
        C-contiguous. This is the *input object itself* when it already is C-contiguous
        float32, so callers must never write into it.

    Raises
    ------
    ParameterError
        If ``image`` is not (H, W, 3), is not a floating-point array, or holds NaN / inf.
    """
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ParameterError(
            f"{where}: image must have shape (H, W, 3), got shape {arr.shape}"
        )
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ParameterError(
            f"{where}: image must be non-empty (H, W, 3), got shape {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.floating):
        raise ParameterError(
            f"{where}: image must be a floating-point (scene-linear float32) array, "
            f"got dtype {arr.dtype}"
        )
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    if not all_finite(arr):
        n_bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ParameterError(
            f"{where}: image must be finite, found {n_bad} NaN/inf values"
        )
    return arr


def validate_int(value, name: str, where: str, *, minimum: int | None = None,
                 maximum: int | None = None) -> int:
    """Check that ``value`` is an integer (not bool) in ``[minimum, maximum]``; return it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ParameterError(
            f"{where}: {name} must be an integer, got {value!r} ({type(value).__name__})"
        )
    value = int(value)
    if minimum is not None and value < minimum:
        raise ParameterError(f"{where}: {name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ParameterError(f"{where}: {name} must be <= {maximum}, got {value}")
    return value


def validate_n_segments(n_segments, shape, where: str) -> int:
    """Check ``1 <= n_segments <= H * W`` for an image of ``shape``; return it as int."""
    n_pix = int(shape[0]) * int(shape[1])
    if isinstance(n_segments, (bool, np.bool_)) or not isinstance(n_segments, numbers.Integral):
        raise ParameterError(
            f"{where}: n_segments must be an integer in [1, H*W={n_pix}], got {n_segments!r}"
        )
    n = int(n_segments)
    if n < 1 or n > n_pix:
        raise ParameterError(
            f"{where}: n_segments must be in [1, H*W={n_pix}], got {n}"
        )
    return n


def validate_positive(value, name: str, where: str) -> float:
    """Check that ``value`` is a finite real number > 0; return it as float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ParameterError(
            f"{where}: {name} must be a positive number, got {value!r}"
        )
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ParameterError(f"{where}: {name} must be a finite number > 0, got {value!r}")
    return v


def validate_fraction(value, name: str, where: str) -> float:
    """A number in [0, 1] (bool refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) \
            or not 0.0 <= float(value) <= 1.0:
        raise ParameterError(f"{where}: {name} must be a number in [0, 1], got {value!r}")
    return float(value)


def validate_nonneg(value, name: str, where: str) -> float:
    """A finite number >= 0 (bool refused)."""
    if isinstance(value, (bool, np.bool_)):
        raise ParameterError(f"{where}: {name} must be a number >= 0, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{where}: {name} must be a number >= 0, got {value!r}") from None
    if not np.isfinite(v) or v < 0.0:
        raise ParameterError(f"{where}: {name} must be a finite number >= 0, got {value!r}")
    return v


def validate_lab(lab, img: np.ndarray, where: str, *, check_finite: bool = True) -> np.ndarray:
    """The L*a*b* image of ``img``: converted here when ``lab`` is None, else the caller's, checked.

    Returns a C-contiguous float32 (H, W, 3) array. ``check_finite=False`` leaves the NaN/inf
    test to the caller (SLIC and SEEDS do it on their own work arrays, for free).
    """
    if lab is None:
        return image_to_lab(img)
    arr = np.asarray(lab)
    if arr.shape != img.shape or not np.issubdtype(arr.dtype, np.floating):
        raise ParameterError(
            f"{where}: lab must be a float (H, W, 3) array of the image's shape "
            f"{img.shape}, got {arr.dtype} {arr.shape}"
        )
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    if check_finite and not all_finite(arr):
        raise ParameterError(f"{where}: lab must be finite, found NaN/inf values")
    return arr


# --------------------------------------------------------------------------------------
# labels
# --------------------------------------------------------------------------------------


@numba.njit(cache=True, parallel=True)
def _row_runs(labels):
    """Run-length encode every row: (row offsets, run start x, run end x, run label).
    Parallel over rows (two passes: count, then fill)."""
    h, w = labels.shape
    offsets = np.zeros(h + 1, dtype=np.int64)
    for y in prange(h):
        row = labels[y]
        c = 1
        for x in range(1, w):
            c += row[x] != row[x - 1]
        offsets[y + 1] = c
    for y in range(h):
        offsets[y + 1] += offsets[y]
    nr = offsets[h]
    rx0 = np.empty(nr, dtype=np.int32)
    rx1 = np.empty(nr, dtype=np.int32)
    rlab = np.empty(nr, dtype=labels.dtype)
    for y in prange(h):
        row = labels[y]
        r = offsets[y]
        rx0[r] = 0
        rlab[r] = row[0]
        for x in range(1, w):
            if row[x] != row[x - 1]:
                rx1[r] = x
                r += 1
                rx0[r] = x
                rlab[r] = row[x]
        rx1[r] = w
    return offsets, rx0, rx1, rlab


@numba.njit(cache=True, nogil=True)
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@numba.njit(cache=True, nogil=True, inline="always")
def _union_rows(parent, offsets, rx0, rx1, rlab, y):
    """Union the runs of row ``y`` with the overlapping runs of equal label of row
    ``y - 1`` (a root is always the smallest run index of its tree)."""
    p = offsets[y - 1]
    pe = offsets[y]
    q = offsets[y]
    qe = offsets[y + 1]
    while p < pe and q < qe:
        # runs p (row above) and q overlap in x here
        if rlab[p] == rlab[q]:
            a = _find(parent, p)
            b = _find(parent, q)
            if a < b:
                parent[b] = a
            elif b < a:
                parent[a] = b
        if rx1[p] < rx1[q]:
            p += 1
        elif rx1[q] < rx1[p]:
            q += 1
        else:
            p += 1
            q += 1


@numba.njit(cache=True, parallel=True)
def _run_components(offsets, rx0, rx1, rlab):
    """Union 4-connected runs of equal label; component id of every run, numbered in
    raster order of the component's first pixel.

    The rows are cut into up to 8 horizontal bands united in parallel (a band's trees
    hold only its own runs), then the seams between the bands are united; the result
    does not depend on the number of bands or threads."""
    h = offsets.shape[0] - 1
    nr = rx0.shape[0]
    parent = np.arange(nr)
    n_bands = max(1, min(8, h // 64))
    for band in prange(n_bands):
        for y in range(band * h // n_bands + 1, (band + 1) * h // n_bands):
            _union_rows(parent, offsets, rx0, rx1, rlab, y)
    for band in range(1, n_bands):
        _union_rows(parent, offsets, rx0, rx1, rlab, band * h // n_bands)
    # the root of a component is its smallest run index = its raster-first run
    comp = np.empty(nr, dtype=np.int64)
    nc = 0
    for r in range(nr):
        root = _find(parent, r)
        if root == r:
            comp[r] = nc
            nc += 1
        else:
            comp[r] = comp[root]
    return comp, nc


@numba.njit(cache=True, nogil=True)
def _small_adjacency(offsets, rx0, rx1, comp, nc, small):
    """CSR adjacency of the small components: for component ``c``,
    ``dst[start[c]:start[c + 1]]`` are the components 4-adjacent to it (repeated once per
    touching run pair) and ``length`` the boundary they share there, in pixels. Only the
    runs of small components emit entries; their neighbours in the rows above and below
    are found by binary search."""
    h = offsets.shape[0] - 1
    # upper bound of the number of entries: 2 horizontal + (len + 1) per adjacent row
    bound = 0
    for r in range(rx0.shape[0]):
        if small[comp[r]]:
            bound += 2 + 2 * (rx1[r] - rx0[r] + 1)
    src = np.empty(bound, dtype=np.int64)
    nbr = np.empty(bound, dtype=np.int64)
    ln = np.empty(bound, dtype=np.int64)
    ne = 0
    if bound == 0:
        h = 0  # no small component: nothing to emit
    for y in range(h):
        r_lo = offsets[y]
        r_hi = offsets[y + 1]
        qa_lo = offsets[y - 1] if y > 0 else 0
        qa_hi = r_lo if y > 0 else 0
        qb_lo = r_hi
        qb_hi = offsets[y + 2] if y + 1 < h else r_hi
        for r in range(r_lo, r_hi):
            a = comp[r]
            if not small[a]:
                continue
            x0 = rx0[r]
            x1 = rx1[r]
            if r > r_lo and comp[r - 1] != a:
                src[ne] = a
                nbr[ne] = comp[r - 1]
                ln[ne] = 1
                ne += 1
            if r + 1 < r_hi and comp[r + 1] != a:
                src[ne] = a
                nbr[ne] = comp[r + 1]
                ln[ne] = 1
                ne += 1
            # the runs of the rows above and below that overlap [x0, x1): binary search
            # for the first one ending after x0 (only small components' runs get here)
            for side in range(2):
                q = qa_lo if side == 0 else qb_lo
                q_hi = qa_hi if side == 0 else qb_hi
                n = q_hi - q
                if n == 0:
                    continue
                while n > 1:  # branch-free lower bound (conditional moves)
                    half = n >> 1
                    q = q + half if rx1[q + half] <= x0 else q
                    n -= half
                q += rx1[q] <= x0
                while q < q_hi and rx0[q] < x1:
                    b = comp[q]
                    if b != a:
                        src[ne] = a
                        nbr[ne] = b
                        ln[ne] = min(rx1[q], x1) - max(rx0[q], x0)
                        ne += 1
                    q += 1
    # counting sort by source component -> CSR
    start = np.zeros(nc + 1, dtype=np.int64)
    for e in range(ne):
        start[src[e] + 1] += 1
    for c in range(nc):
        start[c + 1] += start[c]
    pos = start[:nc].copy()
    dst = np.empty(ne, dtype=np.int64)
    length = np.empty(ne, dtype=np.int64)
    for e in range(ne):
        k = pos[src[e]]
        dst[k] = nbr[e]
        length[k] = ln[e]
        pos[src[e]] += 1
    return start, dst, length


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _feature_sums(offsets, rx0, rx1, comp, need, feat, is_prefix, sums):
    """Add the ``feat`` sums of every run of a needed component to ``sums``. With
    ``is_prefix``, ``feat`` is (H, W + 1, C) per-row prefix sums (O(1) per run)."""
    h = offsets.shape[0] - 1
    n_ch = feat.shape[2]
    for y in range(h):
        row = feat[y]
        for r in range(offsets[y], offsets[y + 1]):
            c = comp[r]
            if not need[c]:
                continue
            if is_prefix:
                for k in range(n_ch):
                    sums[c, k] += row[rx1[r], k] - row[rx0[r], k]
            elif n_ch == 3:
                t0 = np.float32(0.0)
                t1 = np.float32(0.0)
                t2 = np.float32(0.0)
                for x in range(np.uint64(rx0[r]), np.uint64(rx1[r])):
                    t0 += row[x, 0]
                    t1 += row[x, 1]
                    t2 += row[x, 2]
                sums[c, 0] += t0
                sums[c, 1] += t1
                sums[c, 2] += t2
            else:
                for k in range(n_ch):
                    t = np.float32(0.0)
                    for x in range(np.uint64(rx0[r]), np.uint64(rx1[r])):
                        t += row[x, k]
                    sums[c, k] += t


@numba.njit(cache=True, nogil=True)
def _add_candidate(cand, cand_len, n_cand, nb, length):
    """Add ``length`` of boundary shared with segment ``nb``; returns the new count.
    ``cand`` is large enough by construction (one slot per adjacency entry)."""
    i = 0
    while i < n_cand and cand[i] != nb:
        i += 1
    if i == n_cand:
        cand[i] = nb
        cand_len[i] = 0
        n_cand += 1
    cand_len[i] += length
    return n_cand


@numba.njit(cache=True, nogil=True)
def _best_candidate(c, cand, cand_len, n_cand, sums, size):
    """The candidate with the closest mean feature (ties: longest shared boundary, then
    lowest id); with no features, the longest shared boundary. -1 if none."""
    n_ch = sums.shape[1]
    best = -1
    best_d = np.inf
    best_len = -1
    inv_c = 1.0 / size[c]
    for i in range(n_cand):
        nb = cand[i]
        shared = cand_len[i]
        d = 0.0
        inv_nb = 1.0 / size[nb]
        for k in range(n_ch):
            t = sums[c, k] * inv_c - sums[nb, k] * inv_nb
            d += t * t
        if d < best_d or (d == best_d and (shared > best_len
                                           or (shared == best_len and nb < best))):
            best = nb
            best_d = d
            best_len = shared
    return best


@numba.njit(cache=True, nogil=True)
def _merge_roots(offsets, rx0, rx1, comp, nc, min_size, feat, is_prefix):
    """Merge components smaller than ``min_size`` into an adjacent component; return the
    union-find forest ``uf`` over the components (``_find(uf, c)``: the component that
    ``c`` ends up in; a root stands for one final segment).

    A small component goes to the adjacent segment whose mean ``feat`` is closest (ties:
    the longer shared boundary), or, when ``feat`` has no channels, to the adjacent
    segment with the longest shared boundary: first every small component that touches
    a large one, choosing among the large ones (on the original means, so the order does
    not matter); then the rest (fragments surrounded by fragments), smallest first,
    among the segments around them by then.
    """
    n_ch = feat.shape[2]
    size = np.zeros(nc, dtype=np.int64)
    for r in range(rx0.shape[0]):
        size[comp[r]] += rx1[r] - rx0[r]
    small = size < min_size
    uf = np.arange(nc)
    if nc > 1 and np.any(small):
        start, dst, length = _small_adjacency(offsets, rx0, rx1, comp, nc, small)
        max_deg = 1
        for c in range(nc):
            max_deg = max(max_deg, start[c + 1] - start[c])
        sums = np.zeros((nc, n_ch), dtype=np.float64)
        if n_ch > 0:  # feature sums of the components that take part
            need = small.copy()
            for e in range(dst.shape[0]):
                need[dst[e]] = True
            _feature_sums(offsets, rx0, rx1, comp, need, feat, is_prefix, sums)
        cand = np.empty(max_deg, dtype=np.int64)
        cand_len = np.empty(max_deg, dtype=np.int64)
        # phase 1: small components that touch large ones join the most similar of them
        for c in range(nc):
            if not small[c]:
                continue
            n_cand = 0
            for e in range(start[c], start[c + 1]):
                nb = dst[e]
                if not small[nb]:
                    n_cand = _add_candidate(cand, cand_len, n_cand, nb, length[e])
            best = _best_candidate(c, cand, cand_len, n_cand, sums, size)
            if best >= 0:
                uf[c] = best
        cur_size = size.copy()
        n_left = 0
        for c in range(nc):
            if uf[c] != c:
                cur_size[uf[c]] += size[c]
                for k in range(n_ch):
                    sums[uf[c], k] += sums[c, k]
            elif small[c]:
                n_left += 1
        if n_left > 0:
            # phase 2: small components with only small neighbours (clusters of
            # fragments), smallest first, into the most similar segment around them
            left = np.empty(n_left, dtype=np.int64)
            i = 0
            for c in range(nc):
                if small[c] and uf[c] == c:
                    left[i] = c
                    i += 1
            # by size, ties by raster order (a stable sort of the raster-ordered list)
            order = left[np.argsort(size[left], kind="mergesort")]
            nxt = np.full(nc, -1, dtype=np.int64)  # member lists: c, then merged into c
            tail = np.arange(nc)
            cand = np.empty(dst.shape[0] + 1, dtype=np.int64)
            cand_len = np.empty(dst.shape[0] + 1, dtype=np.int64)
            for c in order:
                if not small[c]:
                    break
                if uf[c] != c or cur_size[c] >= min_size:
                    continue
                n_cand = 0
                m = c
                while m >= 0:
                    for e in range(start[m], start[m + 1]):
                        nb = _find(uf, dst[e])
                        if nb != c:
                            n_cand = _add_candidate(cand, cand_len, n_cand, nb, length[e])
                    m = nxt[m]
                best = _best_candidate(c, cand, cand_len, n_cand, sums, cur_size)
                if best < 0:
                    continue
                uf[c] = best
                cur_size[best] += cur_size[c]
                for k in range(n_ch):
                    sums[best, k] += sums[c, k]
                nxt[tail[best]] = c
                tail[best] = tail[c]
    return uf


@numba.njit(cache=True, nogil=True)
def _merge_small(offsets, rx0, rx1, comp, nc, min_size, feat, is_prefix):
    """:func:`_merge_roots`, then the final (dense, raster-ordered) segment id of every
    component and their number."""
    uf = _merge_roots(offsets, rx0, rx1, comp, nc, min_size, feat, is_prefix)
    final = np.full(nc, -1, dtype=np.int32)
    seg = np.empty(nc, dtype=np.int32)
    n = 0
    for c in range(nc):  # raster order of first pixel
        r = _find(uf, c)
        if final[r] < 0:
            final[r] = n
            n += 1
        seg[c] = final[r]
    return seg, n


@numba.njit(cache=True, parallel=True)
def _paint_runs(offsets, rx0, rx1, final, out):
    """Write ``final[r]`` over every run ``r`` (parallel over rows)."""
    h = offsets.shape[0] - 1
    for y in prange(h):
        row = out[y]
        for r in range(offsets[y], offsets[y + 1]):
            v = final[r]
            for x in range(rx0[r], rx1[r]):
                row[x] = v


@numba.njit(cache=True, nogil=True)
def _keep_ids(uf, comp, nc, rlab, n_labels):
    """Final id of every run when the input labels (``0..n_labels-1``) are kept where
    possible: the raster-first segment of each input label keeps that label, every other
    segment (a further piece of a split label) gets a new id, and then the ids at or
    above the number of segments ``n`` move, in ascending order, into the unused ids
    below ``n`` (labels that vanished). Returns (id per run, n)."""
    nr = comp.shape[0]
    first = np.full(nc, -1, dtype=np.int64)  # first run of each component
    for r in range(nr):
        if first[comp[r]] < 0:
            first[comp[r]] = r
    owner = np.full(n_labels, False)
    ident = np.full(nc, -1, dtype=np.int64)
    n = 0
    n_new = 0
    for c in range(nc):  # raster order: roots come before the components merged in
        if _find(uf, c) != c:
            continue
        lab = rlab[first[c]]
        if not owner[lab]:
            owner[lab] = True
            ident[c] = lab
        else:
            ident[c] = n_labels + n_new
            n_new += 1
        n += 1
    lut = np.arange(n_labels + n_new)
    hole = 0
    for v in range(n, n_labels + n_new):
        if v < n_labels and not owner[v]:
            continue
        while owner[hole]:
            hole += 1
        lut[v] = hole
        hole += 1
    run_id = np.empty(nr, dtype=np.int32)
    for r in range(nr):
        run_id[r] = lut[ident[_find(uf, comp[r])]]
    return run_id, n


@numba.njit(cache=True, parallel=True)
def _paint_changed(offsets, rx0, rx1, rlab, run_id, out):
    """Write ``run_id[r]`` over the runs whose id differs from their label."""
    h = offsets.shape[0] - 1
    for y in prange(h):
        row = out[y]
        for r in range(offsets[y], offsets[y + 1]):
            v = run_id[r]
            if v != rlab[r]:
                for x in range(rx0[r], rx1[r]):
                    row[x] = v


@numba.njit(cache=True, parallel=True)
def _label_range(labels):
    h = labels.shape[0]
    lo = np.empty(h, dtype=np.int64)
    hi = np.empty(h, dtype=np.int64)
    w = labels.shape[1]
    for y in prange(h):
        row = labels[y]
        a = row[0]
        b = row[0]
        for x in range(w):
            v = row[x]
            a = v if v < a else a
            b = v if v > b else b
        lo[y] = a
        hi[y] = b
    return lo.min(), hi.max()


def label_range(labels):
    """(min, max) of a non-empty C-contiguous (H, W) integer label map, as ints (one
    parallel pass)."""
    lo, hi = _label_range(labels)
    return int(lo), int(hi)


def connectivity_in_place(labels, min_size, feat, is_prefix=False):
    """The connectivity step of :func:`enforce_connectivity` on ``labels`` in place, for
    the algorithms' own label maps: ``labels`` is a C-contiguous int32 (H, W) array with
    values in ``0..L-1``; ``feat`` as for :func:`_enforce_connectivity_kernel`.

    The segments are those of ``enforce_connectivity(labels, min_size=min_size,
    image=feat)`` but numbered so that few pixels change: the raster-first piece of every
    input label keeps its label, and only the runs whose id changes are rewritten (a
    SEEDS map, whose labels are almost all connected, is barely touched). Returns the
    number of segments ``n``; the labels are then ``0..n-1``.
    """
    h, w = labels.shape
    if h == 0 or w == 0:
        return 0
    offsets, rx0, rx1, comp, nc, rlab = _components(labels)
    n_labels = int(rlab.max()) + 1  # the caller guarantees labels >= 0
    uf = _merge_roots(offsets, rx0, rx1, comp, nc, min_size, feat, is_prefix)
    run_id, n = _keep_ids(uf, comp, nc, rlab, n_labels)
    with chunksize(0):
        _paint_changed(offsets, rx0, rx1, rlab, run_id, labels)
    return n


def _components(labels):
    """Runs and their 4-connected components: (offsets, rx0, rx1, comp, nc, rlab)."""
    with chunksize(0):  # static: a caller's chunk size is not for these
        offsets, rx0, rx1, rlab = _row_runs(labels)
        comp, nc = _run_components(offsets, rx0, rx1, rlab)
    return offsets, rx0, rx1, comp, nc, rlab


def _enforce_connectivity_kernel(labels, min_size, feat, out, is_prefix=False):
    """``enforce_connectivity`` without validation. ``feat``: (H, W, C) float32, or with
    ``is_prefix`` (H, W + 1, C) per-row prefix sums of the features (as SLIC has)."""
    offsets, rx0, rx1, comp, nc, _ = _components(labels)
    seg, n = _merge_small(offsets, rx0, rx1, comp, nc, min_size, feat, is_prefix)
    with chunksize(0):
        _paint_runs(offsets, rx0, rx1, seg[comp], out)
    return n


def enforce_connectivity(labels, *, min_size: int, image=None, out=None) -> np.ndarray:
    """Make every label one 4-connected region and merge small fragments.

    Each 4-connected component of each input label becomes its own segment. Components
    smaller than ``min_size`` pixels are then merged, smallest first, into an adjacent
    segment: the one whose mean ``image`` value is closest (e.g. the L*a*b* image, so a
    fragment along an edge joins the side it resembles), or without ``image`` the one
    sharing the longest boundary. This is SLIC's post-processing step [1]_ with a
    similarity-driven choice of the receiving neighbour. Segments are numbered in raster
    order of their first pixel.

    Implementation: rows are run-length encoded, runs of equal label that overlap in
    adjacent rows are united (union-find over runs, not pixels), small components and
    their neighbours are found from the runs (binary search in the rows above and
    below, for the small components' runs only), and the runs are painted back: ~10-15
    ms at 1920x1080 with ~10^4 fragments. The run encoding and the painting are
    parallel over rows; union-find and merging are sequential. The algorithms' own
    in-place variant, :func:`connectivity_in_place`, makes the same segments and
    rewrites only the runs whose label changes.

    Parameters
    ----------
    labels : (H, W) integer array_like
        Any integer label values (equality is all that matters). Not modified.
    min_size : int
        Components with fewer pixels are merged into a neighbour (>= 0). ``0`` or ``1``
        keeps every component (splitting only).
    image : (H, W, C) float array_like, optional
        Per-pixel features for the choice of the receiving neighbour (e.g. L*a*b*, any
        C >= 1). Not modified.
    out : (H, W) int32 C-contiguous ndarray, optional
        Where to write the result; may be ``labels`` itself (then ``labels`` *is*
        modified). Default: a new array.

    Returns
    -------
    labels : (H, W) int32 ndarray
        Labels ``0..n-1`` (contiguous); every label is one 4-connected region. Only a
        segment with no neighbour at all (the whole image) can stay below ``min_size``.

    Raises
    ------
    ParameterError
        If ``labels`` is not 2-D integer, ``min_size`` is not a non-negative integer, or
        ``image`` does not match ``labels``.

    References
    ----------
    .. [1] R. Achanta et al., "SLIC Superpixels Compared to State-of-the-Art Superpixel
       Methods", IEEE TPAMI 34(11), 2012 (post-processing, Sec. 3.2).
    """
    where = "enforce_connectivity"
    arr = np.asarray(labels)
    if arr.ndim != 2:
        raise ParameterError(f"{where}: labels must be 2-D (H, W), got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ParameterError(
            f"{where}: labels must be an integer array, got dtype {arr.dtype}"
        )
    min_size = validate_int(min_size, "min_size", where, minimum=0)
    if image is None:
        feat = np.empty(arr.shape + (0,), dtype=np.float32)
    else:
        feat = np.asarray(image)
        if feat.ndim == 2:
            feat = feat[..., None]
        if feat.ndim != 3 or feat.shape[:2] != arr.shape or \
                not np.issubdtype(feat.dtype, np.floating):
            raise ParameterError(
                f"{where}: image must be a float (H, W[, C]) array matching labels "
                f"{arr.shape}, got {feat.dtype} {feat.shape}"
            )
        feat = np.ascontiguousarray(feat, dtype=np.float32)
    if out is None:
        out = np.empty(arr.shape, dtype=np.int32)  # NumPy: huge pages, cheap faults
    elif not (isinstance(out, np.ndarray) and out.shape == arr.shape
              and out.dtype == np.int32 and out.flags.c_contiguous):
        raise ParameterError(
            f"{where}: out must be a C-contiguous int32 array of shape {arr.shape}"
        )
    if arr.size == 0:
        return out
    if arr.dtype != np.int32 and arr.dtype != np.int64:
        arr = arr.astype(np.int64)  # one compiled kernel per label dtype: int32 / int64
    _enforce_connectivity_kernel(np.ascontiguousarray(arr), min_size, feat, out)
    return out


@numba.njit(cache=True, nogil=True)
def _relabel_lut(flat, lo, hi):
    n_vals = hi - lo + 1
    lut = np.full(n_vals, -1, dtype=np.int32)
    for i in range(flat.size):
        lut[flat[i] - lo] = 0
    nxt = 0
    for v in range(n_vals):
        if lut[v] == 0:
            lut[v] = nxt
            nxt += 1
    out = np.empty(flat.size, dtype=np.int32)
    for i in range(flat.size):
        out[i] = lut[flat[i] - lo]
    return out


def relabel_sequential(labels) -> np.ndarray:
    """Map the distinct values of ``labels`` (ascending) to ``0..n-1`` as int32.

    Parameters
    ----------
    labels : integer array_like, any shape
        Not modified.

    Returns
    -------
    labels : int32 ndarray, same shape
        The smallest input value becomes 0, the next distinct value 1, and so on.

    Raises
    ------
    ParameterError
        If ``labels`` is not an integer array.
    """
    arr = np.asarray(labels)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ParameterError(
            f"relabel_sequential: labels must be an integer array, got dtype {arr.dtype}"
        )
    if arr.size == 0:
        return np.zeros(arr.shape, dtype=np.int32)
    flat = np.ascontiguousarray(arr).reshape(-1).astype(np.int64, copy=False)
    lo = int(flat.min())
    hi = int(flat.max())
    if hi - lo <= 4 * flat.size + 1024:
        return _relabel_lut(flat, lo, hi).reshape(arr.shape)
    _, inv = np.unique(flat, return_inverse=True)
    return inv.astype(np.int32).reshape(arr.shape)


# --------------------------------------------------------------------------------------
# colour
# --------------------------------------------------------------------------------------

# Rec.709 / sRGB primaries, D65 white: linear RGB -> CIE XYZ (colour-science
# RGB_COLOURSPACE_BT709.matrix_RGB_to_XYZ), and the D65 white point XYZ (Y = 1).
_M_709_TO_XYZ = np.array(
    [
        [0.4123907992659595, 0.3575843393838780, 0.1804807884018343],
        [0.2126390058715104, 0.7151686787677559, 0.0721923153607337],
        [0.0193308187155918, 0.1191947797946260, 0.9505321522496606],
    ],
    dtype=np.float64,
)
_XYZ_D65 = _M_709_TO_XYZ.sum(axis=1)


@numba.njit(cache=True, parallel=True)
def _rgb_to_lab_kernel(rgb, m, white):
    h, w, _ = rgb.shape
    out = np.empty((h, w, 3), dtype=np.float32)
    eps = 216.0 / 24389.0
    kappa = 24389.0 / 27.0
    for y in numba.prange(h):
        for x in range(w):
            r = rgb[y, x, 0]
            g = rgb[y, x, 1]
            b = rgb[y, x, 2]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for c in range(3):
                t = (m[c, 0] * r + m[c, 1] * g + m[c, 2] * b) / white[c]
                if t < 0.0:  # non-physical negative tristimulus: clipped, as depthkey.color
                    t = 0.0
                if t > eps:
                    f = t ** (1.0 / 3.0)
                else:
                    f = (kappa * t + 16.0) / 116.0
                if c == 0:
                    fx = f
                elif c == 1:
                    fy = f
                else:
                    fz = f
            out[y, x, 0] = 116.0 * fy - 16.0
            out[y, x, 1] = 500.0 * (fx - fy)
            out[y, x, 2] = 200.0 * (fy - fz)
    return out


def _local_rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """Scene-linear Rec.709 RGB -> CIE L*a*b* (D65), CIE 1976 with the CIE eps/kappa."""
    return _rgb_to_lab_kernel(rgb, _M_709_TO_XYZ, _XYZ_D65)


def image_to_lab(image: np.ndarray) -> np.ndarray:
    """Convert a validated (H, W, 3) float32 scene-linear Rec.709 image to L*a*b* float32.

    Uses :func:`depthkey.color.rgb_to_lab` when that module is available, otherwise a
    local implementation with colour-science's Rec.709 matrix and D65 white point.
    L* is in [0, 100] for Y in [0, 1]; scene-linear values above 1 give L* > 100.

    Parameters
    ----------
    image : (H, W, 3) float32 ndarray
        Scene-linear Rec.709 RGB (already validated).

    Returns
    -------
    lab : (H, W, 3) float32 ndarray, C-contiguous
    """
    try:
        from depthkey.color import rgb_to_lab  # noqa: PLC0415
    except ImportError:
        rgb_to_lab = None
    if rgb_to_lab is None:
        return _local_rgb_to_lab(image)
    return np.ascontiguousarray(rgb_to_lab(image), dtype=np.float32)
