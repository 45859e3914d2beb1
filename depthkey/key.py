"""Depth keys: mattes from a depth map at the RGB raster.

A hard key is 1 where ``near <= depth <= far`` and 0 elsewhere, per pixel of the upscaled
depth, so its edges follow the depth edges (which the superpixel upscaler puts on RGB edges).
``softness`` (metres) turns the box into a trapezoid: the matte ramps linearly from 0 at
``near - softness`` to 1 at ``near`` and from 1 at ``far`` to 0 at ``far + softness``.

Any matte, not only a depth key, goes through the same finishing steps, :func:`finish_matte`:

1. **edge anti-aliasing** from the RGB, only at superpixel boundaries (:func:`antialias_matte`).
   A pixel on the boundary between superpixels ``a`` (its own) and ``b`` (a 4-neighbour's)
   whose matte values differ is treated as a linear mix of the two superpixels' mean colours;
   its coverage of ``a`` is the projection of its colour onto the line between them,

   .. math:: \\alpha = \\operatorname{clip}\\left(\\frac{(c - \\bar c_b)\\cdot(\\bar c_a - \\bar c_b)}
             {\\lVert \\bar c_a - \\bar c_b \\rVert^2}, 0, 1\\right),

   and its matte becomes ``alpha * k_a + (1 - alpha) * k_b``. Every other pixel keeps its
   value, so a hard key stays exactly 0 or 1 away from that rim;
2. garbage matte (multiply) and holdout matte (multiply by ``1 - holdout``);
3. inversion.

An object key (e.g. from 3D segments) plugs in by calling :func:`finish_matte` on its own
(H, W) matte. :func:`label_edges`, :func:`superpixel_means` and :func:`edge_coverage` are the
building blocks, shared with :mod:`depthkey.deep` (which estimates the coverage of the front
sample of a depth-edge pixel the same way).

References
----------
The colour-line coverage model is the two-colour compositing equation
``C = alpha F + (1 - alpha) B`` solved for ``alpha`` by least squares (cf. A. R. Smith,
J. F. Blinn, "Blue Screen Matting", SIGGRAPH 1996, Eq. 1), with ``F`` and ``B`` taken as the
mean colours of the two superpixels that meet at the pixel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .errors import ParameterError

__all__ = [
    "key_depth",
    "finish_matte",
    "antialias_matte",
    "label_edges",
    "superpixel_means",
    "edge_coverage",
]

#: Squared distance (scene-linear RGB) below which two superpixel colours are "the same":
#: the coverage is then undetermined and the pixel keeps its own superpixel (alpha = 1).
MIN_COLOUR_DISTANCE2 = 1e-10

# 4-neighbourhood, in the order ties are broken: left, right, up, down
_DY = np.array([0, 0, -1, 1], np.int64)
_DX = np.array([-1, 1, 0, 0], np.int64)


# ---------------------------------------------------------------------------- validation


def _check_number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number of metres, found {value!r}")
    return float(value)


def _as_labels(labels, shape, name: str = "labels") -> np.ndarray:
    lab = np.asarray(labels)
    if lab.shape != tuple(shape):
        raise ParameterError(f"{name} must have shape {tuple(shape)}, found {lab.shape}")
    if not np.issubdtype(lab.dtype, np.integer):
        raise ParameterError(f"{name} must be an integer array of superpixel ids, found dtype {lab.dtype}")
    if lab.size and int(lab.min()) < -1:
        raise ParameterError(f"{name} must be >= -1 (-1 = unassigned), found {int(lab.min())}")
    return np.ascontiguousarray(lab, dtype=np.int32)


def _as_rgb(rgb, shape, name: str = "rgb") -> np.ndarray:
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[:2] != tuple(shape) or arr.shape[2] < 3:
        raise ParameterError(f"{name} must be an (H, W, 3) array with (H, W) = {tuple(shape)}, found shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise ParameterError(f"{name} must be float scene-linear RGB, found dtype {arr.dtype}")
    return np.ascontiguousarray(arr[..., :3], dtype=np.float32)


def _as_matte(matte, shape, name: str) -> np.ndarray:
    m = np.asarray(matte)
    if m.shape != tuple(shape):
        raise ParameterError(f"{name} matte must have shape {tuple(shape)}, found {m.shape}")
    return np.ascontiguousarray(m, dtype=np.float32)


def check_depth(depth, name: str = "depth") -> np.ndarray:
    """Validate an (H, W) depth map in metres and return it as float32 (not a copy if possible).

    Raises
    ------
    ParameterError
        Not 2-D, or holding negative (finite) depths.
    """
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ParameterError(f"{name} must be a 2-D (H, W) array, found shape {d.shape}")
    if not (np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)):
        raise ParameterError(f"{name} must be a float array of metres, found dtype {d.dtype}")
    d = d.astype(np.float32, copy=False)
    if d.size:
        with np.errstate(invalid="ignore"):
            lo = np.nanmin(d) if np.isfinite(d).any() else np.nan
        if lo < 0:
            raise ParameterError(
                f"{name} must not hold negative depths (metres >= 0, NaN = invalid), found minimum {lo:g}"
            )
    return d


# ---------------------------------------------------------------------------- kernels


@njit(cache=True, parallel=True)
def _partners_kernel(labels, values, threshold, dy, dx, partner, partner_value):
    h, w = labels.shape
    for y in prange(h):
        for x in range(w):
            a = labels[y, x]
            best = -1
            best_d = threshold
            best_v = np.float32(np.nan)
            v = values[y, x]
            if a >= 0 and v == v:
                for k in range(4):
                    ny = y + dy[k]
                    nx = x + dx[k]
                    if ny < 0 or ny >= h or nx < 0 or nx >= w:
                        continue
                    b = labels[ny, nx]
                    if b < 0 or b == a:
                        continue
                    u = values[ny, nx]
                    d = abs(u - v)
                    if d > best_d:  # NaN never wins
                        best = b
                        best_d = d
                        best_v = u
            partner[y, x] = best
            partner_value[y, x] = best_v


@njit(cache=True, parallel=True)
def _coverage_kernel(rgb, labels, partner, means, min_d2, out):
    h, w = labels.shape
    for y in prange(h):
        for x in range(w):
            b = partner[y, x]
            if b < 0:
                out[y, x] = 1.0
                continue
            a = labels[y, x]
            num = 0.0
            den = 0.0
            for c in range(3):
                d = means[a, c] - means[b, c]
                num += (rgb[y, x, c] - means[b, c]) * d
                den += d * d
            if den < min_d2:
                out[y, x] = 1.0
            else:
                t = num / den
                out[y, x] = min(max(t, 0.0), 1.0)


@njit(cache=True)
def _means_kernel(rgb, labels, n, out):
    h, w = labels.shape
    s_in = np.zeros((n, 3), np.float64)
    s_all = np.zeros((n, 3), np.float64)
    c_in = np.zeros(n, np.int64)
    c_all = np.zeros(n, np.int64)
    for y in range(h):
        for x in range(w):
            a = labels[y, x]
            if a < 0:
                continue
            inner = ((x == 0 or labels[y, x - 1] == a) and (x + 1 == w or labels[y, x + 1] == a)
                     and (y == 0 or labels[y - 1, x] == a) and (y + 1 == h or labels[y + 1, x] == a))
            c_all[a] += 1
            for c in range(3):
                s_all[a, c] += rgb[y, x, c]
            if inner:
                c_in[a] += 1
                for c in range(3):
                    s_in[a, c] += rgb[y, x, c]
    for a in range(n):
        if c_in[a] > 0:
            for c in range(3):
                out[a, c] = s_in[a, c] / c_in[a]
        elif c_all[a] > 0:
            for c in range(3):
                out[a, c] = s_all[a, c] / c_all[a]


# ---------------------------------------------------------------------------- building blocks


def label_edges(labels: np.ndarray, values: np.ndarray, *, threshold: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Find the pixels on a superpixel boundary across which ``values`` jumps.

    A pixel ``p`` (label ``a >= 0``) is an edge pixel if one of its 4-neighbours ``q`` has
    another label ``b >= 0`` and ``|values[q] - values[p]| > threshold``; its *partner* is the
    neighbour with the largest jump (ties: left, right, up, down).

    Parameters
    ----------
    labels : (H, W) int
        Superpixel ids, -1 = unassigned (never an edge, never a partner).
    values : (H, W) float
        The quantity that must jump (a matte, or depth in metres). NaN never jumps.
    threshold : float
        Minimum jump (same unit as ``values``), ``>= 0``.

    Returns
    -------
    partner : (H, W) int32
        The partner's label, -1 where ``p`` is not an edge pixel.
    partner_value : (H, W) float32
        ``values`` at the partner pixel, NaN where there is none.
    """
    lab = _as_labels(labels, np.shape(labels))
    if lab.ndim != 2:
        raise ParameterError(f"labels must be a 2-D (H, W) array, found shape {lab.shape}")
    vals = _as_matte(values, lab.shape, "values")
    threshold = _check_number("threshold", threshold)
    if threshold < 0:
        raise ParameterError(f"threshold must be >= 0, found {threshold:g}")
    partner = np.empty(lab.shape, np.int32)
    partner_value = np.empty(lab.shape, np.float32)
    _partners_kernel(lab, vals, np.float32(threshold), _DY, _DX, partner, partner_value)
    return partner, partner_value


