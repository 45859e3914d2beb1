"""Registration of the ToF depth raster to the RGB raster.

:func:`register_depth` maps every ToF sample into RGB pixel coordinates by the plate's
calibration and builds the naive dense base at the RGB raster (the "common base" of Hach et
al., nearest / bilinear / bicubic).

* ``coaxial`` and ``homography`` rigs (monocular, shared lens) map pixels to pixels; the
  mapping is invertible, so the dense base samples the ToF raster at every RGB pixel's
  pre-image (the ToF lens distortion is applied in the inverse direction exactly).
* ``two-lens`` rigs back-project each ToF pixel with its depth (ToF intrinsics and
  distortion), transform by ``rgb_from_tof`` and project with the RGB intrinsics and
  distortion. A z-buffer of every sample's projected footprint keeps the nearer surface:
  samples hidden behind a nearer one are dropped. The survivors are gathered on the aligned
  low-resolution grid, from which the dense base is interpolated.

Coordinates are continuous pixel coordinates with pixel centres at +0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .calib import Calibration
from .errors import ParameterError

__all__ = ["Registration", "register_depth", "measured_raster", "raster_shift", "shift_raster", "TofRasterMaps",
           "tof_raster_maps", "distort", "undistort", "REGISTER_BASES"]

REGISTER_BASES = ("nearest", "bilinear", "bicubic")


@dataclass
class Registration:
    """ToF samples in RGB geometry.

    Attributes
    ----------
    points : (N, 2) float64
        Position of every ToF sample in RGB pixel coordinates (x, y), N = h * w in raster order.
    depth : (N,) float32
        Depth in metres along the RGB camera's axis (for two-lens rigs, after the transform).
    valid : (N,) bool
        Sample measured, inside the RGB raster and not occluded.
    grid : (h, w) float32
        The registered depth on the aligned low-resolution grid: sample (i, j) sits at RGB
        pixel ((j + 0.5) * W / w, (i + 0.5) * H / h). This is what the upscalers take.
    base : (H, W) float32 or None
        The dense naive base at the RGB raster (NaN where no valid sample reaches).
    rgb_size : (W, H)
    confidence : (h, w) float32 or None
        The ToF confidence on the aligned grid, taken from the same sample as ``grid`` (only when
        :func:`register_depth` was given one).
    """

    points: np.ndarray
    depth: np.ndarray
    valid: np.ndarray
    grid: np.ndarray
    base: np.ndarray | None
    rgb_size: tuple[int, int]
    confidence: np.ndarray | None = None


# ---------------------------------------------------------------------------- lens model


def distort(xn: np.ndarray, yn: np.ndarray, coeffs) -> tuple[np.ndarray, np.ndarray]:
    """Brown-Conrady distortion of normalized coordinates (k1 k2 p1 p2 k3, OpenCV's model)."""
    k1, k2, p1, p2, k3 = (float(c) for c in coeffs)
    r2 = xn * xn + yn * yn
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    return xd, yd


def undistort(xd: np.ndarray, yd: np.ndarray, coeffs, *, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Invert :func:`distort` by Newton iterations on the 2x2 Jacobian (converges to ~1e-12)."""
    k1, k2, p1, p2, k3 = (float(c) for c in coeffs)
    x = np.array(xd, dtype=np.float64, copy=True)
    y = np.array(yd, dtype=np.float64, copy=True)
    if not any((k1, k2, p1, p2, k3)):
        return x, y
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
        fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
        fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
        j11 = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
        j12 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        j21 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        j22 = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
        det = j11 * j22 - j12 * j21
        dx = (fx * j22 - fy * j12) / det
        dy = (fy * j11 - fx * j21) / det
        x -= dx
        y -= dy
        if max(float(np.abs(dx).max(initial=0)), float(np.abs(dy).max(initial=0))) < 1e-13:
            break
    return x, y


def _apply_h(hm: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = hm[2, 0] * x + hm[2, 1] * y + hm[2, 2]
    return (hm[0, 0] * x + hm[0, 1] * y + hm[0, 2]) / w, (hm[1, 0] * x + hm[1, 1] * y + hm[1, 2]) / w


def _pix_to_norm(k: np.ndarray, u, v):
    return (u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1]


def _norm_to_pix(k: np.ndarray, x, y):
    return x * k[0, 0] + k[0, 2], y * k[1, 1] + k[1, 2]


def _tof_undistorted_pixels(calib: Calibration, u, v):
    if calib.tof_distortion is None or not np.any(calib.tof_distortion):
        return u, v
    xn, yn = _pix_to_norm(calib.tof_intrinsics, u, v)
    xu, yu = undistort(xn, yn, calib.tof_distortion)
    return _norm_to_pix(calib.tof_intrinsics, xu, yu)


def _tof_distorted_pixels(calib: Calibration, u, v):
    if calib.tof_distortion is None or not np.any(calib.tof_distortion):
        return u, v
    xn, yn = _pix_to_norm(calib.tof_intrinsics, u, v)
    xd, yd = distort(xn, yn, calib.tof_distortion)
    return _norm_to_pix(calib.tof_intrinsics, xd, yd)


def tof_to_rgb_points(calib: Calibration, tof_size, rgb_size, u, v, z=None):
    """Map ToF pixel coordinates (and depth, for two-lens rigs) to RGB pixel coordinates.

    Returns ``(x, y, z_rgb)``; ``z_rgb`` is the depth along the RGB axis (= ``z`` for shared-lens rigs).
    """
    if calib.model in ("coaxial", "homography"):
        uu, vv = _tof_undistorted_pixels(calib, u, v)
        x, y = _apply_h(calib.tof_to_rgb_homography(tof_size, rgb_size), uu, vv)
        return x, y, z
    # two-lens: back-project, transform, project
    xn, yn = _pix_to_norm(calib.tof_intrinsics, u, v)
    xu, yu = undistort(xn, yn, calib.tof_distortion)
    pts = np.stack([xu * z, yu * z, z, np.ones_like(z)], axis=0)
    q = calib.rgb_from_tof @ pts.reshape(4, -1)
    zr = q[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xr, yr = q[0] / zr, q[1] / zr
    xd, yd = distort(xr, yr, calib.rgb_distortion)
    px, py = _norm_to_pix(calib.rgb_intrinsics, xd, yd)
    return px, py, zr


# ---------------------------------------------------------------------------- translated rasters


def measured_raster(depth: np.ndarray, confidence: np.ndarray | None = None):
    """The ToF raster's measurements as the registration takes them: depth float32 with NaN for
    no measurement (non-finite or <= 0), and the confidence float32 with 0 there and for
    non-finite values (None stays None)."""
    z = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)
    if confidence is not None:
        confidence = np.nan_to_num(np.asarray(confidence, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        confidence = np.where(np.isfinite(z), confidence, np.float32(0.0))
    return z, confidence


def raster_shift(calib: Calibration, tof_size, rgb_size) -> tuple[int, int] | None:
    """Whole RGB pixels by which the ToF raster lies translated against the aligned grid.

    The aligned grid cuts the RGB raster into ``w x h`` cells of ``W / w x H / h`` pixels. On a
    shared-lens rig whose calibration maps the ToF raster by that same scale plus a translation
    (``homography`` ``[[W/w, 0, tx], [0, H/h, ty], [0, 0, 1]]`` within 0.1 %, no ToF lens
    distortion), every sample's footprint is a grid cell moved by ``(tx, ty)`` pixels. The
    registration's nearest remap onto the grid then moves each measured value by up to half a
    footprint, and edges with it; upscaling the ToF raster itself against the RGB raster moved by
    ``(round(tx), round(ty))`` (:func:`shift_raster`) keeps every footprint where it was measured,
    to within half an RGB pixel.

    Parameters
    ----------
    calib : Calibration
    tof_size, rgb_size : (width, height)

    Returns
    -------
    (ox, oy) : tuple of int, or None
        ``(0, 0)`` for a ``coaxial`` rig (a plain rescale); None when the mapping is anything but
        a translation at the grid's scale (a rotation, another scale, lens distortion, a two-lens
        rig): the registered grid is then what there is.
    """
    (w, h), (W, H) = (int(v) for v in tof_size), (int(v) for v in rgb_size)
    if calib.model == "coaxial":
        return (0, 0)
    if calib.model != "homography" or (calib.tof_distortion is not None and np.any(calib.tof_distortion)):
        return None
    hm = np.asarray(calib.homography, dtype=np.float64)
    if not np.isfinite(hm).all() or hm[2, 2] == 0:
        return None
    hm = hm / hm[2, 2]
    sx, sy = W / w, H / h
    tol = 1e-3
    if (abs(hm[0, 0] - sx) > tol * sx or abs(hm[1, 1] - sy) > tol * sy or abs(hm[0, 1]) > tol * sx
            or abs(hm[1, 0]) > tol * sy or abs(hm[2, 0]) > tol / W or abs(hm[2, 1]) > tol / H):
        return None
    return int(round(hm[0, 2])), int(round(hm[1, 2]))


def shift_raster(image: np.ndarray, ox: int, oy: int) -> np.ndarray:
    """``image[y + oy, x + ox]`` for every pixel, the border rows / columns repeated outside.

    With ``(ox, oy)`` from :func:`raster_shift` the ToF raster is aligned with the shifted RGB
    raster; ``shift_raster(result, -ox, -oy)`` moves a result made there back.
    """
    H, W = image.shape[:2]
    ys = np.clip(np.arange(H) + int(oy), 0, H - 1)
    xs = np.clip(np.arange(W) + int(ox), 0, W - 1)
    return np.ascontiguousarray(np.take(np.take(image, ys, axis=0), xs, axis=1))


@dataclass
class TofRasterMaps:
    """Maps between the RGB raster and the *ToF-aligned raster* of a shared-lens rig
    (:func:`tof_raster_maps`), as pixel indices with centres at integers (``cv2.remap``'s).

    Attributes
    ----------
    to_rgb_x, to_rgb_y : (H, W) float32
        For each pixel of the ToF-aligned raster, its position in the RGB raster (to resample
        the RGB frame: :meth:`rgb_to_tof`).
    to_tof_y, to_tof_x : (H, W) int64
        For each RGB pixel, the nearest pixel of the ToF-aligned raster (to bring a result back:
        :meth:`tof_to_rgb`), clipped to the raster.
    """

    to_rgb_x: np.ndarray
    to_rgb_y: np.ndarray
    to_tof_y: np.ndarray
    to_tof_x: np.ndarray

    def rgb_to_tof(self, rgb: np.ndarray) -> np.ndarray:
        """The RGB frame resampled onto the ToF-aligned raster (bilinear, the border repeated)."""
        import cv2

        out = cv2.remap(np.ascontiguousarray(rgb, dtype=np.float32), self.to_rgb_x, self.to_rgb_y, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(rgb.shape)

    def tof_to_rgb(self, image: np.ndarray) -> np.ndarray:
        """A result made on the ToF-aligned raster brought back to the RGB raster (nearest pixel:
        depths, labels and confidences stay values that were made)."""
        return np.ascontiguousarray(image[self.to_tof_y, self.to_tof_x])


def tof_raster_maps(calib: Calibration, tof_size, rgb_size) -> TofRasterMaps | None:
    """The maps of a raster in which the ToF's footprints are the aligned grid's cells.

    The upscalers take the aligned grid: sample ``(i, j)`` covers the cell of ``W/w x H/h`` RGB
    pixels at ``(j W/w, i H/h)``. On a shared-lens rig whose calibration is anything but a plain
    rescale -- another scale, a rotation, ToF lens distortion -- a measured footprint is not such
    a cell, and remapping the samples onto the grid (:func:`register_depth`) moves each value by
    up to half a footprint. The *ToF-aligned raster* has the RGB raster's size, and its pixel
    ``(x, y)`` shows what the RGB frame sees at ToF coordinate ``((x + 0.5) w / W, (y + 0.5) h / H)``:
    there the ToF raster itself is the aligned grid. Resample the RGB onto it, upscale the ToF
    raster against that, and bring the result back (:class:`TofRasterMaps`). For a translation at
    the grid's scale :func:`raster_shift` does the same without resampling.

    Parameters
    ----------
    calib : Calibration
    tof_size, rgb_size : (width, height)

    Returns
    -------
    TofRasterMaps, or None for a two-lens rig (its mapping depends on the depth).
    """
    if calib.model not in ("coaxial", "homography"):
        return None
    (w, h), (W, H) = (int(v) for v in tof_size), (int(v) for v in rgb_size)
    sx, sy = W / w, H / h
    xs = np.arange(W, dtype=np.float64) + 0.5
    ys = np.arange(H, dtype=np.float64) + 0.5
    U, V = np.meshgrid(xs / sx, ys / sy)
    X, Y, _ = tof_to_rgb_points(calib, (w, h), (W, H), U, V)
    u, v = _rgb_to_tof_maps(calib, (w, h), (W, H), xs, ys)
    with np.errstate(invalid="ignore"):
        tx = np.clip(np.floor(np.nan_to_num(u * sx, nan=0.0)), 0, W - 1).astype(np.int64)
        ty = np.clip(np.floor(np.nan_to_num(v * sy, nan=0.0)), 0, H - 1).astype(np.int64)
    return TofRasterMaps((X - 0.5).astype(np.float32), (Y - 0.5).astype(np.float32), ty, tx)


# ---------------------------------------------------------------------------- dense base


def _fill_nearest(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill NaNs with the nearest valid value; also return the validity map."""
    from scipy import ndimage

    valid = np.isfinite(depth)
    if valid.all():
        return depth.astype(np.float32), valid
    idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return depth[tuple(idx)].astype(np.float32), valid


_CV_INTERP = {"nearest": 0, "bilinear": 1, "bicubic": 2}  # cv2.INTER_NEAREST/LINEAR/CUBIC


def _remap(depth: np.ndarray, mapx: np.ndarray, mapy: np.ndarray, method: str) -> np.ndarray:
    """Sample the low-res ``depth`` at continuous coords (centres at +0.5); NaN stays NaN."""
    import cv2

    filled, valid = _fill_nearest(depth)
    mx = (mapx - 0.5).astype(np.float32)
    my = (mapy - 0.5).astype(np.float32)
    out = cv2.remap(filled, mx, my, _CV_INTERP[method], borderMode=cv2.BORDER_REPLICATE)
    # a pixel is invalid where its nearest ToF sample is invalid or it lies off the ToF raster
    vnear = cv2.remap(valid.astype(np.uint8), mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    h, w = depth.shape
    inside = (mapx >= 0) & (mapx <= w) & (mapy >= 0) & (mapy <= h)
    out = out.astype(np.float32)
    out[(vnear == 0) | ~inside] = np.nan
    return out


def upscale_grid(grid: np.ndarray, rgb_size: tuple[int, int], method: str = "bicubic") -> np.ndarray:
    """Interpolate an aligned low-res grid to the RGB raster (centres at +0.5).

    The same separable kernels as :mod:`depthkey.upscale.interp` (Keys cubic, a = -0.5, which
    reproduces ramps; tent; nearest), on the grid with its invalid samples filled by their
    nearest valid neighbour; a pixel whose nearest sample is invalid stays NaN.
    """
    from .upscale.interp import nearest_index, resample

    W, H = rgb_size
    filled, valid = _fill_nearest(grid)
    iy, ix = nearest_index(H, grid.shape[0]), nearest_index(W, grid.shape[1])
    if method == "nearest":
        out = filled[np.ix_(iy, ix)].astype(np.float32)
    else:
        out = resample(filled, (H, W), "cubic" if method == "bicubic" else "linear")
    out[~valid[np.ix_(iy, ix)]] = np.nan
    return out


@njit(cache=True)
def _zbuffer_keep(xs, ys, zs, valid, half_w, half_h, W, H, rel_tol):
    """Splat each sample's footprint into a z-buffer; keep samples not behind a nearer surface."""
    n = xs.shape[0]
    zbuf = np.full((H, W), np.inf, dtype=np.float32)
    for i in range(n):
        if not valid[i]:
            continue
        x0 = max(int(np.floor(xs[i] - half_w)), 0)
        x1 = min(int(np.ceil(xs[i] + half_w)), W)
        y0 = max(int(np.floor(ys[i] - half_h)), 0)
        y1 = min(int(np.ceil(ys[i] + half_h)), H)
        for y in range(y0, y1):
            for x in range(x0, x1):
                if zs[i] < zbuf[y, x]:
                    zbuf[y, x] = zs[i]
    keep = valid.copy()
    for i in range(n):
        if not valid[i]:
            continue
        x = min(max(int(xs[i]), 0), W - 1)
        y = min(max(int(ys[i]), 0), H - 1)
        if zbuf[y, x] < zs[i] * (1.0 - rel_tol):
            keep[i] = False
    return keep


@njit(cache=True)
def _gather_grid(xs, ys, zs, keep, w, h, sx, sy):
    """Aligned grid: each cell takes the closest kept sample within one cell, NaN where none.

    Samples of a two-lens rig do not fall one per cell (parallax, different focal lengths), so a
    cell without a sample of its own borrows the closest one of its 3x3 neighbourhood.
    """
    grid = np.full((h, w), np.nan, dtype=np.float32)
    best = np.full((h, w), np.inf)
    for i in range(xs.shape[0]):
        if not keep[i]:
            continue
        gx = xs[i] / sx - 0.5
        gy = ys[i] / sy - 0.5
        j0 = int(np.floor(gx + 0.5))
        k0 = int(np.floor(gy + 0.5))
        for k in range(k0 - 1, k0 + 2):
            for j in range(j0 - 1, j0 + 2):
                if j < 0 or j >= w or k < 0 or k >= h:
                    continue
                d = (gx - j) ** 2 + (gy - k) ** 2
                if d < 1.0 and d < best[k, j]:
                    best[k, j] = d
                    grid[k, j] = zs[i]
    return grid


# ---------------------------------------------------------------------------- entry point


def register_depth(
    depth: np.ndarray,
    calib: Calibration,
    rgb_size: tuple[int, int],
    *,
    base: str | None = "bicubic",
    occlusion_tolerance: float = 0.02,
    confidence: np.ndarray | None = None,
) -> Registration:
    """Register ToF depth to the RGB raster.

    Parameters
    ----------
    depth : (h, w) float
        ToF depth in metres at the ToF raster, NaN (or <= 0) for no measurement.
    calib : Calibration
    rgb_size : (W, H)
        The RGB raster.
    base : {'nearest', 'bilinear', 'bicubic'} or None
        The dense naive base to build at the RGB raster (``None``: skip it).
    occlusion_tolerance : float
        Two-lens rigs: a sample is occluded when a nearer footprint covers it by more than
        this fraction of its depth.
    confidence : (h, w) float array, optional
        The ToF confidence (the plate's ``confidence``), same shape as ``depth``: registered with
        it, each grid cell taking the confidence of the sample whose depth it took
        (``Registration.confidence``).

    Returns
    -------
    Registration

    Raises
    ------
    ParameterError
        On a depth that is not 2-D, an RGB raster smaller than the ToF raster, an unknown base, a
        confidence of another shape.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ParameterError(f"depth must be a 2-D (h, w) array, found shape {depth.shape}")
    if confidence is not None:
        confidence = np.asarray(confidence)
        if confidence.shape != depth.shape:
            raise ParameterError(f"confidence: expected shape {depth.shape} (same as depth), found {confidence.shape}")
    try:
        W, H = (int(v) for v in rgb_size)
    except (TypeError, ValueError):
        raise ParameterError(f"rgb_size must be (width, height), found {rgb_size!r}") from None
    h, w = depth.shape
    if W < w or H < h or w < 1 or h < 1:
        raise ParameterError(f"rgb_size {W}x{H} must be at least the ToF raster {w}x{h}")
    if base is not None and base not in REGISTER_BASES:
        raise ParameterError(f"base must be one of {', '.join(REGISTER_BASES)}, found {base!r}")
    if not isinstance(calib, Calibration):
        raise ParameterError(f"calib must be a depthkey.Calibration, found {type(calib).__name__}")
    calib.validate("calib")
    z, confidence = measured_raster(depth, confidence)
    if not np.isfinite(z).any():
        raise ParameterError("depth has no valid sample (all <= 0 or non-finite)")

    jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    u, v = (jj + 0.5).ravel(), (ii + 0.5).ravel()
    zf = z.ravel().astype(np.float64)
    valid = np.isfinite(zf)
    x, y, zr = tof_to_rgb_points(calib, (w, h), (W, H), u, v, np.where(valid, zf, 1.0))
    zr = np.asarray(zr, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        valid &= np.isfinite(x) & np.isfinite(y) & (x >= 0) & (x < W) & (y >= 0) & (y < H) & (zr > 0)
    sx, sy = W / w, H / h

    if calib.model == "two-lens":
        # footprint of one ToF pixel on the RGB raster: focal ratio x depth ratio
        ratio = float(np.nanmedian(zf[valid] / zr[valid])) if valid.any() else 1.0
        half_w = 0.5 * ratio * calib.rgb_intrinsics[0, 0] / calib.tof_intrinsics[0, 0]
        half_h = 0.5 * ratio * calib.rgb_intrinsics[1, 1] / calib.tof_intrinsics[1, 1]
        keep = _zbuffer_keep(x, y, zr.astype(np.float32), valid, half_w, half_h, W, H, occlusion_tolerance)
        grid = _gather_grid(x, y, zr.astype(np.float32), keep, w, h, sx, sy)
        if confidence is not None:
            confidence = _gather_grid(x, y, confidence.ravel(), keep, w, h, sx, sy)
        dense = upscale_grid(grid, (W, H), base) if base else None
        valid = keep
    else:
        if calib.model == "coaxial" and abs(sx - sy) < 1e-9 * sx:
            grid = z.copy()  # (the confidence is copied by the np.where at the end)
        else:
            # aligned grid: sample the ToF raster at each grid cell's pre-image (nearest keeps values measured)
            gx = (np.arange(w) + 0.5) * sx
            gy = (np.arange(h) + 0.5) * sy
            mapx, mapy = _rgb_to_tof_maps(calib, (w, h), (W, H), gx, gy)
            grid = _remap(z, mapx, mapy, "nearest")
            if confidence is not None:
                confidence = _remap(confidence, mapx, mapy, "nearest")
        if base:
            if calib.model == "coaxial":
                dense = upscale_grid(z, (W, H), base)
            else:
                xs = np.arange(W, dtype=np.float64) + 0.5
                ys = np.arange(H, dtype=np.float64) + 0.5
                mapx, mapy = _rgb_to_tof_maps(calib, (w, h), (W, H), xs, ys)
                dense = _remap(z, mapx, mapy, base)
        else:
            dense = None
    return Registration(
        points=np.stack([x, y], axis=1),
        depth=np.asarray(zr, dtype=np.float32),
        valid=valid,
        grid=grid.astype(np.float32),
        base=dense,
        rgb_size=(W, H),
        confidence=None if confidence is None else np.where(np.isfinite(grid), confidence, 0.0).astype(np.float32),
    )


def _rgb_to_tof_maps(calib: Calibration, tof_size, rgb_size, xs, ys):
    """Pre-image in the ToF raster of the RGB pixel grid xs x ys (shared-lens rigs only)."""
    hm = np.linalg.inv(calib.tof_to_rgb_homography(tof_size, rgb_size))
    X, Y = np.meshgrid(xs, ys)
    uu, vv = _apply_h(hm, X, Y)
    return _tof_distorted_pixels(calib, uu, vv)
