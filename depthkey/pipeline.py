"""One frame, end to end: plate -> registered depth -> upscaled depth -> keys, layers, deep; and a sequence of frames."""

from __future__ import annotations

import operator
import os
from dataclasses import dataclass, field

import numpy as np

from .calib import sidecar_path
from ._finite import all_finite, describe_not_finite
from .color import chromaticities
from .errors import DepthKeyError, ParameterError, PlateError
from .key import key_depth
from .plate import Plate, read_plate, write_result
from .frames import expand, split_numbered
from .register import (REGISTER_BASES, Registration, measured_raster, raster_shift, register_depth, shift_raster,
                       tof_raster_maps)

__all__ = ["ProcessConfig", "FrameResult", "process_plate", "process_file", "process_sequence", "sequence_plan",
           "output_paths", "temporal_neighbours", "PlateWindow"]


#: ``ProcessConfig.window`` values: the results' pixel window.
WINDOWS = ("data", "display")
#: The largest ``ProcessConfig.temporal`` radius (frames each side).
MAX_TEMPORAL = 8


@dataclass
class ProcessConfig:
    """What ``depthkey process`` does to a frame.

    Attributes
    ----------
    method : str
        Upscaling method (any name of ``depthkey.upscale.UPSCALE_METHODS``); default
        ``"superpixel"``, the maximum-likelihood superpixel upscaler (Hach et al. 2016, extended).
        A plate's ToF ``confidence`` channel, when it has one, is registered with the depth and
        given to it (see ``min_confidence``).
    fast : bool
        The superpixel upscaler's preview setting (``preview=True``: half-resolution
        segmentation, about 3x faster, for on-set previews). Ignored by the other methods.
    segmentation : str
        Superpixel engine of the superpixel upscaler (``depthkey.SUPERPIXEL_METHODS``).
    n_segments : int or None
        Superpixels per frame for the superpixel upscaler (default: one per ToF sample).
    near, far : float or None
        Depth range of the key in metres; no key when either is None.
    softness : float
        Key falloff in metres (0 = hard key).
    invert : bool
        Invert the key.
    antialias : bool
        Anti-alias the key (and layers) from the RGB at superpixel boundaries only.
    layers : int, sequence of float or None
        Depth layers: a number of layers split at histogram valleys, or the depth planes (metres).
    deep : bool
        Also write a deep EXR (``<out>.deep.exr``).
    rgb_encoding : str
        Encoding of the RGB written to the results (the plate and the depth layers' RGB, the deep
        samples): one of ``depthkey.color.LINEAR_ENCODINGS``, default ``linear-rec709`` (the working
        space, what Blender's compositor expects); e.g. ``linear-acescg`` for an ACES pipeline. The
        results name it in ``depthkey:colorEncoding`` and in the standard ``chromaticities``.
    window : {'data', 'display'}
        The pixel window of the results of a plate whose RGB data window differs from its
        display window (overscan, or a data window inside the display window). ``'data'``
        (default): the plate's data window, overscan kept, both windows written, so Nuke and
        OpenImageIO place the result by them. ``'display'``: cropped or padded to the display
        window (outside the data window: RGB, key, layers 0, depth NaN, superpixel id -1, no
        deep sample), for Blender, whose compositor ignores the windows and centres an image's
        data window on the render (the add-on and ``render.py`` ask for it).
    min_confidence : float
        Superpixel upscaler, plates with a ToF ``confidence`` channel: samples below this (0..1,
        default 0.5) that lie between two surfaces are flying pixels and never vote, even where
        the geometry alone would take them for a slope (an edge blurred over two samples). 0
        ignores the channel.
    temporal : int
        Temporal pooling of the ToF on a sequence (:mod:`depthkey.temporal`): every ToF sample is
        averaged with the same sensor pixel in up to ``temporal`` frames before and after (found
        on disk by the plate's frame number, ``shot.1004.exr`` ... ``shot.1006.exr``; when both
        plates' headers carry a frame number, these must step as the names do) wherever
        their depths agree within the noise, so a static or slow shot is quieter and its key's
        edges stop chattering, and what moves keeps the current frame's sample. 0 (default):
        off; at most 8. The result names the frames used in ``depthkey:temporalFrames``.
    temporal_tolerance : float
        The agreement gate of the pooling, in standard deviations of the difference of two
        samples (default 3).
    method_params : dict
        Extra keyword arguments for the upscaler.
    """

    method: str = "superpixel"
    fast: bool = False
    segmentation: str = "slic"
    n_segments: int | None = None
    near: float | None = None
    far: float | None = None
    softness: float = 0.0
    invert: bool = False
    antialias: bool = False
    layers: int | tuple | list | None = None
    deep: bool = False
    rgb_encoding: str = "linear-rec709"
    window: str = "data"
    min_confidence: float = 0.5
    temporal: int = 0
    temporal_tolerance: float = 3.0
    method_params: dict = field(default_factory=dict)

    def validate(self) -> None:
        if (self.near is None) != (self.far is None):
            raise ParameterError("a key needs both near and far (metres)")
        if self.near is not None and self.near >= self.far:
            raise ParameterError(f"near must be less than far, found near={self.near:g} far={self.far:g}")
        if self.n_segments is not None and (isinstance(self.n_segments, bool) or not isinstance(self.n_segments, int)
                                            or self.n_segments < 1):
            raise ParameterError(f"n_segments must be a positive whole number, found {self.n_segments!r}")
        if (isinstance(self.min_confidence, bool) or not isinstance(self.min_confidence, (int, float))
                or not 0.0 <= self.min_confidence <= 1.0):
            raise ParameterError(f"min_confidence: expected a number from 0 to 1, found {self.min_confidence!r}")
        if (isinstance(self.temporal, bool) or not isinstance(self.temporal, (int, np.integer))
                or not 0 <= self.temporal <= MAX_TEMPORAL):
            raise ParameterError(f"temporal: expected a whole number of frames from 0 to {MAX_TEMPORAL}, "
                                 f"found {self.temporal!r}")
        if (isinstance(self.temporal_tolerance, bool) or not isinstance(self.temporal_tolerance, (int, float))
                or not np.isfinite(self.temporal_tolerance) or self.temporal_tolerance <= 0):
            raise ParameterError(f"temporal_tolerance: expected a number > 0 (standard deviations), "
                                 f"found {self.temporal_tolerance!r}")
        if self.window not in WINDOWS:
            raise ParameterError(f"window: expected one of {', '.join(map(repr, WINDOWS))}, found {self.window!r}")
        if isinstance(self.layers, int) and self.layers < 2:
            raise ParameterError(f"layers must be at least 2, found {self.layers}")
        from .color import LINEAR_ENCODINGS

        if self.rgb_encoding not in LINEAR_ENCODINGS:
            raise ParameterError(f"rgb_encoding: expected a scene-linear encoding ({', '.join(LINEAR_ENCODINGS)}), "
                                 f"found {self.rgb_encoding!r} (premultiplied layers and deep samples need linear RGB)")


