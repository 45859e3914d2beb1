"""SLIC superpixels (Achanta et al. 2012): our own numba implementation.

The image is converted once to CIE L*a*b* (float32) and split into three planes. Seeds
start at the centres of a regular grid of interval ``S = sqrt(N / K)`` and are moved to the
lowest-gradient position of their 3x3 neighbourhood. Each k-means iteration is one
parallel pass over the grid-cell rows (dynamically scheduled, one cell row per chunk) that

1. assigns every pixel to the nearest of the seeds of the 3x3 grid cells around its own
   cell with the distance of Eq. 5 (the per-pixel form of SLIC's 2S x 2S search window,
   as in gSLIC; rows are independent, so there are no write races). The loop runs over
   the seed columns: for seed column ``j`` the three seeds of the cell rows above, at and
   below the pixel's are tested together on the contiguous run of pixels of cell columns
   ``j-1..j+1``, SIMD-vectorised by LLVM (float32; short runs are padded to the vector
   width and the padding masked, so no scalar remainder loop runs);
2. accumulates the new centres in the same pass (fused update): the runs of equal labels
   along the row just assigned are summed from the row's planes, still in cache, into a
   small per-cell-row buffer, which is reduced in a fixed order, so the result does not
   depend on the number of threads.

The colour part of the distance is evaluated expanded (``-2 p.c + |c|^2``, the pixel's
own ``|p|^2`` dropped as it is common to all seeds), three multiply-adds per seed.

The iteration count is always ``max_num_iter`` (no early stop), as in scikit-image. The
connectivity step follows: one-pixel fragments are handed to the neighbouring cluster
nearest in Eq. 5 distance during the last pass, then
:func:`~depthkey.superpixels._common.connectivity_in_place` (the step of
``enforce_connectivity``) splits every label into 4-connected components and merges those
smaller than ``min_size_factor * N / K`` into the most similar neighbouring segment,
rewriting only the runs whose label changes. The work arrays (the planes) are kept per
thread between calls of the same image size.
"""

from __future__ import annotations

import math
import threading

import numba
import numpy as np
from numba import prange

from depthkey._finite import all_finite
from depthkey._parallel import chunksize
from depthkey.errors import ParameterError
from depthkey.superpixels._common import (
    connectivity_in_place,
    validate_image,
    validate_int,
    validate_n_segments,
    validate_fraction,
    validate_lab,
    validate_positive,
)

__all__ = ["slic"]

# Fast-math flags: FMA contraction etc., but NOT 'nnan'/'ninf'.
_FAST = {"contract", "arcp", "nsz", "afn"}
_BIG = np.float32(3.0e38)  # "infinite" initial distance (finite, see _FAST)


def _grid(h: int, w: int, n_segments: int):
    """Seed grid of ``ny x nx ~ n_segments`` near-square cells."""
    s = math.sqrt(h * w / n_segments)
    ny = min(h, max(1, int(round(h / s))))
    nx = min(w, max(1, int(round(w / s))))
    return ny, nx


@numba.njit(cache=True, parallel=True)
def _planes(lab, lp, ap, bp, rowsum):
    """Fill the L*, a*, b* planes (H, W), float32, from an (H, W, 3) image, and every row's
    sum of its values in ``rowsum`` (H,) (a NaN / inf makes it non-finite: the cheap half of
    the finiteness test)."""
    h, w, _ = lab.shape
    for y in prange(h):
        s = np.float32(0.0)
        for x in range(w):
            v0 = lab[y, x, 0]
            v1 = lab[y, x, 1]
            v2 = lab[y, x, 2]
            lp[y, x] = v0
            ap[y, x] = v1
            bp[y, x] = v2
            s += v0 + v1 + v2
        rowsum[y] = s


@numba.njit(cache=True, nogil=True)
def _cell_bounds(n_px, n_cells):
    """Start index of each of ``n_cells`` equal cells over ``n_px`` pixels (+ end)."""
    b = np.empty(n_cells + 1, dtype=np.int64)
    for i in range(n_cells + 1):
        b[i] = (i * n_px + n_cells - 1) // n_cells
    return b


