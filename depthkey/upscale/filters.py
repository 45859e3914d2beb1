"""RGB-guided comparison upscalers of the benchmark (Hach et al. 2016, Table 1, plus two
modern references).

=========  ============================================  ==============================
method     paper                                         operates on
=========  ============================================  ==============================
``jbu``    Kopf et al. 2007, joint bilateral upsampling  the sparse low-res samples
``gf1``    He et al. 2010/2013, guided filter            the bicubic base (one stage)
``gf2``    guided filter, two stages (coarse + fine)     the bicubic base
``nafdu``  Chan et al. 2008, noise-aware filter          the sparse low-res samples
``wmf``    Min et al. 2012 / Zhang et al. 2014, WMF      the bicubic base
``tgv``    Ferstl et al. 2013, anisotropic TGV-L2        the sparse samples (+ base init)
``sdis``   Soh et al. 2012, superpixel planes + MRF      the sparse samples in SLIC regions
``fgs``    Min et al. 2014, fast global smoother         the sparse samples (normalised)
``fbs``    Barron & Poole 2016, fast bilateral solver    the bicubic base + confidence
=========  ============================================  ==============================

Common conventions (see also :mod:`depthkey.upscale.interp`):

* ``rgb`` is scene-linear; every method builds its guide with :func:`display_guide`, a
  display-like encoding ``g = (x / (1 + x)) ** (1 / 2.2)`` of the clipped-at-zero linear
  values (a Reinhard-style shoulder followed by a 2.2 gamma: mid-grey 0.18 -> 0.42,
  1.0 -> 0.73, highlights compress smoothly instead of clipping). Range parameters of the
  guide (``sigma_color``, ``eps``, ...) are in these [0, 1) display units unless stated.
  Bilateral-type weights on scene-linear values would be dominated by highlights; a
  perceptual-ish encoding makes a colour step count the same in shadows and highlights.
* Invalid (NaN) samples carry zero weight in every method that reads the sparse samples;
  methods that read the bicubic base see the base built from valid samples only (holes
  closed by normalised convolution). Where a method's window holds no valid sample it
  falls back to the base. The output is NaN only over regions without data (samples
  farther than ``hole_radius`` from every valid sample).
* Defaults were tuned once (coarse grid searches minimising RMSE) on a simulated ToF
  plate: the Middlebury 2005 *Art* scene (full size, centre-cropped to 1368x1080, sRGB
  colour decoded to linear), GT depth ``Z = 3.740 * 160 / (v + 200)`` m box-averaged
  over 12x12 footprints (114x90 samples: the production factor 1920/160, with mixed
  depths at every edge) plus 1 cm Gaussian noise; the ranking was checked on 8x8 and
  16x16 footprints. RMSE of the defaults there (mm): nearest 49.6, bilinear 44.0,
  bicubic 41.0, jbu 32.3, gf1 36.8, gf2 36.5, nafdu 32.0, wmf 33.4, tgv 38.8,
  sdis 35.9, fgs 33.7, fbs 33.7. Spatial parameters are in RGB pixels unless stated;
  for another upscaling factor scale them by about ``factor / 12``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import scipy.sparse as sp
from numba import njit, prange
from scipy import ndimage
from scipy.sparse.linalg import cg

from depthkey.errors import ParameterError

from .interp import (
    HOLE_RADIUS,
    base_depth,
    check_inputs,
    check_number,
    finish,
    pixel_to_sample,
)

__all__ = [
    "display_guide",
    "jbu",
    "gf1",
    "gf2",
    "nafdu",
    "wmf",
    "tgv",
    "sdis",
    "fgs",
    "fbs",
]


# --------------------------------------------------------------------------------------
# guides and shared helpers


def display_guide(rgb):
    """Display-like encoding of scene-linear RGB used as the guide of every method.

    ``g = (max(x, 0) / (1 + max(x, 0))) ** (1 / 2.2)``, float32 in [0, 1).

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear Rec.709.

    Returns
    -------
    ndarray, (H, W, 3) float32
    """
    t = np.maximum(np.asarray(rgb, dtype=np.float32), 0.0)
    return np.power(t / (1.0 + t), np.float32(1.0 / 2.2)).astype(np.float32)


def _guide_u8(guide):
    return np.clip(np.rint(guide * 255.0), 0, 255).astype(np.uint8)


def _luma(guide):
    return (0.2126 * guide[..., 0] + 0.7152 * guide[..., 1] + 0.0722 * guide[..., 2]).astype(
        np.float32
    )


def _hole(hole_radius):
    return check_number("hole_radius", hole_radius, low=0, integer=True)


def _splat(values, valid, shape):
    """Bilinear splat of the valid samples onto the (H, W) raster at their centres.

    Returns ``(wd, w)``: the weighted depth sum and the weight per pixel (float64). With a
    factor >= 2 each pixel receives at most one sample.
    """
    H, W = shape
    h, w = values.shape
    cx = (np.arange(w) + 0.5) * (W / w) - 0.5  # centre as a continuous pixel index
    cy = (np.arange(h) + 0.5) * (H / h) - 0.5
    x0 = np.floor(cx).astype(np.intp)
    y0 = np.floor(cy).astype(np.intp)
    fx, fy = cx - x0, cy - y0
    ii, jj = np.nonzero(valid)
    d = values[ii, jj].astype(np.float64)
    acc_w = np.zeros((H, W))
    acc_wd = np.zeros((H, W))
    for oy, wy in ((0, 1.0 - fy), (1, fy)):
        for ox, wx in ((0, 1.0 - fx), (1, fx)):
            yy = np.clip(y0[ii] + oy, 0, H - 1)
            xx = np.clip(x0[jj] + ox, 0, W - 1)
            wt = wy[ii] * wx[jj]
            np.add.at(acc_w, (yy, xx), wt)
            np.add.at(acc_wd, (yy, xx), wt * d)
    return acc_wd, acc_w


def _unknown(name, value, choices):
    raise ParameterError(
        f"{name}: expected one of {', '.join(map(repr, choices))}, found {value!r}"
    )


# --------------------------------------------------------------------------------------
# JBU and NAFDU (numba kernels over the high-res raster, window on the low-res grid)


@njit(parallel=True, cache=True)
def _joint_kernel(guide, gq, d, valid, base, alpha, use_depth, radius, inv2ss, inv2sc, inv2sd, out):  # pragma: no cover
    """Joint bilateral upsampling over the valid samples of a ``(2 radius + 1)^2`` window.

    Weight ``f * g`` (JBU) or, with ``use_depth``, ``f * (a g + (1 - a) h)`` (NAFDU) with the
    spatial ``f``, colour ``g`` and depth ``h`` Gaussians and ``a = alpha`` at the nearest sample.
    """
    H, W = out.shape
    h, w = d.shape
    sy = h / H
    sx = w / W
    for y in prange(H):
        fy = (y + 0.5) * sy - 0.5
        cy = int(math.floor(fy + 0.5))
        for x in range(W):
            fx = (x + 0.5) * sx - 0.5
            cx = int(math.floor(fx + 0.5))
            a = alpha[min(max(cy, 0), h - 1), min(max(cx, 0), w - 1)] if use_depth else 1.0
            g0 = guide[y, x, 0]
            g1 = guide[y, x, 1]
            g2 = guide[y, x, 2]
            dp = base[y, x]
            num = 0.0
            den = 0.0
            for i in range(max(cy - radius, 0), min(cy + radius + 1, h)):
                dy2 = (i - fy) * (i - fy)
                for j in range(max(cx - radius, 0), min(cx + radius + 1, w)):
                    if not valid[i, j]:
                        continue
                    dx = j - fx
                    e0 = g0 - gq[i, j, 0]
                    e1 = g1 - gq[i, j, 1]
                    e2 = g2 - gq[i, j, 2]
                    dc2 = e0 * e0 + e1 * e1 + e2 * e2
                    if use_depth:
                        dd = dp - d[i, j]
                        f = math.exp(-(dy2 + dx * dx) * inv2ss)
                        gc = math.exp(-dc2 * inv2sc)
                        hd = math.exp(-dd * dd * inv2sd)
                        wt = f * (a * gc + (1.0 - a) * hd)
                    else:
                        wt = math.exp(-(dy2 + dx * dx) * inv2ss - dc2 * inv2sc)
                    num += wt * d[i, j]
                    den += wt
            out[y, x] = num / den if den > 1e-300 else base[y, x]


def _joint_upsample(rgb, depth, sigma_spatial, sigma_color, radius, hole_radius, *, sigma_depth=None, alpha_of=None):
    """Validate, build the guides and the base, run :func:`_joint_kernel`, finish (JBU / NAFDU)."""
    rgb, depth = check_inputs(rgb, depth)
    ss = check_number("sigma_spatial", sigma_spatial, low=0, low_open=True)
    sc = check_number("sigma_color", sigma_color, low=0, low_open=True)
    sd = 1.0 if sigma_depth is None else check_number("sigma_depth", sigma_depth, low=0, low_open=True)
    r = check_number("radius", radius, low=1, integer=True)
    alpha = alpha_of(depth, r) if alpha_of is not None else np.ones((1, 1), np.float32)
    shape = rgb.shape[:2]
    base, _, valid, far = base_depth(depth, shape, _hole(hole_radius))
    guide = display_guide(rgb)
    gq = _footprint_guide(guide, depth.shape)
    d = np.where(valid, depth, 0.0).astype(np.float32)
    out = np.empty(shape, np.float32)
    _joint_kernel(guide, gq, d, valid, base, alpha, alpha_of is not None, r, 0.5 / ss**2, 0.5 / sc**2, 0.5 / sd**2, out)
    return finish(out, far)


def _footprint_guide(guide, shape):
    """Mean guide colour over each sample's footprint, (h, w, 3) float32."""
    h, w = shape
    return cv2.resize(guide, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32)


