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
constant. Optionally each neighbour's weight is also scaled by its colour similarity
(``exp(-dLab^2 / (2 sigma^2))`` of the superpixels' mean CIE L*a*b*): a surface only a few
noise stds behind another (a small hole, a recess) is within the tolerance of it, but it
usually has a colour of its own, and without the colour term the diffusion would average it
into the surface around it. The colour term grows with the depth difference, in full from half
the tolerance on: neighbours that agree closely are one surface whatever their colour (the
texture of a painted wall), so the noise there is averaged as before. Every value is a convex
combination or a short plane extrapolation of depths that were measured on the surface:
nothing is invented between two surfaces.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._snap import lab_dist2

__all__ = ["graph_surfaces"]


@njit(cache=True, parallel=True)
def _colour_weights(nb, n_nb, lab, inv2s2):  # pragma: no cover - numba
    """The colour similarity of every superpixel and each of its neighbours (1 with inv2s2 = 0)."""
    n = nb.shape[0]
    ew = np.ones(nb.shape)
    if inv2s2 > 0.0:
        for i in prange(n):
            for t in range(n_nb[i]):
                ew[i, t] = np.exp(-lab_dist2(lab, i, nb[i, t]) * inv2s2)
    return ew


@njit(cache=True, inline="always")
def _weight(dz, tol, c, ramp):
    """The colour weight ``c`` of a neighbour ``dz`` away: in full from ``ramp * tol`` on, falling
    linearly to 1 (no colour term) at ``dz = 0``."""
    f = dz / (ramp * tol) if ramp > 0.0 else 1.0
    return c if f >= 1.0 else 1.0 - f * (1.0 - c)


@njit(cache=True, parallel=True)
def _surfaces(z0, cx, cy, w0, nb, n_nb, tol, iterations, planes, ew, ramp):  # pragma: no cover - numba
    n = z0.size
    z = z0.copy()
    nxt = z0.copy()
    # neighbour j is on i's surface when its depth is within tol_i of i's
    for _ in range(iterations):
        for i in prange(n):
            zi = z[i]
            if not np.isfinite(zi):
                continue
            num = w0[i] * zi
            den = w0[i]
            for t in range(n_nb[i]):
                j = nb[i, t]
                zj = z[j]
                if np.isfinite(zj) and abs(zj - zi) < tol[i]:
                    c = w0[j] * _weight(abs(zj - zi), tol[i], ew[i, t], ramp)
                    num += c * zj
                    den += c
            nxt[i] = num / den
        z, nxt = nxt, z
    gx = np.zeros(n)
    gy = np.zeros(n)
    zlo = z.copy()
    zhi = z.copy()
    for i in prange(n):  # the range of the surface around each superpixel: no plane leaves it
        zi = z[i]
        if not np.isfinite(zi):
            continue
        for t in range(n_nb[i]):
            zj = z[nb[i, t]]
            if np.isfinite(zj) and abs(zj - zi) < tol[i]:
                zlo[i] = min(zlo[i], zj)
                zhi[i] = max(zhi[i], zj)
    if planes:
        zp = z.copy()  # the planes go to a copy: every fit reads the smoothed depths, not other planes
        for i in prange(n):
            zi = z[i]
            if not np.isfinite(zi):
                continue
            sw = w0[i]
            sx = sy = sxx = sxy = syy = sz = sxz = syz = 0.0
            for t in range(n_nb[i]):
                j = nb[i, t]
                zj = z[j]
                if not (np.isfinite(zj) and abs(zj - zi) < tol[i]):
                    continue
                w = w0[j] * _weight(abs(zj - zi), tol[i], ew[i, t], ramp)
                dx = cx[j] - cx[i]
                dy = cy[j] - cy[i]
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
                continue  # too few same-surface neighbours, or all in a line: keep the constant
            c11 = sw * syy - sy * sy
            c12 = sx * sy - sw * sxy
            c22 = sw * sxx - sx * sx
            zp[i] = zi + (c00 * sz + c01 * sxz + c02 * syz) / det
            gx[i] = (c01 * sz + c11 * sxz + c12 * syz) / det
            gy[i] = (c02 * sz + c12 * sxz + c22 * syz) / det
            zlo[i] = min(zlo[i], zp[i])
            zhi[i] = max(zhi[i], zp[i])
        z = zp
    return z, gx, gy, zlo, zhi


def graph_surfaces(depth, cx, cy, count, neighbours, tol, *, iterations: int = 3, planes: bool = True,
                   colour=None, colour_sigma: float = 8.0, colour_ramp: float = 0.5):
    """Smooth per-superpixel depths over the adjacency graph and fit a plane per superpixel.

    Parameters
    ----------
    depth : (n,) float
        Depth per superpixel, metres (NaN = no estimate: it neither gives nor takes).
    cx, cy : (n,) float
        Centroids.
    count : (n,) float
        Pixel counts (the weights).
    neighbours : (nb, n_nb)
        The adjacency as symmetric neighbour lists ``nb[i, :n_nb[i]]`` (the upscaler's ``_raster_stats`` builds them).
    tol : (n,) float or float
        Same-surface tolerance per superpixel, metres: a neighbour takes part when its depth is
        within ``tol`` of the superpixel's.
    iterations : int
        Diffusion steps (0 = none; Jacobi steps, so the result does not depend on label order).
    planes : bool
        Fit the planes; otherwise the slopes are 0 (smoothed constants).
    colour : (n, 3) float, optional
        Mean CIE L*a*b* per superpixel: each neighbour's weight is scaled by
        ``exp(-dLab^2 / (2 colour_sigma^2))``. None = depth and pixel counts only.
    colour_sigma : float
        See ``colour`` (L*a*b* units).
    colour_ramp : float
        The colour weight applies in full to neighbours at least ``colour_ramp * tol`` away in
        depth, and linearly less nearer (not at all at the same depth); 0 = in full at any
        depth difference.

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
    nb, n_nb = neighbours
    nb = np.ascontiguousarray(nb)
    n_nb = np.ascontiguousarray(n_nb)
    if colour is None:
        lab, inv2s2 = np.zeros((1, 3)), 0.0
    else:
        lab, inv2s2 = np.ascontiguousarray(colour, np.float64), 1.0 / (2.0 * float(colour_sigma) ** 2)
    ew = _colour_weights(nb, n_nb, lab, inv2s2)
    return _surfaces(z, np.ascontiguousarray(cx, np.float64), np.ascontiguousarray(cy, np.float64),
                     np.ascontiguousarray(count, np.float64), nb, n_nb, tol, int(iterations), bool(planes), ew,
                     float(colour_ramp))