@numba.njit(cache=True, nogil=True, inline="always")
def _grad_at(lp, ap, bp, y, x):
    """Squared L*a*b* gradient ||I(x+1)-I(x-1)||^2 + ||I(y+1)-I(y-1)||^2 (clamped)."""
    h, w = lp.shape
    x0 = max(x - 1, 0)
    x1 = min(x + 1, w - 1)
    y0 = max(y - 1, 0)
    y1 = min(y + 1, h - 1)
    # the three planes spelled out: a loop over the tuple (lp, ap, bp) ran 2-4x slower
    dx = lp[y, x1] - lp[y, x0]
    dy = lp[y1, x] - lp[y0, x]
    g = 0.0 + (dx * dx + dy * dy)
    dx = ap[y, x1] - ap[y, x0]
    dy = ap[y1, x] - ap[y0, x]
    g += dx * dx + dy * dy
    dx = bp[y, x1] - bp[y, x0]
    dy = bp[y1, x] - bp[y0, x]
    g += dx * dx + dy * dy
    return g


@numba.njit(cache=True, parallel=True)
def _init_seeds(lp, ap, bp, rows, cols):
    """Seeds at the grid-cell centres, moved to the lowest gradient of their 3x3."""
    h, w = lp.shape
    ny = rows.shape[0] - 1
    nx = cols.shape[0] - 1
    cen = np.empty((ny * nx, 5), dtype=np.float32)  # L*, a*, b*, y, x
    for i in prange(ny):
        cy = (rows[i] + rows[i + 1] - 1) // 2
        for j in range(nx):
            cx = (cols[j] + cols[j + 1] - 1) // 2
            by = cy
            bx = cx
            best = _grad_at(lp, ap, bp, cy, cx)
            for yy in range(max(cy - 1, 0), min(cy + 2, h)):
                for xx in range(max(cx - 1, 0), min(cx + 2, w)):
                    g = _grad_at(lp, ap, bp, yy, xx)
                    if g < best:
                        best = g
                        by = yy
                        bx = xx
            s = i * nx + j
            cen[s, 0] = lp[by, bx]
            cen[s, 1] = ap[by, bx]
            cen[s, 2] = bp[by, bx]
            cen[s, 3] = by
            cen[s, 4] = bx
    return cen


@numba.njit(cache=True, fastmath=_FAST, inline="always")
def _three_seeds(lr, ar, br, xf, bd, bs, lo, hi, hi_pad, masked, sw,
                 sa, la, aa, ba, xa, ea, sb, lb, ab, bb, xb, eb,
                 sc, lc, ac, bc, xc, ec):
    """Assignment step for pixels ``lo..hi-1`` of one row against three seeds (Eq. 5,
    squared: d = w dy^2 + (sqrt(w) x - sqrt(w) cx)^2 + dL^2 + da^2 + db^2, with
    ``xf = sqrt(w) x`` and ``sw = sqrt(w)``). The colour term is expanded,
    ``|p - c|^2 = |p|^2 - 2 p.c + |c|^2``, and the pixel's own ``|p|^2``, the same for
    every seed, dropped: each seed costs three multiply-adds for colour (``la, aa, ba``
    are ``-2 c``, ``ea`` holds ``w dy^2 + |c|^2``) instead of three subtractions and three
    multiply-adds; ``bd`` then holds ``d - |p|^2``. (In float32 that moves a distance by
    ~1e-3 for L*a*b* magnitudes ~100, far below any real difference between two seeds.)
    The loop runs to ``hi_pad``, pixels past
    ``hi`` are masked out when ``masked`` (compared in ``xf`` units: no int-to-float
    conversion in the loop). The unsigned index has no wrap-around check, so LLVM
    vectorises the loop."""
    f_lo = sw * (np.float32(lo) - np.float32(0.5))
    f_hi = sw * (np.float32(hi) - np.float32(0.5))
    for x in range(np.uint64(lo), np.uint64(hi_pad)):
        pl_ = lr[x]
        pa_ = ar[x]
        pb_ = br[x]
        px = xf[x]
        r = px - xa
        d1 = ea + pl_ * la + pa_ * aa + pb_ * ba + r * r
        r = px - xb
        d2 = eb + pl_ * lb + pa_ * ab + pb_ * bb + r * r
        r = px - xc
        d3 = ec + pl_ * lc + pa_ * ac + pb_ * bc + r * r
        best = bd[x]
        lab = bs[x]
        if masked:
            inside = (px > f_lo) & (px < f_hi)
            m = (d1 < best) & inside
            best = d1 if m else best
            lab = sa if m else lab
            m = (d2 < best) & inside
            best = d2 if m else best
            lab = sb if m else lab
            m = (d3 < best) & inside
            best = d3 if m else best
            lab = sc if m else lab
        else:
            m = d1 < best
            best = d1 if m else best
            lab = sa if m else lab
            m = d2 < best
            best = d2 if m else best
            lab = sb if m else lab
            m = d3 < best
            best = d3 if m else best
            lab = sc if m else lab
        bd[x] = best
        bs[x] = lab