def jbu(
    rgb,
    depth,
    *,
    sigma_spatial=0.5,
    sigma_color=0.04,
    radius=2,
    hole_radius=HOLE_RADIUS,
):
    """Joint bilateral upsampling (Kopf et al. 2007) of registered ToF depth.

    ``D(p) = sum_q D_q f(|p_s - q|) g(|I_p - I_q|) / sum_q f g`` over the valid low-res
    samples ``q`` in a ``(2 radius + 1)^2`` window around ``p``'s position ``p_s`` on the
    low-res grid (the JBU of Kopf et al.). ``f`` and ``g`` are Gaussians. ``I`` is the display
    guide (:func:`display_guide`); since a ToF sample integrates its footprint, ``I_q`` is
    the mean guide colour over sample ``q``'s footprint.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    sigma_spatial : float, default 0.5
        Spatial Gaussian sigma in low-res samples (Kopf et al. use 0.5).
    sigma_color : float, default 0.04
        Range Gaussian sigma on the display guide (Euclidean RGB distance, [0, 1) units).
    radius : int, default 2
        Window half-size in low-res samples (5x5 window).
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    Kopf, J., Cohen, M. F., Lischinski, D., Uyttendaele, M. (2007). Joint bilateral
    upsampling. ACM Trans. Graph. 26(3), 96.
    Hach et al. (2016), Table 1 ("JBU [19]").
    """
    return _joint_upsample(rgb, depth, sigma_spatial, sigma_color, radius, hole_radius)


def nafdu(
    rgb,
    depth,
    *,
    sigma_spatial=0.5,
    sigma_color=0.04,
    sigma_depth=0.05,
    epsilon=30.0,
    tau=0.1,
    radius=2,
    hole_radius=HOLE_RADIUS,
):
    """Noise-aware filter for depth upsampling (Chan et al. 2008).

    A joint bilateral upsampler whose range term blends a colour weight ``g`` and a depth
    weight ``h`` (the NAFDU of Chan et al.)::

        D(p) = 1/k_p sum_q D_q f(|p_s - q|) [a g(|I_p - I_q|) + (1 - a) h(|D^(p) - D_q|)]
        a = 1 / (1 + exp(-epsilon (dOmega - tau)))

    where ``dOmega`` is the max - min of the valid samples in the window (large at depth
    edges: trust colour; small on noisy flat regions: trust depth and avoid texture
    copying) and ``D^(p)`` is the bicubic base at ``p``. Colour and window as in
    :func:`jbu`.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    sigma_spatial : float, default 0.5
        Spatial Gaussian sigma in low-res samples.
    sigma_color : float, default 0.04
        Colour Gaussian sigma on the display guide.
    sigma_depth : float, default 0.05
        Depth Gaussian sigma, metres.
    epsilon : float, default 30.0
        Slope of the blending sigmoid, 1/metres.
    tau : float, default 0.1
        Depth range (metres) at which colour and depth weights are blended equally.
    radius : int, default 2
        Window half-size in low-res samples.
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    Chan, D., Buisman, H., Theobalt, C., Thrun, S. (2008). A noise-aware filter for
    real-time depth upsampling. ECCV Workshop on Multi-camera and Multi-modal Sensor
    Fusion (M2SFA2).
    Hach et al. (2016), Table 1 ("NAFDU [4]").
    """
    eps = check_number("epsilon", epsilon, low=0, low_open=True)
    tau = check_number("tau", tau)

    def alpha_of(depth, r):  # blend weight per sample: the sigmoid of the window's depth range
        valid = np.isfinite(depth)
        size = 2 * r + 1
        dmax = ndimage.maximum_filter(np.where(valid, depth, -np.inf), size=size, mode="constant", cval=-np.inf)
        dmin = ndimage.minimum_filter(np.where(valid, depth, np.inf), size=size, mode="constant", cval=np.inf)
        rng = np.where(np.isfinite(dmax) & np.isfinite(dmin), dmax - dmin, 0.0)
        return (1.0 / (1.0 + np.exp(np.clip(-eps * (rng - tau), -60.0, 60.0)))).astype(np.float32)

    return _joint_upsample(rgb, depth, sigma_spatial, sigma_color, radius, hole_radius, sigma_depth=sigma_depth,
                           alpha_of=alpha_of)


# --------------------------------------------------------------------------------------
# guided filter


