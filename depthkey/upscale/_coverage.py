"""Edges that agree with the ToF samples' readings (used by the superpixel upscaler).

A ToF sample whose footprint straddles a depth edge reads a mixture of the two surfaces (a
flying pixel): the nearer surface ``F`` weighs in by the share ``alpha`` of the footprint it
covers, times its return amplitude. The superpixel estimate never votes with such a sample,
and the depth edge it paints follows the superpixels, which follow the colour edges -- and
where a superpixel straddles the true edge (a finger narrower than a superpixel, the rim of
a bowl against a backdrop of like colour) the painted footprint holds too much of one side.
The mixed reading says how much: it is a measurement of ``alpha``.

For each sample whose footprint, grown by half a footprint, holds two surfaces of the
output (the nearest and the farthest depth, ``F`` and ``B``, apart by more than
:data:`COVERAGE_SIGMAS` noise stds) and whose footprint's pixels all lie within a quarter of
the jump of one of them (a footprint on two surfaces: not on a slope, a third surface or a
hole), the reading ``m`` gives the share of the footprint on ``F``. The returns add as phasors; to
first order in their phase difference the reading is their amplitude-weighted mean depth::

    m = (alpha wF F + (1 - alpha) wB B) / (alpha wF + (1 - alpha) wB),   w = 1 / z^2

(equal albedo: the plate says nothing of the IR albedo, and the RGB luminance is no proxy
for it), so ``alpha = wB (B - m) / (wF (m - F) + wB (B - m))``. With the reading's noise,
``m -+`` :data:`COVERAGE_NOISE` ``sigma_rel m`` bounds the share of ``F`` pixels the
footprint should hold. Where the painted footprint holds fewer ``F`` pixels than the lower
bound, its ``B`` pixels nearest in colour to the ``F`` side (the mean L*a*b* of the window's
``F`` pixels against that of its ``B`` pixels), and only those nearer to ``F``'s colour than
to ``B``'s, join ``F``, up to the bound; above the upper bound, ``F`` pixels join ``B``
likewise. A pixel that moves takes the depth, the superpixel and the confidence of the
nearest pixel of its new side. The count alone never moves a pixel: the colour picks which
ones move, and a pixel whose colour sides with where it is stays.

One pass over the samples, after the edge refinement (and in the preview after the paint):
the even sample rows, then the odd ones, each in parallel and in place (a row reads half a
footprint beyond its own pixel rows, so two rows of one parity never share a pixel). The
footprints are the nearest-sample footprints of the output raster, as in
:mod:`depthkey.upscale._thin`. About 2 ms a 1080p frame.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._thin import footprint_bounds

__all__ = ["coverage_consistent", "footprint_ranges", "nearest_where", "pass_inputs"]

#: ``F`` and ``B`` of a window must lie this many noise stds (``sigma_rel * B``) apart.
COVERAGE_SIGMAS = 6.0
#: Half-width of the reading's interval, in noise stds (``sigma_rel * m``).
COVERAGE_NOISE = 2.0


@njit(cache=True, inline="always")
def _alpha(m, f, b):  # pragma: no cover - numba
    """Share of the footprint on the nearer surface ``f`` that reads ``m`` (weights 1/z^2)."""
    wf = 1.0 / (f * f)
    wb = 1.0 / (b * b)
    num = wb * (b - m)
    den = wf * (m - f) + num
    return num / den if den != 0.0 else -1.0


@njit(cache=True, parallel=True)
def _footprint_range(out, row0, col0):  # pragma: no cover - numba
    """Per sample: min and max of the output over its footprint (NaN ignored: ``min(a, nan)``
    is ``a``). Down the footprint's rows first, along whole pixel rows (vectorised), then
    across each footprint's columns."""
    h = row0.size - 1
    w = col0.size - 1
    W = out.shape[1]
    lo = np.empty((h, w), np.float32)
    hi = np.empty((h, w), np.float32)
    for i in prange(h):
        a = np.full(W, np.inf, np.float32)
        b = np.full(W, -np.inf, np.float32)
        for y in range(row0[i], row0[i + 1]):
            row = out[y]
            for x in range(W):
                z = row[x]
                a[x] = min(a[x], z)
                b[x] = max(b[x], z)
        for j in range(w):
            u = np.float32(np.inf)
            v = np.float32(-np.inf)
            for x in range(col0[j], col0[j + 1]):
                u = min(u, a[x])
                v = max(v, b[x])
            lo[i, j] = u
            hi[i, j] = v
    return lo, hi


#: What :func:`nearest_where` looks for: a depth nearer to ``a`` than to ``b``; one not nearer to
#: ``a`` than to ``b``; one beyond ``a`` (NaN never).
NEARER_A, NOT_NEARER_A, BEYOND_A = 0, 1, 2


@njit(cache=True, inline="always")
def _wanted(z, a, b, kind):  # pragma: no cover - numba
    if kind == BEYOND_A:
        return z > a
    return z == z and ((z - a < b - z) == (kind == NEARER_A))