@numba.njit(cache=True, parallel=True, fastmath=_FAST)
def _assign_accumulate(lp, ap, bp, cen, rows, cols, xf, weight, labels, part,
                       accumulate, fix_islands):
    """One fused SLIC pass: assignment (Eq. 5) + centre sums, parallel over cell rows.

    ``part[ci, r * nx + j]`` receives the sums (L, a, b, y, x, count) of the pixels of
    cell row ``ci`` assigned to seed ``(ci - 1 + r, j)``, ``r`` in 0..2.
    """
    h, w = lp.shape
    ny = rows.shape[0] - 1
    nx = cols.shape[0] - 1
    wgt = np.float32(weight)
    sw = np.float32(np.sqrt(weight))  # xf holds sqrt(weight) * x
    m2 = np.float32(-2.0)
    cn = np.empty(cen.shape[0], dtype=np.float32)  # |c|^2 of every seed's colour
    for k in range(cen.shape[0]):
        cn[k] = cen[k, 0] * cen[k, 0] + cen[k, 1] * cen[k, 1] + cen[k, 2] * cen[k, 2]
    for ci in prange(ny):
        acc = part[ci]
        acc[:] = 0.0
        ia = max(ci - 1, 0)
        ic = min(ci + 1, ny - 1)
        base = (ci - 1) * nx
        bd = np.empty(w, dtype=np.float32)
        bnd = np.empty(w + 1, dtype=np.int64)
        for y in range(rows[ci], rows[ci + 1]):
            fy = np.float32(y)
            lr = lp[y]
            ar = ap[y]
            br = bp[y]
            bs = labels[y]
            for x in range(w):
                bd[x] = _BIG
            for j in range(nx):
                sa = np.int32(ia * nx + j)
                sb = np.int32(ci * nx + j)
                sc = np.int32(ic * nx + j)
                lo = cols[max(j - 1, 0)]
                hi = cols[min(j + 2, nx)]
                # a short run is padded to a multiple of 8 pixels (the SIMD width), so no
                # scalar remainder loop runs; the padding pixels (in the next cells, out of
                # these seeds' window) are masked out
                pad = 0
                if hi - lo < 64:
                    pad = min(w, hi + (lo - hi) % 8) - hi
                la = m2 * cen[sa, 0]
                aa = m2 * cen[sa, 1]
                ba = m2 * cen[sa, 2]
                xa = sw * cen[sa, 4]
                t = fy - cen[sa, 3]
                ea = wgt * t * t + cn[sa]
                lb = m2 * cen[sb, 0]
                ab = m2 * cen[sb, 1]
                bb = m2 * cen[sb, 2]
                xb = sw * cen[sb, 4]
                t = fy - cen[sb, 3]
                eb = wgt * t * t + cn[sb]
                lc = m2 * cen[sc, 0]
                ac = m2 * cen[sc, 1]
                bc = m2 * cen[sc, 2]
                xc = sw * cen[sc, 4]
                t = fy - cen[sc, 3]
                ec = wgt * t * t + cn[sc]
                if pad > 0:  # two copies of the loop: the unpadded one has no mask
                    _three_seeds(lr, ar, br, xf, bd, bs, lo, hi, hi + pad, True, sw,
                                 sa, la, aa, ba, xa, ea, sb, lb, ab, bb, xb, eb,
                                 sc, lc, ac, bc, xc, ec)
                else:
                    _three_seeds(lr, ar, br, xf, bd, bs, lo, hi, hi, False, sw,
                                 sa, la, aa, ba, xa, ea, sb, lb, ab, bb, xb, eb,
                                 sc, lc, ac, bc, xc, ec)
            if not accumulate:
                continue
            # fused update: find the runs of equal labels along the row (branch-free),
            # then add each run's sums (the row's planes are still in cache)
            nb = 1
            bnd[0] = 0
            for x in range(1, w):
                bnd[nb] = x
                nb += bs[x] != bs[x - 1]
            bnd[nb] = w
            for r in range(nb):
                x0 = bnd[r]
                x1 = bnd[r + 1]
                n = x1 - x0
                q = np.uint64(bs[x0] - base)  # seed (ci - 1 + rr, j) -> rr * nx + j
                s0 = np.float32(0.0)
                s1 = np.float32(0.0)
                s2 = np.float32(0.0)
                for x in range(x0, x1):
                    s0 += lr[x]
                    s1 += ar[x]
                    s2 += br[x]
                acc[q, 0] += s0
                acc[q, 1] += s1
                acc[q, 2] += s2
                acc[q, 3] += y * n
                acc[q, 4] += 0.5 * n * (x0 + x1 - 1)
                acc[q, 5] += n
        if fix_islands:
            _fix_islands(lp, ap, bp, cen, wgt, labels, rows[ci] + 1, rows[ci + 1] - 1)