def superpixel_means(rgb: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Mean scene-linear colour of every superpixel, from its interior pixels.

    A pixel is interior if its four neighbours share its label; superpixels without an
    interior pixel use all of their pixels (so mixed rim pixels do not bias the means).

    Parameters
    ----------
    rgb : (H, W, 3) float
        Scene-linear RGB.
    labels : (H, W) int
        Superpixel ids, -1 = unassigned (ignored).

    Returns
    -------
    (labels.max() + 1, 3) float32
        Rows of ids that do not occur are 0.
    """
    lab = _as_labels(labels, np.shape(labels))
    img = _as_rgb(rgb, lab.shape)
    n = int(lab.max()) + 1 if lab.size else 0
    if n <= 0:
        return np.zeros((0, 3), np.float32)
    out = np.zeros((n, 3), np.float32)
    _means_kernel(img, lab, n, out)
    return out


def edge_coverage(
    rgb: np.ndarray,
    labels: np.ndarray,
    partner: np.ndarray,
    *,
    means: np.ndarray | None = None,
) -> np.ndarray:
    """Coverage of each pixel by its own superpixel, estimated from colour.

    At a pixel with a partner superpixel ``b`` (see :func:`label_edges`) the colour ``c`` is
    modelled as ``alpha * mean_a + (1 - alpha) * mean_b`` and ``alpha`` is its projection on
    that line, clipped to [0, 1]. Where the two means are (nearly) equal, or the pixel has no
    partner, ``alpha = 1``.

    Parameters
    ----------
    rgb : (H, W, 3) float
        Scene-linear RGB.
    labels : (H, W) int
        Superpixel ids.
    partner : (H, W) int
        Partner label per pixel, -1 = none.
    means : (n, 3) float, optional
        Superpixel mean colours (default: :func:`superpixel_means`).

    Returns
    -------
    (H, W) float32 in [0, 1]
    """
    lab = _as_labels(labels, np.shape(labels))
    img = _as_rgb(rgb, lab.shape)
    part = _as_labels(partner, lab.shape, "partner")
    if means is None:
        means = superpixel_means(img, lab)
    means = np.ascontiguousarray(means, dtype=np.float32)
    top = max(int(lab.max()) if lab.size else -1, int(part.max()) if part.size else -1)
    if means.ndim != 2 or means.shape[1] != 3 or means.shape[0] <= top:
        raise ParameterError(f"means must be an (n, 3) array with n > {top}, found shape {means.shape}")
    out = np.empty(lab.shape, np.float32)
    _coverage_kernel(img, lab, part, means, np.float32(MIN_COLOUR_DISTANCE2), out)
    return out


# ---------------------------------------------------------------------------- mattes


def antialias_matte(matte: np.ndarray, *, labels: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Anti-alias a matte from the RGB, only at the superpixel boundaries it changes across.

    Parameters
    ----------
    matte : (H, W) float in [0, 1]
        E.g. a hard key (0/1). Not modified.
    labels : (H, W) int
        Superpixel ids (-1 = unassigned, left as is).
    rgb : (H, W, 3) float
        Scene-linear RGB of the plate.

    Returns
    -------
    (H, W) float32
        ``alpha * matte[p] + (1 - alpha) * matte[q]`` at every boundary pixel ``p`` whose
        matte differs from its partner ``q`` (``alpha`` from :func:`edge_coverage`); the input
        value everywhere else.
    """
    m = np.asarray(matte)
    if m.ndim != 2:
        raise ParameterError(f"matte must be a 2-D (H, W) array, found shape {m.shape}")
    m = np.ascontiguousarray(m, dtype=np.float32)
    lab = _as_labels(labels, m.shape)
    img = _as_rgb(rgb, m.shape)
    partner, partner_value = label_edges(lab, m, threshold=0.0)
    alpha = edge_coverage(img, lab, partner)
    edge = partner >= 0
    out = m.copy()
    out[edge] = alpha[edge] * m[edge] + (1.0 - alpha[edge]) * partner_value[edge]
    return out


def finish_matte(
    matte: np.ndarray,
    *,
    labels: np.ndarray | None = None,
    rgb: np.ndarray | None = None,
    garbage: np.ndarray | None = None,
    holdout: np.ndarray | None = None,
    invert: bool = False,
) -> np.ndarray:
    """Apply the common finishing steps to any (H, W) matte: edge AA, garbage, holdout, invert.

    This is the single place where every matte source (depth key, object key, depth layer)
    gets the same outputs.

    Parameters
    ----------
    matte : (H, W) float in [0, 1]
        The raw matte; not modified.
    labels, rgb : optional
        (H, W) superpixel ids and (H, W, 3) scene-linear RGB. Given together, the matte is
        anti-aliased at the superpixel boundaries it changes across (:func:`antialias_matte`).
    garbage : (H, W) float in [0, 1], optional
        Garbage matte: the result is multiplied by it (0 = always out).
    holdout : (H, W) float in [0, 1], optional
        Holdout matte: the result is multiplied by ``1 - holdout``.
    invert : bool
        Return ``1 - matte`` at the end.

    Returns
    -------
    (H, W) float32 matte in [0, 1].

    Raises
    ------
    ParameterError
        Shapes that do not match, or only one of ``labels`` / ``rgb``.
    """
    m = np.asarray(matte)
    if m.ndim != 2:
        raise ParameterError(f"matte must be a 2-D (H, W) array, found shape {m.shape}")
    key = np.nan_to_num(m.astype(np.float32, copy=True), nan=0.0)
    if (labels is None) != (rgb is None):
        raise ParameterError("labels and rgb must be given together for edge anti-aliasing, found only "
                             + ("labels" if rgb is None else "rgb"))
    if labels is not None:
        key = antialias_matte(key, labels=labels, rgb=rgb)
    for name, extra, inv in (("garbage", garbage, False), ("holdout", holdout, True)):
        if extra is None:
            continue
        e = _as_matte(extra, key.shape, name)
        key *= (1.0 - e) if inv else e
    if invert:
        key = 1.0 - key
    return key


def key_depth(
    depth: np.ndarray,
    *,
    near: float,
    far: float,
    softness: float = 0.0,
    invert: bool = False,
    garbage: np.ndarray | None = None,
    holdout: np.ndarray | None = None,
    labels: np.ndarray | None = None,
    rgb: np.ndarray | None = None,
) -> np.ndarray:
    """Key the pixels whose depth lies between ``near`` and ``far`` (metres).

    Parameters
    ----------
    depth : (H, W) float
        Depth in metres at the RGB raster; NaN (no depth) is never keyed.
    near, far : float
        The keyed depth range in metres, ``0 <= near < far``.
    softness : float
        Width of the linear falloff on both sides in metres (0 = hard key).
    invert : bool
        Return ``1 - key`` (NaN depth then gives 1).
    garbage : (H, W) float in [0, 1], optional
        Garbage matte: the key is multiplied by it (0 = always out).
    holdout : (H, W) float in [0, 1], optional
        Holdout matte: the key is multiplied by ``1 - holdout``.
    labels : (H, W) int, optional
        Superpixel ids; with ``rgb``, the key is anti-aliased from the colours of the two
        superpixels at every superpixel boundary it changes across, and stays exactly 0 or 1
        everywhere else (see :func:`finish_matte`).
    rgb : (H, W, 3) float, optional
        Scene-linear RGB of the plate (for the anti-aliasing).

    Returns
    -------
    (H, W) float32 matte in [0, 1].

    Raises
    ------
    ParameterError
        ``near >= far``, negative or non-finite ``near`` / ``far`` / ``softness``, negative
        depths, mattes or labels of the wrong shape.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ParameterError(f"depth must be a 2-D (H, W) array, found shape {depth.shape}")
    for name, value in (("near", near), ("far", far), ("softness", softness)):
        _check_number(name, value)
    if near < 0 or far < 0:
        raise ParameterError(f"near and far must not be negative, found near={near:g} far={far:g}")
    if near >= far:
        raise ParameterError(f"near must be less than far, found near={near:g} far={far:g}")
    if softness < 0:
        raise ParameterError(f"softness must be >= 0 metres, found {softness:g}")
    d = check_depth(depth)
    with np.errstate(invalid="ignore"):
        if softness > 0:
            up = (d - (near - softness)) / softness
            down = ((far + softness) - d) / softness
            key = np.clip(np.minimum(up, down), 0.0, 1.0)
        else:
            key = ((d >= near) & (d <= far)).astype(np.float32)
    key = np.nan_to_num(key, nan=0.0).astype(np.float32)
    return finish_matte(key, labels=labels, rgb=rgb, garbage=garbage, holdout=holdout, invert=invert)
