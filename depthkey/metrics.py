"""Quality metrics: depth edges (NADEC, flying pixels), depth error, superpixel adherence.

Depth metrics
    :func:`nadec`              noise-aware depth edge classification (Hach et al. 2016, Eq. 6)
    :func:`rmse`, :func:`mad`  root-mean-square / mean absolute difference to a ground truth (metres)
    :func:`coverage`           share of valid ground-truth pixels for which a depth is given
    :func:`flying_pixel_rate`  share of pixels near ground-truth depth edges that float between surfaces
Ground truth from depth
    :func:`depth_edges`        boundary pixels of a ground-truth depth map (depth jumps)
    :func:`depth_segments`     connected regions of a depth map without jumps (int32 labels)
Superpixel metrics (label maps (H, W) int, ``-1`` = unassigned)
    :func:`label_boundaries`   boundary pixels of a label map
    :func:`boundary_recall`    Papon et al. 2013 section 5.2 / Morris et al. 2016 section V
    :func:`undersegmentation_error`            Papon et al. 2013, Eq. 5
    :func:`corrected_undersegmentation_error`  Morris et al. 2016, section V (after van den Bergh et al.)
    :func:`achievable_segmentation_accuracy`   Liu et al. 2011

Conventions shared by all functions
-----------------------------------
* Depth maps are (H, W) floating point, **metres**, NaN = invalid. Results that are lengths are metres.
* Every function returns a *fraction* (0..1), never a percentage; :class:`NadecResult` has a
  ``percent`` property for comparison with Hach et al., Table 1.
* Boundaries are "thick": a pixel is a boundary pixel when one of its 4-neighbours has a different
  label (or, for depth, when the depth jumps to one of its 4-neighbours); both sides of a
  discontinuity are marked. The same rule is used for superpixels and for ground truth, so a
  perfect segmentation has identical boundary maps.
* Superpixel label maps: any integer dtype; negative labels (``-1``) are *unassigned* pixels (e.g.
  pixels no depth facet claims, Morris et al. section IV-B). In UE, CUE and ASA every unassigned
  pixel counts as its own one-pixel superpixel (it can neither leak nor be merged, so it adds no
  error); in the boundary maps all negative labels form one region.
* Ground-truth segmentations: any integer dtype; the value ``background`` (default ``-1``) marks
  unlabelled / background pixels (Papon et al.: "N is the number of labeled ground truth pixels";
  Morris et al.: "the denominator intentionally excludes the background region").
* Inputs are never modified. Bad input raises :class:`depthkey.errors.ParameterError`.

All superpixel metrics are vectorised numpy (one ``np.bincount`` of a joint superpixel x segment
key); :func:`depth_segments` is a numba union-find. On a 1920x1080 map with 14,000 labels each
metric takes 0.03-0.16 s (2 shared cores; ``python -m depthkey.metrics`` prints the timings).
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
from scipy import ndimage
from numba import njit, prange

from .errors import ParameterError

__all__ = [
    "NadecResult",
    "nadec",
    "rmse",
    "mad",
    "coverage",
    "flying_pixel_rate",
    "depth_edges",
    "depth_segments",
    "label_boundaries",
    "boundary_recall",
    "undersegmentation_error",
    "corrected_undersegmentation_error",
    "achievable_segmentation_accuracy",
]

# Default margin (pixels) around the mask's bounding box for NADEC: two ToF pixels of a
# 160x90 sensor registered to 1920x1080 (12 px each), so the flying pixels a 12x upscale
# spreads into the remainder fall inside the patch.
NADEC_MARGIN = 24


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------

def _as_2d(name: str, value) -> np.ndarray:
    if value is None:
        raise ParameterError(f"{name}: expected an (H, W) array, found None")
    try:
        arr = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything numpy cannot wrap
        raise ParameterError(f"{name}: expected an (H, W) array, found {type(value).__name__}") from None
    if arr.ndim != 2:
        raise ParameterError(f"{name}: expected a 2-D (H, W) array, found shape {arr.shape}")
    if arr.size == 0:
        raise ParameterError(f"{name}: expected a non-empty (H, W) array, found shape {arr.shape}")
    return arr


def _depth_map(name: str, value) -> np.ndarray:
    arr = _as_2d(name, value)
    if arr.dtype.kind != "f":
        raise ParameterError(
            f"{name}: expected a floating-point (H, W) depth map in metres, found dtype {arr.dtype}"
        )
    return arr


def _label_map(name: str, value) -> np.ndarray:
    arr = _as_2d(name, value)
    if arr.dtype.kind not in "iu":
        raise ParameterError(f"{name}: expected an integer (H, W) label map, found dtype {arr.dtype}")
    return arr


def _bool_map(name: str, value) -> np.ndarray:
    """A boolean-like map (bool, or numbers that are all 0 or 1) as a new bool array."""
    arr = _as_2d(name, value)
    if arr.dtype.kind == "b":
        return arr.astype(bool, copy=True)
    if arr.dtype.kind not in "iuf":
        raise ParameterError(f"{name}: expected a boolean (H, W) mask, found dtype {arr.dtype}")
    ones = arr == 1
    if not np.all(ones | (arr == 0)):
        bad = arr[~(ones | (arr == 0))].ravel()[0]
        raise ParameterError(f"{name}: expected a boolean mask (values 0/1 only), found value {bad!r}")
    return ones


def _same_shape(name: str, arr: np.ndarray, ref_name: str, ref: np.ndarray) -> None:
    if arr.shape != ref.shape:
        raise ParameterError(f"{name}: expected shape {ref.shape} (same as {ref_name}), found {arr.shape}")


def _number(name: str, value, *, minimum: float = 0.0, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(float(value)):
        raise ParameterError(f"{name}: expected a finite real number, found {value!r}")
    value = float(value)
    if value < minimum or (strict and value == minimum):
        op = ">" if strict else ">="
        raise ParameterError(f"{name}: expected a number {op} {minimum:g}, found {value!r}")
    return value


def _integer(name: str, value, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ParameterError(f"{name}: expected an integer, found {value!r}")
    if int(value) < minimum:
        raise ParameterError(f"{name}: expected an integer >= {minimum}, found {value!r}")
    return int(value)


def _optional_mask(mask, ref: np.ndarray) -> np.ndarray | None:
    if mask is None:
        return None
    m = _bool_map("mask", mask)
    _same_shape("mask", m, "gt", ref)
    if not m.any():
        raise ParameterError("mask: expected at least one True pixel, found none")
    return m


# --------------------------------------------------------------------------------------------
# NADEC (Hach et al. 2016)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class NadecResult:
    """Result of :func:`nadec`.

    Attributes
    ----------
    nadec : float
        ``(fn + fp) / n`` -- a fraction (Hach et al. report it in %, see :attr:`percent`).
    fn : int
        False negatives: object pixels (mask == 1) whose depth lies outside the object's
        ``mu +- sigmas * sigma``.
    fp : int
        False positives: remainder pixels (mask == 0) whose depth lies outside the remainder's
        ``mu +- sigmas * sigma``.
    n : int
        Pixels in the evaluated patch of the mask (the normaliser N of Eq. 6).
    n_object, n_remainder : int
        Object / remainder pixels in the patch (``n_object + n_remainder == n``).
    n_invalid : int
        Pixels of ``depth`` in the patch that are not finite (counted as false, included in fn/fp).
    object_mu, object_sigma, remainder_mu, remainder_sigma : float
        Statistics of the bicubic ``base`` depth in the two areas (metres).
    patch : tuple of int
        ``(y0, y1, x0, x1)``, half-open, that was evaluated.
    """

    nadec: float
    fn: int
    fp: int
    n: int
    n_object: int
    n_remainder: int
    n_invalid: int
    object_mu: float
    object_sigma: float
    remainder_mu: float
    remainder_sigma: float
    patch: tuple[int, int, int, int]

    @property
    def percent(self) -> float:
        """NADEC in percent, the unit of Hach et al., Table 1."""
        return 100.0 * self.nadec

    def __float__(self) -> float:
        return float(self.nadec)


def _default_patch(mask: np.ndarray, margin: int) -> tuple[int, int, int, int]:
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (
        max(int(rows[0]) - margin, 0),
        min(int(rows[-1]) + 1 + margin, h),
        max(int(cols[0]) - margin, 0),
        min(int(cols[-1]) + 1 + margin, w),
    )


def _check_patch(patch, shape: tuple[int, int]) -> tuple[int, int, int, int]:
    try:
        vals = tuple(patch)
    except TypeError:
        raise ParameterError(f"patch: expected (y0, y1, x0, x1) integers, found {patch!r}") from None
    if len(vals) != 4 or not all(isinstance(v, Integral) and not isinstance(v, bool) for v in vals):
        raise ParameterError(f"patch: expected (y0, y1, x0, x1) integers, found {patch!r}")
    y0, y1, x0, x1 = (int(v) for v in vals)
    h, w = shape
    if not (0 <= y0 < y1 <= h and 0 <= x0 < x1 <= w):
        raise ParameterError(
            f"patch: expected 0 <= y0 < y1 <= {h} and 0 <= x0 < x1 <= {w}, found {(y0, y1, x0, x1)}"
        )
    return y0, y1, x0, x1


def nadec(depth, mask, base, *, patch=None, sigmas: float = 3.0, margin: int = NADEC_MARGIN,
          return_map: bool = False):
    """Noise-aware depth edge classification (NADEC) of a processed depth map.

    The rotoscoped ``mask`` splits the patch into the *object* (mask == 1) and the *remainder*
    (mask == 0). From the naive bicubic upscale ``base`` the mean ``mu`` and standard deviation
    ``sigma`` of each area are estimated separately. The processed ``depth`` is then cut with the
    mask, and in each area every depth value outside ``mu +- sigmas * sigma`` *of that area* is
    declared false: false negatives ``f_n`` in the object area (background depth inside the
    foreground), false positives ``f_p`` in the remainder (foreground depth bleeding into the
    background). Eq. 6::

        NADEC = (f_n + f_p) / N,

    with ``N`` the total number of pixels of the binary mask patch. 0 is best.

    Parameters
    ----------
    depth : (H, W) float array
        Processed (upscaled) depth, metres. Non-finite values lie in no interval and so count as
        false (they are reported in ``n_invalid`` too).
    mask : (H, W) bool-like array
        Rotoscoped object mask: bool, or numbers that are all 0 or 1. Both classes must be
        present inside the patch.
    base : (H, W) float array
        Bicubic naive upscale of the raw ToF depth, metres; must be finite inside the patch.
    patch : (y0, y1, x0, x1), optional
        Half-open pixel window evaluated (the paper's red test-patch boxes). Default: the
        bounding box of ``mask == 1`` grown by ``margin`` pixels on each side, clipped to the image.
    sigmas : float, optional
        Half-width of the inlier interval in standard deviations (the paper's 3).
    margin : int, optional
        Growth of the default patch, pixels (default 24: two ToF pixels at 160 -> 1920). Ignored
        when ``patch`` is given. NADEC is normalised by the patch area, so values are only
        comparable between methods evaluated on the same patch.
    return_map : bool, optional
        Also return the patch's map of false pixels.

    Returns
    -------
    NadecResult
        ``nadec`` (fraction), ``fn``, ``fp``, counts, the interval statistics and the patch.
        ``float(result)`` is the NADEC value.
    false : (y1 - y0, x1 - x0) bool array
        Only if ``return_map``: the pixels of the patch counted in ``fn`` or ``fp``.

    Raises
    ------
    ParameterError
        Shapes differ, wrong dtypes, a non-boolean mask, an empty mask, a patch without object
        or without remainder pixels, a bad patch, non-finite ``base`` inside the patch, or
        ``sigmas <= 0``.

    Notes
    -----
    Interpretations of Hach et al. (section "Ground Truth and Metrics for Real Data") made here:

    1. *Per-area intervals.* The text reads "masking and cutting the processed depth map. Depth
       values outside a range of mu +- 3 sigma of the respective area are declared as false." So
       each pixel is tested only against the interval of *its own* area: object pixels against the
       object interval (failures = ``f_n``), remainder pixels against the remainder interval
       (failures = ``f_p``). No pixel is classified "object" by comparing it with both intervals;
       in particular a flying pixel in the remainder that lies between the two surfaces (outside
       both intervals) is a false positive, and a value of the other surface that happens to fall
       inside the own area's interval (overlapping intervals) is not counted.
    2. *sigma* is the population standard deviation (ddof = 0) of ``base`` over all pixels of the
       area in the patch, including the interpolated flying pixels of the bicubic base (the paper
       uses the bicubic map as is). The interval is closed: ``|d - mu| <= sigmas * sigma``.
    3. *N* is "the total number of pixels in the binary mask", read as the area of the mask patch
       (object + remainder), not the number of object pixels.
    4. The result is a fraction; Table 1 lists percent (:attr:`NadecResult.percent`).

    References
    ----------
    T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using Superpixels",
    IS&T Electronic Imaging 2016, Eq. 6 and the preceding paragraph.
    """
    depth = _depth_map("depth", depth)
    base = _depth_map("base", base)
    _same_shape("base", base, "depth", depth)
    m_full = _bool_map("mask", mask)
    _same_shape("mask", m_full, "depth", depth)
    sigmas = _number("sigmas", sigmas, minimum=0.0, strict=True)
    if not isinstance(return_map, (bool, np.bool_)):
        raise ParameterError(f"return_map: expected a bool, found {return_map!r}")
    if patch is None:
        margin = _integer("margin", margin, minimum=0)
        if not m_full.any():
            raise ParameterError("mask: expected at least one object pixel (mask == 1), found none")
        patch = _default_patch(m_full, margin)
    else:
        patch = _check_patch(patch, depth.shape)
    y0, y1, x0, x1 = patch
    m = m_full[y0:y1, x0:x1]
    b = np.asarray(base[y0:y1, x0:x1], dtype=np.float64)
    d = np.asarray(depth[y0:y1, x0:x1], dtype=np.float64)

    n_obj = int(np.count_nonzero(m))
    n = int(m.size)
    n_rem = n - n_obj
    if n_obj == 0 or n_rem == 0:
        which = "object (mask == 1)" if n_obj == 0 else "remainder (mask == 0)"
        raise ParameterError(f"mask: expected object and remainder pixels in patch {patch}, found no {which} pixels")
    bad = int(np.count_nonzero(~np.isfinite(b)))
    if bad:
        raise ParameterError(f"base: expected finite depth inside patch {patch}, found {bad} non-finite pixels")

    bo, br = b[m], b[~m]
    mu_o, sd_o = float(bo.mean()), float(bo.std())
    mu_r, sd_r = float(br.mean()), float(br.std())
    with np.errstate(invalid="ignore"):
        ok_o = np.abs(d[m] - mu_o) <= sigmas * sd_o  # NaN -> False
        ok_r = np.abs(d[~m] - mu_r) <= sigmas * sd_r
    fn = n_obj - int(np.count_nonzero(ok_o))
    fp = n_rem - int(np.count_nonzero(ok_r))
    res = NadecResult(
        nadec=(fn + fp) / n,
        fn=fn,
        fp=fp,
        n=n,
        n_object=n_obj,
        n_remainder=n_rem,
        n_invalid=int(np.count_nonzero(~np.isfinite(d))),
        object_mu=mu_o,
        object_sigma=sd_o,
        remainder_mu=mu_r,
        remainder_sigma=sd_r,
        patch=(y0, y1, x0, x1),
    )
    if not return_map:
        return res
    false = np.zeros(m.shape, bool)
    false[m] = ~ok_o
    false[~m] = ~ok_r
    return res, false


# --------------------------------------------------------------------------------------------
# RMSE / MAD / coverage
# --------------------------------------------------------------------------------------------

def _pairs(depth, gt, mask):
    depth = _depth_map("depth", depth)
    gt = _depth_map("gt", gt)
    _same_shape("depth", depth, "gt", gt)
    m = _optional_mask(mask, gt)
    valid = np.isfinite(gt)
    if m is not None:
        valid &= m
    n_valid = int(np.count_nonzero(valid))
    if n_valid == 0:
        where = " inside mask" if m is not None else ""
        raise ParameterError(f"gt: expected at least one finite ground-truth pixel{where}, found none")
    both = valid & np.isfinite(depth)
    diff = depth[both].astype(np.float64) - gt[both].astype(np.float64)
    return diff, n_valid


def rmse(depth, gt, *, mask=None) -> float:
    """Root-mean-square depth error, metres.

    ``sqrt(mean((depth - gt)**2))`` over the pixels where ``gt`` is finite (and ``mask`` is True)
    *and* ``depth`` is finite. Missing depth (NaN where ``gt`` is valid) is not an error here; it
    is reported by :func:`coverage` -- report both.

    Parameters
    ----------
    depth, gt : (H, W) float arrays
        Estimated and ground-truth depth, metres, NaN = invalid.
    mask : (H, W) bool-like array, optional
        Restricts the evaluation (e.g. to a region of interest); must contain a True pixel.

    Returns
    -------
    float
        RMSE in metres; NaN when no pixel has both a valid ``gt`` and a finite ``depth``
        (then ``coverage`` is 0).

    Raises
    ------
    ParameterError
        Non-float maps, mismatched shapes, a non-boolean or empty mask, or no finite ``gt``.

    References
    ----------
    The Middlebury-style error used as a baseline by Hach et al. 2016 ("Experimental Evaluation").
    """
    diff, _ = _pairs(depth, gt, mask)
    if diff.size == 0:
        return float("nan")
    return float(np.sqrt(np.mean(diff * diff)))


def mad(depth, gt, *, mask=None) -> float:
    """Mean absolute depth difference (deviation from ground truth), metres.

    ``mean(|depth - gt|)`` over the same pixels as :func:`rmse` (finite ``gt``, inside ``mask``,
    finite ``depth``); missing depth is reported by :func:`coverage`.

    Parameters
    ----------
    depth, gt : (H, W) float arrays
        Estimated and ground-truth depth, metres, NaN = invalid.
    mask : (H, W) bool-like array, optional
        Restricts the evaluation; must contain a True pixel.

    Returns
    -------
    float
        MAD in metres; NaN when no pixel can be compared.

    Raises
    ------
    ParameterError
        As :func:`rmse`.

    References
    ----------
    Hach et al. 2016, "Experimental Evaluation" ("root-mean-square error or mean absolute deviation").
    """
    diff, _ = _pairs(depth, gt, mask)
    if diff.size == 0:
        return float("nan")
    return float(np.mean(np.abs(diff)))


def coverage(depth, gt, *, mask=None) -> float:
    """Share (0..1) of valid ground-truth pixels (inside ``mask``) at which ``depth`` is finite.

    Parameters
    ----------
    depth, gt : (H, W) float arrays
        Estimated and ground-truth depth, metres, NaN = invalid.
    mask : (H, W) bool-like array, optional
        Restricts the evaluation; must contain a True pixel.

    Returns
    -------
    float
        1.0 when every valid ``gt`` pixel has a depth.

    Raises
    ------
    ParameterError
        As :func:`rmse`.
    """
    diff, n_valid = _pairs(depth, gt, mask)
    return diff.size / n_valid


# --------------------------------------------------------------------------------------------
# depth edges / segments from a ground-truth depth map
# --------------------------------------------------------------------------------------------

def _jumps(gt: np.ndarray, threshold: float, min_jump: float):
    """Horizontal (H, W-1) and vertical (H-1, W) jump flags between 4-neighbours."""
    g = gt.astype(np.float64, copy=False)

    def jump(a, b):
        with np.errstate(invalid="ignore"):
            lim = np.maximum(threshold * np.minimum(a, b), min_jump)
            return np.abs(a - b) > lim  # False where either side is NaN

    return jump(g[:, :-1], g[:, 1:]), jump(g[:-1, :], g[1:, :])


def _edge_params(threshold, min_jump, name="threshold"):
    threshold = _number(name, threshold, minimum=0.0)
    min_jump = _number("min_jump", min_jump, minimum=0.0)
    if threshold == 0.0 and min_jump == 0.0:
        raise ParameterError(f"{name}: expected {name} > 0 or min_jump > 0, found both 0")
    return threshold, min_jump


def depth_edges(gt_depth, *, threshold: float = 0.05, min_jump: float = 0.0) -> np.ndarray:
    """Boundary pixels of a ground-truth depth map: both pixels of every depth jump.

    Two 4-neighbours ``a``, ``b`` (both finite) are separated by a jump when
    ``|a - b| > max(threshold * min(a, b), min_jump)``: a jump relative to the nearer depth, with
    an optional absolute floor in metres. Both pixels are marked, matching the thick boundaries of
    :func:`label_boundaries`.

    Parameters
    ----------
    gt_depth : (H, W) float array
        Ground-truth depth, metres (e.g. Middlebury disparity converted to depth), NaN = invalid.
        No jump is detected across an invalid pixel.
    threshold : float, optional
        Relative jump (default 0.05 = 5 % of the nearer depth).
    min_jump : float, optional
        Absolute minimum jump, metres (default 0).

    Returns
    -------
    (H, W) bool array

    Raises
    ------
    ParameterError
        A non-float or non-2-D map, negative thresholds, or both thresholds 0.
    """
    gt = _depth_map("gt_depth", gt_depth)
    threshold, min_jump = _edge_params(threshold, min_jump)
    jh, jv = _jumps(gt, threshold, min_jump)
    edges = np.zeros(gt.shape, dtype=bool)
    edges[:, :-1] |= jh
    edges[:, 1:] |= jh
    edges[:-1, :] |= jv
    edges[1:, :] |= jv
    return edges


def depth_segments(gt_depth, *, threshold: float = 0.05, min_jump: float = 0.0) -> np.ndarray:
    """Ground-truth segments of a depth map: connected regions without depth jumps.

    Finite 4-neighbours are connected unless a jump (as in :func:`depth_edges`) separates them;
    the connected components of that pixel graph are the segments. A smooth ramp (a floor) joins
    everything standing on it; a closed occluding contour separates an object.

    Parameters
    ----------
    gt_depth : (H, W) float array
        Ground-truth depth, metres, NaN = invalid.
    threshold, min_jump : float, optional
        Jump criterion of :func:`depth_edges`.

    Returns
    -------
    (H, W) int32 array
        Segment labels 0..K-1, numbered in raster order of their first pixel; -1 at invalid
        (non-finite) pixels -- the default ``background`` of the superpixel metrics.

    Raises
    ------
    ParameterError
        As :func:`depth_edges`.
    """
    gt = _depth_map("gt_depth", gt_depth)
    threshold, min_jump = _edge_params(threshold, min_jump)
    return _segments_kernel(np.ascontiguousarray(gt, dtype=np.float64), threshold, min_jump)


@njit(cache=True)
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@njit(cache=True)
def _linked(a, b, threshold, min_jump):
    if not (np.isfinite(a) and np.isfinite(b)):
        return False
    return abs(a - b) <= max(threshold * min(a, b), min_jump)


@njit(cache=True)
def _segments_kernel(g, threshold, min_jump):
    h, w = g.shape
    n = h * w
    parent = np.arange(n)
    for y in range(h):
        for x in range(w):
            i = y * w + x
            if x + 1 < w and _linked(g[y, x], g[y, x + 1], threshold, min_jump):
                ra, rb = _find(parent, i), _find(parent, i + 1)
                if ra != rb:
                    if ra < rb:
                        parent[rb] = ra
                    else:
                        parent[ra] = rb
            if y + 1 < h and _linked(g[y, x], g[y + 1, x], threshold, min_jump):
                ra, rb = _find(parent, i), _find(parent, i + w)
                if ra != rb:
                    if ra < rb:
                        parent[rb] = ra
                    else:
                        parent[ra] = rb
    # roots are the smallest raster index of their set: number them in raster order
    out = np.full((h, w), -1, dtype=np.int32)
    code = np.full(n, -1, dtype=np.int32)
    k = 0
    for y in range(h):
        for x in range(w):
            if not np.isfinite(g[y, x]):
                continue
            r = _find(parent, y * w + x)
            if code[r] < 0:
                code[r] = k
                k += 1
            out[y, x] = code[r]
    return out


# --------------------------------------------------------------------------------------------
# flying pixels
# --------------------------------------------------------------------------------------------

FLYING_RULES = ("between", "orphan")


@njit(cache=True, parallel=True)
def _orphans(cand, d, g, r, noise, noise_rel):  # pragma: no cover - numba
    """Keep the candidates whose depth no finite ground-truth pixel within ``r`` matches."""
    H, W = cand.shape
    out = np.zeros((H, W), np.bool_)
    for y in prange(H):
        for x in range(W):
            if not cand[y, x]:
                continue
            z = d[y, x]
            tol = noise + noise_rel * z
            hit = False
            for v in range(max(0, y - r), min(H, y + r + 1)):
                for u in range(max(0, x - r), min(W, x + r + 1)):
                    q = g[v, u]
                    if abs(q - z) <= tol:  # False for NaN
                        hit = True
                        break
                if hit:
                    break
            out[y, x] = not hit
    return out


def flying_pixel_rate(
    depth,
    gt,
    *,
    edge_width: int = 12,
    noise: float = 0.01,
    noise_relative: float = 0.0,
    edge_threshold: float = 0.05,
    min_jump: float = 0.0,
    rule: str = "between",
    return_map: bool = False,
):
    """Share of pixels near ground-truth depth edges whose depth floats between the surfaces.

    1. Ground-truth edges: :func:`depth_edges` of ``gt`` (``edge_threshold``, ``min_jump``).
    2. The evaluated band: pixels within ``edge_width`` pixels (Chebyshev distance) of an edge
       pixel, with finite ``gt`` and finite ``depth`` (holes are not flying pixels; see
       :func:`coverage`).
    3. The two surfaces at a band pixel: ``lo`` / ``hi`` = minimum / maximum of finite ``gt`` in the
       square window of radius ``edge_width + 1`` around it (large enough to reach both sides of
       the jump that put the pixel into the band).
    4. A band pixel is *flying* when ``lo + tol(lo) < depth < hi - tol(hi)`` with
       ``tol(z) = noise + noise_relative * z``: between the surfaces and farther than the noise
       from both.
    5. With ``rule="orphan"`` it must also *belong to nothing*: no finite ``gt`` pixel in the
       same window lies within ``tol`` of its depth. Step 4 alone counts every depth between
       the window's extremes, so on slanted or curved surfaces near an edge (Middlebury) even
       the ground truth scores several percent; with the orphan rule the ground truth scores
       exactly 0 and a correct depth of a slanted surface is never a flying pixel.

    Parameters
    ----------
    depth : (H, W) float array
        Estimated depth, metres, NaN = invalid.
    gt : (H, W) float array
        Ground-truth depth, metres, NaN = invalid.
    edge_width : int, optional
        Half-width of the band around the edges, pixels (default 12: one ToF pixel at 160 -> 1920).
    noise : float, optional
        Absolute noise tolerance, metres (default 0.01).
    noise_relative : float, optional
        Additional tolerance proportional to the surface depth (e.g. 0.005 = 0.5 %), default 0.
    edge_threshold, min_jump : float, optional
        Jump criterion for the ground-truth edges, as ``threshold`` / ``min_jump`` of :func:`depth_edges`.
    rule : {"between", "orphan"}, optional
        ``"between"`` (default): steps 1-4; ``"orphan"``: also step 5.
    return_map : bool, optional
        Also return the (H, W) bool map of flying pixels.

    Returns
    -------
    rate : float
        ``n_flying / n_band`` (0..1); NaN when the band is empty (no edge in ``gt``).
    flying : (H, W) bool array
        Only if ``return_map``.

    Raises
    ------
    ParameterError
        Non-float maps, mismatched shapes, negative parameters.

    References
    ----------
    The flying-pixel artefact: Hach et al. 2016, Introduction and Fig. 2 (mixed foreground /
    background measurements "somewhere in between").
    """
    depth = _depth_map("depth", depth)
    gt = _depth_map("gt", gt)
    _same_shape("depth", depth, "gt", gt)
    edge_width = _integer("edge_width", edge_width, minimum=0)
    noise = _number("noise", noise, minimum=0.0)
    noise_relative = _number("noise_relative", noise_relative, minimum=0.0)
    if not isinstance(return_map, (bool, np.bool_)):
        raise ParameterError(f"return_map: expected a bool, found {return_map!r}")
    _edge_params(edge_threshold, min_jump, "edge_threshold")
    if rule not in FLYING_RULES:
        raise ParameterError(f"rule: expected one of {', '.join(map(repr, FLYING_RULES))}, found {rule!r}")
    edges = depth_edges(gt, threshold=edge_threshold, min_jump=min_jump)

    g = gt.astype(np.float32, copy=False)
    d = depth.astype(np.float32, copy=False)
    finite_g = np.isfinite(g)
    band = ndimage.maximum_filter(edges, size=2 * edge_width + 1, mode="constant", cval=False)
    band &= finite_g & np.isfinite(d)
    size = 2 * (edge_width + 1) + 1
    lo = ndimage.minimum_filter(np.where(finite_g, g, np.inf).astype(np.float32), size=size, mode="nearest")
    hi = ndimage.maximum_filter(np.where(finite_g, g, -np.inf).astype(np.float32), size=size, mode="nearest")
    with np.errstate(invalid="ignore"):
        flying = band & (d > lo + (noise + noise_relative * lo)) & (d < hi - (noise + noise_relative * hi))
    if rule == "orphan" and flying.any():
        flying = _orphans(np.ascontiguousarray(flying), np.ascontiguousarray(d, dtype=np.float32),
                          np.ascontiguousarray(g, dtype=np.float32), edge_width + 1, float(noise), float(noise_relative))
    n_band = int(np.count_nonzero(band))
    rate = float(np.count_nonzero(flying)) / n_band if n_band else float("nan")
    return (rate, flying) if return_map else rate


# --------------------------------------------------------------------------------------------
# superpixel metrics
# --------------------------------------------------------------------------------------------

def label_boundaries(labels) -> np.ndarray:
    """Thick boundary map of a label map: pixels with a differently labelled 4-neighbour.

    Parameters
    ----------
    labels : (H, W) int array
        Superpixel or segment labels; all negative values count as one "unassigned" region.

    Returns
    -------
    (H, W) bool array

    Raises
    ------
    ParameterError
        A non-integer or non-2-D map.
    """
    lab = _label_map("labels", labels)
    return _boundaries(lab)


def _boundaries(lab: np.ndarray) -> np.ndarray:
    if lab.dtype.kind == "i":
        lab = np.maximum(lab, -1)  # every negative label is "unassigned"
    out = np.zeros(lab.shape, dtype=bool)
    dh = lab[:, 1:] != lab[:, :-1]
    out[:, 1:] |= dh
    out[:, :-1] |= dh
    dv = lab[1:, :] != lab[:-1, :]
    out[1:, :] |= dv
    out[:-1, :] |= dv
    return out


def boundary_recall(labels, gt_boundaries, *, tolerance: float = 2.0) -> float:
    """Fraction of ground-truth boundary pixels within ``tolerance`` pixels of a superpixel boundary.

    Parameters
    ----------
    labels : (H, W) int array
        Superpixel labels (-1 = unassigned; see the module notes).
    gt_boundaries : (H, W) bool array, or (H, W) int array
        Ground-truth boundary pixels, or a ground-truth segmentation whose
        :func:`label_boundaries` are used (e.g. :func:`depth_segments` of a Middlebury map).
    tolerance : float, optional
        Euclidean distance in pixels (default 2, Papon et al.: "within at least two pixels";
        Morris et al. use 1.5, i.e. the 8-neighbourhood). 0 demands the exact pixel.

    Returns
    -------
    float
        Boundary recall in 0..1; 1 for a segmentation whose boundaries contain the ground truth's.

    Raises
    ------
    ParameterError
        Mismatched shapes, wrong dtypes, negative tolerance, or no ground-truth boundary pixel.

    Notes
    -----
    Boundaries are thick on both sides of a label change (module notes), for superpixels and for
    a ground-truth segmentation alike. A ground-truth boundary pixel is recalled when a superpixel
    boundary pixel lies at an integer offset ``(dy, dx)`` with ``dy**2 + dx**2 <= tolerance**2``
    (exact Euclidean distance on the pixel grid; pixels outside the image are not boundaries).

    References
    ----------
    J. Papon et al., "Voxel Cloud Connectivity Segmentation - Supervoxels for Point Clouds",
    CVPR 2013, section 5.2; D. Morris et al., "Growing Depth Image Superpixels for Foliage
    Modeling", CRV 2016, section V.
    """
    lab = _label_map("labels", labels)
    gt = _as_2d("gt_boundaries", gt_boundaries)
    _same_shape("gt_boundaries", gt, "labels", lab)
    if gt.dtype.kind == "b":
        gt_b = gt
    elif gt.dtype.kind in "iu":
        gt_b = _boundaries(gt)
    else:
        raise ParameterError(
            f"gt_boundaries: expected a bool boundary map or an integer segmentation, found dtype {gt.dtype}"
        )
    tolerance = _number("tolerance", tolerance, minimum=0.0)
    n_gt = int(np.count_nonzero(gt_b))
    if n_gt == 0:
        raise ParameterError("gt_boundaries: expected at least one ground-truth boundary pixel, found none")
    sp_b = _boundaries(lab)
    if not sp_b.any():
        return 0.0
    # test the few offsets within the tolerance at the ground-truth boundary pixels only
    r = int(np.floor(tolerance))
    ys, xs = np.nonzero(gt_b)
    padded = np.pad(sp_b, r, mode="constant", constant_values=False)
    hit = np.zeros(ys.size, dtype=bool)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dy * dy + dx * dx <= tolerance * tolerance:
                hit |= padded[ys + (r + dy), xs + (r + dx)]
    return int(np.count_nonzero(hit)) / n_gt


def _compact(values: np.ndarray) -> tuple[np.ndarray, int]:
    """Map integer values to codes 0..K-1, preserving order; returns (codes, K).

    Codes need not all be used: when the values span a small range they are just shifted (unused
    codes are empty superpixels / segments, which every metric here ignores).
    """
    if values.size == 0:
        return np.zeros(0, dtype=np.int64), 0
    vmin, vmax = int(values.min()), int(values.max())
    span = vmax - vmin + 1
    if span <= 2 * values.size + 1024:
        return values.astype(np.int64) - vmin, span
    uniq, inv = np.unique(values, return_inverse=True)
    return inv.astype(np.int64, copy=False).ravel(), int(uniq.size)


@dataclass(frozen=True)
class _Table:
    """Sparse superpixel x ground-truth contingency table (assigned superpixels only)."""

    sp: np.ndarray          # superpixel code of each nonzero cell, sorted ascending
    seg: np.ndarray         # ground-truth code of each cell
    count: np.ndarray       # pixels in the cell
    size: np.ndarray        # |s_j| per superpixel code (whole image)
    is_bg: np.ndarray       # per ground-truth code: is it the background value
    n_labeled: int          # ground-truth pixels that are not background
    n_unassigned_labeled: int  # unassigned superpixel pixels on labelled ground truth


def _table(labels, gt_segments, background) -> _Table:
    lab = _label_map("labels", labels)
    gt = _label_map("gt_segments", gt_segments)
    _same_shape("gt_segments", gt, "labels", lab)
    if isinstance(background, bool) or not isinstance(background, Integral):
        raise ParameterError(f"background: expected an integer label value, found {background!r}")
    lab = lab.ravel()
    gt = gt.ravel()
    gt_is_bg = gt == background
    n_labeled = int(gt.size - np.count_nonzero(gt_is_bg))
    if n_labeled == 0:
        raise ParameterError(
            f"gt_segments: expected pixels labelled other than background={background}, found none"
        )
    assigned = lab >= 0
    n_unassigned_labeled = int(np.count_nonzero(~assigned & ~gt_is_bg))
    every = bool(assigned.all())
    sp, k = _compact(lab if every else lab[assigned])
    seg_all, m = _compact(gt)
    seg = seg_all if every else seg_all[assigned]
    is_bg = np.zeros(m, dtype=bool)
    if gt_is_bg.any():
        is_bg[seg_all[np.argmax(gt_is_bg)]] = True  # one value -> one code
    if k == 0:
        z = np.zeros(0, dtype=np.int64)
        return _Table(z, z, z, z, is_bg, n_labeled, n_unassigned_labeled)
    key = sp * m + seg
    if k * m <= 50_000_000:
        counts = np.bincount(key, minlength=k * m)
        cells = np.flatnonzero(counts)
        cnt = counts[cells]
    else:
        cells, cnt = np.unique(key, return_counts=True)
    return _Table(
        sp=cells // m,
        seg=cells % m,
        count=cnt.astype(np.int64),
        size=np.bincount(sp, minlength=k).astype(np.int64),
        is_bg=is_bg,
        n_labeled=n_labeled,
        n_unassigned_labeled=n_unassigned_labeled,
    )


def _max_per_sp(sp: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Maximum of ``values`` per run of equal (sorted) ``sp``."""
    if sp.size == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.flatnonzero(np.r_[True, sp[1:] != sp[:-1]])
    return np.maximum.reduceat(values, starts)


def undersegmentation_error(labels, gt_segments, *, background: int = -1) -> float:
    """Under-segmentation error of Papon et al. 2013, Eq. 5.

    For ground-truth regions ``g_1 .. g_M`` and superpixels ``s_1 .. s_K``::

        E_useg = 1/N * [ sum_{i=1..M} ( sum_{s_j : s_j ∩ g_i != ∅} |s_j| ) - N ]

    where ``{s_j : s_j ∩ g_i != ∅}`` is the set of superpixels required to cover ``g_i`` and ``N``
    is the number of labelled ground-truth pixels. 0 is best (every superpixel inside one region).

    Parameters
    ----------
    labels : (H, W) int array
        Superpixel labels; negative = unassigned, each such pixel is a one-pixel superpixel.
    gt_segments : (H, W) int array
        Ground-truth regions; pixels equal to ``background`` are unlabelled (not a region ``g_i``
        and not counted in ``N``).
    background : int, optional
        Ground-truth value of unlabelled pixels (default -1).

    Returns
    -------
    float
        ``E_useg >= 0``; a superpixel that touches ``r`` regions adds ``(r - 1) * |s_j| / N``
        (plus ``|s_j ∩ background| / N``).

    Raises
    ------
    ParameterError
        Non-integer maps, mismatched shapes, or no labelled ground-truth pixel.

    Notes
    -----
    Implemented literally as written: any overlap, however small, makes ``s_j`` count in full for
    ``g_i``, and ``|s_j|`` is the superpixel's full size, including any part lying on unlabelled
    ground truth (so leaking into unlabelled pixels is penalised too). This is the measure that
    Neubert & Protzel and van den Bergh et al. criticise for over-penalising tiny overlaps; see
    :func:`corrected_undersegmentation_error`.

    References
    ----------
    J. Papon, A. Abramov, M. Schoeler, F. Wörgötter, "Voxel Cloud Connectivity Segmentation -
    Supervoxels for Point Clouds", CVPR 2013, section 5.2, Eq. 5 (after Veksler et al. 2010).
    """
    t = _table(labels, gt_segments, background)
    labelled_cells = ~t.is_bg[t.seg]
    covered = int(t.size[t.sp[labelled_cells]].sum()) + t.n_unassigned_labeled
    return (covered - t.n_labeled) / t.n_labeled


def corrected_undersegmentation_error(labels, gt_segments, *, background: int = -1) -> float:
    """Corrected under-segmentation error (CUE) as Morris et al. 2016 describe it.

    Each superpixel is assigned to the ground-truth segment *or the background* it overlaps
    most; its error is the number of its pixels outside that segment. CUE is the sum of the
    superpixel errors divided by the number of ground-truth (non-background) pixels::

        CUE = sum_j ( |s_j| - max_i |s_j ∩ g_i| ) / sum_{i != background} |g_i|,

    where the maximum runs over the labelled segments and the background.

    Parameters
    ----------
    labels : (H, W) int array
        Superpixel labels; negative = unassigned pixels, which belong to no superpixel and add no
        error (Morris et al. leave such pixels unclaimed).
    gt_segments : (H, W) int array
        Ground-truth segments; the ``background`` value is the background region.
    background : int, optional
        Ground-truth value of the background (default -1).

    Returns
    -------
    float
        CUE >= 0, 0 for a segmentation nested in the ground truth.

    Raises
    ------
    ParameterError
        Non-integer maps, mismatched shapes, or no non-background ground-truth pixel.

    Notes
    -----
    Which segment wins a tie does not change the error (it depends only on the maximum overlap).
    Neubert & Protzel's own formulation, ``sum_i sum_{s_j ∩ g_i != ∅} min(|s_j ∩ g_i|,
    |s_j \\ g_i|) / N``, charges each overlap its smaller part instead; Morris et al. describe and
    use the maximum-overlap assignment implemented here (the "corrected" UE of van den Bergh et
    al., their ref. [16]). Without background and with every pixel assigned, CUE = 1 - ASA.

    References
    ----------
    D. Morris, S. Imran, J. Chen, D. M. Kramer, "Growing Depth Image Superpixels for Foliage
    Modeling", CRV 2016, section V; M. van den Bergh et al., "SEEDS: Superpixels Extracted via
    Energy-Driven Sampling", IJCV 111(3), 2015; P. Neubert, P. Protzel, "Superpixel Benchmark and
    Comparison", Forum Bildverarbeitung 2012.
    """
    t = _table(labels, gt_segments, background)
    best = _max_per_sp(t.sp, t.count)
    err = int(t.size.sum() - best.sum())
    return err / t.n_labeled


def achievable_segmentation_accuracy(labels, gt_segments, *, background: int = -1) -> float:
    """Achievable segmentation accuracy (ASA) of a superpixel segmentation.

    The accuracy of the best segmentation that labels each superpixel with one ground-truth
    segment::

        ASA = sum_j max_i |s_j ∩ g_i| / sum_i |g_i|,

    over labelled (non-``background``) ground-truth pixels. 1 is best.

    Parameters
    ----------
    labels : (H, W) int array
        Superpixel labels; negative = unassigned, each such pixel is a one-pixel superpixel.
    gt_segments : (H, W) int array
        Ground-truth segments; pixels equal to ``background`` are not evaluated.
    background : int, optional
        Ground-truth value of unlabelled pixels (default -1).

    Returns
    -------
    float
        ASA in 0..1.

    Raises
    ------
    ParameterError
        Non-integer maps, mismatched shapes, or no labelled ground-truth pixel.

    References
    ----------
    M.-Y. Liu, O. Tuzel, S. Ramalingam, R. Chellappa, "Entropy Rate Superpixel Segmentation",
    CVPR 2011 (ASA); used in the superpixel comparison of Hach et al. 2016 via ERS.
    """
    t = _table(labels, gt_segments, background)
    keep = ~t.is_bg[t.seg]
    best = _max_per_sp(t.sp[keep], t.count[keep])
    return (int(best.sum()) + t.n_unassigned_labeled) / t.n_labeled


# --------------------------------------------------------------------------------------------
# timing helper (not part of the API): python -m depthkey.metrics
# --------------------------------------------------------------------------------------------

def _benchmark(h: int = 1080, w: int = 1920, n_labels: int = 14_000, repeat: int = 3) -> dict[str, float]:
    """Best-of-``repeat`` wall time (seconds) of each metric on a synthetic full-HD frame."""
    import time

    rng = np.random.default_rng(0)
    # a grid of ~n_labels superpixels with jittered boundaries, and a depth map with 6 steps
    step = int(np.sqrt(h * w / n_labels))
    yy, xx = np.mgrid[0:h, 0:w]
    jitter = rng.integers(-2, 3, size=(h, w))
    labels = (((yy + jitter) // step).clip(0) * (w // step + 1) + ((xx + jitter) // step).clip(0)).astype(np.int32)
    gt_depth = (2.0 + (xx // (w // 6)) * 0.5 + 0.0005 * yy).astype(np.float32)
    depth = gt_depth + rng.normal(0, 0.005, size=(h, w)).astype(np.float32)
    base = depth.copy()
    mask = xx < w // 2
    times: dict[str, float] = {"n_labels": float(np.unique(labels).size)}

    def clock(name, fn):
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
        times[name] = best

    segs = depth_segments(gt_depth)
    times["n_segments"] = float(segs.max() + 1)
    clock("depth_segments", lambda: depth_segments(gt_depth))
    clock("depth_edges", lambda: depth_edges(gt_depth))
    clock("boundary_recall", lambda: boundary_recall(labels, segs))
    clock("undersegmentation_error", lambda: undersegmentation_error(labels, segs))
    clock("corrected_undersegmentation_error", lambda: corrected_undersegmentation_error(labels, segs))
    clock("achievable_segmentation_accuracy", lambda: achievable_segmentation_accuracy(labels, segs))
    clock("flying_pixel_rate", lambda: flying_pixel_rate(depth, gt_depth))
    clock("nadec(full frame patch)", lambda: nadec(depth, mask, base, patch=(0, h, 0, w)))
    clock("rmse", lambda: rmse(depth, gt_depth))
    return times


if __name__ == "__main__":  # pragma: no cover
    for k, v in _benchmark().items():
        print(f"{k:40s} {v:.4f}")
