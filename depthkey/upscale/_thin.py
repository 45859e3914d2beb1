"""Surfaces behind thin structures, de-biased (used by the superpixel upscaler).

A structure thinner than a ToF pixel -- hair strands, wires, twigs, a fence -- in front of a
surface is never a superpixel of its own and never fills a ToF footprint, so no sample
measures it. But every sample it crosses mixes it in: the returns of its pixels add to the
surface's (Hach et al. 2016, Fig. 2), and the sample reads nearer than the surface, by an
amount that grows with the share of the footprint it covers. Behind a head of hair all the
samples of a region are pulled forward alike (on the sample plate: the backdrop at 3.0 m
reads 2.92-2.94 m over an area of 12 x 16 ToF pixels), the superpixels there have nothing
else to vote for, and the whole region comes out at a depth that belongs to nothing.

The RGB frame sees the strands. Where a thin-line detector marks the pixels of thin
structures (a black-hat and a white-hat of the L* channel, with a structuring element under
half a footprint wide, thresholded far above the image's median response), each sample's
share ``f`` of marked pixels is known, and within a small window of samples on one surface
the measured depths follow

    z_s = z0 + gx * dx + gy * dy + beta * f_s

(a plane for the surface, plus the pull of the thin structures: a first-order, amplitude-free
form of the phasor sum, which holds while the pull is small). The fitted ``z0`` is the
surface at the centre sample with no thin structure in front of it. The correction
``z0 - zbar`` (``zbar`` the upscaler's depth over the centre footprint's unmarked pixels) is
accepted only where

* the upscaler's output over the whole window lies within ``3 sigma_rel z`` of the centre's:
  no depth edge in the window (at an edge the marked pixels follow the edge, and the
  regression would read the edge's mixing as a thin structure's), and the marked pixels were
  not already given a depth of their own (then the mixing is already explained);
* ``beta`` is negative (the structures are in front), at least ``3 sigma_rel z`` and at
  least ``THIN_TSTAT`` standard errors from 0 (texture that happens to be marked has no
  depth of its own: ``beta`` ~ 0), and ``z0`` lies behind ``zbar``: the surface is pushed
  back, never pulled forward;
* at least ``THIN_SUPPORT`` of the 8 neighbouring samples are accepted too (a region of
  thin structures, not one sample's noise).

A superpixel then moves by the mean correction of its pixels in tested samples (those whose
window passed the first test; an untested sample's pixels do not count). A superpixel with
no pixel in a tested sample -- next to a depth edge, e.g. the backdrop beside the head in
front of which the hair hangs -- takes the pixel-weighted mean shift of its tested adjacent
superpixels on the same surface (within ``3 sigma_rel z``), for :data:`THIN_SPREAD` rounds.
Its surface keeps its shape. The thin structures' own pixels keep the surface's depth: the
samples do not say where each strand is at the pixel, and the detector marks texture too.

Measured on the benchmark (``benchmarks/results/superpixel_upscale.md``, rows ``default``
and ``default-thin``); the thresholds were chosen on the sample plate and checked on the
re-simulated captures.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["footprint_bounds", "l8_of", "thin_mask", "thin_shifts"]

#: Acceptance of a window's correction: ``|beta|`` in standard errors.
THIN_TSTAT = 3.0
#: Accepted 8-neighbours an accepted sample needs.
THIN_SUPPORT = 3
#: Half-width of the regression window, samples (5 x 5).
THIN_WINDOW = 2
#: Detector threshold: median + this many robust standard deviations of the response.
THIN_THRESHOLD = 3.0
#: Depth tolerances of the window (edges, ``beta``), in noise stds ``sigma_rel * z``.
THIN_SIGMAS = 3.0
#: Rounds in which untested superpixels take their tested same-surface neighbours' shift.
THIN_SPREAD = 2


def _structuring(footprint: float):
    import cv2

    se = max(3, int(round(footprint / 2.4)) | 1)
    return cv2.getStructuringElement(cv2.MORPH_RECT, (se, se))


@njit(cache=True, inline="always")
def l8_of(lightness):  # pragma: no cover - numba
    """L* (float32) quantised to 8 bits: ``L* * 2.55``, rounded, clipped to 0..255 (NaN: 0)."""
    v = lightness * np.float32(2.55) + np.float32(0.5)
    return np.uint8(0) if not v > 0 else (np.uint8(255) if v >= 255 else np.uint8(v))


@njit(cache=True, parallel=True)
def _to_u8(lightness):  # pragma: no cover - numba
    H, W = lightness.shape
    out = np.empty((H, W), np.uint8)
    for y in prange(H):
        for x in range(W):
            out[y, x] = l8_of(lightness[y, x])
    return out


@njit(cache=True, inline="always")
def _hist_quantile(hist, rank):  # pragma: no cover - numba
    """The smallest bin whose cumulative count reaches ``rank``."""
    c = 0
    for v in range(hist.size):
        c += hist[v]
        if c >= rank:
            return v
    return hist.size - 1


@njit(cache=True)
def _threshold(resp):  # pragma: no cover - numba
    """Median + THIN_THRESHOLD robust stds of the response over every 4th pixel of every 4th
    row (a 256-bin histogram: the responses are 8-bit)."""
    hist = np.zeros(256, np.int64)
    H, W = resp.shape
    n = 0
    for y in range(0, H, 4):
        for x in range(0, W, 4):
            hist[resp[y, x]] += 1
            n += 1
    half = (n + 1) // 2
    med = _hist_quantile(hist, half)
    dev = np.zeros(256, np.int64)
    for v in range(256):
        dev[abs(v - med)] += hist[v]
    mad = _hist_quantile(dev, half)
    return med + THIN_THRESHOLD * 1.4826 * max(mad, 0.5)


def _response(lightness: np.ndarray, footprint: float):
    """max(black-hat, white-hat) of L* at 8 bits (``lightness``: L* as float, or already
    quantised as uint8 ``L* * 2.55``), and its threshold."""
    import cv2

    ker = _structuring(footprint)
    if lightness.dtype == np.uint8:
        l8 = np.ascontiguousarray(lightness)
    else:
        l8 = _to_u8(lightness if lightness.dtype == np.float32 else lightness.astype(np.float32))
    resp = cv2.max(cv2.morphologyEx(l8, cv2.MORPH_BLACKHAT, ker), cv2.morphologyEx(l8, cv2.MORPH_TOPHAT, ker))
    return resp, _threshold(resp)


def thin_mask(lightness: np.ndarray, footprint: float) -> np.ndarray:
    """Pixels of structures thinner than half a ToF footprint: (H, W) bool.

    ``lightness`` is CIE L* (0..100), quantised to 8 bits (0.4 L* steps). A black-hat and a
    white-hat (morphological closing / opening minus the image) with a square structuring
    element of ``footprint / 2.4`` pixels (odd, at least 3) respond to dark and bright lines
    narrower than it; a pixel is marked where either response exceeds the median response by
    :data:`THIN_THRESHOLD` robust standard deviations (1.4826 MAD, at least 0.5 L* steps, over
    every 4th pixel of every 4th row).
    """
    resp, thr = _response(lightness, footprint)
    return resp > thr


def footprint_bounds(shape, sample_shape):
    """The nearest-sample footprints of a ``(h, w)`` sample grid on an ``(H, W)`` raster: sample
    ``(i, j)`` holds the pixel rows ``row0[i]:row0[i + 1]`` and columns ``col0[j]:col0[j + 1]``
    (a pixel belongs to the sample its centre falls in). Returns ``(row0, col0)``, int64."""
    (H, W), (h, w) = shape, sample_shape
    ix = np.minimum(((np.arange(W) + 0.5) * (w / W)).astype(np.int64), w - 1)
    iy = np.minimum(((np.arange(H) + 0.5) * (h / H)).astype(np.int64), h - 1)
    row0 = np.searchsorted(iy, np.arange(h + 1)).astype(np.int64)
    col0 = np.searchsorted(ix, np.arange(w + 1)).astype(np.int64)
    return row0, col0


@njit(cache=True, parallel=True)
def _footprints(out, resp, thr, row0, col0):  # pragma: no cover - numba
    """Per ToF sample (nearest footprints: sample (i, j) holds the pixel rows
    ``row0[i]:row0[i+1]`` and columns ``col0[j]:col0[j+1]``): share of marked pixels (a
    response above the integer ``thr``), mean output over the unmarked ones, min / max
    output over all (NaN ignored)."""
    h = row0.size - 1
    w = col0.size - 1
    share = np.zeros((h, w))
    zbar = np.full((h, w), np.nan)
    zmin = np.full((h, w), np.inf)
    zmax = np.full((h, w), -np.inf)
    for i in prange(h):
        for j in range(w):
            cnt = 0
            thin = 0
            s = 0.0
            k = 0
            lo = np.inf
            hi = -np.inf
            for y in range(row0[i], row0[i + 1]):
                for x in range(col0[j], col0[j + 1]):
                    z = out[y, x]
                    m = np.int64(resp[y, x] > thr)  # branch-free: marks are noisy
                    thin += m
                    cnt += 1
                    if z == z:
                        s += z * (1 - m)
                        k += 1 - m
                        lo = min(lo, z)
                        hi = max(hi, z)
            if cnt > 0:
                share[i, j] = thin / cnt
            if k > 0:
                zbar[i, j] = s / k
            zmin[i, j] = lo
            zmax[i, j] = hi
    return share, zbar, zmin, zmax


@njit(cache=True, inline="always")
def _solve4(X, b, Xi):  # pragma: no cover - numba
    """Gauss-Jordan with partial pivoting: Xi = X^-1 (X is overwritten); False if singular."""
    for p in range(4):
        for q in range(4):
            Xi[p, q] = 1.0 if p == q else 0.0
    for c in range(4):
        piv = c
        for r in range(c + 1, 4):
            if abs(X[r, c]) > abs(X[piv, c]):
                piv = r
        if abs(X[piv, c]) < 1e-9:
            return False
        if piv != c:
            for q in range(4):
                X[c, q], X[piv, q] = X[piv, q], X[c, q]
                Xi[c, q], Xi[piv, q] = Xi[piv, q], Xi[c, q]
        d = 1.0 / X[c, c]
        for q in range(4):
            X[c, q] *= d
            Xi[c, q] *= d
        for r in range(4):
            if r != c:
                m = X[r, c]
                if m != 0.0:
                    for q in range(4):
                        X[r, q] -= m * X[c, q]
                        Xi[r, q] -= m * Xi[c, q]
    return True


@njit(cache=True, parallel=True)
def _windows(depth, share, zbar, zmin, zmax, sigma_rel, r, sigmas, tstat, min_ptp):  # pragma: no cover - numba
    """Per sample: the accepted correction ``z0 - zbar`` of its window's regression, or 0, and
    whether the window was usable (no depth edge, at least 10 valid samples): a usable window
    whose share of thin structure does not vary by ``min_ptp`` is tested and gets 0."""
    h, w = depth.shape
    delta = np.zeros((h, w))
    tested = np.zeros((h, w), np.bool_)
    for i in prange(h):
        X = np.zeros((4, 4))
        b = np.zeros(4)
        row = np.zeros(4)
        Xi = np.zeros((4, 4))
        c = np.zeros(4)
        for j in range(w):
            zt = zbar[i, j]
            if not (np.isfinite(zt) and np.isfinite(depth[i, j])):
                continue
            tol = sigmas * sigma_rel * zt
            y0, y1 = max(i - r, 0), min(i + r + 1, h)
            x0, x1 = max(j - r, 0), min(j + r + 1, w)
            ok = True
            fmin, fmax = 1.0, 0.0
            for y in range(y0, y1):
                for x in range(x0, x1):
                    if zmin[y, x] < zt - tol or zmax[y, x] > zt + tol:
                        ok = False
                    fmin = min(fmin, share[y, x])
                    fmax = max(fmax, share[y, x])
            if not ok:
                continue
            if fmax - fmin < min_ptp:  # usable, and no varying thin structure: no correction
                tested[i, j] = True
                continue
            X[:] = 0.0
            b[:] = 0.0
            n = 0
            for y in range(y0, y1):
                for x in range(x0, x1):
                    z = depth[y, x]
                    if not np.isfinite(z) or not np.isfinite(zbar[y, x]):
                        continue
                    row[0] = 1.0
                    row[1] = x - j
                    row[2] = y - i
                    row[3] = share[y, x]
                    for p in range(4):
                        b[p] += row[p] * z
                        for q in range(4):
                            X[p, q] += row[p] * row[q]
                    n += 1
            if n < 10 or not _solve4(X, b, Xi):
                continue
            tested[i, j] = True
            for p in range(4):
                c[p] = Xi[p, 0] * b[0] + Xi[p, 1] * b[1] + Xi[p, 2] * b[2] + Xi[p, 3] * b[3]
            rss = 0.0
            for y in range(y0, y1):
                for x in range(x0, x1):
                    z = depth[y, x]
                    if not np.isfinite(z) or not np.isfinite(zbar[y, x]):
                        continue
                    e = z - (c[0] + c[1] * (x - j) + c[2] * (y - i) + c[3] * share[y, x])
                    rss += e * e
            v = rss / (n - 4) * Xi[3, 3]
            se = np.sqrt(v) if v > 0.0 else 0.0
            beta = c[3]
            if beta >= 0.0 or -beta < tol or -beta < tstat * se or c[0] <= zt:
                continue
            delta[i, j] = c[0] - zt
    return delta, tested


@njit(cache=True, inline="always")
def _add_runs(labels, y0, y1, x0, x1, d, s, k, with_s):  # pragma: no cover - numba
    """Add a footprint's pixels per label to ``k``, or (``with_s``) ``d`` times them to ``s``."""
    for y in range(y0, y1):
        row = labels[y]
        x = x0
        while x < x1:  # the runs of one label along the row: a product, not a sum per pixel
            lab = row[x]
            e = x + 1
            while e < x1 and row[e] == lab:
                e += 1
            if with_s:
                s[lab] += d * (e - x)
            else:
                k[lab] += e - x
            x = e


