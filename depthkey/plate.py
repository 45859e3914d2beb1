"""Reading and writing RGBD plates (plate format v1, ``docs/plate-format.md``).

A plate is a multi-part OpenEXR: part ``rgb`` (R, G, B, optional A at the RGB raster), part
``depth`` (``Z`` metres and optional ``confidence`` / ``amplitude`` at the ToF raster, with the
calibration as ``depthkey:*`` attributes) and, for simulated plates, part ``groundtruth``.
Single-part multilayer EXRs whose depth is already at the RGB raster are read too, in Nuke's
(``R, G, B`` + ``depth.Z``) and Blender's (``<ViewLayer>.Combined.R`` + ``<ViewLayer>.Depth.Z``)
channel naming.

Only this module and :mod:`depthkey.deep` touch files; everything else takes arrays.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ._io import atomic_output, captured_stderr, check_extension, check_windows
from .calib import FORMAT_VERSION, Calibration, load_calibration, sidecar_path
from .errors import CalibrationError, OutputError, ParameterError, PlateError

__all__ = ["Plate", "read_plate", "write_plate", "write_result", "PLATE_LAYOUTS"]

PLATE_LAYOUTS = ("depthkey-v1", "nuke", "blender")
_FLOAT_TYPES = ("half", "float")


@dataclass
class Plate:
    """One frame of an RGBD camera, decoded.

    Attributes
    ----------
    rgb : (H, W, 3) float32
        Scene-linear Rec.709 RGB (camera encodings decoded with colour-science).
    depth : (h, w) float32
        ToF depth in metres at the ToF raster; NaN where there is no measurement.
    calib : Calibration
        How the ToF raster maps onto the RGB raster.
    confidence, amplitude : (h, w) float32 or None
    alpha : (H, W) float32 or None
    color_encoding : str
        The encoding the RGB was stored in (``linear-rec709`` when the header is silent).
    frame : int or None
    timecode : str or None
        ``HH:MM:SS:FF``.
    fps : float or None
    layout : {'depthkey-v1', 'nuke', 'blender'}
    path : str
    ground_truth : dict of str to (H, W) float32
        Channels of a ``groundtruth`` part (``Z`` metres, ``mask.<name>``), empty for camera plates.
    origin : (int, int)
        ``(x, y)`` of the RGB data window's top-left pixel (``(0, 0)`` unless the plate has an
        offset or overscan data window). The arrays hold the data window; results are written
        with the same windows, so they line up with the plate in Nuke.
    display_window : (x, y, width, height) or None
        The RGB part's display window when it differs from the data window (overscan, crop).
    metadata : dict of str to (str, value)
        The RGB part's other header attributes (camera metadata, ``owner``, ``capDate``,
        ``pixelAspectRatio``, ...) as OpenImageIO names them, each with its OpenImageIO type
        name: :func:`write_result` writes them back, so results keep the plate's metadata.
    """

    rgb: np.ndarray
    depth: np.ndarray
    calib: Calibration = field(default_factory=Calibration)
    confidence: np.ndarray | None = None
    amplitude: np.ndarray | None = None
    alpha: np.ndarray | None = None
    color_encoding: str = "linear-rec709"
    frame: int | None = None
    timecode: str | None = None
    fps: float | None = None
    layout: str = "depthkey-v1"
    path: str = ""
    ground_truth: dict[str, np.ndarray] = field(default_factory=dict)
    origin: tuple[int, int] = (0, 0)
    display_window: tuple[int, int, int, int] | None = None
    metadata: dict = field(default_factory=dict)

    @property
    def rgb_size(self) -> tuple[int, int]:
        """(width, height) of the RGB raster."""
        return int(self.rgb.shape[1]), int(self.rgb.shape[0])

    @property
    def tof_size(self) -> tuple[int, int]:
        """(width, height) of the ToF raster."""
        return int(self.depth.shape[1]), int(self.depth.shape[0])

    @property
    def valid(self) -> np.ndarray:
        """Boolean (h, w) map of ToF pixels that carry a measurement."""
        return np.isfinite(self.depth)


# ---------------------------------------------------------------------------- reading


class _Part:
    """One subimage of an EXR as OpenImageIO reports it."""

    def __init__(self, index: int, spec: Any):
        self.index = index
        self.spec = spec
        self.name = spec.get_string_attribute("oiio:subimagename") or spec.get_string_attribute("name") or ""
        self.channels = list(spec.channelnames)
        fmts = list(spec.channelformats) or [spec.format] * len(self.channels)
        self.formats = {c: str(f) for c, f in zip(self.channels, fmts)}

    def label(self) -> str:
        return f"part {self.name!r}" if self.name else f"part {self.index}"


def _open(path: str):
    import OpenImageIO as oiio

    if not os.path.exists(path):
        raise PlateError(f"{path}: file not found")
    if os.path.isdir(path):
        raise PlateError(f"{path}: is a folder, expected an OpenEXR plate")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != b"\x76\x2f\x31\x01":
        raise PlateError(f"{path}: not an OpenEXR file (bad magic number)")
    with captured_stderr():
        inp = oiio.ImageInput.open(path)
    if inp is None:
        msg = oiio.geterror().strip().splitlines()
        raise PlateError(f"{path}: cannot open as OpenEXR ({msg[-1] if msg else 'unknown error'})")
    return inp


def _parts(inp) -> list[_Part]:
    parts = []
    index = 0
    while inp.seek_subimage(index, 0):
        parts.append(_Part(index, inp.spec()))
        index += 1
    return parts


def _read_channels(inp, path: str, part: _Part, names: list[str]) -> dict[str, np.ndarray]:
    """Read the named channels of one part as float32 (H, W) arrays."""
    import OpenImageIO as oiio

    out = {}
    # read the smallest contiguous channel range that covers the wanted ones
    idx = [part.channels.index(n) for n in names]
    lo, hi = min(idx), max(idx) + 1
    with captured_stderr() as printed:
        pixels = inp.read_image(part.index, 0, lo, hi, "float")
    if pixels is None:
        msg = (inp.geterror() or oiio.geterror() or "".join(printed)).strip().splitlines()
        raise PlateError(
            f"{path}: {part.label()} cannot be read, the file may be truncated or corrupt "
            f"({msg[-1] if msg else 'no pixels'})"
        )
    pixels = np.asarray(pixels, dtype=np.float32).reshape(part.spec.height, part.spec.width, hi - lo)
    for n, i in zip(names, idx):
        out[n] = np.ascontiguousarray(pixels[:, :, i - lo])
    return out


def _check_float(path: str, part: _Part, channel: str, allowed=_FLOAT_TYPES) -> None:
    fmt = part.formats.get(channel)
    if fmt not in allowed:
        raise PlateError(
            f"{path}: {part.label()} channel {channel!r} must be {' or '.join(allowed)}, found {fmt}"
        )


def _attr(spec, name: str):
    p = spec.getattribute(name)
    return p


#: Header attributes a result does not take over from its plate: the file's structure, what
#: depthkey writes itself (frame, time code, rate, encoding) and OpenImageIO's own bookkeeping.
_NOT_PASSED = frozenset({"compression", "name", "type", "version", "channels", "chunkCount", "tiles", "lineOrder",
                         "dataWindow", "displayWindow", "chromaticities", "smpte:TimeCode", "FramesPerSecond",
                         "frame"})
_NOT_PASSED_PREFIXES = ("oiio:", "openexr:", "depthkey:")


#: OpenImageIO's names for the standard OpenEXR attributes its EXR reader renames -> OpenEXR's.
_EXR_NAMES = {"Copyright": "owner", "DateTime": "capDate", "ImageDescription": "comments", "ExposureTime": "expTime",
              "FNumber": "aperture", "PixelAspectRatio": "pixelAspectRatio", "XResolution": "xDensity"}
#: ... and the ones it derives (from xDensity and pixelAspectRatio), which OpenEXR does not store.
_OIIO_DERIVED = frozenset({"YResolution", "ResolutionUnit"})


def exr_attributes(metadata: Mapping[str, tuple[str, Any]]) -> dict[str, Any]:
    """The simple attributes of :attr:`Plate.metadata` under the names OpenEXR gives them.

    Strings, ints and floats (and ``screenWindowCenter``'s two floats), for EXR writers that are
    not OpenImageIO (the deep EXR's): ``Copyright`` becomes ``owner`` again, ``DateTime``
    ``capDate``, and so on. Attributes of other types (matrices, vectors, time codes) are left out.
    """
    out: dict[str, Any] = {}
    for name, (typ, value) in metadata.items():
        if name in _OIIO_DERIVED:
            continue
        name = _EXR_NAMES.get(name, name)
        if typ == "string" and isinstance(value, str):
            out[name] = value
        elif typ == "int" and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            out[name] = int(value)
        elif typ == "float" and isinstance(value, (int, float, np.number)) and not isinstance(value, bool):
            out[name] = float(value)
        elif typ == "float2" and name == "screenWindowCenter":
            out[name] = tuple(float(v) for v in value)
    return out


def _meta_from_spec(spec) -> dict[str, Any]:
    meta: dict[str, Any] = {}
    frame = spec.getattribute("depthkey:frame")
    if frame is None:
        frame = spec.getattribute("frame")
    if frame is not None:
        try:
            meta["frame"] = int(frame)
        except (TypeError, ValueError):
            pass
    tc = spec.get_string_attribute("smpte:TimeCode")
    if tc:
        meta["timecode"] = tc
    fps = spec.getattribute("FramesPerSecond")
    if fps is not None:
        try:
            num, den = fps
            meta["fps"] = float(num) / float(den) if den else None
        except (TypeError, ValueError):
            pass
    meta["metadata"] = {a.name: (str(a.type), a.value) for a in spec.extra_attribs
                        if a.name not in _NOT_PASSED and not a.name.startswith(_NOT_PASSED_PREFIXES)}
    meta["origin"] = (int(spec.x), int(spec.y))
    display = (int(spec.full_x), int(spec.full_y), int(spec.full_width), int(spec.full_height))
    if display != (int(spec.x), int(spec.y), int(spec.width), int(spec.height)):
        meta["display_window"] = display
    return meta


def _calibration_from_spec(spec, path: str, part: _Part) -> Calibration:
    data = {}
    for attrib in spec.extra_attribs:
        if attrib.name.startswith("depthkey:") and attrib.name not in ("depthkey:frame", "depthkey:colorEncoding"):
            data[attrib.name] = attrib.value
    if "depthkey:version" not in data:
        has_calib = any(k in data for k in ("depthkey:homography", "depthkey:tofIntrinsics", "depthkey:rgbIntrinsics", "depthkey:rgbFromTof"))
        if has_calib:
            raise CalibrationError(f"{path}: {part.label()} has calibration attributes but no depthkey:version")
    return Calibration.from_mapping(data, where=f"{path}: {part.label()}", source="header" if data else "default")


def _decode_rgb(rgb: np.ndarray, encoding: str, where: str) -> np.ndarray:
    from .color import decode_to_linear

    return decode_to_linear(rgb, encoding, where=where)


def _clean_depth(z: np.ndarray) -> np.ndarray:
    z = z.astype(np.float32, copy=True)
    z[~(np.isfinite(z) & (z > 0))] = np.nan
    return z


def read_plate(path: str | os.PathLike, *, calibration: str | os.PathLike | Calibration | None = None) -> Plate:
    """Read an RGBD plate.

    Parameters
    ----------
    path : path-like
        A plate v1 multi-part EXR, or a single-part multilayer EXR in Nuke's or Blender's naming
        whose depth is already at the RGB raster.
    calibration : path-like or Calibration, optional
        Overrides the calibration of the header and of a sidecar ``<plate>.calib.json``.

    Returns
    -------
    Plate
        RGB decoded to scene-linear Rec.709, depth in metres with NaN for "no measurement".

    Raises
    ------
    PlateError
        Missing, truncated or corrupt file; missing part or channel; wrong channel type;
        rasters that do not fit; depth without a single valid sample.
    CalibrationError
        Calibration incomplete, malformed or singular.
    ColorEncodingError
        Unknown ``depthkey:colorEncoding``.
    """
    path = os.fspath(path)
    inp = _open(path)
    try:
        parts = _parts(inp)
        if not parts:
            raise PlateError(f"{path}: holds no image part")
        by_name = {p.name: p for p in parts if p.name}
        if "rgb" in by_name or "depth" in by_name:
            plate = _read_v1(inp, path, by_name)
        else:
            plate = _read_multilayer(inp, path, parts)
    finally:
        inp.close()

    # calibration precedence: explicit argument > sidecar > header
    if calibration is not None:
        plate.calib = calibration if isinstance(calibration, Calibration) else load_calibration(calibration)
    elif os.path.exists(sidecar_path(path)):
        side = sidecar_path(path)
        plate.calib = load_calibration(side, source=f"sidecar:{side}")
    if plate.calib.model == "coaxial" and plate.layout == "depthkey-v1":
        _check_coaxial(plate, path)
    return plate


def _check_coaxial(plate: Plate, path: str) -> None:
    (w, h), (W, H) = plate.tof_size, plate.rgb_size
    if abs(W / w - H / h) > 1e-6 * max(W / w, H / h):
        raise PlateError(
            f"{path}: part 'depth' has no calibration and its raster {w}x{h} does not scale uniformly "
            f"to the RGB raster {W}x{H} (co-axial sensors need the same aspect)"
        )


def _read_v1(inp, path: str, by_name: dict[str, _Part]) -> Plate:
    for needed in ("rgb", "depth"):
        if needed not in by_name:
            found = ", ".join(repr(n) for n in by_name) or "none"
            raise PlateError(f"{path}: missing part {needed!r} (found parts: {found})")
    prgb, pdep = by_name["rgb"], by_name["depth"]
    for c in ("R", "G", "B"):
        if c not in prgb.channels:
            raise PlateError(f"{path}: part 'rgb' is missing channel {c!r} (found {', '.join(prgb.channels)})")
        _check_float(path, prgb, c)
    if "Z" not in pdep.channels:
        raise PlateError(f"{path}: part 'depth' is missing channel 'Z' (found {', '.join(pdep.channels)})")
    _check_float(path, pdep, "Z", ("float",))
    extras = [c for c in ("confidence", "amplitude") if c in pdep.channels]
    for c in extras:
        _check_float(path, pdep, c)

    srgb, sdep = prgb.spec, pdep.spec
    disp_rgb = (srgb.full_x, srgb.full_y, srgb.full_width, srgb.full_height)
    disp_dep = (sdep.full_x, sdep.full_y, sdep.full_width, sdep.full_height)
    if disp_rgb != disp_dep:
        raise PlateError(
            f"{path}: parts 'rgb' and 'depth' must share the display window, found "
            f"{disp_rgb[2]}x{disp_rgb[3]}+{disp_rgb[0]}+{disp_rgb[1]} and {disp_dep[2]}x{disp_dep[3]}+{disp_dep[0]}+{disp_dep[1]}"
        )
    if (sdep.x, sdep.y) != (0, 0):
        raise PlateError(f"{path}: part 'depth' data window must start at (0,0), found ({sdep.x},{sdep.y})")
    if sdep.width > srgb.width or sdep.height > srgb.height:
        raise PlateError(
            f"{path}: part 'depth' raster {sdep.width}x{sdep.height} is larger than the RGB raster {srgb.width}x{srgb.height}"
        )

    rgb_names = ["R", "G", "B"] + (["A"] if "A" in prgb.channels else [])
    ch = _read_channels(inp, path, prgb, rgb_names)
    rgb = np.stack([ch["R"], ch["G"], ch["B"]], axis=-1)
    alpha = ch.get("A")
    encoding = prgb.spec.get_string_attribute("depthkey:colorEncoding") or "linear-rec709"
    rgb = _decode_rgb(rgb, encoding, where=f"{path}: part 'rgb' depthkey:colorEncoding")

    dch = _read_channels(inp, path, pdep, ["Z"] + extras)
    depth = _clean_depth(dch["Z"])
    if not np.isfinite(depth).any():
        raise PlateError(f"{path}: part 'depth' channel 'Z' has no valid sample (all <= 0 or non-finite)")
    calib = _calibration_from_spec(sdep, path, pdep)
    confidence = _check_confidence(path, dch.get("confidence"))

    gt: dict[str, np.ndarray] = {}
    pgt = by_name.get("groundtruth")
    if pgt is not None and pgt.channels:
        gt = _read_channels(inp, path, pgt, list(pgt.channels))

    meta = _meta_from_spec(srgb)
    return Plate(
        rgb=rgb,
        depth=depth,
        calib=calib,
        confidence=confidence,
        amplitude=dch.get("amplitude"),
        alpha=alpha,
        color_encoding=encoding,
        layout="depthkey-v1",
        path=path,
        ground_truth=gt,
        **meta,
    )


def _check_confidence(path: str, conf: np.ndarray | None) -> np.ndarray | None:
    """The depth part's ``confidence``: 0..1 (the upscaler compares it with ``min_confidence``), NaN as 0.

    A camera SDK's 0..255 or 0..4095 scale would silently disable the flying-pixel test, so it is
    refused with the range found."""
    if conf is None:
        return None
    finite = np.isfinite(conf)
    if finite.any():
        lo, hi = float(conf[finite].min()), float(conf[finite].max())
        if lo < 0.0 or hi > 1.0 + 1e-3:
            raise PlateError(f"{path}: part 'depth' channel 'confidence' must lie in 0..1, found {lo:g}..{hi:g} "
                             "(scale it to 0..1, or leave the channel out)")
    return np.clip(np.where(finite, conf, 0.0), 0.0, 1.0).astype(np.float32)


def _find_blender(channels: dict[str, tuple[_Part, str]]) -> tuple[list[str], str, str | None] | None:
    for name in channels:
        if name.endswith(".Combined.R"):
            layer = name[: -len(".Combined.R")]
            rgb = [f"{layer}.Combined.{c}" for c in "RGB"]
            z = f"{layer}.Depth.Z"
            if all(c in channels for c in rgb) and z in channels:
                a = f"{layer}.Combined.A"
                return rgb, z, a if a in channels else None
    return None


def _read_multilayer(inp, path: str, parts: list[_Part]) -> Plate:
    # channel name -> (part, name); Blender 5 writes one part per pass, older versions one part
    channels: dict[str, tuple[_Part, str]] = {}
    for p in parts:
        for c in p.channels:
            channels.setdefault(c, (p, c))
    if all(c in channels for c in "RGB") and "depth.Z" in channels:
        layout, rgb_names, z_name = "nuke", ["R", "G", "B"], "depth.Z"
        a_name = "A" if "A" in channels else None
    else:
        found = _find_blender(channels)
        if found is None:
            listed = ", ".join(list(channels)[:12]) + (" ..." if len(channels) > 12 else "")
            raise PlateError(
                f"{path}: missing part 'rgb'/'depth' and no multilayer RGB + depth channels "
                f"(expected R,G,B + depth.Z or <ViewLayer>.Combined.R.. + <ViewLayer>.Depth.Z; found {listed})"
            )
        layout = "blender"
        rgb_names, z_name, a_name = found
    arrays: dict[str, np.ndarray] = {}
    sizes = set()
    for name in rgb_names + [z_name] + ([a_name] if a_name else []):
        part, cname = channels[name]
        _check_float(path, part, cname, ("float",) if name == z_name else _FLOAT_TYPES)
        arrays.update(_read_channels(inp, path, part, [cname]))
        sizes.add((part.spec.width, part.spec.height))
    if len(sizes) != 1:
        raise PlateError(f"{path}: RGB and depth channels have different rasters {sorted(sizes)}")
    rgb = np.stack([arrays[n] for n in rgb_names], axis=-1)
    depth = _clean_depth(arrays[z_name])
    if not np.isfinite(depth).any():
        raise PlateError(f"{path}: channel {z_name!r} has no valid sample (all <= 0 or non-finite)")
    first = channels[rgb_names[0]][0]
    encoding = first.spec.get_string_attribute("depthkey:colorEncoding") or "linear-rec709"
    rgb = _decode_rgb(rgb, encoding, where=f"{path}: depthkey:colorEncoding")
    return Plate(
        rgb=rgb,
        depth=depth,
        calib=Calibration(source="default"),
        alpha=arrays.get(a_name) if a_name else None,
        color_encoding=encoding,
        layout=layout,
        path=path,
        **_meta_from_spec(first.spec),
    )


# ---------------------------------------------------------------------------- writing


def _as_2d(name: str, arr, shape: tuple[int, int] | None = None) -> np.ndarray:
    a = np.asarray(arr)
    if a.ndim != 2:
        raise ParameterError(f"{name} must be a 2-D (H, W) array, found shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ParameterError(f"{name} must have shape {shape}, found {a.shape}")
    return a


def _timecode_value(tc: str) -> tuple[int, int]:
    """SMPTE 12M BCD time code word from ``HH:MM:SS:FF``."""
    try:
        hh, mm, ss, ff = (int(x) for x in tc.replace(";", ":").split(":"))
    except ValueError:
        raise ParameterError(f"timecode must be 'HH:MM:SS:FF', found {tc!r}") from None

    def bcd(v: int) -> int:
        return ((v // 10) << 4) | (v % 10)

    return (bcd(hh) << 24) | (bcd(mm) << 16) | (bcd(ss) << 8) | bcd(ff), 0


def _set_meta(spec, *, frame, timecode, fps) -> None:
    import OpenImageIO as oiio

    if frame is not None:
        spec.attribute("depthkey:frame", int(frame))
    if timecode:
        spec.attribute("smpte:TimeCode", oiio.TypeTimeCode, _timecode_value(timecode))
    if fps:
        frac = _fps_fraction(float(fps))
        spec.attribute("FramesPerSecond", oiio.TypeRational, frac)


def _fps_fraction(fps: float) -> tuple[int, int]:
    for num, den in ((24000, 1001), (30000, 1001), (60000, 1001)):
        if abs(fps - num / den) < 1e-3:
            return num, den
    from fractions import Fraction

    f = Fraction(fps).limit_denominator(1001)
    return f.numerator, f.denominator


def _spec(width: int, height: int, channels: list[str], fmt: str, name: str, compression: str, formats=None):
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(width, height, len(channels), fmt)
    spec.channelnames = tuple(channels)
    if formats is not None:
        spec.channelformats = tuple(oiio.TypeDesc(f) for f in formats)
    spec.attribute("name", name)
    spec.attribute("compression", compression)
    return spec


def _write_parts(tmp: str, specs: list, pixels: list[np.ndarray], path) -> None:
    """Write the parts into ``tmp``; errors name ``path``, the file the user asked for."""
    import OpenImageIO as oiio

    name = os.path.abspath(os.fspath(path))
    out = oiio.ImageOutput.create(tmp)
    if out is None:
        raise OutputError(f"{name}: OpenImageIO cannot create an EXR writer ({oiio.geterror()})")
    try:
        if not out.open(tmp, specs):
            raise OutputError(f"{name}: cannot open for writing ({out.geterror().replace(tmp, name)})")
        for i, (spec, px) in enumerate(zip(specs, pixels)):
            if i and not out.open(tmp, spec, "AppendSubimage"):
                raise OutputError(f"{name}: cannot add part {i} ({out.geterror().replace(tmp, name)})")
            if not out.write_image(px):
                raise OutputError(f"{name}: cannot write part {i} ({out.geterror().replace(tmp, name)})")
    finally:
        out.close()


def write_plate(
    path: str | os.PathLike,
    rgb: np.ndarray,
    depth: np.ndarray,
    *,
    calib: Calibration | None = None,
    confidence: np.ndarray | None = None,
    amplitude: np.ndarray | None = None,
    alpha: np.ndarray | None = None,
    color_encoding: str = "linear-rec709",
    frame: int | None = None,
    timecode: str | None = None,
    fps: float | None = None,
    ground_truth: Mapping[str, np.ndarray] | None = None,
    rgb_half: bool = True,
    compression: str = "zip",
    ground_truth_compression: str = "pxr24",
) -> str:
    """Write a plate v1 multi-part EXR (atomically: temporary file, then rename).

    Parameters
    ----------
    path : path-like
    rgb : (H, W, 3) float
        Stored as given (already in ``color_encoding``; no conversion happens here).
    depth : (h, w) float
        ToF depth in metres; NaN is stored as 0 (= no measurement).
    calib : Calibration, optional
        Written as ``depthkey:*`` attributes of part ``depth``; ``None`` or ``coaxial`` writes
        only ``depthkey:version``.
    confidence, amplitude : (h, w) float, optional
    alpha : (H, W) float, optional
    color_encoding : str
        Stored as ``depthkey:colorEncoding`` (must be a name of ``depthkey.color.COLOR_ENCODINGS``).
    frame, timecode, fps : optional
        ``depthkey:frame``, the standard ``timeCode`` and ``framesPerSecond`` attributes.
    ground_truth : mapping of channel name to (H, W) float, optional
        Written to a third part ``groundtruth`` (e.g. ``Z`` in metres and ``mask.<name>``).
    rgb_half : bool
        Store RGB(A) as half (default) or float.
    compression, ground_truth_compression : str
        OpenEXR compression names (``zip``, ``piz``, ``pxr24`` ...).

    Returns
    -------
    str
        The absolute path written.
    """
    from .color import COLOR_ENCODINGS
    from .errors import ColorEncodingError

    check_extension(path, (".exr",), "OpenEXR output")  # before any work
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ParameterError(f"rgb must be an (H, W, 3) array, found shape {rgb.shape}")
    H, W = rgb.shape[:2]
    depth = _as_2d("depth", depth)
    h, w = depth.shape
    if w > W or h > H:
        raise ParameterError(f"depth raster {w}x{h} must not be larger than the RGB raster {W}x{H}")
    if color_encoding not in COLOR_ENCODINGS:
        raise ColorEncodingError(
            f"color_encoding {color_encoding!r} is unknown; valid: {', '.join(COLOR_ENCODINGS)}"
        )
    calib = calib or Calibration()
    calib.validate("calib")

    rgb_fmt = "half" if rgb_half else "float"
    rgb_ch = ["R", "G", "B"]
    rgb_px = [rgb[..., 0], rgb[..., 1], rgb[..., 2]]
    if alpha is not None:
        rgb_ch.append("A")
        rgb_px.append(_as_2d("alpha", alpha, (H, W)))
    s_rgb = _spec(W, H, rgb_ch, rgb_fmt, "rgb", compression)
    s_rgb.attribute("depthkey:colorEncoding", color_encoding)
    _set_meta(s_rgb, frame=frame, timecode=timecode, fps=fps)
    px_rgb = np.stack(rgb_px, axis=-1).astype(np.float16 if rgb_half else np.float32)

    z = np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)
    d_ch, d_px = ["Z"], [z]
    for name, arr in (("confidence", confidence), ("amplitude", amplitude)):
        if arr is not None:
            arr = np.nan_to_num(_as_2d(name, arr, (h, w)).astype(np.float32))
            if name == "confidence" and (arr.min() < 0 or arr.max() > 1):
                raise ParameterError(f"confidence must lie in 0..1, found {arr.min():g}..{arr.max():g}")
            d_ch.append(name)
            d_px.append(arr)
    s_dep = _spec(w, h, d_ch, "float", "depth", compression)
    s_dep.full_width, s_dep.full_height = W, H
    _set_attrs(s_dep, calib.to_header())
    _set_meta(s_dep, frame=frame, timecode=None, fps=None)
    specs, pixels = [s_rgb, s_dep], [px_rgb, np.stack(d_px, axis=-1)]

    if ground_truth:
        names = list(ground_truth)
        arrays = [_as_2d(f"ground_truth[{n!r}]", ground_truth[n], (H, W)).astype(np.float32) for n in names]
        formats = ["float" if n == "Z" else "half" for n in names]
        s_gt = _spec(W, H, names, "float", "groundtruth", ground_truth_compression, formats=formats)
        specs.append(s_gt)
        gt = np.zeros((H, W, len(names)), dtype=np.float32)
        for i, a in enumerate(arrays):
            gt[..., i] = np.where(np.isfinite(a), a, 0) if names[i] == "Z" else a
        pixels.append(gt)

    with atomic_output(path) as tmp:
        _write_parts(tmp, specs, pixels, path)
    return os.path.abspath(os.fspath(path))


def _set_attrs(spec, attrs: Mapping[str, Any]) -> None:
    import OpenImageIO as oiio

    for name, value in attrs.items():
        if isinstance(value, (int, np.integer)):
            spec.attribute(name, int(value))
            continue
        arr = np.asarray(value, dtype=np.float32)
        if arr.shape == (3, 3):
            spec.attribute(name, oiio.TypeMatrix33, tuple(float(v) for v in arr.ravel()))
        elif arr.shape == (4, 4):
            spec.attribute(name, oiio.TypeMatrix44, tuple(float(v) for v in arr.ravel()))
        else:
            spec.attribute(name, oiio.TypeDesc(f"float[{arr.size}]"), tuple(float(v) for v in arr.ravel()))


def write_result(
    path: str | os.PathLike,
    rgb: np.ndarray,
    layers: Mapping[str, np.ndarray],
    *,
    frame: int | None = None,
    timecode: str | None = None,
    fps: float | None = None,
    attributes: Mapping[str, Any] | None = None,
    compression: str = "zip",
    origin: tuple[int, int] = (0, 0),
    display_window: tuple[int, int, int, int] | None = None,
    metadata: Mapping[str, tuple[str, Any]] | None = None,
) -> str:
    """Write a processed frame as one single-part multilayer EXR (atomically).

    Channel names follow the ``layer.channel`` convention that Nuke and Blender's Image node
    both show as passes: ``R, G, B`` (half, scene-linear Rec.709), then each entry of
    ``layers`` as given, e.g. ``depth.Z`` (float, metres at the RGB raster) and ``key.A``.
    Channels named ``*.Z`` and ``*.id`` are stored as float, others as half. ``origin`` (the
    data window's top-left pixel) and ``display_window`` (``(x, y, width, height)``, None = the
    data window) give the file a plate's windows (:attr:`Plate.origin`, :attr:`Plate.display_window`),
    ``metadata`` its other header attributes (:attr:`Plate.metadata`: name -> (OpenImageIO type
    name, value); one OpenImageIO cannot store again is left out); ``attributes`` and the frame /
    time code / rate given here take precedence.
    """
    import OpenImageIO as oiio

    check_extension(path, (".exr",), "OpenEXR output")  # before any work
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ParameterError(f"rgb must be an (H, W, 3) array, found shape {rgb.shape}")
    H, W = rgb.shape[:2]
    names = ["R", "G", "B"]
    formats = ["half"] * 3
    arrays = [rgb[..., 0], rgb[..., 1], rgb[..., 2]]
    for name, arr in layers.items():
        names.append(name)
        formats.append("float" if name.endswith((".Z", ".id")) else "half")
        arrays.append(_as_2d(f"layer {name!r}", arr, (H, W)))
    origin, display_window = check_windows(origin, display_window)
    spec = _spec(W, H, names, "float", "result", compression, formats=formats)
    spec.x, spec.y = origin
    spec.full_x, spec.full_y, spec.full_width, spec.full_height = display_window or (*origin, W, H)
    # a single part carries no part name: Blender would take a named part for a render layer
    # and split the RGB from the depth/key passes
    spec.erase_attribute("name")
    for key, (typ, value) in (metadata or {}).items():
        try:
            spec.attribute(key, oiio.TypeDesc(typ), value)
        except (TypeError, ValueError, RuntimeError):  # passed through as far as it goes: never a reason to fail
            continue
    spec.attribute("depthkey:version", FORMAT_VERSION)
    _set_meta(spec, frame=frame, timecode=timecode, fps=fps)
    for key, value in (attributes or {}).items():
        if isinstance(value, str):
            spec.attribute(key, value)
        elif isinstance(value, (int, np.integer)):
            spec.attribute(key, int(value))
        elif isinstance(value, (float, np.floating)):
            spec.attribute(key, oiio.TypeFloat, float(value))
        elif isinstance(value, (tuple, list, np.ndarray)) and len(value) and all(
                isinstance(v, (int, float, np.integer, np.floating)) for v in value):
            # float[n]; "chromaticities" float[8] becomes the standard EXR attribute
            spec.attribute(key, oiio.TypeDesc(f"float[{len(value)}]"), tuple(float(v) for v in value))
        else:
            raise ParameterError(f"attribute {key!r} must be a str, int, float or a sequence of numbers, "
                                 f"found {type(value).__name__}")
    px = np.stack([np.asarray(a, dtype=np.float32) for a in arrays], axis=-1)
    with atomic_output(path) as tmp:
        _write_parts(tmp, [spec], [px], path)
    return os.path.abspath(os.fspath(path))