@numba.njit(cache=True, nogil=True, inline="always")
def _fix_islands(lp, ap, bp, cen, wgt, labels, y_lo, y_hi):
    """Rows ``y_lo..y_hi-1`` (whose neighbour rows are final): a pixel whose four
    neighbours all carry other labels, a one-pixel fragment, takes the neighbouring label
    whose centre is nearest in the distance of Eq. 5. (A cheap part of the connectivity
    step, done where the rows are in cache; it removes most of SLIC's fragments.)"""
    w = labels.shape[1]
    for y in range(y_lo, y_hi):
        up = labels[y - 1]
        row = labels[y]
        dn = labels[y + 1]
        for x in range(1, w - 1):
            lab = row[x]
            if lab == row[x - 1] or lab == row[x + 1] or lab == up[x] or lab == dn[x]:
                continue
            best = lab
            best_d = np.inf
            for c in (row[x - 1], row[x + 1], up[x], dn[x]):
                dl = lp[y, x] - cen[c, 0]
                da = ap[y, x] - cen[c, 1]
                db = bp[y, x] - cen[c, 2]
                dy = np.float32(y) - cen[c, 3]
                dx = np.float32(x) - cen[c, 4]
                d = dl * dl + da * da + db * db + wgt * (dy * dy + dx * dx)
                if d < best_d:
                    best_d = d
                    best = c
            row[x] = best


@numba.njit(cache=True, nogil=True)
def _update_centres(cen, part):
    """New centres = means of the assigned pixels; an empty cluster keeps its centre."""
    ny = part.shape[0]
    nx = part.shape[1] // 3
    t = np.empty(6)
    for i in range(ny):
        for j in range(nx):
            t[:] = 0.0
            for r in range(3):
                b = i + 1 - r  # the cell row in which seed row i has offset r
                if 0 <= b < ny:
                    for c in range(6):
                        t[c] += part[b, r * nx + j, c]
            if t[5] > 0.0:
                s = i * nx + j
                for c in range(5):
                    cen[s, c] = t[c] / t[5]


@numba.njit(cache=True)
def _slic_kernel(lab, ny, nx, weight, n_iter, lp, ap, bp, labels):
    """SLIC on an L*a*b* image into ``labels``; ``lp, ap, bp`` are work arrays (allocated
    by the caller with NumPy, whose large allocations use huge pages: page-faulting 25 MB
    of fresh 4 kB pages costs about a k-means iteration)."""
    _planes(lab, lp, ap, bp, np.empty(lab.shape[0], np.float32))
    _slic_iterate(ny, nx, weight, n_iter, lp, ap, bp, labels)


