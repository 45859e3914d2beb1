"""Superpixel maximum-likelihood depth upscaling (Hach et al. 2016), and beyond.

The paper's method
------------------
The RGB frame is segmented into superpixels; the segmentation is transferred to the naively
(bicubic) upscaled depth; each superpixel gets the maximum-likelihood depth of its ensemble,
the mode of its depth histogram, assigned to the whole region (Hach et al., section
"Approach", Fig. 4). Depth edges then lie on superpixel boundaries, which follow RGB edges,
and flying pixels, spread over the histogram's tail, rarely win the vote. The histogram has
``bins`` equal bins over the frame's valid depth range (the paper: 64-1024); the estimate is
the mean of the votes in the modal bin (a refinement of the bin centre that removes the
quantisation step). Invalid ToF samples never vote: a base pixel votes only when the 2x2
samples bracketing it are all valid. :data:`PAPER` selects exactly this.

Beyond the paper (each a keyword; :data:`PAPER` switches all of them off)
-------------------------------------------------------------------------
``votes="native"`` (or ``"nearest"``)
    Vote with the native ToF samples instead of the bicubic base, whose interpolation itself
    creates in-between depths. A superpixel's ensemble is the samples around it, each
    weighted by the sum over the superpixel's pixels of the pixel's bilinear (tent) weight of
    the sample (``"native"``), or by the number of its pixels in the sample's
    nearest-neighbour footprint (``"nearest"``). The tent weights let a pixel near a
    footprint border vote for both samples, so a superpixel that only touches the edge of a
    straddling footprint is not captured by it.
``reject_flying=True``
    Mixed ToF samples, found in the low-resolution domain (:func:`depthkey.facets.flying_pixels`:
    between their neighbours' surfaces across a depth jump and continuing neither side's
    surface -- a local, line-wise form of the plane consistency of the depth facets of Morris
    et al. 2016; with ``confidence`` given, also low confidence between two surfaces), never
    vote. With base votes, a base pixel whose 2x2 bracketing samples hold a flying sample does
    not vote.
``neighbours > 0``
    The adjacent superpixels' own modes support the superpixel's votes they agree with (within
    the noise tolerance), each with the weight ``neighbours * exp(-dLab^2 / (2 colour_sigma^2))``:
    the winning vote maximises ``own support * (1 + neighbour support)``, so a superpixel whose
    own samples are split across an edge follows the neighbours whose mean CIE L*a*b* colour
    it shares, but never takes a depth none of its own samples measured.

``surface="graph"`` (the default)
    The superpixels' modes smoothed over the superpixel adjacency graph
    (:mod:`depthkey.upscale._graph`): each mode is averaged with the modes of the adjacent
    superpixels within ``graph_tolerance`` noise stds of it -- the same surface; across a depth
    edge no neighbour is that close -- weighted by their pixel counts and (``graph_colour``) by
    their colour similarity ``exp(-dLab^2 / (2 colour_sigma^2))``, for ``graph_iterations``
    Jacobi steps, then a plane per superpixel is fitted (weighted least squares, the same
    weights) to its own and its same-surface neighbours' depths at their centroids, clamped to
    their range. The colour term keeps a surface only a few noise stds behind another (a hole
    of a ToF pixel or two, a recess) from being averaged into it when its colour differs; it
    grows with the depth difference and applies in full from half the tolerance on, so that
    neighbours agreeing more closely than that are averaged whatever their colour (texture).
    Slanted and curved surfaces become continuous planes averaged over several superpixels'
    votes (less noise than one superpixel's plane), edges keep the modes (no plane tilted
    across a jump). Where a surface rises by more than the tolerance from one superpixel to the
    next (steep, noise-free slopes) the neighbours do not join and the modes stay: use
    ``surface="plane"`` there.
``surface="plane"``
    A robust plane per superpixel instead of a constant: iteratively reweighted least squares
    (Tukey's biweight, cut-off ``tukey`` tolerances) on the votes near the mode; the support
    is the superpixel's own samples plus, with native votes, the samples of its sample
    bounding box dilated by ``support`` samples that lie on a smooth surface (no depth jump
    in their second differences), weighted ``ring_weight`` footprints each, so that small
    superpixels of one ToF pixel still get a well-determined, noise-averaged plane. The
    start slopes come from the depth facet (Morris et al.) of the modal sample, or from the
    least-squares plane of the own votes when they lie on one. A plane is kept only if it
    explains at least as much of the own vote as the constant, stays on the mode and keeps
    the local slopes (no plane tilted across a jump); it is clamped to the range it takes over
    its inlier support and to one sample's rise past the own votes (no extrapolation).
``ambiguous="grow"``, ``"split"`` and ``"auto"`` (the default)
    A superpixel without votes (all invalid or flying) takes the surface of the measured
    superpixel reached through the chain of most similar mean colours (seeded region growing
    on the adjacency graph, in Prim order). With ``"split"`` also a superpixel whose own votes
    are bimodal (a second mode beyond two tolerances holding at least ``ambiguous_share`` of
    the votes: it straddles a depth edge) is split by a two-means clustering of its pixels in
    L*a*b* and position, seeded by the two depth modes, the second part taking the neighbour
    surface that matches the second mode. The split helps the paper's method and large
    superpixels, but with superpixels of about one ToF pixel (the default count) and the other
    extensions on (native votes and neighbour support already put the edge at the colour
    edge) it cuts slivers off the superpixels along the edges: more NADEC and more wrong key
    pixels than ``"grow"`` (``benchmarks/results/superpixel_upscale.md``, row
    ``default+split``). ``"auto"`` therefore splits only when the superpixels cover at least
    ``SPLIT_FOOTPRINTS`` ToF pixels on average (``benchmarks/results/superpixel_sweep.md``).
    With ``"off"`` a superpixel without votes takes the mode of the hole-filled samples
    around it.
``refine_edges=2``
    The superpixels' boundaries are where SLIC put them, to a pixel or two; at a depth edge
    that pixel decides the key. After the surfaces are painted, every pixel next to another
    superpixel on another surface (depths apart by more than the noise tolerance), and the
    pixels within ``refine_edges - 1`` of them (the *band*), may join one of the superpixels of
    its 3x3 neighbourhood: the one whose undisputed pixels (outside the band) in the 9x9 window
    around are nearest in mean L*a*b* colour, by a margin of 1 (squared units) over its own.
    It then takes that superpixel's surface at the pixel (so no in-between depth is ever made)
    and its confidence, and the returned labels follow (so a few superpixels may end up touching
    a moved pixel only diagonally: 55 of 14,347 are no longer 4-connected on the sample plate;
    joining 4-neighbours only would leave 22, at slightly more NADEC and wrong key pixels).
    ``refine_edges`` passes (Jacobi), each moving an edge by at most one pixel. Full setting
    only (``scale=1``; the preview leaves it out). On the benchmark: NADEC 4 % lower on the
    primary scenes and 5 % on the re-simulated ones, 4 % fewer wrong key pixels on the sample
    plate, about 10 ms a 1080p frame.
``thin=True``
    Structures thinner than a ToF pixel in front of a surface (hair strands, wires) are in no
    superpixel of their own and fill no footprint, but every sample they cross mixes them in:
    a whole region of the surface behind them reads nearer than it is (the sample plate's
    backdrop behind the hair: 2.92 m for 3.0 m), and its superpixels have nothing else to
    vote for. A thin-line detector on L* gives each sample's share of thin-structure pixels;
    in 5 x 5 sample windows on one surface the measured depths are regressed on a plane plus
    that share, and where the share pulls the samples forward significantly, the surface with
    no structure in front is the fit's intercept (:mod:`depthkey.upscale._thin`). The
    superpixels there move back by their samples' mean correction (superpixels next to a depth
    edge, where no window is usable, take their same-surface neighbours'); the surfaces keep
    their shape, nothing else moves. Full setting only (``scale=1``), about 10 ms a 1080p
    frame. On the benchmark (before the snap below): the orphans of the primary scenes 2.74 ->
    1.41 % (the sample plate's 14.1 -> 4.7 % of its edge band), smooth RMSE and NADEC on
    Middlebury unchanged. The sample plate's NADEC rises a little (0.52 -> 0.54 %; 0.43 -> 0.58 % on one re-simulated
    capture): its hair strands count as the actor, and their pixels, which keep the backdrop's
    depth, now lie at its 3.0 m instead of the mixed 2.9 m that fell inside the actor's
    interval -- both wrong for a strand, only one counted.
``snap=True``
    A region narrower than a ToF footprint -- the backdrop seen between the fingers of a hand, a
    gap between two sticks -- has no sample of its own: its superpixels take a mixture of the
    surfaces around it, a depth between them that belongs to nothing. A superpixel that lies
    between its neighbours (one nearer and one farther by more than 1.5 noise stds; 3 when the
    surfaces are not smoothed over the graph) and matches one side clearly in colour (mean
    L*a*b* within 8 of it, the other side beyond 8 and at least twice as far) takes that side's
    depth, its surface moved as a whole, unless its depth was measured (it covers a pixel of a
    pure footprint, all of one depth and colour, or neighbours such a superpixel at its depth
    and colour) and a neighbour at that depth is clearer still in colour (then it is an object
    of its own between two others); Jacobi rounds let a chain of such superpixels snap from the
    end that touches the surface (:mod:`depthkey.upscale._snap`). It works on the per-superpixel
    surfaces before they are painted (one read of the label map finds the pure footprints), in
    the full setting and the preview (about 3 ms a 1080p frame). On the benchmark: the orphans
    of the primary scenes 1.41 -> 1.08 % (the sample plate's 4.7 -> 3.8 %), 1.45 -> 1.16 % on
    the re-simulated captures, 0.90 -> 0.83 % on the noisy inputs, and 11 % fewer wrong key
    pixels on the sample plate; NADEC and smooth RMSE unchanged within 0.01.
``coverage=True``
    A flying ToF sample is a measurement too: its mixed reading says what share of its
    footprint lies on the nearer of the two surfaces around it (to first order in the phase
    difference, the mean of the two depths weighted by coverage / z^2). Where the painted
    footprint holds a share outside the reading's noise interval (two noise stds) -- a
    superpixel straddling a finger, the rim of an object against a backdrop of like colour --
    the pixels of the surplus side that are nearest in colour to the other side (and nearer to
    it than to their own) change sides, up to the share the reading allows; each takes the
    depth, superpixel and confidence of the nearest pixel of its new side
    (:mod:`depthkey.upscale._coverage`). Samples whose window holds depths less than six noise
    stds apart are left alone. Full setting only (about 1.5 ms a 1080p frame; the preview
    leaves it out since the edge alpha below came in). On the benchmark when it came in: NADEC
    0.553 -> 0.548 % on the primary scenes, 0.640 -> 0.628 % on the re-simulated captures, the
    preview's 0.661 -> 0.647 %; RMSE 3.05 -> 2.98 cm; wrong key pixels on the sample plate
    0.249 -> 0.221 %; orphans unchanged (1.08 %). In the current run it costs a little NADEC
    (0.469 -> 0.471 %) for its RMSE (2.99 -> 2.92 cm) and key (0.220 -> 0.199 %).
``gaps=True``
    A gap in an object narrower than about two ToF pixels (a hole, the eye of a handle) has no
    sample of its own: its superpixel takes the object's depth, or its footprint's mixed
    reading, and the key has no hole. Where a sample reads more than four noise stds farther
    than its footprint is painted, no pixel of it is painted behind the reading, and a
    surface behind the reading shows within two footprints, the footprint's pixels whose
    colour sides with that surface move to it, all of them, if their count agrees with the
    share the reading gives (:mod:`depthkey.upscale._gaps`). Before the coverage check, in the
    full setting and the preview (under 1 ms a 1080p frame). On the benchmark: NADEC 0.548 ->
    0.540 % on the primary scenes (the hole in art's board at x16 opens); 0.628 -> 0.636 % on the
    re-simulated captures, all of it one patch where 184 of the 185 pixels that moved came
    nearer the ground truth, to 2.23 m against its 2.15 m, just outside the metric's interval;
    the noisy inputs, the preview, the orphans and the smooth RMSE unchanged.
``edge_alpha=0.5``
    A pixel on a depth edge mixes the colours of both sides; SLIC often gives one that is
    mostly background to the foreground superpixel next to it (on Middlebury a third of the
    pixels just outside the objects carried the object's depth, most with less than half its
    colour). Last step: every pixel with a farther 4-neighbour (beyond the noise tolerance)
    measures its share of its own side's colour against the colours two pixels either side
    along that line (the two-colour compositing equation, least squares in scene-linear RGB);
    below ``edge_alpha`` it takes the farther neighbour's depth, superpixel and confidence
    (:mod:`depthkey.upscale._alpha`). Only the near side gives pixels up: a background pixel
    mostly of the foreground's colour stays (the key's anti-aliasing gives it its coverage),
    while a foreground pixel mostly of the background's would put the background's colour into
    the key's edge. In the full setting and the preview, about 1 ms a 1080p frame. On the
    benchmark: NADEC 0.487 -> 0.471 % on the primary scenes (the sample plate 0.42 -> 0.41 %),
    0.610 -> 0.595 % on the re-simulated captures, 0.767 -> 0.748 % on the noisy inputs, the
    preview's 0.567 -> 0.510 % (with the coverage check it no longer runs; 0.496 % with it);
    wrong key pixels on the sample plate 0.204 -> 0.199 %; orphans and smooth RMSE unchanged.
    Re-deciding both sides at one half instead raised NADEC on Middlebury (0.506 % on the
    primary scenes).
``return_confidence=True``
    Per pixel, the share of its superpixel's votes (flying ones included) in the winning mode
    (within the tolerance when a refinement is on, the modal bin for the paper); 0 where a
    superpixel had no valid vote and took its surface from a neighbour.

With any refinement on, the mode is a Parzen window of the width of the noise tolerance
(the histogram's half bin width at least) instead of the histogram's modal bin, moved to the
density peak by mean shift; the paper's estimate (all off) is the modal bin's mean. The noise
tolerance is ``max(tolerance * sigma_rel * z, 2 mm)`` with ``sigma_rel`` the relative noise of
the ToF frame, estimated robustly (:func:`depthkey.facets.estimate_noise`).

Speed (``benchmarks/bench_superpixel_upscale.py``, 1920x1080 + 160x90, 14,400 superpixels, two
shared cores): the label map is read once by :func:`_raster_stats` (count, centroid, box, mean
colour and adjacency of every superpixel, and the runs of equal labels), and the later passes
(the vote ensembles, the final per-pixel write) walk those runs instead of the pixels; every
label is summed in raster order by one thread, so the results do not depend on the thread
count. The rest is per superpixel (:func:`_estimate`) or at ToF resolution. ``preview=True``
(:data:`PREVIEW`) segments at half resolution with one SLIC iteration (no connectivity step),
computes the superpixel statistics on that label map (one work pixel per 2x2 output pixels)
and fits the planes to the superpixels' own samples only; the output is always at the full
raster.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from depthkey._alloc import keep_heap, pad_for
from depthkey._finite import all_finite
from depthkey._parallel import own_chunking
from depthkey.errors import ParameterError
from depthkey.facets import axis_offset, noise_tolerance

from ._alpha import EDGE_ALPHA, alpha_edges, apart
from ._snap import SNAP_SIGMAS, SNAP_SIGMAS_SMOOTH, lab_dist2, measured, snap_between
from ._coverage import coverage_consistent, footprint_ranges
from ._gaps import fill_gaps
from ._thin import l8_of, thin_shifts
from .interp import HOLE_RADIUS, check_inputs, check_number, far_mask_hr, fill_invalid, resample, rgb_not_finite

__all__ = [
    "PAPER",
    "PREVIEW",
    "ITERATIONS",
    "SURFACES",
    "VOTES",
    "AMBIGUOUS",
    "SPLIT_FOOTPRINTS",
    "superpixel",
    "superpixel_modes",
    "fast_lab",
]

#: Surface models per superpixel.
SURFACES = ("graph", "plane", "constant")
#: Vote sources: native samples with tent weights, native samples over nearest-neighbour
#: footprints, the bicubic base (the paper).
VOTES = ("native", "nearest", "base")
#: Treatments of ambiguous superpixels: ``grow`` (superpixels without votes take a neighbour's
#: surface), ``split`` (that, and bimodal superpixels are split in two), ``auto`` (``split`` for
#: superpixels of at least ``SPLIT_FOOTPRINTS`` ToF pixels on average, else ``grow``), ``off``.
AMBIGUOUS = ("auto", "grow", "split", "off")
#: ``ambiguous="auto"`` splits bimodal superpixels when the superpixels cover at least this many
#: ToF pixels on average (the NADEC-vs-count sweep: the split helps large superpixels, 2,000 on
#: 160x90, and is neutral or harmful from about 4 ToF pixels down).
SPLIT_FOOTPRINTS = 4.0

#: Segmentation iterations of the full setting per engine (engine default where absent): SLIC
#: has converged for this purpose after 4 k-means passes, 4 of the 10 that scikit-image's SLIC
#: runs by default (the benchmark's NADEC, smooth RMSE and flying pixels at 3 to 6 iterations
#: agree within their noise, over the primary scenes, the provided noisy inputs and two
#: re-simulated captures; the key's frame-to-frame chatter on the static sample plate is a
#: little higher at 4 than at 5: 0.072 vs 0.060 % of the frame).
ITERATIONS = {"slic": 4}

#: The plain method of Hach et al. 2016 (every extension off).
PAPER = dict(surface="constant", votes="base", reject_flying=False, ambiguous="off", neighbours=0.0, refine_edges=0,
             thin=False, snap=False, coverage=False, gaps=False, edge_alpha=None)

#: What ``preview=True`` means: segmentation at half resolution, one SLIC iteration and no
#: connectivity step (the estimate does not need connected superpixels), planes fitted to the
#: superpixel's own sample box only (no ring of support samples), no pixel-level edge
#: refinement and no thin-structure correction (both need the full-resolution label map), and
#: no coverage check (about 1.5 ms: it paid for the edge alpha, which gains the preview more).
#: Its NADEC against the full setting: ``benchmarks/results/superpixel_upscale.md``.
PREVIEW = dict(scale=2, iterations=1, support=0, connected=False, refine_edges=0, thin=False, coverage=False)

_OK, _BIMODAL, _NOVOTE = 0, 1, 2
_MIN_TOL = 0.002  # metres: the smallest noise tolerance
#: Edge refinement: half-width of the colour window (9 x 9 pixels), and the margin (in squared
#: L*a*b* units) by which another superpixel must be nearer in colour to take a pixel.
_EDGE_WINDOW = 4
_EDGE_MARGIN = 1.0
_RING_SMOOTH = 2.0  # a support sample's second differences stay within this many tolerances
_NB_CAP = 32  # adjacent superpixels kept per superpixel


# --------------------------------------------------------------------------------------
# colour: scene-linear Rec.709 -> CIE L*a*b* (D65), fast (vectorised cube roots)

_M709 = np.array(
    [
        [0.4123907992659595, 0.3575843393838780, 0.1804807884018343],
        [0.2126390058715104, 0.7151686787677559, 0.0721923153607337],
        [0.0193308187155918, 0.1191947797946260, 0.9505321522496606],
    ]
)
_M709_N = np.ascontiguousarray(_M709 / _M709.sum(axis=1)[:, None], dtype=np.float32)  # / white
_EPS, _KAPPA = 216.0 / 24389.0, 24389.0 / 27.0
_CBRT_MAGIC = 709921077  # bits(t^(1/3)) ~ bits(t) / 3 + this, within ~4 % (as depthkey.color)
_T_MAX = 1.0e30  # tristimulus ratios are clipped to [0, this]: finite L*a*b* for any finite RGB
#: Fast-math flags without 'nnan' / 'ninf': the kernels below compare and clip values.
_FAST = {"contract", "arcp", "nsz", "afn"}


@njit(cache=True, inline="always", fastmath=_FAST)
def _row_lab(t, e, lab_row):
    """CIE f of the 3w tristimulus ratios ``t`` (X/Xn, Y/Yn, Z/Zn per pixel, interleaved),
    then L*a*b* into ``lab_row`` (w, 3); ``e`` is a work row of 3w float32.

    In passes that vectorise (no table, no cbrt call): the ratios clipped to [0, _T_MAX], a
    bit-pattern estimate of their cube roots, two Halley steps ``y <- y (y^3 + 2t) /
    (2y^3 + t)`` (4e-2 -> 6e-5 -> 1e-7, float32 rounding), and the linear segment below
    epsilon by selection."""
    n = t.shape[0]
    tb = t.view(np.int32)
    eb = e.view(np.int32)
    for k in range(n):
        v = min(max(t[k], np.float32(0.0)), np.float32(_T_MAX))
        t[k] = v
    for k in range(n):
        eb[k] = tb[k] // 3 + _CBRT_MAGIC
    for k in range(n):
        v = t[k]
        y = e[k]
        y3 = y * y * y
        y = y * ((y3 + np.float32(2.0) * v) / (np.float32(2.0) * y3 + v))  # the ratio first: no overflow
        y3 = y * y * y
        y = y * ((y3 + np.float32(2.0) * v) / (np.float32(2.0) * y3 + v))
        t[k] = y if v > np.float32(_EPS) else np.float32(_KAPPA / 116.0) * v + np.float32(16.0 / 116.0)
    for x in range(lab_row.shape[0]):
        fx = t[3 * x]
        fy = t[3 * x + 1]
        fz = t[3 * x + 2]
        lab_row[x, 0] = np.float32(116.0) * fy - np.float32(16.0)
        lab_row[x, 1] = np.float32(500.0) * (fx - fy)
        lab_row[x, 2] = np.float32(200.0) * (fy - fz)


@njit(cache=True, inline="always")
def _any_not_finite(u):
    """Any of the float32 bit patterns ``u`` (1-D uint32) is NaN or inf (branch-free, vectorises)."""
    acc = np.uint32(0)
    for k in range(u.shape[0]):
        acc |= np.uint32((u[k] & np.uint32(0x7F800000)) == np.uint32(0x7F800000))
    return acc != 0


@njit(cache=True, inline="always", fastmath=_FAST)
def _row_ratios(r, g, b, m, t, x):
    t[3 * x] = m[0, 0] * r + m[0, 1] * g + m[0, 2] * b
    t[3 * x + 1] = m[1, 0] * r + m[1, 1] * g + m[1, 2] * b
    t[3 * x + 2] = m[2, 0] * r + m[2, 1] * g + m[2, 2] * b


@njit(cache=True, parallel=True, fastmath=_FAST)
def _lab_kernel(rgb, bits, m, lab, bad):  # pragma: no cover - numba
    H, W, _ = rgb.shape
    for y in prange(H):
        if _any_not_finite(bits[y].reshape(3 * W)):
            bad[y] = True  # never converted: the caller raises
            continue
        t = np.empty(3 * W, np.float32)
        e = np.empty(3 * W, np.float32)
        row = rgb[y]
        for x in range(W):
            _row_ratios(row[x, 0], row[x, 1], row[x, 2], m, t, x)
        _row_lab(t, e, lab[y])


@njit(cache=True, parallel=True, fastmath=_FAST)
def _lab_down_kernel(rgb, bits, s, m, small, lab, bad, keep):  # pragma: no cover - numba
    """Box-downsample ``rgb`` by ``s`` into ``small`` and convert it to L*a*b* ``lab``; a
    block with a NaN/inf value is flagged in ``bad`` (per output row) and not converted.
    Without ``keep`` the means go to a row buffer instead (``small`` is not written).

    A NaN/inf input makes its block's mean NaN/inf, so the means are tested (a quarter of
    the values at ``s = 2``); only a row whose means fail is tested value by value (a
    finite block can overflow to inf: absurd values, converted all the same)."""
    H, W, _ = rgb.shape
    h, w, _ = lab.shape
    for y in prange(h):
        t = np.empty(3 * w, np.float32)
        e = np.empty(3 * w, np.float32)
        srow = small[y] if keep else np.empty((w, 3), np.float32)
        y0 = y * s
        y1 = min(H, y0 + s)
        if s == 2 and y1 == y0 + 2 and W % 2 == 0:
            q = np.float32(0.25)
            a = rgb[y0]
            c = rgb[y0 + 1]
            for x in range(w):
                x0 = 2 * x
                r = q * (a[x0, 0] + a[x0 + 1, 0] + c[x0, 0] + c[x0 + 1, 0])
                g = q * (a[x0, 1] + a[x0 + 1, 1] + c[x0, 1] + c[x0 + 1, 1])
                b = q * (a[x0, 2] + a[x0 + 1, 2] + c[x0, 2] + c[x0 + 1, 2])
                srow[x, 0] = r
                srow[x, 1] = g
                srow[x, 2] = b
                _row_ratios(r, g, b, m, t, x)
        else:
            for x in range(w):
                r = np.float32(0.0)
                g = np.float32(0.0)
                b = np.float32(0.0)
                x1 = min(W, x * s + s)
                for yy in range(y0, y1):
                    for xx in range(x * s, x1):
                        r += rgb[yy, xx, 0]
                        g += rgb[yy, xx, 1]
                        b += rgb[yy, xx, 2]
                inv = np.float32(1.0) / np.float32((y1 - y0) * (x1 - x * s))
                r *= inv
                g *= inv
                b *= inv
                srow[x, 0] = r
                srow[x, 1] = g
                srow[x, 2] = b
                _row_ratios(r, g, b, m, t, x)
        if _any_not_finite(srow.reshape(3 * w).view(np.uint32)):
            nf = False
            for yy in range(y0, y1):
                nf = nf or _any_not_finite(bits[yy].reshape(3 * W))
            if nf:
                bad[y] = True
                continue
        _row_lab(t, e, lab[y])


def fast_lab(rgb, *, scale: int = 1, with_small: bool = True):
    """Scene-linear Rec.709 RGB -> CIE L*a*b* (D65), optionally box-downsampled first.

    The conversion of :func:`depthkey.color.rgb_to_lab` (CIE 15:2004, Eq. 8.3-8.8, negative
    tristimulus values clipped) in float32, to within 4e-4 L*a*b* units for RGB in [0, 1]
    (relative 2e-7 above), several times faster: its cube roots are a bit-pattern estimate
    refined by two Halley steps, in loops that vectorise (4.3 / 1.6 ms at 1080p, full / half
    resolution, two threads; a table of the cube root took 6.6 / 3.0 ms). Tristimulus
    ratios above 1e30 are clipped there, so any finite RGB gives finite L*a*b*.

    Parameters
    ----------
    rgb : (H, W, 3) float32
        Scene-linear Rec.709 RGB.
    scale : int
        Box-downsampling factor applied before the conversion (1 = none).
    with_small : bool
        Return the downsampled RGB (default); without it ``small`` is None and never written
        (6 MB less memory traffic at 1080p, ``scale=2``).

    Returns
    -------
    small : (ceil(H / scale), ceil(W / scale), 3) float32 or None
        The downsampled RGB (``rgb`` itself when ``scale == 1``).
    lab : same shape, float32
        L*, a*, b*.

    Raises
    ------
    ParameterError
        ``rgb`` has NaN/inf values (found on the way: the values are read anyway).
    """
    rgb = np.ascontiguousarray(rgb, dtype=np.float32)
    bits = rgb.view(np.uint32)
    H, W = rgb.shape[:2]
    s = int(scale)
    if s == 1:
        lab = np.empty((H, W, 3), np.float32)
        bad = np.zeros(H, np.bool_)
        _lab_kernel(rgb, bits, _M709_N, lab, bad)
        small = rgb
    else:
        h, w = -(-H // s), -(-W // s)
        keep = bool(with_small)
        small = np.empty((h, w, 3) if keep else (1, 1, 3), np.float32)
        lab = np.empty((h, w, 3), np.float32)
        bad = np.zeros(h, np.bool_)
        _lab_down_kernel(rgb, bits, s, _M709_N, small, lab, bad, keep)
        small = small if keep else None
    if bad.any():
        raise rgb_not_finite(rgb)
    return small, lab


@njit(cache=True, parallel=True)
def _upsample_labels(small, s, H, W):  # pragma: no cover - numba
    out = np.empty((H, W), np.int32)
    for y in prange(H):
        ys = y // s
        for x in range(W):
            out[y, x] = small[ys, x // s]
    return out


# --------------------------------------------------------------------------------------
# the paper's estimator on a dense vote map (kept as a public helper)


@njit(cache=True)
def _modes(labels, values, n, bins, lo, hi):  # pragma: no cover - numba
    """Per label: mean of the values in the modal histogram bin, and the mode's vote share."""
    hist = np.zeros((n, bins), dtype=np.int32)
    total = np.zeros(n, dtype=np.int32)
    scale = bins / (hi - lo) if hi > lo else 0.0
    H, W = labels.shape
    for y in range(H):
        for x in range(W):
            v = values[y, x]
            if v != v:  # NaN
                continue
            b = int((v - lo) * scale)
            if b >= bins:
                b = bins - 1
            elif b < 0:
                b = 0
            hist[labels[y, x], b] += 1
            total[labels[y, x]] += 1
    best = np.full(n, -1, dtype=np.int32)
    share = np.zeros(n, dtype=np.float32)
    for i in range(n):
        if total[i] == 0:
            continue
        m = 0
        for b in range(1, bins):
            if hist[i, b] > hist[i, m]:
                m = b
        best[i] = m
        share[i] = hist[i, m] / total[i]
    acc = np.zeros(n, dtype=np.float64)
    cnt = np.zeros(n, dtype=np.int64)
    for y in range(H):
        for x in range(W):
            v = values[y, x]
            if v != v:
                continue
            i = labels[y, x]
            b = int((v - lo) * scale)
            if b >= bins:
                b = bins - 1
            elif b < 0:
                b = 0
            if b == best[i]:
                acc[i] += v
                cnt[i] += 1
    est = np.full(n, np.nan, dtype=np.float32)
    for i in range(n):
        if cnt[i] > 0:
            est[i] = acc[i] / cnt[i]
    return est, share


