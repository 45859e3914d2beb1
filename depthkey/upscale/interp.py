"""Plain interpolation of registered ToF depth: nearest, bilinear, bicubic.

These are the unguided baselines of the benchmark; ``bicubic`` is also the "common base"
of Hach et al. (2016) on which several guided methods operate.

The module also holds the helpers every upscaler shares (input validation, the
registration geometry, hole filling of invalid samples and the separable resampling
matrices), so that all methods treat the sample grid and invalid samples the same way.

Geometry
--------
A low-res sample ``(i, j)`` of an ``(h, w)`` depth grid registered to an ``(H, W)`` RGB
raster sits at the RGB pixel coordinates ``((j + 0.5) * W / w, (i + 0.5) * H / h)``
(continuous coordinates, pixel centres at +0.5). The RGB pixel with integer index
``(y, x)`` therefore sits at the continuous *sample index* ``((x + 0.5) * w / W - 0.5,
(y + 0.5) * h / H - 0.5)``, where sample ``j`` is at index ``j``.

Invalid samples
---------------
NaN marks an invalid sample. Before interpolation each invalid sample that has a valid
sample within ``hole_radius`` samples (Chebyshev distance) is filled by normalised
convolution: the mean of its valid 3x3 neighbours, repeated ring by ring, so a hole is
closed from its border inwards using valid data only. Samples farther than
``hole_radius`` from every valid sample are a region without data: the output is NaN over
their footprint (the RGB pixels whose nearest sample they are). Nothing else is NaN.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from depthkey.errors import ParameterError
from depthkey._finite import all_finite

__all__ = ["nearest", "bilinear", "bicubic"]

#: Relative tolerance between the horizontal and vertical scale factors ``W / w`` and
#: ``H / h`` for a depth grid to count as a plain rescale of the RGB raster.
ASPECT_TOLERANCE = 0.02

#: Default ``hole_radius`` (low-res samples) shared by every upscaler.
HOLE_RADIUS = 4


# --------------------------------------------------------------------------------------
# validation


def rgb_not_finite(rgb) -> ParameterError:
    """The error for an ``rgb`` with NaN/inf values (counted here)."""
    from .._finite import describe_not_finite

    return ParameterError(f"rgb: expected finite values, found {describe_not_finite(rgb)}")


def check_inputs(rgb, depth, *, finite_rgb: bool = True):
    """Validate an ``(rgb, depth)`` pair and return float32 copies-or-views of both.

    Parameters
    ----------
    rgb : array_like, (H, W, 3) float
        Scene-linear Rec.709 image.
    depth : array_like, (h, w) float
        Registered low-res depth in metres, NaN = invalid.
    finite_rgb : bool
        Check that ``rgb`` is finite (default). A caller that reads every value anyway
        passes False and raises :func:`rgb_not_finite` itself (one pass less over the frame).

    Returns
    -------
    rgb : ndarray, (H, W, 3) float32
    depth : ndarray, (h, w) float32
        Never the caller's array when a conversion was needed; callers must not write to
        them either way.

    Raises
    ------
    ParameterError
        One line naming the parameter, the expectation and what was found.
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ParameterError(f"rgb: expected an (H, W, 3) array, found shape {rgb.shape}")
    if not np.issubdtype(rgb.dtype, np.floating):
        raise ParameterError(
            f"rgb: expected a float (scene-linear) array, found dtype {rgb.dtype}"
        )
    if depth.ndim != 2:
        raise ParameterError(f"depth: expected a 2-D (h, w) array, found shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ParameterError(
            f"depth: expected a float array in metres (NaN = invalid), found dtype {depth.dtype}"
        )
    H, W = rgb.shape[:2]
    h, w = depth.shape
    if h < 2 or w < 2:
        raise ParameterError(f"depth: expected at least 2x2 samples, found shape {depth.shape}")
    if h > H or w > W:
        raise ParameterError(
            f"depth: expected a grid no larger than rgb's {(H, W)}, found shape {depth.shape}"
        )
    sx, sy = W / w, H / h
    if abs(sx - sy) > ASPECT_TOLERANCE * max(sx, sy):
        raise ParameterError(
            f"depth: expected a plain rescale of rgb's {(H, W)} (W/w == H/h within "
            f"{ASPECT_TOLERANCE:.0%}), found shape {depth.shape} (W/w = {sx:.4g}, "
            f"H/h = {sy:.4g})"
        )
    rgb = rgb.astype(np.float32, copy=False)
    depth = depth.astype(np.float32, copy=False)
    if finite_rgb and not all_finite(rgb):  # parallel; the count only on failure
        raise rgb_not_finite(rgb)
    if np.isinf(depth).any():
        raise ParameterError("depth: expected finite metres or NaN (invalid), found inf values")
    if np.isnan(depth).all():
        raise ParameterError("depth: expected at least one valid (non-NaN) sample, found none")
    return rgb, depth


