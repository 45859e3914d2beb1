"""Surfaces smoothed over the superpixel adjacency graph (used by the superpixel upscaler).

After every superpixel has its maximum-likelihood depth, the estimates of one smooth surface
still scatter by the noise of the few ToF samples behind each superpixel (one superpixel per
ToF sample: a handful of votes), and constant depths step at every superpixel boundary. Here
each superpixel's depth is averaged with those of its adjacent superpixels that lie on the
same surface -- within a noise tolerance of it, so never across a depth edge -- for a few
iterations (a range-limited diffusion on the graph, weighted by pixel counts), and then a plane
is fitted per superpixel to its own and its same-surface neighbours' smoothed depths at their
centroids (weighted least squares), so that slanted and curved surfaces become continuous
planes while depth edges, where no neighbour is within the tolerance, stay hard and keep the
constant. Every value is a convex combination or a short plane extrapolation of depths that
were measured on the surface: nothing is invented between two surfaces.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["label_pairs", "nb_pairs", "graph_surfaces", "smooth_planes", "render_planes"]


_CAP = 32  # partners kept per label (a superpixel with more neighbours than that keeps the first 32)


@njit(cache=True)
def _pairs_kernel(labels, n):  # pragma: no cover - numba
    H, W = labels.shape
    nb = np.empty((n, _CAP), np.int32)
    deg = np.zeros(n, np.int32)
    for y in range(H):
        for x in range(W):
            a = labels[y, x]
            if a < 0:
                continue
            for k in range(2):
                if k == 0:
                    if x + 1 >= W:
                        continue
                    b = labels[y, x + 1]
                else:
                    if y + 1 >= H:
                        continue
                    b = labels[y + 1, x]
                if a == b or b < 0:
                    continue
                lo = min(a, b)
                hi = max(a, b)
                seen = False
                for t in range(deg[lo]):
                    if nb[lo, t] == hi:
                        seen = True
                        break
                if not seen and deg[lo] < _CAP:
                    nb[lo, deg[lo]] = hi
                    deg[lo] += 1
    out = np.empty((deg.sum(), 2), np.int64)
    k = 0
    for i in range(n):
        for t in range(deg[i]):
            out[k, 0] = i
            out[k, 1] = nb[i, t]
            k += 1
    return out


def label_pairs(labels: np.ndarray, n: int | None = None) -> np.ndarray:
    """The adjacent label pairs of a label map, ``(m, 2)`` int64 with ``a < b``, each pair once.

    Two labels are adjacent when a pixel of one has a 4-neighbour of the other; negative labels
    (unassigned) are no one's neighbour. A label keeps at most 32 partners of higher number
    (superpixels have about six neighbours).
    """
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    if n is None:
        n = int(labels.max()) + 1 if labels.size else 0
    if n <= 0:
        return np.zeros((0, 2), np.int64)
    return _pairs_kernel(labels, int(n))


@njit(cache=True)
def _csr(pairs, n):  # pragma: no cover - numba
    deg = np.zeros(n + 1, np.int64)
    for k in range(pairs.shape[0]):
        deg[pairs[k, 0] + 1] += 1
        deg[pairs[k, 1] + 1] += 1
    start = np.cumsum(deg)
    fill = start[:-1].copy()
    nbr = np.empty(start[n], np.int64)
    for k in range(pairs.shape[0]):
        a, b = pairs[k, 0], pairs[k, 1]
        nbr[fill[a]] = b
        fill[a] += 1
        nbr[fill[b]] = a
        fill[b] += 1
    return start, nbr


@njit(cache=True)
def _surfaces(z0, sx0, sy0, cx, cy, w0, nb, n_nb, tol, iterations, planes):  # pragma: no cover - numba
    n = z0.size
    z = z0.copy()
    nxt = z0.copy()
    # neighbour j is on i's surface when its depth is within tol_i of i's surface carried to
    # j's centre along i's slopes (sx0, sy0: e.g. the superpixel's own robust plane, or 0)
    for _ in range(iterations):
        for i in range(n):
            zi = z[i]
            if not np.isfinite(zi):
                continue
            num = w0[i] * zi
            den = w0[i]
            for t in range(n_nb[i]):
                j = nb[i, t]
                zj = z[j]
                if not np.isfinite(zj):
                    continue
                carry = sx0[i] * (cx[j] - cx[i]) + sy0[i] * (cy[j] - cy[i])
                if abs(zj - zi - carry) < tol[i]:
                    num += w0[j] * (zj - carry)
                    den += w0[j]
            nxt[i] = num / den
        z, nxt = nxt, z
    gx = sx0.copy() if not planes else np.zeros(n)
    gy = sy0.copy() if not planes else np.zeros(n)
    zlo = z.copy()
    zhi = z.copy()
    for i in range(n):  # the range of the surface around each superpixel: no plane leaves it
        zi = z[i]
        if not np.isfinite(zi):
            continue
        for t in range(n_nb[i]):
            j = nb[i, t]
            zj = z[j]
            carry = sx0[i] * (cx[j] - cx[i]) + sy0[i] * (cy[j] - cy[i])
            if np.isfinite(zj) and abs(zj - zi - carry) < tol[i]:
                zlo[i] = min(zlo[i], zj)
                zhi[i] = max(zhi[i], zj)
    if planes:
        for i in range(n):
            zi = z[i]
            if not np.isfinite(zi):
                continue
            sw = w0[i]
            sx = sy = sxx = sxy = syy = sz = sxz = syz = 0.0
            for t in range(n_nb[i]):
                j = nb[i, t]
                zj = z[j]
                if not np.isfinite(zj):
                    continue
                dx = cx[j] - cx[i]
                dy = cy[j] - cy[i]
                if not abs(zj - zi - sx0[i] * dx - sy0[i] * dy) < tol[i]:
                    continue
                w = w0[j]
                dz = zj - zi
                sw += w
                sx += w * dx
                sy += w * dy
                sxx += w * dx * dx
                sxy += w * dx * dy
                syy += w * dy * dy
                sz += w * dz
                sxz += w * dx * dz
                syz += w * dy * dz
            # 3x3 normal equations [sw sx sy; sx sxx sxy; sy sxy syy] (a, b, c) = (sz, sxz, syz), Cramer
            c00 = sxx * syy - sxy * sxy
            c01 = sxy * sy - sx * syy
            c02 = sx * sxy - sxx * sy
            det = sw * c00 + sx * c01 + sy * c02
            if not (abs(det) > 1e-3 * max(sw, 1.0) ** 3):
                # too few same-surface neighbours, or all in a line: keep the own slopes
                gx[i] = sx0[i]
                gy[i] = sy0[i]
                continue
            c11 = sw * syy - sy * sy
            c12 = sx * sy - sw * sxy
            c22 = sw * sxx - sx * sx
            z[i] = zi + (c00 * sz + c01 * sxz + c02 * syz) / det
            gx[i] = (c01 * sz + c11 * sxz + c12 * syz) / det
            gy[i] = (c02 * sz + c12 * sxz + c22 * syz) / det
            zlo[i] = min(zlo[i], z[i])
            zhi[i] = max(zhi[i], z[i])
    return z, gx, gy, zlo, zhi


@njit(cache=True)
def _nb_pairs(nb, n_nb):  # pragma: no cover - numba
    n = n_nb.shape[0]
    m = 0
    for i in range(n):
        for t in range(n_nb[i]):
            if nb[i, t] > i:
                m += 1
    out = np.empty((m, 2), np.int64)
    k = 0
    for i in range(n):
        for t in range(n_nb[i]):
            j = nb[i, t]
            if j > i:
                out[k, 0] = i
                out[k, 1] = j
                k += 1
    return out


def nb_pairs(nb, n_nb) -> np.ndarray:
    """The pairs ``a < b`` of per-label neighbour lists (``nb[a, :n_nb[a]]``, symmetric)."""
    return _nb_pairs(np.ascontiguousarray(nb), np.ascontiguousarray(n_nb))


def graph_surfaces(depth, cx, cy, count, pairs, tol, *, slopes=None, neighbours=None, iterations: int = 3,
                   planes: bool = True):
    """Smooth per-superpixel depths over the adjacency graph and fit a plane per superpixel.

    Parameters
    ----------
    depth : (n,) float
        Depth per superpixel, metres (NaN = no estimate: it neither gives nor takes).
    cx, cy : (n,) float
        Centroids in pixels.
    count : (n,) float
        Pixel counts (the weights).
    pairs : (m, 2) int
        Adjacent superpixels (:func:`label_pairs`); ignored when ``neighbours`` is given.
    tol : (n,) float or float
        Same-surface tolerance per superpixel, metres: a neighbour takes part when its depth is
        within ``tol`` of the superpixel's.
    slopes : (gx, gy) of (n,) float, optional
        Each superpixel's own slopes (metres per unit of ``cx, cy``), e.g. of its robust plane:
        the same-surface test carries its depth along them to the neighbour's centre, so that
        neighbours on a slanted surface take part. Default 0 (a constant per superpixel).
    neighbours : (nb, n_nb), optional
        The same adjacency as symmetric neighbour lists, ``nb[i, :n_nb[i]]`` (what the
        superpixel upscaler has at hand).
    iterations : int
        Diffusion steps (0 = none; Jacobi steps, so the result does not depend on label order).
    planes : bool
        Fit the planes; otherwise the slopes are 0 (smoothed constants).

    Returns
    -------
    z, gx, gy : (n,) float64
        The plane ``z + gx (x - cx) + gy (y - cy)`` of every superpixel (z NaN where ``depth`` is).
    zlo, zhi : (n,) float64
        The range of the smoothed depths of the superpixel and its same-surface neighbours: a
        plane clamped to it never extrapolates beyond the surface around it.
    """
    z = np.ascontiguousarray(depth, np.float64)
    n = z.size
    tol = np.ascontiguousarray(np.broadcast_to(np.asarray(tol, np.float64), (n,)))
    if neighbours is None:
        start, nbr = _csr(np.ascontiguousarray(np.asarray(pairs, np.int64).reshape(-1, 2)), n)
        deg = np.diff(start)
        nb = np.zeros((n, max(int(deg.max()) if n else 0, 1)), np.int64)
        col = np.arange(nbr.size) - np.repeat(start[:-1], deg)
        nb[np.repeat(np.arange(n), deg), col] = nbr
        n_nb = deg
    else:
        nb, n_nb = neighbours
    if slopes is None:
        sx0 = sy0 = np.zeros(n)
    else:
        sx0 = np.nan_to_num(np.ascontiguousarray(slopes[0], np.float64))
        sy0 = np.nan_to_num(np.ascontiguousarray(slopes[1], np.float64))
    return _surfaces(z, sx0, sy0, np.ascontiguousarray(cx, np.float64), np.ascontiguousarray(cy, np.float64),
                     np.ascontiguousarray(count, np.float64), np.ascontiguousarray(nb), np.ascontiguousarray(n_nb),
                     tol, int(iterations), bool(planes))


@njit(cache=True)
def _smooth_planes(model, w0, start, nbr, tol, iterations):  # pragma: no cover - numba
    n = model.shape[0]
    cur = model.copy()
    for _ in range(iterations):
        nxt = cur.copy()
        for i in range(n):
            ai = cur[i, 0]
            if not np.isfinite(ai) or w0[i] <= 0:
                continue
            cxi = cur[i, 3]
            cyi = cur[i, 4]
            sw = w0[i]
            sa = w0[i] * ai
            sb = w0[i] * cur[i, 1]
            sc = w0[i] * cur[i, 2]
            lo = ai
            hi = ai
            for t in range(n_nb[i]):
                j = nb[i, t]
                if not np.isfinite(cur[j, 0]) or w0[j] <= 0:
                    continue
                # neighbour j's plane at i's centre, and i's plane at j's centre: the same surface
                # when both agree within the tolerance (a depth edge between them: neither does)
                zj = cur[j, 0] + cur[j, 1] * (cxi - cur[j, 3]) + cur[j, 2] * (cyi - cur[j, 4])
                zi = ai + cur[i, 1] * (cur[j, 3] - cxi) + cur[i, 2] * (cur[j, 4] - cyi)
                if abs(zj - ai) < tol[i] and abs(zi - cur[j, 0]) < tol[j]:
                    sw += w0[j]
                    sa += w0[j] * zj
                    sb += w0[j] * cur[j, 1]
                    sc += w0[j] * cur[j, 2]
                    lo = min(lo, cur[j, 0])
                    hi = max(hi, cur[j, 0])
            nxt[i, 0] = sa / sw
            nxt[i, 1] = sb / sw
            nxt[i, 2] = sc / sw
            nxt[i, 5] = max(min(lo, nxt[i, 0]), model[i, 5])
            nxt[i, 6] = min(max(hi, nxt[i, 0]), model[i, 6])
        cur = nxt
    return cur


def smooth_planes(model, count, pairs, tol, *, iterations: int = 1):
    """Average every superpixel's plane with those of its same-surface neighbours.

    ``model`` rows are ``(a, b, c, cx, cy, zlo, zhi)``: the plane ``a + b (x - cx) + c (y - cy)``
    clamped to ``[zlo, zhi]``. Two adjacent superpixels are on the same surface when each one's
    plane, evaluated at the other's centre, is within the other's ``tol`` of it; the new plane
    is the count-weighted mean of the own and the same-surface neighbours' planes (each
    neighbour's offset evaluated at the own centre, slopes averaged), clamped to the range of
    their centre depths intersected with the own clamp. Returns the new ``(n, 7)`` model.
    """
    model = np.ascontiguousarray(model, np.float64)
    n = model.shape[0]
    tol = np.ascontiguousarray(np.broadcast_to(np.asarray(tol, np.float64), (n,)))
    start, nbr = _csr(np.ascontiguousarray(np.asarray(pairs, np.int64).reshape(-1, 2)), n)
    return _smooth_planes(model, np.ascontiguousarray(count, np.float64), start, nbr, tol, int(iterations))


@njit(cache=True, parallel=True)
def _render(labels, z, gx, gy, cx, cy, out):  # pragma: no cover - numba
    H, W = labels.shape
    for y in prange(H):
        for x in range(W):
            lab = labels[y, x]
            if lab < 0:
                out[y, x] = np.nan
            else:
                out[y, x] = z[lab] + gx[lab] * (x + 0.5 - cx[lab]) + gy[lab] * (y + 0.5 - cy[lab])


def render_planes(labels, z, gx, gy, cx, cy) -> np.ndarray:
    """The (H, W) float32 depth of per-superpixel planes (centroids ``cx, cy`` at pixel centres +0.5)."""
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    out = np.empty(labels.shape, np.float32)
    _render(labels, np.asarray(z, np.float64), np.asarray(gx, np.float64), np.asarray(gy, np.float64),
            np.asarray(cx, np.float64), np.asarray(cy, np.float64), out)
    return out
