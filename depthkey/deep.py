"""Deep-compositing OpenEXR images from a plate, its depth and its superpixels.

A deep pixel holds a list of samples, each with premultiplied colour and alpha and a depth
range ``[Z, ZBack]``; Nuke, Gaffer, Houdini and OpenImageIO merge and hold out such images
without the edge artefacts a flat depth matte gives. :func:`deep_samples` turns a plate into
deep samples:

* an **interior pixel** (or one whose superpixel boundary has no depth jump) is one opaque
  sample at its depth;
* a **depth-edge pixel** -- on a superpixel boundary across which the depth jumps by more
  than ``threshold`` metres -- is two samples: the nearer superpixel in front with the
  coverage ``alpha`` estimated from the colours of the two superpixels
  (:func:`depthkey.key.edge_coverage`), the farther one behind, opaque. The pixel colour
  ``c`` is split as ``c = alpha F + (1 - alpha) B`` with ``F = mean_front + r`` and
  ``B = mean_back + r``, ``r`` being what the two-colour model does not explain, so
  flattening the samples gives back ``c`` exactly (up to the half-float storage);
* a pixel without depth (NaN) has no sample.

Samples are tidy (sorted by ``Z``, ``Z == ZBack`` point samples that do not overlap) and
carry the superpixel id in a ``UINT`` channel ``id`` that an ``idManifest`` attribute
(OpenEXR 3 ID manifest, channel ``id``, component ``name``) maps to names.

:func:`write_deep_image` writes deep scanline OpenEXR files with a writer of our own:
numba packs blocks of scanlines (sample-count tables and channel data, with OpenEXR's ZIP
predictor: byte split + delta) with the GIL released, and each scanline is deflated -- by
libdeflate through ctypes when the system has it (the library OpenEXR itself uses), else by
zlib -- on all cores. Going through OpenImageIO's or OpenEXR's Python deep APIs costs one
Python call per sample (or one NumPy array per pixel and channel); see
``benchmarks/bench_deep.py`` and ``benchmarks/results/deep.md``. :func:`read_deep` reads
deep scanline files (``NONE``, ``RLE``, ``ZIPS``) the same way and falls back to
OpenImageIO for deep tiled files.

References
----------
OpenEXR file layout (deep scan line chunks, ZIP predictor):
https://openexr.com/en/latest/OpenEXRFileLayout.html ;
F. Kainz, "Interpreting OpenEXR Deep Pixels" (tidy samples, flattening by front-to-back
``over``): https://openexr.com/en/latest/InterpretingDeepPixels.html ;
P. Hillman, "A Scheme for Storing Object ID Manifests in OpenEXR Images", DigiPro 2018
(the ``idManifest`` attribute).
"""

from __future__ import annotations

import os
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Mapping

import numpy as np
from numba import njit, prange

from ._io import atomic_output, check_extension, check_windows, check_writable
from .errors import OutputError, ParameterError, PlateError
from .key import _as_labels, _as_rgb, _check_number, check_depth, edge_coverage, label_edges, superpixel_means

__all__ = [
    "DeepImage",
    "deep_samples",
    "write_deep",
    "write_deep_image",
    "read_deep",
    "DEEP_CHANNELS",
    "OPACITY_CHANNELS",
    "DEEP_COMPRESSIONS",
    "DEEP_IMAGE_STATES",
    "encode_id_manifest",
    "decode_id_manifest",
]

#: Channels of a colour deep image, in the order samples are built (files store them sorted).
DEEP_CHANNELS = ("R", "G", "B", "A", "Z", "ZBack", "id")
#: Channels of an opacity-only deep image (for Nuke's DeepRecolor).
OPACITY_CHANNELS = ("A", "Z", "ZBack")
#: Compressions :func:`write_deep_image` writes (name -> OpenEXR compression code).
DEEP_COMPRESSIONS = {"none": 0, "rle": 1, "zips": 2}
#: ``deepImageState`` values (OpenEXR ``DeepImageState``).
DEEP_IMAGE_STATES = ("messy", "sorted", "non_overlapping", "tidy")

_COMPRESSION_NAMES = {0: "none", 1: "rle", 2: "zips", 3: "zip", 4: "piz", 5: "pxr24", 6: "b44", 7: "b44a",
                      8: "dwaa", 9: "dwab", 10: "htj2k256", 11: "htj2k32"}
_LINES_PER_CHUNK = {0: 1, 1: 1, 2: 1}  # OpenEXR accepts only these for deep data
_PIXEL_TYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
_TYPE_CODES = {np.dtype("uint32"): 0, np.dtype("float16"): 1, np.dtype("float32"): 2}
_MAGIC = 20000630
#: Header attributes the writer sets itself (never copied from ``DeepImage.attributes``).
_STRUCTURAL = frozenset({
    "channels", "compression", "dataWindow", "displayWindow", "lineOrder", "name", "type", "version",
    "chunkCount", "maxSamplesPerPixel", "deepImageState", "idManifest", "tiles",
})
#: Required attributes that describe the image's framing: written with these defaults unless the
#: attributes give them (a plate's anamorphic ``pixelAspectRatio`` reaches its deep EXR).
_FRAMING = {"pixelAspectRatio": 1.0, "screenWindowCenter": (0.0, 0.0), "screenWindowWidth": 1.0}
_ZLIB_LEVEL = 1  # deflate level for ZIPS (OpenEXR's own default is 4: ~5 % smaller, slower)
_NONIMAGE = 0x800
_LONGNAMES = 0x400
_MULTIPART = 0x1000
_TILED = 0x200


# ============================================================================ the image


class DeepImage:
    """A deep image as flat sample tables.

    Attributes
    ----------
    counts : (H, W) uint32
        Samples per pixel.
    channels : dict of str to 1-D array
        One flat array per channel, ``counts.sum()`` long: the samples of pixel ``(y, x)`` are
        ``offsets[y * W + x] : offsets[y * W + x + 1]``, front to back. dtypes as stored:
        ``float16`` (HALF), ``float32`` (FLOAT), ``uint32`` (UINT). Colour is premultiplied,
        ``Z`` / ``ZBack`` in metres (distance along the optical axis).
    origin : (int, int)
        ``(x, y)`` of the top-left pixel (the data window's minimum).
    display_size : (int, int) or None
        ``(width, height)`` of the display window (None: the data window).
    display_origin : (int, int)
        ``(x, y)`` of the display window's top-left pixel (used with ``display_size``).
    state : str
        One of :data:`DEEP_IMAGE_STATES`.
    manifest : dict of int to str
        ``id`` value -> name (from / for the ``idManifest`` attribute); a file's manifest is
        decoded on first access.
    attributes : dict
        Other header attributes (strings, ints, floats) read from or written to the file.
    """

    def __init__(self, counts: np.ndarray, channels: dict[str, np.ndarray], *, origin: tuple[int, int] = (0, 0),
                 display_size: tuple[int, int] | None = None, state: str = "tidy",
                 manifest: Mapping[int, str] | None = None, attributes: Mapping[str, Any] | None = None,
                 offsets: np.ndarray | None = None, _manifest_payload: bytes | None = None,
                 display_origin: tuple[int, int] = (0, 0)):
        self.counts = counts
        self.channels = dict(channels)
        self.origin = (int(origin[0]), int(origin[1]))
        self.display_size = display_size
        self.display_origin = (int(display_origin[0]), int(display_origin[1]))
        self.state = state
        self._manifest = dict(manifest) if manifest is not None else None
        self._manifest_payload = _manifest_payload
        self.attributes = dict(attributes or {})
        self._offsets = offsets

    def __repr__(self) -> str:
        H, W = self.shape
        return (f"DeepImage({W}x{H}, {self.nsamples} samples, channels={list(self.channels)}, "
                f"state={self.state!r})")

    @property
    def manifest(self) -> dict[int, str]:
        """``id`` value -> name."""
        if self._manifest is None:
            payload = self._manifest_payload
            try:
                self._manifest = decode_id_manifest(payload) if payload else {}
            except (ValueError, IndexError, struct.error, zlib.error) as exc:
                raise PlateError(f"corrupt idManifest attribute ({exc})") from exc
            self._manifest_payload = None
        return self._manifest

    @manifest.setter
    def manifest(self, value: Mapping[int, str]) -> None:
        self._manifest = dict(value)
        self._manifest_payload = None

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return int(self.counts.shape[0]), int(self.counts.shape[1])

    @property
    def nsamples(self) -> int:
        """Total number of samples."""
        return int(self.offsets[-1])

    @property
    def offsets(self) -> np.ndarray:
        """(H * W + 1,) int64: first sample of each pixel (row-major), then the total."""
        if self._offsets is None or self._offsets.shape[0] != self.counts.size + 1:
            off = np.zeros(self.counts.size + 1, np.int64)
            np.cumsum(self.counts.ravel(), out=off[1:])
            self._offsets = off
        return self._offsets

    def pixel(self, x: int, y: int) -> dict[str, np.ndarray]:
        """The samples of pixel ``(x, y)`` (array coordinates), one array per channel."""
        H, W = self.shape
        if not (0 <= x < W and 0 <= y < H):
            raise ParameterError(f"pixel ({x}, {y}) is outside the {W}x{H} image")
        i = y * W + x
        a, b = int(self.offsets[i]), int(self.offsets[i + 1])
        return {name: arr[a:b] for name, arr in self.channels.items()}

    def flatten(self) -> np.ndarray:
        """Composite every pixel's samples front to back (``over``, sorted by ``Z``).

        Returns
        -------
        (H, W, 4) float32
            Premultiplied R, G, B, A; for an opacity-only image R = G = B = 0.
        """
        H, W = self.shape
        n = self.nsamples
        zero = np.zeros(n, np.float32)

        def get(c):
            return np.ascontiguousarray(self.channels[c], np.float32) if c in self.channels else zero

        if "A" not in self.channels:
            raise ParameterError("cannot flatten a deep image without an 'A' channel")
        z = get("Z") if "Z" in self.channels else np.arange(n, dtype=np.float32)
        out = np.zeros((H * W, 4), np.float32)
        _flatten_kernel(self.offsets, get("R"), get("G"), get("B"), get("A"), z, out)
        return out.reshape(H, W, 4)