def check_number(name, value, *, low=None, high=None, low_open=False, integer=False):
    """Validate one scalar parameter and return it as float (or int)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ParameterError(f"{name}: expected a number, found {value!r}")
    if integer and float(value) != int(value):
        raise ParameterError(f"{name}: expected an integer, found {value!r}")
    v = int(value) if integer else float(value)
    if not np.isfinite(v):
        raise ParameterError(f"{name}: expected a finite number, found {value!r}")
    if low is not None and (v < low or (low_open and v == low)):
        op = ">" if low_open else ">="
        raise ParameterError(f"{name}: expected a value {op} {low}, found {value!r}")
    if high is not None and v > high:
        raise ParameterError(f"{name}: expected a value <= {high}, found {value!r}")
    return v


# --------------------------------------------------------------------------------------
# geometry and invalid samples


def pixel_to_sample(n_out, n_in):
    """Continuous sample index of every output pixel centre along one axis (float64)."""
    return (np.arange(n_out, dtype=np.float64) + 0.5) * (n_in / n_out) - 0.5


def fill_invalid(depth, hole_radius=HOLE_RADIUS):
    """Fill invalid samples from valid ones by ring-wise normalised convolution.

    Parameters
    ----------
    depth : ndarray, (h, w) float32
        Metres, NaN = invalid, at least one valid sample.
    hole_radius : int
        Holes are closed up to this Chebyshev distance (samples) from valid data.

    Returns
    -------
    filled : ndarray, (h, w) float32
        Finite everywhere: ring-filled within ``hole_radius``; beyond it the nearest
        valid sample (only so that downstream filters see finite values).
    valid : ndarray, (h, w) bool
        The original validity.
    far : ndarray, (h, w) bool
        Samples farther than ``hole_radius`` from every valid sample (no data).
    """
    valid = np.isfinite(depth)
    filled = np.where(valid, depth, 0.0).astype(np.float64)
    known = valid.copy()
    kernel = np.ones((3, 3))
    for _ in range(int(hole_radius)):
        if known.all():
            break
        s = ndimage.correlate(filled * known, kernel, mode="constant")
        n = ndimage.correlate(known.astype(np.float64), kernel, mode="constant")
        new = (~known) & (n > 0)
        if not new.any():
            break
        filled[new] = s[new] / n[new]
        known = known | new
    far = ~known
    if far.any():
        idx = ndimage.distance_transform_edt(far, return_distances=False, return_indices=True)
        filled = filled[idx[0], idx[1]]
    return filled.astype(np.float32), valid, far


def far_mask_hr(far, shape):
    """Nearest-sample footprint of the ``far`` samples on the (H, W) raster."""
    H, W = shape
    if not far.any():
        return None
    iy = nearest_index(H, far.shape[0])
    ix = nearest_index(W, far.shape[1])
    return far[iy[:, None], ix[None, :]]


def nearest_index(n_out, n_in):
    """Index of the nearest sample for every output pixel along one axis."""
    idx = np.floor((np.arange(n_out, dtype=np.float64) + 0.5) * (n_in / n_out)).astype(np.intp)
    return np.clip(idx, 0, n_in - 1)


def finish(out, far):
    """Cast to float32 and put NaN over the footprint of sample regions without data."""
    out = np.asarray(out, dtype=np.float32)  # always the method's own array
    mask = far_mask_hr(far, out.shape)
    if mask is not None:
        out[mask] = np.nan
    return out


# --------------------------------------------------------------------------------------
# separable resampling


def _keys(t, a=-0.5):
    """Keys (1981) cubic convolution kernel; a = -0.5 reproduces quadratics."""
    t = np.abs(t)
    t2, t3 = t * t, t * t * t
    return np.where(
        t <= 1.0,
        (a + 2.0) * t3 - (a + 3.0) * t2 + 1.0,
        np.where(t < 2.0, a * t3 - 5.0 * a * t2 + 8.0 * a * t - 4.0 * a, 0.0),
    )


def resample_matrix(n_out, n_in, kind):
    """(n_out, n_in) interpolation matrix along one axis, edge samples replicated.

    ``kind`` is ``"linear"`` (tent) or ``"cubic"`` (Keys, a = -0.5). Rows sum to one.
    """
    pos = pixel_to_sample(n_out, n_in)
    if kind == "linear":
        taps, kern = np.arange(0, 2), lambda t: np.maximum(0.0, 1.0 - np.abs(t))
    elif kind == "cubic":
        taps, kern = np.arange(-1, 3), _keys
    else:  # pragma: no cover - internal
        raise ValueError(kind)
    base = np.floor(pos).astype(np.intp)
    m = np.zeros((n_out, n_in))
    rows = np.arange(n_out)
    for k in taps:
        idx = base + k
        wgt = kern(pos - idx)
        np.add.at(m, (rows, np.clip(idx, 0, n_in - 1)), wgt)
    return m


def resample(depth, shape, kind):
    """Separable linear / cubic upsampling of a finite (h, w) grid to ``shape``."""
    H, W = shape
    h, w = depth.shape
    my = resample_matrix(H, h, kind)
    mx = resample_matrix(W, w, kind)
    return ((my @ depth.astype(np.float64)) @ mx.T).astype(np.float32)


def base_depth(depth, shape, hole_radius=HOLE_RADIUS):
    """Bicubic "common base" of the guided methods.

    Returns ``(base, filled, valid, far)``: the finite (H, W) float32 bicubic upsampling
    of the hole-filled grid, and the outputs of :func:`fill_invalid`.
    """
    filled, valid, far = fill_invalid(depth, hole_radius)
    return resample(filled, shape, "cubic"), filled, valid, far


# --------------------------------------------------------------------------------------
# public methods


def _hole_radius(hole_radius):
    return check_number("hole_radius", hole_radius, low=0, integer=True)


def nearest(rgb, depth, *, hole_radius=HOLE_RADIUS):
    """Nearest-neighbour upscaling of registered ToF depth.

    Every RGB pixel takes the sample whose footprint contains its centre.

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear RGB; only its shape is used.
    depth : ndarray, (h, w) float
        Registered ToF depth in metres, NaN = invalid.
    hole_radius : int, default 4
        Invalid samples within this many samples of valid data are filled (module notes);
        beyond it the output is NaN.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad ``rgb``, ``depth`` or ``hole_radius``.

    References
    ----------
    Hach, T., Steurer, J., Knob, S. (2016). High-fidelity time-of-flight edge sampling
    using superpixels. IS&T Electronic Imaging. Table 1 ("Nearest").
    """
    rgb, depth = check_inputs(rgb, depth)
    filled, _, far = fill_invalid(depth, _hole_radius(hole_radius))
    H, W = rgb.shape[:2]
    iy = nearest_index(H, depth.shape[0])
    ix = nearest_index(W, depth.shape[1])
    return finish(filled[iy[:, None], ix[None, :]], far)


def bilinear(rgb, depth, *, hole_radius=HOLE_RADIUS):
    """Bilinear upscaling of registered ToF depth (edge samples replicated).

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear RGB; only its shape is used.
    depth : ndarray, (h, w) float
        Registered ToF depth in metres, NaN = invalid.
    hole_radius : int, default 4
        See :func:`nearest`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres, exact at sample centres and linear between them.

    Raises
    ------
    ParameterError
        Bad ``rgb``, ``depth`` or ``hole_radius``.

    References
    ----------
    Hach et al. (2016), Table 1 ("Bi-linear").
    """
    rgb, depth = check_inputs(rgb, depth)
    filled, _, far = fill_invalid(depth, _hole_radius(hole_radius))
    return finish(resample(filled, rgb.shape[:2], "linear"), far)


def bicubic(rgb, depth, *, hole_radius=HOLE_RADIUS):
    """Bicubic (Keys cubic convolution, a = -0.5) upscaling of registered ToF depth.

    This is the "common base for RGBD data" of Hach et al. (2016): the naively upscaled
    depth on which the guided filters and the superpixel method operate. The kernel with
    a = -0.5 interpolates the samples and reproduces linear (and quadratic) depth
    exactly away from the border; edge samples are replicated. (OpenCV's ``INTER_CUBIC``
    uses a = -0.75, which does not reproduce a ramp between samples, hence the explicit
    separable matrices here.)

    Parameters
    ----------
    rgb : ndarray, (H, W, 3) float
        Scene-linear RGB; only its shape is used.
    depth : ndarray, (h, w) float
        Registered ToF depth in metres, NaN = invalid.
    hole_radius : int, default 4
        See :func:`nearest`.

    Returns
    -------
    ndarray, (H, W) float32
        Depth in metres.

    Raises
    ------
    ParameterError
        Bad ``rgb``, ``depth`` or ``hole_radius``.

    References
    ----------
    Keys, R. (1981). Cubic convolution interpolation for digital image processing.
    IEEE Trans. ASSP 29(6) (the kernel with a = -1/2).
    Hach et al. (2016), section "Approach" and Table 1 ("Bi-cubic").
    """
    rgb, depth = check_inputs(rgb, depth)
    base, _, _, far = base_depth(depth, rgb.shape[:2], _hole_radius(hole_radius))
    return finish(base, far)