@njit(cache=True)
def _label_shifts(labels, row0, col0, delta, tested, count):  # pragma: no cover - numba
    """Per superpixel, the mean of its samples' corrections over its pixels in tested samples,
    and whether it has any such pixel (``count``: every superpixel's pixels).

    The footprints tile the raster, so a superpixel's pixels in tested samples are its count
    less those in untested ones, and only the few untested samples and those with a
    correction are walked (the sums of the corrections in raster order, as over all)."""
    h, w = delta.shape
    n = count.size
    s = np.zeros(n)
    off = np.zeros(n, np.int64)  # pixels in untested samples
    for i in range(h):
        for j in range(w):
            if not tested[i, j]:
                _add_runs(labels, row0[i], row0[i + 1], col0[j], col0[j + 1], 0.0, s, off, False)
            elif delta[i, j] != 0.0:
                _add_runs(labels, row0[i], row0[i + 1], col0[j], col0[j + 1], delta[i, j], s, off[:0], True)
    known = np.empty(n, np.bool_)
    for lab in range(n):
        kk = count[lab] - off[lab]
        known[lab] = kk > 0
        if kk > 0:
            s[lab] /= kk
    return s, known


@njit(cache=True)
def _spread(shifts, known, z0, count, nb, n_nb, sigma_rel, sigmas, iterations):  # pragma: no cover - numba
    """Superpixels none of whose samples could be tested (a depth edge in every window: next
    to the head in front of the hair) take the pixel-weighted mean shift of their tested
    adjacent superpixels on the same surface (depths within ``sigmas sigma_rel z``), for
    ``iterations`` rounds (Jacobi)."""
    n = shifts.size
    for _ in range(iterations):
        new = shifts.copy()
        got = known.copy()
        for i in range(n):
            if known[i] or not np.isfinite(z0[i]):
                continue
            tol = sigmas * sigma_rel * z0[i]
            num = 0.0
            den = 0.0
            for t in range(n_nb[i]):
                j = nb[i, t]
                if known[j] and abs(z0[j] - z0[i]) < tol:
                    num += count[j] * shifts[j]
                    den += count[j]
            if den > 0:
                new[i] = num / den
                got[i] = True
        shifts = new
        known = got
    return shifts


