"""Shared fixtures: small plates written with the plain OpenEXR bindings (an independent writer)."""

from __future__ import annotations

import numpy as np
import OpenEXR
import pytest


def write_exr_parts(path, parts):
    """parts: list of (name, header-extras, channels dict, (w, h), display (W, H))."""
    exr_parts = []
    for name, extra, channels, (w, h), (W, H) in parts:
        header = {
            "compression": OpenEXR.ZIP_COMPRESSION,
            "type": OpenEXR.scanlineimage,
            "displayWindow": ((0, 0), (W - 1, H - 1)),
            "dataWindow": ((0, 0), (w - 1, h - 1)),
            **extra,
        }
        exr_parts.append(OpenEXR.Part(header, channels, name=name))
    OpenEXR.File(exr_parts).write(str(path))
    return path


def step_scene(W=192, H=108, w=16, h=9, near=1.0, far=3.0, split=0.5):
    """RGB with a colour edge at x = split*W and ToF depth with the matching step."""
    rgb = np.full((H, W, 3), 0.2, np.float32)
    xe = int(round(split * W))
    rgb[:, :xe] = (0.8, 0.3, 0.1)
    z = np.full((h, w), far, np.float32)
    z[:, : int(round(split * w))] = near
    return rgb, z


@pytest.fixture
def independent_plate(tmp_path):
    """A plate v1 written by OpenEXR alone, following docs/plate-format.md."""

    def make(name="plate.exr", rgb=None, z=None, rgb_extra=None, depth_extra=None, rgb_type=np.float16,
             z_type=np.float32, extra_depth_channels=None, drop=()):
        if rgb is None or z is None:
            rgb, z = step_scene()
        H, W = rgb.shape[:2]
        h, w = z.shape
        rgb_ch = {c: rgb[..., i].astype(rgb_type) for i, c in enumerate("RGB") if c not in drop}
        depth_ch = {"Z": z.astype(z_type)} if "Z" not in drop else {"confidence": np.ones_like(z)}
        depth_ch.update(extra_depth_channels or {})
        parts = []
        if "rgb" not in drop:
            parts.append(("rgb", rgb_extra or {}, rgb_ch, (W, H), (W, H)))
        if "depth" not in drop:
            parts.append(("depth", {"depthkey:version": 1, **(depth_extra or {})}, depth_ch, (w, h), (W, H)))
        return write_exr_parts(tmp_path / name, parts)

    return make
