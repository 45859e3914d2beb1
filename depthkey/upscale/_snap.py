"""In-between superpixels snapped to the surface their colour belongs to (used by the
superpixel upscaler).

Where a region of the frame is narrower than a ToF footprint -- the gaps between the
fingers of a hand, a gap between two sticks, the strip of a surface between two edges --
every sample that sees it mixes it with the surfaces around it, and its superpixels take the
mixed depth: a depth between the surfaces on either side, which belongs to nothing. The
colour says where such a superpixel belongs: the backdrop seen between two fingers has the
backdrop's colour, not the skin's.

A superpixel *lies between* when at least one of its adjacent superpixels is nearer by more
than the tolerance (``SNAP_SIGMAS_SMOOTH`` noise stds ``sigma_rel * z`` for surfaces
smoothed over the superpixel graph, ``SNAP_SIGMAS`` for the superpixels' own modes; 2 mm at
least) and at least one is farther by more than it. Among the nearer ones and among the
farther ones, the one nearest in mean L*a*b* colour is each side's candidate. The superpixel
snaps to a side's candidate when that candidate's colour is within ``SNAP_COLOUR`` of its
own, the other side's is beyond it, and the match is nearer than ``SNAP_RATIO`` times the
other side's -- a clear colour match on one side only (on a steep slope of one texture both
sides look alike) -- unless its own depth was measured and one of its neighbours at that
depth (within the tolerance) is nearer in colour still, by the same ratio: then the
superpixel is part of a surface of its own colour at that depth (an object between two
others, whose colour happens to resemble one of them), not a gap. A superpixel's depth is
*measured* when it covers a pixel of a ToF footprint whose superpixels all lie within the
tolerance of one depth and within ``SNAP_COLOUR`` of one colour in each L*a*b* channel (a
pure sample of one surface), or when it is a neighbour at the depth and within
``SNAP_COLOUR`` of the colour of such a superpixel (one hop, so that a narrow arm of a
measured object keeps its depth). A run of gap superpixels none of whose footprints is pure
is mixed through and through: its superpixels at one depth and colour do not hold each
other, and it snaps. It then takes the candidate's depth at the centroid, its surface moved
as a whole (its shape kept). Rounds are Jacobi steps, so a chain of in-between superpixels
(a gap between two fingers, several superpixels long) snaps from its end that touches the
surface inwards, one superpixel a round, for ``SNAP_ROUNDS`` rounds.

Every snapped depth is one a neighbour measured: nothing is invented, and a superpixel whose
colour does not decide (similar to both sides, or to neither) keeps its estimate. It works on
the per-superpixel surfaces before they are painted: one read of the label map finds the pure
footprints, and no output pixel is visited.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from depthkey.facets import noise_tolerance

__all__ = ["snap_between", "measured", "lab_dist2", "SNAP_SIGMAS", "SNAP_SIGMAS_SMOOTH"]

#: Depth tolerance of "nearer" / "farther" (and of one depth in a pure footprint), in noise
#: stds ``sigma_rel * z`` of one ToF sample, for the superpixels' own estimates (a mode of a
#: few samples each).
SNAP_SIGMAS = 3.0
#: The same for surfaces smoothed over the superpixel graph (``surface="graph"``): each
#: averages several superpixels' samples, so they scatter less; 1.5 found more of the
#: in-between superpixels than 2 or 3 on every benchmark set (primary, re-simulated, noisy
#: inputs) at the same NADEC and smooth RMSE, where on the paper's constant modes it moved
#: noise (NADEC of the paper + snap 0.63 -> 0.89 %).
SNAP_SIGMAS_SMOOTH = 1.5
#: Largest colour distance (CIE L*a*b*, Euclidean) to the side a superpixel snaps to.
SNAP_COLOUR = 8.0
#: The snapped-to side's colour distance must be below this share of the other side's.
SNAP_RATIO = 0.5
#: Jacobi rounds.
SNAP_ROUNDS = 6


@njit(cache=True, inline="always")
def lab_dist2(mlab, p, q):  # pragma: no cover - numba
    """Squared Euclidean distance of the mean L*a*b* colours of superpixels ``p`` and ``q``."""
    d0 = mlab[p, 0] - mlab[q, 0]
    d1 = mlab[p, 1] - mlab[q, 1]
    d2 = mlab[p, 2] - mlab[q, 2]
    return d0 * d0 + d1 * d1 + d2 * d2


@njit(cache=True)
def _snap(z, mlab, nb, n_nb, tol_rel, min_tol, colour, ratio, rounds, held):  # pragma: no cover - numba
    n = z.size
    cur = z.copy()
    new = z.copy()
    c2 = colour * colour
    r2 = ratio * ratio
    # a superpixel's decision depends only on its own depth and its neighbours' (the colours
    # are fixed), so after the first round only those next to a change are evaluated again
    active = np.ones(n, np.bool_)
    moved = np.zeros(n, np.bool_)
    for _ in range(rounds):
        changed = False
        moved[:] = False
        for i in range(n):
            if not active[i]:
                continue
            zi = cur[i]
            if not np.isfinite(zi):
                continue
            tol = noise_tolerance(zi, tol_rel, min_tol)
            near = False
            far = False
            for t in range(n_nb[i]):  # most superpixels have no nearer or no farther neighbour
                zj = cur[nb[i, t]]
                near |= zj < zi - tol
                far |= zj > zi + tol
            if not (near and far):
                continue
            dn = np.inf
            df = np.inf
            jn = -1
            jf = -1
            ds = np.inf  # the nearest colour among the neighbours within the tolerance
            for t in range(n_nb[i]):
                j = nb[i, t]
                zj = cur[j]
                if not np.isfinite(zj):
                    continue
                d = lab_dist2(mlab, i, j)
                if zj < zi - tol:
                    if d < dn:
                        dn = d
                        jn = j
                elif zj > zi + tol:
                    if d < df:
                        df = d
                        jf = j
                elif d < ds:
                    ds = d
            if jn < 0 or jf < 0:
                continue
            if held[i] and ds <= r2 * min(dn, df):  # measured, and a neighbour at its depth clearly nearer in colour
                continue
            if dn < c2 and dn < r2 * df and df > c2:
                new[i] = cur[jn]
            elif df < c2 and df < r2 * dn and dn > c2:
                new[i] = cur[jf]
            else:
                continue
            changed = True
            moved[i] = True
        if not changed:
            break
        for i in range(n):
            if moved[i]:
                cur[i] = new[i]
        for i in range(n):
            a = moved[i]
            for t in range(n_nb[i]):
                a |= moved[nb[i, t]]
            active[i] = a
    return new


@njit(cache=True, parallel=True)
def label_runs(labels):  # pragma: no cover - numba
    """The runs of equal labels of every row of ``labels``: ``(run_x0, run_lab, row_beg,
    row_end)``, row ``y``'s runs being ``row_beg[y]:row_end[y]`` (the layout of the
    upscaler's raster statistics)."""
    H, W = labels.shape
    run_x0 = np.empty(H * W + 1, np.int32)
    run_lab = np.empty(H * W + 1, np.int32)
    row_beg = np.empty(H, np.int64)
    row_end = np.empty(H, np.int64)
    for y in prange(H):
        r = y * W
        row_beg[y] = r
        x = 0
        while x < W:
            lab = labels[y, x]
            x1 = x + 1
            while x1 < W and labels[y, x1] == lab:
                x1 += 1
            run_x0[r] = x
            run_lab[r] = lab
            r += 1
            x = x1
        row_end[y] = r
    return run_x0, run_lab, row_beg, row_end


