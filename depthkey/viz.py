"""Display helpers: previews for people (PNG, display-referred sRGB)."""

from __future__ import annotations

import os

import numpy as np

from ._io import atomic_output
from .errors import OutputError

__all__ = ["display_rgb", "colorize_depth", "side_by_side", "write_png"]


def display_rgb(rgb: np.ndarray, *, exposure: float = 0.0) -> np.ndarray:
    """Scene-linear Rec.709 -> 8-bit sRGB (clipped), for previews only."""
    x = np.clip(np.nan_to_num(rgb * (2.0**exposure)), 0.0, 1.0)
    x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (x * 255 + 0.5).astype(np.uint8)


def colorize_depth(depth: np.ndarray, *, near: float | None = None, far: float | None = None) -> np.ndarray:
    """Depth (metres) -> 8-bit RGB with the turbo colour map (near = warm); NaN is black."""
    import cv2

    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d)
    if near is None or far is None:
        lo, hi = (np.percentile(d[valid], [1, 99]) if valid.any() else (0.0, 1.0))
        near = lo if near is None else near
        far = hi if far is None else far
    t = np.clip((far - np.nan_to_num(d, nan=far)) / max(far - near, 1e-6), 0, 1)
    bgr = cv2.applyColorMap((t * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    rgb = bgr[..., ::-1].copy()
    rgb[~valid] = 0
    return rgb


def side_by_side(*images: np.ndarray, width: int | None = None) -> np.ndarray:
    """Concatenate 8-bit images (gray or RGB) horizontally, each resized to the first's height."""
    import cv2

    tiles = []
    height = images[0].shape[0]
    for im in images:
        if im.ndim == 2:
            im = np.repeat(im[..., None], 3, axis=2)
        if im.shape[0] != height:
            w = round(im.shape[1] * height / im.shape[0])
            im = cv2.resize(im, (w, height), interpolation=cv2.INTER_NEAREST)
        tiles.append(im)
    out = np.concatenate(tiles, axis=1)
    if width and out.shape[1] > width:
        h = round(out.shape[0] * width / out.shape[1])
        out = cv2.resize(out, (width, h), interpolation=cv2.INTER_AREA)
    return out


def write_png(path: str | os.PathLike, image: np.ndarray) -> str:
    """Write an 8-bit RGB image as PNG, atomically."""
    import cv2

    with atomic_output(path) as tmp:
        arr = image[..., ::-1] if image.ndim == 3 else image
        if not cv2.imwrite(tmp, np.ascontiguousarray(arr)):
            raise OutputError(f"{path}: cannot write PNG")
    return os.path.abspath(os.fspath(path))