@njit(cache=True)
def nearest_where(out, y, x, y0, y1, x0, x1, a, b, kind):  # pragma: no cover - numba
    """Raster index of the pixel of the window ``[y0, y1) x [x0, x1)`` nearest to (y, x) whose
    depth is of the ``kind`` asked for (:data:`NEARER_A` ...): (y, x) itself, else the first
    square ring around it that holds one, and in it the nearest (Euclidean; ties in raster
    order); -1 if the window holds none. Shared by the coverage check and the gap pass."""
    W = out.shape[1]
    if _wanted(out[y, x], a, b, kind):
        return y * W + x
    for r in range(1, max(y - y0, y1 - 1 - y, x - x0, x1 - 1 - x) + 1):
        best = np.inf
        bp = -1
        for yy in range(max(y - r, y0), min(y + r + 1, y1)):
            edge_row = yy == y - r or yy == y + r
            step = 1 if edge_row else 2 * r
            xx = x - r
            while xx <= x + r:
                if x0 <= xx < x1 and _wanted(out[yy, xx], a, b, kind):
                    d2 = (yy - y) * (yy - y) + (xx - x) * (xx - x)
                    if d2 < best:
                        best = d2
                        bp = yy * W + xx
                xx += step
        if bp >= 0:
            return bp
    return -1