@njit(parallel=True, cache=True)
def _gf_coefficients(mI, mp, sII, sIp, eps, A, B):  # pragma: no cover
    """Per-window linear coefficients a = (Sigma + eps U)^-1 cov(I, p) and b (He et al.)."""
    H, W = mp.shape
    for y in prange(H):
        for x in range(W):
            m0 = mI[y, x, 0]
            m1 = mI[y, x, 1]
            m2 = mI[y, x, 2]
            p = mp[y, x]
            c0 = sIp[y, x, 0] - m0 * p
            c1 = sIp[y, x, 1] - m1 * p
            c2 = sIp[y, x, 2] - m2 * p
            s00 = sII[y, x, 0] - m0 * m0 + eps
            s01 = sII[y, x, 1] - m0 * m1
            s02 = sII[y, x, 2] - m0 * m2
            s11 = sII[y, x, 3] - m1 * m1 + eps
            s12 = sII[y, x, 4] - m1 * m2
            s22 = sII[y, x, 5] - m2 * m2 + eps
            # inverse of the symmetric 3x3 by cofactors
            i00 = s11 * s22 - s12 * s12
            i01 = s02 * s12 - s01 * s22
            i02 = s01 * s12 - s02 * s11
            i11 = s00 * s22 - s02 * s02
            i12 = s01 * s02 - s00 * s12
            i22 = s00 * s11 - s01 * s01
            det = s00 * i00 + s01 * i01 + s02 * i02
            a0 = (i00 * c0 + i01 * c1 + i02 * c2) / det
            a1 = (i01 * c0 + i11 * c1 + i12 * c2) / det
            a2 = (i02 * c0 + i12 * c1 + i22 * c2) / det
            A[y, x, 0] = a0
            A[y, x, 1] = a1
            A[y, x, 2] = a2
            B[y, x] = p - a0 * m0 - a1 * m1 - a2 * m2


def _guided(guide, src, radius, eps):
    """Guided filter with a 3-channel guide (He et al. 2013, colour-guide form).

    Own implementation (float64 statistics): OpenCV's ``guidedFilter`` deviates from the
    exact filter for small ``eps`` on float guides.
    """
    k = (2 * int(radius) + 1,) * 2

    def box(x):
        return cv2.boxFilter(x, cv2.CV_64F, k, normalize=True, borderType=cv2.BORDER_REFLECT)

    I = guide.astype(np.float64)
    p = src.astype(np.float64)
    mI = box(I)
    mp = box(p)
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    sII = np.dstack([box(I[..., a] * I[..., b]) for a, b in pairs])
    sIp = box(I * p[..., None])
    A = np.empty_like(mI)
    B = np.empty_like(mp)
    _gf_coefficients(mI, mp, sII, sIp, float(eps), A, B)
    out = (box(A) * I).sum(axis=2) + box(B)
    return out.astype(np.float32)


def gf1(rgb, depth, *, radius=8, eps=1e-4, hole_radius=HOLE_RADIUS):
    """Guided filter (He et al.), one stage, on the bicubic base.

    ``q = mean_a(p) . I + mean_b(p)`` with per-window linear coefficients
    ``a = (Sigma + eps U)^-1 cov(I, p)``, ``b = mean(p) - a . mean(I)`` (He et al. 2013,
    the colour-guide form) applied with the display guide
    ``I`` (3 channels) to the bicubic base ``p``.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    radius : int, default 8
        Window radius in RGB pixels (2/3 of a sample spacing at factor 12).
    eps : float, default 1e-4
        Regularisation on the display guide's (co)variance ([0, 1) units squared).
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    He, K., Sun, J., Tang, X. (2013). Guided image filtering. IEEE TPAMI 35(6)
    (ECCV 2010 first).
    Hach et al. (2016), Table 1 ("GF_1s [15]").
    """
    rgb, depth = check_inputs(rgb, depth)
    r = check_number("radius", radius, low=1, integer=True)
    e = check_number("eps", eps, low=0, low_open=True)
    base, _, _, far = base_depth(depth, rgb.shape[:2], _hole(hole_radius))
    out = _guided(display_guide(rgb), base, r, e)
    return finish(out, far)


def gf2(
    rgb,
    depth,
    *,
    radius=8,
    eps=1e-4,
    radius2=4,
    eps2=1e-4,
    hole_radius=HOLE_RADIUS,
):
    """Guided filter in two stages: a coarse pass on the bicubic base, then a fine pass.

    Stage 1 is :func:`gf1` (a window of about a sample footprint pulls the interpolated
    edge ramp towards the colour edge); stage 2 filters the stage-1 result again with a
    smaller window so that the remaining ramp snaps to the colour edge within a few
    pixels. Hach et al. (2016) list a two-stage guided filter ("GF_2s
    [18]") without describing it; this coarse-to-fine cascade is our reading of it.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    radius, eps : int, float, default 8, 1e-4
        Stage 1 window radius (RGB pixels) and regularisation (as :func:`gf1`).
    radius2, eps2 : int, float, default 4, 1e-4
        Stage 2 window radius (RGB pixels) and regularisation.
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    He, K., Sun, J., Tang, X. (2013). Guided image filtering. IEEE TPAMI 35(6).
    Hach et al. (2016), Table 1 ("GF_2s [18]").
    """
    rgb, depth = check_inputs(rgb, depth)
    r1 = check_number("radius", radius, low=1, integer=True)
    e1 = check_number("eps", eps, low=0, low_open=True)
    r2 = check_number("radius2", radius2, low=1, integer=True)
    e2 = check_number("eps2", eps2, low=0, low_open=True)
    base, _, _, far = base_depth(depth, rgb.shape[:2], _hole(hole_radius))
    guide = display_guide(rgb)
    out = _guided(guide, _guided(guide, base, r1, e1), r2, e2)
    return finish(out, far)


# --------------------------------------------------------------------------------------
# weighted median


_WMF_WEIGHTS = {
    "exp": cv2.ximgproc.WMF_EXP,
    "iv1": cv2.ximgproc.WMF_IV1,
    "iv2": cv2.ximgproc.WMF_IV2,
    "cos": cv2.ximgproc.WMF_COS,
    "jac": cv2.ximgproc.WMF_JAC,
    "off": cv2.ximgproc.WMF_OFF,
}


def wmf(rgb, depth, *, radius=12, sigma=12.0, weight="exp", hole_radius=HOLE_RADIUS):
    """Weighted median filter of the bicubic base, guided by the RGB.

    Each pixel takes the weighted median of the base depth in a ``(2 radius + 1)^2``
    window, weights ``exp(-|I_p - I_q|^2 / (2 sigma^2))`` on the 8-bit display guide
    (Zhang et al. 2014, with the ``exp`` weight). The median (rather than a mean)
    keeps depth edges hard, like the weighted mode filter of Min et al. (2012).
    OpenCV's ``cv2.ximgproc.weightedMedianFilter`` (the joint-histogram algorithm of
    Zhang et al.) quantises a float input to 256 levels over its range -- the same
    8-bit reduction Hach et al. report for their WMF -- so the output is quantised to
    ``(max - min) / 255`` of the frame's depth range.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    radius : int, default 12
        Window radius in RGB pixels.
    sigma : float, default 12.0
        Range sigma on the 8-bit display guide (0-255 units).
    weight : {"exp", "iv1", "iv2", "cos", "jac", "off"}, default "exp"
        Weight type of Zhang et al. (OpenCV ``WMF_*``).
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    Min, D., Lu, J., Do, M. N. (2012). Depth video enhancement based on weighted mode
    filtering. IEEE TIP 21(3).
    Zhang, Q., Xu, L., Jia, J. (2014). 100+ times faster weighted median filter (WMF).
    CVPR.
    Hach et al. (2016), Table 1 ("WMF_(8-bit) [27]").
    """
    rgb, depth = check_inputs(rgb, depth)
    r = check_number("radius", radius, low=1, integer=True)
    s = check_number("sigma", sigma, low=0, low_open=True)
    if weight not in _WMF_WEIGHTS:
        _unknown("weight", weight, tuple(_WMF_WEIGHTS))
    base, _, _, far = base_depth(depth, rgb.shape[:2], _hole(hole_radius))
    lo, hi = float(base.min()), float(base.max())
    if hi - lo <= 0.0:
        return finish(base, far)
    guide = _guide_u8(display_guide(rgb))
    out = cv2.ximgproc.weightedMedianFilter(
        guide, base, r, sigma=s, weightType=_WMF_WEIGHTS[weight]
    )
    return finish(out, far)


