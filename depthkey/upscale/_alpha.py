"""Edge pixels the near surface claimed but whose colour is mostly the far side's, given back
(used by the superpixel upscaler).

At a depth edge the lens spreads each surface's colour over the pixels either side: the pixel
on the edge is a mix, ``c = a F + (1 - a) B`` in scene-linear light, of the near surface's
colour ``F`` and the far one's ``B``. SLIC, pulled by its compactness term and deciding in
L*a*b* (not linear in the mix), often gives a pixel that is mostly background to the
foreground superpixel next to it: on Middlebury a third of the pixels just outside the objects
carried the object's depth, most of them less than half the object's colour.

Every pixel on the near side of a depth edge (a 4-neighbour farther by more than the noise
tolerance of both, as the edge refinement's marks) is decided again from the colours two
pixels away on the line through it and that neighbour: ``A`` on its own side (on its own
surface, within the tolerance) and ``B`` on the neighbour's (on the neighbour's surface). Its
share of its own side's colour is the least-squares mix ``a = <c - B, A - B> / |A - B|^2``
(the two-colour compositing equation, as :mod:`depthkey.key`'s edge anti-aliasing solves it).
Below ``threshold`` (one half) the pixel takes the farther neighbour's depth (one that a
neighbour carries: nothing in between is made), superpixel id and confidence. Where the two
sides' colours are too alike to tell (``|A - B|^2`` below ``contrast`` times ``|A|^2 +
|B|^2``, so exposure does not matter) the pixel stays; of several farther neighbours, the one
whose side the pixel's colour shares most decides. One Jacobi pass: every decision reads the
depths as painted, so an edge moves by one pixel at most.

Only the near side gives pixels up. A background pixel that is mostly the foreground's colour
stays with the background: a hard key from the depth is then a pixel narrow there, and its
anti-aliasing (:func:`depthkey.key.antialias_matte`) gives that pixel its coverage back. A
foreground pixel that is mostly background puts the background's colour into the key's edge,
the fringe a compositor chokes the matte to remove. ``grow`` re-decides the far side too
(a far pixel whose share of the near side's colour is at least ``grow`` joins the near
surface); the upscaler does not use it: on the benchmark, re-deciding both sides at one half
raised NADEC on Middlebury, where re-deciding the near side alone lowers it.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from depthkey.facets import noise_tolerance

from ._coverage import pass_inputs

__all__ = ["alpha_edges", "apart", "EDGE_ALPHA", "EDGE_OFFSET", "EDGE_CONTRAST"]

#: The least share of the near side's colour of an edge pixel that stays on the near surface.
EDGE_ALPHA = 0.5
#: Distance (pixels) of the colours ``A`` and ``B`` of each side from the edge pixel.
EDGE_OFFSET = 2
#: The sides' colours must differ by at least this share of their energy, ``|A - B|^2 >=
#: contrast (|A|^2 + |B|^2)``, for the pixel's mix to be measured.
EDGE_CONTRAST = 0.01


@njit(cache=True, inline="always")
def _step(d):
    """Direction ``d`` (1..4: right, left, down, up) as ``(dy, dx)``."""
    if d == 1:
        return 0, 1
    if d == 2:
        return 0, -1
    if d == 3:
        return 1, 0
    return -1, 0


@njit(cache=True, inline="always")
def apart(za, zb, k_sigma, min_tol):
    """Depths on different surfaces: apart by more than the noise tolerance of both (False
    when either is NaN). The upscaler's edge refinement marks its edges with it too."""
    return abs(zb - za) > noise_tolerance(max(za, zb), k_sigma, min_tol)


@njit(cache=True, inline="always")
def _row_apart(za, zb, k_sigma, min_tol, flag):
    """``flag[x]``: ``za[x]`` and ``zb[x]`` lie on different surfaces (0 where either is NaN)."""
    for x in range(za.size):
        flag[x] = np.uint8(apart(za[x], zb[x], k_sigma, min_tol))


@njit(cache=True, inline="always")
def _pixel(out, rgb, y, x, k_sigma, min_tol, threshold, grow, contrast, off):
    """The direction (1..4) of the neighbour whose depth edge pixel (``y``, ``x``) takes, 0 to stay."""
    H, W = out.shape
    zp = out[y, x]
    best = np.inf
    bd = 0
    for d in range(1, 5):
        dy, dx = _step(d)
        ay, ax = y - off * dy, x - off * dx
        by, bx = y + off * dy, x + off * dx
        if ay < 0 or ay >= H or ax < 0 or ax >= W or by < 0 or by >= H or bx < 0 or bx >= W:
            continue
        zq = out[y + dy, x + dx]
        if not apart(zp, zq, k_sigma, min_tol):
            continue
        za = out[ay, ax]
        zb = out[by, bx]
        if not (za == za and zb == zb) or apart(zp, za, k_sigma, min_tol) or apart(zq, zb, k_sigma, min_tol):
            continue  # A is not on the pixel's surface, or B not on the neighbour's
        s = 0.0
        n2 = 0.0
        e = 0.0
        for ch in range(3):
            a_ = rgb[ay, ax, ch]
            b_ = rgb[by, bx, ch]
            s += (rgb[y, x, ch] - b_) * (a_ - b_)
            n2 += (a_ - b_) * (a_ - b_)
            e += a_ * a_ + b_ * b_
        if not n2 > contrast * e:  # also n2 > 0: the sides differ
            continue
        own = s / n2  # the pixel's share of its own side's colour
        near = zq > zp
        share = own if near else 1.0 - own  # ... of the near side's
        if ((share < threshold) if near else (share >= grow)) and own < best:
            best = own
            bd = d
    return bd