def superpixel_modes(labels: np.ndarray, depth: np.ndarray, *, bins: int = 256, value_range=None):
    """Maximum-likelihood (histogram mode) depth of every superpixel (Hach et al. 2016).

    Parameters
    ----------
    labels : (H, W) int
        Superpixel labels 0..n-1.
    depth : (H, W) float
        Depth in metres at the same raster (NaN = no vote).
    bins : int
        Histogram bins over the frame's valid depth range.
    value_range : (float, float), optional
        ``(lo, hi)`` of the histogram in metres; default the valid range of ``depth``.

    Returns
    -------
    estimate : (n,) float32
        Depth per superpixel in metres (NaN where it has no valid sample).
    share : (n,) float32
        Share of the superpixel's votes in the winning bin (a confidence).

    Raises
    ------
    ParameterError
        Mismatched shapes or negative labels.

    References
    ----------
    T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
    Superpixels", IS&T Electronic Imaging 2016, section "Approach", Fig. 4.
    """
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    if labels.shape != depth.shape:
        raise ParameterError(f"labels shape {labels.shape} must match depth shape {depth.shape}")
    n = int(labels.max()) + 1 if labels.size else 0
    if labels.size and labels.min() < 0:
        raise ParameterError("labels must be 0..n-1, found negative labels")
    valid = np.isfinite(depth)
    if not valid.any():
        return np.full(n, np.nan, np.float32), np.zeros(n, np.float32)
    if value_range is None:
        lo, hi = float(depth[valid].min()), float(depth[valid].max())
    else:
        lo, hi = (float(v) for v in value_range)
    return _modes(labels, depth, n, int(bins), lo, hi)