# --------------------------------------------------------------------------------------
# fast global smoother


def fgs(
    rgb,
    depth,
    *,
    lambda_=300.0,
    sigma_color=1.5,
    lambda_attenuation=0.25,
    num_iter=3,
    hole_radius=HOLE_RADIUS,
):
    """Fast global smoother (Min et al. 2014) on the sparse samples, confidence-normalised.

    The valid samples are splatted (bilinearly, at their centres) into a sparse image
    ``c . d`` and a confidence image ``c``; both are smoothed with the same edge-aware
    global smoother ``F`` guided by the 8-bit display guide, and the result is
    ``F(c . d) / F(c)`` -- the normalised-convolution form of the sparse-data
    interpolation in Min et al. (2014) (their depth upsampling application). Where ``F(c)``
    vanishes the bicubic base is used. OpenCV's ``cv2.ximgproc.fastGlobalSmootherFilter``.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    lambda_ : float, default 300.0
        Smoothness weight (must be large enough to spread a sample over its footprint).
    sigma_color : float, default 1.5
        Range sigma on the 8-bit display guide (0-255 units). The tuned value is small:
        on sparse input any weak colour edge should stop the propagation; on grainy
        plates raise it (the propagation then leaks less than it blurs).
    lambda_attenuation : float, default 0.25
        Lambda reduction per iteration (OpenCV's recommended value).
    num_iter : int, default 3
        Number of separable passes.
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    Min, D., Choi, S., Lu, J., Ham, B., Sohn, K., Do, M. N. (2014). Fast global image
    smoothing based on weighted least squares. IEEE TIP 23(12).
    """
    rgb, depth = check_inputs(rgb, depth)
    lam = check_number("lambda_", lambda_, low=0, low_open=True)
    sc = check_number("sigma_color", sigma_color, low=0, low_open=True)
    att = check_number("lambda_attenuation", lambda_attenuation, low=0, high=1)
    it = check_number("num_iter", num_iter, low=1, integer=True)
    shape = rgb.shape[:2]
    base, _, valid, far = base_depth(depth, shape, _hole(hole_radius))
    # subtract a reference so that the normalised ratio is well conditioned in metres
    ref = float(np.nanmedian(depth))
    wd, w = _splat(np.where(valid, depth - ref, 0.0), valid, shape)
    src = np.dstack([wd, w]).astype(np.float32)
    guide = _guide_u8(display_guide(rgb))
    sm = cv2.ximgproc.fastGlobalSmootherFilter(
        guide, src, lam, sc, lambda_attenuation=att, num_iter=it
    )
    num, den = sm[..., 0], sm[..., 1]
    ok = den > 1e-6
    out = np.where(ok, num / np.where(ok, den, 1.0) + ref, base)
    return finish(out, far)


# --------------------------------------------------------------------------------------
# fast bilateral solver


def _bilateral_grid(guide, sigma_spatial, sigma_luma, sigma_chroma):
    """Simplified bilateral grid of Barron & Poole (2016): splat indices and blur."""
    H, W = guide.shape[:2]
    yuv = cv2.cvtColor(guide, cv2.COLOR_RGB2YUV).astype(np.float64)  # 8-bit guide: 0-255
    yy, xx = np.mgrid[0:H, 0:W]
    coords = [
        np.floor(xx / sigma_spatial + 0.5),
        np.floor(yy / sigma_spatial + 0.5),
        np.floor(yuv[..., 0] / sigma_luma + 0.5),
        np.floor(yuv[..., 1] / sigma_chroma + 0.5),
        np.floor(yuv[..., 2] / sigma_chroma + 0.5),
    ]
    key = np.zeros(H * W, np.int64)
    strides = []
    stride = 1
    for c in coords:
        c = c.astype(np.int64).ravel()
        c = c - c.min() + 1  # leave room for the -1 neighbour
        key += c * stride
        strides.append(stride)
        stride *= int(c.max()) + 2
    uniq, idx = np.unique(key, return_inverse=True)
    nv = uniq.size
    npix = H * W
    splat = sp.csr_matrix((np.ones(npix), (idx.ravel(), np.arange(npix))), shape=(nv, npix))
    rows, cols = [], []
    for s in strides:
        for off in (-s, s):
            nk = uniq + off
            pos = np.searchsorted(uniq, nk)
            pos = np.minimum(pos, nv - 1)
            hit = uniq[pos] == nk
            rows.append(np.nonzero(hit)[0])
            cols.append(pos[hit])
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    blur = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(nv, nv))
    blur = blur + sp.identity(nv, format="csr") * (2.0 * len(strides))
    return splat, blur, idx.ravel()


def _bistochastize(splat, blur, iters=10):
    m = np.asarray(splat.sum(axis=1)).ravel()
    n = np.ones_like(m)
    for _ in range(iters):
        n = np.sqrt(n * m / (blur @ n))
    return m, n


def fbs(
    rgb,
    depth,
    *,
    sigma_spatial=8.0,
    sigma_luma=4.0,
    sigma_chroma=4.0,
    lambda_=32.0,
    bump_sigma=0.2,
    num_iter=25,
    hole_radius=HOLE_RADIUS,
):
    """Fast bilateral solver (Barron & Poole 2016) of the bicubic base.

    Solves ``min_x lambda/2 sum_ij W_ij (x_i - x_j)^2 + sum_i c_i (x_i - t_i)^2`` with the
    bilateral affinity ``W`` factorised on a simplified bilateral grid (splat, blur,
    slice; bistochastised), i.e. ``A y = b`` with
    ``A = lambda (D_m - D_n B D_n) + diag(S c)``, ``b = S (c . t)`` (Barron & Poole),
    by Jacobi-preconditioned conjugate gradients. The target ``t`` is the
    bicubic base and the confidence ``c`` a Gaussian bump per valid sample (sigma
    ``bump_sigma`` sample spacings, peak at the sample centre; zero over invalid
    samples), as in their depth super-resolution experiment. The grid lives in
    (x, y, Y, U, V) of the 8-bit display guide. Own numpy/scipy implementation: the
    OpenCV one needs a build with Eigen, which the wheels lack.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    sigma_spatial : float, default 8.0
        Grid spacing in RGB pixels.
    sigma_luma, sigma_chroma : float, default 4.0, 4.0
        Grid spacing in luma / chroma of the 8-bit display guide (0-255 units).
    lambda_ : float, default 32.0
        Smoothness weight.
    bump_sigma : float, default 0.2
        Width of the per-sample confidence bump, in sample spacings.
    num_iter : int, default 25
        Conjugate-gradient iterations.
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    Barron, J. T., Poole, B. (2016). The fast bilateral solver. ECCV (the bilateral-space
    problem, bistochastisation, and the depth super-resolution experiment).
    """
    rgb, depth = check_inputs(rgb, depth)
    ss = check_number("sigma_spatial", sigma_spatial, low=0, low_open=True)
    sl = check_number("sigma_luma", sigma_luma, low=0, low_open=True)
    sch = check_number("sigma_chroma", sigma_chroma, low=0, low_open=True)
    lam = check_number("lambda_", lambda_, low=0, low_open=True)
    bs = check_number("bump_sigma", bump_sigma, low=0, low_open=True)
    it = check_number("num_iter", num_iter, low=1, integer=True)
    shape = rgb.shape[:2]
    H, W = shape
    h, w = depth.shape
    base, _, valid, far = base_depth(depth, shape, _hole(hole_radius))
    # confidence: Gaussian bump around the nearest sample centre, zero on invalid samples
    fy = pixel_to_sample(H, h)
    fx = pixel_to_sample(W, w)
    iy = np.clip(np.floor(fy + 0.5).astype(np.intp), 0, h - 1)
    ix = np.clip(np.floor(fx + 0.5).astype(np.intp), 0, w - 1)
    by = np.exp(-((fy - iy) ** 2) / (2 * bs**2))
    bx = np.exp(-((fx - ix) ** 2) / (2 * bs**2))
    conf = (by[:, None] * bx[None, :]) * valid[iy[:, None], ix[None, :]]
    ref = float(np.nanmedian(depth))
    t = (base.astype(np.float64) - ref).ravel()
    c = conf.ravel()
    guide = _guide_u8(display_guide(rgb))
    splat, blur, idx = _bilateral_grid(guide, ss, sl, sch)
    m, n = _bistochastize(splat, blur)
    sc = splat @ c
    sct = splat @ (c * t)
    dn = sp.diags(n)
    A = lam * (sp.diags(m) - dn @ blur @ dn) + sp.diags(sc)
    diag = A.diagonal()
    M = sp.diags(1.0 / np.maximum(diag, 1e-12))
    y0 = np.where(sc > 1e-12, sct / np.maximum(sc, 1e-12), (splat @ t) / np.maximum(m, 1))
    y, _ = cg(A, sct, x0=y0, rtol=1e-5, maxiter=it, M=M)
    out = (y[idx] + ref).reshape(shape)
    return finish(out, far)


