"""Temporal pooling of ToF frames: less noise on a shot, no smear of what moves.

A ToF sensor's depth noise is independent from frame to frame. On a sequence, every sample of
the current frame can therefore be averaged with the same sensor pixel in the frames around it
(``radius`` frames before and after), as long as it sees the same thing: a neighbour frame's
sample takes part only when its depth lies within ``tolerance`` standard deviations of the
difference of two samples (``sqrt(2) * sigma_rel * z``, with ``sigma_rel`` the relative noise of
the current frame, :func:`depthkey.facets.estimate_noise`) of the current frame's. What moves
(an edge that passes, a mixed sample whose mixture changes, an object that comes nearer faster
than the noise) differs by more and is left out, so the current frame keeps its own sample
there. With a window centred on the frame, a surface that moves steadily is not delayed either:
the frames before and after lie on both sides of it.

The superpixel upscaler gains in two places: fewer of a superpixel's votes scatter, so a
superpixel at an edge whose histogram is nearly balanced between two surfaces stops changing
its mind from frame to frame (the key's edge stops chattering), and the smooth surfaces are
quieter. Everything here works on the ToF's own raster, before registration: the same sensor
pixel in every frame.

Rules:

* a sample invalid (NaN) in the current frame stays invalid: pooling never fills a hole;
* an invalid neighbour sample does not take part;
* the confidence (when there is one) is averaged over the very frames whose depth was pooled
  (frames without a confidence channel are skipped for it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .facets import _check_depth, _check_positive, estimate_noise

__all__ = ["TemporalPool", "pool_frames", "DEFAULT_TOLERANCE"]

#: Default gate, in standard deviations of the difference of two samples.
DEFAULT_TOLERANCE = 3.0


@dataclass
class TemporalPool:
    """The pooled current frame.

    Attributes
    ----------
    depth : (h, w) float32
        Mean depth over the current frame and the neighbour frames that agree with it.
    confidence : (h, w) float32 or None
        Mean confidence over the same frames (None when the current frame has none).
    frames : (h, w) uint8
        How many frames each sample averages (1 = only its own; 0 = invalid).
    sigma_rel : float
        The current frame's relative noise used for the gate.
    """

    depth: np.ndarray
    confidence: np.ndarray | None
    frames: np.ndarray
    sigma_rel: float

    @property
    def mean_frames(self) -> float:
        """Mean number of frames pooled per valid sample."""
        valid = self.frames > 0
        return float(self.frames[valid].mean()) if valid.any() else 0.0


def pool_frames(depth, neighbours, *, confidence=None, neighbour_confidences=None,
                tolerance: float = DEFAULT_TOLERANCE, sigma_rel: float | None = None) -> TemporalPool:
    """Average the current ToF frame with the neighbour frames' samples that agree with it.

    Parameters
    ----------
    depth : (h, w) float array
        The current frame's ToF depth in metres at its own raster, NaN = invalid.
    neighbours : sequence of (h, w) float arrays
        The other frames of the window (any order; the window is usually ``radius`` frames
        before and after), the same sensor raster.
    confidence : (h, w) float array, optional
        The current frame's ToF confidence (0..1).
    neighbour_confidences : sequence of (h, w) float arrays or None, optional
        The neighbours' confidences, one per neighbour (None entries for frames without one).
    tolerance : float
        The gate in standard deviations of the difference of two samples (default 3).
    sigma_rel : float, optional
        Relative noise of the depth (noise std = ``sigma_rel * z``); estimated from ``depth`` by
        default.

    Returns
    -------
    TemporalPool

    Raises
    ------
    ParameterError
        Shapes that differ (naming the neighbour), not float depth, inf values, a bad
        ``tolerance`` or ``sigma_rel``, or a confidence list of another length.
    """
    z = _check_depth(depth)
    tol = _check_positive("tolerance", tolerance)
    if sigma_rel is None:
        sigma_rel = estimate_noise(z)
    sigma_rel = _check_positive("sigma_rel", sigma_rel)
    neighbours = list(neighbours)
    if neighbour_confidences is None:
        neighbour_confidences = [None] * len(neighbours)
    neighbour_confidences = list(neighbour_confidences)
    if len(neighbour_confidences) != len(neighbours):
        raise ParameterError(f"neighbour_confidences: expected one per neighbour ({len(neighbours)}), "
                             f"found {len(neighbour_confidences)}")
    conf = None
    if confidence is not None:
        conf = _check_confidence("confidence", confidence, z.shape)

    valid = np.isfinite(z)
    gate = np.where(valid, tol * np.sqrt(2.0) * sigma_rel * np.abs(np.where(valid, z, 0.0)), 0.0)
    total = np.where(valid, z, 0.0).astype(np.float64)
    count = valid.astype(np.int32)
    c_total = conf.astype(np.float64) if conf is not None else None
    c_count = valid.astype(np.int32) if conf is not None else None
    for k, (other, oc) in enumerate(zip(neighbours, neighbour_confidences)):
        try:
            o = _check_depth(other)
        except ParameterError as exc:
            raise ParameterError(f"neighbour {k}: {exc}") from None
        if o.shape != z.shape:
            raise ParameterError(f"neighbour {k}: expected a ToF raster of {z.shape[1]}x{z.shape[0]} (the current "
                                 f"frame's), found {o.shape[1]}x{o.shape[0]}")
        with np.errstate(invalid="ignore"):
            use = valid & np.isfinite(o) & (np.abs(o - z) <= gate)
        total[use] += o[use]
        count += use
        if conf is not None and oc is not None:
            c = _check_confidence(f"neighbour {k}: confidence", oc, z.shape)
            c_total[use] += c[use]
            c_count += use
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(valid, total / np.maximum(count, 1), np.nan).astype(np.float32)
        out_conf = None
        if conf is not None:
            out_conf = np.where(valid, c_total / np.maximum(c_count, 1), conf).astype(np.float32)
    return TemporalPool(depth=out, confidence=out_conf, frames=count.astype(np.uint8), sigma_rel=float(sigma_rel))


def _check_confidence(name, c, shape) -> np.ndarray:
    c = np.asarray(c)
    if c.shape != shape:
        raise ParameterError(f"{name}: expected shape {shape} (the depth's), found {c.shape}")
    if not np.issubdtype(c.dtype, np.floating) and not np.issubdtype(c.dtype, np.integer):
        raise ParameterError(f"{name}: expected numbers 0..1, found dtype {c.dtype}")
    return np.nan_to_num(c.astype(np.float32), nan=0.0)