# --------------------------------------------------------------------------------------
# kernels of the extended method: superpixel statistics (raster order, no pixel lists)


@njit(cache=True, inline="always")
def _link(nb, n_nb, a, b, cap):
    k = n_nb[a]
    if k > 0 and nb[a, k - 1] == b:  # the pair just linked (runs along a boundary repeat it)
        return
    for u in range(k):
        if nb[a, u] == b:
            return
    if k < cap:
        nb[a, k] = b
        n_nb[a] = k + 1


@njit(cache=True, parallel=True)
def _raster_stats(labels, n, lab_img, xl, yl, use_lab, adj, cap, n_chunks, l8):  # pragma: no cover - numba
    """One pass over the label map: per label the pixel count, centroid (pixels, centres at
    +0.5), bounding box and mean L*a*b*, and (``adj``) up to ``cap`` distinct 4-adjacent labels.

    Row chunks walk the runs of equal labels, accumulate privately and are reduced in a
    fixed order (thread-count independent). ``xl`` / ``yl`` map pixel columns / rows to
    ``lab_img``. The adjacency lists are in the order of discovery: per row, the horizontal
    label changes left to right, then the vertical ones to the next row. Also returns the
    runs ``(run_x0, run_lab, row_beg, row_end)`` for the later passes (:func:`_runs_row`).
    With ``use_lab``, ``lab_img`` at the label map's raster and ``l8`` of its shape (else
    (1, 1)), also writes L* quantised to 8 bits (``L* * 2.55``, rounded) into ``l8``, for the
    thin-structure detector: the pass reads the L* anyway.
    """
    H, W = labels.shape
    rows = (H + n_chunks - 1) // n_chunks
    acc = np.zeros((n_chunks, n, 6), np.float64)  # count, x, y, L, a, b
    box = np.empty((n_chunks, n, 4), np.int64)
    na = n if adj else 1
    pnb = np.empty((n_chunks, na, cap), np.int32)  # only the first pn entries are read
    pn = np.zeros((n_chunks, na), np.int32)
    ident = True
    for x in range(W):
        if xl[x] != x:
            ident = False
    want_l8 = use_lab and ident and l8.shape[0] == H and l8.shape[1] == W and lab_img.shape[0] == H
    # the last pair linked from every label, horizontally and vertically: re-linking a pair
    # is a no-op (the lists only grow), so repeats along a boundary are skipped
    last = np.full((n_chunks, na, 2), -1, np.int32)
    # the runs: row y's runs are run_x0/run_lab[row_beg[y]:row_beg[y + 1]] (a chunk's rows
    # are written into its own region, so the row ranges are given by beg and end)
    run_x0 = np.empty(H * W + 1, np.int32)
    run_lab = np.empty(H * W + 1, np.int32)
    row_beg = np.empty(H, np.int64)
    row_end = np.empty(H, np.int64)
    for c in prange(n_chunks):
        r_i = c * rows * W
        nbc = pnb[c]
        nc = pn[c]
        lc = last[c]
        ac = acc[c]
        bx = box[c]
        pa = -1
        pb = -1
        for lab in range(n):
            bx[lab, 0] = H
            bx[lab, 1] = -1
            bx[lab, 2] = W
            bx[lab, 3] = -1
        cand = np.empty(W, np.int64)
        for y in range(c * rows, min(H, (c + 1) * rows)):
            row = labels[y]
            lrow = lab_img[yl[y]]
            yc = y + 0.5
            row_beg[y] = r_i
            x = 0
            while x < W:
                lab = row[x]
                x1 = x + 1
                while x1 < W and row[x1] == lab:
                    x1 += 1
                run_x0[r_i] = x
                run_lab[r_i] = lab
                r_i += 1
                k = x1 - x
                ac[lab, 0] += k
                ac[lab, 1] += k * (x + x1) * 0.5  # sum of the pixel centres x + 0.5
                ac[lab, 2] += k * yc
                if use_lab:
                    s0 = 0.0
                    s1 = 0.0
                    s2 = 0.0
                    if ident:
                        for xx in range(x, x1):
                            s0 += lrow[xx, 0]
                            s1 += lrow[xx, 1]
                            s2 += lrow[xx, 2]
                        if want_l8:
                            for xx in range(x, x1):
                                l8[y, xx] = l8_of(lrow[xx, 0])
                    else:
                        for xx in range(x, x1):
                            lx = xl[xx]
                            s0 += lrow[lx, 0]
                            s1 += lrow[lx, 1]
                            s2 += lrow[lx, 2]
                    ac[lab, 3] += s0
                    ac[lab, 4] += s1
                    ac[lab, 5] += s2
                bx[lab, 0] = min(bx[lab, 0], y)
                bx[lab, 1] = y
                bx[lab, 2] = min(bx[lab, 2], x)
                bx[lab, 3] = max(bx[lab, 3], x1 - 1)
                if adj and x1 < W:
                    b = row[x1]
                    if lc[lab, 0] != b:
                        lc[lab, 0] = b
                        _link(nbc, nc, lab, b, cap)
                        _link(nbc, nc, b, lab, cap)
                x = x1
            row_end[y] = r_i
            if adj and y + 1 < H:
                nxt = labels[y + 1]
                # the columns where the pair (row, next row) starts anew with two labels,
                # gathered branch-free (a pair repeated along a boundary is linked once)
                cand[0] = 0
                m = 1 if row[0] != nxt[0] else 0
                for x in range(1, W):
                    a = row[x]
                    b = nxt[x]
                    cand[m] = x
                    m += (a != b) & ((a != row[x - 1]) | (b != nxt[x - 1]))
                for u in range(m):
                    x = cand[u]
                    a = row[x]
                    b = nxt[x]
                    if a != pa or b != pb:
                        if lc[a, 1] != b:
                            lc[a, 1] = b
                            _link(nbc, nc, a, b, cap)
                            _link(nbc, nc, b, a, cap)
                        pa = a
                        pb = b
    count = np.zeros(n, np.int64)
    cen = np.zeros((n, 2), np.float64)
    mlab = np.zeros((n, 3), np.float64)
    pbox = np.empty((n, 4), np.int64)
    nb = np.full((n, cap), -1, np.int32)
    n_nb = np.zeros(n, np.int32)
    for lab in prange(n):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        s4 = 0.0
        s5 = 0.0
        b0, b1, b2, b3 = H, -1, W, -1
        for c in range(n_chunks):
            s0 += acc[c, lab, 0]
            s1 += acc[c, lab, 1]
            s2 += acc[c, lab, 2]
            s3 += acc[c, lab, 3]
            s4 += acc[c, lab, 4]
            s5 += acc[c, lab, 5]
            b0 = min(b0, box[c, lab, 0])
            b1 = max(b1, box[c, lab, 1])
            b2 = min(b2, box[c, lab, 2])
            b3 = max(b3, box[c, lab, 3])
            if adj:
                if n_nb[lab] == 0:
                    # into an empty list, a chunk's (distinct) list is copied as it is
                    for u in range(pn[c, lab]):
                        nb[lab, u] = pnb[c, lab, u]
                    n_nb[lab] = pn[c, lab]
                else:
                    for u in range(pn[c, lab]):
                        _link(nb, n_nb, lab, pnb[c, lab, u], cap)
        k = int(s0)
        count[lab] = k
        pbox[lab, 0] = b0
        pbox[lab, 1] = b1
        pbox[lab, 2] = b2
        pbox[lab, 3] = b3
        if k > 0:
            cen[lab, 0] = s1 / k
            cen[lab, 1] = s2 / k
            mlab[lab, 0] = s3 / k
            mlab[lab, 1] = s4 / k
            mlab[lab, 2] = s5 / k
    return count, cen, pbox, mlab, nb, n_nb, (run_x0, run_lab, row_beg, row_end)