@dataclass
class FrameResult:
    """Everything one frame produced, at the RGB raster."""

    depth: np.ndarray
    key: np.ndarray | None
    registration: Registration
    labels: np.ndarray | None = None
    confidence: np.ndarray | None = None
    layers: dict[str, np.ndarray] = field(default_factory=dict)
    depth_layers: list = field(default_factory=list)
    #: The temporal pooling of the ToF (``depthkey.temporal.TemporalPool``), None without.
    temporal: object | None = None


def _needs_labels(config: ProcessConfig) -> bool:
    return config.deep or (config.antialias and (config.near is not None or config.layers is not None))


def process_plate(plate: Plate, config: ProcessConfig | None = None, *, neighbours=None) -> FrameResult:
    """Register, upscale and key one plate (arrays in, arrays out).

    ``neighbours``: plates of the frames around this one (any order) for the temporal pooling
    of the ToF (:mod:`depthkey.temporal`, gated by ``config.temporal_tolerance``); each must have
    this plate's ToF raster. None or empty: no pooling (``config.temporal`` only says how many
    frames :func:`process_file` looks for).
    """
    config = config or ProcessConfig()
    config.validate()
    pool = None
    if neighbours:
        plate, pool = _pooled(plate, list(neighbours), float(config.temporal_tolerance))
    # shared-lens rigs with a homography / distortion: the naive bases sample each RGB pixel's exact
    # pre-image in the ToF raster; everything else works on the registered aligned grid, or on the
    # ToF raster itself where that is no plain rescale of the RGB raster (below)
    naive = config.method in REGISTER_BASES and not config.method_params and plate.calib.model != "coaxial"
    superpixel = config.method == "superpixel"
    reg = register_depth(plate.depth, plate.calib, plate.rgb_size, base=config.method if naive else None,
                         confidence=plate.confidence if superpixel else None)
    labels = confidence = None
    if naive:
        depth = reg.base
    else:
        from .upscale import upscale

        rgb, grid, grid_conf = plate.rgb, reg.grid, reg.confidence
        # a shared-lens rig whose ToF raster is not a plain rescale of the RGB raster: upscale the
        # raster itself against the RGB moved (a translation: register.raster_shift) or resampled
        # (anything else: register.tof_raster_maps) into its geometry, so no footprint moves
        tof_size = plate.depth.shape[::-1]
        shift = raster_shift(plate.calib, tof_size, plate.rgb_size)
        maps = tof_raster_maps(plate.calib, tof_size, plate.rgb_size) if shift is None else None
        if shift == (0, 0):
            shift = None
        if shift is not None or maps is not None:
            rgb = shift_raster(plate.rgb, *shift) if shift is not None else maps.rgb_to_tof(plate.rgb)
            grid, grid_conf = measured_raster(plate.depth, plate.confidence if grid_conf is not None else None)
        if superpixel:
            # the sensor's confidence (phasor coherence) flags mixed samples between two surfaces
            params = dict(segmentation=config.segmentation, n_segments=config.n_segments, preview=bool(config.fast),
                          confidence=grid_conf, min_confidence=float(config.min_confidence))
            if pool is not None:  # tolerances from the sensor's single-frame noise, not the pooled one's
                params["sigma_rel"] = pool.sigma_rel
            params.update(config.method_params)
            depth, labels, confidence = upscale(rgb, grid, method="superpixel", return_labels=True,
                                                return_confidence=True, **params)
        else:
            depth = upscale(rgb, grid, method=config.method, **config.method_params)
        if shift is not None or maps is not None:  # back onto the RGB raster
            back = (lambda a: shift_raster(a, -shift[0], -shift[1])) if shift is not None else maps.tof_to_rgb
            depth = back(depth)
            labels = None if labels is None else back(labels)
            confidence = None if confidence is None else back(confidence)
    if labels is None and _needs_labels(config):
        from .superpixels import segment

        labels = segment(plate.rgb, method="slic", n_segments=reg.grid.size)
    aa = dict(labels=labels, rgb=plate.rgb) if config.antialias else {}
    key = None
    if config.near is not None:
        key = key_depth(depth, near=config.near, far=config.far, softness=config.softness, invert=config.invert, **aa)
    channels = {"depth.Z": depth}
    if key is not None:
        channels["key.A"] = key
    if confidence is not None:
        channels["confidence.A"] = confidence
    if config.method == "superpixel" and labels is not None:
        channels["superpixel.id"] = labels.astype(np.float32)  # exact up to 2**24 superpixels
    slices = []
    if config.layers is not None:
        from .layers import depth_layers, layer_channels

        spec = dict(n_layers=config.layers) if isinstance(config.layers, int) else dict(planes=config.layers)
        slices = depth_layers(plate.rgb, depth, alpha=plate.alpha, labels=labels if config.antialias else None, **spec)
        channels.update(layer_channels(slices))
    return FrameResult(depth=depth, key=key, registration=reg, labels=labels, confidence=confidence, layers=channels,
                       depth_layers=slices, temporal=pool)


