"""Depth layers: the plate sliced into RGBA layers by depth, for putting CG between them.

Depth planes ``p_0 < p_1 < ... < p_{n-1}`` (metres) cut the scene into ``n + 1`` slices
``[0, p_0), [p_0, p_1), ..., [p_{n-1}, inf)``; every pixel with a depth belongs to exactly one
slice. Each slice is an RGBA layer of the plate, premultiplied by its matte, so the layers add
up (``plus``) to the plate. With superpixel ``labels`` the mattes are anti-aliased from the RGB
where a slice boundary runs along a superpixel boundary (as :func:`depthkey.key.antialias_matte`
does for keys): the pixel is shared between the two slices by its colour coverage, and the
mattes still sum to 1.

The planes are given, or found at the valleys of the depth histogram (:func:`depth_planes`).
:func:`write_layers` writes the layers into one multilayer EXR whose channel names
(``layer0_0m00_to_1m80.R`` ...) Blender's Image node and Nuke both show as layers / passes.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import OutputError, ParameterError
from .key import _as_labels, _as_rgb, check_depth, edge_coverage, label_edges

__all__ = ["DepthLayer", "depth_layers", "depth_planes", "layer_channels", "layer_name", "write_layers"]


@dataclass(frozen=True)
class DepthLayer:
    """One depth slice of the plate.

    Attributes
    ----------
    index : int
        0 = nearest.
    name : str
        EXR layer name, e.g. ``layer0_0m00_to_1m80`` (see :func:`layer_name`).
    near, far : float
        The slice ``[near, far)`` in metres (``far = inf`` for the farthest).
    rgba : (H, W, 4) float32
        Scene-linear RGB premultiplied by the matte (and the plate's alpha), and that alpha.
    """

    index: int
    name: str
    near: float
    far: float
    rgba: np.ndarray

    @property
    def matte(self) -> np.ndarray:
        """(H, W) float32 alpha of the layer."""
        return self.rgba[..., 3]


def _metres(value: float) -> str:
    if math.isinf(value):
        return "inf"
    cm = int(round(value * 100))
    return f"{cm // 100}m{cm % 100:02d}"


def layer_name(index: int, near: float, far: float) -> str:
    """EXR layer name of a slice: ``layer<index>_<near>_to_<far>``, metres written as ``1m80``.

    Only ``[A-Za-z0-9_]``: no dots (Blender and Nuke split channel names at dots into
    layer / pass / channel) and nothing Nuke would rename.
    """
    return f"layer{index}_{_metres(near)}_to_{_metres(far)}"


def _check_planes(planes) -> np.ndarray:
    p = np.asarray(planes, dtype=np.float64)
    if p.ndim != 1:
        raise ParameterError(f"planes must be a 1-D sequence of depths in metres, found shape {p.shape}")
    if p.size and not np.all(np.isfinite(p)):
        raise ParameterError(f"planes must be finite depths in metres, found {p.tolist()}")
    if p.size and p.min() <= 0:
        raise ParameterError(f"planes must be positive depths in metres, found {p.tolist()}")
    if p.size > 1 and not np.all(np.diff(p) > 0):
        raise ParameterError(f"planes must be sorted ascending without repeats (metres), found {p.tolist()}")
    return p


def depth_planes(depth: np.ndarray, n_layers: int, *, bins: int = 256, smoothing: float = 2.0) -> np.ndarray:
    """Depth planes that split the scene into ``n_layers`` slices at histogram valleys.

    The histogram of the valid depths (``bins`` bins over their range) is smoothed with a
    Gaussian of ``smoothing`` bins; its ``n_layers - 1`` most prominent local minima (ties:
    the nearer) become the planes (bin centres). If there are fewer valleys, the most
    populated slice is split at its median depth until there are enough.

    Parameters
    ----------
    depth : (H, W) float
        Metres; NaN = invalid (ignored).
    n_layers : int
        Number of slices, ``>= 1``.
    bins : int
        Histogram bins (``>= 8``).
    smoothing : float
        Gaussian sigma in bins (``>= 0``).

    Returns
    -------
    (n_layers - 1,) float64
        Sorted ascending, metres.

    Raises
    ------
    ParameterError
        Bad ``n_layers`` / ``bins`` / ``smoothing``, no valid depth, or too few distinct depths.
    """
    from scipy.ndimage import gaussian_filter1d
    from scipy.signal import find_peaks

    if isinstance(n_layers, bool) or not isinstance(n_layers, (int, np.integer)) or n_layers < 1:
        raise ParameterError(f"n_layers must be an int >= 1, found {n_layers!r}")
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 8:
        raise ParameterError(f"bins must be an int >= 8, found {bins!r}")
    if not (isinstance(smoothing, (int, float, np.floating)) and math.isfinite(smoothing) and smoothing >= 0):
        raise ParameterError(f"smoothing must be a number of bins >= 0, found {smoothing!r}")
    d = check_depth(depth)
    v = d[np.isfinite(d) & (d > 0)].astype(np.float64)
    if v.size == 0:
        raise ParameterError("depth has no valid (finite, positive) value to split into layers")
    if n_layers == 1:
        return np.zeros(0)
    lo, hi = float(v.min()), float(v.max())
    if hi <= lo:
        raise ParameterError(f"cannot split into {n_layers} layers: every valid depth is {lo:g} m")
    hist, edges = np.histogram(v, bins=int(bins), range=(lo, hi))
    centres = 0.5 * (edges[:-1] + edges[1:])
    h = gaussian_filter1d(hist.astype(np.float64), smoothing, mode="constant") if smoothing > 0 else hist.astype(np.float64)
    idx, props = find_peaks(-h, prominence=0)
    keep = props["prominences"] > 0
    idx, prom = idx[keep], props["prominences"][keep]
    order = np.lexsort((idx, -prom))[: n_layers - 1]
    planes = sorted(float(centres[i]) for i in idx[order])
    while len(planes) < n_layers - 1:
        bounds = [lo] + planes + [np.inf]
        which = np.searchsorted(np.asarray(planes), v, side="right") if planes else np.zeros(v.size, int)
        pop = np.bincount(which, minlength=len(bounds) - 1)
        for k in np.argsort(-pop, kind="stable"):
            inside = v[which == k]
            cut = float(np.median(inside))
            if inside.size and bounds[k] < cut < bounds[k + 1] and cut > inside.min():
                planes = sorted(planes + [cut])
                break
        else:
            raise ParameterError(
                f"cannot split into {n_layers} layers: the depths hold only {len(planes) + 1} separable slices"
            )
    return np.asarray(planes, dtype=np.float64)


def depth_layers(
    rgb: np.ndarray,
    depth: np.ndarray,
    *,
    planes: Sequence[float] | None = None,
    n_layers: int | None = None,
    alpha: np.ndarray | None = None,
    labels: np.ndarray | None = None,
) -> list[DepthLayer]:
    """Slice the plate into RGBA depth layers.

    Parameters
    ----------
    rgb : (H, W, 3) float
        Scene-linear Rec.709 plate (straight colour).
    depth : (H, W) float
        Metres at the RGB raster, NaN = invalid (such pixels are in no layer).
    planes : sequence of float, optional
        Depth planes in metres, sorted ascending; ``k`` planes give ``k + 1`` layers.
    n_layers : int, optional
        Instead of ``planes``: the number of layers, split at histogram valleys
        (:func:`depth_planes`). Give exactly one of ``planes`` / ``n_layers``.
    alpha : (H, W) float in [0, 1], optional
        The plate's straight alpha; multiplies every layer.
    labels : (H, W) int, optional
        Superpixel ids: anti-alias the layer boundaries that run along superpixel boundaries
        from the colours of the two superpixels (the mattes still sum to 1).

    Returns
    -------
    list of DepthLayer
        Near to far. ``sum(layer.rgba)`` is the premultiplied plate wherever depth is valid.

    Raises
    ------
    ParameterError
        Both or neither of ``planes`` / ``n_layers``; planes unsorted, repeated, not positive or
        not finite; shapes that do not match; negative depths.
    """
    d = check_depth(depth)
    H, W = d.shape
    img = _as_rgb(rgb, (H, W))
    if (planes is None) == (n_layers is None):
        raise ParameterError("give exactly one of planes (depths in metres) or n_layers")
    p = _check_planes(planes) if planes is not None else depth_planes(d, n_layers)
    if alpha is None:
        s = np.ones((H, W), np.float32)
    else:
        s = np.asarray(alpha)
        if s.shape != (H, W):
            raise ParameterError(f"alpha must have shape {(H, W)}, found {s.shape}")
        s = np.nan_to_num(s.astype(np.float32), nan=0.0)
    valid = np.isfinite(d)
    which = np.where(valid, np.searchsorted(p, np.nan_to_num(d, nan=0.0), side="right"), -1).astype(np.int32)
    n = p.size + 1
    mattes = np.zeros((n, H, W), np.float32)
    rows, cols = np.nonzero(valid)
    mattes[which[valid], rows, cols] = 1.0
    if labels is not None:
        lab = _as_labels(labels, (H, W))
        values = np.where(valid, which, np.nan).astype(np.float32)
        partner, partner_layer = label_edges(lab, values, threshold=0.0)
        cover = edge_coverage(img, lab, partner)
        er, ec = np.nonzero(partner >= 0)
        own = which[er, ec]
        other = partner_layer[er, ec].astype(np.int32)
        a = cover[er, ec]
        mattes[own, er, ec] = a
        mattes[other, er, ec] += 1.0 - a
    bounds = np.concatenate([[0.0], p, [np.inf]])
    layers = []
    for i in range(n):
        m = mattes[i] * s
        rgba = np.empty((H, W, 4), np.float32)
        rgba[..., :3] = img * m[..., None]
        rgba[..., 3] = m
        layers.append(DepthLayer(i, layer_name(i, bounds[i], bounds[i + 1]), float(bounds[i]), float(bounds[i + 1]), rgba))
    return layers


def layer_channels(layers: Sequence[DepthLayer]) -> dict[str, np.ndarray]:
    """EXR channels of the layers, ``{"<name>.R": (H, W), ..., "<name>.A": ...}``, e.g. to add
    them to a result file written by :func:`depthkey.plate.write_result`."""
    channels: dict[str, np.ndarray] = {}
    for ly in layers:
        for c, ch in enumerate("RGBA"):
            channels[f"{ly.name}.{ch}"] = ly.rgba[..., c]
    return channels


def write_layers(
    path: str | os.PathLike,
    layers: Sequence[DepthLayer],
    *,
    rgb: np.ndarray | None = None,
    depth: np.ndarray | None = None,
    frame: int | None = None,
    timecode: str | None = None,
    fps: float | None = None,
    attributes: Mapping[str, Any] | None = None,
    compression: str = "zip",
    origin: tuple[int, int] = (0, 0),
    display_window: tuple[int, int, int, int] | None = None,
) -> str:
    """Write depth layers as the layers of one multilayer EXR (atomically).

    Channels: ``R, G, B`` (the plate, default: the sum of the layers), then for every layer
    ``<name>.R, .G, .B, .A`` (half, premultiplied) and, if ``depth`` is given, ``depth.Z``
    (float, metres). Nuke lists each ``<name>`` as a layer; Blender's Image node shows it as
    a pass (an output socket) with its alpha. Attributes ``depthkey:layers`` (one
    ``name=near..far`` per layer, metres) and ``depthkey:layerPlanes``. ``origin`` and
    ``display_window`` give the file a plate's windows (see :func:`depthkey.plate.write_result`).

    Returns
    -------
    str
        The absolute path written.

    Raises
    ------
    ParameterError
        No layers, layers of different sizes, repeated names.
    OutputError
        The output folder does not exist or is not writable (no partial file is left).
    """
    from ._io import check_writable
    from .plate import write_result

    check_writable(path)
    if not layers:
        raise ParameterError("layers must hold at least one DepthLayer")
    shape = layers[0].rgba.shape
    names = [ly.name for ly in layers]
    if len(set(names)) != len(names):
        raise ParameterError(f"layer names must be unique, found {names}")
    for ly in layers:
        if ly.rgba.shape != shape or len(shape) != 3 or shape[2] != 4:
            raise ParameterError(f"every layer must be (H, W, 4) like the first {shape}, found {ly.rgba.shape} in {ly.name}")
    plate = np.sum([ly.rgba[..., :3] for ly in layers], axis=0) if rgb is None else _as_rgb(rgb, shape[:2])
    channels = layer_channels(layers)
    if depth is not None:
        channels["depth.Z"] = np.nan_to_num(check_depth(depth), nan=0.0)
    attrs: dict[str, Any] = {
        "depthkey:layers": "; ".join(f"{ly.name}={ly.near:g}..{ly.far:g}" for ly in layers),
        "depthkey:layerPlanes": ",".join(f"{ly.far:g}" for ly in layers[:-1]),
    }
    attrs.update(attributes or {})
    try:
        return write_result(path, plate, channels, frame=frame, timecode=timecode, fps=fps, attributes=attrs,
                            compression=compression, origin=origin, display_window=display_window)
    except OutputError:
        raise
    except OSError as exc:  # e.g. the folder refuses new files
        raise OutputError(f"{os.path.abspath(os.fspath(path))}: cannot write layers EXR ({exc.strerror or exc})") from exc
