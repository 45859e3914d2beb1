"""Contour-Relaxed Superpixels (Conrad, Mertz, Mester 2013): our own numba implementation.

The labels start as a regular grid of ``~n_segments`` rectangles. Contour relaxation
then visits the pixels on region contours and moves a pixel to the label of one of its
4-neighbours whenever that lowers the energy (Eqs. 1-2 of Hach et al.)::

    E = sum_R [ n_R / 2 * sum_c log(var_Rc) ]                 (Gaussian data term)
      + beta * #(4-neighbour pairs with different labels)
      + beta / sqrt 2 * #(diagonal pairs with different labels)   (Potts prior)
      + kappa * sum_R sum_{x in R} |x - m(R)|^2                  (compactness)

The data term is the negative log-likelihood of the region's pixels under a Gaussian
with the region's own maximum-likelihood mean and variance, per L*, a*, b* channel
(constants that only depend on the pixel count drop out, because the total count is
fixed). Variances are floored at ``_MIN_VARIANCE`` so a flat region does not reach
``-inf``. All region statistics (count, sums and squared sums of L*, a*, b*, x, y) are
updated incrementally, so the change of ``E`` for one move costs a handful of logs.

Every region stays one 4-connected region: a pixel may leave its region only if the
region's pixels among its 4-neighbours are connected to each other inside the 3x3
neighbourhood (a table lookup on the 8-neighbour ring), and it may only join a region
it touches by a side. No region can vanish, so the label count stays the grid count.

Schedule (as in the reference code, plus one shortcut): an iteration is four passes in
different traversal orders (rows left-to-right, rows right-to-left, columns top-down,
columns bottom-up). The first pass of each iteration visits every contour pixel; within
the iteration a pixel is then revisited only after a label in its 3x3 neighbourhood
changed (the reference code revisits every contour pixel in every pass; the region
statistics drift a little in between, which this shortcut ignores until the next
iteration's full pass). This makes the later passes cheap.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from depthkey.superpixels._common import (
    validate_image,
    validate_int,
    validate_lab,
    validate_n_segments,
    validate_nonneg,
)

__all__ = ["crs"]

_MIN_VARIANCE = 1.0e-2  # floor of the per-channel region variance, (L*a*b* units)^2

# The 8-neighbour ring is taken in circular order (N, NE, E, SE, S, SW, W, NW); bit k
# of a ring mask is ring position k. Consecutive ring positions are 4-adjacent.


def _simple_point_table() -> np.ndarray:
    """``table[mask]``: can the centre leave its region without splitting it?

    ``mask`` marks the ring pixels of the centre's region. Removing the centre keeps
    the region 4-connected iff its 4-neighbours in the region (ring positions 0, 2, 4,
    6) all lie in one run of consecutive ring pixels of the region; a region with no
    4-neighbour in it would vanish, which is not allowed either.
    """
    table = np.zeros(256, dtype=np.bool_)
    for mask in range(256):
        bits = [(mask >> k) & 1 for k in range(8)]
        if not any(bits[k] for k in (0, 2, 4, 6)):
            continue
        if all(bits):
            table[mask] = True
            continue
        # runs of consecutive set bits on the circle, starting after an unset bit
        start = next(k for k in range(8) if not bits[k])
        runs_with_side = 0
        in_run = False
        has_side = False
        for j in range(1, 9):
            k = (start + j) % 8
            if bits[k]:
                if not in_run:
                    in_run = True
                    has_side = False
                if k % 2 == 0:
                    has_side = True
            elif in_run:
                in_run = False
                runs_with_side += has_side
        if in_run:
            runs_with_side += has_side
        table[mask] = runs_with_side == 1
    return table


_SIMPLE = _simple_point_table()


def _grid(h: int, w: int, n_segments: int):
    """Grid of ``ny x nx ~ n_segments`` near-square cells (``ny <= h``, ``nx <= w``)."""
    s = math.sqrt(h * w / n_segments)
    ny = min(h, max(1, int(round(h / s))))
    nx = min(w, max(1, int(round(n_segments / ny))))
    return ny, nx


# region statistics, one row per region:
# 0 count, 1-3 sums of L*, a*, b*, 4-6 squared sums, 7-8 sums of x, y, 9 data cost
_N_STAT = 10


@numba.njit(cache=True)
def _data_cost(n, s0, s1, s2, q0, q1, q2, vmin):
    """``n / 2 * sum_c log(max(var_c, vmin))`` from the sums and squared sums."""
    if n <= 0.0:
        return 0.0
    inv = 1.0 / n
    m = s0 * inv
    v0 = q0 * inv - m * m
    m = s1 * inv
    v1 = q1 * inv - m * m
    m = s2 * inv
    v2 = q2 * inv - m * m
    if v0 < vmin:
        v0 = vmin
    if v1 < vmin:
        v1 = vmin
    if v2 < vmin:
        v2 = vmin
    # one log of the product instead of three logs
    return 0.5 * n * math.log(v0 * v1 * v2)


@numba.njit(cache=True)
def _init_stats(feat, lp, h, w, k, vmin):
    """Region statistics of the padded label image ``lp`` (see ``_N_STAT``)."""
    st = np.zeros((k, _N_STAT), dtype=np.float64)
    wp = w + 2
    for y in range(h):
        for x in range(w):
            r = lp[(y + 1) * wp + x + 1]
            i = y * w + x
            st[r, 0] += 1.0
            for c in range(3):
                v = feat[i, c]
                st[r, 1 + c] += v
                st[r, 4 + c] += v * v
            st[r, 7] += x
            st[r, 8] += y
    for r in range(k):
        st[r, 9] = _data_cost(st[r, 0], st[r, 1], st[r, 2], st[r, 3], st[r, 4], st[r, 5],
                              st[r, 6], vmin)
    return st


@numba.njit(cache=True)
def _relax(feat, lp, h, w, k, n_iter, kappa, beta, vmin, simple):
    """Contour relaxation in place on the padded label image ``lp``; returns #moves.

    ``lp`` is ``(h + 2) * (w + 2)`` int32, flat, with a border of -1; ``feat`` the
    ``(h * w, 3)`` float64 L*a*b* values.
    """
    wp = w + 2
    st = _init_stats(feat, lp, h, w, k, vmin)
    beta_diag = beta / math.sqrt(2.0)
    # ring offsets in circular order N, NE, E, SE, S, SW, W, NW
    ring = np.array([-wp, -wp + 1, 1, wp + 1, wp, wp - 1, -1, -wp - 1], dtype=np.int64)
    active = np.zeros((h + 2) * wp, dtype=np.uint8)
    cand = np.empty(4, dtype=np.int64)
    n_pix = h * w
    moves = 0
    for _it in range(n_iter):
        # full sweep: every contour pixel is (re)considered in the first pass
        for y in range(h):
            for x in range(w):
                pp = (y + 1) * wp + x + 1
                a = lp[pp]
                if lp[pp - 1] != a or lp[pp + 1] != a or lp[pp - wp] != a or lp[pp + wp] != a:
                    active[pp] = 1
        for order in range(4):
            for t in range(n_pix):
                if order == 0:  # rows, left to right
                    y = t // w
                    x = t - y * w
                elif order == 1:  # rows, right to left
                    y = t // w
                    x = w - 1 - (t - y * w)
                elif order == 2:  # columns, top down
                    x = t // h
                    y = t - x * h
                else:  # columns, bottom up
                    x = t // h
                    y = h - 1 - (t - x * h)
                pp = (y + 1) * wp + x + 1
                if active[pp] == 0:
                    continue
                active[pp] = 0
                a = lp[pp]
                # region mask of ``a`` on the ring, side / diagonal counts
                mask = 0
                n4_a = 0
                nd_a = 0
                for kk in range(8):
                    if lp[pp + ring[kk]] == a:
                        mask |= 1 << kk
                        if kk % 2 == 0:
                            n4_a += 1
                        else:
                            nd_a += 1
                if n4_a == 4 or not simple[mask]:
                    continue  # interior, or leaving would split / erase region a
                # distinct labels of the side neighbours other than a
                nc = 0
                for kk in range(0, 8, 2):
                    b = lp[pp + ring[kk]]
                    if b < 0 or b == a:
                        continue
                    dup = False
                    for j in range(nc):
                        if cand[j] == b:
                            dup = True
                    if not dup:
                        cand[nc] = b
                        nc += 1
                if nc == 0:
                    continue
                i = y * w + x
                v0 = feat[i, 0]
                v1 = feat[i, 1]
                v2 = feat[i, 2]
                fx = np.float64(x)
                fy = np.float64(y)
                na = st[a, 0]
                cost_a = _data_cost(na - 1.0, st[a, 1] - v0, st[a, 2] - v1, st[a, 3] - v2,
                                    st[a, 4] - v0 * v0, st[a, 5] - v1 * v1,
                                    st[a, 6] - v2 * v2, vmin)
                da = cost_a - st[a, 9]
                ex = fx - st[a, 7] / na
                ey = fy - st[a, 8] / na
                ca = -(na / (na - 1.0)) * (ex * ex + ey * ey)
                best = 0.0
                best_b = -1
                best_cost = 0.0
                for j in range(nc):
                    b = cand[j]
                    n4_b = 0
                    nd_b = 0
                    for kk in range(8):
                        if lp[pp + ring[kk]] == b:
                            if kk % 2 == 0:
                                n4_b += 1
                            else:
                                nd_b += 1
                    nb = st[b, 0]
                    ex = fx - st[b, 7] / nb
                    ey = fy - st[b, 8] / nb
                    cb = (nb / (nb + 1.0)) * (ex * ex + ey * ey)
                    base = (da + kappa * (ca + cb)
                            + beta * (n4_a - n4_b) + beta_diag * (nd_a - nd_b))
                    cost_b = _data_cost(nb + 1.0, st[b, 1] + v0, st[b, 2] + v1,
                                        st[b, 3] + v2, st[b, 4] + v0 * v0,
                                        st[b, 5] + v1 * v1, st[b, 6] + v2 * v2, vmin)
                    de = base + cost_b - st[b, 9]
                    if de < best:
                        best = de
                        best_b = b
                        best_cost = cost_b
                if best_b < 0:
                    continue
                b = best_b
                st[a, 0] -= 1.0
                st[a, 1] -= v0
                st[a, 2] -= v1
                st[a, 3] -= v2
                st[a, 4] -= v0 * v0
                st[a, 5] -= v1 * v1
                st[a, 6] -= v2 * v2
                st[a, 7] -= fx
                st[a, 8] -= fy
                st[a, 9] = cost_a
                st[b, 0] += 1.0
                st[b, 1] += v0
                st[b, 2] += v1
                st[b, 3] += v2
                st[b, 4] += v0 * v0
                st[b, 5] += v1 * v1
                st[b, 6] += v2 * v2
                st[b, 7] += fx
                st[b, 8] += fy
                st[b, 9] = best_cost
                lp[pp] = b
                moves += 1
                # the 3x3 neighbourhood changed: revisit it
                active[pp] = 1
                for kk in range(8):
                    active[pp + ring[kk]] = 1
    return moves


@numba.njit(cache=True)
def _grid_labels(h, w, ny, nx):
    labels = np.empty((h, w), dtype=np.int32)
    for y in range(h):
        i = (y * ny) // h
        for x in range(w):
            labels[y, x] = i * nx + (x * nx) // w
    return labels


def crs(image, *, n_segments: int = 2000, compactness: float = 0.005,
        iterations: int = 3, clique_cost: float = 0.3, seed: int = 0,
        lab=None) -> np.ndarray:
    """Contour-Relaxed Superpixels of a scene-linear RGB image (numba).

    Parameters
    ----------
    image : (H, W, 3) float ndarray
        Scene-linear Rec.709 RGB; float32 preferred (other float dtypes are converted).
        The data term models CIE L*a*b* computed from it. Not modified.
    n_segments : int, optional
        Approximate number of superpixels ``K``, ``1 <= K <= H * W``: the initial grid
        has ``ny = round(H / S)`` rows (``S = sqrt(H W / K)``) of ``round(K / ny)``
        rectangles, and every one of them survives. Default 2000.
    compactness : float, optional
        ``kappa`` of Eq. 2 (>= 0): weight of the squared pixel distance to the region
        centre (pixels^2), against the data term in nats. Its pull grows with the
        superpixel size. Default 0.005: at 1080p with 2,000-14,000 superpixels it gives
        near-compact superpixels with high boundary recall; the reference code's 0.045
        is tuned for its 20 x 20-pixel blocks and at 2,000 superpixels (32 x 32) keeps
        the grid nearly rigid.
    iterations : int, optional
        Number of relaxation iterations (>= 1), each four directional passes. Default 3,
        as in the reference code.
    clique_cost : float, optional
        Potts cost (>= 0) of one pair of 4-neighbours with different labels; diagonal
        pairs cost ``clique_cost / sqrt 2``. Default 0.3, as in the reference code.
    seed : int, optional
        Accepted for the common :func:`~depthkey.superpixels.segment` interface; CRS is
        deterministic (grid initialisation) and does not use it.
    lab : (H, W, 3) float ndarray, optional
        The L*a*b* image, if the caller already has it (skips the conversion). Must be
        ``depthkey.color.rgb_to_lab(image)``.

    Returns
    -------
    labels : (H, W) int32 ndarray
        Labels ``0..n-1`` (``n`` the grid count, about ``n_segments``); each label is one
        4-connected region.

    Raises
    ------
    ParameterError
        Bad ``image`` or ``lab`` (shape, dtype, NaN/inf) or an out-of-range parameter.

    Notes
    -----
    ============  =============================================================
    **Domain**    ``image`` scene-linear (1.0 = diffuse white); ``compactness`` in
                  nats per pixel^2
    **Range**     int32 labels ``0..n-1``
    ============  =============================================================

    The energy, the move rule and the schedule are described in the module docstring.
    Unlike the reference code, which lets a pixel take any label of its 8-neighbourhood
    and lets regions split or vanish, a pixel here only joins a region it touches by a
    side and only leaves a region that stays 4-connected without it (the contract of
    :func:`~depthkey.superpixels.segment`). The reference code models YCrCb; this
    implementation models L*a*b*.

    References
    ----------
    .. [1] C. Conrad, M. Mertz, R. Mester, "Contour-relaxed superpixels", EMMCVPR 2013,
       LNCS 8081, pp. 280-293.
    .. [2] T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
       Superpixels", Electronic Imaging 2016, Eqs. 1-2.
    """
    where = "crs"
    img = validate_image(image, where)
    h, w, _ = img.shape
    k = validate_n_segments(n_segments, img.shape, where)
    kappa = validate_nonneg(compactness, "compactness", where)
    n_iter = validate_int(iterations, "iterations", where, minimum=1)
    beta = validate_nonneg(clique_cost, "clique_cost", where)
    validate_int(seed, "seed", where)
    lab_img = validate_lab(lab, img, where)

    ny, nx = _grid(h, w, k)
    lp = np.full((h + 2, w + 2), -1, dtype=np.int32)
    lp[1:-1, 1:-1] = _grid_labels(h, w, ny, nx)
    feat = lab_img.reshape(h * w, 3).astype(np.float64)
    flat = lp.reshape(-1)
    _relax(feat, flat, h, w, ny * nx, n_iter, kappa, beta, _MIN_VARIANCE, _SIMPLE)
    return np.ascontiguousarray(lp[1:-1, 1:-1])