def _pooled(plate: Plate, neighbours: list[Plate], tolerance: float):
    """The plate with its ToF depth (and confidence) pooled over the neighbour plates."""
    import dataclasses

    from .temporal import pool_frames

    name = plate.path or "the plate"
    for nb in neighbours:
        if nb.depth.shape != plate.depth.shape:
            h, w = plate.depth.shape
            raise PlateError(f"{nb.path or 'a neighbour plate'}: its ToF raster is {nb.depth.shape[1]}x{nb.depth.shape[0]}, "
                             f"{name}'s is {w}x{h}: temporal pooling needs one sensor raster")
    pool = pool_frames(plate.depth, [nb.depth for nb in neighbours], confidence=plate.confidence,
                       neighbour_confidences=[nb.confidence for nb in neighbours], tolerance=tolerance)
    return dataclasses.replace(plate, depth=pool.depth, confidence=pool.confidence), pool


class PlateWindow:
    """Plates of a sequence read once each while they are within ``radius`` frames of the frame
    being processed (temporal pooling): ``window.centred(path)`` drops the plates outside the
    window around ``path`` and returns the reader (``read(path) -> Plate``) for
    :func:`process_file`.

    The frames before the centre are only neighbours from then on (a sequence runs forward), so
    only their ToF is kept (depth, confidence, frame number): the window holds the centre and the
    frames ahead whole, and ``radius`` ToF rasters behind. A trimmed plate asked for as a centre
    again is read again."""

    def __init__(self, radius: int, *, calibration: str | os.PathLike | None = None):
        self.radius = int(radius)
        self.calibration = calibration
        self._plates: dict[str, Plate] = {}
        self._centre: str | None = None

    def centred(self, plate_path: str | os.PathLike):
        import dataclasses

        self._centre = centre = os.fspath(plate_path)
        around = temporal_neighbours(centre, self.radius)
        keep = {centre} | {p for _, p in around}
        for path in list(self._plates):
            if path not in keep:
                del self._plates[path]
        f0 = int(split_numbered(centre)[1]) if around else None
        for f, path in around:
            if f < f0 and path in self._plates and self._plates[path].rgb.size:
                self._plates[path] = dataclasses.replace(self._plates[path], rgb=np.zeros((0, 0, 3), np.float32),
                                                         alpha=None, amplitude=None, ground_truth={})
        return self.read

    def read(self, path: str | os.PathLike) -> Plate:
        path = os.fspath(path)
        plate = self._plates.get(path)
        if plate is None or (path == self._centre and not plate.rgb.size):  # a trimmed plate has no RGB
            plate = self._plates[path] = read_plate(path, calibration=self.calibration)
        return plate

    def __len__(self) -> int:
        return len(self._plates)