@numba.njit(cache=True)
def _slic_iterate(ny, nx, weight, n_iter, lp, ap, bp, labels):
    """:func:`_slic_kernel` after :func:`_planes`."""
    h, w = lp.shape
    rows = _cell_bounds(h, ny)
    cols = _cell_bounds(w, nx)
    xf = (np.sqrt(weight) * np.arange(w)).astype(np.float32)
    cen = _init_seeds(lp, ap, bp, rows, cols)
    part = np.zeros((ny, 3 * nx, 6), dtype=np.float64)
    for it in range(n_iter):
        last = it + 1 == n_iter
        _assign_accumulate(lp, ap, bp, cen, rows, cols, xf, weight, labels, part,
                           not last, last)
        if not last:
            _update_centres(cen, part)


_WORK = threading.local()


def _work_arrays(h, w):
    """The L*, a*, b* planes and the row sums (``_slic_kernel``'s work arrays, ~25 MB at
    1920x1080), kept per thread for the last image size: every element is overwritten
    before it is read, and fresh memory would cost the kernel's page faults and zeroing
    of 25 MB on every call (~3 ms at 1080p)."""
    arrays = getattr(_WORK, "arrays", None)
    if arrays is None or arrays[0].shape != (h, w):
        arrays = (np.empty((h, w), np.float32), np.empty((h, w), np.float32),
                  np.empty((h, w), np.float32), np.empty(h, np.float32))
        _WORK.arrays = arrays
    return arrays


#: slic()'s defaults (scikit-image's), for callers of :func:`slic_lab`.
DEFAULTS = dict(compactness=10.0, max_num_iter=10, min_size_factor=0.5)


def slic(image, *, n_segments: int = 2000, compactness: float = DEFAULTS["compactness"],
         max_num_iter: int = DEFAULTS["max_num_iter"], min_size_factor: float = DEFAULTS["min_size_factor"],
         seed: int = 0,
         lab=None, enforce_connectivity: bool = True) -> np.ndarray:
    """SLIC superpixels of a scene-linear RGB image (numba, parallel).

    Parameters
    ----------
    image : (H, W, 3) float ndarray
        Scene-linear Rec.709 RGB; float32 preferred (other float dtypes are converted).
        Distances are measured in CIE L*a*b* computed from it. Not modified.
    n_segments : int, optional
        Approximate number of superpixels ``K``, ``1 <= K <= H * W``. The seed grid has
        ``round(H / S) x round(W / S)`` cells with ``S = sqrt(H * W / K)``.
    compactness : float, optional
        ``m`` of Eq. 5 (> 0), in L*a*b* units: the colour distance that weighs as much as
        a spatial distance of one grid interval ``S``. Larger is more compact. Default 10.
    max_num_iter : int, optional
        Number of k-means iterations (>= 1), always all of them (no early stop).
        Default 10, as in scikit-image.
    min_size_factor : float, optional
        Connected fragments smaller than ``min_size_factor * H * W / K`` pixels are
        merged into a neighbour, ``0 <= min_size_factor <= 1``. Default 0.5, as in
        scikit-image.
    seed : int, optional
        Accepted for the common :func:`~depthkey.superpixels.segment` interface; SLIC is
        deterministic (grid seeding) and does not use it.
    lab : (H, W, 3) float ndarray, optional
        ``depthkey.color.rgb_to_lab(image)``, if the caller already has it (skips the
        conversion; not checked against ``image`` beyond its shape). Not modified.
    enforce_connectivity : bool, optional
        Run the connectivity step (default True, as in scikit-image). With False the labels
        are the k-means assignment as it is: a label may have several fragments, and labels
        of seeds that won no pixel are absent (the values stay below the seed count).

    Returns
    -------
    labels : (H, W) int32 ndarray
        Labels ``0..n-1``; each label is one 4-connected region (``enforce_connectivity``).

    Raises
    ------
    ParameterError
        Bad ``image`` or ``lab`` (shape, dtype, NaN/inf) or an out-of-range parameter.

    Notes
    -----
    Eq. 5 of Hach et al. [1]_ prints SLIC's distance as the sum ``D_lab + (m / S) D_xy``;
    this implementation uses the distance of the SLIC paper [2]_ (its Eq. 3, also
    scikit-image's), ``D = sqrt(d_lab^2 + (d_xy / S)^2 m^2)``, minimised as its square.
    Each pixel is compared with the seeds of the 3x3 grid cells around its own cell,
    which covers SLIC's 2S x 2S search window of every seed near it [3]_. The result is
    deterministic and independent of the number of threads. Pixel coordinates are pixel
    indices (the +0.5 centre offset cancels in every distance).

    ``skimage.segmentation.slic`` rescales its input to [0, 1] first, so on the same
    L*a*b* image (``convert2lab=False``) its ``compactness`` equals ``m / (lab.max() -
    lab.min())``. At 1920x1080 with the same ``n_segments`` and ``max_num_iter``, this
    implementation measured ~20x (2,000 superpixels) and ~15x (14,000) faster than
    scikit-image's on one core (82 / 111 ms), with boundary recall at least as high;
    two cores run the parallel passes (all but union-find and the merging of the
    connectivity step, ~8 ms) on both (``benchmarks/bench_superpixels_speed.py``).

    ============  ==================================================================
    **Domain**    ``image``: scene-linear Rec.709, any finite float (values above 1
                  allowed); ``lab``: CIE L*a*b* (D65), L* in [0, 100+]
    **Range**     int32 labels ``0..n-1``, ``n`` about ``n_segments``
    ============  ==================================================================

    References
    ----------
    .. [1] T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
       Superpixels", Electronic Imaging 2016, Eq. 5.
    .. [2] R. Achanta, A. Shaji, K. Smith, A. Lucchi, P. Fua, S. Suesstrunk, "SLIC
       Superpixels Compared to State-of-the-Art Superpixel Methods", IEEE TPAMI 34(11),
       2012, Algorithm 1 and Eq. 3.
    .. [3] C. Y. Ren, I. Reid, "gSLIC: a real-time implementation of SLIC superpixel
       segmentation", University of Oxford, 2011 (per-pixel assignment).
    """
    where = "slic"
    img = validate_image(image, where)
    h, w, _ = img.shape
    n_segments = validate_n_segments(n_segments, img.shape, where)
    m = validate_positive(compactness, "compactness", where)
    max_num_iter = validate_int(max_num_iter, "max_num_iter", where, minimum=1)
    min_size_factor = validate_fraction(min_size_factor, "min_size_factor", where)
    if not isinstance(enforce_connectivity, (bool, np.bool_)):
        raise ParameterError(f"{where}: enforce_connectivity must be a bool, got {enforce_connectivity!r}")
    validate_int(seed, "seed", where)
    lab_img = validate_lab(lab, img, where, check_finite=False)  # finiteness: below, on the work arrays

    return slic_lab(lab_img, n_segments, m, max_num_iter, min_size_factor, enforce_connectivity,
                    check_finite=lab is not None, where=where)


