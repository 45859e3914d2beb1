"""Entropy Rate Superpixels (Liu et al. 2011): our own numba implementation.

The image is a graph: one vertex per pixel, edges to the 4 (or 8) neighbours with the
Gaussian similarity ``w = exp(-d^2 / (2 sigma^2))`` of the CIE L*a*b* distance ``d``
(diagonal distances times sqrt 2, as in the authors' C++), and a self loop per vertex that
keeps its total incident weight constant (the weight of every edge not selected sits in
the loops of its two ends). Superpixels are the connected components of a selected edge
set ``A``, grown greedily to maximise (Eq. 3 of Hach et al.)::

    F(A) = H(A) + lambda * B(A)

``H`` the entropy rate of the random walk on ``(V, A)``, ``B`` the entropy of the cluster
size distribution. Adding edge ``(i, j)`` of weight ``w`` gains (natural logs, ``c`` the
loop weights after the edge is taken out of them)::

    dH = f(w + c_i) - f(c_i) - f(w) + f(w + c_j) - f(c_j) - f(w),   f(x) = x log x
    dB = -h(|S_a|, |S_b|) / N,   h(a, b) = (a + b) log2(a + b) - a log2 a - b log2 b

and the balancing weight is normalised as in the reference code: ``lambda' = lambda *
K * max_e dH / (1 - 2 / N)``. Both gains only shrink as edges are added (submodularity),
so stale heap keys are upper bounds and the greedy is *lazy*: pop the top edge of a
max-heap, recompute its gain, accept it if it is still not below the next key, else
push it back down; an edge inside one cluster is dropped. A union-find holds the
clusters; the greedy stops at exactly ``n_segments`` clusters.

Speed (how this differs from the original)
------------------------------------------
The reference C++ runs one lazy greedy over every pixel edge (~8.3 M edges at 1080p,
8-connected) and takes ~47 s per 1080p frame; this module's ``micro_size=1`` mode does
exactly that and takes 30-50 s. The default schedule uses the same gains and the same
lazy rule in two stages:

1. **Tiles** (pixel level, parallel). The image is cut into 64 x 64 tiles, and the lazy
   greedy runs inside each tile over the tile's horizontal and vertical edges. The gain
   of an edge depends only on the loop weights of its two pixels and the sizes of its
   two clusters, and inside a tile only the tile's own edges change those, so each tile
   is exactly the global greedy restricted to its edges. All tiles stop at one common
   gain level ``tau`` (an edge below it would, in the global greedy, wait for better
   edges elsewhere), and no cluster may grow beyond ``S / 8`` pixels (``S = H W / K``),
   so that tile borders do not end up as straight superpixel borders. ``tau`` is the
   median, over about 32 tiles spread over the image and run on scratch copies, of the
   gain of the merge that brings a tile down to ``tile_pixels / micro_size`` clusters.
   Edges whose gain bound is below ``tau`` never enter a tile's heap.
2. **Global** (cluster level). Every edge between two stage-1 clusters is a candidate
   (the diagonal ones of an 8-connected graph from here on). The edges between the
   same two clusters keep sharing both cluster roots, so they have the same balancing
   gain and the best of them is the one with the largest entropy gain; the heap holds
   one entry per adjacent cluster pair, whose best entropy gain is cached and
   re-scanned only when the loop weight of one of its pixels changed. This selects
   exactly the edges the edge-level heap would, at a fraction of the heap operations.
   Whenever the cluster count has fallen by a factor of 3 (while above 12 ``K``) the
   pairs are rebuilt on the current clusters (a fresh heap of exact keys continues the
   greedy unchanged); the greedy ends at exactly ``n_segments`` clusters.

What differs from the original is stage 1 only: merges inside different tiles are not
interleaved by gain, a tile's greedy stops at the sampled level ``tau`` and at the size
cap, and diagonal edges wait for stage 2. Stage 2 is the original greedy. On a 1080p
frame (Middlebury 2005 "art") the total gain ``F`` reached is 0.06 % (2,000
superpixels) and 0.5 % (14,000) below the exact greedy's, the recall of ground-truth
depth edges (within 2 px) 0.892 vs 0.902 and 0.980 vs 0.983, and the share of pixels
more than 4 disparity levels from their superpixel's median 4.6 % vs 4.5 % and 1.7 %
vs 1.6 %, at 2-4 s instead of 25-50 s; ``benchmarks/bench_ers_crs_speed.py`` times it
against scikit-image SLIC. Independently of the schedule, the edge weights use
Euclidean L*a*b* distances where the reference code uses the L1 distance of 8-bit RGB
(with ``sigma = 5 * 3``).

With 8-connectivity a cluster may touch itself only diagonally; every extra 4-connected
fragment of a cluster is finally given to the 4-adjacent cluster it shares the largest
edge weight with (the cluster count stays ``n_segments``). 4-connected graphs need no
such step.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from depthkey.errors import ParameterError
from depthkey.superpixels._common import (
    validate_image,
    validate_int,
    validate_lab,
    validate_n_segments,
    validate_nonneg,
    validate_positive,
)

__all__ = ["ers"]

_TILE = 64  # tile side of stage 1 (pixel level, parallel), pixels
_SAMPLE_TILE = 64  # tile side of the gain-level sample, pixels
_N_SAMPLE = 32  # number of sample tiles
_REGROUP = 3.0  # stage 2 rebuilds its edge groups whenever the count fell by this factor
_MICRO = 9.0  # automatic micro_size: S / _MICRO, between 2 and 16
_CAP1 = 8.0  # stage-1 clusters are at most S / _CAP1 pixels (S = H W / K)
_INV_LN2 = 1.0 / math.log(2.0)


# --------------------------------------------------------------------------------------
# graph
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _xlogx(x):
    if x > 0.0:
        return x * math.log(x)
    return 0.0


@numba.njit(cache=True)
def _slog(s):
    """``s log2 s`` for a cluster size ``s >= 1``."""
    return s * math.log(s) * _INV_LN2


@numba.njit(cache=True)
def _slog_table(n):
    """``table[s] = s log2 s`` for ``s = 0..n``."""
    t = np.zeros(n + 1, dtype=np.float64)
    for s in range(2, n + 1):
        t[s] = _slog(np.float64(s))
    return t


@numba.njit(cache=True)
def _offset(d, w):
    if d == 0:
        return 1
    if d == 1:
        return w
    if d == 2:
        return w + 1
    return 1 - w


@numba.njit(cache=True)
def _valid(y, x, d, h, w):
    if d == 0:
        return x + 1 < w
    if d == 1:
        return y + 1 < h
    if d == 2:
        return x + 1 < w and y + 1 < h
    return x + 1 < w and y > 0


@numba.njit(cache=True)
def _er_gain(we, p, q, loop, floop):
    """Entropy-rate gain of selecting edge ``(p, q)`` of weight ``we`` (nats).

    ``f(w + c_p) - f(c_p) - f(w) + f(w + c_q) - f(c_q) - f(w)`` with ``c = loop - w`` the
    loop weight without the edge and ``floop = f(loop)`` cached per pixel.
    """
    return (floop[p] - _xlogx(loop[p] - we) + floop[q] - _xlogx(loop[q] - we)
            - 2.0 * _xlogx(we))


@numba.njit(cache=True, parallel=True)
def _build_graph(lab, sigma, n_dir):
    """Edge weights, loop weights, ``f(loop)`` and the largest initial ER gain.

    Edge ``p * n_dir + d`` joins pixel ``p = y * W + x`` with its neighbour in direction
    ``d``: 0 right, 1 down, 2 down-right, 3 up-right (2 and 3 only for 8-connectivity).
    Edges leaving the image have weight 0 and are never used.
    """
    h, w, _ = lab.shape
    n = h * w
    wt = np.zeros(n * n_dir, dtype=np.float64)
    inv = 1.0 / (2.0 * sigma * sigma)
    for yu in prange(h):
        y = np.int64(yu)
        for x in range(w):
            p = y * w + x
            l0 = np.float64(lab[y, x, 0])
            a0 = np.float64(lab[y, x, 1])
            b0 = np.float64(lab[y, x, 2])
            for d in range(n_dir):
                if not _valid(y, x, d, h, w):
                    continue
                q = p + _offset(d, w)
                yy = q // w
                xx = q - yy * w
                f = 1.0 if d < 2 else 2.0  # diagonal: (sqrt 2 * d)^2
                dl = l0 - lab[yy, xx, 0]
                da = a0 - lab[yy, xx, 1]
                db = b0 - lab[yy, xx, 2]
                wt[p * n_dir + d] = math.exp(-f * (dl * dl + da * da + db * db) * inv)
    loop = np.zeros(n, dtype=np.float64)
    floop = np.zeros(n, dtype=np.float64)
    for yu in prange(h):
        y = np.int64(yu)
        for x in range(w):
            p = y * w + x
            s = 0.0
            for d in range(n_dir):
                s += wt[p * n_dir + d]
            if x > 0:
                s += wt[(p - 1) * n_dir + 0]
            if y > 0:
                s += wt[(p - w) * n_dir + 1]
            if n_dir == 4:
                if y > 0 and x > 0:
                    s += wt[(p - w - 1) * n_dir + 2]
                if y < h - 1 and x > 0:
                    s += wt[(p + w - 1) * n_dir + 3]
            loop[p] = s
            floop[p] = _xlogx(s)
    row_max = np.zeros(h, dtype=np.float64)
    for yu in prange(h):
        y = np.int64(yu)
        best = 0.0
        for x in range(w):
            p = y * w + x
            for d in range(n_dir):
                we = wt[p * n_dir + d]
                if we > 0.0:
                    g = _er_gain(we, p, p + _offset(d, w), loop, floop)
                    if g > best:
                        best = g
        row_max[y] = best
    return wt, loop, floop, row_max.max()


# --------------------------------------------------------------------------------------
# union-find and max-heap
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _find(parent, i):
    # path halving
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@numba.njit(cache=True)
def _sift_down(key, idx, n, i):
    k = key[i]
    e = idx[i]
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and key[c + 1] > key[c]:
            c += 1
        if key[c] <= k:
            break
        key[i] = key[c]
        idx[i] = idx[c]
        i = c
    key[i] = k
    idx[i] = e


@numba.njit(cache=True)
def _heapify(key, idx, n):
    for i in range(n // 2 - 1, -1, -1):
        _sift_down(key, idx, n, i)


@numba.njit(cache=True)
def _pop(key, idx, n):
    """Remove the heap top; return the new size."""
    n -= 1
    if n > 0:
        key[0] = key[n]
        idx[0] = idx[n]
        _sift_down(key, idx, n, 0)
    return n


@numba.njit(cache=True)
def _next_key(key, n):
    """Largest key below the top (``-inf`` if none)."""
    nxt = -np.inf
    if n > 1:
        nxt = key[1]
        if n > 2 and key[2] > nxt:
            nxt = key[2]
    return nxt


# --------------------------------------------------------------------------------------
# stage 1: pixel-level lazy greedy inside tiles
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _tile_greedy(y0, y1, x0, x1, wt, loop, floop, n_dir, w, beta, target, tau, cap,
                 marks, at_marks, stab, parent, size, slog, write_back):
    """Lazy greedy over the horizontal / vertical edges of one tile.

    Works on tile-local copies of the loop weights and the union-find. Stops when the
    tile is down to ``target`` clusters, when the best gain falls below ``tau``, or
    when no edge is left; an edge whose clusters together exceed ``cap`` pixels is
    left for stage 2. With ``write_back`` the loops, ``f(loop)`` and the clusters
    (global union-find ``parent``, ``size``, ``slog``) are written back. The gain of
    the merge that brings the count down to ``marks[i]`` (descending) is stored in
    ``at_marks[i]`` (left as is if never reached). ``stab[s] = s log2 s`` for every
    possible cluster size. Returns the number of clusters.
    """
    tw = x1 - x0
    npx = (y1 - y0) * tw
    lwt = np.empty(2 * npx, dtype=np.float64)  # edge weights (right, down)
    lfw = np.empty(2 * npx, dtype=np.float64)  # 2 f(w) of the same edges
    ll = np.empty(npx, dtype=np.float64)
    lf = np.empty(npx, dtype=np.float64)
    lpar = np.empty(npx, dtype=np.int32)
    lsize = np.ones(npx, dtype=np.int32)
    key = np.empty(2 * npx, dtype=np.float64)
    idx = np.empty(2 * npx, dtype=np.int32)
    b2 = beta * 2.0  # h(1, 1) = 2 bits
    for i in range(npx):
        y = y0 + i // tw
        x = x0 + i - (i // tw) * tw
        p = y * w + x
        ll[i] = loop[p]
        lf[i] = floop[p]
        lpar[i] = i
        we = wt[p * n_dir] if x + 1 < x1 else 0.0
        lwt[2 * i] = we
        lfw[2 * i] = 2.0 * _xlogx(we)
        we = wt[p * n_dir + 1] if y + 1 < y1 else 0.0
        lwt[2 * i + 1] = we
        lfw[2 * i + 1] = 2.0 * _xlogx(we)
    # an edge whose gain bound is below tau can never be taken here: leave it out
    n = 0
    for i in range(npx):
        x = x0 + i - (i // tw) * tw
        if x + 1 < x1:
            v = _er_gain(lwt[2 * i], i, i + 1, ll, lf) - b2
            if v >= tau:
                key[n] = v
                idx[n] = 2 * i
                n += 1
        if i + tw < npx:
            v = _er_gain(lwt[2 * i + 1], i, i + tw, ll, lf) - b2
            if v >= tau:
                key[n] = v
                idx[n] = 2 * i + 1
                n += 1
    _heapify(key, idx, n)
    count = npx
    mi = 0
    while count > target and n > 0:
        e = idx[0]
        i = e >> 1
        j = i + 1 if (e & 1) == 0 else i + tw
        ri = _find(lpar, i)
        rj = _find(lpar, j)
        sz = lsize[ri] + lsize[rj]
        if ri == rj or sz > cap:
            # a cycle (dropped, as in the reference code) or a cluster too large for
            # this stage (left to stage 2)
            n = _pop(key, idx, n)
            continue
        we = lwt[e]
        g = (lf[i] - _xlogx(ll[i] - we) + lf[j] - _xlogx(ll[j] - we) - lfw[e]
             - beta * (stab[sz] - stab[lsize[ri]] - stab[lsize[rj]]))
        if g >= _next_key(key, n):
            if g < tau:
                break
            # still the best edge: select it
            if lsize[ri] < lsize[rj]:
                ri, rj = rj, ri
            lpar[rj] = ri
            lsize[ri] = sz
            ll[i] -= we
            ll[j] -= we
            lf[i] = _xlogx(ll[i])
            lf[j] = _xlogx(ll[j])
            count -= 1
            while mi < marks.size and count <= marks[mi]:
                at_marks[mi] = g
                mi += 1
            n = _pop(key, idx, n)
        elif g < tau:
            n = _pop(key, idx, n)
        else:
            key[0] = g
            _sift_down(key, idx, n, 0)
    if write_back:
        for i in range(npx):
            y = y0 + i // tw
            x = x0 + i - (i // tw) * tw
            p = y * w + x
            loop[p] = ll[i]
            floop[p] = lf[i]
            r = _find(lpar, i)
            ry = y0 + r // tw
            rx = x0 + r - (r // tw) * tw
            rp = ry * w + rx
            parent[p] = rp
            if r == i:
                size[p] = lsize[i]
                slog[p] = stab[lsize[i]]
    return count


@numba.njit(cache=True, parallel=True)
def _gain_levels(wt, loop, floop, n_dir, h, w, tile, beta, sizes):
    """Gain levels at which the greedy reaches clusters of ``sizes`` pixels (ascending).

    The lazy greedy runs (on scratch copies, without any size cap) on a sample of
    about ``_N_SAMPLE`` tiles spread over the image; level ``i`` is the median over the sample of
    the gain of the merge that brings a tile down to ``tile_pixels / sizes[i]``
    clusters (or of its last merge, if the tile runs out of edges first).
    """
    nty = (h + tile - 1) // tile
    ntx = (w + tile - 1) // tile
    # a regular sub-grid of about _N_SAMPLE tiles
    sy = min(nty, max(1, int(round(math.sqrt(_N_SAMPLE * nty / ntx)))))
    sx = min(ntx, max(1, _N_SAMPLE // sy))
    n_sample = sy * sx
    n_lev = sizes.size
    gains = np.full((n_sample, n_lev), np.inf, dtype=np.float64)
    stab = _slog_table(tile * tile)
    dummy_i = np.empty(1, dtype=np.int64)
    dummy_f = np.empty(1, dtype=np.float64)
    for su in prange(n_sample):
        i = np.int64(su) // sx
        j = np.int64(su) - i * sx
        ty = ((2 * i + 1) * nty) // (2 * sy)
        tx = ((2 * j + 1) * ntx) // (2 * sx)
        y0 = ty * tile
        y1 = min(y0 + tile, h)
        x0 = tx * tile
        x1 = min(x0 + tile, w)
        npx = (y1 - y0) * (x1 - x0)
        marks = np.empty(n_lev, dtype=np.int64)
        for i in range(n_lev):
            marks[i] = max(1, npx // sizes[i])
        row = gains[su]
        _tile_greedy(y0, y1, x0, x1, wt, loop, floop, n_dir, w, beta, marks[n_lev - 1],
                     -np.inf, npx, marks, row, stab, dummy_i, dummy_i, dummy_f, False)
        for i in range(1, n_lev):
            if row[i] == np.inf:  # level not reached: use the last merge's gain
                row[i] = row[i - 1]
    out = np.empty(n_lev, dtype=np.float64)
    for i in range(n_lev):
        out[i] = np.median(gains[:, i])
    return out


@numba.njit(cache=True, parallel=True)
def _tile_stage(wt, loop, floop, parent, size, slog, beta, n_dir, h, w, tile, tau, cap):
    """Stage 1: the lazy greedy inside every ``tile x tile`` block, in parallel.

    Candidates are the horizontal and vertical edges with both ends in the tile (the
    diagonal edges of an 8-connected graph wait for stage 2); every tile stops at the
    common gain level ``tau``, and no cluster grows beyond ``cap`` pixels. Each tile is
    thus the global greedy restricted to its own edges. Returns the cluster count.
    """
    nty = (h + tile - 1) // tile
    ntx = (w + tile - 1) // tile
    n_tiles = nty * ntx
    counts = np.zeros(n_tiles, dtype=np.int64)
    no_marks = np.empty(0, dtype=np.int64)
    no_gains = np.empty(0, dtype=np.float64)
    stab = _slog_table(tile * tile)
    for tu in prange(n_tiles):
        t = np.int64(tu)
        ty = t // ntx
        tx = t - ty * ntx
        y0 = ty * tile
        y1 = min(y0 + tile, h)
        x0 = tx * tile
        x1 = min(x0 + tile, w)
        c = _tile_greedy(y0, y1, x0, x1, wt, loop, floop, n_dir, w, beta, 1, tau, cap,
                         no_marks, no_gains, stab, parent, size, slog, True)
        counts[t] = c
    return counts.sum()


# --------------------------------------------------------------------------------------
# stage 2: global lazy greedy over groups of edges between cluster pairs
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _micro_ids(parent):
    """Clusters after stage 1 -> ids ``0..M-1`` (raster order), their sizes."""
    n = parent.size
    lut = np.full(n, -1, dtype=np.int64)
    mid = np.empty(n, dtype=np.int64)
    m = 0
    for p in range(n):
        r = _find(parent, p)
        if lut[r] < 0:
            lut[r] = m
            m += 1
        mid[p] = lut[r]
    msize = np.zeros(m, dtype=np.int64)
    for p in range(n):
        msize[mid[p]] += 1
    return mid, m, msize


@numba.njit(cache=True)
def _regroup(mid, parent, size):
    """Pixel cluster ids after a cluster-level stage: roots -> ``0..M-1``, sizes."""
    n = mid.size
    m_old = parent.size
    lut = np.full(m_old, -1, dtype=np.int64)
    out = np.empty(n, dtype=np.int64)
    m = 0
    for p in range(n):
        r = _find(parent, mid[p])
        if lut[r] < 0:
            lut[r] = m
            m += 1
        out[p] = lut[r]
    msize = np.zeros(m, dtype=np.int64)
    for r in range(m_old):
        if lut[r] >= 0:
            msize[lut[r]] = size[r]
    return out, m, msize


@numba.njit(cache=True)
def _build_groups(mid, m, n_dir, h, w):
    """Group the edges between different clusters by cluster pair.

    Returns ``edge_group`` (per edge, -1 inside a cluster), the pair ``(ga, gb)`` of each
    group, and the edges of group ``g`` as ``gedges[gstart[g]:gstart[g + 1]]``.
    """
    n = h * w
    edge_group = np.full(n * n_dir, -1, dtype=np.int32)
    # bucket the cross edges by their lower cluster id (counting sort)
    cnt = np.zeros(m + 1, dtype=np.int64)
    for p in range(n):
        y = p // w
        x = p - y * w
        a = mid[p]
        for d in range(n_dir):
            if _valid(y, x, d, h, w):
                b = mid[p + _offset(d, w)]
                if a != b:
                    cnt[min(a, b) + 1] += 1
    for i in range(m):
        cnt[i + 1] += cnt[i]
    n_cross = cnt[m]
    b_edge = np.empty(n_cross, dtype=np.int64)
    b_hi = np.empty(n_cross, dtype=np.int64)
    fill = cnt[:m].copy()
    for p in range(n):
        y = p // w
        x = p - y * w
        a = mid[p]
        for d in range(n_dir):
            if _valid(y, x, d, h, w):
                b = mid[p + _offset(d, w)]
                if a != b:
                    lo = min(a, b)
                    b_edge[fill[lo]] = p * n_dir + d
                    b_hi[fill[lo]] = max(a, b)
                    fill[lo] += 1
    # one group per distinct (lo, hi)
    tag = np.full(m, -1, dtype=np.int64)
    gid = np.empty(m, dtype=np.int64)
    ga = np.empty(n_cross, dtype=np.int64)
    gb = np.empty(n_cross, dtype=np.int64)
    gcount = np.zeros(n_cross + 1, dtype=np.int64)
    n_groups = 0
    for lo in range(m):
        for i in range(cnt[lo], cnt[lo + 1]):
            hi = b_hi[i]
            if tag[hi] != lo:
                tag[hi] = lo
                gid[hi] = n_groups
                ga[n_groups] = lo
                gb[n_groups] = hi
                n_groups += 1
            g = gid[hi]
            edge_group[b_edge[i]] = g
            gcount[g + 1] += 1
    gstart = gcount[: n_groups + 1]
    for g in range(n_groups):
        gstart[g + 1] += gstart[g]
    gedges = np.empty(n_cross, dtype=np.int64)
    pos = gstart[:n_groups].copy()
    for i in range(n_cross):
        g = edge_group[b_edge[i]]
        gedges[pos[g]] = b_edge[i]
        pos[g] += 1
    return edge_group, ga[:n_groups].copy(), gb[:n_groups].copy(), gstart.copy(), gedges


@numba.njit(cache=True)
def _scan_group(g, gstart, gedges, wt, loop, floop, n_dir, w):
    """Largest ER gain among the edges of group ``g`` and the edge that has it."""
    best = -np.inf
    best_e = gedges[gstart[g]]
    for i in range(gstart[g], gstart[g + 1]):
        e = gedges[i]
        p = e // n_dir
        q = p + _offset(e - p * n_dir, w)
        v = _er_gain(wt[e], p, q, loop, floop)
        if v > best:
            best = v
            best_e = e
    return best, best_e


@numba.njit(cache=True)
def _mark_dirty(p, edge_group, dirty, n_dir, h, w):
    """Flag the groups of every edge at pixel ``p`` (its loop weight changed)."""
    y = p // w
    x = p - y * w
    for d in range(n_dir):
        if _valid(y, x, d, h, w):
            g = edge_group[p * n_dir + d]
            if g >= 0:
                dirty[g] = True
    if x > 0:
        g = edge_group[(p - 1) * n_dir + 0]
        if g >= 0:
            dirty[g] = True
    if y > 0:
        g = edge_group[(p - w) * n_dir + 1]
        if g >= 0:
            dirty[g] = True
    if n_dir == 4 and x > 0:
        if y > 0:
            g = edge_group[(p - w - 1) * n_dir + 2]
            if g >= 0:
                dirty[g] = True
        if y < h - 1:
            g = edge_group[(p + w - 1) * n_dir + 3]
            if g >= 0:
                dirty[g] = True


@numba.njit(cache=True)
def _group_greedy(count, target, ga, gb, gstart, gedges, gmax, gbest, dirty, edge_group,
                  parent, size, slog, wt, loop, floop, beta, n_dir, h, w):
    """Stage 2: lazy greedy over the edge groups (cluster pairs), ``count`` -> ``target``.

    The edges between two clusters keep sharing both cluster roots, so their balancing
    gains are equal and the best of them is the one with the largest entropy-rate gain:
    the heap holds one entry per group (key: an upper bound of that best edge's gain).
    A group's best ER gain (``gmax``, edge ``gbest``) is cached and re-scanned only
    after the loop weight of one of its pixels changed (``dirty``). This selects exactly
    the edges the edge-level lazy greedy selects. Expects the fresh state of
    :func:`_init_groups` (every group between two different clusters); returns the
    final count.
    """
    n = ga.size
    key = np.empty(n, dtype=np.float64)
    idx = np.empty(n, dtype=np.int64)
    for g in range(n):
        a = ga[g]
        b = gb[g]
        key[g] = gmax[g] - beta * (_slog(np.float64(size[a] + size[b])) - slog[a] - slog[b])
        idx[g] = g
    _heapify(key, idx, n)
    while count > target and n > 0:
        g = idx[0]
        ra = _find(parent, ga[g])
        rb = _find(parent, gb[g])
        if ra == rb:
            n = _pop(key, idx, n)  # the pair is one cluster already
            continue
        s = size[ra] + size[rb]
        if dirty[g]:
            v, e = _scan_group(g, gstart, gedges, wt, loop, floop, n_dir, w)
            gmax[g] = v
            gbest[g] = e
            dirty[g] = False
        val = gmax[g] - beta * (_slog(np.float64(s)) - slog[ra] - slog[rb])
        if val >= _next_key(key, n):
            e = gbest[g]
            p = e // n_dir
            q = p + _offset(e - p * n_dir, w)
            we = wt[e]
            loop[p] -= we
            loop[q] -= we
            floop[p] = _xlogx(loop[p])
            floop[q] = _xlogx(loop[q])
            _mark_dirty(p, edge_group, dirty, n_dir, h, w)
            _mark_dirty(q, edge_group, dirty, n_dir, h, w)
            if size[ra] < size[rb]:
                ra, rb = rb, ra
            parent[rb] = ra
            size[ra] = s
            slog[ra] = _slog(np.float64(s))
            count -= 1
            n = _pop(key, idx, n)
        else:
            key[0] = val
            _sift_down(key, idx, n, 0)
    return count


@numba.njit(cache=True, parallel=True)
def _scan_all(gstart, gedges, wt, loop, floop, n_dir, w):
    """Best ER gain and its edge for every group."""
    n_groups = gstart.size - 1
    gmax = np.empty(n_groups, dtype=np.float64)
    gbest = np.empty(n_groups, dtype=np.int64)
    for gu in prange(n_groups):
        g = np.int64(gu)
        v, e = _scan_group(g, gstart, gedges, wt, loop, floop, n_dir, w)
        gmax[g] = v
        gbest[g] = e
    return gmax, gbest


@numba.njit(cache=True)
def _init_groups(mid, m, msize, wt, loop, floop, n_dir, h, w):
    """Groups, their cached best ER gains, and a union-find over the stage-1 clusters."""
    edge_group, ga, gb, gstart, gedges = _build_groups(mid, m, n_dir, h, w)
    n_groups = ga.size
    gmax, gbest = _scan_all(gstart, gedges, wt, loop, floop, n_dir, w)
    dirty = np.zeros(n_groups, dtype=np.bool_)
    parent = np.arange(m, dtype=np.int64)
    size = msize.copy()
    slog = np.empty(m, dtype=np.float64)
    for i in range(m):
        slog[i] = _slog(np.float64(size[i]))
    return edge_group, ga, gb, gstart, gedges, gmax, gbest, dirty, parent, size, slog


# --------------------------------------------------------------------------------------
# labels
# --------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _fix_fragments(labels, n_labels, wt, n_dir):
    """Give every extra 4-connected fragment of a label to its best 4-adjacent label.

    The largest 4-connected component of each label keeps it. Any other component
    (joined to its cluster only diagonally) is relabelled to the 4-adjacent label of a
    settled component with which it shares the largest total edge weight; repeated until
    every fragment is settled. Returns ``labels`` (modified in place).
    """
    h, w = labels.shape
    n = h * w
    comp = np.full(n, -1, dtype=np.int64)
    qbuf = np.empty(n, dtype=np.int64)
    comp_start = np.empty(n + 1, dtype=np.int64)  # pixels of comp c: qbuf[start[c]:start[c+1]]
    comp_label = np.empty(n, dtype=np.int32)
    n_comp = 0
    tail = 0
    for s in range(n):
        if comp[s] >= 0:
            continue
        lab = labels[s // w, s % w]
        comp[s] = n_comp
        comp_start[n_comp] = tail
        qbuf[tail] = s
        head = tail
        tail += 1
        while head < tail:
            p = qbuf[head]
            head += 1
            y = p // w
            x = p - y * w
            for k in range(4):
                if k == 0:
                    if x == 0:
                        continue
                    q = p - 1
                elif k == 1:
                    if x == w - 1:
                        continue
                    q = p + 1
                elif k == 2:
                    if y == 0:
                        continue
                    q = p - w
                else:
                    if y == h - 1:
                        continue
                    q = p + w
                if comp[q] < 0 and labels[q // w, q % w] == lab:
                    comp[q] = n_comp
                    qbuf[tail] = q
                    tail += 1
        comp_label[n_comp] = lab
        n_comp += 1
    comp_start[n_comp] = tail
    if n_comp == n_labels:
        return labels
    # the largest component of each label is settled
    best = np.full(n_labels, -1, dtype=np.int64)
    for c in range(n_comp):
        lab = comp_label[c]
        b = best[lab]
        if b < 0 or (comp_start[c + 1] - comp_start[c]) > (comp_start[b + 1] - comp_start[b]):
            best[lab] = c
    settled = np.zeros(n_comp, dtype=np.bool_)
    for lab in range(n_labels):
        settled[best[lab]] = True
    score = np.zeros(n_labels, dtype=np.float64)
    touched = np.empty(n_labels, dtype=np.int32)
    remaining = n_comp - n_labels
    while remaining > 0:
        progress = False
        for c in range(n_comp):
            if settled[c]:
                continue
            n_touch = 0
            for i in range(comp_start[c], comp_start[c + 1]):
                p = qbuf[i]
                y = p // w
                x = p - y * w
                for k in range(4):
                    # edge index and neighbour for the four 4-neighbours
                    if k == 0:
                        if x == 0:
                            continue
                        q = p - 1
                        e = q * n_dir + 0
                    elif k == 1:
                        if x == w - 1:
                            continue
                        q = p + 1
                        e = p * n_dir + 0
                    elif k == 2:
                        if y == 0:
                            continue
                        q = p - w
                        e = q * n_dir + 1
                    else:
                        if y == h - 1:
                            continue
                        q = p + w
                        e = p * n_dir + 1
                    cq = comp[q]
                    if cq != c and settled[cq]:
                        lq = comp_label[cq]
                        if score[lq] == 0.0:
                            touched[n_touch] = lq
                            n_touch += 1
                        score[lq] += wt[e] + 1e-300
            if n_touch == 0:
                continue
            bl = touched[0]
            for j in range(n_touch):
                lq = touched[j]
                if score[lq] > score[bl]:
                    bl = lq
            for j in range(n_touch):
                score[touched[j]] = 0.0
            for i in range(comp_start[c], comp_start[c + 1]):
                p = qbuf[i]
                labels[p // w, p % w] = bl
            comp_label[c] = bl
            settled[c] = True
            remaining -= 1
            progress = True
        if not progress:
            break
    return labels


# --------------------------------------------------------------------------------------
# public function
# --------------------------------------------------------------------------------------


def _auto_micro_size(n_pix: int, n_segments: int) -> int:
    s = n_pix / n_segments
    if s < _MICRO:
        return 1
    return int(min(16, max(2, s // _MICRO)))


def ers(image, *, n_segments: int = 2000, balance: float = 0.5, sigma: float = 5.0,
        connectivity: int = 8, micro_size: int | None = None, compactness=None,
        seed: int = 0, lab=None) -> np.ndarray:
    """Entropy Rate Superpixels of a scene-linear RGB image (numba).

    Parameters
    ----------
    image : (H, W, 3) float ndarray
        Scene-linear Rec.709 RGB; float32 preferred (other float dtypes are converted).
        Edge weights use CIE L*a*b* distances computed from it. Not modified.
    n_segments : int, optional
        Number of superpixels ``K``, ``1 <= K <= H * W``; the result has exactly ``K``
        labels. Default 2000.
    balance : float, optional
        ``lambda`` of Eq. 3 (>= 0): weight of the balancing term ``B`` against the
        entropy rate ``H``, normalised as in the reference code (``lambda * K *
        max dH / max dB``). Larger gives more equal sizes. Default 0.5 (the authors').
    sigma : float, optional
        Width of the Gaussian similarity ``exp(-d^2 / (2 sigma^2))`` (> 0), in
        L*a*b* units (Delta E 1976). Default 5.
    connectivity : {4, 8}, optional
        Pixel neighbourhood of the graph. Default 8, as in the reference code.
    micro_size : int, optional
        Cluster size (pixels, >= 1) whose gain level ends the parallel tile stage (see
        the module notes); ``1`` runs the original single greedy over all edges (exact,
        30-50 s at 1080p). ``None`` (default) uses ``S / 9`` clipped to ``[2, 16]``
        (``S = H W / K``; 16 at 1080p for up to 23,000 superpixels), or 1 when
        ``S < 9``. Values above ``S / 8`` are lowered to it.
    compactness : float, optional
        Accepted for the common :func:`~depthkey.superpixels.segment` interface; ERS has
        no compactness term (``balance`` regularises sizes). A value given is validated
        (> 0) and otherwise ignored.
    seed : int, optional
        Accepted for the common interface; ERS is deterministic and does not use it.
    lab : (H, W, 3) float ndarray, optional
        The L*a*b* image, if the caller already has it (skips the conversion). Must be
        ``depthkey.color.rgb_to_lab(image)``.

    Returns
    -------
    labels : (H, W) int32 ndarray
        Labels ``0..K-1``; each label is one 4-connected region.

    Raises
    ------
    ParameterError
        Bad ``image`` or ``lab`` (shape, dtype, NaN/inf) or an out-of-range parameter.

    Notes
    -----
    ============  =============================================================
    **Domain**    ``image`` scene-linear (1.0 = diffuse white); ``sigma`` in
                  L*a*b* units
    **Range**     int32 labels ``0..K-1``
    ============  =============================================================

    The greedy criterion is the ERS objective of [1]_ (Eq. 3 of [2]_), evaluated exactly
    for every merge; the staged schedule that makes it fast at 1080p, and how it
    differs from the authors' single greedy, is described in the module docstring.

    References
    ----------
    .. [1] M.-Y. Liu, O. Tuzel, S. Ramalingam, R. Chellappa, "Entropy Rate Superpixel
       Segmentation", CVPR 2011 (Sec. 3-4: entropy rate, balancing term, lazy greedy).
    .. [2] T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
       Superpixels", Electronic Imaging 2016, Eq. 3.
    """
    where = "ers"
    img = validate_image(image, where)
    h, w, _ = img.shape
    n_pix = h * w
    k = validate_n_segments(n_segments, img.shape, where)
    lam = validate_nonneg(balance, "balance", where)
    sig = validate_positive(sigma, "sigma", where)
    if isinstance(connectivity, (bool, np.bool_)) or connectivity not in (4, 8):
        raise ParameterError(f"{where}: connectivity must be 4 or 8, got {connectivity!r}")
    if micro_size is None:
        micro = _auto_micro_size(n_pix, k)
    else:
        micro = validate_int(micro_size, "micro_size", where, minimum=1)
        # keep stage-1 clusters at most S / 4 pixels, so that stage 1 can never
        # overshoot the requested count
        micro = max(1, min(micro, int(n_pix / k) // 8))
    if compactness is not None:
        validate_positive(compactness, "compactness", where)
    validate_int(seed, "seed", where)
    lab_img = validate_lab(lab, img, where)

    n_dir = 4 if connectivity == 8 else 2
    wt, loop, floop, max_er = _build_graph(lab_img, sig, n_dir)
    # balancing weight of the reference code: lambda * K * max dH / max dB, where the
    # largest balancing gain (two single pixels) is 1 - 2 / N in its units
    max_b = 1.0 - 2.0 / n_pix if n_pix > 2 else 1.0
    beta = lam * k * max_er / max_b / n_pix
    parent = np.arange(n_pix, dtype=np.int64)
    size = np.ones(n_pix, dtype=np.int64)
    slog = np.zeros(n_pix, dtype=np.float64)
    s_px = n_pix / k  # mean superpixel size
    if micro > 1 and k < n_pix:
        cap1 = max(2 * micro, int(s_px / _CAP1))
        tau1 = _gain_levels(wt, loop, floop, n_dir, h, w, _SAMPLE_TILE, beta,
                            np.array([micro], dtype=np.int64))[0]
        _tile_stage(wt, loop, floop, parent, size, slog, beta, n_dir, h, w, _TILE, tau1,
                    cap1)
    mid, m, msize = _micro_ids(parent)
    # the global greedy, in rounds: whenever the cluster count has fallen by _REGROUP
    # the edge groups are rebuilt on the current clusters (one heap entry per adjacent
    # pair again); a fresh heap with exact keys continues the greedy unchanged
    while m > k:
        target = int(m / _REGROUP)
        if target < 4 * k:  # a rebuild would cost more than the rest of the greedy
            target = k
        (edge_group, ga, gb, gstart, gedges, gmax, gbest, dirty, cpar, csize,
         cslog) = _init_groups(mid, m, msize, wt, loop, floop, n_dir, h, w)
        _group_greedy(m, target, ga, gb, gstart, gedges, gmax, gbest, dirty, edge_group,
                      cpar, csize, cslog, wt, loop, floop, beta, n_dir, h, w)
        mid, m, msize = _regroup(mid, cpar, csize)
        if m > target:  # no edge left (cannot happen on a connected grid)
            break
    # cluster ids are numbered in raster order of their first pixel
    labels = mid.reshape(h, w).astype(np.int32)
    if n_dir == 4:
        labels = _fix_fragments(labels, m, wt, n_dir)
    return labels