@njit(cache=True, parallel=True)
def _coverage(out, labels, with_lab, conf, with_conf, lab_img, xw, yw, depth, lo, hi, row0, col0, Ry, Rx, sigma_rel,
              k_edge, k_noise, parity):  # pragma: no cover - numba
    """The pass (module notes) over the sample rows of one ``parity``, in place and in
    parallel: a row writes only its footprints' pixel rows and reads half a footprint beyond
    them, so two rows of one parity never touch the same pixel."""
    H, W = out.shape
    h, w = depth.shape
    moved = np.zeros(h, np.int64)
    for k in prange((h - parity + 1) // 2):
        i = 2 * k + parity
        mF = np.zeros(3)
        mB = np.zeros(3)
        for j in range(w):
            m = depth[i, j]
            if not (m > 0.0):  # NaN / invalid
                continue
            # cheap bound first: the 3x3 samples' footprints hold the grown window
            f3 = np.inf
            b3 = -np.inf
            for ii in range(max(i - 1, 0), min(i + 2, h)):
                for jj in range(max(j - 1, 0), min(j + 2, w)):
                    f3 = min(f3, lo[ii, jj])
                    b3 = max(b3, hi[ii, jj])
            if not (b3 - f3 > k_edge * sigma_rel * b3):
                continue
            r0 = row0[i]
            r1 = row0[i + 1]
            c0 = col0[j]
            c1 = col0[j + 1]
            y0 = max(r0 - Ry, 0)
            y1 = min(r1 + Ry, H)
            x0 = max(c0 - Rx, 0)
            x1 = min(c1 + Rx, W)
            F = np.float32(np.inf)
            B = np.float32(-np.inf)
            for y in range(y0, y1):
                row = out[y]
                for x in range(x0, x1):
                    F = min(F, row[x])  # NaN ignored (min(a, nan) is a)
                    B = max(B, row[x])
            if not (B - F > k_edge * sigma_rel * B):
                continue
            sm = k_noise * sigma_rel * m
            a_lo = _alpha(m + sm, F, B)  # a farther reading: less of F
            a_hi = _alpha(m - sm, F, B)
            if not (a_hi >= 0.0 and a_lo <= 1.0):  # the reading lies outside [F, B]
                continue
            n_px = (r1 - r0) * (c1 - c0)
            n_f = 0
            ok = True
            gap = 0.25 * (B - F)  # a footprint pixel lies within a quarter of the jump of F or B
            for y in range(r0, r1):
                for x in range(c0, c1):
                    z = out[y, x]
                    if not (z - F <= gap or B - z <= gap):
                        ok = False  # a hole, a slope or a third surface: no two-surface footprint
                    elif z - F < B - z:  # nearer to F
                        n_f += 1
            if not ok:
                continue
            if n_f >= a_lo * n_px and n_f <= a_hi * n_px:
                continue  # the painted footprint agrees with the reading
            to_f = n_f < a_lo * n_px
            want = int(np.ceil(a_lo * n_px)) - n_f if to_f else n_f - int(np.floor(a_hi * n_px))
            mF[:] = 0.0
            mB[:] = 0.0
            cF = 0
            cB = 0
            for y in range(y0, y1):
                ly = yw[y]
                for x in range(x0, x1):
                    z = out[y, x]
                    if z != z:
                        continue
                    lx = xw[x]
                    if z - F < B - z:
                        for c in range(3):
                            mF[c] += lab_img[ly, lx, c]
                        cF += 1
                    else:
                        for c in range(3):
                            mB[c] += lab_img[ly, lx, c]
                        cB += 1
            if cF == 0 or cB == 0:
                continue
            for c in range(3):
                mF[c] /= cF
                mB[c] /= cB
            score = np.empty(n_px)
            where = np.empty(n_px, np.int64)
            q = 0
            for y in range(r0, r1):
                ly = yw[y]
                for x in range(c0, c1):
                    z = out[y, x]
                    if (z - F < B - z) == to_f:  # already on the side it would join
                        continue
                    lx = xw[x]
                    dF = 0.0
                    dB = 0.0
                    for c in range(3):
                        v = lab_img[ly, lx, c]
                        dF += (v - mF[c]) ** 2
                        dB += (v - mB[c]) ** 2
                    s = dF - dB if to_f else dB - dF
                    if s < 0.0:  # nearer in colour to the side it would join
                        score[q] = s
                        where[q] = y * W + x
                        q += 1
            if q == 0:
                continue
            order = np.argsort(score[:q], kind="mergesort")  # stable: ties in raster order
            n_mv = min(want, q)
            src = np.empty(n_mv, np.int64)
            for t in range(n_mv):  # the sources first: a moved pixel is no source of another
                p = where[order[t]]
                src[t] = nearest_where(out, p // W, p % W, y0, y1, x0, x1, F, B,
                                       NEARER_A if to_f else NOT_NEARER_A)
            for t in range(n_mv):
                p = where[order[t]]
                y = p // W
                x = p % W
                yy = src[t] // W
                xx = src[t] % W
                out[y, x] = out[yy, xx]
                if with_lab:
                    labels[y, x] = labels[yy, xx]
                if with_conf:
                    conf[y, x] = conf[yy, xx]
            moved[i] += n_mv
    return moved.sum()


def footprint_ranges(out, sample_shape):
    """The nearest and farthest depth of ``out`` (NaN ignored) over each nearest-sample
    footprint of a ``(h, w)`` sample grid: ``(lo, hi)``, (h, w) float32 each. The gap pass and
    the coverage check both start from them; the upscaler measures them once for both when the
    gap pass moves nothing."""
    row0, col0 = footprint_bounds(out.shape, sample_shape)
    return _footprint_range(out, row0, col0)


def pass_inputs(out, labels, conf, xw, yw):
    """What the gap pass and the coverage check hand their kernels besides the frame: the
    work-raster maps (default the identity), and the optional per-pixel labels and confidence
    as ``(present, array)`` (a (1, 1) stand-in when absent: numba wants an array)."""
    H, W = out.shape
    xw = np.arange(W) if xw is None else xw
    yw = np.arange(H) if yw is None else yw
    lab_in = labels if labels is not None else np.zeros((1, 1), np.int32)
    conf_in = conf if conf is not None else np.zeros((1, 1), np.float32)
    return xw, yw, (labels is not None, lab_in), (conf is not None, conf_in)


def coverage_consistent(out, depth, sigma_rel, lab_img, *, labels=None, conf=None, xw=None, yw=None, ranges=None):
    """Move the pixels of mixed footprints to the side their sample's reading asks for, in
    place (module notes).

    Parameters
    ----------
    out : (H, W) float32
        The upscaler's depth, metres (changed in place).
    depth : (h, w) float
        The registered ToF depth, flying samples included (they are the readings used);
        NaN / <= 0 = invalid.
    sigma_rel : float
        The ToF's relative depth noise.
    lab_img : (Hw, Ww, 3) float32
        L*a*b* of the frame at the work raster; ``xw`` / ``yw`` map output columns / rows to
        it (default: the identity, ``lab_img`` at the output raster).
    labels : (H, W) int32, optional
        The output raster's superpixels: a moved pixel takes its source pixel's (in place).
    conf : (H, W) float32, optional
        Per-pixel confidence: a moved pixel takes its source pixel's (in place).
    ranges : ((h, w), (h, w)) float32, optional
        :func:`footprint_ranges` of ``out`` as it is, if already measured.

    Returns
    -------
    int
        The number of pixels moved.
    """
    H, W = out.shape
    h, w = depth.shape
    row0, col0 = footprint_bounds((H, W), (h, w))
    # half a footprint; down the rows at most the smallest footprint's height, so that two
    # sample rows of one parity never share a pixel row (in place, in parallel)
    Rx = max(1, int(round(0.5 * W / w)))
    Ry = max(1, min(int(round(0.5 * H / h)), int(np.diff(row0).min())))
    xw, yw, (with_lab, lab_in), (with_conf, conf_in) = pass_inputs(out, labels, conf, xw, yw)
    lo, hi = _footprint_range(out, row0, col0) if ranges is None else ranges
    z = np.asarray(depth, np.float64)
    n = 0
    for parity in (0, 1):
        n += _coverage(out, lab_in, with_lab, conf_in, with_conf, lab_img, xw, yw, z, lo, hi, row0, col0, Ry, Rx,
                       float(sigma_rel), COVERAGE_SIGMAS, COVERAGE_NOISE, parity)
    return int(n)