# --------------------------------------------------------------------------------------
# anisotropic TGV-L2 (Ferstl et al. 2013), preconditioned primal-dual


@njit(cache=True, fastmath=True, inline="always")
def _tgv_dual_px(
    ux, uy, e1, e2, e3, e4, y, x, v1b, v2b, ta, tb, tc, p1, p2, q1, q2, q3, q4, tpx, tpy
):  # pragma: no cover
    """One pixel of :func:`_tgv_dual` given the forward differences of ub and vb."""
    gx = ux - v1b[y, x]
    gy = uy - v2b[y, x]
    a = ta[y, x]
    b = tb[y, x]
    c = tc[y, x]
    ac = abs(c)
    n1 = p1[y, x] + (a * gx + c * gy) / (3.0 * (a + ac) + 1e-6)
    n2 = p2[y, x] + (c * gx + b * gy) / (3.0 * (b + ac) + 1e-6)
    nrm = n1 * n1 + n2 * n2
    if nrm > 1.0:
        nrm = 1.0 / math.sqrt(nrm)
        n1 *= nrm
        n2 *= nrm
    p1[y, x] = n1
    p2[y, x] = n2
    tpx[y, x] = a * n1 + c * n2
    tpy[y, x] = c * n1 + b * n2
    m1 = q1[y, x] + 0.5 * e1
    m2 = q2[y, x] + 0.5 * e2
    m3 = q3[y, x] + 0.5 * e3
    m4 = q4[y, x] + 0.5 * e4
    nrm = m1 * m1 + m2 * m2 + m3 * m3 + m4 * m4
    if nrm > 1.0:
        nrm = 1.0 / math.sqrt(nrm)
        m1 *= nrm
        m2 *= nrm
        m3 *= nrm
        m4 *= nrm
    q1[y, x] = m1
    q2[y, x] = m2
    q3[y, x] = m3
    q4[y, x] = m4


@njit(parallel=True, cache=True, fastmath=True)
def _tgv_dual(ub, v1b, v2b, ta, tb, tc, p1, p2, q1, q2, q3, q4, tpx, tpy):  # pragma: no cover
    """Dual ascent + projection for p (first order) and q (second order); also T p.

    Diagonal preconditioning (Pock & Chambolle 2011, alpha = 1): the step of each dual
    row is 1 / (sum of |entries| of that row of K), so the alphas cancel: p steps by
    1 / (3 (|a| + |c|)) (resp. 3 (|b| + |c|)) and q by 1 / 2. T^(1/2) = [[a, c], [c, b]]
    is positive semi-definite (a, b >= 0).
    """
    H, W = ub.shape
    for y in prange(H):
        if y < H - 1:
            for x in range(W - 1):
                _tgv_dual_px(
                    ub[y, x + 1] - ub[y, x], ub[y + 1, x] - ub[y, x],
                    v1b[y, x + 1] - v1b[y, x], v2b[y + 1, x] - v2b[y, x],
                    v1b[y + 1, x] - v1b[y, x], v2b[y, x + 1] - v2b[y, x],
                    y, x, v1b, v2b, ta, tb, tc, p1, p2, q1, q2, q3, q4, tpx, tpy,
                )
            x = W - 1
            _tgv_dual_px(
                0.0, ub[y + 1, x] - ub[y, x], 0.0, v2b[y + 1, x] - v2b[y, x],
                v1b[y + 1, x] - v1b[y, x], 0.0,
                y, x, v1b, v2b, ta, tb, tc, p1, p2, q1, q2, q3, q4, tpx, tpy,
            )
        else:
            for x in range(W):
                if x < W - 1:
                    ux = ub[y, x + 1] - ub[y, x]
                    e1 = v1b[y, x + 1] - v1b[y, x]
                    e4 = v2b[y, x + 1] - v2b[y, x]
                else:
                    ux = 0.0
                    e1 = 0.0
                    e4 = 0.0
                _tgv_dual_px(
                    ux, 0.0, e1, 0.0, 0.0, e4,
                    y, x, v1b, v2b, ta, tb, tc, p1, p2, q1, q2, q3, q4, tpx, tpy,
                )


@njit(cache=True, fastmath=True, inline="always")
def _tgv_primal_px(
    dp, d1, d2, y, x, u, v1, v2, ub, v1b, v2b, ta, tb, tc, tpx, tpy, wd, w, a1, a0, tu
):  # pragma: no cover
    """One pixel of :func:`_tgv_primal` given div(T p) and div(q)."""
    uo = u[y, x]
    un = (uo + tu * (a1 * dp + wd[y, x])) / (1.0 + tu * w[y, x])
    u[y, x] = un
    ub[y, x] = 2.0 * un - uo
    ac = abs(tc[y, x])
    vo = v1[y, x]
    vn = vo + (a1 * tpx[y, x] + a0 * d1) / (a1 * (ta[y, x] + ac) + 4.0 * a0)
    v1[y, x] = vn
    v1b[y, x] = 2.0 * vn - vo
    vo = v2[y, x]
    vn = vo + (a1 * tpy[y, x] + a0 * d2) / (a1 * (tb[y, x] + ac) + 4.0 * a0)
    v2[y, x] = vn
    v2b[y, x] = 2.0 * vn - vo


@njit(cache=True, inline="always")
def _bdiff(f, y, x, H, W, axis):  # pragma: no cover
    """Backward difference = -(forward difference)^T, Neumann boundary (edges only)."""
    if axis == 1:
        if x == 0:
            return f[y, 0]
        if x == W - 1:
            return -f[y, W - 2]
        return f[y, x] - f[y, x - 1]
    if y == 0:
        return f[0, x]
    if y == H - 1:
        return -f[H - 2, x]
    return f[y, x] - f[y - 1, x]