@njit(cache=True, parallel=True)
def _decide(out, rgb, k_sigma, min_tol, threshold, grow, contrast, off, src, cnt, n_chunks):  # pragma: no cover - numba
    """Per pixel the direction (1..4) of the neighbour whose depth it takes, 0 to stay, in
    ``src`` (rows padded to whole 8-byte words); the number of moving pixels per row in
    ``cnt``. Rows in chunks: each row's right and lower neighbours are compared once (``h``,
    ``v``), the upper from the row before; the edge pixels are found eight at a time."""
    H, W = out.shape
    Wp = src.shape[1]
    for ch in prange(n_chunks):
        y0 = ch * H // n_chunks
        y1 = (ch + 1) * H // n_chunks
        h = np.zeros(W, np.uint8)
        v = np.zeros(W, np.uint8)
        up = np.zeros(W, np.uint8)
        e = np.zeros(Wp, np.uint8)
        words = e.view(np.uint64)
        if y0 > 0:
            _row_apart(out[y0 - 1], out[y0], k_sigma, min_tol, up)
        for y in range(y0, y1):
            row = out[y]
            _row_apart(row[:-1], row[1:], k_sigma, min_tol, h[:-1])
            if y + 1 < H:
                _row_apart(row, out[y + 1], k_sigma, min_tol, v)
            else:
                v[:] = 0
            e[0] = h[0] | v[0] | up[0]
            for x in range(1, W):
                e[x] = h[x] | h[x - 1] | v[x] | up[x]
            src[y, :] = 0
            c = 0
            for k in range(words.size):
                if words[k] == 0:
                    continue
                for x in range(8 * k, min(W, 8 * k + 8)):
                    if e[x]:
                        d = _pixel(out, rgb, y, x, k_sigma, min_tol, threshold, grow, contrast, off)
                        src[y, x] = d
                        c += d != 0
            cnt[y] = c
            up[:] = v


@njit(cache=True, parallel=True)
def _apply(out, labels, with_labels, conf, with_conf, src, cnt):  # pragma: no cover - numba
    """Move the decided pixels (read first, then written: Jacobi); their number."""
    H, W = out.shape
    start = np.zeros(H + 1, np.int64)
    for y in range(H):
        start[y + 1] = start[y] + cnt[y]
    n = start[H]
    py = np.empty(n, np.int32)
    px = np.empty(n, np.int32)
    nz = np.empty(n, np.float32)
    nl = np.empty(n if with_labels else 0, np.int32)
    nc = np.empty(n if with_conf else 0, np.float32)
    for y in prange(H):
        if cnt[y] == 0:
            continue
        k = start[y]
        words = src[y].view(np.uint64)
        for u in range(words.size):
            if words[u] == 0:
                continue
            for x in range(8 * u, min(W, 8 * u + 8)):
                d = src[y, x]
                if d == 0:
                    continue
                dy, dx = _step(d)
                py[k] = y
                px[k] = x
                nz[k] = out[y + dy, x + dx]
                if with_labels:
                    nl[k] = labels[y + dy, x + dx]
                if with_conf:
                    nc[k] = conf[y + dy, x + dx]
                k += 1
    for i in prange(n):
        out[py[i], px[i]] = nz[i]
        if with_labels:
            labels[py[i], px[i]] = nl[i]
        if with_conf:
            conf[py[i], px[i]] = nc[i]
    return n


def alpha_edges(out, rgb, k_sigma, *, threshold=EDGE_ALPHA, grow=None, labels=None, conf=None, min_tol=0.002,
                offset=EDGE_OFFSET, contrast=EDGE_CONTRAST):
    """Give the far side back the near side's edge pixels that carry mostly its colour
    (module notes), in place.

    Parameters
    ----------
    out : (H, W) float32
        Painted depth, metres (NaN: none); modified in place.
    rgb : (H, W, 3) float
        Scene-linear RGB of the same raster.
    k_sigma : float
        Noise tolerance per metre of depth (``tolerance * sigma_rel``).
    threshold : float
        The least share of the near side's colour of an edge pixel that stays on the near
        surface.
    grow : float, optional
        Also move a far side's edge pixel to the near surface when its share of the near
        side's colour is at least this (default: never).
    labels : (H, W) int32, optional
        Superpixel ids of the same raster; the moved pixels take their neighbour's (in place).
    conf : (H, W) float32, optional
        Confidence; the moved pixels take their neighbour's (in place).
    min_tol, offset, contrast
        The smallest tolerance (metres), :data:`EDGE_OFFSET`, :data:`EDGE_CONTRAST`.

    Returns
    -------
    int
        The number of pixels moved.
    """
    H, W = out.shape
    rgb = np.ascontiguousarray(rgb, np.float32)
    src = np.empty((H, (W + 7) // 8 * 8), np.uint8)
    cnt = np.empty(H, np.int64)
    # float32 tolerances: the row comparisons stay in single precision (twice the SIMD width)
    grow = np.inf if grow is None else grow
    _decide(out, rgb, np.float32(k_sigma), np.float32(min_tol), float(threshold), float(grow), float(contrast),
            int(offset), src, cnt, min(H, 32))
    _, _, (with_labels, lab_in), (with_conf, conf_in) = pass_inputs(out, labels, conf, None, None)
    return int(_apply(out, lab_in, with_labels, conf_in, with_conf, src, cnt))