def _prefixed(exc, prefix: str):
    """The same kind of error as ``exc``, its message prefixed ``"<prefix>: "``."""
    try:
        return type(exc)(f"{prefix}: {exc}")
    except Exception:  # noqa: BLE001 - an error class that takes other arguments
        return DepthKeyError(f"{prefix}: {exc}")


def temporal_neighbours(plate_path: str | os.PathLike, radius: int) -> list[tuple[int, str]]:
    """The frames around a plate, on disk, for the temporal pooling: ``(frame, path)`` of the
    files named as ``plate_path`` with the frame number (the digits before the extension, the
    padding kept) up to ``radius`` below and above, nearest first. Empty when the name has no
    frame number or ``radius`` is 0."""
    parts = split_numbered(os.fspath(plate_path))
    if parts is None or radius <= 0:
        return []
    head, digits, ext = parts
    pattern, f0 = head + "#" * len(digits) + ext, int(digits)
    found = []
    for k in range(1, int(radius) + 1):
        for f in (f0 - k, f0 + k):
            path = expand(pattern, f)
            if f >= 0 and os.path.isfile(path):
                found.append((f, path))
    return found


#: Extensions of ``process_file``'s preview image (written by OpenCV, format from the name).
PREVIEW_EXTENSIONS = (".png", ".jpg", ".jpeg")


def output_paths(out_path: str | os.PathLike, config: ProcessConfig) -> dict[str, str]:
    """The files ``process_file`` writes for ``out_path``: the result EXR and, with ``deep``, ``<stem>.deep.exr``."""
    out = os.fspath(out_path)
    paths = {"exr": out}
    if config.deep:
        stem, ext = os.path.splitext(out)
        paths["deep"] = f"{stem}.deep{ext or '.exr'}"
    return paths


def _checked_outputs(out_path, config: ProcessConfig, preview, frame: int | None = None) -> list[tuple[str, str]]:
    """(role, path) of what :func:`process_file` writes for ``out_path``, each name and folder checked."""
    from ._io import check_extension, check_writable

    of = f" of frame {frame}" if frame is not None else ""
    targets = output_paths(out_path, config)
    check_extension(targets["exr"], (".exr",), "result EXR")
    outputs = [(f"result EXR{of}", targets["exr"])] + ([(f"deep EXR{of}", targets["deep"])] if "deep" in targets else [])
    if preview is not None:
        check_extension(preview, PREVIEW_EXTENSIONS, "preview image")
        outputs.append((f"preview image{of}", os.fspath(preview)))
    for _, path in outputs:
        check_writable(path)
    return outputs