@njit(parallel=True, cache=True, fastmath=True)
def _tgv_primal(
    u, v1, v2, ub, v1b, v2b, ta, tb, tc, tpx, tpy, q1, q2, q3, q4, wd, w, a1, a0
):  # pragma: no cover
    """Primal descent for u (with the prox of the weighted L2 data term) and v."""
    H, W = u.shape
    # column abs-sum of K for u (its own p rows and the left / upper neighbours' rows):
    # a + b = 1 + e and |c| <= (1 - e) / 2 give <= (2 + (1 + sqrt 2)) a1 < 4.5 a1
    tu = 1.0 / (4.5 * a1)
    for y in prange(H):
        if 0 < y < H - 1:
            for x in range(1, W - 1):
                dp = tpx[y, x] - tpx[y, x - 1] + tpy[y, x] - tpy[y - 1, x]
                d1 = q1[y, x] - q1[y, x - 1] + q3[y, x] - q3[y - 1, x]
                d2 = q4[y, x] - q4[y, x - 1] + q2[y, x] - q2[y - 1, x]
                _tgv_primal_px(
                    dp, d1, d2, y, x, u, v1, v2, ub, v1b, v2b, ta, tb, tc, tpx, tpy,
                    wd, w, a1, a0, tu,
                )
        # border pixels (whole first / last row, first / last column) with the branches
        if 0 < y < H - 1:
            for x in (0, W - 1):
                dp = _bdiff(tpx, y, x, H, W, 1) + _bdiff(tpy, y, x, H, W, 0)
                d1 = _bdiff(q1, y, x, H, W, 1) + _bdiff(q3, y, x, H, W, 0)
                d2 = _bdiff(q4, y, x, H, W, 1) + _bdiff(q2, y, x, H, W, 0)
                _tgv_primal_px(
                    dp, d1, d2, y, x, u, v1, v2, ub, v1b, v2b, ta, tb, tc, tpx, tpy,
                    wd, w, a1, a0, tu,
                )
        else:
            for x in range(W):
                dp = _bdiff(tpx, y, x, H, W, 1) + _bdiff(tpy, y, x, H, W, 0)
                d1 = _bdiff(q1, y, x, H, W, 1) + _bdiff(q3, y, x, H, W, 0)
                d2 = _bdiff(q4, y, x, H, W, 1) + _bdiff(q2, y, x, H, W, 0)
                _tgv_primal_px(
                    dp, d1, d2, y, x, u, v1, v2, ub, v1b, v2b, ta, tb, tc, tpx, tpy,
                    wd, w, a1, a0, tu,
                )


def _tensor(gray, beta, gamma):
    """Anisotropic diffusion tensor T^(1/2) = exp(-beta |grad I|^gamma) n n^T + n_p n_p^T."""
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    mag = np.sqrt(gx * gx + gy * gy)
    nx = np.where(mag > 1e-6, gx / np.maximum(mag, 1e-6), 1.0).astype(np.float32)
    ny = np.where(mag > 1e-6, gy / np.maximum(mag, 1e-6), 0.0).astype(np.float32)
    e = np.exp(-beta * np.power(mag, gamma)).astype(np.float32)
    ta = e * nx * nx + ny * ny
    tb = e * ny * ny + nx * nx
    tc = (e - 1.0) * nx * ny
    return ta.astype(np.float32), tb.astype(np.float32), tc.astype(np.float32)


def tgv(
    rgb,
    depth,
    *,
    alpha0=0.5,
    alpha1=1.2,
    lambda_=400.0,
    beta=120.0,
    gamma=0.85,
    num_iter=100,
    hole_radius=HOLE_RADIUS,
):
    """Image-guided depth upsampling by anisotropic total generalized variation.

    Minimises (the TGV-L2 model of Ferstl et al. 2013)::

        min_{u,v}  alpha1 |T^(1/2) (grad u - v)|_1 + alpha0 |grad v|_1
                   + sum_i w_i / 2 (u_i - D_i)^2

    on the full RGB raster, with ``T^(1/2) = exp(-beta |grad I|^gamma) n n^T + n_p n_p^T``
    the anisotropic diffusion tensor of the guide luma ``I`` (``n`` its gradient
    direction), ``D`` the valid samples splatted bilinearly at their centres
    with weights ``w = lambda_ x`` splat weight (zero elsewhere and over invalid samples).
    Depth is normalised to [0, 1] over the frame's valid range, as in the paper. Solved
    by the diagonally preconditioned primal-dual algorithm (Pock & Chambolle 2011) for a
    fixed ``num_iter`` iterations, started from the bicubic base (``u``) and its gradient
    (``v``), so the iterations refine rather than build the solution.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    alpha0 : float, default 0.5
        Weight of the second-order term ``|grad v|``.
    alpha1 : float, default 1.2
        Weight of the first-order term ``|T^(1/2)(grad u - v)|``.
    lambda_ : float, default 400.0
        Data weight at the sample positions.
    beta, gamma : float, default 120.0, 0.85
        Tensor parameters; ``|grad I|`` is the per-pixel central-difference gradient
        (Sobel / 8) of the display-encoded luma in [0, 1).
    num_iter : int, default 100
        Primal-dual iterations (fixed count; about 40-70 ms each on a 1080p frame).

    Notes
    -----
    Ferstl et al.'s published setting (alpha0 = 17, alpha1 = 1.2, lambda = 40,
    beta = 9, gamma = 0.85; up to 8x upsampling, ~1000 iterations) over-smooths here:
    at 12x only 1 pixel in 144 carries data and the iteration budget is fixed, so the
    tuned setting trusts the data more (small alpha0, large lambda) and makes the
    tensor edge-stop stronger. The iterations from the bicubic start are not converged:
    on the development plate RMSE is 40.0 / 38.8 / 38.0 / 38.7 mm after 50 / 100 / 150 /
    250 iterations (bicubic: 41.0 mm); 100 keeps a 1080p frame within a few seconds.
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    Ferstl, D., Reinbacher, C., Ranftl, R., Ruether, M., Bischof, H. (2013). Image guided
    depth upsampling using anisotropic total generalized variation. ICCV.
    Pock, T., Chambolle, A. (2011). Diagonal preconditioning for first order primal-dual
    algorithms in convex optimization. ICCV (the alpha = 1 preconditioner).
    Hach et al. (2016), Table 1 ("TGV [8]").
    """
    rgb, depth = check_inputs(rgb, depth)
    a0 = check_number("alpha0", alpha0, low=0, low_open=True)
    a1 = check_number("alpha1", alpha1, low=0, low_open=True)
    lam = check_number("lambda_", lambda_, low=0, low_open=True)
    be = check_number("beta", beta, low=0)
    ga = check_number("gamma", gamma, low=0, low_open=True)
    it = check_number("num_iter", num_iter, low=0, integer=True)
    shape = rgb.shape[:2]
    base, _, valid, far = base_depth(depth, shape, _hole(hole_radius))
    dv = depth[valid]
    dmin, dmax = float(dv.min()), float(dv.max())
    span = dmax - dmin
    if span <= 0.0 or it == 0:
        return finish(base, far)
    wd, w = _splat(np.where(valid, (depth - dmin) / span, 0.0), valid, shape)
    w = (lam * w).astype(np.float32)
    wd = (lam * wd).astype(np.float32)  # = w * D
    ta, tb, tc = _tensor(_luma(display_guide(rgb)), be, ga)
    u = ((base - dmin) / span).astype(np.float32)
    v1 = np.zeros_like(u)
    v2 = np.zeros_like(u)
    v1[:, :-1] = u[:, 1:] - u[:, :-1]
    v2[:-1, :] = u[1:, :] - u[:-1, :]
    ub, v1b, v2b = u.copy(), v1.copy(), v2.copy()
    p1 = np.zeros_like(u)
    p2 = np.zeros_like(u)
    q1, q2, q3, q4 = (np.zeros_like(u) for _ in range(4))
    tpx = np.zeros_like(u)
    tpy = np.zeros_like(u)
    a1f, a0f = np.float32(a1), np.float32(a0)
    for _ in range(it):
        _tgv_dual(ub, v1b, v2b, ta, tb, tc, p1, p2, q1, q2, q3, q4, tpx, tpy)
        _tgv_primal(u, v1, v2, ub, v1b, v2b, ta, tb, tc, tpx, tpy, q1, q2, q3, q4, wd, w, a1f, a0f)
    out = u * span + dmin
    return finish(out, far)


