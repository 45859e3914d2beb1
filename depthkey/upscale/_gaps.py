"""Gaps the superpixels filled (used by the superpixel upscaler).

A gap in an object narrower than about two ToF pixels -- the eye of a cup handle, a hole
in a sheet, the space between two fingers -- shows the surface behind it. No ToF sample
measures it: every sample that sees it mixes it with the object around it, so the
flying-sample rejection keeps those samples out of the vote, and the gap's superpixel, with
no vote of its own, takes the depth of the object around it. A key pulled from that depth
has no hole there. But its reading says so: the sample reads farther than the footprint is
painted.

For each valid sample whose reading ``m`` lies more than :data:`GAP_SIGMAS` noise stds
(``sigma_rel * m``) behind the footprint's painted reading ``P`` (its mean depth weighted by
``1 / z^2``, the mixture model of :mod:`depthkey.upscale._coverage`), while no pixel of the
footprint is painted farther than the reading plus :data:`GAP_NOISE` noise stds (a
footprint whose far surface is painted is the coverage check's):

* the surface behind, ``B``, is the output's depth nearest to the footprint's centre,
  within :data:`GAP_REACH` footprints around it, that lies farther than the reading by more
  than :data:`GAP_NOISE` noise stds (none: nothing moves);
* the reading, over its noise interval (``m -+ GAP_NOISE sigma_rel m``), gives the share of
  the footprint on ``B``: ``1 - alpha`` of the coverage check's model, with the footprint's
  nearest painted depth as its own surface ``F``;
* the colour picks the pixels: those of the footprint painted on its own surface (within a
  quarter of the jump ``B - F``; a gap painted at the mixed reading counts as one) that are
  nearer in colour to ``B``'s side than to ``F``'s (the mean L*a*b* of the pixels around the
  footprint on each);
* the reading must agree with their count: all of them move to ``B`` when there are at least
  :data:`GAP_MIN_SHARE` times the fewest and at most :data:`GAP_MAX_RATIO` times the most
  pixels the reading asks for, and none moves otherwise. So the reading alone never moves a
  pixel, and neither does the colour alone; and a gap of one colour opens whole, never as a
  speckle of the pixels whose colour noise happens to rank first;
* a moved pixel takes the depth, superpixel and confidence of the nearest pixel of ``B``'s
  side.

The surface behind must show within two ToF pixels of the gap: a hole deep inside a large
object has nothing to open onto (farther searches moved more wrong pixels than right ones
on the benchmark).

Only gaps, not the opposite case (a reading nearer than its footprint: a small thing in front
the superpixels missed). On the sample plate that case fires between the hand's sticks,
where the painting already misplaces the sticks and the backdrop between them is the sticks'
colour; it moved more pixels wrong than right there, so it is not done.

The decisions are made on the output as it was (in parallel over the flagged samples) and
applied afterwards, so the result does not depend on the order or on the number of threads.
The pass runs before the coverage check, which then sees the gap's edge as a two-surface
footprint. Well under a millisecond a 1080p frame: few samples are flagged.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._coverage import BEYOND_A, _alpha, _footprint_range, nearest_where, pass_inputs
from ._thin import footprint_bounds

__all__ = ["fill_gaps"]

#: The reading must lie this many noise stds (``sigma_rel * m``) behind the painted footprint.
GAP_SIGMAS = 4.0
#: The surface behind lies farther than the reading by this many noise stds; also the
#: half-width of the reading's interval.
GAP_NOISE = 2.0
#: How far (in footprints, around the sample's) the surface behind is looked for.
GAP_REACH = 2
#: The pixels whose colour sides with the surface behind move, all of them, when their count
#: lies between this share of the fewest the reading asks for ...
GAP_MIN_SHARE = 0.5
#: ... and this multiple of the most (the first-order, equal-albedo model's margin).
GAP_MAX_RATIO = 1.5


@njit(cache=True)
def _painted(out, row0, col0, fi, fj):  # pragma: no cover - numba
    """The painted reading (the mean depth of the footprint weighted by 1/z^2; NaN pixels
    ignored) of the samples ``(fi[t], fj[t])``."""
    pred = np.full(fi.size, np.nan)
    for t in range(fi.size):
        sw = 0.0
        sz = 0.0
        for y in range(row0[fi[t]], row0[fi[t] + 1]):
            for x in range(col0[fj[t]], col0[fj[t] + 1]):
                z = out[y, x]
                if z > 0.0:
                    wz = 1.0 / (z * z)
                    sw += wz
                    sz += wz * z
        if sw > 0.0:
            pred[t] = sz / sw
    return pred


@njit(cache=True, parallel=True)
def _decide(out, labels, with_lab, conf, with_conf, lab_img, xw, yw, depth, near, fi, fj, row0, col0, sigma_rel,
            k_noise, reach, min_share, max_ratio, max_px):  # pragma: no cover - numba
    """For every flagged sample ``(fi[t], fj[t])``: the pixels that move and what they take
    (module notes), read from ``out`` as it is; nothing is written."""
    H, W = out.shape
    h, w = depth.shape
    nf = fi.size
    n_mv = np.zeros(nf, np.int64)
    dst = np.zeros((nf, max_px), np.int64)
    val = np.zeros((nf, max_px), np.float32)
    lab_v = np.zeros((nf, max_px), np.int32)
    conf_v = np.zeros((nf, max_px), np.float32)
    for t in prange(nf):
        i = fi[t]
        j = fj[t]
        m = depth[i, j]
        F = near[i, j]  # the footprint's own surface: its nearest painted depth
        r0 = row0[i]
        r1 = row0[i + 1]
        c0 = col0[j]
        c1 = col0[j + 1]
        y0 = row0[max(i - reach, 0)]
        y1 = row0[min(i + reach + 1, h)]
        x0 = col0[max(j - reach, 0)]
        x1 = col0[min(j + reach + 1, w)]
        margin = k_noise * sigma_rel * m
        limit = m + margin  # the surface behind lies beyond this
        q0 = nearest_where(out, (r0 + r1 - 1) // 2, (c0 + c1 - 1) // 2, y0, y1, x0, x1, limit, 0.0, BEYOND_A)
        if q0 < 0:
            continue
        B = out[q0 // W, q0 % W]
        n_px = (r1 - r0) * (c1 - c0)
        # the share of the footprint on B at the ends of the reading's noise interval
        lo_b = 1.0 - _alpha(m - margin, F, B)
        hi_b = 1.0 - _alpha(min(m + margin, B), F, B)
        if not (lo_b > 0.0 and hi_b <= 1.0 + 1e-9):
            continue
        want_lo = lo_b * n_px
        want_hi = hi_b * n_px
        # the two sides' colours, from the pixels around the footprint
        tol = 0.25 * (B - F)
        mF = np.zeros(3)
        mB = np.zeros(3)
        cF = 0
        cB = 0
        for y in range(y0, y1):
            ly = yw[y]
            for x in range(x0, x1):
                if r0 <= y < r1 and c0 <= x < c1:
                    continue
                z = out[y, x]
                lx = xw[x]
                if abs(z - F) <= tol:  # False for NaN
                    for c in range(3):
                        mF[c] += lab_img[ly, lx, c]
                    cF += 1
                elif z > limit:
                    for c in range(3):
                        mB[c] += lab_img[ly, lx, c]
                    cB += 1
        if cF == 0 or cB == 0:
            continue
        for c in range(3):
            mF[c] /= cF
            mB[c] /= cB
        where = np.empty(n_px, np.int64)
        q = 0
        for y in range(r0, r1):
            ly = yw[y]
            for x in range(c0, c1):
                if not (abs(out[y, x] - F) <= tol):
                    continue
                lx = xw[x]
                dF = 0.0
                dB = 0.0
                for c in range(3):
                    v = lab_img[ly, lx, c]
                    dF += (v - mF[c]) ** 2
                    dB += (v - mB[c]) ** 2
                if dB < dF:  # nearer in colour to the surface behind
                    where[q] = y * W + x
                    q += 1
        # the colour picks the pixels, the reading must agree with their count
        if q < max(1.0, min_share * want_lo) or q > max_ratio * want_hi:
            continue
        for s in range(q):
            p = where[s]
            src = nearest_where(out, p // W, p % W, y0, y1, x0, x1, limit, 0.0, BEYOND_A)  # q0 is one: never -1
            yy = src // W
            xx = src % W
            dst[t, s] = p
            val[t, s] = out[yy, xx]
            if with_lab:
                lab_v[t, s] = labels[yy, xx]
            if with_conf:
                conf_v[t, s] = conf[yy, xx]
        n_mv[t] = q
    return n_mv, dst, val, lab_v, conf_v


@njit(cache=True)
def _apply(out, labels, with_lab, conf, with_conf, n_mv, dst, val, lab_v, conf_v):  # pragma: no cover - numba
    W = out.shape[1]
    n = 0
    for t in range(n_mv.size):
        for s in range(n_mv[t]):
            y = dst[t, s] // W
            x = dst[t, s] % W
            out[y, x] = val[t, s]
            if with_lab:
                labels[y, x] = lab_v[t, s]
            if with_conf:
                conf[y, x] = conf_v[t, s]
            n += 1
    return n


def fill_gaps(out, depth, sigma_rel, lab_img, *, labels=None, conf=None, xw=None, yw=None, ranges=None):
    """Open the gaps that footprints' readings ask for, in place (module notes).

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
        :func:`depthkey.upscale._coverage.footprint_ranges` of ``out``, if already measured.

    Returns
    -------
    int
        The number of pixels moved.
    """
    H, W = out.shape
    h, w = depth.shape
    row0, col0 = footprint_bounds((H, W), (h, w))
    z = np.asarray(depth, np.float64)
    lo, hi = _footprint_range(out, row0, col0) if ranges is None else ranges
    with np.errstate(invalid="ignore"):
        # the painted reading lies between the footprint's nearest and farthest depth: a cheap
        # bound first, then the reading where it can pass
        cand = (z > 0) & (hi <= z * (1.0 + GAP_NOISE * sigma_rel)) & (z - lo > GAP_SIGMAS * sigma_rel * z)
    fi, fj = np.nonzero(cand)
    if fi.size:
        fi = fi.astype(np.int64)
        fj = fj.astype(np.int64)
        zc = z[fi, fj]
        keep = zc - _painted(out, row0, col0, fi, fj) > GAP_SIGMAS * sigma_rel * zc  # False for NaN
        fi, fj = fi[keep], fj[keep]
    if fi.size == 0:
        return 0
    max_px = int(np.diff(row0).max() * np.diff(col0).max())
    xw, yw, (with_lab, lab_in), (with_conf, conf_in) = pass_inputs(out, labels, conf, xw, yw)
    moves = _decide(out, lab_in, with_lab, conf_in, with_conf, lab_img, xw, yw, z, lo.astype(np.float64), fi,
                    fj, row0, col0, float(sigma_rel), GAP_NOISE, GAP_REACH, GAP_MIN_SHARE,
                    GAP_MAX_RATIO, max_px)
    return int(_apply(out, lab_in, with_lab, conf_in, with_conf, *moves))
