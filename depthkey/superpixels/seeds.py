"""SEEDS superpixels (van den Bergh et al. 2012), wrapping OpenCV's implementation.

:func:`seeds` feeds ``cv2.ximgproc.createSuperpixelSEEDS`` the CIE L*a*b* image as
float32 in [0, 1] (OpenCV bins float input as ``min(int(v * bins), bins - 1)``, i.e. it
assumes [0, 1], and a negative value would index outside the histogram): L* / 100 and
(a*, b* + 128) / 256, clipped, the same fixed mapping as OpenCV's own 8-bit L*a*b*. The
number of superpixels asked of OpenCV is chosen so that the grid OpenCV derives from it
(``SuperpixelSEEDSImpl::initialize``) has about ``n_segments`` cells. The labels are then
passed, in place, through :func:`~depthkey.superpixels._common.connectivity_in_place`
(the step of ``enforce_connectivity``): SEEDS keeps its superpixels connected during the
block and pixel updates, but its final border-pixel pass does not check connectivity,
so an occasional stray fragment is split off and, when small, merged into its
neighbour; only the runs of those fragments are rewritten. The [0, 1] conversion runs
in parallel and checks ``lab`` for NaN/inf on the way; with validation and the
post-step it adds some 5-10 ms at 1080p to OpenCV's 200-400 ms (1-3 %).

OpenCV crashes (SIGSEGV) when an image is so small that its block hierarchy collapses
to a single level; such requests raise ParameterError instead.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from depthkey.errors import MissingDependencyError, ParameterError
from depthkey.superpixels._common import (
    connectivity_in_place,
    label_range,
    relabel_sequential,
    validate_image,
    validate_int,
    validate_n_segments,
    validate_fraction,
    validate_lab,
    validate_positive,
)

__all__ = ["seeds"]

_MAX_HISTOGRAM_BYTES = 2 << 30  # refuse parameter sets whose histograms exceed 2 GiB


def _lab_to_unit(lab):
    """L*a*b* -> float32 [0, 1]^3: L*/100, (a* + 128)/256, (b* + 128)/256, clipped
    (parallel over rows). Returns ``(unit, n_bad)``, ``n_bad`` the number of NaN/inf
    values found in ``lab`` on the way (the finiteness check of ``lab``, fused)."""
    h, w, _ = lab.shape
    out = np.empty(lab.shape, dtype=np.float32)
    bad = np.empty(h, dtype=np.int64)
    _lab_to_unit_kernel(lab, out, bad)
    return out, int(bad.sum())


@numba.njit(cache=True, parallel=True, fastmath={"reassoc"})
def _lab_to_unit_kernel(lab, out, bad):
    h, w, _ = lab.shape
    for y in numba.prange(h):
        row = lab[y]
        acc = np.float32(0.0)  # x * 0 is 0 for finite x, NaN for NaN / inf
        for x in range(w):
            v0 = row[x, 0]
            v1 = row[x, 1]
            v2 = row[x, 2]
            acc += (v0 + v1 + v2) * np.float32(0.0)
            v0 = v0 * np.float32(0.01)
            v1 = (v1 + np.float32(128.0)) * np.float32(1.0 / 256.0)
            v2 = (v2 + np.float32(128.0)) * np.float32(1.0 / 256.0)
            out[y, x, 0] = min(max(v0, np.float32(0.0)), np.float32(1.0))
            out[y, x, 1] = min(max(v1, np.float32(0.0)), np.float32(1.0))
            out[y, x, 2] = min(max(v2, np.float32(0.0)), np.float32(1.0))
        n = 0
        if acc != 0.0:  # NaN: count the culprits (rare, error path)
            for x in range(w):
                for c in range(3):
                    n += not np.isfinite(row[x, c])
        bad[y] = n


def _opencv_grid(n: int, w: int, h: int, num_levels: int):
    """Replicates ``SuperpixelSEEDSImpl::initialize``: (levels, block w, block h,
    [(labels_w, labels_h) per level]) or None when OpenCV's arithmetic degenerates."""
    n = max(n, 10)
    levels_req = max(num_levels, 2)
    f32 = np.float32
    nh = int(np.sqrt(f32(f32(n) * f32(h)) / f32(w)))
    nw = nh * w // h
    if nh < 1 or nw < 1:
        return None
    levels = levels_req + 1
    while True:
        levels -= 1
        if levels < 2:  # OpenCV reduces to one level on tiny images, then crashes (SEGV)
            return None
        wf = f32(f32(f32(w) / f32(nw)) / f32(1 << (levels - 1)))
        hf = f32(f32(f32(h) / f32(nh)) / f32(1 << (levels - 1)))
        if wf >= 1.0 and hf >= 1.0:
            break
    sw = int(math.ceil(wf))
    sh = int(math.ceil(hf))
    dims = [(w // sw, h // sh)]
    for _ in range(1, levels):
        dims.append((dims[-1][0] // 2, dims[-1][1] // 2))
    if dims[-1][0] < 1 or dims[-1][1] < 1:
        return None
    return levels, sw, sh, dims


@functools.lru_cache(maxsize=256)
def _opencv_request(n_segments: int, w: int, h: int, num_levels: int):
    """The ``num_superpixels`` to give OpenCV so that it makes about ``n_segments``.

    Returns ``(request, count)`` or None when no request gives a valid block grid.
    """
    best = None
    candidates = {n_segments}
    for f in np.geomspace(0.5, 4.0, 120):
        candidates.add(max(1, int(round(n_segments * f))))
    # small images: smaller requests may be the only valid ones (closest reachable count)
    for c in np.geomspace(10, max(11, 4 * n_segments), 40):
        candidates.add(int(round(c)))
    for c in sorted(candidates):
        g = _opencv_grid(c, w, h, num_levels)
        if g is None:
            continue
        count = g[3][-1][0] * g[3][-1][1]
        key = (abs(math.log(count / n_segments)), c)
        if best is None or key < best[0]:
            best = (key, c, count)
    return None if best is None else (best[1], best[2])


def _choose_levels(n_segments: int, w: int, h: int, num_levels):
    """(num_levels, request): the given level count, or for ``None`` the most levels
    (4, 3, then 2) whose reachable superpixel count is within 15 % of ``n_segments``
    (else the level count that comes closest)."""
    options = [num_levels] if num_levels is not None else [4, 3, 2]
    best = None
    for lv in options:
        r = _opencv_request(n_segments, w, h, lv)
        if r is None:
            continue
        err = abs(math.log(r[1] / n_segments))
        if num_levels is None and err <= math.log(1.15):
            return lv, r[0]
        if best is None or err < best[0]:
            best = (err, lv, r[0])
    if best is None:
        raise ParameterError(
            f"seeds: image of {w}x{h} pixels is too small for SEEDS' block hierarchy "
            f"(num_levels={num_levels}); it needs blocks of at least 2x2 pixels on two levels"
        )
    return best[1], best[2]


def _check_memory(request, w, h, num_levels, histogram_bins):
    levels, _, _, dims = _opencv_grid(request, w, h, num_levels)
    hist = histogram_bins ** 3
    hist_aligned = (hist + 3) & ~3
    n_bytes = sum(lw * lh for lw, lh in dims) * (hist_aligned + 1) * 4
    if n_bytes > _MAX_HISTOGRAM_BYTES:
        raise ParameterError(
            f"seeds: histogram_bins={histogram_bins} needs {n_bytes / 2**30:.1f} GiB of SEEDS "
            f"histograms at this size (limit {_MAX_HISTOGRAM_BYTES / 2**30:.0f} GiB); use "
            f"fewer bins or fewer num_levels"
        )


def _opencv_seeds(unit, request, *, num_levels, prior, histogram_bins, iterations,
                  double_step):
    """Raw OpenCV SEEDS labels (int32) of a float32 [0, 1] 3-channel image."""
    try:
        import cv2
        create = cv2.ximgproc.createSuperpixelSEEDS
    except (ImportError, AttributeError) as exc:  # pragma: no cover - env dependent
        raise MissingDependencyError(
            "seeds: method 'seeds' needs OpenCV's contrib modules "
            "(cv2.ximgproc, package opencv-contrib-python)"
        ) from exc
    h, w, c = unit.shape
    sp = create(w, h, c, int(request), int(num_levels), int(prior), int(histogram_bins),
                bool(double_step))
    sp.iterate(unit, int(iterations))
    return sp.getLabels()


def seeds(image, *, n_segments: int = 2000, compactness=None, num_levels=None,
          prior: int = 2, histogram_bins: int = 5, iterations: int = 4,
          double_step: bool = False, min_size_factor: float = 0.05, seed: int = 0,
          lab=None, tiles=None) -> np.ndarray:
    """SEEDS superpixels of a scene-linear RGB image (OpenCV ximgproc).

    Parameters
    ----------
    image : (H, W, 3) float ndarray
        Scene-linear Rec.709 RGB; float32 preferred. SEEDS' colour histograms are built
        in CIE L*a*b* computed from it. Not modified.
    n_segments : int, optional
        Approximate number of superpixels, ``1 <= n_segments <= H * W``. SEEDS works on a
        block grid of ``2^(num_levels - 1)``-fold nested blocks, so the count it can make
        is quantised; the closest reachable count is used.
    compactness : float, optional
        Accepted for the common :func:`~depthkey.superpixels.segment` interface and
        validated (> 0) if given, but SEEDS has no such weight: its shape regularity is
        ``prior`` (the smoothing term ``G(s)`` of Eq. 4).
    num_levels : int or None, optional
        Number of block levels (>= 2). SEEDS' block grid is nested ``2^(num_levels - 1)``
        fold, so the reachable superpixel counts are coarsely quantised (at 1920x1080
        with 4 levels: ..., 3600, 8040, 32400). ``None`` (default) takes the most levels,
        4, 3 or 2, whose closest count is within 15 % of ``n_segments``.
    prior : int, optional
        Shape smoothing prior, 0..5 (0 = off). Default 2.
    histogram_bins : int, optional
        Histogram bins per L*a*b* channel (2..32; the histogram has ``bins^3`` entries).
        Default 5.
    iterations : int, optional
        Pixel-level iterations (>= 0). Default 4, OpenCV's. OpenCV never block-updates
        the outermost blocks, so next to the frame edge only these iterations move a
        boundary (about a pixel each): raise it when edges near the border matter.
    double_step : bool, optional
        Run each block level twice (OpenCV's ``double_step``). Default False.
    min_size_factor : float, optional
        Connected fragments smaller than ``min_size_factor * H * W / n`` pixels are merged
        into a neighbour (``n`` = number of SEEDS superpixels), in [0, 1]. Default 0.05:
        only stray bits, SEEDS' own superpixels are never merged away in practice.
    seed : int, optional
        Accepted for the common interface; SEEDS is deterministic and does not use it.
    lab : (H, W, 3) float ndarray, optional
        ``depthkey.color.rgb_to_lab(image)``, if the caller already has it. Not modified.

    Returns
    -------
    labels : (H, W) int32 ndarray
        Labels ``0..n-1``; each label is one 4-connected region.

    Raises
    ------
    ParameterError
        Bad ``image`` / ``lab`` or an out-of-range parameter.
    MissingDependencyError
        If OpenCV's contrib module ``cv2.ximgproc`` is not available.

    Notes
    -----
    SEEDS maximises ``E(s) = H(s) + gamma G(s)`` (Eq. 4 of Hach et al. [1]_): colour
    histogram concentration within superpixels plus a label-smoothness term, by hill
    climbing from coarse blocks down to pixels [2]_. OpenCV's implementation is by Beat
    Kueng after van den Bergh's code [3]_.

    References
    ----------
    .. [1] T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
       Superpixels", Electronic Imaging 2016, Eq. 4.
    .. [2] M. van den Bergh, X. Boix, G. Roig, B. de Capitani, L. van Gool, "SEEDS:
       Superpixels Extracted via Energy-Driven Sampling", ECCV 2012.
    .. [3] OpenCV contrib, ``cv::ximgproc::SuperpixelSEEDS`` (modules/ximgproc/src/seeds.cpp).
    """
    where = "seeds"
    img = validate_image(image, where)
    h, w, _ = img.shape
    n_segments = validate_n_segments(n_segments, img.shape, where)
    if compactness is not None:
        validate_positive(compactness, "compactness", where)
    if num_levels is not None:
        num_levels = validate_int(num_levels, "num_levels", where, minimum=2)
    prior = validate_int(prior, "prior", where, minimum=0, maximum=5)
    histogram_bins = validate_int(histogram_bins, "histogram_bins", where, minimum=2,
                                  maximum=32)
    iterations = validate_int(iterations, "iterations", where, minimum=0)
    if not isinstance(double_step, (bool, np.bool_)):
        raise ParameterError(f"{where}: double_step must be a bool, got {double_step!r}")
    min_size_factor = validate_fraction(min_size_factor, "min_size_factor", where)
    validate_int(seed, "seed", where)
    if tiles is None:
        tiles = min(numba.get_num_threads(), 4) if (h >= 256 and n_segments >= 400) else 1
    tiles = validate_int(tiles, "tiles", where, minimum=1)
    tiles = min(tiles, max(1, h // 64))  # bands of at least 64 rows
    lab_img = validate_lab(lab, img, where, check_finite=False)  # finiteness: below, on the work arrays

    unit, n_bad = _lab_to_unit(lab_img)  # (finiteness of lab checked on the way)
    if n_bad:
        raise ParameterError(f"{where} (lab): image must be finite, found {n_bad} NaN/inf "
                             f"values")
    cuts = [round(k * h / tiles) for k in range(tiles + 1)]
    jobs = []
    for y0, y1 in zip(cuts[:-1], cuts[1:]):
        n_band = max(1, round(n_segments * (y1 - y0) / h))
        levels, request = _choose_levels(n_band, w, y1 - y0, num_levels)
        _check_memory(request, w, y1 - y0, levels, histogram_bins)
        jobs.append((y0, y1, levels, request))

    def run(job):
        y0, y1, levels, request = job
        return _opencv_seeds(np.ascontiguousarray(unit[y0:y1]), request, num_levels=levels, prior=prior,
                             histogram_bins=histogram_bins, iterations=iterations,
                             double_step=bool(double_step))

    if len(jobs) == 1:
        raw = np.asarray(run(jobs[0]))
        if not (raw.dtype == np.int32 and raw.flags.c_contiguous and raw.flags.writeable):
            raw = np.array(raw, dtype=np.int32, order="C")
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(len(jobs)) as pool:
            bands = list(pool.map(run, jobs))
        raw = np.empty((h, w), np.int32)
        offset = 0
        for (y0, y1, _, _), band in zip(jobs, bands):
            np.add(band, offset, out=raw[y0:y1])
            offset += int(band.max()) + 1
    lo, hi = label_range(raw)
    if lo < 0:  # not seen from OpenCV; keep the post-step's precondition anyway
        raw = relabel_sequential(raw)
        hi -= lo
    # connectivity post-step, in place: SEEDS' labels are almost all connected, so it
    # only rewrites the few runs of split-off fragments (no repaint of the whole map)
    n_raw = max(hi + 1, 1)
    connectivity_in_place(raw, int(float(min_size_factor) * h * w / n_raw),
                          np.empty((h, w, 0), np.float32))
    return raw