# --------------------------------------------------------------------------------------
# SDIS: superpixel plane fitting + MRF smoothing (Soh et al. 2012)


def _slic(guide, region_size, ruler, iterations):
    lab = cv2.cvtColor(guide, cv2.COLOR_RGB2Lab)
    lab = cv2.GaussianBlur(lab, (3, 3), 0)
    s = cv2.ximgproc.createSuperpixelSLIC(lab, cv2.ximgproc.SLIC, int(region_size), float(ruler))
    s.iterate(int(iterations))
    s.enforceLabelConnectivity(25)
    return s.getLabels().astype(np.int32), lab


def _weighted_median(labels, values, weights, n):
    """Weighted median of ``values`` per label (labels in [0, n)); NaN for empty labels."""
    order = np.lexsort((values, labels))
    lab, val, wt = labels[order], values[order], weights[order]
    cw = np.cumsum(wt)
    tot = np.bincount(lab, weights=wt, minlength=n)
    start = np.concatenate([[0.0], np.cumsum(tot)[:-1]])
    half = start[lab] + 0.5 * tot[lab]
    res = np.full(n, np.nan)
    # first element per label whose cumulative weight reaches half of its label's total
    hit = cw >= half
    first = np.full(n, -1)
    idx = np.nonzero(hit)[0]
    l_hit = lab[idx]
    # keep the first hit of each label
    uniq, pos = np.unique(l_hit, return_index=True)
    first[uniq] = idx[pos]
    ok = first >= 0
    res[ok] = val[first[ok]]
    return res


def _fit_planes(lab, X, Y, Z, prior, n, ridge, iters, scale_floor):
    """Robust planes ``z = a X + b Y + c`` per label (Tukey-biweight IRLS).

    ``prior`` weights each point; the robust scale is the weighted MAD of the residuals
    (floored at ``scale_floor``); the slopes carry a ridge penalty ``ridge``. Returns the
    plane parameters (n, 3) and the robust weight sum per label (0 = no data).
    """
    theta = np.zeros((n, 3))
    med = _weighted_median(lab, Z, prior, n)
    theta[:, 2] = np.nan_to_num(med)
    conf = np.zeros(n)
    for _ in range(iters):
        res = Z - (theta[lab, 0] * X + theta[lab, 1] * Y + theta[lab, 2])
        mad = _weighted_median(lab, np.abs(res), prior, n)
        scale = np.maximum(1.4826 * np.nan_to_num(mad), scale_floor)[lab]
        r = res / (4.685 * scale)
        wt = prior * np.where(np.abs(r) < 1.0, (1.0 - r * r) ** 2, 0.0)

        def acc(a):
            return np.bincount(lab, weights=a, minlength=n)

        sw, sx, sy = acc(wt), acc(wt * X), acc(wt * Y)
        A = np.empty((n, 3, 3))
        A[:, 0, 0] = acc(wt * X * X) + ridge
        A[:, 0, 1] = A[:, 1, 0] = acc(wt * X * Y)
        A[:, 0, 2] = A[:, 2, 0] = sx
        A[:, 1, 1] = acc(wt * Y * Y) + ridge
        A[:, 1, 2] = A[:, 2, 1] = sy
        A[:, 2, 2] = sw
        rhs = np.stack([acc(wt * X * Z), acc(wt * Y * Z), acc(wt * Z)], axis=1)
        good = sw > 1e-9
        theta[good] = np.linalg.solve(A[good], rhs[good][..., None])[..., 0]
        conf = sw
    return theta, conf


def _adjacency(labels, n):
    """Superpixel adjacency as (s, t, boundary length) with s < t."""
    a = np.concatenate([labels[:, :-1].ravel(), labels[:-1, :].ravel()])
    b = np.concatenate([labels[:, 1:].ravel(), labels[1:, :].ravel()])
    m = a != b
    s = np.minimum(a[m], b[m]).astype(np.int64)
    t = np.maximum(a[m], b[m]).astype(np.int64)
    key, cnt = np.unique(s * n + t, return_counts=True)
    return key // n, key % n, cnt.astype(np.float64)


