"""In-between superpixels snapped to the surface their colour belongs to (used by the
superpixel upscaler).

Where a region of the frame is narrower than a ToF footprint -- the gaps between the
fingers of a hand, a gap between two sticks, the strip of a surface between two edges --
every sample that sees it mixes it with the surfaces around it, and its superpixels take the
mixed depth: a depth between the surfaces on either side, which belongs to nothing. The
colour says where such a superpixel belongs: the backdrop seen between two fingers has the
backdrop's colour, not the skin's.

A superpixel *lies between* when at least one of its adjacent superpixels is nearer by more
than the tolerance (``SNAP_SIGMAS`` noise stds ``sigma_rel * z``, 2 mm at least) and at
least one is farther by more than it. Among the nearer ones and among the farther ones, the one nearest
in mean L*a*b* colour is each side's candidate. The superpixel snaps to a side's candidate
when that candidate's colour is within ``SNAP_COLOUR`` of its own, the other side's is
beyond it, and the match is nearer than ``SNAP_RATIO`` times the other side's -- a clear
colour match on one side only (on a steep slope of one texture both sides look alike) --
unless one of its neighbours at its own depth (within the tolerance) is nearer in colour
still, by the same ratio: then the superpixel is part of a surface of its own colour at that
depth (an object between two others, whose colour happens to resemble one of them), not a
gap. It then takes the candidate's depth at the centroid, its surface moved as a whole (its
shape kept). Rounds are Jacobi steps, so a chain of in-between superpixels (a gap between two
fingers, several superpixels long) snaps from its end that touches the surface inwards, one
superpixel a round, for ``SNAP_ROUNDS`` rounds.

Every snapped depth is one a neighbour measured: nothing is invented, and a superpixel whose
colour does not decide (similar to both sides, or to neither) keeps its estimate. It works on
the per-superpixel surfaces before they are painted, so it costs no pass over the pixels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["snap_between"]

#: Depth tolerance of "nearer" / "farther", in noise stds ``sigma_rel * z``.
SNAP_SIGMAS = 3.0
#: Largest colour distance (CIE L*a*b*, Euclidean) to the side a superpixel snaps to.
SNAP_COLOUR = 8.0
#: The snapped-to side's colour distance must be below this share of the other side's.
SNAP_RATIO = 0.5
#: Jacobi rounds.
SNAP_ROUNDS = 6


@njit(cache=True)
def _snap(z, mlab, nb, n_nb, tol_rel, min_tol, colour, ratio, rounds):  # pragma: no cover - numba
    n = z.size
    cur = z.copy()
    new = z.copy()
    c2 = colour * colour
    r2 = ratio * ratio
    for _ in range(rounds):
        changed = False
        for i in range(n):
            zi = cur[i]
            if not np.isfinite(zi):
                continue
            tol = max(tol_rel * zi, min_tol)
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
                d0 = mlab[i, 0] - mlab[j, 0]
                d1 = mlab[i, 1] - mlab[j, 1]
                d2 = mlab[i, 2] - mlab[j, 2]
                d = d0 * d0 + d1 * d1 + d2 * d2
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
            if ds <= r2 * min(dn, df):  # a neighbour on its own depth is clearly nearer in colour
                continue
            if dn < c2 and dn < r2 * df and df > c2:
                new[i] = cur[jn]
            elif df < c2 and df < r2 * dn and dn > c2:
                new[i] = cur[jf]
            else:
                continue
            changed = True
        cur[:] = new
        if not changed:
            break
    return new


def snap_between(z, mlab, adjacency, sigma_rel, *, min_tol=0.002, sigmas=SNAP_SIGMAS, colour=SNAP_COLOUR,
                 ratio=SNAP_RATIO, rounds=SNAP_ROUNDS):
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
    sigmas, colour, ratio, rounds
        :data:`SNAP_SIGMAS`, :data:`SNAP_COLOUR`, :data:`SNAP_RATIO`, :data:`SNAP_ROUNDS`.
    """
    nb, n_nb = adjacency
    return _snap(np.ascontiguousarray(z, np.float64), np.ascontiguousarray(mlab, np.float64), np.ascontiguousarray(nb),
                 np.ascontiguousarray(n_nb), float(sigmas * sigma_rel), float(min_tol), float(colour), float(ratio),
                 int(rounds))
