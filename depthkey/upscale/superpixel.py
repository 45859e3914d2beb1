"""Superpixel maximum-likelihood depth upscaling (Hach et al. 2016).

The RGB frame is segmented into superpixels; the segmentation is transferred to the naively
(bicubic) upscaled depth; each superpixel gets the maximum-likelihood depth of its ensemble,
the mode of its depth histogram, assigned to the whole region. Depth edges then lie on
superpixel boundaries, which follow RGB edges, and flying pixels, which are rare and spread
over the histogram's tail, never win the vote.

The histogram has ``bins`` equal bins spanning the valid depth range of the frame (the paper
uses 64-1024); the estimate is the mean of the samples in the modal bin (a refinement of the
bin centre that removes the quantisation step). NaN samples of the base never vote; a
superpixel without any valid sample stays NaN.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from depthkey.errors import ParameterError

from .interp import HOLE_RADIUS, base_depth, check_inputs, check_number, finish

__all__ = ["superpixel", "superpixel_modes"]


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


def superpixel_modes(labels: np.ndarray, depth: np.ndarray, *, bins: int = 256):
    """Maximum-likelihood (histogram mode) depth of every superpixel.

    Parameters
    ----------
    labels : (H, W) int
        Superpixel labels 0..n-1.
    depth : (H, W) float
        Depth in metres at the same raster (NaN = no vote).
    bins : int
        Histogram bins over the frame's valid depth range.

    Returns
    -------
    estimate : (n,) float32
        Depth per superpixel in metres (NaN where it has no valid sample).
    share : (n,) float32
        Share of the superpixel's votes in the winning bin (a confidence).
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
    lo, hi = float(depth[valid].min()), float(depth[valid].max())
    return _modes(labels, depth, n, int(bins), lo, hi)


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
    return_labels: bool = False,
):
    """Upscale registered ToF depth with the superpixel ML estimate of Hach et al. (2016).

    Parameters
    ----------
    rgb : (H, W, 3) float32
        Scene-linear Rec.709 RGB, segmented into superpixels.
    depth : (h, w) float32
        Registered ToF depth in metres on the aligned grid, NaN = invalid.
    segmentation : str
        A name of :data:`depthkey.superpixels.SUPERPIXEL_METHODS` (default ``slic``).
    n_segments : int, optional
        Number of superpixels; default one per ToF sample (``h * w``).
    compactness : float, optional
        Passed to the segmentation (method default when None).
    bins : int
        Histogram bins over the valid depth range (Hach et al.: 64-1024). Default 256.
    labels : (H, W) int, optional
        A ready segmentation (skips ``segmentation``).
    seed : int
        Seed of the segmentation.
    hole_radius : int
        See :func:`depthkey.upscale.interp.nearest`.
    return_labels : bool
        Also return the labels.

    Returns
    -------
    (H, W) float32 depth in metres (and the labels when ``return_labels``).

    References
    ----------
    T. Hach, J. Steurer, S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
    Superpixels", IS&T Electronic Imaging 2016, section "Approach".
    """
    rgb, depth = check_inputs(rgb, depth)
    bins = int(check_number("bins", bins, low=2, integer=True))
    H, W = rgb.shape[:2]
    base, _, _, far = base_depth(depth, (H, W), int(hole_radius))
    base = finish(base, far)
    if labels is None:
        from depthkey.superpixels import segment

        n = int(n_segments) if n_segments is not None else depth.shape[0] * depth.shape[1]
        labels = segment(rgb, method=segmentation, n_segments=n, compactness=compactness, seed=seed)
    else:
        labels = np.asarray(labels)
        if labels.shape != (H, W):
            raise ParameterError(f"labels must have shape {(H, W)}, found {labels.shape}")
    est, _share = superpixel_modes(labels, base, bins=bins)
    out = est[labels]
    return (out, labels) if return_labels else out