# ============================================================================ sample tables


@njit(cache=True, parallel=True)
def _count_kernel(depth, partner, counts):
    h, w = depth.shape
    for y in prange(h):
        for x in range(w):
            v = depth[y, x]
            counts[y, x] = 0 if not (v == v and abs(v) < np.inf) else (2 if partner[y, x] >= 0 else 1)


@njit(cache=True, inline="always")
def _put(CH, CF, c, o, v, half, scratch, bits):
    if half:
        scratch[0] = v
        CH[c, o] = _half_bits(bits[0])
    else:
        CF[c, o] = v


@njit(cache=True, parallel=True)
def _build_kernel(rgb, depth, labels, alpha, partner, partner_depth, cover, means, offsets, opacity, half,
                  CH, CF, Z, ZB, ID):
    """Fill the sample tables. Colour channels R, G, B, A are rows 0..3 of ``CH`` (half bits,
    if ``half``) or ``CF`` (float32); with ``opacity`` only A (row 0)."""
    h, w = depth.shape
    for y in prange(h):
        scratch = np.empty(1, np.float32)
        bits = scratch.view(np.uint32)
        ca = 0 if opacity else 3  # row of A
        for x in range(w):
            i = y * w + x
            o = offsets[i]
            n = offsets[i + 1] - o
            if n == 0:
                continue
            s = alpha[y, x]
            a = labels[y, x]
            if n == 1:
                _put(CH, CF, ca, o, s, half, scratch, bits)
                Z[o] = depth[y, x]
                ZB[o] = depth[y, x]
                if not opacity:
                    for c in range(3):
                        _put(CH, CF, c, o, rgb[y, x, c] * s, half, scratch, bits)
                    ID[o] = np.uint32(a) if a >= 0 else np.uint32(0xFFFFFFFF)
                continue
            b = partner[y, x]
            za = depth[y, x]
            zb = partner_depth[y, x]
            if za <= zb:
                f, k, zf, zk, af = a, b, za, zb, np.float32(cover[y, x])
            else:
                f, k, zf, zk, af = b, a, zb, za, np.float32(1.0) - cover[y, x]
            a_front = af * s
            if a_front < 1.0:
                a_back = (np.float32(1.0) - af) * s / (np.float32(1.0) - a_front)
            else:
                a_back = np.float32(1.0)
            _put(CH, CF, ca, o, a_front, half, scratch, bits)
            _put(CH, CF, ca, o + 1, a_back, half, scratch, bits)
            Z[o] = zf
            ZB[o] = zf
            Z[o + 1] = zk
            ZB[o + 1] = zk
            if not opacity:
                for c in range(3):
                    mf = means[f, c]
                    mk = means[k, c]
                    r = rgb[y, x, c] - (af * mf + (np.float32(1.0) - af) * mk)
                    _put(CH, CF, c, o, a_front * (mf + r), half, scratch, bits)
                    _put(CH, CF, c, o + 1, a_back * (mk + r), half, scratch, bits)
                ID[o] = np.uint32(f)
                ID[o + 1] = np.uint32(k)


@njit(cache=True, parallel=True)
def _flatten_kernel(offsets, R, G, B, A, Z, out):
    npix = offsets.shape[0] - 1
    for i in prange(npix):
        o = offsets[i]
        n = offsets[i + 1] - o
        if n == 0:
            continue
        order = np.empty(n, np.int64)
        for k in range(n):
            order[k] = o + k
        for k in range(1, n):  # insertion sort by Z (stable; tidy input is already sorted)
            v = order[k]
            j = k - 1
            while j >= 0 and Z[order[j]] > Z[v]:
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = v
        t = 1.0
        r = 0.0
        g = 0.0
        b = 0.0
        a = 0.0
        for k in range(n):
            s = order[k]
            r += t * R[s]
            g += t * G[s]
            b += t * B[s]
            a += t * A[s]
            t *= 1.0 - A[s]
        out[i, 0] = r
        out[i, 1] = g
        out[i, 2] = b
        out[i, 3] = a


def deep_samples(
    rgb: np.ndarray,
    depth: np.ndarray,
    *,
    labels: np.ndarray,
    alpha: np.ndarray | None = None,
    threshold: float = 0.05,
    opacity_only: bool = False,
    half: bool = True,
    names: Mapping[int, str] | None = None,
) -> DeepImage:
    """Build the deep samples of a plate: one per pixel, two at depth edges.

    Parameters
    ----------
    rgb : (H, W, 3) float
        Scene-linear Rec.709 colour, straight (not premultiplied).
    depth : (H, W) float
        Depth in metres at the RGB raster (e.g. the superpixel-upscaled depth); NaN = no
        depth (the pixel gets no sample). Must not be negative.
    labels : (H, W) int
        Superpixel (or supervoxel) ids, -1 = unassigned; stored in channel ``id`` (-1 as
        ``0xFFFFFFFF``) and used to find the depth edges.
    alpha : (H, W) float in [0, 1], optional
        Straight alpha of the plate (default 1): premultiplies every pixel's samples.
    threshold : float
        Depth jump in metres across a superpixel boundary above which a pixel gets two
        samples.
    opacity_only : bool
        Only ``A``, ``Z``, ``ZBack`` (an opacity deep image for DeepRecolor).
    half : bool
        Store ``R, G, B, A`` as half floats (default) or as float32.
    names : mapping of int to str, optional
        Names for the ``idManifest`` (default ``superpixel/<id>`` for every id in ``labels``).

    Returns
    -------
    DeepImage
        ``state == 'tidy'``; ``Z == ZBack`` for every sample.

    Raises
    ------
    ParameterError
        Shapes that do not match, negative depths, ``threshold < 0``, alpha outside [0, 1].
    """
    d = check_depth(depth)
    H, W = d.shape
    img = _as_rgb(rgb, (H, W))
    lab = _as_labels(labels, (H, W))
    threshold = _check_number("threshold", threshold)
    if threshold < 0:
        raise ParameterError(f"threshold must be >= 0 metres, found {threshold:g}")
    if alpha is None:
        s = np.ones((H, W), np.float32)
    else:
        s = np.asarray(alpha)
        if s.shape != (H, W):
            raise ParameterError(f"alpha must have shape {(H, W)}, found {s.shape}")
        s = np.ascontiguousarray(np.nan_to_num(s.astype(np.float32), nan=0.0))
        if s.size and (s.min() < 0 or s.max() > 1):
            raise ParameterError(f"alpha must lie in [0, 1], found {s.min():g}..{s.max():g}")
    d = np.ascontiguousarray(d)
    partner, partner_depth = label_edges(lab, d, threshold=threshold)
    means = superpixel_means(img, lab) if lab.size and lab.max() >= 0 else np.zeros((1, 3), np.float32)
    cover = edge_coverage(img, lab, partner, means=means)
    counts = np.empty((H, W), np.uint32)
    _count_kernel(d, partner, counts)
    offsets = np.zeros(H * W + 1, np.int64)
    np.cumsum(counts.ravel(), out=offsets[1:])
    n = int(offsets[-1])
    rows = 1 if opacity_only else 4
    CH = np.empty((rows, n) if half else (rows, 0), np.uint16)
    CF = np.empty((rows, 0) if half else (rows, n), np.float32)
    Z = np.empty(n, np.float32)
    ZB = np.empty(n, np.float32)
    ID = np.empty(0 if opacity_only else n, np.uint32)
    _build_kernel(img, d, lab, s, partner, partner_depth, cover, means, offsets, opacity_only, half,
                  CH, CF, Z, ZB, ID)
    colour = CH.view(np.float16) if half else CF
    if opacity_only:
        channels = {"A": colour[0], "Z": Z, "ZBack": ZB}
        manifest: dict[int, str] = {}
    else:
        channels = {"R": colour[0], "G": colour[1], "B": colour[2], "A": colour[3], "Z": Z, "ZBack": ZB, "id": ID}
        if names is None:
            present = np.flatnonzero(np.bincount(lab.ravel() + 1, minlength=1)[1:])
            manifest = {int(i): f"superpixel/{int(i)}" for i in present}
        else:
            manifest = {int(k): str(v) for k, v in names.items()}
    return DeepImage(counts, channels, state="tidy", manifest=manifest, offsets=offsets,
                     attributes={"depthkey:edgeThreshold": float(threshold)})