def _inputs(plates, calibration) -> list[tuple[str, str]]:
    """(role, path) of what processing ``plates`` reads: the plates, the calibration, their sidecars."""
    found = [("plate", os.fspath(p)) for p in plates] + [("calibration", calibration)]
    return found + [("calibration sidecar", sidecar_path(p)) for p in plates if os.path.exists(sidecar_path(p))]


def _reframe(a: np.ndarray | None, origin: tuple[int, int], window: tuple[int, int, int, int], fill) -> np.ndarray | None:
    """``a`` (a data window whose top-left pixel is at ``origin``) cropped or padded to ``window``
    (``(x, y, width, height)``, the same coordinates), ``fill`` where the data window does not reach."""
    if a is None:
        return None
    x0, y0, w, h = window
    ox, oy = origin
    H, W = a.shape[:2]
    out = np.full((h, w) + a.shape[2:], fill, dtype=a.dtype)
    xa, xb = max(x0, ox), min(x0 + w, ox + W)
    ya, yb = max(y0, oy), min(y0 + h, oy + H)
    if xa < xb and ya < yb:
        out[ya - y0:yb - y0, xa - x0:xb - x0] = a[ya - oy:yb - oy, xa - ox:xb - ox]
    return out


def _fill(channel: str) -> float:
    """What a result channel holds where there is no data: no depth, no superpixel, else nothing."""
    if channel.endswith(".Z"):
        return np.nan
    return -1.0 if channel == "superpixel.id" else 0.0


def _encoded(rgb: np.ndarray, layers: dict, encoding: str) -> tuple[np.ndarray, dict]:
    """The plate RGB and the depth layers' RGB channels in ``encoding`` (a linear gamut)."""
    if encoding == "linear-rec709":
        return rgb, layers
    from .color import encode_from_linear

    out = dict(layers)
    for name in layers:
        if name.endswith(".R") and f"{name[:-2]}.G" in layers and f"{name[:-2]}.B" in layers:
            stem = name[:-2]
            enc = encode_from_linear(np.stack([layers[f"{stem}.{c}"] for c in "RGB"], axis=-1), encoding)
            out.update({f"{stem}.{c}": enc[..., i] for i, c in enumerate("RGB")})
    return encode_from_linear(rgb, encoding), out