@njit(cache=True, parallel=True)
def _measured(labels, runs, ry, rx, z, mlab, nb, n_nb, tol_rel, min_tol, colour):  # pragma: no cover - numba
    run_x0, run_lab, row_beg, row_end = runs
    n = z.size
    wide = np.zeros(n, np.bool_)
    for i in prange(ry.size - 1):  # footprint rows
        seen = np.empty(64, np.int32)  # the block's distinct labels
        ptr = np.empty(ry[i + 1] - ry[i], np.int64)  # per pixel row: the run at the block's left edge
        for y in range(ry[i], ry[i + 1]):
            ptr[y - ry[i]] = row_beg[y]
        for j in range(rx.size - 1):
            x0 = rx[j]
            x1 = rx[j + 1]
            zlo = lo0 = lo1 = lo2 = np.inf
            zhi = hi0 = hi1 = hi2 = -np.inf
            pure = True
            n_seen = 0
            prev = -1
            for y in range(ry[i], ry[i + 1]):
                # the labels in raster order, a run at a time (a pixel-wise walk visits the
                # same sequence once repeats are skipped)
                r = ptr[y - ry[i]]
                re = row_end[y]
                while r + 1 < re and run_x0[r + 1] <= x0:
                    r += 1
                ptr[y - ry[i]] = r
                while r < re and run_x0[r] < x1:
                    k = run_lab[r]
                    r += 1
                    if k == prev:  # the same label across a row change
                        continue
                    prev = k
                    new = True
                    for u in range(n_seen):
                        if seen[u] == k:
                            new = False
                            break
                    if not new:
                        continue
                    if n_seen < 64:
                        seen[n_seen] = k
                    n_seen += 1
                    zk = z[k]
                    zlo = min(zlo, zk)
                    zhi = max(zhi, zk)
                    lo0 = min(lo0, mlab[k, 0])
                    hi0 = max(hi0, mlab[k, 0])
                    lo1 = min(lo1, mlab[k, 1])
                    hi1 = max(hi1, mlab[k, 1])
                    lo2 = min(lo2, mlab[k, 2])
                    hi2 = max(hi2, mlab[k, 2])
                    # the ranges only grow (and the tolerance only shrinks with zlo): the
                    # first label that breaks them decides
                    pure = (np.isfinite(zk) and zhi - zlo < noise_tolerance(zlo, tol_rel, min_tol)
                            and hi0 - lo0 < colour and hi1 - lo1 < colour and hi2 - lo2 < colour)
                    if not pure:
                        break
                if not pure:
                    break
            if not pure:
                continue
            if n_seen <= 64:
                for u in range(n_seen):
                    # threads may write the same True to one superpixel: no other value is
                    # ever written, so the result does not depend on their order
                    wide[seen[u]] = True
            else:
                for y in range(ry[i], ry[i + 1]):
                    for x in range(rx[j], rx[j + 1]):
                        wide[labels[y, x]] = True
    out = wide.copy()  # one hop: the neighbours at the depth and colour of a measured superpixel
    c2 = colour * colour
    for i in range(n):
        if wide[i] or not np.isfinite(z[i]):
            continue
        tol = noise_tolerance(z[i], tol_rel, min_tol)
        for t in range(n_nb[i]):
            k = nb[i, t]
            if not wide[k] or abs(z[k] - z[i]) >= tol:
                continue
            if lab_dist2(mlab, i, k) < c2:
                out[i] = True
                break
    return out