# ============================================================================ writing


@njit(cache=True, nogil=True)
def _deconstruct(src, dst):
    """OpenEXR ZIP/RLE predictor: split even / odd bytes, then byte deltas (+128)."""
    n = src.shape[0]
    half = (n + 1) // 2
    for i in range(half):
        dst[i] = src[2 * i]
    for i in range(n // 2):
        dst[half + i] = src[2 * i + 1]
    if n == 0:
        return
    p = np.int32(dst[0])
    for i in range(1, n):
        v = np.int32(dst[i])
        dst[i] = np.uint8((v - p + 384) & 0xFF)
        p = v


@njit(cache=True, nogil=True)
def _reconstruct(src, dst):
    """Inverse of :func:`_deconstruct` (``src`` is left unchanged)."""
    n = src.shape[0]
    if n == 0:
        return
    tmp = np.empty(n, np.uint8)
    prev = np.int32(src[0])
    tmp[0] = src[0]
    for i in range(1, n):
        prev = (prev + np.int32(src[i]) - 128) & 0xFF
        tmp[i] = np.uint8(prev)
    half = (n + 1) // 2
    for i in range(half):
        dst[2 * i] = tmp[i]
    for i in range(n // 2):
        dst[2 * i + 1] = tmp[half + i]


@njit(cache=True, nogil=True)
def _predict_words(words, dst):
    """OpenEXR's ZIP / RLE predictor on a chunk given as 16-bit little-endian words.

    The chunk's bytes are split into the even ones (the words' low bytes) followed by the odd
    ones (their high bytes), then delta-coded: ``dst[i] = b[i] - b[i-1] + 128`` (mod 256).
    Every OpenEXR channel type is 2 or 4 bytes, so a chunk is always whole words.
    """
    m = words.shape[0]
    if m == 0:
        return
    dst[0] = np.uint8(words[0] & 0xFF)
    for i in range(1, m):
        dst[i] = np.uint8(((words[i] & 0xFF) - (words[i - 1] & 0xFF) + 128) & 0xFF)
    dst[m] = np.uint8(((words[0] >> 8) - (words[m - 1] & 0xFF) + 128) & 0xFF)
    for i in range(1, m):
        dst[m + i] = np.uint8(((words[i] >> 8) - (words[i - 1] >> 8) + 128) & 0xFF)


@njit(cache=True, nogil=True)
def _pack_line(chan_words, chan_sizes, sample0, ns, predict, out):
    """Lay out one scanline's channel data (channel after channel), optionally predicted.

    ``chan_words`` is a tuple of uint16 views of the flat channel arrays, ``chan_sizes[c]``
    their item sizes in bytes and ``sample0[c]`` the scanline's first word in channel ``c``.
    """
    nbytes = out.shape[0]
    if nbytes == 0:
        return
    m = nbytes // 2
    words = np.empty(m, np.uint16)
    pos = 0
    for c in range(chan_sizes.shape[0]):
        n = ns * (chan_sizes[c] // 2)
        words[pos:pos + n] = chan_words[c][sample0[c]:sample0[c] + n]
        pos += n
    if predict:
        _predict_words(words, out)
    else:
        out[:] = words.view(np.uint8)


@njit(cache=True, nogil=True)
def _pack_block(chan_words, chan_sizes, sample0, line_samples, line_start, tables, ya, yb, predict, out, tout):
    """Pack scanlines ``ya..yb-1``: channel data into ``out`` (from ``line_start[ya]``) and the
    cumulative count tables into ``tout``, predicted for ZIP / RLE when ``predict``."""
    base = line_start[ya]
    w4 = tables.shape[1] * 4
    for y in range(ya, yb):
        _pack_line(chan_words, chan_sizes, sample0[:, y], line_samples[y], predict,
                   out[line_start[y] - base:line_start[y + 1] - base])
        raw = tables[y].view(np.uint8)
        dst = tout[(y - ya) * w4:(y - ya + 1) * w4]
        if predict:
            _deconstruct(raw, dst)
        else:
            dst[:] = raw


def _map(items, fn):
    """``[fn(i) for i in items]`` on one thread per core (the jobs release the GIL)."""
    if len(items) <= 1 or _threads() == 1:
        return [fn(i) for i in items]
    with ThreadPoolExecutor(_threads()) as pool:
        return list(pool.map(fn, items))


def _raw_line(words, sizes, sample0, ns, nbytes) -> bytes:
    buf = np.empty(nbytes, np.uint8)
    _pack_line(words, sizes, sample0, ns, False, buf)
    return buf.tobytes()


@njit(cache=True, inline="always")
def _half_bits(f):
    """float32 bits (uint32) -> IEEE half bits, round to nearest even (as numpy's ``astype``)."""
    sgn = np.uint32((f >> 16) & 0x8000)
    e = f & np.uint32(0x7F800000)
    if e >= np.uint32(0x47800000):
        if e == np.uint32(0x7F800000):
            sig = f & np.uint32(0x007FFFFF)
            if sig != 0:
                r = np.uint32(0x7C00) + (sig >> 13)
                if r == 0x7C00:
                    r += 1
                return np.uint16(sgn + r)
        return np.uint16(sgn + 0x7C00)
    if e <= np.uint32(0x38000000):
        if e < np.uint32(0x33000000):
            return np.uint16(sgn)
        ex = e >> 23
        sig = np.uint32(0x00800000) + (f & np.uint32(0x007FFFFF))
        shift = np.uint32(126) - ex
        q = sig >> shift
        rem = sig & ((np.uint32(1) << shift) - np.uint32(1))
        halfway = np.uint32(1) << (shift - np.uint32(1))
        if rem > halfway or (rem == halfway and (q & 1) == 1):
            q += 1
        return np.uint16(sgn + q)
    hexp = (e - np.uint32(0x38000000)) >> 13
    sig = f & np.uint32(0x007FFFFF)
    if (sig & np.uint32(0x3FFF)) != np.uint32(0x1000):
        sig += np.uint32(0x1000)
    return np.uint16(sgn + hexp + (sig >> 13))


@njit(cache=True, parallel=True)
def _to_half_bits(src, dst):
    for i in prange(src.shape[0]):
        dst[i] = _half_bits(np.uint32(src[i]))


def _as_half(x: np.ndarray) -> np.ndarray:
    """float32 -> float16 on all cores (numpy's conversion is single-threaded)."""
    x = np.ascontiguousarray(x, np.float32)
    out = np.empty(x.shape, np.uint16)
    _to_half_bits(x.view(np.uint32).ravel(), out.ravel())
    return out.view(np.float16)


@njit(cache=True, nogil=True)
def _rle_compress(src, out):
    """OpenEXR RLE of predicted bytes; returns the compressed length."""
    n = src.shape[0]
    runs = 0
    o = 0
    while runs < n:
        rune = runs + 1
        count = 0
        while rune < n and src[runs] == src[rune] and count < 127:
            rune += 1
            count += 1
        if count >= 2:
            out[o] = np.uint8(count)
            out[o + 1] = src[runs]
            o += 2
            runs = rune
        else:
            count += 1
            while rune < n and ((rune + 1 >= n or src[rune] != src[rune + 1])
                                or (rune + 2 >= n or src[rune + 1] != src[rune + 2])) and count < 127:
                count += 1
                rune += 1
            out[o] = np.uint8((256 - count) & 0xFF)
            o += 1
            while runs < rune:
                out[o] = src[runs]
                o += 1
                runs += 1
        if o >= n:
            return n + 1  # incompressible: caller stores raw
        # the reference encoder advances rune once more, equivalent here
    return o


def _attr(name: str, typ: str, payload: bytes) -> bytes:
    return name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(payload)) + payload


def _chlist(channels: list[tuple[str, int]]) -> bytes:
    out = b""
    for name, code in channels:
        out += name.encode() + b"\0" + struct.pack("<iB3xii", code, 0, 1, 1)
    return out + b"\0"


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 127
        value >>= 7
        if value:
            out.append(byte | 128)
        else:
            out.append(byte)
            return bytes(out)


@njit(cache=True)
def _put_varints(values, out):
    """LEB128-style variable-length integers (7 bits a byte, low first); returns the length."""
    o = 0
    for i in range(values.shape[0]):
        v = values[i]
        while True:
            byte = v & 127
            v >>= 7
            if v:
                out[o] = byte | 128
                o += 1
            else:
                out[o] = byte
                o += 1
                break
    return o


def _varints(values) -> bytes:
    v = np.ascontiguousarray(values, np.uint64)
    out = np.empty(v.shape[0] * 10, np.uint8)
    return out[:_put_varints(v, out)].tobytes()


@njit(cache=True)
def _get_varints(buf, pos, count, out):
    """Read ``count`` variable-length integers from ``buf[pos:]``; returns the new position (-1: past the end)."""
    n = buf.shape[0]
    for i in range(count):
        v = np.uint64(0)
        shift = np.uint64(0)
        while True:
            if pos >= n:
                return -1
            byte = buf[pos]
            pos += 1
            v |= np.uint64(byte & 127) << shift
            shift += np.uint64(7)
            if byte < 128:
                break
        out[i] = v
    return pos


def _string_list(strings: list[bytes], *, with_count: bool = True) -> bytes:
    head = struct.pack("<i", len(strings)) if with_count else b""
    return head + _varints([len(x) for x in strings]) + b"".join(strings)


def encode_id_manifest(manifest: Mapping[int, str], *, channel: str = "id", component: str = "name") -> bytes:
    """Serialise an id -> name table as an OpenEXR ``idmanifest`` attribute value.

    One channel group (channel ``channel``, one component, hash scheme ``none``, encoding
    ``id``, lifetime ``frame``), stored in the layout of OpenEXR's ``IDManifest::serialize``
    (version 0; no common-prefix sharing, identity string mapping, variable-length id
    deltas) and zlib-compressed behind its uncompressed size, as ``CompressedIDManifest``
    stores it.
    """
    keys = sorted(int(k) for k in manifest)
    ids = np.array(keys, dtype=np.uint64)
    if keys:
        # the string table: the distinct names, sorted by their UTF-8 bytes (as std::map<string>)
        encoded_names = [str(manifest[k]).encode("utf-8") for k in keys]
        uniq_arr, inverse = np.unique(np.array(encoded_names, dtype=object), return_inverse=True)
        encoded = list(uniq_arr)
    else:
        encoded, inverse = [], np.zeros(0, np.int64)
    uniq = encoded
    stored = encoded[:1] + [(b"\0\0" if len(encoded[k - 1]) > 255 else b"\0") + encoded[k]
                            for k in range(1, len(encoded))]
    body = [struct.pack("<i", 0), _string_list(stored)]
    body.append(struct.pack("<iii", 1, 0, len(uniq) - 1) if uniq else struct.pack("<i", 0))
    body.append(struct.pack("<i", 1))  # one channel group
    body.append(_string_list([channel.encode()]))
    body.append(_string_list([component.encode()]))
    body.append(struct.pack("<b", 0))  # LIFETIME_FRAME
    body.append(struct.pack("<I", 4) + b"none")
    body.append(struct.pack("<I", 2) + b"id")
    body.append(struct.pack("<b", 2))  # variable-length id deltas
    body.append(struct.pack("<i", len(ids)))
    pairs = np.empty(2 * len(ids), np.uint64)
    pairs[0::2] = np.diff(ids, prepend=np.uint64(0))
    pairs[1::2] = inverse
    body.append(_varints(pairs))
    raw = b"".join(body)
    return struct.pack("<Q", len(raw)) + zlib.compress(raw, 4)


def _framing(extra: Mapping[str, Any]) -> dict[str, Any]:
    """The framing attributes to write: ``_FRAMING``'s defaults, replaced by valid given ones."""
    out = dict(_FRAMING)
    for key in ("pixelAspectRatio", "screenWindowWidth"):
        if key in extra:
            v = extra[key]
            ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and np.isfinite(v)
            if not ok or (key == "pixelAspectRatio" and v <= 0):
                raise ParameterError(f"attribute {key!r} must be a finite {'positive ' if key == 'pixelAspectRatio' else ''}"
                                     f"number, found {v!r}")
            out[key] = float(v)
    if "screenWindowCenter" in extra:
        v = extra["screenWindowCenter"]
        try:
            x, y = (float(c) for c in v)
        except (TypeError, ValueError):
            raise ParameterError(f"attribute 'screenWindowCenter' must be two numbers, found {v!r}") from None
        if not (np.isfinite(x) and np.isfinite(y)):
            raise ParameterError(f"attribute 'screenWindowCenter' must be two finite numbers, found {v!r}")
        out["screenWindowCenter"] = (x, y)
    return out


def _header(image: DeepImage, chans: list[tuple[str, int]], compression: int, max_samples: int,
            extra: Mapping[str, Any]) -> tuple[bytes, int]:
    H, W = image.shape
    x0, y0 = image.origin
    dw = struct.pack("<iiii", x0, y0, x0 + W - 1, y0 + H - 1)
    if image.display_size is None:
        disp = dw
    else:
        dx, dy = image.display_origin
        disp = struct.pack("<iiii", dx, dy, dx + image.display_size[0] - 1, dy + image.display_size[1] - 1)
    framing = _framing(extra)
    attrs = [
        _attr("channels", "chlist", _chlist(chans)),
        _attr("compression", "compression", struct.pack("<B", compression)),
        _attr("dataWindow", "box2i", dw),
        _attr("displayWindow", "box2i", disp),
        _attr("lineOrder", "lineOrder", struct.pack("<B", 0)),
        _attr("pixelAspectRatio", "float", struct.pack("<f", framing["pixelAspectRatio"])),
        _attr("screenWindowCenter", "v2f", struct.pack("<ff", *framing["screenWindowCenter"])),
        _attr("screenWindowWidth", "float", struct.pack("<f", framing["screenWindowWidth"])),
        _attr("name", "string", b"deep"),
        _attr("type", "string", b"deepscanline"),
        _attr("version", "int", struct.pack("<i", 1)),
        _attr("chunkCount", "int", struct.pack("<i", H)),
        _attr("maxSamplesPerPixel", "int", struct.pack("<i", max_samples)),
        _attr("deepImageState", "deepImageState", struct.pack("<B", DEEP_IMAGE_STATES.index(image.state))),
    ]
    if image.manifest and any(c == "id" for c, _ in chans):
        attrs.append(_attr("idManifest", "idmanifest", encode_id_manifest(image.manifest)))
    long_names = any(len(n) > 31 for n, _ in chans)
    for key, value in extra.items():
        if key in _FRAMING:
            continue
        if key in _STRUCTURAL:
            raise ParameterError(f"attribute {key!r} is set by the deep writer itself and cannot be given")
        if len(key) > 31:
            long_names = True
        if isinstance(value, bool):
            value = int(value)
        if isinstance(value, str):
            attrs.append(_attr(key, "string", value.encode("utf-8")))
        elif isinstance(value, (int, np.integer)):
            attrs.append(_attr(key, "int", struct.pack("<i", int(value))))
        elif isinstance(value, (float, np.floating)):
            attrs.append(_attr(key, "float", struct.pack("<f", float(value))))
        elif key == "chromaticities" and isinstance(value, (tuple, list)) and len(value) == 8:
            attrs.append(_attr(key, "chromaticities", struct.pack("<8f", *(float(v) for v in value))))
        else:
            raise ParameterError(f"attribute {key!r} must be a str, int or float (or 'chromaticities' 8 "
                                 f"numbers), found {type(value).__name__}")
    version = 2 | _NONIMAGE | (_LONGNAMES if long_names else 0)
    return struct.pack("<ii", _MAGIC, version) + b"".join(attrs) + b"\0", H


class _Zlib:
    """zlib streams (RFC 1950) as OpenEXR's ZIPS stores them: Python's zlib module."""

    name = "zlib"

    def compressor(self, level: int):
        return lambda buf: zlib.compress(buf, level)

    def decompressor(self):
        def inflate(src: np.ndarray, out: np.ndarray) -> bool:
            """Inflate ``src`` into ``out`` (uint8, exactly the uncompressed size)."""
            try:
                res = zlib.decompress(src, bufsize=max(out.shape[0], 1))
            except zlib.error:
                return False
            if len(res) != out.shape[0]:
                return False
            out[:] = np.frombuffer(res, np.uint8)
            return True
        return inflate

    def close(self, obj) -> None:
        pass


class _Libdeflate(_Zlib):
    """The same zlib streams through libdeflate (the deflate library OpenEXR itself uses),
    called with ctypes (which releases the GIL); about twice as fast as zlib here."""

    name = "libdeflate"

    def __init__(self, lib):
        import ctypes

        vp, sz = ctypes.c_void_p, ctypes.c_size_t
        lib.libdeflate_alloc_compressor.restype = vp
        lib.libdeflate_alloc_compressor.argtypes = [ctypes.c_int]
        lib.libdeflate_zlib_compress.restype = sz
        lib.libdeflate_zlib_compress.argtypes = [vp, vp, sz, vp, sz]
        lib.libdeflate_zlib_compress_bound.restype = sz
        lib.libdeflate_zlib_compress_bound.argtypes = [vp, sz]
        lib.libdeflate_free_compressor.argtypes = [vp]
        lib.libdeflate_alloc_decompressor.restype = vp
        lib.libdeflate_alloc_decompressor.argtypes = []
        lib.libdeflate_zlib_decompress.restype = ctypes.c_int
        lib.libdeflate_zlib_decompress.argtypes = [vp, vp, sz, vp, sz, vp]
        lib.libdeflate_free_decompressor.argtypes = [vp]
        self.lib = lib

    def compressor(self, level: int):
        lib = self.lib
        handle = lib.libdeflate_alloc_compressor(level)
        if not handle:
            raise MemoryError("libdeflate cannot allocate a compressor")

        def deflate(buf):
            n = buf.shape[0]
            bound = lib.libdeflate_zlib_compress_bound(handle, n)
            out = np.empty(bound, np.uint8)
            k = lib.libdeflate_zlib_compress(handle, buf.ctypes.data, n, out.ctypes.data, bound)
            return out[:k].tobytes() if k else b""

        deflate.handle = handle
        deflate.free = lib.libdeflate_free_compressor
        return deflate

    def decompressor(self):
        lib = self.lib
        handle = lib.libdeflate_alloc_decompressor()
        if not handle:
            raise MemoryError("libdeflate cannot allocate a decompressor")

        def inflate(src: np.ndarray, out: np.ndarray) -> bool:
            n = out.shape[0]
            return lib.libdeflate_zlib_decompress(handle, src.ctypes.data, src.shape[0], out.ctypes.data, n, None) == 0

        inflate.handle = handle
        inflate.free = lib.libdeflate_free_decompressor
        return inflate

    def close(self, obj) -> None:
        obj.free(obj.handle)


_BACKEND: _Zlib | None = None


def _deflate_backend() -> _Zlib:
    """libdeflate if the system has it (``DEPTHKEY_NO_LIBDEFLATE=1`` turns it off), else zlib."""
    global _BACKEND
    if _BACKEND is None:
        backend: _Zlib = _Zlib()
        if not os.environ.get("DEPTHKEY_NO_LIBDEFLATE"):
            import ctypes
            import ctypes.util

            for name in (ctypes.util.find_library("deflate"), "libdeflate.so.0", "libdeflate.dylib"):
                if not name:
                    continue
                try:
                    backend = _Libdeflate(ctypes.CDLL(name))
                    break
                except (OSError, AttributeError):
                    continue
        _BACKEND = backend
    return _BACKEND


def _threads() -> int:
    return max(1, min(8, os.cpu_count() or 1))


def _check_write_args(compression: str, level) -> None:
    if compression not in DEEP_COMPRESSIONS:
        raise ParameterError(
            f"compression must be one of {', '.join(DEEP_COMPRESSIONS)} for deep scanline images, found {compression!r}"
        )
    if isinstance(level, bool) or not (isinstance(level, (int, np.integer)) and 1 <= level <= 9):
        raise ParameterError(f"level must be an int in 1..9, found {level!r}")


def write_deep_image(
    path: str | os.PathLike,
    image: DeepImage,
    *,
    compression: str = "zips",
    level: int = _ZLIB_LEVEL,
    attributes: Mapping[str, Any] | None = None,
) -> str:
    """Write a :class:`DeepImage` as a single-part deep scanline OpenEXR (atomically).

    Parameters
    ----------
    path : path-like
        Output file; written to a temporary name in the same folder, then renamed.
    image : DeepImage
        Sample tables; channels of dtype float16, float32 or uint32.
    compression : {'zips', 'rle', 'none'}
        Deep scanline compression (one scanline per chunk).
    level : int
        Deflate level for ``zips``, 1..9 (default 1, the fastest; OpenEXR's default 4 makes
        files about 5 % smaller). Compressed with libdeflate when the system has it, else zlib.
    attributes : mapping, optional
        Extra header attributes (str, int or float values), merged over ``image.attributes``;
        ``pixelAspectRatio``, ``screenWindowWidth`` (numbers) and ``screenWindowCenter`` (two
        numbers) replace the writer's defaults (1, 1, (0, 0)).

    Returns
    -------
    str
        The absolute path written.

    Raises
    ------
    ParameterError
        Unknown compression, inconsistent sample tables, unsupported channel dtypes.
    OutputError
        The name does not end in ``.exr``, or the output folder does not exist or is not writable.
    """
    final = check_writable(check_extension(path, (".exr",), "deep EXR"))
    _check_write_args(compression, level)
    if image.state not in DEEP_IMAGE_STATES:
        raise ParameterError(f"state must be one of {', '.join(DEEP_IMAGE_STATES)}, found {image.state!r}")
    counts = np.asarray(image.counts)
    if counts.ndim != 2 or counts.shape[0] < 1 or counts.shape[1] < 1:
        raise ParameterError(f"counts must be a non-empty (H, W) array, found shape {counts.shape}")
    if not np.issubdtype(counts.dtype, np.integer) or counts.min() < 0:
        raise ParameterError(f"counts must be non-negative integers, found dtype {counts.dtype}, minimum {counts.min()}")
    H, W = counts.shape
    offsets = image.offsets
    total = int(offsets[-1])
    names = sorted(image.channels)  # OpenEXR stores channels sorted by name (byte order)
    if not names:
        raise ParameterError("a deep image needs at least one channel")
    arrays, chans = [], []
    for name in names:
        arr = np.ascontiguousarray(image.channels[name])
        code = _TYPE_CODES.get(arr.dtype)
        if code is None:
            raise ParameterError(f"channel {name!r} must be float16, float32 or uint32, found {arr.dtype}")
        if arr.ndim != 1 or arr.shape[0] != total:
            raise ParameterError(f"channel {name!r} must be a flat array of {total} samples, found shape {arr.shape}")
        arrays.append(arr.view(np.uint8))
        chans.append((name, code))
    comp = DEEP_COMPRESSIONS[compression]
    extra = {**image.attributes, **(attributes or {})}
    header, nchunks = _header(image, chans, comp, int(counts.max()), extra)

    # -- pack: per scanline the cumulative count table and the channel data (channel after channel)
    sizes = np.array([_PIXEL_TYPES[c].itemsize for _, c in chans], np.int64)
    line_first = offsets[0:H * W + 1:W]  # first sample of each line, and the total
    line_samples = np.diff(line_first)
    line_bytes = line_samples * int(sizes.sum())
    line_start = np.zeros(H + 1, np.int64)
    np.cumsum(line_bytes, out=line_start[1:])
    sample0 = np.ascontiguousarray(line_first[None, :H] * (sizes[:, None] // 2))
    words = tuple(a.view(np.uint16) for a in arrays)
    cum = np.cumsum(counts, axis=1, dtype=np.int64)
    if cum.size and cum.max() > np.iinfo(np.int32).max:
        raise ParameterError("a scanline holds more than 2**31 samples")
    tables = np.ascontiguousarray(cum, dtype="<i4")

    # -- blocks of scanlines on all cores: numba packs a block (GIL released), deflate / RLE
    #    compresses each scanline of it
    backend = _deflate_backend()

    def job(block):
        deflate = backend.compressor(level) if comp == 2 else None
        try:
            return _job(block, deflate)
        finally:
            if deflate is not None:
                backend.close(deflate)

    def _job(block, deflate):
        ya, yb = block
        base = int(line_start[ya])
        buf = np.empty(int(line_start[yb]) - base, np.uint8)
        tbuf = np.empty((yb - ya) * W * 4, np.uint8)
        _pack_block(words, sizes, sample0, line_samples, line_start, tables, ya, yb, comp != 0, buf, tbuf)
        out = []
        for y in range(ya, yb):
            t_pred = tbuf[(y - ya) * W * 4:(y - ya + 1) * W * 4]
            d_pred = buf[int(line_start[y]) - base:int(line_start[y + 1]) - base]
            pair = []
            for pred, raw in ((t_pred, lambda: tables[y].tobytes()),
                              (d_pred, lambda: _raw_line(words, sizes, sample0[:, y], int(line_samples[y]),
                                                         int(line_bytes[y])))):
                n = pred.shape[0]
                if comp == 0 or n == 0:
                    pair.append(pred.tobytes())
                    continue
                if comp == 2:
                    packed = deflate(pred)
                else:
                    rbuf = np.empty(n + 256, np.uint8)
                    k = _rle_compress(pred, rbuf)
                    packed = rbuf[:k].tobytes() if k < n else b""
                pair.append(packed if 0 < len(packed) < n else raw())
            out.append(tuple(pair))
        return out

    step = 16
    blocks = [b for chunk in _map([(y, min(y + step, H)) for y in range(0, H, step)], job) for b in chunk]

    # -- assemble: header, offset table, chunks
    y0 = image.origin[1]
    pieces = []
    pos = len(header) + 8 * nchunks
    table = np.empty(nchunks, "<u8")
    for y, (t, dd) in enumerate(blocks):
        table[y] = pos
        head = struct.pack("<iQQQ", y0 + y, len(t), len(dd), int(line_bytes[y]))
        pieces += (head, t, dd)
        pos += len(head) + len(t) + len(dd)
    try:
        with atomic_output(final) as tmp:
            _write_file(tmp, [header, table.tobytes()] + pieces)
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(f"{final}: cannot write deep EXR ({exc.strerror or exc})") from exc
    return final


def _write_file(path: str, pieces: list) -> None:
    with open(path, "wb") as fh:
        fh.writelines(pieces)


def write_deep(
    path: str | os.PathLike,
    rgb: np.ndarray,
    depth: np.ndarray,
    *,
    labels: np.ndarray,
    alpha: np.ndarray | None = None,
    threshold: float = 0.05,
    opacity_only: bool = False,
    half: bool = True,
    names: Mapping[int, str] | None = None,
    compression: str = "zips",
    level: int = _ZLIB_LEVEL,
    frame: int | None = None,
    attributes: Mapping[str, Any] | None = None,
    origin: tuple[int, int] = (0, 0),
    display_window: tuple[int, int, int, int] | None = None,
) -> str:
    """Write a plate as a deep scanline OpenEXR: one sample per pixel, two at depth edges.

    Channels ``R, G, B, A`` (half, premultiplied scene-linear Rec.709), ``Z``, ``ZBack``
    (float, metres) and ``id`` (uint, the superpixel) with an ``idManifest``; or ``A, Z,
    ZBack`` only with ``opacity_only``. ``deepImageState`` is ``tidy``; compression ZIPS.
    See :func:`deep_samples` for the samples and :func:`write_deep_image` for the file.

    Parameters
    ----------
    path : path-like
    rgb, depth, labels, alpha, threshold, opacity_only, half, names
        As for :func:`deep_samples`.
    compression : {'zips', 'rle', 'none'}
    level : int
        Deflate level for ``zips`` (1..9, default 1; see :func:`write_deep_image`).
    frame : int, optional
        Stored as ``depthkey:frame``.
    attributes : mapping, optional
        Extra header attributes (str, int or float; the framing ones as in :func:`write_deep_image`).
    origin : (int, int)
        ``(x, y)`` of the top-left pixel: the data window's origin (a plate's ``origin``).
    display_window : (x, y, width, height), optional
        The display window (a plate's ``display_window``); None = the data window.

    Returns
    -------
    str
        The absolute path written.

    Raises
    ------
    ParameterError
        Bad shapes or values (see :func:`deep_samples`).
    OutputError
        A name not ending in ``.exr``, or the output folder missing or not writable (checked
        before any work; no partial file).
    """
    check_writable(check_extension(path, (".exr",), "deep EXR"))
    _check_write_args(compression, level)
    origin, display_window = check_windows(origin, display_window)
    image = deep_samples(rgb, depth, labels=labels, alpha=alpha, threshold=threshold,
                         opacity_only=opacity_only, half=half, names=names)
    image.origin = origin
    if display_window is not None:
        image.display_origin, image.display_size = display_window[:2], display_window[2:]
    from .calib import FORMAT_VERSION

    extra: dict[str, Any] = {"depthkey:version": FORMAT_VERSION}
    if frame is not None:
        extra["depthkey:frame"] = int(frame)
    extra.update(attributes or {})
    return write_deep_image(path, image, compression=compression, level=level, attributes=extra)


# ============================================================================ reading


@njit(cache=True, nogil=True)
def _rle_decompress(src, dst):
    """OpenEXR RLE; returns the number of bytes written (-1 on corrupt input)."""
    i = 0
    o = 0
    n = src.shape[0]
    m = dst.shape[0]
    while i < n:
        c = np.int32(src[i])
        if c >= 128:  # negative: a literal run of 256 - c bytes
            count = 256 - c
            i += 1
            if i + count > n or o + count > m:
                return -1
            for k in range(count):
                dst[o + k] = src[i + k]
            i += count
            o += count
        else:
            count = c + 1
            if i + 2 > n or o + count > m:
                return -1
            v = src[i + 1]
            for k in range(count):
                dst[o + k] = v
            i += 2
            o += count
    return o


@njit(cache=True, parallel=True)
def _counts_from_tables(tables, width, lines_per_chunk, height, counts, ok):
    """Cumulative per-chunk tables -> per-pixel counts."""
    for y in prange(height):
        base = (y // lines_per_chunk) * lines_per_chunk
        prev = np.int64(0)
        row = tables[y * width:(y + 1) * width]
        if y > base:
            prev = np.int64(tables[y * width - 1])
        for x in range(width):
            v = np.int64(row[x])
            c = v - prev
            if c < 0:
                ok[y] = False
                c = 0
            counts[y, x] = c
            prev = v


@njit(cache=True, nogil=True)
def _emit_chunk(buf, interleaved, line0, nlines, line_samples, first, sizes, chan_base, out):
    """Copy one decoded chunk's channel blocks (line after line, channel after channel) into
    the flat per-channel arrays (``out``: uint16 words, ``chan_base`` in words); with
    ``interleaved`` the chunk holds the low bytes of its words, then their high bytes."""
    m = buf.shape[0] // 2
    nch = sizes.shape[0]
    pos = 0
    for y in range(line0, line0 + nlines):
        ns = line_samples[y]
        for c in range(nch):
            n = ns * (sizes[c] // 2)
            d0 = chan_base[c] + first[y] * (sizes[c] // 2)
            if interleaved:
                for q in range(n):
                    out[d0 + q] = np.uint16(buf[pos + q]) | (np.uint16(buf[m + pos + q]) << 8)
            else:
                for q in range(n):
                    out[d0 + q] = np.uint16(buf[2 * (pos + q)]) | (np.uint16(buf[2 * (pos + q) + 1]) << 8)
            pos += n


@njit(cache=True, nogil=True)
def _decode_chunk(s, method, u, line0, nlines, line_samples, first, sizes, chan_base, out):
    """Decode one chunk's sample data (as stored or zlib-inflated) into the flat channel
    arrays; returns False on corrupt data. Chunks write disjoint parts of ``out``."""
    if u == 0:
        return True
    if u % 2:
        return False
    if method == 0:
        if s.shape[0] != u:
            return False
        _emit_chunk(s, False, line0, nlines, line_samples, first, sizes, chan_base, out)
        return True
    buf = np.empty(u, np.uint8)
    if method == 1:
        if _rle_decompress(s, buf) != u:
            return False
        for i in range(1, u):
            buf[i] = np.uint8((np.int32(buf[i - 1]) + np.int32(buf[i]) - 128) & 0xFF)
    else:
        if s.shape[0] != u:
            return False
        prev = np.int32(s[0])
        buf[0] = s[0]
        for i in range(1, u):
            prev = (prev + np.int32(s[i]) - 128) & 0xFF
            buf[i] = np.uint8(prev)
    _emit_chunk(buf, True, line0, nlines, line_samples, first, sizes, chan_base, out)
    return True


@njit(cache=True, nogil=True)
def _decode_table(s, method, u, out):
    """Decode one chunk's sample-count table (int32 little-endian, cumulative) into ``out``."""
    if method == 0:
        if s.shape[0] != u:
            return False
        out[:] = s
        return True
    if method == 1:
        tmp = np.empty(u, np.uint8)
        if _rle_decompress(s, tmp) != u:
            return False
        _reconstruct(tmp, out)
        return True
    if s.shape[0] != u:
        return False
    _reconstruct(s, out)
    return True


@njit(cache=True, nogil=True)
def _decode_chunks(buf, starts, lens, how, unpacked, line0, nlines, line_samples, first, sizes, chan_base, out):
    """Decode a block of chunks; returns the index of the first corrupt one, or -1."""
    for k in range(starts.shape[0]):
        s = buf[starts[k]:starts[k] + lens[k]]
        if not _decode_chunk(s, how[k], unpacked[k], line0[k], nlines[k], line_samples, first, sizes,
                             chan_base, out):
            return k
    return -1


@njit(cache=True, nogil=True)
def _decode_tables(buf, starts, lens, how, unpacked, offset, out):
    """Decode a block of sample-count tables into ``out`` (bytes) at ``offset``; -1 or the bad one."""
    for k in range(starts.shape[0]):
        s = buf[starts[k]:starts[k] + lens[k]]
        if not _decode_table(s, how[k], unpacked[k], out[offset[k]:offset[k] + unpacked[k]]):
            return k
    return -1


class _Reader:
    def __init__(self, path: str, blob: bytes):
        self.path = path
        self.blob = blob
        self.pos = 0

    def fail(self, what: str):
        raise PlateError(f"{self.path}: {what}")

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.blob):
            self.fail("the file is truncated (header or offset table cut short)")
        out = self.blob[self.pos:self.pos + n]
        self.pos += n
        return out

    def cstr(self) -> str:
        end = self.blob.find(b"\0", self.pos, self.pos + 256)
        if end < 0:
            self.fail("corrupt header (unterminated name)")
        s = self.blob[self.pos:end].decode("latin-1")
        self.pos = end + 1
        return s

    def header(self) -> dict[str, tuple[str, bytes]] | None:
        attrs: dict[str, tuple[str, bytes]] = {}
        while True:
            name = self.cstr()
            if not name:
                return attrs
            typ = self.cstr()
            (size,) = struct.unpack("<i", self.take(4))
            if size < 0:
                self.fail(f"corrupt header (attribute {name!r} has size {size})")
            attrs[name] = (typ, self.take(size))


def _parse_chlist(payload: bytes, path: str) -> list[tuple[str, int]]:
    out, pos = [], 0
    while pos < len(payload) and payload[pos] != 0:
        end = payload.index(b"\0", pos)
        name = payload[pos:end].decode("latin-1")
        code, _plin, xs, ys = struct.unpack_from("<iB3xii", payload, end + 1)
        if code not in _PIXEL_TYPES:
            raise PlateError(f"{path}: channel {name!r} has unknown pixel type {code}")
        if (xs, ys) != (1, 1):
            raise PlateError(f"{path}: channel {name!r} is subsampled ({xs}x{ys}); deep channels must not be")
        out.append((name, code))
        pos = end + 1 + 16
    return out


def decode_id_manifest(payload: bytes, *, channel: str = "id") -> dict[int, str]:
    """Decode an OpenEXR ``idmanifest`` attribute value into id -> name for ``channel``.

    Multi-component entries are joined with ``/``; an empty dict if no group lists ``channel``.

    Raises
    ------
    ValueError
        Corrupt manifest.
    """
    (usize,) = struct.unpack_from("<Q", payload, 0)
    body = zlib.decompress(payload[8:])
    if len(body) != usize:
        raise ValueError("idManifest size mismatch")
    arr = np.frombuffer(body, np.uint8)
    pos = 0

    def i32():
        nonlocal pos
        (v,) = struct.unpack_from("<i", body, pos)
        pos += 4
        return v

    def varints(n):
        nonlocal pos
        out = np.empty(n, np.uint64)
        pos = _get_varints(arr, pos, n, out)
        if pos < 0:
            raise ValueError("idManifest ends inside a number")
        return out

    def strings():
        nonlocal pos
        n = i32()
        if n < 0:
            raise ValueError("negative string count")
        lengths = varints(n)
        ends = pos + np.cumsum(lengths.astype(np.int64))
        starts = np.concatenate([[pos], ends[:-1]]) if n else ends
        if n and ends[-1] > len(body):
            raise ValueError("string table past the end")
        out = [body[int(a):int(b)] for a, b in zip(starts, ends)]
        pos = int(ends[-1]) if n else pos
        return out

    if i32() != 0:
        raise ValueError("unknown idManifest version")
    raw = strings()
    table: list[bytes] = []
    for k, t in enumerate(raw):
        if k == 0:
            table.append(t)
            continue
        prev = table[-1]
        if len(prev) > 255:
            common, rest = (t[0] << 8) + t[1], t[2:]
        else:
            common, rest = t[0], t[1:]
        table.append(prev[:common] + rest)
    mapping: list[int] = []
    seen = bytearray(len(table))
    for _ in range(i32()):
        first, last = struct.unpack_from("<ii", body, pos)
        pos += 8
        if not (0 <= first <= last < len(table)):
            raise ValueError("bad string mapping")
        for e in range(first, last + 1):
            if not seen[e]:
                seen[e] = 1
                mapping.append(e)
    names = [t.decode("utf-8", "replace") for t in table]
    result: dict[int, str] = {}
    for _ in range(i32()):
        chans = [c.decode() for c in strings()]
        comps = strings()
        pos += 1  # lifetime
        for _ in range(2):  # hash scheme, encoding scheme (pascal strings)
            (ln,) = struct.unpack_from("<I", body, pos)
            pos += 4 + ln
        scheme = body[pos]
        pos += 1
        n = i32()
        k = len(comps)
        if scheme == 2:  # every number is a varint: decode the whole table at once
            vals = varints(n * (k + 1)).reshape(n, k + 1)
            ids = np.cumsum(vals[:, 0])
            idx = vals[:, 1:].astype(np.int64)
        else:
            ids = np.empty(n, np.uint64)
            idx = np.empty((n, k), np.int64)
            prev_id = 0
            for e in range(n):
                if scheme == 0:
                    (d,) = struct.unpack_from("<Q", body, pos)
                    pos += 8
                else:
                    (d,) = struct.unpack_from("<I", body, pos)
                    pos += 4
                prev_id += d
                ids[e] = prev_id
                idx[e] = varints(k) if k else idx[e]
        if idx.size and (idx.max() >= len(mapping) or idx.min() < 0):
            raise ValueError("bad string index")
        if channel in chans:
            for i, row in zip(ids.tolist(), idx.tolist()):
                result[int(i)] = "/".join(names[mapping[j]] for j in row)
    return result


def _attr_value(typ: str, payload: bytes):
    if typ == "string":
        return payload.decode("utf-8", "replace")
    if typ == "int" and len(payload) == 4:
        return struct.unpack("<i", payload)[0]
    if typ == "float" and len(payload) == 4:
        return struct.unpack("<f", payload)[0]
    if typ == "double" and len(payload) == 8:
        return struct.unpack("<d", payload)[0]
    if typ == "chromaticities" and len(payload) == 32:
        return struct.unpack("<8f", payload)
    return None


def read_deep(path: str | os.PathLike, *, part: int | None = None) -> DeepImage:
    """Read a deep OpenEXR image into flat sample tables.

    Deep scanline parts (compression NONE, RLE or ZIPS) are decoded by depthkey itself
    (deflate on all cores: libdeflate if the system has it, else zlib; numba for the predictor
    and the gather, GIL released); deep tiled parts go through
    OpenImageIO (one Python call per sample: slow for large images).

    Parameters
    ----------
    path : path-like
    part : int, optional
        Which part of a multi-part file (default: the first deep part).

    Returns
    -------
    DeepImage
        Channels in their stored types (float16 / float32 / uint32).

    Raises
    ------
    PlateError
        Missing, truncated or corrupt file; no deep part; unsupported compression.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise PlateError(f"{path}: file not found")
    if os.path.isdir(path):
        raise PlateError(f"{path}: is a folder, expected a deep OpenEXR file")
    with open(path, "rb") as fh:
        blob = fh.read()
    rd = _Reader(path, blob)
    magic, version = struct.unpack("<ii", rd.take(8))
    if magic != _MAGIC:
        raise PlateError(f"{path}: not an OpenEXR file (bad magic number)")
    multipart = bool(version & _MULTIPART)
    headers = []
    if multipart:
        while True:
            h = rd.header()
            if not h:
                break
            headers.append(h)
    else:
        headers.append(rd.header())
    types = [_attr_value(*h["type"]) if "type" in h else ("tiledimage" if version & _TILED else "scanlineimage")
             for h in headers]
    if part is None:
        deep_parts = [i for i, t in enumerate(types) if t in ("deepscanline", "deeptile")]
        if not deep_parts:
            raise PlateError(f"{path}: holds no deep image (part types: {', '.join(map(str, types))})")
        part = deep_parts[0]
    elif not (0 <= part < len(headers)) or types[part] not in ("deepscanline", "deeptile"):
        raise PlateError(f"{path}: part {part} is not a deep part (part types: {', '.join(map(str, types))})")
    hdr = headers[part]
    for need in ("channels", "compression", "dataWindow"):
        if need not in hdr:
            raise PlateError(f"{path}: part {part} header has no {need!r} attribute")
    chans = _parse_chlist(hdr["channels"][1], path)
    x0, y0, x1, y1 = struct.unpack("<iiii", hdr["dataWindow"][1])
    W, H = x1 - x0 + 1, y1 - y0 + 1
    if W <= 0 or H <= 0:
        raise PlateError(f"{path}: empty data window")
    display, display_origin = None, (0, 0)
    if "displayWindow" in hdr:
        dx0, dy0, dx1, dy1 = struct.unpack("<iiii", hdr["displayWindow"][1])
        display, display_origin = (dx1 - dx0 + 1, dy1 - dy0 + 1), (dx0, dy0)
    state_code = hdr.get("deepImageState", ("", b"\0"))[1]
    state = DEEP_IMAGE_STATES[state_code[0]] if state_code and state_code[0] < 4 else "messy"
    manifest_payload = hdr["idManifest"][1] if "idManifest" in hdr else None
    attributes = {}
    for k, (t, p) in hdr.items():
        v = _attr_value(t, p)
        if k == "screenWindowCenter" and t == "v2f" and len(p) == 8:
            v = struct.unpack("<ff", p)
        if v is not None and k not in _STRUCTURAL:
            attributes[k] = v
    if types[part] == "deeptile":
        return _read_deep_oiio(path, part, chans, (x0, y0), display, state, manifest_payload, attributes,
                               display_origin)
    comp = hdr["compression"][1][0]
    if comp not in _LINES_PER_CHUNK:
        raise PlateError(f"{path}: compression {_COMPRESSION_NAMES.get(comp, comp)} is not valid for deep scanlines")
    lpc = _LINES_PER_CHUNK[comp]
    nchunks = (H + lpc - 1) // lpc
    # offset tables of all parts precede the chunks; skip those of earlier parts
    counts_per_part = []
    for i, h in enumerate(headers):
        if "chunkCount" in h:
            counts_per_part.append(_attr_value(*h["chunkCount"]))
        elif i == part:
            counts_per_part.append(nchunks)
        else:
            raise PlateError(f"{path}: part {i} has no chunkCount attribute")
    rd.pos += 8 * sum(counts_per_part[:part])
    table = np.frombuffer(rd.take(8 * counts_per_part[part]), "<u8").astype(np.int64)
    if counts_per_part[part] != nchunks:
        raise PlateError(f"{path}: chunkCount {counts_per_part[part]} does not match the {H} scanlines")
    # chunk headers
    y_of = np.empty(nchunks, np.int64)
    t_start = np.empty(nchunks, np.int64)
    t_size = np.empty(nchunks, np.int64)
    d_start = np.empty(nchunks, np.int64)
    d_size = np.empty(nchunks, np.int64)
    d_unpacked = np.empty(nchunks, np.int64)
    skip = 4 if multipart else 0
    n_blob = len(blob)
    for k in range(nchunks):
        p = int(table[k])
        if p <= 0 or p + skip + 28 > n_blob:
            raise PlateError(f"{path}: the file is truncated (chunk {k} of {nchunks} missing)")
        yk, ts, ds, du = struct.unpack_from("<iqqq", blob, p + skip)
        y_of[k] = yk
        t_start[k] = p + skip + 28
        t_size[k] = ts
        d_start[k] = t_start[k] + ts
        d_size[k] = ds
        d_unpacked[k] = du
        if ts < 0 or ds < 0 or du < 0 or d_start[k] + ds > n_blob:
            raise PlateError(f"{path}: the file is truncated or corrupt (chunk at y={yk})")
    chunk_index = (y_of - y0) // lpc
    if np.any((y_of - y0) % lpc) or np.any(chunk_index < 0) or np.any(chunk_index >= nchunks) \
            or np.unique(chunk_index).size != nchunks:
        raise PlateError(f"{path}: corrupt chunk table (scanline coordinates do not match the data window)")
    order = np.argsort(chunk_index)
    y_of, t_start, t_size, d_start, d_size, d_unpacked = (a[order] for a in (y_of, t_start, t_size, d_start, d_size, d_unpacked))
    lines = np.minimum(lpc, H - (y_of - y0))
    t_unpacked = lines * W * 4

    method = comp  # 0 as stored, 1 RLE, 2 zlib (ZIPS)
    src_all = np.frombuffer(blob, np.uint8)

    backend = _deflate_backend()

    def corrupt(k, what):
        raise PlateError(f"{path}: corrupt {what} in the chunk at y={int(y_of[k])}")

    def gather(ka, kb, start, size, unpacked):
        """The bytes of chunks ``ka..kb-1`` in one array, inflated where deflated, and how to
        decode each: 0 as stored, 1 RLE, 2 predicted."""
        n = size[ka:kb]
        u = unpacked[ka:kb]
        raw = n == u
        how = np.where(raw, 0, method).astype(np.int64)
        lens = np.where(raw | (method != 2), n, u)
        starts = np.zeros(kb - ka, np.int64)
        np.cumsum(lens[:-1], out=starts[1:])
        buf = np.empty(int(lens.sum()), np.uint8)
        inflate = backend.decompressor() if method == 2 else None
        try:
            for i, k in enumerate(range(ka, kb)):
                a, m = int(start[k]), int(n[i])
                dst = buf[starts[i]:starts[i] + lens[i]]
                if how[i] == 2:
                    if not inflate(src_all[a:a + m], dst):
                        raise PlateError(f"{path}: corrupt compressed chunk at y={int(y_of[k])} "
                                         f"(its deflate data do not inflate to {int(u[i])} bytes)")
                else:
                    dst[:] = src_all[a:a + m]
        finally:
            if inflate is not None:
                backend.close(inflate)
        return buf, starts, lens, how

    step = 16
    blocks = [(k, min(k + step, nchunks)) for k in range(0, nchunks, step)]

    # sample-count tables, then the sample data; blocks of chunks on all cores
    tables = np.empty(H * W, "<i4")
    traw = tables.view(np.uint8)
    t_off = (y_of - y0) * W * 4

    def table_job(block):
        ka, kb = block
        buf, starts, lens, how = gather(ka, kb, t_start, t_size, t_unpacked)
        bad = _decode_tables(buf, starts, lens, how, t_unpacked[ka:kb], t_off[ka:kb], traw)
        if bad >= 0:
            corrupt(ka + bad, "sample count table")

    _map(blocks, table_job)
    counts = np.empty((H, W), np.uint32)
    ok = np.ones(H, np.bool_)
    _counts_from_tables(tables, W, lpc, H, counts, ok)
    if not ok.all():
        raise PlateError(f"{path}: corrupt sample count table at y={y0 + int(np.argmin(ok))}")
    sizes = np.array([_PIXEL_TYPES[c].itemsize for _, c in chans], np.int64)
    line_samples = counts.sum(axis=1, dtype=np.int64)
    expect = np.add.reduceat(line_samples * int(sizes.sum()), np.arange(0, H, lpc))
    if np.any(expect != d_unpacked):
        k = int(np.argmax(expect != d_unpacked))
        raise PlateError(f"{path}: corrupt chunk at y={int(y_of[k])} (sample data size does not match its counts)")

    first = np.zeros(H, np.int64)
    np.cumsum(line_samples[:-1], out=first[1:])
    total = int(line_samples.sum())
    chan_base = np.zeros(len(chans), np.int64)  # in 16-bit words
    np.cumsum(sizes[:-1] // 2 * total, out=chan_base[1:])
    flat = np.empty(total * int(sizes.sum()) // 2, np.uint16)
    line0 = y_of - y0

    def data_job(block):
        ka, kb = block
        buf, starts, lens, how = gather(ka, kb, d_start, d_size, d_unpacked)
        bad = _decode_chunks(buf, starts, lens, how, d_unpacked[ka:kb], line0[ka:kb], lines[ka:kb],
                             line_samples, first, sizes, chan_base, flat)
        if bad >= 0:
            corrupt(ka + bad, "sample data")

    _map(blocks, data_job)
    channels = {}
    for (name, code), base, sz in zip(chans, chan_base, sizes):
        channels[name] = flat[int(base):int(base) + total * int(sz) // 2].view(_PIXEL_TYPES[code]).astype(
            _PIXEL_TYPES[code].newbyteorder("="), copy=False)
    return DeepImage(counts, channels, origin=(x0, y0), display_size=display, display_origin=display_origin, state=state,
                     attributes=attributes, _manifest_payload=manifest_payload)


def _read_deep_oiio(path, part, chans, origin, display, state, manifest_payload, attributes,
                    display_origin=(0, 0)) -> DeepImage:
    """Deep tiled (or anything else OpenImageIO reads): one Python call per sample."""
    import OpenImageIO as oiio

    from ._io import captured_stderr

    with captured_stderr():
        inp = oiio.ImageInput.open(path)
    if inp is None:
        raise PlateError(f"{path}: OpenImageIO cannot open it ({oiio.geterror().strip()})")
    try:
        if not inp.seek_subimage(part, 0):
            raise PlateError(f"{path}: no part {part}")
        spec = inp.spec()
        dd = inp.read_native_deep_image(part, 0)
        if dd is None:
            raise PlateError(f"{path}: cannot read deep part {part} ({inp.geterror()})")
    finally:
        inp.close()
    H, W = spec.height, spec.width
    counts = np.array([dd.samples(p) for p in range(H * W)], np.uint32).reshape(H, W)
    names = list(spec.channelnames)
    total = int(counts.sum())
    channels = {}
    for c, name in enumerate(names):
        code = dict(chans).get(name, 2)
        dt = _PIXEL_TYPES[code].newbyteorder("=")
        arr = np.empty(total, dt)
        k = 0
        getter = dd.deep_value_uint if code == 0 else dd.deep_value
        for p in range(H * W):
            for s in range(int(counts.flat[p])):
                arr[k] = getter(p, c, s)
                k += 1
        channels[name] = arr
    return DeepImage(counts, channels, origin=origin, display_size=display, display_origin=display_origin, state=state,
                     attributes=attributes, _manifest_payload=manifest_payload)
