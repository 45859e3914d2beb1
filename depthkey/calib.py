"""Calibration between the ToF raster and the RGB raster.

Three rig models are supported (``docs/plate-format.md``):

``coaxial``
    Both sensors look through the same lens with the same field of view; the ToF raster is
    a plain rescale of the RGB raster. Used when the plate carries no calibration.
``homography``
    A monocular rig whose sensors share the lens: a 3x3 homography maps ToF pixel coordinates
    to RGB pixel coordinates. Optionally the ToF lens distortion (``tof_intrinsics`` +
    ``tof_distortion``) is removed first.
``two-lens``
    Two cameras side by side: ToF and RGB intrinsics (3x3), Brown-Conrady distortion
    ``k1 k2 p1 p2 k3`` for each, and the rigid transform ``rgb_from_tof`` (4x4, metres).

Coordinates are continuous pixel coordinates with pixel centres at +0.5: the centre of the
top-left pixel is (0.5, 0.5). (OpenCV puts it at (0, 0); :func:`to_opencv_intrinsics`
converts.)
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from .errors import CalibrationError

__all__ = [
    "Calibration",
    "CALIBRATION_MODELS",
    "FORMAT_VERSION",
    "load_calibration",
    "sidecar_path",
    "to_opencv_intrinsics",
]

FORMAT_VERSION = 1
CALIBRATION_MODELS = ("coaxial", "homography", "two-lens")
PREFIX = "depthkey:"

# header / JSON key -> (attribute name of Calibration, shape)
_KEYS = {
    "homography": ("homography", (3, 3)),
    "tofIntrinsics": ("tof_intrinsics", (3, 3)),
    "tofDistortion": ("tof_distortion", (5,)),
    "rgbIntrinsics": ("rgb_intrinsics", (3, 3)),
    "rgbDistortion": ("rgb_distortion", (5,)),
    "rgbFromTof": ("rgb_from_tof", (4, 4)),
}
_TWO_LENS_KEYS = ("tofIntrinsics", "tofDistortion", "rgbIntrinsics", "rgbDistortion", "rgbFromTof")


def _as_matrix(value: Any, shape: tuple, name: str, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: {name} must be numbers of shape {shape}, found {value!r}") from None
    if arr.size != int(np.prod(shape)):
        raise CalibrationError(
            f"{where}: {name} must have {int(np.prod(shape))} values (shape {shape}), found {arr.size}"
        )
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{where}: {name} contains non-finite values")
    return arr


@dataclass(frozen=True, eq=False)
class Calibration:
    """Geometry that maps the ToF raster onto the RGB raster.

    Attributes
    ----------
    model : {'coaxial', 'homography', 'two-lens'}
    homography : (3, 3) float64 or None
        ToF pixel -> RGB pixel, continuous coordinates, centres at +0.5.
    tof_intrinsics, rgb_intrinsics : (3, 3) float64 or None
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels (centres at +0.5).
    tof_distortion, rgb_distortion : (5,) float64 or None
        Brown-Conrady ``k1 k2 p1 p2 k3`` (OpenCV order).
    rgb_from_tof : (4, 4) float64 or None
        Rigid transform of ToF camera coordinates to RGB camera coordinates, metres.
    source : str
        Where the calibration came from: ``'header'``, ``'sidecar:<path>'``, ``'file:<path>'``
        or ``'default'`` (coaxial because nothing was given).
    """

    model: str = "coaxial"
    homography: np.ndarray | None = None
    tof_intrinsics: np.ndarray | None = None
    tof_distortion: np.ndarray | None = None
    rgb_intrinsics: np.ndarray | None = None
    rgb_distortion: np.ndarray | None = None
    rgb_from_tof: np.ndarray | None = None
    source: str = field(default="default", compare=False)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Calibration):
            return NotImplemented
        if self.model != other.model:
            return False
        for attr, _shape in _KEYS.values():
            a, b = getattr(self, attr), getattr(other, attr)
            if (a is None) != (b is None) or (a is not None and not np.allclose(a, b, rtol=1e-6, atol=1e-9)):
                return False
        return True

    __hash__ = None  # mutable numpy members

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, where: str, source: str) -> "Calibration":
        """Build from header attributes or JSON keys (``depthkey:`` prefix optional).

        Raises
        ------
        CalibrationError
            On a wrong version, a malformed or singular matrix, or an incomplete two-lens set.
        """
        values = {}
        for key, value in data.items():
            short = key[len(PREFIX):] if key.startswith(PREFIX) else key
            values[short] = value
        version = values.get("version", FORMAT_VERSION)
        try:
            version_int = int(version)
        except (TypeError, ValueError):
            raise CalibrationError(f"{where}: depthkey:version must be an integer, found {version!r}") from None
        if version_int != FORMAT_VERSION:
            raise CalibrationError(
                f"{where}: unsupported depthkey:version {version_int} (this depthkey reads version {FORMAT_VERSION})"
            )
        kwargs: dict[str, Any] = {}
        for key, (attr, shape) in _KEYS.items():
            if key in values and values[key] is not None:
                kwargs[attr] = _as_matrix(values[key], shape, PREFIX + key, where)
        present_two = [k for k in _TWO_LENS_KEYS if _KEYS[k][0] in kwargs]
        if "homography" in kwargs:
            model = "homography"
            if ("tof_distortion" in kwargs) != ("tof_intrinsics" in kwargs):
                missing = "tofIntrinsics" if "tof_distortion" in kwargs else "tofDistortion"
                raise CalibrationError(
                    f"{where}: homography calibration with ToF lens distortion needs both "
                    f"depthkey:tofIntrinsics and depthkey:tofDistortion; depthkey:{missing} is missing"
                )
        elif present_two:
            missing = [k for k in _TWO_LENS_KEYS if _KEYS[k][0] not in kwargs]
            # distortion may be omitted (= zero); matrices may not
            missing = [k for k in missing if not k.endswith("Distortion")]
            if missing:
                raise CalibrationError(
                    f"{where}: two-lens calibration is missing " + ", ".join(PREFIX + k for k in missing)
                )
            model = "two-lens"
            kwargs.setdefault("tof_distortion", np.zeros(5))
            kwargs.setdefault("rgb_distortion", np.zeros(5))
        else:
            model = "coaxial"
        calib = cls(model=model, source=source, **kwargs)
        calib.validate(where)
        return calib

    def validate(self, where: str = "calibration") -> None:
        """Raise :class:`CalibrationError` unless the matrices are usable."""
        if self.model not in CALIBRATION_MODELS:
            raise CalibrationError(f"{where}: unknown calibration model {self.model!r}, expected one of {CALIBRATION_MODELS}")
        if self.model == "homography":
            if self.homography is None:
                raise CalibrationError(f"{where}: homography model needs depthkey:homography")
            det = float(np.linalg.det(self.homography))
            scale = float(np.abs(self.homography).max()) ** 3
            if not math.isfinite(det) or abs(det) <= 1e-12 * max(scale, 1e-300):
                raise CalibrationError(f"{where}: depthkey:homography is singular (determinant {det:.3g})")
        for name in ("tof_intrinsics", "rgb_intrinsics"):
            k = getattr(self, name)
            if k is None:
                continue
            if k[0, 0] <= 0 or k[1, 1] <= 0 or abs(np.linalg.det(k)) < 1e-12:
                raise CalibrationError(
                    f"{where}: {name} must have positive focal lengths and be invertible, found fx={k[0, 0]:g} fy={k[1, 1]:g}"
                )
        if self.model == "two-lens":
            if self.tof_intrinsics is None or self.rgb_intrinsics is None or self.rgb_from_tof is None:
                raise CalibrationError(f"{where}: two-lens model needs tofIntrinsics, rgbIntrinsics and rgbFromTof")
            t = self.rgb_from_tof
            rot = t[:3, :3]
            if not np.allclose(t[3], [0, 0, 0, 1], atol=1e-6):
                raise CalibrationError(f"{where}: depthkey:rgbFromTof last row must be 0 0 0 1, found {t[3].tolist()}")
            if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or np.linalg.det(rot) <= 0:
                raise CalibrationError(f"{where}: depthkey:rgbFromTof must be a rigid transform (rotation + translation)")

    # ------------------------------------------------------------------ mapping
    def tof_to_rgb_homography(self, tof_size: tuple[int, int], rgb_size: tuple[int, int]) -> np.ndarray:
        """3x3 matrix mapping ToF pixel coordinates to RGB pixel coordinates.

        Only for the ``coaxial`` and ``homography`` models; sizes are ``(width, height)``.
        """
        if self.model == "homography":
            return np.array(self.homography, dtype=np.float64)
        if self.model == "coaxial":
            sx = rgb_size[0] / tof_size[0]
            sy = rgb_size[1] / tof_size[1]
            return np.diag([sx, sy, 1.0])
        raise CalibrationError("two-lens calibration has no single homography; use depthkey.register_depth")

    # ------------------------------------------------------------------ serialization
    def to_header(self) -> dict[str, Any]:
        """Attributes for the ``depth`` part (name -> numpy array / int)."""
        out: dict[str, Any] = {PREFIX + "version": FORMAT_VERSION}
        for key, (attr, _shape) in _KEYS.items():
            value = getattr(self, attr)
            if value is not None:
                out[PREFIX + key] = np.asarray(value, dtype=np.float32)
        return out

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"version": FORMAT_VERSION}
        for key, (attr, _shape) in _KEYS.items():
            value = getattr(self, attr)
            if value is not None:
                out[key] = np.asarray(value, dtype=np.float64).tolist()
        return out

    def with_source(self, source: str) -> "Calibration":
        return replace(self, source=source)

    def describe(self) -> str:
        """A few human-readable lines (used by ``depthkey info``)."""
        lines = [f"model: {self.model} (from {self.source})"]
        for key, (attr, _shape) in _KEYS.items():
            value = getattr(self, attr)
            if value is not None:
                rows = np.atleast_2d(value)
                text = " | ".join(" ".join(f"{v:.6g}" for v in row) for row in rows)
                lines.append(f"{key}: {text}")
        return "\n".join(lines)


def sidecar_path(plate_path: str | os.PathLike) -> str:
    """``<plate>.calib.json`` next to the plate (``shot.0001.exr`` -> ``shot.0001.exr.calib.json``)."""
    return os.fspath(plate_path) + ".calib.json"


def load_calibration(path: str | os.PathLike, *, source: str | None = None) -> Calibration:
    """Read a calibration JSON file (keys as in the header, ``depthkey:`` prefix optional)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise CalibrationError(f"{path}: calibration file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read calibration file ({exc})") from None
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: calibration file is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: calibration file must hold a JSON object, found {type(data).__name__}")
    return Calibration.from_mapping(data, where=path, source=source or f"file:{path}")


def to_opencv_intrinsics(k: np.ndarray) -> np.ndarray:
    """Convert intrinsics from centres-at-+0.5 to OpenCV's centres-at-0 convention."""
    k = np.array(k, dtype=np.float64)
    k[0, 2] -= 0.5
    k[1, 2] -= 0.5
    return k