@njit(cache=True)
def _apply(out, labels, pbox, shifts):  # pragma: no cover - numba
    for lab in range(shifts.size):
        if shifts[lab] == 0.0:
            continue
        sh = np.float32(shifts[lab])
        for y in range(pbox[lab, 0], pbox[lab, 1] + 1):
            for x in range(pbox[lab, 2], pbox[lab, 3] + 1):
                if labels[y, x] == lab:
                    out[y, x] += sh


def thin_shifts(out, labels, lightness, depth, sigma_rel, z0, count, pbox, adjacency):
    """Undo the pull of thin structures on the surfaces behind them, in place (module notes).

    Parameters
    ----------
    out : (H, W) float32
        The upscaler's painted depth, metres; the moved superpixels are shifted in place.
    labels : (H, W) int32
        Its superpixels, 0..n-1, at the output raster.
    lightness : (H, W) float32 or uint8
        CIE L* of the frame, or L* quantised to 8 bits (``L* * 2.55``, rounded).
    depth : (h, w) float32
        The registered ToF depth, NaN = invalid (flying samples may be left in: windows at
        depth edges are never used).
    sigma_rel : float
        The ToF's relative noise.
    z0 : (n,) float
        Every superpixel's depth at its centroid (NaN: none).
    count, pbox : (n,) and (n, 4) int64
        Pixel count and bounding box (row min, row max, column min, column max, inclusive)
        of every superpixel.
    adjacency : ((n, cap) int32, (n,) int32)
        The adjacent superpixels of each and their number.

    Returns
    -------
    shifts : (n,) float64
        Metres added to each superpixel's surface (0 for most).
    """
    H, W = out.shape
    h, w = depth.shape
    n = count.size
    resp, thr = _response(lightness, W / w)
    row0, col0 = footprint_bounds((H, W), (h, w))
    share, zbar, zmin, zmax = _footprints(out, resp, int(np.floor(thr)), row0, col0)
    delta, tested = _windows(depth.astype(np.float64), share, zbar, zmin, zmax, float(sigma_rel), THIN_WINDOW,
                             THIN_SIGMAS, THIN_TSTAT, 0.05)
    acc = delta != 0.0
    if not acc.any():
        return np.zeros(n)
    pad = np.pad(acc, 1).astype(np.int32)
    nb = sum(pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)) - acc
    delta = np.where(acc & (nb >= THIN_SUPPORT), delta, 0.0)
    shifts, known = _label_shifts(labels, row0, col0, delta, tested, count.astype(np.int64))
    shifts = _spread(shifts, known, np.asarray(z0, np.float64), count.astype(np.float64), adjacency[0], adjacency[1],
                     float(sigma_rel), THIN_SIGMAS, THIN_SPREAD)
    _apply(out, labels, pbox, shifts)
    return shifts
