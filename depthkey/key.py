"""Depth keys: mattes from a depth map at the RGB raster.

A hard key is 1 where ``near <= depth <= far`` and 0 elsewhere, per pixel of the upscaled
depth, so its edges follow the depth edges (which the superpixel upscaler puts on RGB edges).
``softness`` (metres) turns the box into a trapezoid: the matte ramps linearly from 0 at
``near - softness`` to 1 at ``near`` and from 1 at ``far`` to 0 at ``far + softness``.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ParameterError

__all__ = ["key_depth"]


def key_depth(
    depth: np.ndarray,
    *,
    near: float,
    far: float,
    softness: float = 0.0,
    invert: bool = False,
    garbage: np.ndarray | None = None,
    holdout: np.ndarray | None = None,
) -> np.ndarray:
    """Key the pixels whose depth lies between ``near`` and ``far`` (metres).

    Parameters
    ----------
    depth : (H, W) float
        Depth in metres; NaN (no depth) is never keyed.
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

    Returns
    -------
    (H, W) float32 matte in [0, 1].
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ParameterError(f"depth must be a 2-D (H, W) array, found shape {depth.shape}")
    for name, value in (("near", near), ("far", far), ("softness", softness)):
        if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value):
            raise ParameterError(f"{name} must be a finite number of metres, found {value!r}")
    if near < 0 or far < 0:
        raise ParameterError(f"near and far must not be negative, found near={near:g} far={far:g}")
    if near >= far:
        raise ParameterError(f"near must be less than far, found near={near:g} far={far:g}")
    if softness < 0:
        raise ParameterError(f"softness must be >= 0 metres, found {softness:g}")
    d = depth.astype(np.float32, copy=False)
    with np.errstate(invalid="ignore"):
        if softness > 0:
            up = (d - (near - softness)) / softness
            down = ((far + softness) - d) / softness
            key = np.clip(np.minimum(up, down), 0.0, 1.0)
        else:
            key = ((d >= near) & (d <= far)).astype(np.float32)
    key = np.nan_to_num(key, nan=0.0).astype(np.float32)
    for name, matte, inv in (("garbage", garbage, False), ("holdout", holdout, True)):
        if matte is None:
            continue
        m = np.asarray(matte, dtype=np.float32)
        if m.shape != depth.shape:
            raise ParameterError(f"{name} matte must have shape {depth.shape}, found {m.shape}")
        key *= (1.0 - m) if inv else m
    if invert:
        key = 1.0 - key
    return key
