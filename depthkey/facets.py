"""Depth-image facet superpixels (Morris et al. 2016) and flying-pixel detection.

A ToF depth image, on its own low-resolution raster, is approximated by planar *facets*
grown from seed points (Morris et al. 2016, section IV). The pixels that no facet claims are
"primarily of two types": mixed depths at discontinuities and very noisy pixels
(section IV-B). :func:`flying_pixels` finds the mixed (*flying*) samples with the same idea
applied locally, along lines: a sample through which a depth jump runs (on one of the four
axes one neighbour is nearer, the opposite one farther, by more than the plane threshold:
it lies between their surfaces) and that continues neither side's surface (the linear
extrapolation of the next two samples on either side misses it) lies on no local plane of
either surface: it is mixed. An edge sample continues its own surface, and a sample on a
slanted plane continues both sides, so neither is flagged. A second pass ignores the
neighbours the first flagged (a sample next to a mixed one is not taken for mixed because
the mixed one lies between), and the facets, grown over the samples that are left, can
flag what they do not claim (``use_facets``) and seed the superpixel upscaler's planes.
The superpixel upscaler (:mod:`depthkey.upscale.superpixel`) keeps flying samples out of its
vote.

Everything here works in the **low-resolution** domain (``(h, w)`` samples, e.g. 160x90),
before any interpolation, where a flying pixel is still a single sample and not the smear
that interpolation makes of it (Hach et al. 2016, "Prior Art": correcting flying pixels in
the low-resolution domain is inappropriate, so they are only *identified* here; the upscaler
replaces them at the RGB raster).

Facets (Morris et al. 2016, section IV-A, IV-B)
-----------------------------------------------
1. The raster is divided into square cells of ``cell x cell`` samples.
2. Seed points are drawn from the samples of a cell where the 3x3 mean agrees with the raw
   depth (no discontinuity); each seed defines a plane from the smoothed depth and its two
   slopes (the one-sided difference of smaller magnitude, so that no jump becomes a slope).
3. From the seed a contiguous region is grown (4-connected dilation inside the cell) over the
   samples within the plane threshold ``t_p`` of the plane whose step from their neighbour
   also follows the plane within ``t_p`` (the region does not cross a depth jump). The plane
   is refitted by least squares and the region regrown once. Its energy is Eq. 1,
   ``E(s) = N(s) - alpha * S(s)``: ``N`` the number of samples, ``S`` the number of boundary
   edges (a compactness prior).
4. The best seed's region becomes the cell's facet, its plane the least-squares fit.
5. Expansion: every facet grows once more over the unclaimed samples of the 3x3 cells around
   its own, with the expanded threshold ``1.6 t_p``.

Thresholds follow the sensor noise instead of Morris et al.'s fixed 5 mm: the ToF depth
noise grows with distance, so ``t_p(z) = max(k * sigma_rel * z, t_min)`` with
``sigma_rel`` the relative noise estimated robustly from the data (:func:`estimate_noise`).

References
----------
D. Morris, S. Imran, J. Chen, D. M. Kramer, "Growing Depth Image Superpixels for Foliage
Modeling", CRV 2016, section IV (Eq. 1, facet estimation and expansion).
T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
Superpixels", IS&T Electronic Imaging 2016 (flying pixels, "Prior Art").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .errors import ParameterError

__all__ = ["Facets", "estimate_noise", "facet_superpixels", "flying_pixels"]

#: Default plane threshold in units of the estimated noise std: ``t_p = k * sigma``.
THRESHOLD_SIGMAS = 2.5

#: Smallest plane threshold, metres (keeps noise-free or quantised data workable).
MIN_THRESHOLD = 0.002

#: Morris et al.'s expansion factor of the plane threshold (section IV-B).
EXPANSION = 1.6


# --------------------------------------------------------------------------------------
# validation


def _check_depth(depth) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ParameterError(f"depth: expected a 2-D (h, w) array, found shape {d.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        raise ParameterError(f"depth: expected a float array in metres (NaN = invalid), found dtype {d.dtype}")
    if d.shape[0] < 3 or d.shape[1] < 3:
        raise ParameterError(f"depth: expected at least 3x3 samples, found shape {d.shape}")
    if np.isinf(d).any():
        raise ParameterError("depth: expected finite metres or NaN (invalid), found inf values")
    return np.ascontiguousarray(d, dtype=np.float32)


def _check_positive(name, value, *, integer=False, allow_zero=False):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ParameterError(f"{name}: expected a number, found {value!r}")
    if integer and float(value) != int(value):
        raise ParameterError(f"{name}: expected an integer, found {value!r}")
    v = int(value) if integer else float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        op = ">=" if allow_zero else ">"
        raise ParameterError(f"{name}: expected a finite number {op} 0, found {value!r}")
    return v


# --------------------------------------------------------------------------------------
# noise


def estimate_noise(depth) -> float:
    """Relative depth noise ``sigma_rel`` of a ToF frame (noise std = ``sigma_rel * z``).

    From the second differences ``z[j-1] - 2 z[j] + z[j+1]`` along rows and columns, divided
    by the depth: on a plane they are pure noise with std ``sqrt(6) sigma``; depth edges
    and curvature are outliers that the median absolute deviation ignores.

    Parameters
    ----------
    depth : (h, w) float array
        ToF depth in metres at its own raster, NaN = invalid.

    Returns
    -------
    float
        ``sigma_rel`` (dimensionless, e.g. 0.01 = 1 cm per metre); a floor of 1e-4 when the
        data are noise-free or quantised.

    Raises
    ------
    ParameterError
        Not a 2-D float array (at least 3x3), or inf values.
    """
    z = _check_depth(depth).astype(np.float64)
    parts = []
    for a, b, c in ((z[:, :-2], z[:, 1:-1], z[:, 2:]), (z[:-2], z[1:-1], z[2:])):
        with np.errstate(invalid="ignore"):
            r = (a - 2.0 * b + c) / b
        parts.append(r[np.isfinite(r)])
    r = np.concatenate(parts)
    if r.size < 8:
        return 1e-4
    med = np.median(r)
    mad = np.median(np.abs(r - med))
    if mad == 0.0:
        # noise-free or quantised data (more than half the differences exactly equal): the
        # mean absolute deviation of all but the largest 10 % (the edges), ~0.8 MAD-sigma
        q = np.abs(r - med)
        q = q[q <= np.quantile(q, 0.9)]
        mad = 0.8 * float(np.mean(q)) if q.size else 0.0
    return float(max(1.4826 * mad / np.sqrt(6.0), 1e-4))


# --------------------------------------------------------------------------------------
# kernels


@njit(cache=True, inline="always")
def noise_tolerance(z, k_sigma, t_min):
    """The noise tolerance at depth ``z``: ``k_sigma * z``, at least ``t_min`` (metres)."""
    t = k_sigma * z
    return t if t > t_min else t_min


@njit(cache=True, inline="always")
def axis_offset(ax):
    """The step ``(di, dj)`` along axis ``ax`` of the four through a sample: horizontal,
    vertical and the two diagonals (``ax`` = 0..3)."""
    if ax == 0:
        return 0, 1
    if ax == 1:
        return 1, 0
    if ax == 2:
        return 1, 1
    return 1, -1


@njit(cache=True)
def _smooth(z, valid):
    """Smoothed depth (3x3 mean of the valid samples; the sample itself where the window is
    incomplete), its slopes per sample (minmod of the one-sided differences) and the plain
    mean of the available window (the seed test)."""
    h, w = z.shape
    s = np.full((h, w), np.nan, np.float64)
    mean = np.full((h, w), np.nan, np.float64)
    for i in range(h):
        for j in range(w):
            acc = 0.0
            n = 0
            for di in range(-1, 2):
                for dj in range(-1, 2):
                    a, b = i + di, j + dj
                    if 0 <= a < h and 0 <= b < w and valid[a, b]:
                        acc += z[a, b]
                        n += 1
            if n > 0:
                mean[i, j] = acc / n
            if n == 9:
                s[i, j] = acc / n
            elif valid[i, j]:
                s[i, j] = z[i, j]  # an incomplete window would bias the mean's slope
            elif n > 0:
                s[i, j] = acc / n
    # slopes: the one-sided difference of smaller magnitude (minmod), so that a seed next to
    # a depth jump does not take the jump for a slope
    gx = np.zeros((h, w), np.float64)
    gy = np.zeros((h, w), np.float64)
    for i in range(h):
        for j in range(w):
            if s[i, j] != s[i, j]:
                continue
            gx[i, j] = _minmod(s, i, j, 0, 1)
            gy[i, j] = _minmod(s, i, j, 1, 0)
    return s, gx, gy, mean


@njit(cache=True)
def _minmod(s, i, j, di, dj):
    h, w = s.shape
    c = s[i, j]
    fwd = np.nan
    bwd = np.nan
    if 0 <= i + di < h and 0 <= j + dj < w:
        fwd = s[i + di, j + dj] - c
    if 0 <= i - di < h and 0 <= j - dj < w:
        bwd = c - s[i - di, j - dj]
    if fwd != fwd and bwd != bwd:
        return 0.0
    if fwd != fwd:
        return bwd
    if bwd != bwd:
        return fwd
    if fwd * bwd <= 0.0:
        return 0.0
    return fwd if abs(fwd) < abs(bwd) else bwd


@njit(cache=True)
def _grow(z, valid, owner, i0, i1, j0, j1, a, b, c, seeds_i, seeds_j, n_seeds, k_sigma,
          t_min, factor, stamp, mark, qi, qj):
    """Contiguous region of unclaimed samples on the plane ``z = a + b j + c i``.

    Breadth-first from the given seeds inside rows ``i0..i1-1`` / columns ``j0..j1-1``:
    a sample joins when it is valid, unclaimed (``owner < 0``), within ``factor * t_p`` of
    the plane, and its step from the neighbour it is reached from follows the plane within
    ``factor * t_p``. Members get ``mark == stamp``; returns their count (in ``qi/qj[:n]``).
    """
    h, w = z.shape
    n = 0
    for s in range(n_seeds):
        i, j = seeds_i[s], seeds_j[s]
        if mark[i, j] == stamp:
            continue
        mark[i, j] = stamp
        qi[n] = i
        qj[n] = j
        n += 1
    head = 0
    while head < n:
        i, j = qi[head], qj[head]
        head += 1
        zi = z[i, j]
        for d in range(4):
            if d == 0:
                a2, b2 = i - 1, j
            elif d == 1:
                a2, b2 = i + 1, j
            elif d == 2:
                a2, b2 = i, j - 1
            else:
                a2, b2 = i, j + 1
            if a2 < i0 or a2 >= i1 or b2 < j0 or b2 >= j1:
                continue
            if mark[a2, b2] == stamp or not valid[a2, b2] or owner[a2, b2] >= 0:
                continue
            zn = z[a2, b2]
            t = factor * noise_tolerance(zn, k_sigma, t_min)
            pn = a + b * b2 + c * a2
            if abs(zn - pn) > t:
                continue
            step_plane = (b * (b2 - j) + c * (a2 - i))
            if abs((zn - zi) - step_plane) > t:
                continue
            mark[a2, b2] = stamp
            qi[n] = a2
            qj[n] = b2
            n += 1
    return n


@njit(cache=True)
def _fit(z, qi, qj, n, a0, b0, c0):
    """Least-squares plane ``z = a + b j + c i`` through the samples ``qi/qj[:n]``.

    Falls back to the given plane's slopes (refitting only the offset) when the samples are
    collinear or too few.
    """
    if n == 0:
        return a0, b0, c0
    mj = 0.0
    mi = 0.0
    mz = 0.0
    for k in range(n):
        mj += qj[k]
        mi += qi[k]
        mz += z[qi[k], qj[k]]
    mj /= n
    mi /= n
    mz /= n
    sjj = 0.0
    sii = 0.0
    sij = 0.0
    sjz = 0.0
    siz = 0.0
    for k in range(n):
        dj = qj[k] - mj
        di = qi[k] - mi
        dz = z[qi[k], qj[k]] - mz
        sjj += dj * dj
        sii += di * di
        sij += dj * di
        sjz += dj * dz
        siz += di * dz
    det = sjj * sii - sij * sij
    if n < 3 or det <= 1e-9 * (sjj + sii + 1e-12) ** 2 or det <= 1e-12:
        # collinear samples: the slope along their line from the data, the other kept
        b, c = b0, c0
        if sjj > 1e-12 and sii <= 1e-12:
            b = sjz / sjj
        elif sii > 1e-12 and sjj <= 1e-12:
            c = siz / sii
        return mz - b * mj - c * mi, b, c
    b = (sjz * sii - siz * sij) / det
    c = (siz * sjj - sjz * sij) / det
    return mz - b * mj - c * mi, b, c


@njit(cache=True)
def _lcg(state):
    state = (state * 6364136223846793005 + 1442695040888963407) & 0x7FFFFFFFFFFFFFFF
    return state


@njit(cache=True)
def _facets_kernel(z, cell, k_sigma, t_min, alpha, n_seeds, expansion, seed):
    h, w = z.shape
    valid = np.empty((h, w), np.bool_)
    for i in range(h):
        for j in range(w):
            valid[i, j] = z[i, j] == z[i, j]
    s, gx, gy, mean = _smooth(z, valid)
    zz = z.astype(np.float64)
    ny = (h + cell - 1) // cell
    nx = (w + cell - 1) // cell
    owner = np.full((h, w), -1, np.int32)
    mark = np.zeros((h, w), np.int64)
    stamp = 0
    qi = np.empty(h * w, np.int64)
    qj = np.empty(h * w, np.int64)
    bi = np.empty(h * w, np.int64)
    bj = np.empty(h * w, np.int64)
    planes = np.zeros((ny * nx, 3), np.float64)
    cells = np.full(ny * nx, -1, np.int64)
    ci = np.empty(cell * cell, np.int64)
    cj = np.empty(cell * cell, np.int64)
    one_i = np.empty(1, np.int64)
    one_j = np.empty(1, np.int64)
    n_fac = 0
    state = np.int64(seed) * 7919 + 12345
    for cy in range(ny):
        for cx in range(nx):
            i0, i1 = cy * cell, min(h, (cy + 1) * cell)
            j0, j1 = cx * cell, min(w, (cx + 1) * cell)
            # seed candidates: smooth samples (the 3x3 mean agrees with the raw depth)
            nc = 0
            for i in range(i0, i1):
                for j in range(j0, j1):
                    if valid[i, j] and abs(zz[i, j] - mean[i, j]) <= noise_tolerance(zz[i, j], k_sigma, t_min):
                        ci[nc] = i
                        cj[nc] = j
                        nc += 1
            if nc == 0:
                for i in range(i0, i1):
                    for j in range(j0, j1):
                        if valid[i, j]:
                            ci[nc] = i
                            cj[nc] = j
                            nc += 1
            if nc == 0:
                continue
            best_e = -1e30
            best_n = 0
            best_a = 0.0
            best_b = 0.0
            best_c = 0.0
            tries = min(n_seeds, nc)
            for t in range(tries):
                if nc <= n_seeds:
                    pick = t
                else:
                    state = _lcg(state)
                    pick = (state >> 17) % nc
                i, j = ci[pick], cj[pick]
                b = gx[i, j]
                c = gy[i, j]
                a = s[i, j] - b * j - c * i
                one_i[0] = i
                one_j[0] = j
                stamp += 1
                n = _grow(zz, valid, owner, i0, i1, j0, j1, a, b, c, one_i, one_j, 1,
                          k_sigma, t_min, 1.0, stamp, mark, qi, qj)
                if n >= 3:
                    a, b, c = _fit(zz, qi, qj, n, a, b, c)
                    stamp += 1
                    n = _grow(zz, valid, owner, i0, i1, j0, j1, a, b, c, one_i, one_j, 1,
                              k_sigma, t_min, 1.0, stamp, mark, qi, qj)
                # energy, Eq. 1: N(s) - alpha * S(s) (boundary edges of the region)
                e_b = 0
                for k in range(n):
                    i2, j2 = qi[k], qj[k]
                    if i2 == 0 or mark[i2 - 1, j2] != stamp:
                        e_b += 1
                    if i2 == h - 1 or mark[i2 + 1, j2] != stamp:
                        e_b += 1
                    if j2 == 0 or mark[i2, j2 - 1] != stamp:
                        e_b += 1
                    if j2 == w - 1 or mark[i2, j2 + 1] != stamp:
                        e_b += 1
                e = n - alpha * e_b
                if e > best_e:
                    best_e = e
                    best_n = n
                    best_a, best_b, best_c = a, b, c
                    for k in range(n):
                        bi[k] = qi[k]
                        bj[k] = qj[k]
            if best_n == 0:
                continue
            a, b, c = _fit(zz, bi, bj, best_n, best_a, best_b, best_c)
            for k in range(best_n):
                owner[bi[k], bj[k]] = n_fac
            planes[n_fac, 0] = a
            planes[n_fac, 1] = b
            planes[n_fac, 2] = c
            cells[n_fac] = cy * nx + cx
            n_fac += 1
    # expansion (section IV-B): 3x3 cells, unclaimed samples within 1.6 t_p, contiguous
    order = np.arange(n_fac)
    for k in range(n_fac - 1, 0, -1):  # seeded Fisher-Yates: "in a random order"
        state = _lcg(state)
        r = (state >> 17) % (k + 1)
        tmp = order[k]
        order[k] = order[r]
        order[r] = tmp
    for o in range(n_fac):
        f = order[o]
        cy, cx = cells[f] // nx, cells[f] % nx
        i0, i1 = max(0, (cy - 1) * cell), min(h, (cy + 2) * cell)
        j0, j1 = max(0, (cx - 1) * cell), min(w, (cx + 2) * cell)
        nb = 0
        for i in range(i0, i1):
            for j in range(j0, j1):
                if owner[i, j] == f:
                    bi[nb] = i
                    bj[nb] = j
                    nb += 1
        stamp += 1
        n = _grow(zz, valid, owner, i0, i1, j0, j1, planes[f, 0], planes[f, 1], planes[f, 2],
                  bi, bj, nb, k_sigma, t_min, expansion, stamp, mark, qi, qj)
        for k in range(n):
            owner[qi[k], qj[k]] = f
    return owner, planes[:n_fac].copy()


@njit(cache=True)
def _axis_kernel(z, ignore, k_sigma, t_min, continuation, spikes):
    """Samples between their neighbours' surfaces across a depth jump (module notes).

    Returns ``(flying, between)``: ``between`` marks every valid sample through which one of
    the four axes (horizontal, vertical, two diagonals) crosses a jump (one neighbour nearer,
    the opposite one farther, by more than ``t_p``; with ``spikes`` also both nearer or both
    farther); ``flying`` those of them for which, on such an axis, neither side's surface
    continues to the sample (the linear extrapolation of the next two samples misses it by
    more than ``continuation * t_p``).
    """
    h, w = z.shape
    out = np.zeros((h, w), np.bool_)
    btw = np.zeros((h, w), np.bool_)
    for i in range(h):
        for j in range(w):
            zc = z[i, j]
            if zc != zc:
                continue
            t = noise_tolerance(zc, k_sigma, t_min)
            ct = continuation * t
            for ax in range(4):
                di, dj = axis_offset(ax)
                a1, b1 = i - di, j - dj
                a2, b2 = i + di, j + dj
                if a1 < 0 or a1 >= h or b1 < 0 or b1 >= w or a2 < 0 or a2 >= h or b2 < 0 or b2 >= w:
                    continue
                za = z[a1, b1]
                zb = z[a2, b2]
                if za != za or zb != zb or ignore[a1, b1] or ignore[a2, b2]:
                    continue
                crossing = (za < zc - t and zb > zc + t) or (zb < zc - t and za > zc + t)
                spike = spikes and ((za > zc + t and zb > zc + t) or (za < zc - t and zb < zc - t))
                if not (crossing or spike):
                    continue
                btw[i, j] = True
                cont = False
                tested = False
                for side in range(2):
                    if side == 0:
                        z1 = za
                        a3, b3 = i - 2 * di, j - 2 * dj
                    else:
                        z1 = zb
                        a3, b3 = i + 2 * di, j + 2 * dj
                    if a3 < 0 or a3 >= h or b3 < 0 or b3 >= w:
                        continue
                    z3 = z[a3, b3]
                    if z3 != z3 or ignore[a3, b3]:
                        continue
                    tested = True
                    if abs(zc - (2.0 * z1 - z3)) <= ct:
                        cont = True
                if tested and not cont:  # (untestable at borders / holes: not flagged)
                    out[i, j] = True
    return out, btw


# --------------------------------------------------------------------------------------
# public API


@dataclass(frozen=True)
class Facets:
    """Planar facet superpixels of a depth image (:func:`facet_superpixels`).

    Attributes
    ----------
    labels : (h, w) int32
        Facet of every sample, ``-1`` where no facet claims it (mixed, very noisy or invalid).
    planes : (n, 3) float64
        ``(a, b, c)`` of facet ``k``: ``z = a + b * j + c * i`` metres at sample (row i, column j).
    sigma_rel : float
        The relative noise the thresholds were derived from.
    threshold_sigmas : float
        ``k``: the plane threshold is ``max(k * sigma_rel * z, min_threshold)``.
    min_threshold : float
        Floor of the plane threshold, metres.
    """

    labels: np.ndarray
    planes: np.ndarray
    sigma_rel: float
    threshold_sigmas: float
    min_threshold: float

    def threshold(self, z):
        """Plane threshold ``t_p`` (metres) at depth ``z`` (metres)."""
        return np.maximum(self.threshold_sigmas * self.sigma_rel * np.asarray(z), self.min_threshold)


def facet_superpixels(
    depth,
    *,
    cell: int = 4,
    sigma_rel: float | None = None,
    threshold_sigmas: float = THRESHOLD_SIGMAS,
    min_threshold: float = MIN_THRESHOLD,
    alpha: float = 0.5,
    n_seeds: int = 8,
    expansion: float = EXPANSION,
    seed: int = 0,
) -> Facets:
    """Depth-only planar facet superpixels of a ToF depth image (Morris et al. 2016).

    Parameters
    ----------
    depth : (h, w) float array
        ToF depth in metres at its own raster, NaN = invalid (never claimed).
    cell : int
        Grid cell size in samples (section IV-A: "on the order of the smallest features").
        Default 4.
    sigma_rel : float, optional
        Relative noise (std = ``sigma_rel * z``); estimated by :func:`estimate_noise` when None.
    threshold_sigmas : float
        Plane threshold in noise stds, ``t_p = threshold_sigmas * sigma_rel * z`` (default 2.5).
    min_threshold : float
        Floor of ``t_p`` in metres (default 0.002; Morris et al. use a fixed 5 mm).
    alpha : float
        Weight of the boundary-edge penalty of Eq. 1 (default 0.5, the paper's).
    n_seeds : int
        Seed points tried per cell (default 8).
    expansion : float
        Threshold factor of the expansion step (default 1.6, section IV-B).
    seed : int
        Seed of the random seed-point choice and expansion order (deterministic).

    Returns
    -------
    Facets
        Labels (``-1`` = unclaimed), planes and the thresholds used.

    Raises
    ------
    ParameterError
        Bad ``depth`` or a parameter out of range.

    References
    ----------
    D. Morris, S. Imran, J. Chen, D. M. Kramer, "Growing Depth Image Superpixels for Foliage
    Modeling", CRV 2016, section IV-A (Eq. 1) and IV-B.
    """
    z = _check_depth(depth)
    cell = _check_positive("cell", cell, integer=True)
    threshold_sigmas = _check_positive("threshold_sigmas", threshold_sigmas)
    min_threshold = _check_positive("min_threshold", min_threshold, allow_zero=True)
    alpha = _check_positive("alpha", alpha, allow_zero=True)
    n_seeds = _check_positive("n_seeds", n_seeds, integer=True)
    expansion = _check_positive("expansion", expansion)
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ParameterError(f"seed: expected an integer, found {seed!r}")
    if sigma_rel is None:
        sigma_rel = estimate_noise(z)
    sigma_rel = _check_positive("sigma_rel", sigma_rel)
    if np.isnan(z).all():
        return Facets(np.full(z.shape, -1, np.int32), np.zeros((0, 3)), sigma_rel, threshold_sigmas, min_threshold)
    owner, planes = _facets_kernel(z, cell, threshold_sigmas * sigma_rel, min_threshold, alpha, n_seeds, expansion, int(seed))
    return Facets(owner, planes, sigma_rel, threshold_sigmas, min_threshold)


def flying_pixels(
    depth,
    *,
    confidence=None,
    min_confidence: float = 0.5,
    continuation: float = 1.5,
    use_facets: bool = False,
    spikes: bool = False,
    return_facets: bool = False,
    **facet_params,
):
    """Mixed (flying) ToF samples, found in the low-resolution domain.

    A valid sample is flying when a depth jump runs through it (along one of the four axes,
    one neighbour is nearer and the opposite one farther by more than the plane threshold
    ``t_p``: it lies *between* its neighbours' surfaces) and

    * on such an axis it continues neither side's surface: the linear extrapolation of the
      next two samples on either side misses it by more than ``continuation * t_p`` (a mixed
      depth lies on neither surface; an edge sample continues its own);
    * or no depth facet claims it (:func:`facet_superpixels`, grown over the samples not
      flagged by the first test: a facet seeded on a mixed sample could bridge the jump);
    * or its ``confidence`` is below ``min_confidence`` (phasor coherence: the returns of a
      mixed pixel partly cancel).

    Parameters
    ----------
    depth : (h, w) float array
        ToF depth in metres, NaN = invalid (never flying: already excluded).
    confidence : (h, w) float array, optional
        Per-sample confidence in [0, 1] (e.g. the plate's ``confidence`` channel), same shape.
    min_confidence : float
        Samples below this confidence that lie between surfaces are flying (default 0.5).
    continuation : float
        Tolerance of the surface-continuation test in plane thresholds (default 1.5: the
        extrapolation of two noisy samples carries sqrt(6) times their noise).
    use_facets : bool
        Also flag samples between surfaces that no facet claims (default False: on slanted
        surfaces every sample lies between its neighbours, and the few that no facet claims
        there, at borders and in high curvature, are not mixed).
    spikes : bool
        Also test samples nearer (or farther) than both neighbours of an axis, as thin
        structures make them (default False: a thin gap between fingers makes one too).
    return_facets : bool
        Also return the :class:`Facets` (grown over the samples the first test left).
    **facet_params
        Keyword arguments of :func:`facet_superpixels` (``sigma_rel``, ``threshold_sigmas``,
        ``min_threshold`` also set the plane threshold ``t_p`` of the tests here).

    Returns
    -------
    (h, w) bool array
        True at flying samples (and the facets with ``return_facets``).

    Raises
    ------
    ParameterError
        Bad ``depth``/``confidence`` or parameters.

    References
    ----------
    D. Morris et al., CRV 2016, section IV-B (unclaimed pixels at discontinuities);
    T. Hach et al., EI 2016, "Prior Art" and Fig. 2 (flying pixels lie in between).
    """
    z = _check_depth(depth)
    continuation = _check_positive("continuation", continuation, allow_zero=True)
    min_confidence = _check_positive("min_confidence", min_confidence, allow_zero=True)
    params = dict(facet_params)
    if params.get("sigma_rel") is None:
        params["sigma_rel"] = estimate_noise(z)
    sigma_rel = _check_positive("sigma_rel", params["sigma_rel"])
    k = _check_positive("threshold_sigmas", params.get("threshold_sigmas", THRESHOLD_SIGMAS))
    t_min = _check_positive("min_threshold", params.get("min_threshold", MIN_THRESHOLD), allow_zero=True)
    if confidence is not None:
        conf = np.asarray(confidence)
        if conf.shape != z.shape:
            raise ParameterError(f"confidence: expected shape {z.shape} (same as depth), found {conf.shape}")
        if not (np.issubdtype(conf.dtype, np.floating) or np.issubdtype(conf.dtype, np.integer)):
            raise ParameterError(f"confidence: expected a float array in [0, 1], found dtype {conf.dtype}")
        conf = np.nan_to_num(conf.astype(np.float32), nan=0.0)
    # two passes: the second ignores the neighbours the first flagged, so that a sample next
    # to a mixed one is not taken for mixed because the mixed one lies between
    none = np.zeros(z.shape, np.bool_)
    first, _ = _axis_kernel(z, none, k * sigma_rel, t_min, float(continuation), bool(spikes))
    flying, between = _axis_kernel(z, first, k * sigma_rel, t_min, float(continuation), bool(spikes))
    facets = None
    if use_facets or return_facets:
        facets = facet_superpixels(np.where(flying, np.nan, z).astype(np.float32), **params)
        if use_facets:
            flying |= between & (facets.labels < 0) & np.isfinite(z)
    if confidence is not None:
        flying |= between & (conf < min_confidence)
    return (flying, facets) if return_facets else flying