def measured(z, mlab, labels, sample_shape, adjacency, sigma_rel, *, min_tol=0.002, sigmas=SNAP_SIGMAS,
             colour=SNAP_COLOUR, runs=None):
    """Which superpixels' depths were measured (module notes): ``(n,)`` bool.

    Parameters
    ----------
    z, mlab, adjacency, sigma_rel, min_tol, sigmas, colour
        As for :func:`snap_between`.
    labels : (Hw, Ww) int32
        The superpixel label map (any raster the ToF frame covers whole).
    sample_shape : (h, w)
        The ToF raster: footprint ``(i, j)`` is the label map's rows ``i Hw // h`` to
        ``(i + 1) Hw // h`` and likewise for the columns.
    runs : tuple, optional
        The runs of equal labels of ``labels`` (:func:`label_runs`' layout, as the upscaler's
        raster statistics give them); found here when not given.
    """
    nb, n_nb = adjacency
    labels = np.ascontiguousarray(labels, np.int32)
    (Hw, Ww), (h, w) = labels.shape, sample_shape
    ry = (np.arange(h + 1) * Hw) // h
    rx = (np.arange(w + 1) * Ww) // w
    z = np.ascontiguousarray(z, np.float64)
    mlab = np.ascontiguousarray(mlab, np.float64)
    tol_rel = float(sigmas * sigma_rel)
    if runs is None:
        runs = label_runs(labels)
    return _measured(labels, runs, ry, rx, z, mlab, np.ascontiguousarray(nb), np.ascontiguousarray(n_nb), tol_rel,
                     float(min_tol), float(colour))


def snap_between(z, mlab, adjacency, sigma_rel, *, held=None, min_tol=0.002, sigmas=SNAP_SIGMAS,
                 colour=SNAP_COLOUR, ratio=SNAP_RATIO, rounds=SNAP_ROUNDS):
    """The depth every superpixel snaps to (module notes): ``(n,)`` float64, ``z`` where it
    does not snap.

    Parameters
    ----------
    z : (n,) float
        Every superpixel's depth at its centroid, metres (NaN: none; it neither snaps nor is
        snapped to).
    mlab : (n, 3) float
        Mean CIE L*a*b* colour of every superpixel.
    adjacency : ((n, cap) int32, (n,) int32)
        The adjacent superpixels of each and their number.
    sigma_rel : float
        The ToF's relative noise.
    min_tol : float
        The smallest depth tolerance, metres.
    held : (n,) bool, optional
        Whose depth was measured (:func:`measured`); only those can be held by a neighbour at
        their depth (a surface of their own). Default: every superpixel's.
    sigmas, colour, ratio, rounds
        :data:`SNAP_SIGMAS`, :data:`SNAP_COLOUR`, :data:`SNAP_RATIO`, :data:`SNAP_ROUNDS`.
    """
    nb, n_nb = adjacency
    held = np.ones(len(z), np.bool_) if held is None else np.ascontiguousarray(held, np.bool_)
    return _snap(np.ascontiguousarray(z, np.float64), np.ascontiguousarray(mlab, np.float64), np.ascontiguousarray(nb),
                 np.ascontiguousarray(n_nb), float(sigmas * sigma_rel), float(min_tol), float(colour), float(ratio),
                 int(rounds), held)