def slic_lab(lab_img, n_segments, compactness, max_num_iter, min_size_factor, enforce_connectivity,
             *, check_finite=True, where="slic"):
    """:func:`slic` on an L*a*b* image, its arguments already validated.

    For callers that made ``lab_img`` themselves (C-contiguous float32, from a finite image:
    ``check_finite=False`` skips the NaN/inf test) and checked the parameters; the result is
    :func:`slic`'s.
    """
    h, w, _ = lab_img.shape
    ny, nx = _grid(h, w, n_segments)
    k = ny * nx
    step = math.sqrt(h * w / k)  # grid interval S
    # dynamic scheduling, one cell row per chunk: a thread that the OS preempts (on a
    # shared machine) then holds up the end of a pass by one cell row, not half the image
    labels = np.empty((h, w), dtype=np.int32)
    lp, ap, bp, rowsum = _work_arrays(h, w)
    with chunksize(1):
        _planes(lab_img, lp, ap, bp, rowsum)
        if check_finite and not all_finite(rowsum):
            # a NaN / inf in a row makes the row's sum non-finite (so does an overflow
            # of absurd finite values): the exact check and its message
            validate_image(lab_img, f"{where} (lab)")
        _slic_iterate(ny, nx, (compactness / step) ** 2, max_num_iter, lp, ap, bp, labels)
    # connectivity step (_common.enforce_connectivity: a fragment's mean colour from the
    # L*a*b* image, summed over the runs of the fragments that take part); painted in place
    if enforce_connectivity:
        connectivity_in_place(labels, int(float(min_size_factor) * h * w / k), lab_img)
    return labels