@njit(cache=True, parallel=True)
def _ensembles(runs, W, count, pbox, ix, iy, j0, tx, i0, ty, vote, allv, base, base_vote,
               base_all, mode):  # pragma: no cover - numba
    """The vote ensemble of every superpixel, in compressed rows (see the module notes).

    ``mode`` 0: base pixels (one entry per pixel, weight 1 where its bracket is valid);
    1: native samples over nearest-neighbour footprints; 2: native samples, tent weights.
    An entry's ``val`` is NaN where it may not vote (flying); ``w_all`` sums the weights of
    all valid entries (the confidence's denominator), ``w_vote`` of the voting ones.

    The weights are accumulated in one raster pass over the runs of equal labels (two row
    halves in parallel; a label that starts in the upper half is finished by the upper
    half's thread, so every label is summed in raster order by one thread, as pixel by pixel);
    the tent weights of a run are summed in registers per stretch of pixels between the same
    two sample columns.

    Returns ``(e_start, val, wgt, ex, ey, smp, w_all, w_vote, sbox)``.
    """
    n = count.shape[0]
    h, w = vote.shape
    run_x0, run_lab, row_beg, row_end = runs
    H = row_beg.shape[0]
    sbox = np.zeros((n, 4), np.int64)
    size = np.zeros(n + 1, np.int64)
    R = (H + 1) // 2
    y_end0 = R  # rows the upper thread walks (the labels started above R continue below)
    for lab in range(n):
        if count[lab] == 0:
            sbox[lab, 1] = -1
            sbox[lab, 3] = -1
            continue
        if pbox[lab, 0] < R and pbox[lab, 1] + 1 > y_end0:
            y_end0 = pbox[lab, 1] + 1
        a, b, c, d = iy[pbox[lab, 0]], iy[pbox[lab, 1]], ix[pbox[lab, 2]], ix[pbox[lab, 3]]
        if mode == 2:
            a = max(0, min(a, i0[pbox[lab, 0]]))
            b = min(h - 1, max(b, i0[pbox[lab, 1]] + 1))
            c = max(0, min(c, j0[pbox[lab, 2]]))
            d = min(w - 1, max(d, j0[pbox[lab, 3]] + 1))
        sbox[lab, 0] = a
        sbox[lab, 1] = b
        sbox[lab, 2] = c
        sbox[lab, 3] = d
        size[lab + 1] = count[lab] if mode == 0 else (b - a + 1) * (d - c + 1)
    e_start = np.cumsum(size)
    m = e_start[n]
    val = np.full(m, np.nan, np.float64)
    wgt = np.zeros(m, np.float64)
    ex = np.zeros(m, np.float64)
    ey = np.zeros(m, np.float64)
    smp = np.full(m, -1, np.int64)
    w_all = np.zeros(n, np.float64)
    w_vote = np.zeros(n, np.float64)
    kpos = e_start[:n].copy()
    # per column: the end of its stretch of equal sample columns (``j0`` for the tent weights,
    # ``ix`` for the footprints)
    seg_end = np.empty(W, np.int64)
    col = j0 if mode == 2 else ix
    seg_end[W - 1] = W
    for x in range(W - 2, -1, -1):
        seg_end[x] = x + 1 if col[x + 1] != col[x] else seg_end[x + 1]
    for half in prange(2):
        y_a = 0 if half == 0 else R
        y_b = y_end0 if half == 0 else H
        for y in range(y_a, y_b):
            r1 = row_end[y]
            for r in range(row_beg[y], r1):
                lab = run_lab[r]
                x = run_x0[r]
                x1 = run_x0[r + 1] if r + 1 < r1 else W
                # a label belongs to the half its first row lies in
                if (pbox[lab, 0] < R) == (half == 0):
                    e0 = e_start[lab]
                    sy0 = sbox[lab, 0]
                    sx0 = sbox[lab, 2]
                    bw = sbox[lab, 3] - sx0 + 1
                    if mode == 2:
                        # tent weights factorise: per stretch of the run with the same sample
                        # column pair, the sums of the column weights times the row weights
                        wy1 = ty[y]
                        ia = e0 + (min(max(i0[y], 0), h - 1) - sy0) * bw - sx0
                        ib = e0 + (min(max(i0[y] + 1, 0), h - 1) - sy0) * bw - sx0
                        wy0 = 1.0 - wy1
                        xx = x
                        while xx < x1:
                            # a stretch of pixels between the same two sample columns: the
                            # four sums run in registers, adding the same terms in the same
                            # order as per pixel (bit-identical)
                            jj = j0[xx]
                            xe = min(seg_end[xx], x1)
                            ja = min(max(jj, 0), w - 1)
                            jb = min(max(jj + 1, 0), w - 1)
                            if ja != jb and ia != ib:
                                s00 = wgt[ia + ja]
                                s01 = wgt[ia + jb]
                                s10 = wgt[ib + ja]
                                s11 = wgt[ib + jb]
                                for q in range(xx, xe):
                                    wx1 = tx[q]
                                    wx0 = 1.0 - wx1
                                    s00 += wx0 * wy0
                                    s01 += wx1 * wy0
                                    s10 += wx0 * wy1
                                    s11 += wx1 * wy1
                                wgt[ia + ja] = s00
                                wgt[ia + jb] = s01
                                wgt[ib + ja] = s10
                                wgt[ib + jb] = s11
                            else:  # clamped at the border: the targets coincide
                                for q in range(xx, xe):
                                    wx1 = tx[q]
                                    wx0 = 1.0 - wx1
                                    wgt[ia + ja] += wx0 * wy0
                                    wgt[ia + jb] += wx1 * wy0
                                    wgt[ib + ja] += wx0 * wy1
                                    wgt[ib + jb] += wx1 * wy1
                            xx = xe
                    elif mode == 1:
                        ii = e0 + (iy[y] - sy0) * bw - sx0
                        xx = x
                        while xx < x1:
                            jj = ix[xx]
                            xe = min(seg_end[xx], x1)
                            wgt[ii + jj] += xe - xx
                            xx = xe
                    else:
                        k = kpos[lab]
                        eyy = i0[y] + ty[y]
                        for xx in range(x, x1):
                            if base_all[y, xx]:
                                wgt[k] = 1.0
                                val[k] = base[y, xx] if base_vote[y, xx] else np.nan
                            ex[k] = j0[xx] + tx[xx]
                            ey[k] = eyy
                            k += 1
                        kpos[lab] = k
    for lab in prange(n):
        if count[lab] == 0:
            continue
        e0 = e_start[lab]
        sy0, sx0 = sbox[lab, 0], sbox[lab, 2]
        bw = sbox[lab, 3] - sx0 + 1
        if mode != 0:
            for i in range(sy0, sbox[lab, 1] + 1):
                for j in range(sx0, sbox[lab, 3] + 1):
                    e = e0 + (i - sy0) * bw + (j - sx0)
                    ex[e] = j
                    ey[e] = i
                    smp[e] = i * w + j
                    if allv[i, j] != allv[i, j]:
                        wgt[e] = 0.0  # invalid: neither a vote nor part of the denominator
                    else:
                        val[e] = vote[i, j]
        wa = 0.0
        wv = 0.0
        for e in range(e0, e_start[lab + 1]):
            wa += wgt[e]
            if val[e] == val[e]:
                wv += wgt[e]
        w_all[lab] = wa
        w_vote[lab] = wv
    return e_start, val, wgt, ex, ey, smp, w_all, w_vote, sbox


# --------------------------------------------------------------------------------------
# kernels: the estimate per superpixel


@njit(cache=True, inline="always")
def _bin(v, lo, scale, bins):
    b = int((v - lo) * scale)
    if b >= bins:
        b = bins - 1
    elif b < 0:
        b = 0
    return b


@njit(cache=True, error_model="numpy")
def _mode(val, wgt, use, k, lo, scale, bins, hist):
    """Modal histogram bin of the entries ``use[:k]``; returns (mean of its votes, its weight).

    Ties go to the nearer bin. ``hist`` is a zeroed scratch of ``bins`` floats, left zeroed.
    """
    best_b = -1
    best_w = -1.0
    for e in range(k):
        if use[e]:
            hist[_bin(val[e], lo, scale, bins)] += wgt[e]
    for e in range(k):
        if use[e]:
            b = _bin(val[e], lo, scale, bins)
            hw = hist[b]
            if hw > best_w or (hw == best_w and b < best_b):
                best_w = hw
                best_b = b
    acc = 0.0
    ws = 0.0
    for e in range(k):
        if use[e]:
            b = _bin(val[e], lo, scale, bins)
            hist[b] = 0.0
            if b == best_b:
                acc += wgt[e] * val[e]
                ws += wgt[e]
    if ws <= 0.0:
        return np.nan, 0.0
    return acc / ws, ws


@njit(cache=True, error_model="numpy")
def _plane_fit(val, wgt, ex, ey, rw, k, cx, cy, a0):
    """Weighted least-squares plane ``z = a + b (x - cx) + c (y - cy)``, weights ``wgt * rw``.

    A small ridge on the slopes keeps ill-conditioned supports (collinear samples) flat.
    Returns (a, b, c, total weight); (a0, 0, 0, 0) without support.
    """
    s0 = 0.0
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for e in range(k):
        if rw[e] > 0.0:
            w = wgt[e] * rw[e]
            s0 += w
            sx += w * (ex[e] - cx)
            sy += w * (ey[e] - cy)
            sz += w * val[e]
    if s0 <= 0.0:
        return a0, 0.0, 0.0, 0.0
    mx = sx / s0
    my = sy / s0
    mz = sz / s0
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    sxz = 0.0
    syz = 0.0
    for e in range(k):
        if rw[e] > 0.0:
            w = wgt[e] * rw[e]
            dx = ex[e] - cx - mx
            dy = ey[e] - cy - my
            dz = val[e] - mz
            sxx += w * dx * dx
            syy += w * dy * dy
            sxy += w * dx * dy
            sxz += w * dx * dz
            syz += w * dy * dz
    ridge = 1e-3 * s0  # in sample^2: only a regulariser of (near-)collinear supports
    sxx += ridge
    syy += ridge
    det = sxx * syy - sxy * sxy
    if det <= 0.0:
        return mz, 0.0, 0.0, s0
    b = (sxz * syy - syz * sxy) / det
    c = (syz * sxx - sxz * sxy) / det
    return mz - b * mx - c * my, b, c, s0