def sdis(
    rgb,
    depth,
    *,
    region_size=16,
    ruler=15.0,
    slic_iterations=10,
    ridge=1.0,
    base_weight=0.3,
    sigma_footprint=5.0,
    smoothness=4.0,
    sigma_color=8.0,
    sigma_depth=0.05,
    mrf_iterations=30,
    hole_radius=HOLE_RADIUS,
):
    """Superpixel-based depth super-resolution (Soh et al. 2012): SLIC planes + MRF.

    1. SLIC superpixels (``cv2.ximgproc``, Achanta et al. 2012) on CIE L*a*b* of the
       display guide.
    2. Every valid sample is assigned to the superpixel under its centre; per superpixel
       a plane ``z = a x + b y + c`` (x, y in sample units) is fitted robustly to its
       samples (Tukey biweight IRLS, scale from the weighted MAD, slopes
       ridge-regularised with ``ridge`` so one or two samples give a fronto-parallel
       plane); mixed (flying) samples at edges are down-weighted as outliers and by
       the colour mismatch between their footprint and the superpixel. The
       bicubic base, read on a sub-grid of about four points per sample footprint, adds
       weak pseudo-samples (``base_weight`` per footprint in total), so that a
       superpixel without a sample centre (small or thin regions) still gets a plane
       from the interpolated depth over its own area -- as Soh et al. fit planes to the
       initially interpolated depth.
    3. A Gaussian MRF over the plane parameters smooths neighbouring superpixels
       (the MRF stage of Soh et al., here Gaussian): Jacobi updates of
       ``theta_s = (n_s theta^_s + mu sum_t w_st theta_t) / (n_s + mu sum_t w_st)``
       with ``n_s`` the robust sample weight of ``s``, ``w_st`` the shared boundary
       length times ``exp(-|c_s - c_t|^2 / 2 sigma_color^2)`` (mean Lab colours) times
       ``exp(-dz^2 / 2 sigma_depth^2)`` (``dz`` the two planes' depth difference at the
       boundary midpoint, re-evaluated every iteration: an edge-preserving, iteratively
       reweighted MRF). Superpixels without samples take their neighbours' planes.
    4. Each pixel takes its superpixel's plane, clipped to the valid sample range.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear guide.
    depth : ndarray, (h, w) float
        Registered ToF depth, metres, NaN = invalid.
    region_size : int, default 16
        SLIC superpixel size, RGB pixels.
    ruler : float, default 15.0
        SLIC compactness.
    slic_iterations : int, default 10
        SLIC iterations.
    ridge : float, default 1.0
        Ridge weight on the plane slopes (sample units).
    base_weight : float, default 0.3
        Total weight of the bicubic pseudo-samples per sample footprint (a real sample
        weighs up to 1); 0 fits the samples only.
    sigma_footprint : float, default 5.0
        A sample weighs ``exp(-|c_q - c_s|^2 / 2 sigma_footprint^2)``, ``c_q`` the mean
        CIE L*a*b* colour over its footprint and ``c_s`` its superpixel's mean colour,
        so mixed samples straddling a colour edge count less; 0 disables.
    smoothness : float, default 4.0
        MRF smoothness ``mu`` (per unit boundary length / region_size).
    sigma_color : float, default 8.0
        Colour similarity sigma between neighbours (CIE L*a*b* units).
    sigma_depth : float, default 0.05
        Depth discontinuity sigma between neighbouring planes, metres.
    mrf_iterations : int, default 30
        Jacobi iterations of the MRF.
    hole_radius : int, default 4
        See :mod:`depthkey.upscale.interp`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad input arrays or parameter values.

    References
    ----------
    Soh, Y., Sim, J.-Y., Kim, C.-S., Lee, S.-U. (2012). Superpixel-based depth image
    super-resolution. Proc. SPIE 8290, Three-Dimensional Image Processing and
    Applications II.
    Achanta, R. et al. (2012). SLIC superpixels compared to state-of-the-art superpixel
    methods. IEEE TPAMI 34(11).
    Hach et al. (2016), Table 1 ("SDIS [35]").
    """
    rgb, depth = check_inputs(rgb, depth)
    rs = check_number("region_size", region_size, low=2, integer=True)
    ru = check_number("ruler", ruler, low=0, low_open=True)
    si = check_number("slic_iterations", slic_iterations, low=1, integer=True)
    rid = check_number("ridge", ridge, low=0)
    bw = check_number("base_weight", base_weight, low=0)
    sf = check_number("sigma_footprint", sigma_footprint, low=0)
    mu = check_number("smoothness", smoothness, low=0)
    sc = check_number("sigma_color", sigma_color, low=0, low_open=True)
    sd = check_number("sigma_depth", sigma_depth, low=0, low_open=True)
    mi = check_number("mrf_iterations", mrf_iterations, low=0, integer=True)
    shape = rgb.shape[:2]
    H, W = shape
    h, w = depth.shape
    base, _, valid, far = base_depth(depth, shape, _hole(hole_radius))
    guide = display_guide(rgb)
    labels, lab_img = _slic(guide, rs, ru, si)
    n = int(labels.max()) + 1

    flat = labels.ravel().astype(np.int64)
    cnt = np.bincount(flat, minlength=n).astype(np.float64)
    fx = pixel_to_sample(W, w)  # pixel centres in sample units
    fy = pixel_to_sample(H, h)
    gx = np.broadcast_to(fx[None, :], shape).ravel()
    gy = np.broadcast_to(fy[:, None], shape).ravel()
    cxs = np.bincount(flat, weights=gx, minlength=n) / np.maximum(cnt, 1)
    cys = np.bincount(flat, weights=gy, minlength=n) / np.maximum(cnt, 1)
    colour = np.stack(
        [np.bincount(flat, weights=lab_img[..., k].ravel(), minlength=n) for k in range(3)], 1
    ) / np.maximum(cnt, 1)[:, None]

    # valid samples -> the superpixel under their centre, weighted by how well the mean
    # colour of their footprint matches the superpixel (mixed edge samples weigh less) ...
    ii, jj = np.nonzero(valid)
    py = np.clip(np.floor((ii + 0.5) * (H / h)).astype(np.intp), 0, H - 1)
    px = np.clip(np.floor((jj + 0.5) * (W / w)).astype(np.intp), 0, W - 1)
    slab0 = labels[py, px].astype(np.int64)
    if sf > 0:
        fp = cv2.resize(lab_img, (w, h), interpolation=cv2.INTER_AREA)[ii, jj]
        wfp = np.exp(-np.sum((fp - colour[slab0]) ** 2, axis=1) / (2 * sf**2))
    else:
        wfp = np.ones(ii.size)
    pts_lab = [slab0]
    pts_x, pts_y = [jj.astype(np.float64)], [ii.astype(np.float64)]
    pts_z, pts_w = [depth[ii, jj].astype(np.float64)], [wfp]
    # ... plus the bicubic base on a sub-grid as weak pseudo-samples, so superpixels
    # without a sample centre (thin or small regions) still get a plane of their own
    if bw > 0:
        step = max(1, int(round(0.5 * W / w)))
        sy_, sx_ = np.mgrid[step // 2 : H : step, step // 2 : W : step]
        sy_, sx_ = sy_.ravel(), sx_.ravel()
        per_footprint = max(1.0, (W / w) * (H / h) / step**2)
        pts_lab.append(labels[sy_, sx_].astype(np.int64))
        pts_x.append(fx[sx_])
        pts_y.append(fy[sy_])
        pts_z.append(base[sy_, sx_].astype(np.float64))
        pts_w.append(np.full(sy_.size, bw / per_footprint))
    slab = np.concatenate(pts_lab)
    X, Y, Z, prior = (np.concatenate(v) for v in (pts_x, pts_y, pts_z, pts_w))
    # fit about each superpixel's centroid (numerics), then express globally
    noise_floor = 0.005  # metres: the robust scale never drops below 5 mm
    theta_l, conf = _fit_planes(
        slab, X - cxs[slab], Y - cys[slab], Z, prior, n, rid, 4, noise_floor
    )
    has = conf > 1e-9
    theta = theta_l.copy()
    theta[:, 2] = theta_l[:, 2] - theta_l[:, 0] * cxs - theta_l[:, 1] * cys
    theta[~has] = 0.0

    # Gaussian MRF over the plane parameters, edge-preserving reweighting (Jacobi)
    s_idx, t_idx, blen = _adjacency(labels, n)
    dc2 = np.sum((colour[s_idx] - colour[t_idx]) ** 2, axis=1)
    w_col = (blen / rs) * np.exp(-dc2 / (2 * sc**2))
    mx = 0.5 * (cxs[s_idx] + cxs[t_idx])
    my = 0.5 * (cys[s_idx] + cys[t_idx])
    theta_hat = theta.copy()
    known = has.copy()
    for _ in range(mi):
        zs = theta[s_idx, 0] * mx + theta[s_idx, 1] * my + theta[s_idx, 2]
        zt = theta[t_idx, 0] * mx + theta[t_idx, 1] * my + theta[t_idx, 2]
        both = known[s_idx] & known[t_idx]
        wst = w_col * np.where(both, np.exp(-((zs - zt) ** 2) / (2 * sd**2)), 1.0)
        ws = wst * known[t_idx]  # s hears t only if t has a plane, and vice versa
        wt_ = wst * known[s_idx]
        wsum = np.bincount(s_idx, weights=ws, minlength=n) + np.bincount(
            t_idx, weights=wt_, minlength=n
        )
        acc = np.stack(
            [
                np.bincount(s_idx, weights=ws * theta[t_idx, k], minlength=n)
                + np.bincount(t_idx, weights=wt_ * theta[s_idx, k], minlength=n)
                for k in range(3)
            ],
            1,
        )
        num = conf[:, None] * theta_hat + mu * acc
        den = conf + mu * wsum
        upd = den > 1e-12
        theta = np.where(upd[:, None], num / np.where(upd, den, 1.0)[:, None], theta)
        known = known | upd
    out = (theta[flat, 0] * gx + theta[flat, 1] * gy + theta[flat, 2]).reshape(shape)
    dv = depth[valid]
    out = np.clip(out, float(dv.min()), float(dv.max()))
    out = np.where(known[labels], out, base)
    return finish(out, far)