def process_file(
    plate_path: str | os.PathLike,
    out_path: str | os.PathLike,
    config: ProcessConfig | None = None,
    *,
    calibration: str | os.PathLike | None = None,
    preview: str | os.PathLike | None = None,
    frame: int | None = None,
    read=None,
) -> dict[str, str]:
    """Read a plate, process it and write the result EXR (plus deep EXR / preview PNG on request).

    ``frame`` numbers the results when the plate's header has no frame number (a sequence run
    passes the frame of the file name). With ``config.temporal`` the plates of the frames around
    it (:func:`temporal_neighbours`) are read too and pool the ToF. ``read(path) -> Plate`` reads
    the plate and its neighbours (default :func:`read_plate` with ``calibration``; a
    :class:`PlateWindow` reads each plate of a sequence once). Returns a dict of what was
    written (``{'exr': path, 'deep': path, 'preview': path}``).
    """
    from ._io import check_distinct

    config = config or ProcessConfig()
    config.validate()
    targets = output_paths(out_path, config)
    around = temporal_neighbours(plate_path, config.temporal) if config.temporal else []
    # fail before the work, not after it: names, folders, and never an input overwritten
    check_distinct(_checked_outputs(out_path, config, preview),
                   _inputs([plate_path] + [path for _, path in around], calibration))
    read = read or (lambda path: read_plate(path, calibration=calibration))
    plate = read(plate_path)
    if not all_finite(plate.rgb):  # name the file, not an array (CG renders can hold NaN pixels)
        raise PlateError(f"{plate_path}: its RGB has {describe_not_finite(plate.rgb, origin=plate.origin)}; depthkey needs finite "
                         "RGB (remove them first, e.g. with a NaN-killing pass)")
    neighbours = []
    if around:
        f0 = int(split_numbered(os.fspath(plate_path))[1])
        kept = []
        for f, path in around:
            try:
                nb = read(path)
            except DepthKeyError as exc:  # say why another frame's plate was read
                raise _prefixed(exc, f"frame {f}, read to pool the ToF (temporal={config.temporal})") from exc
            # the header's frame numbers, when both plates have one, must step as the names do
            # (shot_v002.exr is no frame after shot_v001.exr when both say frame 1001)
            if plate.frame is not None and nb.frame is not None and nb.frame - plate.frame != f - f0:
                continue
            kept.append((f, path))
            neighbours.append(nb)
        around = kept
    result = process_plate(plate, config, neighbours=neighbours)
    rgb, layers = _encoded(plate.rgb, result.layers, config.rgb_encoding)
    plate_rgb, depth, key, labels, alpha = plate.rgb, result.depth, result.key, result.labels, plate.alpha
    origin, display = plate.origin, plate.display_window
    if config.window == "display" and display is not None:
        def to_display(a, fill):
            return _reframe(a, origin, display, fill)

        same = plate_rgb is rgb  # results in Rec.709: the plate's own array, reframed once
        rgb, key, alpha = (to_display(a, 0) for a in (rgb, key, alpha))
        plate_rgb = rgb if same else to_display(plate_rgb, 0)
        depth, labels = to_display(depth, np.nan), to_display(labels, -1)
        layers = {name: to_display(a, _fill(name)) for name, a in layers.items()}
        origin, display = display[:2], None
    number = plate.frame if plate.frame is not None else frame
    attrs = {
        "depthkey:method": config.method + (" (fast)" if config.fast and config.method == "superpixel" else ""),
        "depthkey:source": os.path.basename(os.fspath(plate_path)),
        "depthkey:colorEncoding": config.rgb_encoding,
        "chromaticities": chromaticities(config.rgb_encoding),
    }
    if config.near is not None:
        attrs["depthkey:keyNear"] = float(config.near)
        attrs["depthkey:keyFar"] = float(config.far)
    if config.temporal:
        # the frames whose ToF was pooled with this one's, and how many frames a sample averages
        attrs["depthkey:temporalFrames"] = ",".join(str(f) for f, _ in sorted(around)) or "none"
        if result.temporal is not None:
            attrs["depthkey:temporalMeanFrames"] = round(result.temporal.mean_frames, 3)
    if result.depth_layers:
        attrs["depthkey:layers"] = ";".join(f"{ly.name}={ly.near:g}..{ly.far:g}" for ly in result.depth_layers)
    written = {
        "exr": write_result(
            targets["exr"], rgb, layers, frame=number, timecode=plate.timecode, fps=plate.fps,
            attributes=attrs, origin=origin, display_window=display, metadata=plate.metadata,
        )
    }
    if config.deep:
        from .deep import write_deep

        from .deep import _STRUCTURAL
        from .plate import exr_attributes

        # the plate's simple metadata (camera, owner, pixel aspect ...), then depthkey's own
        deep_attrs = {k: v for k, v in exr_attributes(plate.metadata).items() if k not in _STRUCTURAL}
        deep_attrs.update({k: attrs[k] for k in ("depthkey:source", "depthkey:colorEncoding", "chromaticities")})
        written["deep"] = write_deep(targets["deep"], rgb, depth, labels=labels, alpha=alpha,
                                     frame=number, attributes=deep_attrs, origin=origin, display_window=display)
    if preview is not None:
        from .viz import colorize_depth, display_rgb, side_by_side, write_png

        tiles = [display_rgb(plate_rgb), colorize_depth(depth)]
        if key is not None:
            tiles.append((key * 255 + 0.5).astype(np.uint8))
        written["preview"] = write_png(preview, side_by_side(*tiles, width=2880))
    return written