@njit(cache=True, parallel=True)
def _own_modes(e_start, e_val, e_wgt, w_vote, bins, lo, hi, n_chunks):  # pragma: no cover - numba
    """The paper's estimate of every superpixel from its own votes (the modal bin's mean)."""
    n = e_start.shape[0] - 1
    out = np.full(n, np.nan, np.float64)
    scale = bins / (hi - lo) if hi > lo else 0.0
    per = (n + n_chunks - 1) // n_chunks
    cap = 1
    for lab in range(n):
        cap = max(cap, e_start[lab + 1] - e_start[lab])
    for ch in prange(n_chunks):
        hist = np.zeros(bins, np.float64)
        use = np.empty(cap, np.bool_)
        for lab in range(ch * per, min(n, (ch + 1) * per)):
            if w_vote[lab] <= 0.0:
                continue
            e0 = e_start[lab]
            k = e_start[lab + 1] - e0
            for e in range(k):
                use[e] = e_val[e0 + e] == e_val[e0 + e] and e_wgt[e0 + e] > 0.0
            out[lab], _ = _mode(e_val[e0:], e_wgt[e0:], use, k, lo, scale, bins, hist)
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def _estimate(e_start, e_val, e_wgt, e_x, e_y, e_smp, w_all, w_vote, sbox, own_mode, vote, fill,
              ring_ok, nb, n_nb, mlab, nbr_weight, inv2sc2, plane, support, ring_w, bins, lo, hi,
              k_sigma, refine, split, amb_share, fac_lab, fac_planes, use_fac, tukey,
              max_entries, n_chunks):  # pragma: no cover - numba
    """Per superpixel: the mode, its refinement, bimodality and the surface model.

    Returns
    -------
    model : (n, 7) float64
        ``a, b, c, cx, cy, zlo, zhi``: depth ``clip(a + b (sx - cx) + c (sy - cy), zlo, zhi)``
        at sample coordinates ``(sx, sy)``.
    status : (n,) int8
        0 ok, 1 bimodal, 2 no valid vote.
    share, share2 : (n,) float32
        Vote share of the winning mode and of the second mode (own votes / all own entries).
    m2 : (n,) float64
        The second mode (bimodal superpixels).
    """
    n = e_start.shape[0] - 1
    h, w = vote.shape
    model = np.zeros((n, 7), np.float64)
    status = np.zeros(n, np.int8)
    share = np.zeros(n, np.float32)
    share2 = np.zeros(n, np.float32)
    m2 = np.full(n, np.nan, np.float64)
    scale = bins / (hi - lo) if hi > lo else 0.0
    half_bin = 0.5 * (hi - lo) / bins
    per = (n + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        hist = np.zeros(bins, np.float64)
        val = np.empty(max_entries, np.float64)
        wgt = np.empty(max_entries, np.float64)
        ex = np.empty(max_entries, np.float64)
        ey = np.empty(max_entries, np.float64)
        own = np.empty(max_entries, np.bool_)
        use = np.empty(max_entries, np.bool_)
        rw = np.empty(max_entries, np.float64)
        smp = np.empty(max_entries, np.int64)
        for lab in range(ch * per, min(n, (ch + 1) * per)):
            sy0, sy1, sx0, sx1 = sbox[lab, 0], sbox[lab, 1], sbox[lab, 2], sbox[lab, 3]
            if w_vote[lab] <= 0.0:
                # no vote: the mode of the hole-filled samples around (derived from valid
                # samples only); ambiguous="grow" or "split" replaces it from the neighbours
                status[lab] = _NOVOTE
                k = 0
                for e in range(e_start[lab], e_start[lab + 1]):
                    if e_wgt[e] > 0.0 and e_smp[e] >= 0:
                        i = e_smp[e] // w
                        val[k] = fill[i, e_smp[e] - i * w]
                        wgt[k] = e_wgt[e]
                        use[k] = True
                        k += 1
                fb, _ = _mode(val, wgt, use, k, lo, scale, bins, hist)
                if fb != fb and sy1 >= sy0:
                    fb = fill[(sy0 + sy1) // 2, (sx0 + sx1) // 2]
                model[lab, 0] = fb
                model[lab, 5] = -np.inf
                model[lab, 6] = np.inf
                continue
            # ---- own votes
            k = 0
            for e in range(e_start[lab], e_start[lab + 1]):
                if e_val[e] == e_val[e] and e_wgt[e] > 0.0:
                    val[k] = e_val[e]
                    wgt[k] = e_wgt[e]
                    ex[k] = e_x[e]
                    ey[k] = e_y[e]
                    smp[k] = e_smp[e]
                    own[k] = True
                    use[k] = True
                    k += 1
            k_own = k
            # ---- the modes of the adjacent superpixels, weighted by colour similarity
            if nbr_weight > 0.0:
                for u in range(n_nb[lab]):
                    o = nb[lab, u]
                    if w_vote[o] <= 0.0 or own_mode[o] != own_mode[o]:
                        continue
                    d0 = mlab[lab, 0] - mlab[o, 0]
                    d1 = mlab[lab, 1] - mlab[o, 1]
                    d2 = mlab[lab, 2] - mlab[o, 2]
                    wc = nbr_weight * math.exp(-(d0 * d0 + d1 * d1 + d2 * d2) * inv2sc2)
                    if wc < 1e-3 * nbr_weight:
                        continue
                    val[k] = own_mode[o]
                    wgt[k] = wc
                    ex[k] = 0.0
                    ey[k] = 0.0
                    smp[k] = -1
                    own[k] = False
                    use[k] = True
                    k += 1
            if not refine:
                # the paper: the mean of the modal histogram bin of the own votes
                m, wm = _mode(val, wgt, use, k_own, lo, scale, bins, hist)
                t = max(noise_tolerance(m, k_sigma, _MIN_TOL), half_bin)
            else:
                # the own vote with the most support within the tolerance (a Parzen-window
                # mode), the neighbours' modes adding support to the own votes they agree with
                best_s = -1.0
                m = val[0]
                wm = 0.0
                for e in range(k_own):
                    te = max(noise_tolerance(val[e], k_sigma, _MIN_TOL), half_bin)
                    so = 0.0
                    sn = 0.0
                    for e2 in range(k):
                        if abs(val[e2] - val[e]) <= te:
                            if e2 < k_own:
                                so += wgt[e2]
                            else:
                                sn += wgt[e2]
                    sc = so * (1.0 + sn)  # the neighbours multiply the own support
                    if sc > best_s:
                        best_s = sc
                        m = val[e]
                        wm = so
                t = max(noise_tolerance(m, k_sigma, _MIN_TOL), half_bin)
                # mean shift to the density peak (window: the tolerance) of the own votes and
                # the neighbours' modes (weighted relative to the own vote)
                for it in range(4):
                    acc = 0.0
                    ws = 0.0
                    for e in range(k):
                        if abs(val[e] - m) <= t:
                            we = wgt[e] if e < k_own else wgt[e] * w_vote[lab]
                            acc += we * val[e]
                            ws += we
                    if ws <= 0.0:
                        break
                    m_new = acc / ws
                    t = max(noise_tolerance(m_new, k_sigma, _MIN_TOL), half_bin)
                    done = abs(m_new - m) < 1e-5
                    m = m_new
                    if done:
                        break
            # ---- the surface: constant or robust plane on the own votes + the ring
            cxx = 0.0
            cyy = 0.0
            ws = 0.0
            best_e = -1
            best_w = -1.0
            for e in range(k_own):
                if abs(val[e] - m) <= t:
                    cxx += wgt[e] * ex[e]
                    cyy += wgt[e] * ey[e]
                    ws += wgt[e]
                    if wgt[e] > best_w:
                        best_w = wgt[e]
                        best_e = e
            if ws > 0.0:
                cxx /= ws
                cyy /= ws
            else:
                cxx = (sx0 + sx1) * 0.5
                cyy = (sy0 + sy1) * 0.5
            # from here on the entries' coordinates are relative to the centre (cxx, cyy)
            for e in range(k_own):
                ex[e] -= cxx
                ey[e] -= cyy
            a = m
            b = 0.0
            c = 0.0
            zlo = -np.inf
            zhi = np.inf
            if plane:
                # the support: the own votes + smooth samples of the dilated bounding box
                k = k_own
                r = support
                for i in range(max(0, sy0 - r), min(h - 1, sy1 + r) + 1):
                    for j in range(max(0, sx0 - r), min(w - 1, sx1 + r) + 1):
                        if sy0 <= i <= sy1 and sx0 <= j <= sx1:
                            continue
                        if ring_ok[i, j] and k < max_entries:
                            val[k] = vote[i, j]
                            wgt[k] = ring_w
                            ex[k] = j - cxx
                            ey[k] = i - cyy
                            own[k] = False
                            k += 1
                init = False
                init_fac = False
                bf = 0.0
                cf = 0.0
                if use_fac and best_e >= 0 and smp[best_e] >= 0:
                    f = fac_lab[smp[best_e] // w, smp[best_e] % w]
                    if f >= 0:
                        fa = fac_planes[f, 0] + fac_planes[f, 1] * cxx + fac_planes[f, 2] * cyy
                        if abs(fa - m) <= t:
                            bf = fac_planes[f, 1]
                            cf = fac_planes[f, 2]
                            b = bf
                            c = cf
                            init = True
                            init_fac = True
                if not init and k_own >= 3:
                    # no facet: the least-squares plane of all own votes, if they lie on one
                    for e in range(k):
                        rw[e] = 1.0 if own[e] else 0.0
                    a2, b2, c2, s0 = _plane_fit(val, wgt, ex, ey, rw, k, 0.0, 0.0, a)
                    ok = s0 > 0.0 and abs(a2 - m) <= t
                    for e in range(k_own):
                        if abs(val[e] - (a2 + b2 * ex[e] + c2 * ey[e])) > t:
                            ok = False
                    if ok:
                        b = b2
                        c = c2
                        bf = b2
                        cf = c2
                        init_fac = True  # the reference slopes of the check below
                for it in range(3):
                    # iteratively reweighted least squares, Tukey's biweight (cut-off: tukey
                    # tolerances; hard inliers within one tolerance when tukey == 0)
                    n_own = 0
                    for e in range(k):
                        pz = a + b * ex[e] + c * ey[e]
                        te = noise_tolerance(pz, k_sigma, _MIN_TOL)
                        res = abs(val[e] - pz)
                        if tukey > 0.0:
                            uu = res / (tukey * te)
                            rw[e] = (1.0 - uu * uu) ** 2 if uu < 1.0 else 0.0
                        else:
                            rw[e] = 1.0 if res <= te else 0.0
                        if rw[e] > 0.0 and own[e]:
                            n_own += 1
                    if n_own == 0:
                        break
                    a2, b2, c2, s0 = _plane_fit(val, wgt, ex, ey, rw, k, 0.0, 0.0, a)
                    if s0 <= 0.0:
                        break
                    a, b, c = a2, b2, c2
                # keep the plane only if it stays on the mode and explains at least as much of
                # the own vote as the constant does (no plane that bridges a jump)
                w_pl = 0.0
                w_ct = 0.0
                for e in range(k_own):
                    pz = a + b * ex[e] + c * ey[e]
                    if abs(val[e] - pz) <= t:
                        w_pl += wgt[e]
                    if abs(val[e] - m) <= t:
                        w_ct += wgt[e]
                # ... and whose slopes stay near the local surface's: the depth facet's or the
                # own votes' plane (a plane tilted across a jump does not), else at most
                # 2 t per sample
                if init_fac:
                    steep = abs(b - bf) > t or abs(c - cf) > t
                else:
                    steep = abs(b) > 2.0 * t or abs(c) > 2.0 * t
                if abs(a - m) > t or w_pl < w_ct or steep:
                    a = m
                    b = bf if init_fac else 0.0
                    c = cf if init_fac else 0.0
                # no extrapolation past the support
                zlo = np.inf
                zhi = -np.inf
                for e in range(k):
                    pz = a + b * ex[e] + c * ey[e]
                    if abs(val[e] - pz) <= noise_tolerance(pz, k_sigma, _MIN_TOL):
                        zlo = min(zlo, pz)
                        zhi = max(zhi, pz)
                if zlo > zhi:
                    zlo = m
                    zhi = m
                # ... and within one sample (+ a tolerance) of the own votes it explains
                olo = np.inf
                ohi = -np.inf
                for e in range(k_own):
                    pz = a + b * ex[e] + c * ey[e]
                    if abs(val[e] - pz) <= t:
                        olo = min(olo, val[e])
                        ohi = max(ohi, val[e])
                if olo <= ohi:
                    reach = t + abs(b) + abs(c)  # one sample's rise past the own votes
                    zlo = max(zlo, olo - reach)
                    zhi = min(zhi, ohi + reach)
            # ---- own votes on the surface (the confidence) and bimodality: a second mode
            # of the residuals beyond two tolerances
            ws = 0.0
            for e in range(k_own):
                pz = a + b * ex[e] + c * ey[e]
                res = val[e] - pz
                use[e] = abs(res) > t
                if not use[e]:
                    ws += wgt[e]
            if refine or nbr_weight > 0.0 or plane:
                share[lab] = ws / w_all[lab]
            else:
                share[lab] = wm / w_all[lab]
            if split:
                mb, wb = _mode(val, wgt, use, k_own, lo, scale, bins, hist)
                if wb > 0.0:
                    tb = noise_tolerance(mb, k_sigma, _MIN_TOL)
                    acc = 0.0
                    ws2 = 0.0
                    for e in range(k_own):
                        if use[e] and abs(val[e] - mb) <= tb:
                            pz = a + b * ex[e] + c * ey[e]
                            if abs(val[e] - pz) > 2.0 * t:
                                acc += wgt[e] * val[e]
                                ws2 += wgt[e]
                    if ws2 > 0.0 and ws2 >= amb_share * w_vote[lab]:
                        status[lab] = _BIMODAL
                        m2[lab] = acc / ws2
                        share2[lab] = ws2 / w_all[lab]
            model[lab, 0] = a
            model[lab, 1] = b
            model[lab, 2] = c
            model[lab, 3] = cxx
            model[lab, 4] = cyy
            model[lab, 5] = zlo
            model[lab, 6] = zhi
    return model, status, share, share2, m2


def _centre_depth(model, cen, count, ws, W, H, w, h):
    """Every superpixel's centroid in sample coordinates and its surface there (NaN: no pixel;
    a copied neighbour surface is evaluated at the own centroid)."""
    cx = cen[:, 0] * ws * (w / W) - 0.5  # centroid: work pixels -> sample coordinates
    cy = cen[:, 1] * ws * (h / H) - 0.5
    z0 = model[:, 0] + model[:, 1] * (cx - model[:, 3]) + model[:, 2] * (cy - model[:, 4])
    return cx, cy, np.where(count > 0, np.clip(z0, model[:, 5], model[:, 6]), np.nan)


def _move_surfaces(model, dz):
    """Move every superpixel's surface by ``dz`` (metres, 0 = stays) as a whole, in place: its
    level and the range it is clamped to; its slopes are kept."""
    moved = dz != 0.0
    if moved.any():
        for k in (0, 5, 6):
            model[moved, k] += dz[moved]


def _graph_model(model, cen, count, nb, n_nb, ws, W, H, w, h, k_sigma, iterations, colour, colour_sigma):
    """``surface="graph"``: the superpixels' surfaces smoothed over the adjacency graph and a
    plane per superpixel through the centre depths of its same-surface neighbours
    (:func:`depthkey.upscale._graph.graph_surfaces`: neighbours within the tolerance of the
    superpixel's depth at its centroid, weighted by their colour similarity when ``colour``, the
    mean L*a*b*, is given). Returns the new model."""
    from ._graph import graph_surfaces

    cx, cy, z0 = _centre_depth(model, cen, count, ws, W, H, w, h)
    tol = np.maximum(k_sigma * np.abs(z0), _MIN_TOL)
    z, gx, gy, zlo, zhi = graph_surfaces(z0, cx, cy, count.astype(np.float64), (nb, n_nb), tol,
                                         iterations=iterations, planes=True, colour=colour,
                                         colour_sigma=colour_sigma)
    return np.where(np.isfinite(z)[:, None], np.stack((z, gx, gy, cx, cy, zlo, zhi), axis=1), model)


@njit(cache=True, inline="always")
def _eval(model, lab, sx, sy):
    z = model[lab, 0] + model[lab, 1] * (sx - model[lab, 3]) + model[lab, 2] * (sy - model[lab, 4])
    if z < model[lab, 5]:
        z = model[lab, 5]
    elif z > model[lab, 6]:
        z = model[lab, 6]
    return z


@njit(cache=True, parallel=True)
def _paint(runs, ws, W, xw, yw, model, share, sxp, syp, out, conf, with_conf):  # pragma: no cover - numba
    """Every output pixel: its superpixel's surface, run by run of the work label map (at
    1/``ws``; ``xw``/``yw`` map output columns / rows to it); the confidence (the
    superpixel's share) only ``with_conf``."""
    run_x0, run_lab, row_beg, row_end = runs
    H = out.shape[0]
    Ww = xw[W - 1] + 1
    for y in prange(H):
        sy = syp[y]
        row = yw[y]
        r1 = row_end[row]
        for r in range(row_beg[row], r1):
            lab = run_lab[r]
            u1 = run_x0[r + 1] if r + 1 < r1 else Ww
            x0 = run_x0[r] * ws
            x1 = W if u1 >= Ww else u1 * ws
            a = model[lab, 0]
            b = model[lab, 1]
            c = model[lab, 2]
            cx = model[lab, 3]
            zlo = model[lab, 5]
            zhi = model[lab, 6]
            ay = a + c * (sy - model[lab, 4])
            if b == 0.0 and zlo <= ay <= zhi:
                for x in range(x0, x1):
                    out[y, x] = ay
            else:
                for x in range(x0, x1):
                    z = a + b * (sxp[x] - cx) + c * (sy - model[lab, 4])
                    if z < zlo:
                        z = zlo
                    elif z > zhi:
                        z = zhi
                    out[y, x] = z
            if with_conf:
                sh = share[lab]
                for x in range(x0, x1):
                    conf[y, x] = sh


# --------------------------------------------------------------------------------------
# kernels: pixel-level edge refinement


@njit(cache=True, parallel=True)
def _edge_marks(labels, out, k_sigma):  # pragma: no cover - numba
    """Pixels whose right or lower neighbour lies in another superpixel on another surface
    (depths apart by more than the noise tolerance of both); their count per row."""
    H, W = labels.shape
    mark = np.zeros((H, W), np.bool_)
    cnt = np.zeros(H, np.int64)
    for y in prange(H):
        c = 0
        for x in range(W):
            a = labels[y, x]
            right = x + 1 < W and labels[y, x + 1] != a
            down = y + 1 < H and labels[y + 1, x] != a
            if not (right or down):
                continue
            za = out[y, x]
            if (right and apart(za, out[y, x + 1], k_sigma, _MIN_TOL)) or (
                    down and apart(za, out[y + 1, x], k_sigma, _MIN_TOL)):
                mark[y, x] = True
                c += 1
        cnt[y] = c
    return mark, cnt


@njit(cache=True, parallel=True)
def _edge_band(mark, cnt, grow):  # pragma: no cover - numba
    """The pixels within ``grow`` of a marked pixel or of its right / lower partner, once each."""
    H, W = mark.shape
    start = np.zeros(H + 1, np.int64)
    for y in range(H):
        start[y + 1] = start[y] + cnt[y]
    my = np.empty(start[H], np.int32)
    mx = np.empty(start[H], np.int32)
    for y in prange(H):  # the marked pixels, row by row
        k = start[y]
        if cnt[y]:
            for x in range(W):
                if mark[y, x]:
                    my[k] = y
                    mx[k] = x
                    k += 1
    side = 2 * grow + 2
    ys = np.empty(start[H] * side * side, np.int32)
    xs = np.empty(start[H] * side * side, np.int32)
    band = np.zeros((H, W), np.bool_)
    k = 0
    for m in range(start[H]):
        y = my[m]
        x = mx[m]
        for yy in range(max(0, y - grow), min(H, y + grow + 2)):
            for xx in range(max(0, x - grow), min(W, x + grow + 2)):
                if not band[yy, xx]:
                    band[yy, xx] = True
                    ys[k] = yy
                    xs[k] = xx
                    k += 1
    return ys[:k], xs[:k], band


@njit(cache=True, parallel=True)
def _edge_step(labels, out, conf, with_conf, lab_img, xl, yl, ys, xs, band, k_sigma, model, sxf, syf, margin, R,
               nl, nz, nc, act):  # pragma: no cover - numba
    """One pass over the band: a pixel next to another superpixel on another surface joins
    the candidate (its own superpixel, or one of the 3x3 neighbourhood on another surface)
    whose undisputed pixels (outside the band) in the ``2 R + 1`` window are nearest in mean
    L*a*b* colour (another by more than ``margin``), taking that superpixel's surface at the
    pixel (the neighbour's depth where the neighbour does not carry its own superpixel's
    surface) and the neighbour's confidence. Results in ``nl``/``nz``/``nc`` (Jacobi)."""
    n = ys.shape[0]
    n_chunks = (n + 1023) // 1024
    for ch in prange(n_chunks):
        cl = np.empty(9, np.int32)
        cy_ = np.empty(9, np.int32)
        cx_ = np.empty(9, np.int32)
        acc = np.empty((9, 4), np.float64)
        for i in range(ch * 1024, min(n, (ch + 1) * 1024)):
            if not act[i]:
                continue
            _edge_pixel(labels, out, conf, with_conf, lab_img, xl, yl, band, ys[i], xs[i], k_sigma, model, sxf, syf,
                        nl, nz, nc, i, R, margin, cl, cy_, cx_, acc)


@njit(cache=True, inline="always")
def _edge_pixel(labels, out, conf, with_conf, lab_img, xl, yl, band, y, x, k_sigma, model, sxf, syf, nl, nz, nc, i, R,
                margin, cl, cy_, cx_, acc):  # pragma: no cover - numba
    """Band pixel ``i`` at (``y``, ``x``) of :func:`_edge_step`; ``cl``..``acc``: scratch."""
    H, W = labels.shape
    a = labels[y, x]
    za = out[y, x]
    nl[i] = a
    nz[i] = za
    if with_conf:
        nc[i] = conf[y, x]
    if za != za:
        return
    t = noise_tolerance(za, k_sigma, _MIN_TOL)
    cl[0] = a
    k = 1
    for cy in range(max(0, y - 1), min(H, y + 2)):
        for cx in range(max(0, x - 1), min(W, x + 2)):
            c = labels[cy, cx]
            if c == a or not (abs(out[cy, cx] - za) > t):
                continue
            found = False
            for q in range(1, k):
                if cl[q] == c:
                    found = True
            if not found:
                cl[k] = c
                cy_[k] = cy
                cx_[k] = cx
                k += 1
    if k == 1:
        return
    for q in range(k):
        for c in range(4):
            acc[q, c] = 0.0
    for yy in range(max(0, y - R), min(H, y + R + 1)):
        ly = yl[yy]
        for xx in range(max(0, x - R), min(W, x + R + 1)):
            if band[yy, xx]:  # disputed pixels do not define the colours of the sides
                continue
            c = labels[yy, xx]
            for q in range(k):
                if cl[q] == c:
                    lx = xl[xx]
                    acc[q, 0] += lab_img[ly, lx, 0]
                    acc[q, 1] += lab_img[ly, lx, 1]
                    acc[q, 2] += lab_img[ly, lx, 2]
                    acc[q, 3] += 1.0
                    break
    if acc[0, 3] == 0.0:
        return  # no undisputed pixel of its own superpixel around: keep it
    p0 = lab_img[yl[y], xl[x], 0]
    p1 = lab_img[yl[y], xl[x], 1]
    p2 = lab_img[yl[y], xl[x], 2]
    best = np.inf
    bq = 0
    for q in range(k):
        m = acc[q, 3]
        if m <= 0.0:
            continue
        e0 = p0 - acc[q, 0] / m
        e1 = p1 - acc[q, 1] / m
        e2 = p2 - acc[q, 2] / m
        d = e0 * e0 + e1 * e1 + e2 * e2
        if q == 0:
            d -= margin  # another surface must be nearer in colour by a margin
        if d < best:
            best = d
            bq = q
    if bq > 0:
        c = cl[bq]
        zn = out[cy_[bq], cx_[bq]]
        zs = _eval(model, c, sxf[cx_[bq]], syf[cy_[bq]])
        nl[i] = c
        nz[i] = _eval(model, c, sxf[x], syf[y]) if abs(zs - zn) <= 1e-5 * (1.0 + abs(zn)) else zn
        if with_conf:
            nc[i] = conf[cy_[bq], cx_[bq]]


@njit(cache=True, parallel=True)
def _edge_scatter(labels, out, conf, with_conf, ys, xs, nl, nz, nc, act, moved):  # pragma: no cover - numba
    """Write the pass's results; ``moved`` (a map) marks the pixels that took another
    superpixel."""
    for i in prange(ys.shape[0]):  # the band's pixels are distinct
        if not act[i]:
            continue
        y = ys[i]
        x = xs[i]
        moved[y, x] = labels[y, x] != nl[i]
        labels[y, x] = nl[i]
        out[y, x] = nz[i]
        if with_conf:
            conf[y, x] = nc[i]


@njit(cache=True, parallel=True)
def _edge_active(ys, xs, moved, act):  # pragma: no cover - numba
    """A band pixel is evaluated again only when a pixel of its 3x3 neighbourhood moved: every
    input of its decision but those (the labels, depths and confidences of the 3x3) lies
    outside the band and never changes, so otherwise it decides as in the pass before -- to
    stay."""
    H, W = moved.shape
    for i in prange(ys.shape[0]):
        y = ys[i]
        x = xs[i]
        a = False
        for yy in range(max(0, y - 1), min(H, y + 2)):
            for xx in range(max(0, x - 1), min(W, x + 2)):
                a |= moved[yy, xx]
        act[i] = a


def _refine_edges(labels, out, conf, with_conf, lab_img, xl, yl, k_sigma, model, sxf, syf, passes):
    """Pixel-level refinement of the depth edges, in place (module notes)."""
    mark, cnt = _edge_marks(labels, out, k_sigma)
    ys, xs, band = _edge_band(mark, cnt, passes - 1)
    nl = np.empty(ys.size, np.int32)
    nz = np.empty(ys.size, np.float32)
    nc = np.empty(ys.size if with_conf else 0, np.float32)
    act = np.ones(ys.size, np.bool_)
    moved = np.zeros(labels.shape, np.bool_)
    for p in range(passes):
        if p:
            _edge_active(ys, xs, moved, act)
        _edge_step(labels, out, conf, with_conf, lab_img, xl, yl, ys, xs, band, k_sigma, model, sxf, syf, _EDGE_MARGIN,
                   _EDGE_WINDOW, nl, nz, nc, act)
        _edge_scatter(labels, out, conf, with_conf, ys, xs, nl, nz, nc, act, moved)


# --------------------------------------------------------------------------------------
# kernels: ambiguous superpixels


@njit(cache=True)
def _heap_push(key, a, b, n, kv, av, bv):
    i = n
    key[i] = kv
    a[i] = av
    b[i] = bv
    while i > 0:
        p = (i - 1) // 2
        if key[p] <= key[i]:
            break
        key[p], key[i] = key[i], key[p]
        a[p], a[i] = a[i], a[p]
        b[p], b[i] = b[i], b[p]
        i = p
    return n + 1


@njit(cache=True)
def _heap_pop(key, a, b, n):
    kv, av, bv = key[0], a[0], b[0]
    n -= 1
    key[0], a[0], b[0] = key[n], a[n], b[n]
    i = 0
    while True:
        left = 2 * i + 1
        right = left + 1
        m = i
        if left < n and key[left] < key[m]:
            m = left
        if right < n and key[right] < key[m]:
            m = right
        if m == i:
            break
        key[m], key[i] = key[i], key[m]
        a[m], a[i] = a[i], a[m]
        b[m], b[i] = b[i], b[m]
        i = m
    return kv, av, bv, n


@njit(cache=True)
def _grow_novote(status, nb, n_nb, mlab, model):  # pragma: no cover - numba
    """Seeded region growing on the superpixel adjacency graph (Prim order by colour).

    Superpixels without votes take the surface (a copy of the model) of the measured
    superpixel reached through the chain of most similar mean colours; returns which were
    reached.
    """
    n = status.shape[0]
    cap = 1
    for lab in range(n):
        if status[lab] == _NOVOTE:
            cap += 2 * n_nb[lab]
    key = np.empty(cap, np.float64)
    ha = np.empty(cap, np.int64)
    hb = np.empty(cap, np.int64)
    hn = 0
    done = np.zeros(n, np.bool_)
    for lab in range(n):
        if status[lab] != _NOVOTE:
            continue
        for u in range(n_nb[lab]):
            o = nb[lab, u]
            if status[o] == _OK and hn < cap:
                hn = _heap_push(key, ha, hb, hn, lab_dist2(mlab, lab, o), lab, o)
    while hn > 0:
        _, lab, src, hn = _heap_pop(key, ha, hb, hn)
        if done[lab]:
            continue
        done[lab] = True
        for c in range(7):
            model[lab, c] = model[src, c]
        for u in range(n_nb[lab]):
            o = nb[lab, u]
            if status[o] == _NOVOTE and not done[o] and hn < cap:
                hn = _heap_push(key, ha, hb, hn, lab_dist2(mlab, o, lab), o, src)
    return done


@njit(cache=True, parallel=True)
def _split_bimodal(labels, pbox, count, which, nb, n_nb, status, model, share2, m2, mlab, lab_img,
                   xl, yl, spatial, vote, ix, iy, sxp, syp, k_sigma, ws, sxf, syf, out,
                   conf, with_conf):  # pragma: no cover - numba
    """Two-means split of bimodal superpixels (L*a*b* + position), seeded by the ToF modes.

    ``labels`` and the geometry arrays are at the work resolution (1/``ws``); the output is
    written for every full-resolution pixel of a work pixel (``sxf``/``syf``: full-res sample
    coordinates)."""
    H, W = out.shape
    for f in prange(which.shape[0]):
        lab = which[f]
        npx = count[lab]
        ma = model[lab, 0]
        mb = m2[lab]
        ta = noise_tolerance(ma, k_sigma, _MIN_TOL)
        tb = noise_tolerance(mb, k_sigma, _MIN_TOL)
        cls = np.empty(npx, np.int8)
        feat = np.empty((npx, 5), np.float64)
        pos = np.empty((npx, 2), np.int64)
        q = 0
        for y in range(pbox[lab, 0], pbox[lab, 1] + 1):
            for x in range(pbox[lab, 2], pbox[lab, 3] + 1):
                if labels[y, x] != lab:
                    continue
                feat[q, 0] = lab_img[yl[y], xl[x], 0]
                feat[q, 1] = lab_img[yl[y], xl[x], 1]
                feat[q, 2] = lab_img[yl[y], xl[x], 2]
                feat[q, 3] = x + 0.5
                feat[q, 4] = y + 0.5
                pos[q, 0] = y
                pos[q, 1] = x
                v = vote[iy[y], ix[x]]
                if v == v and abs(v - ma) <= ta:
                    cls[q] = 0
                elif v == v and abs(v - mb) <= tb:
                    cls[q] = 1
                else:
                    cls[q] = -1
                q += 1
        mu = np.zeros((2, 5), np.float64)
        for it in range(4):
            cnt = np.zeros(2, np.float64)
            mu[:, :] = 0.0
            for q in range(npx):
                c = cls[q]
                if c >= 0:
                    cnt[c] += 1.0
                    for d in range(5):
                        mu[c, d] += feat[q, d]
            if cnt[0] == 0.0 or cnt[1] == 0.0:
                break
            for c in range(2):
                for d in range(5):
                    mu[c, d] /= cnt[c]
            for q in range(npx):
                best = 0
                best_d = np.inf
                for c in range(2):
                    dc = 0.0
                    for d in range(3):
                        e = feat[q, d] - mu[c, d]
                        dc += e * e
                    for d in range(3, 5):
                        e = feat[q, d] - mu[c, d]
                        dc += spatial * e * e
                    if dc < best_d:
                        best_d = dc
                        best = c
                cls[q] = best
        # the surface of mode B: the neighbour surface that matches it, nearest in colour
        src_b = -1
        best_d = np.inf
        sx = sxp[min(int(mu[1, 3]), sxp.shape[0] - 1)]
        sy = syp[min(int(mu[1, 4]), syp.shape[0] - 1)]
        for u in range(n_nb[lab]):
            o = nb[lab, u]
            if status[o] != _OK:
                continue
            if abs(_eval(model, o, sx, sy) - mb) > tb:
                continue
            d = 0.0
            for c in range(3):
                e = mlab[o, c] - mu[1, c]
                d += e * e
            if d < best_d:
                best_d = d
                src_b = o
        if src_b < 0:
            continue  # no neighbour carries the second mode's surface: keep the main mode
        for q in range(npx):
            if cls[q] == 1:
                for yy in range(pos[q, 0] * ws, min(H, pos[q, 0] * ws + ws)):
                    for xx in range(pos[q, 1] * ws, min(W, pos[q, 1] * ws + ws)):
                        out[yy, xx] = _eval(model, src_b, sxf[xx], syf[yy])
                        if with_conf:
                            conf[yy, xx] = share2[lab]


@njit(cache=True, parallel=True)
def _base_votes(valid_s, vote_s, i0, j0, h, w):  # pragma: no cover - numba
    """Base pixels whose 2x2 bracketing samples are all valid (and all voting)."""
    H = i0.shape[0]
    W = j0.shape[0]
    ok_all = np.empty((H, W), np.bool_)
    ok_vote = np.empty((H, W), np.bool_)
    for y in prange(H):
        a = min(max(i0[y], 0), h - 1)
        b = min(max(i0[y] + 1, 0), h - 1)
        for x in range(W):
            c = min(max(j0[x], 0), w - 1)
            d = min(max(j0[x] + 1, 0), w - 1)
            ok_all[y, x] = valid_s[a, c] and valid_s[a, d] and valid_s[b, c] and valid_s[b, d]
            ok_vote[y, x] = vote_s[a, c] and vote_s[a, d] and vote_s[b, c] and vote_s[b, d]
    return ok_all, ok_vote


@njit(cache=True)
def _interior(z, k_sigma, c):  # pragma: no cover - numba
    """Valid samples whose second differences along all four axes stay within ``c`` tolerances.

    Samples next to a depth jump (the jump shows in the second difference across it) do not
    support a neighbour's plane; samples on slanted or gently curved surfaces do.
    """
    h, w = z.shape
    out = np.zeros((h, w), np.bool_)
    for i in range(h):
        for j in range(w):
            zc = z[i, j]
            if zc != zc:
                continue
            t = c * noise_tolerance(zc, k_sigma, _MIN_TOL)
            ok = True
            for ax in range(4):
                di, dj = axis_offset(ax)
                a1, b1, a2, b2 = i - di, j - dj, i + di, j + dj
                if a1 < 0 or a1 >= h or b1 < 0 or b1 >= w or a2 < 0 or a2 >= h or b2 < 0 or b2 >= w:
                    continue
                za = z[a1, b1]
                zb = z[a2, b2]
                if za != za or zb != zb:
                    continue
                if abs(za - 2.0 * zc + zb) > t:
                    ok = False
                    break
            out[i, j] = ok
    return out


# --------------------------------------------------------------------------------------
# the public method


def _choice(name, value, options):
    if not isinstance(value, str) or value not in options:
        raise ParameterError(f"{name}: expected one of {', '.join(map(repr, options))}, found {value!r}")
    return value


def _bool(name, value):
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(f"{name}: expected True or False, found {value!r}")
    return bool(value)


def _segment(rgb, segmentation, n, compactness, seed, scale, iterations, connected=True):
    """Segment ``rgb`` at 1/scale resolution; returns the labels and the L*a*b* at that resolution."""
    from depthkey.superpixels import SUPERPIXEL_METHODS, segment

    if not isinstance(segmentation, str) or segmentation.lower() not in SUPERPIXEL_METHODS:
        raise ParameterError(
            f"segmentation: expected one of {', '.join(map(repr, SUPERPIXEL_METHODS))}, found {segmentation!r}"
        )
    name = segmentation.lower()
    H, W = rgb.shape[:2]
    small, lab = fast_lab(rgb, scale=scale, with_small=name != "slic")  # SLIC reads the L*a*b* only
    n = max(1, min(int(n), lab.shape[0] * lab.shape[1]))
    if name == "slic":  # straight to the kernel: fast_lab made the L*a*b* of a checked, finite frame
        from depthkey.superpixels._common import validate_positive
        from depthkey.superpixels.slic import DEFAULTS, slic_lab

        m = DEFAULTS["compactness"] if compactness is None else validate_positive(compactness, "compactness", "slic")
        iters = DEFAULTS["max_num_iter"] if iterations is None else iterations
        lab_small = slic_lab(lab, n, m, iters, DEFAULTS["min_size_factor"], connected, check_finite=False)
        return lab_small, lab
    extra = {}
    if iterations is not None and name in ("crs", "seeds"):
        extra["iterations"] = iterations
    lab_small = segment(small, method=name, n_segments=n, compactness=compactness, seed=seed, lab=lab, **extra)
    return np.ascontiguousarray(lab_small, dtype=np.int32), lab


@own_chunking
def superpixel(
    rgb,
    depth,
    *,
    segmentation: str = "slic",
    n_segments: int | None = None,
    compactness: float | None = None,
    bins: int = 256,
    labels: np.ndarray | None = None,
    seed: int = 0,
    hole_radius: int = HOLE_RADIUS,
    surface: str = "graph",
    votes: str = "native",
    reject_flying: bool = True,
    ambiguous: str = "auto",
    neighbours: float = 0.5,
    confidence: np.ndarray | None = None,
    min_confidence: float = 0.5,
    tolerance: float = 2.5,
    sigma_rel: float | None = None,
    support: int | None = None,
    ring_weight: float = 0.5,
    tukey: float = 1.0,
    ambiguous_share: float = 0.3,
    colour_sigma: float = 8.0,
    spatial: float = 5.0,
    graph_tolerance: float = 2.0,
    graph_iterations: int = 2,
    graph_colour: bool = True,
    refine_edges: int | None = None,
    thin: bool | None = None,
    snap: bool = True,
    coverage: bool | None = None,
    gaps: bool = True,
    edge_alpha: float | None = EDGE_ALPHA,
    preview: bool = False,
    scale: int | None = None,
    connected: bool | None = None,
    iterations: int | None = None,
    return_labels: bool = False,
    return_confidence: bool = False,
):
    """Upscale registered ToF depth with the superpixel ML estimate of Hach et al. (2016).

    The defaults are the extended method (module notes); ``**PAPER`` (``surface="constant",
    votes="base", reject_flying=False, ambiguous="off", neighbours=0, refine_edges=0, thin=False,
    snap=False, coverage=False, gaps=False, edge_alpha=None``) is the plain method of the paper.

    Parameters
    ----------
    rgb : (H, W, 3) float32
        Scene-linear Rec.709 RGB, segmented into superpixels (in CIE L*a*b*).
    depth : (h, w) float32
        Registered ToF depth in metres on the aligned grid, NaN = invalid.
    segmentation : str
        A name of :data:`depthkey.superpixels.SUPERPIXEL_METHODS` (default ``slic``).
    n_segments : int, optional
        Number of superpixels; default one per ToF sample (``h * w``).
    compactness : float, optional
        Passed to the segmentation (method default when None).
    bins : int
        Histogram bins over the valid depth range, 2..65536 (Hach et al.: 64-1024). Default 256.
    labels : (H, W) int, optional
        A ready segmentation, labels 0..n-1 (skips ``segmentation``).
    seed : int
        Seed of the segmentation and of the depth facets.
    hole_radius : int
        See :func:`depthkey.upscale.interp.nearest`: the output is NaN over samples farther
        than this from every valid sample.
    surface : {"graph", "plane", "constant"}
        Surface model per superpixel (module notes). Default ``graph``.
    votes : {"native", "nearest", "base"}
        Vote with the native ToF samples (tent or nearest-neighbour footprint weights) or the
        bicubic base (the paper). Default ``native``.
    reject_flying : bool
        Keep flying ToF samples out of the vote (:func:`depthkey.facets.flying_pixels`).
        Default True.
    ambiguous : {"auto", "grow", "split", "off"}
        Give superpixels without votes their most similar neighbour's surface (``grow``), and
        also split bimodal ones (``split``), or neither (``off``); ``auto`` is ``split`` for
        superpixels of at least ``SPLIT_FOOTPRINTS`` ToF pixels on average, else ``grow``
        (module notes). Default ``auto``.
    neighbours : float
        Weight of the adjacent superpixels' modes in the vote (times the colour similarity);
        0 = own votes only (the paper). Default 0.5.
    confidence : (h, w) float array, optional
        ToF confidence in [0, 1] on the depth grid (the plate's ``confidence``): with
        ``reject_flying``, samples below ``min_confidence`` between two surfaces are flying.
    min_confidence : float
        See ``confidence``. Default 0.5.
    tolerance : float
        Noise tolerance of a mode, in noise stds (``sigma_rel * z``), at least 2 mm. Default 2.5.
    sigma_rel : float, optional
        The ToF's relative depth noise (std ``sigma_rel * z``) the tolerances are set from;
        default: estimated from ``depth`` (:func:`depthkey.facets.estimate_noise`). Give the
        sensor's single-frame noise when ``depth`` was averaged over frames
        (:mod:`depthkey.temporal`): the averaged votes scatter less, but the tolerances also
        absorb what is not noise (curvature within a superpixel's votes, mixing), and tightened
        to the averaged noise they split curved surfaces into pieces.
    support : int, optional
        Dilation in samples of a superpixel's sample bounding box whose smooth samples
        support its plane (native votes, ``surface="plane"``). Default 2 (0 with ``preview``).
    ring_weight : float
        Weight of a support sample outside the superpixel, in footprints (an own sample
        weighs its overlap in pixels). Default 0.5.
    tukey : float
        Cut-off of the plane fit's biweight in tolerances (0 = hard inliers). Default 1.
    ambiguous_share : float
        A second mode holding at least this share of the votes makes a superpixel bimodal.
        Default 0.3.
    colour_sigma : float
        Width of the colour similarity of ``neighbours`` and of ``graph_colour``, L*a*b* units.
        Default 8.
    spatial : float
        Weight of position against colour in the split of bimodal superpixels, L*a*b* units
        per grid interval ``S = sqrt(H W / n)``. Default 5.
    graph_tolerance : float
        ``surface="graph"``: neighbours within this many noise stds (``sigma_rel * z``, at least
        2 mm) are on the same surface. Default 2.
    graph_iterations : int
        ``surface="graph"``: smoothing steps of the modes before the planes (0-100). Default 2.
    graph_colour : bool
        ``surface="graph"``: weigh each same-surface neighbour by its colour similarity too
        (``exp(-dLab^2 / (2 colour_sigma^2))``, in full from half ``graph_tolerance`` of depth
        difference on, less nearer), so that a surface a few noise stds behind another, in a
        colour of its own, is not smoothed into it. Default True.
    refine_edges : int, optional
        Passes of the pixel-level edge refinement (module notes), 0 = off, at most 8. Default
        2, and 0 with ``preview`` or ``scale > 1`` (it needs ``scale=1``).
    thin : bool, optional
        De-bias the surfaces behind structures thinner than a ToF pixel (hair, wires; module
        notes, :mod:`depthkey.upscale._thin`). Default True, and False with ``preview`` or
        ``scale > 1`` (it needs ``scale=1``).
    snap : bool
        In-between superpixels with a clear colour match on one side take that side's depth
        (module notes, :mod:`depthkey.upscale._snap`). Default True (off in :data:`PAPER`).
    coverage : bool, optional
        Pixels of mixed footprints change sides where the painted share of the nearer surface
        disagrees with the flying sample's reading and the colour says which pixels (module
        notes, :mod:`depthkey.upscale._coverage`). Default True, and False with ``preview``
        (off in :data:`PAPER`).
    gaps : bool
        Footprints whose sample reads farther than they are painted, beyond the noise, open a
        gap onto the surface behind, where the colour says which pixels (module notes,
        :mod:`depthkey.upscale._gaps`). Default True (off in :data:`PAPER`).
    edge_alpha : float or None
        A pixel on the near side of a depth edge whose share of the near side's colour is
        below this (0 < edge_alpha <= 1) takes the farther neighbour's depth (module notes,
        :mod:`depthkey.upscale._alpha`). Default 0.5; None switches it off (as :data:`PAPER`).
    preview : bool
        Fast setting: :data:`PREVIEW` (segmentation at half resolution, one SLIC iteration
        without the connectivity step, no support ring, no edge refinement, no thin-structure
        correction, no coverage check), unless ``scale`` / ``iterations`` / ``support`` /
        ``connected`` / ``refine_edges`` / ``thin`` / ``coverage`` are given.
    scale : int, optional
        Segment at ``1 / scale`` resolution (1 to 8); default 1 (2 with ``preview``).
    connected : bool, optional
        SLIC: run its connectivity step, so that every superpixel is one 4-connected region
        (``enforce_connectivity``; ``refine_edges`` then moves pixels at depth edges); default
        True (False with ``preview``, about 4 ms less at 1080p for the same quality). The other
        engines always return connected superpixels.
    iterations : int, optional
        Iterations of the segmentation (SLIC ``max_num_iter``, CRS / SEEDS ``iterations``);
        default :data:`ITERATIONS` (SLIC: 4), else the engine's (1 with ``preview``).
    return_labels : bool
        Also return the superpixel labels.
    return_confidence : bool
        Also return the per-pixel confidence (module notes).

    Returns
    -------
    depth : (H, W) float32
        Depth in metres; NaN only over regions without data (``hole_radius``).
    labels : (H, W) int32
        Only with ``return_labels``.
    confidence : (H, W) float32 in [0, 1]
        Only with ``return_confidence`` (after ``labels`` when both are requested).

    Raises
    ------
    ParameterError
        Bad input or a parameter out of range.

    References
    ----------
    T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
    Superpixels", IS&T Electronic Imaging 2016, section "Approach", Fig. 4 (histogram mode per
    superpixel). D. Morris, S. Imran, J. Chen, D. M. Kramer, "Growing Depth Image Superpixels
    for Foliage Modeling", CRV 2016, section IV (depth facets: flying-sample detection, plane
    seeds). R. Achanta et al., "SLIC Superpixels", TPAMI 34(11), 2012, Eq. 3 (the colour +
    position distance of the split).
    """
    from depthkey.facets import estimate_noise, facet_superpixels, flying_pixels

    # rgb's finiteness: checked by fast_lab on its way through the frame, or below
    rgb, depth = check_inputs(rgb, depth, finite_rgb=False)
    bins = int(check_number("bins", bins, low=2, high=65536, integer=True))
    hole_radius = int(check_number("hole_radius", hole_radius, low=0, integer=True))
    surface = _choice("surface", surface, SURFACES)
    votes = _choice("votes", votes, VOTES)
    ambiguous = _choice("ambiguous", ambiguous, AMBIGUOUS)
    reject_flying = _bool("reject_flying", reject_flying)
    preview = _bool("preview", preview)
    return_labels = _bool("return_labels", return_labels)
    return_confidence = _bool("return_confidence", return_confidence)
    neighbours = check_number("neighbours", neighbours, low=0)
    tolerance = check_number("tolerance", tolerance, low=0, low_open=True)
    if sigma_rel is not None:
        sigma_rel = check_number("sigma_rel", sigma_rel, low=0, low_open=True)
    if support is None:
        support = PREVIEW["support"] if preview else 2
    support = int(check_number("support", support, low=0, high=16, integer=True))
    ring_weight = check_number("ring_weight", ring_weight, low=0)
    tukey = check_number("tukey", tukey, low=0)
    ambiguous_share = check_number("ambiguous_share", ambiguous_share, low=0, high=1, low_open=True)
    colour_sigma = check_number("colour_sigma", colour_sigma, low=0, low_open=True)
    spatial = check_number("spatial", spatial, low=0)
    graph_tolerance = check_number("graph_tolerance", graph_tolerance, low=0, low_open=True)
    graph_iterations = int(check_number("graph_iterations", graph_iterations, low=0, high=100, integer=True))
    min_confidence = check_number("min_confidence", min_confidence, low=0, high=1)
    if scale is None:
        scale = PREVIEW["scale"] if preview else 1
    scale = int(check_number("scale", scale, low=1, high=8, integer=True))
    if connected is None:
        connected = PREVIEW["connected"] if preview else True
    if refine_edges is None:  # the refinement needs the full-resolution label map
        refine_edges = PREVIEW["refine_edges"] if preview else (0 if scale > 1 else 2)
    refine_edges = int(check_number("refine_edges", refine_edges, low=0, high=8, integer=True))
    if refine_edges and scale > 1:
        raise ParameterError(f"refine_edges: the pixel-level edge refinement needs scale=1, found scale={scale} "
                             "(set refine_edges=0)")
    if thin is None:
        thin = PREVIEW["thin"] if preview else scale == 1
    thin = _bool("thin", thin)
    snap = _bool("snap", snap)
    if coverage is None:
        coverage = PREVIEW["coverage"] if preview else True
    coverage = _bool("coverage", coverage)
    gaps = _bool("gaps", gaps)
    graph_colour = _bool("graph_colour", graph_colour)
    if edge_alpha is not None:
        edge_alpha = check_number("edge_alpha", edge_alpha, low=0, high=1, low_open=True)
    if thin and scale > 1:
        raise ParameterError(f"thin: the thin-structure correction needs scale=1, found scale={scale} (set thin=False)")
    connected = _bool("connected", connected)
    if iterations is None and preview:
        iterations = PREVIEW["iterations"]
    elif iterations is None and labels is None:
        iterations = ITERATIONS.get(segmentation)
    if iterations is not None:
        iterations = int(check_number("iterations", iterations, low=1, integer=True))
    H, W = rgb.shape[:2]
    h, w = depth.shape
    if confidence is not None and reject_flying:
        confidence = np.asarray(confidence)
        if confidence.shape != (h, w):
            raise ParameterError(f"confidence: expected shape {(h, w)} (same as depth), found {confidence.shape}")

    keep_heap(pad_for(H * W))  # the frame's temporaries stay mapped for the next frame (depthkey._alloc)
    given_labels = labels is not None
    # ---- segmentation (or the caller's labels); the superpixel statistics are computed at
    # the segmentation's resolution (1/ws: every work pixel stands for ws x ws pixels)
    lab_img, ws = None, 1
    if labels is None:
        n = int(check_number("n_segments", n_segments, low=1, integer=True)) if n_segments is not None else h * w
        labels, lab_img = _segment(rgb, segmentation, n, compactness, seed, scale, iterations, connected)
        ws = scale
        if votes == "base" and ws > 1:  # base votes are per output pixel
            labels, ws = _upsample_labels(labels, ws, H, W), 1
            lab_img = np.ascontiguousarray(np.repeat(np.repeat(lab_img, scale, 0), scale, 1)[:H, :W])
    else:
        labels = np.asarray(labels)
        if labels.shape != (H, W):
            raise ParameterError(f"labels must have shape {(H, W)}, found {labels.shape}")
        if not np.issubdtype(labels.dtype, np.integer):
            raise ParameterError(f"labels: expected an integer array, found dtype {labels.dtype}")
        if labels.min() < 0:
            raise ParameterError("labels must be 0..n-1, found negative labels")
        if int(labels.max()) >= 4 * labels.size:
            labels = np.unique(labels, return_inverse=True)[1].reshape(H, W)
        labels = np.ascontiguousarray(labels, dtype=np.int32)
    n = int(labels.max()) + 1
    if ambiguous == "auto":
        ambiguous = "split" if h * w >= SPLIT_FOOTPRINTS * n else "grow"
    need_colour = (neighbours > 0 or ambiguous != "off" or refine_edges > 0 or thin or snap or coverage or gaps
                   or (surface == "graph" and graph_colour))
    need_adj = need_colour or surface == "graph"
    if need_colour and lab_img is None:
        _, lab_img = fast_lab(rgb)
    if lab_img is None:  # the caller's labels, no colour needed: rgb not read yet
        if not all_finite(rgb):
            raise rgb_not_finite(rgb)
        lab_img = np.zeros(labels.shape + (3,), np.float32)
    Hw, Ww = labels.shape
    xl = np.arange(Ww)
    yl = np.arange(Hw)

    # ---- the low-resolution domain: validity, noise, facets, flying samples
    filled, valid, far = fill_invalid(depth, hole_radius)
    if sigma_rel is None:
        sigma_rel = estimate_noise(depth)
    k_sigma = tolerance * sigma_rel
    native = votes != "base"
    facets = None
    flying = np.zeros((h, w), bool)
    fparams = dict(sigma_rel=sigma_rel, threshold_sigmas=tolerance, n_seeds=2, seed=seed)
    if reject_flying and surface == "plane":  # the facets seed the planes' slopes
        flying, facets = flying_pixels(depth, confidence=confidence, min_confidence=min_confidence,
                                       return_facets=True, **fparams)
    elif reject_flying:
        flying = flying_pixels(depth, confidence=confidence, min_confidence=min_confidence, **fparams)
    elif surface == "plane" and native:
        facets = facet_superpixels(depth, **fparams)
    allv = np.where(valid, depth, np.nan).astype(np.float32)
    vote = np.where(valid & ~flying, depth, np.nan).astype(np.float32)
    lo, hi = float(np.nanmin(allv)), float(np.nanmax(allv))
    ring_ok = _interior(vote, k_sigma, _RING_SMOOTH)

    # ---- geometry: sample coordinates of every output pixel (centres at +0.5) and of every
    # work pixel (the centre of its ws x ws block)
    sxf = (np.arange(W, dtype=np.float64) + 0.5) * (w / W) - 0.5
    syf = (np.arange(H, dtype=np.float64) + 0.5) * (h / H) - 0.5
    cxw = np.minimum(np.arange(Ww) * ws + 0.5 * ws, W - 0.5)  # continuous centre, pixels
    cyw = np.minimum(np.arange(Hw) * ws + 0.5 * ws, H - 0.5)
    sxp = cxw * (w / W) - 0.5
    syp = cyw * (h / H) - 0.5
    j0 = np.floor(sxp).astype(np.int64)
    i0 = np.floor(syp).astype(np.int64)
    tx, ty = sxp - j0, syp - i0
    ix = np.clip(np.floor(cxw * (w / W)), 0, w - 1).astype(np.int64)
    iy = np.clip(np.floor(cyw * (h / H)), 0, h - 1).astype(np.int64)
    xw = np.minimum(np.arange(W) // ws, Ww - 1)
    yw = np.minimum(np.arange(H) // ws, Hw - 1)

    if votes == "base":
        base = resample(filled, (H, W), "cubic")
        base_all, base_vote = _base_votes(valid, valid & ~flying, i0, j0, h, w)
        # the cubic kernel overshoots at edges: values beyond the measured range are no data
        base_all &= (base >= lo) & (base <= hi)
        base_vote &= base_all
    else:
        base = np.zeros((1, 1), np.float32)
        base_all = base_vote = np.zeros((1, 1), bool)

    # ---- the ensembles and the estimate per superpixel
    l8 = np.zeros((H, W) if thin else (1, 1), np.uint8)  # thin needs scale=1: the work raster is the output's
    count, cen, pbox, mlab, nb, n_nb, runs = _raster_stats(
        labels, n, lab_img, xl, yl, need_colour, need_adj, _NB_CAP if need_adj else 1, 2, l8)
    mode = {"base": 0, "nearest": 1, "native": 2}[votes]
    e_start, e_val, e_wgt, e_x, e_y, e_smp, w_all, w_vote, sbox = _ensembles(
        runs, Ww, count, pbox, ix, iy, j0, tx, i0, ty, vote, allv, base, base_vote, base_all, mode)
    own_mode = _own_modes(e_start, e_val, e_wgt, w_vote, bins, lo, hi, 64) if neighbours > 0 else np.zeros(1)
    n_own = np.diff(e_start)
    max_entries = int(n_own.max()) + _NB_CAP + 1
    if surface == "plane":
        box = (sbox[:, 1] - sbox[:, 0] + 1 + 2 * support) * (sbox[:, 3] - sbox[:, 2] + 1 + 2 * support)
        max_entries += int(box.max())
    fac_lab = facets.labels if facets is not None else np.full((1, 1), -1, np.int32)
    fac_planes = facets.planes if facets is not None and len(facets.planes) else np.zeros((1, 3))
    ring_w = ring_weight * (Hw / h) * (Ww / w)  # a footprint, in work pixels
    refine = surface != "constant" or ambiguous == "split" or neighbours > 0
    model, status, share, share2, m2 = _estimate(
        e_start, e_val, e_wgt, e_x, e_y, e_smp, w_all, w_vote, sbox, own_mode, vote, filled,
        ring_ok, nb, n_nb, mlab, float(neighbours), 1.0 / (2.0 * colour_sigma**2), surface == "plane",
        support, ring_w, bins, lo, hi, k_sigma, refine, ambiguous == "split", ambiguous_share,
        fac_lab, fac_planes, facets is not None, tukey, max_entries, 64,
    )
    out = np.empty((H, W), np.float32)
    conf = np.empty((H, W) if return_confidence else (1, 1), np.float32)

    # ---- ambiguous superpixels
    if ambiguous != "off" and (status == _NOVOTE).any():
        reached = _grow_novote(status, nb, n_nb, mlab, model)
        share[reached] = 0.0
    if surface == "graph":
        model = _graph_model(model, cen, count, nb, n_nb, ws, W, H, w, h, k_sigma * graph_tolerance / tolerance,
                             graph_iterations, mlab if graph_colour else None, colour_sigma)
    if snap:
        z0 = _centre_depth(model, cen, count, ws, W, H, w, h)[2]
        sig = SNAP_SIGMAS_SMOOTH if surface == "graph" else SNAP_SIGMAS
        held = measured(z0, mlab, labels, (h, w), (nb, n_nb), sigma_rel, min_tol=_MIN_TOL, sigmas=sig, runs=runs)
        dz = snap_between(z0, mlab, (nb, n_nb), sigma_rel, held=held, min_tol=_MIN_TOL, sigmas=sig) - z0
        _move_surfaces(model, np.where(np.isfinite(dz), dz, 0.0))
    _paint(runs, ws, W, xw, yw, model, share, sxf, syf, out, conf, return_confidence)
    if ambiguous == "split" and (status == _BIMODAL).any():
        which = np.flatnonzero((status == _BIMODAL) & (count > 0)).astype(np.int64)
        spatial_w = spatial * spatial * n / (Hw * Ww)  # (spatial / S)^2, S = sqrt(H W / n)
        _split_bimodal(labels, pbox, count, which, nb, n_nb, status, model, share2, m2, mlab, lab_img,
                       xl, yl, spatial_w, vote, ix, iy, sxp, syp, k_sigma, ws, sxf, syf, out, conf,
                       return_confidence)

    if thin:
        shifts = thin_shifts(out, labels, l8, depth, sigma_rel, np.where(count > 0, model[:, 0], np.nan), count, pbox,
                             (nb, n_nb))
        _move_surfaces(model, shifts)  # the surfaces follow (the edge refinement evaluates them)

    moves = coverage or gaps or edge_alpha is not None  # the steps that move pixels to other superpixels
    if given_labels and (refine_edges or (moves and ws == 1)):  # the caller's array: never modified
        labels = labels.copy()
    if refine_edges:
        _refine_edges(labels, out, conf, return_confidence, lab_img, xl, yl, k_sigma, model, sxf, syf, refine_edges)
    # both passes start from the footprints' depth ranges: measured once unless the gaps move pixels
    ranges = footprint_ranges(out, (h, w)) if gaps and coverage else None
    if gaps and fill_gaps(out, depth, sigma_rel, lab_img, labels=labels if ws == 1 else None,
                          conf=conf if return_confidence else None, xw=xw, yw=yw, ranges=ranges):
        ranges = None
    if coverage:
        coverage_consistent(out, depth, sigma_rel, lab_img, labels=labels if ws == 1 else None,
                            conf=conf if return_confidence else None, xw=xw, yw=yw, ranges=ranges)

    if return_labels and ws > 1:
        labels, ws = _upsample_labels(labels, ws, H, W), 1
    if edge_alpha is not None:
        alpha_edges(out, rgb, k_sigma, threshold=edge_alpha, labels=labels if ws == 1 else None,
                    conf=conf if return_confidence else None, min_tol=_MIN_TOL)

    mask = far_mask_hr(far, (H, W))
    if mask is not None:
        out[mask] = np.nan
        if return_confidence:
            conf[mask] = 0.0
    res = [out]
    if return_labels:
        res.append(labels if ws == 1 else _upsample_labels(labels, ws, H, W))
    if return_confidence:
        res.append(conf)
    return res[0] if len(res) == 1 else tuple(res)
