"""One frame, end to end: plate -> registered depth -> upscaled depth -> key -> result EXR."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .errors import ParameterError
from .key import key_depth
from .plate import Plate, read_plate, write_result
from .register import REGISTER_BASES, Registration, register_depth

__all__ = ["ProcessConfig", "FrameResult", "process_plate", "process_file"]


@dataclass
class ProcessConfig:
    """What ``depthkey process`` does to a frame.

    Attributes
    ----------
    method : str
        Upscaling method (``bicubic``, ``bilinear``, ``nearest``, or any name of
        ``depthkey.upscale.UPSCALE_METHODS``).
    near, far : float or None
        Depth range of the key in metres; no key when either is None.
    softness : float
        Key falloff in metres (0 = hard key).
    invert : bool
        Invert the key.
    method_params : dict
        Extra keyword arguments for the upscaler.
    """

    method: str = "bicubic"
    near: float | None = None
    far: float | None = None
    softness: float = 0.0
    invert: bool = False
    method_params: dict = field(default_factory=dict)


@dataclass
class FrameResult:
    """Everything one frame produced, at the RGB raster."""

    depth: np.ndarray
    key: np.ndarray | None
    registration: Registration
    layers: dict[str, np.ndarray] = field(default_factory=dict)


def process_plate(plate: Plate, config: ProcessConfig | None = None) -> FrameResult:
    """Register, upscale and key one plate (arrays in, arrays out)."""
    config = config or ProcessConfig()
    # shared-lens rigs with a homography / distortion: the naive bases sample each RGB pixel's exact
    # pre-image in the ToF raster; everything else works on the registered aligned grid
    naive = config.method in REGISTER_BASES and not config.method_params and plate.calib.model != "coaxial"
    reg = register_depth(plate.depth, plate.calib, plate.rgb_size, base=config.method if naive else None)
    if naive:
        depth = reg.base
    else:
        from .upscale import upscale

        depth = upscale(plate.rgb, reg.grid, method=config.method, **config.method_params)
    key = None
    if (config.near is None) != (config.far is None):
        raise ParameterError("a key needs both near and far (metres)")
    if config.near is not None:
        key = key_depth(depth, near=config.near, far=config.far, softness=config.softness, invert=config.invert)
    layers = {"depth.Z": depth}
    if key is not None:
        layers["key.A"] = key
    return FrameResult(depth=depth, key=key, registration=reg, layers=layers)


def process_file(
    plate_path: str | os.PathLike,
    out_path: str | os.PathLike,
    config: ProcessConfig | None = None,
    *,
    calibration: str | os.PathLike | None = None,
    preview: str | os.PathLike | None = None,
) -> dict[str, str]:
    """Read a plate, process it and write the result EXR (and optionally a preview PNG).

    Returns a dict of what was written (``{'exr': path, 'preview': path}``).
    """
    config = config or ProcessConfig()
    plate = read_plate(plate_path, calibration=calibration)
    result = process_plate(plate, config)
    attrs = {
        "depthkey:method": config.method,
        "depthkey:source": os.path.basename(os.fspath(plate_path)),
        "depthkey:colorEncoding": "linear-rec709",
    }
    if config.near is not None:
        attrs["depthkey:keyNear"] = float(config.near)
        attrs["depthkey:keyFar"] = float(config.far)
    written = {
        "exr": write_result(
            out_path, plate.rgb, result.layers, frame=plate.frame, timecode=plate.timecode, fps=plate.fps, attributes=attrs
        )
    }
    if preview is not None:
        from .viz import colorize_depth, display_rgb, side_by_side, write_png

        tiles = [display_rgb(plate.rgb), colorize_depth(result.depth)]
        if result.key is not None:
            tiles.append((result.key * 255 + 0.5).astype(np.uint8))
        written["preview"] = write_png(preview, side_by_side(*tiles, width=2880))
    return written