def sequence_plan(
    plate_pattern: str | os.PathLike,
    out_pattern: str | os.PathLike,
    config: ProcessConfig | None = None,
    *,
    frames: str | list[int] | None = None,
    calibration: str | os.PathLike | None = None,
    preview: str | os.PathLike | None = None,
) -> list[tuple[int, str, str, str | None]]:
    """The frames :func:`process_sequence` would process, as ``(frame, plate, result, preview)``.

    Everything that would make a frame fail for want of a file or a name is checked here, for the
    whole range, before any frame is processed: every plate exists, the result (and preview)
    patterns hold a frame token when there is more than one frame, and no output of any frame is,
    or links to, a file of the plate sequence (in the range or not), a calibration, a sidecar, or
    another frame's output.
    """
    from . import frames as fr
    from ._io import check_distinct

    config = config or ProcessConfig()
    plate_pattern, out_pattern = os.fspath(plate_pattern), os.fspath(out_pattern)
    preview = os.fspath(preview) if preview is not None else None
    if not fr.has_token(plate_pattern):
        raise ParameterError(f"{plate_pattern}: a plate sequence needs a frame token (shot.####.exr or shot.%04d.exr)")
    if frames is None:
        wanted = fr.sequence_frames(plate_pattern)
        if not wanted:
            raise ParameterError(f"{plate_pattern}: no frame of the sequence found")
    else:
        if isinstance(frames, str):
            wanted = fr.parse_frames(frames)
        else:
            try:
                wanted = sorted({operator.index(f) for f in frames})
            except TypeError:
                raise ParameterError(f"frames: expected a frame spec ('1001-1010') or whole numbers, found {frames!r}") from None
        if not wanted:
            raise ParameterError("frames: expected at least one frame, found none")
    for flag, pattern in (("output", out_pattern), ("preview", preview)):
        if pattern is not None and len(wanted) > 1 and not fr.has_token(pattern):
            raise ParameterError(f"{flag} {pattern}: {len(wanted)} frames need a frame token in the name (####)")

    def named(pattern, f):
        return fr.expand(pattern, f) if fr.has_token(pattern) else pattern

    plan = [(f, named(plate_pattern, f), named(out_pattern, f), named(preview, f) if preview is not None else None)
            for f in wanted]
    for f, plate, _, _ in plan:
        if not os.path.isfile(plate):
            raise ParameterError(f"frame {f}: {plate}: " + ("not a file" if os.path.exists(plate) else "file not found"))
    outputs = [o for f, _, out, prev in plan for o in _checked_outputs(out, config, prev, f)]
    check_distinct(outputs, _inputs(fr.sequence_files(plate_pattern), calibration))  # the whole sequence
    return plan


def process_sequence(
    plate_pattern: str | os.PathLike,
    out_pattern: str | os.PathLike,
    config: ProcessConfig | None = None,
    *,
    frames: str | list[int] | None = None,
    calibration: str | os.PathLike | None = None,
    preview: str | os.PathLike | None = None,
    progress=None,
) -> list[dict[str, str]]:
    """Process the frames of a plate sequence: :func:`process_file` per frame, after one check of the lot.

    ``plate_pattern`` / ``out_pattern`` / ``preview`` name a frame with ``####`` (one ``#`` a
    digit) or ``%04d``; ``frames`` is a list or a frame spec (``"1001-1010"``, ``"1001-1010x2"``,
    ``"1001,1005"``); default every frame of the sequence found on disk. The whole range is
    checked first (:func:`sequence_plan`), so a missing plate or a clashing name fails before any
    work. Frames are processed in order; the first failing frame stops the run with its error
    prefixed ``frame N:``, and the frames written before it are complete files.

    ``progress(frame, index, count, written, seconds)`` is called after each frame.
    Returns what :func:`process_file` returned, per frame.
    """
    import time

    config = config or ProcessConfig()
    config.validate()
    plan = sequence_plan(plate_pattern, out_pattern, config, frames=frames, calibration=calibration, preview=preview)
    window = PlateWindow(config.temporal, calibration=calibration) if config.temporal else None
    done = []
    for i, (f, plate, out, prev) in enumerate(plan):
        t0 = time.perf_counter()
        try:
            written = process_file(plate, out, config, calibration=calibration, preview=prev, frame=f,
                                   read=window.centred(plate) if window else None)
        except DepthKeyError as exc:  # the same kind of error, naming the frame
            raise _prefixed(exc, f"frame {f}") from exc
        done.append(written)
        if progress is not None:
            progress(f, i, len(plan), written, time.perf_counter() - t0)
    return done
