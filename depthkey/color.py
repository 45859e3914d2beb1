"""Colour decoding: camera plate encodings -> scene-linear Rec.709 -> CIE L*a*b*.

Every image inside depthkey is ``(H, W, 3)`` float32 **scene-linear with ITU-R BT.709 / sRGB
primaries and a D65 white**. Plates arrive in a camera encoding; :func:`decode_to_linear`
brings them into that working space, :func:`encode_from_linear` is its inverse (used by the
ToF simulator and the tests to write LogC plates), and :func:`rgb_to_lab` gives the CIE 1976
L*a*b* values that the superpixel engines measure colour distances in.

Supported encodings (:data:`COLOR_ENCODINGS`, default :data:`DEFAULT_ENCODING`):

=====================  ========================  ====================  ==============
name                   transfer function         primaries             white
=====================  ========================  ====================  ==============
``linear-rec709``      linear                    ITU-R BT.709 / sRGB   D65
``linear-awg3``        linear                    ARRI Wide Gamut 3     D65
``linear-awg4``        linear                    ARRI Wide Gamut 4     D65
``arri-logc3``         ARRI LogC3 (SUP 3.x,      ARRI Wide Gamut 3     D65
                       EI 800, scene exposure)
``arri-logc4``         ARRI LogC4                ARRI Wide Gamut 4     D65
``srgb``               sRGB display EOTF         ITU-R BT.709 / sRGB   D65
                       (IEC 61966-2-1 piecewise)
``linear-acescg``      linear                    ACES AP1              ACES (~D60)
``acescct``            ACEScct                   ACES AP1              ACES (~D60)
``linear-aces2065-1``  linear                    ACES AP0              ACES (~D60)
=====================  ========================  ====================  ==============

Implementation notes
--------------------
* The 3x3 decoding matrices come from colour-science (``colour.matrix_RGB_to_RGB`` with its
  default CAT02 chromatic adaptation, which only acts for the ACES spaces: the ARRI spaces share
  the D65 white of Rec.709); the encoding matrices are their exact inverses, so encode/decode
  round trips hold to float32 precision. They are built once, on first use, and cached
  (importing colour-science costs ~0.8 s, so ``import depthkey.color`` does not pay it).
* The Rec.709 reference is colour-science's ``'ITU-R BT.709'`` colourspace, whose matrices are
  derived from the primaries and the D65 white point. Its ``'sRGB'`` colourspace has the same
  primaries but carries the 4-digit IEC 61966-2-1 matrices, which do not map RGB white to the
  D65 white exactly (L*a*b* of (1, 1, 1) would be (100, 0.0077, 0.0035) and AWG3 white would land
  at (0.99984, 1.00010, 1.00007)); the derived matrices keep white exactly neutral.
* The transfer functions are the published formulas, evaluated in float64 inside one fused,
  parallel numba kernel together with the matrix, with pow / log10 / log2 rewritten as exp /
  log with precomputed coefficients. At 1920x1080 colour-science's vectorised curves plus
  ``RGB_to_RGB`` take ~0.2-0.4 s; the kernel ~60 ms of CPU time on one core. The tests check
  the curves against colour-science.
"""

from __future__ import annotations

import functools
import math
from types import MappingProxyType
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .errors import ColorEncodingError, ParameterError

__all__ = [
    "COLOR_ENCODINGS",
    "DEFAULT_ENCODING",
    "LINEAR_ENCODINGS",
    "chromaticities",
    "decode_to_linear",
    "encode_from_linear",
    "rgb_to_lab",
    "to_lab",
]

DEFAULT_ENCODING = "linear-rec709"

# colour-science colourspace used as the working space (see module notes).
_WORKING_COLOURSPACE = "ITU-R BT.709"

# Transfer-function ids understood by the kernels.
_LINEAR, _SRGB, _LOGC3, _LOGC4, _ACESCCT = 0, 1, 2, 3, 4


class _Encoding(NamedTuple):
    description: str
    colourspace: str  # colour-science RGB_COLOURSPACES key giving the primaries / white
    curve: int


_ENCODINGS = {
    "linear-rec709": _Encoding(
        "scene-linear, ITU-R BT.709 / sRGB primaries, D65 (the working space)",
        _WORKING_COLOURSPACE, _LINEAR),
    "linear-awg3": _Encoding("scene-linear, ARRI Wide Gamut 3 primaries, D65",
                             "ARRI Wide Gamut 3", _LINEAR),
    "linear-awg4": _Encoding("scene-linear, ARRI Wide Gamut 4 primaries, D65",
                             "ARRI Wide Gamut 4", _LINEAR),
    "arri-logc3": _Encoding("ARRI LogC3 (SUP 3.x, EI 800), ARRI Wide Gamut 3 primaries",
                            "ARRI Wide Gamut 3", _LOGC3),
    "arri-logc4": _Encoding("ARRI LogC4, ARRI Wide Gamut 4 primaries",
                            "ARRI Wide Gamut 4", _LOGC4),
    "srgb": _Encoding("display sRGB transfer function (IEC 61966-2-1), Rec.709 primaries",
                      _WORKING_COLOURSPACE, _SRGB),
    "linear-acescg": _Encoding("scene-linear ACEScg, ACES AP1 primaries", "ACEScg", _LINEAR),
    "acescct": _Encoding("ACEScct (S-2016-001), ACES AP1 primaries", "ACEScct", _ACESCCT),
    "linear-aces2065-1": _Encoding("scene-linear ACES2065-1, ACES AP0 primaries",
                                   "ACES2065-1", _LINEAR),
}

#: Supported plate colour encodings: name -> one-line description (read-only mapping).
#: ``tuple(COLOR_ENCODINGS)`` gives the names, the default first.
COLOR_ENCODINGS = MappingProxyType({k: v.description for k, v in _ENCODINGS.items()})

#: The scene-linear encodings (a gamut, no transfer curve): what results can be written in, since
#: premultiplied layers and deep samples need linear RGB.
LINEAR_ENCODINGS = tuple(k for k, v in _ENCODINGS.items() if v.curve == 0)


#: CIE xy of the primaries and white point, ``(Rx, Ry, Gx, Gy, Bx, By, Wx, Wy)``, of the linear
#: encodings' gamuts, as published (ITU-R BT.709; SMPTE ST 2065-1 and S-2014-004 for AP0 / AP1 with
#: the ACES white; ARRI for AWG3 / AWG4 with D65). Tables, not colour-science, so that writing a
#: result does not import it (0.8 s); the tests compare them with colour-science.
_CHROMATICITIES = {
    _WORKING_COLOURSPACE: (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290),
    "ACEScg": (0.713, 0.293, 0.165, 0.830, 0.128, 0.044, 0.32168, 0.33767),
    "ACES2065-1": (0.7347, 0.2653, 0.0, 1.0, 0.0001, -0.077, 0.32168, 0.33767),
    "ARRI Wide Gamut 3": (0.684, 0.313, 0.221, 0.848, 0.0861, -0.102, 0.3127, 0.3290),
    "ARRI Wide Gamut 4": (0.7347, 0.2653, 0.1424, 0.8576, 0.0991, -0.0308, 0.3127, 0.3290),
}


def chromaticities(encoding: str) -> tuple[float, ...]:
    """The OpenEXR ``chromaticities`` of a linear encoding's gamut: ``(Rx, Ry, Gx, Gy, Bx, By, Wx, Wy)``
    (CIE xy), so that OCIO-aware readers know the gamut of the RGB."""
    spec = _lookup(encoding, "encoding")
    if spec.curve != _LINEAR:
        raise ColorEncodingError(f"encoding: chromaticities are for the linear encodings "
                                 f"({', '.join(LINEAR_ENCODINGS)}), found {encoding!r}")
    return _CHROMATICITIES[spec.colourspace]


def _colour():
    """colour-science, imported on first use (about 0.8 s) without its warning that matplotlib,
    which depthkey does not need from it, is missing."""
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message='.*"Matplotlib" related API features are not available')
        import colour
    return colour


# --------------------------------------------------------------------------------------------
# Published transfer-function constants. Each curve gets a float64 vector of 12 parameters:
# the published ones, then exp/log coefficients derived from them (exp and log are ~3x
# faster than pow / log10 / log2 / 2** in the kernels; the tests check the result against
# colour-science).
# --------------------------------------------------------------------------------------------

_LN2, _LN10 = math.log(2.0), math.log(10.0)


def _params(*values: float) -> np.ndarray:
    out = np.zeros(12, np.float64)
    out[: len(values)] = values
    out.setflags(write=False)
    return out


# IEC 61966-2-1:1999 sRGB: V = 12.92 L for L <= 0.0031308, else 1.055 L^(1/2.4) - 0.055.
# [0] linear cut, [1] code cut, [2] 12.92, [3] 0.055, [4] 2.4
_SRGB_PARAMS = _params(0.0031308, 12.92 * 0.0031308, 12.92, 0.055, 2.4)

# ARRI LogC3, SUP 3.x, "Linear Scene Exposure Factor", EI 800 (ARRI 2012, table 1):
# t = c log10(a x + b) + d for x > cut, else e x + f.
# [0..6] cut, a, b, c, d, e, f; [7] code at the cut e cut + f;
# [8], [9] decode 10^((t - d) / c) = exp([8] t + [9]); [10] encode c log10(u) = [10] ln(u)
_LOGC3_CUT, _LOGC3_A, _LOGC3_B, _LOGC3_C = 0.010591, 5.555556, 0.052272, 0.247190
_LOGC3_D, _LOGC3_E, _LOGC3_F = 0.385537, 5.367655, 0.092809
_LOGC3_PARAMS = _params(
    _LOGC3_CUT, _LOGC3_A, _LOGC3_B, _LOGC3_C, _LOGC3_D, _LOGC3_E, _LOGC3_F,
    _LOGC3_E * _LOGC3_CUT + _LOGC3_F,
    _LN10 / _LOGC3_C, -_LOGC3_D * _LN10 / _LOGC3_C, _LOGC3_C / _LN10)

# ARRI LogC4 (ARRI 2022, section 4): E' = (log2(a E + 64) - 6) / 14 b + c for E >= t,
# else (E - t) / s, with a, b, c, s, t derived from the published definitions.
# [0..4] a, b, c, s, t; [5], [6] decode 2^(14 (E' - c) / b + 6) = exp([5] E' + [6]);
# [7], [8] encode (log2(u) - 6) / 14 b + c = [7] ln(u) + [8]
_LOGC4_A = (2.0**18 - 16.0) / 117.45
_LOGC4_B = (1023.0 - 95.0) / 1023.0
_LOGC4_C = 95.0 / 1023.0
_LOGC4_S = (7.0 * _LN2 * 2.0 ** (7.0 - 14.0 * _LOGC4_C / _LOGC4_B)) / (_LOGC4_A * _LOGC4_B)
_LOGC4_T = (2.0 ** (14.0 * (-_LOGC4_C / _LOGC4_B) + 6.0) - 64.0) / _LOGC4_A
_LOGC4_PARAMS = _params(
    _LOGC4_A, _LOGC4_B, _LOGC4_C, _LOGC4_S, _LOGC4_T,
    _LN2 * 14.0 / _LOGC4_B, _LN2 * (6.0 - 14.0 * _LOGC4_C / _LOGC4_B),
    _LOGC4_B / (14.0 * _LN2), _LOGC4_C - 6.0 * _LOGC4_B / 14.0)

# ACEScct (Academy S-2016-001): A x + B for x <= X_BRK, else (log2(x) + 9.72) / 17.52.
# [0..3] X_BRK, Y_BRK, A, B; [4], [5] decode 2^(17.52 y - 9.72) = exp([4] y + [5]);
# [6], [7] encode = [6] ln(x) + [7]
_ACESCCT_PARAMS = _params(
    0.0078125, 0.155251141552511, 10.5402377416545, 0.0729055341958355,
    17.52 * _LN2, -9.72 * _LN2, 1.0 / (17.52 * _LN2), 9.72 / 17.52)

_CURVE_PARAMS = {
    _LINEAR: _params(),
    _SRGB: _SRGB_PARAMS,
    _LOGC3: _LOGC3_PARAMS,
    _LOGC4: _LOGC4_PARAMS,
    _ACESCCT: _ACESCCT_PARAMS,
}

# CIE 1976 L*a*b* (CIE 15:2004, eq. 8.3-8.8): f(t) = t^(1/3) for t > (6/29)^3, else
# t * (29/6)^2 / 3 + 4/29 (= (841/108) t + 16/116).
_LAB_EPSILON = (24.0 / 116.0) ** 3
_LAB_KAPPA = 841.0 / 108.0


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _decode_value(v, curve, p):  # pragma: no cover - compiled
    if curve == 1:  # sRGB EOTF
        if v <= p[1]:
            return v / p[2]
        return math.exp(p[4] * math.log((v + p[3]) / (1.0 + p[3])))
    if curve == 2:  # LogC3
        if v > p[7]:
            return (math.exp(p[8] * v + p[9]) - p[2]) / p[1]
        return (v - p[6]) / p[5]
    if curve == 3:  # LogC4
        if v >= 0.0:
            return (math.exp(p[5] * v + p[6]) - 64.0) / p[0]
        return v * p[3] + p[4]
    if curve == 4:  # ACEScct
        if v > p[1]:
            return math.exp(p[4] * v + p[5])
        return (v - p[3]) / p[2]
    return v


@njit(cache=True)
def _encode_value(x, curve, p):  # pragma: no cover - compiled
    # Comparisons are written so that NaN takes the linear branch and stays NaN.
    if curve == 1:  # sRGB inverse EOTF
        if x <= p[0] or x != x:
            return x * p[2]
        return (1.0 + p[3]) * math.exp(math.log(x) / p[4]) - p[3]
    if curve == 2:  # LogC3
        if x > p[0]:
            return p[10] * math.log(p[1] * x + p[2]) + p[4]
        return p[5] * x + p[6]
    if curve == 3:  # LogC4
        if x >= p[4]:
            return p[7] * math.log(p[0] * x + 64.0) + p[8]
        return (x - p[4]) / p[3]
    if curve == 4:  # ACEScct
        if x <= p[0] or x != x:
            return p[2] * x + p[3]
        return p[6] * math.log(x) + p[7]
    return x


@njit(cache=True, parallel=True)
def _decode_kernel(src, curve, p, m, use_matrix, out):  # pragma: no cover - compiled
    h, w = src.shape[0], src.shape[1]
    for i in prange(h):
        for j in range(w):
            r = _decode_value(np.float64(src[i, j, 0]), curve, p)
            g = _decode_value(np.float64(src[i, j, 1]), curve, p)
            b = _decode_value(np.float64(src[i, j, 2]), curve, p)
            if use_matrix:
                out[i, j, 0] = m[0, 0] * r + m[0, 1] * g + m[0, 2] * b
                out[i, j, 1] = m[1, 0] * r + m[1, 1] * g + m[1, 2] * b
                out[i, j, 2] = m[2, 0] * r + m[2, 1] * g + m[2, 2] * b
            else:
                out[i, j, 0] = r
                out[i, j, 1] = g
                out[i, j, 2] = b


@njit(cache=True, parallel=True)
def _encode_kernel(src, curve, p, m, use_matrix, out):  # pragma: no cover - compiled
    h, w = src.shape[0], src.shape[1]
    for i in prange(h):
        for j in range(w):
            r = np.float64(src[i, j, 0])
            g = np.float64(src[i, j, 1])
            b = np.float64(src[i, j, 2])
            if use_matrix:
                r, g, b = (m[0, 0] * r + m[0, 1] * g + m[0, 2] * b,
                           m[1, 0] * r + m[1, 1] * g + m[1, 2] * b,
                           m[2, 0] * r + m[2, 1] * g + m[2, 2] * b)
            out[i, j, 0] = _encode_value(r, curve, p)
            out[i, j, 1] = _encode_value(g, curve, p)
            out[i, j, 2] = _encode_value(b, curve, p)


@njit(cache=True)
def _lab_f(t, epsilon, kappa):  # pragma: no cover - compiled
    if t < 0.0:  # negative (non-physical) tristimulus ratios are clipped to 0; NaN passes
        t = 0.0
    if t > epsilon:
        return math.exp(math.log(t) * (1.0 / 3.0))  # cbrt; ~1.4x faster than np.cbrt here
    return kappa * t + 16.0 / 116.0


@njit(cache=True, parallel=True)
def _lab_kernel(src, m, epsilon, kappa, out):  # pragma: no cover - compiled
    # m = diag(1 / white_XYZ) @ RGB_to_XYZ: rows give X/Xn, Y/Yn, Z/Zn directly.
    h, w = src.shape[0], src.shape[1]
    for i in prange(h):
        for j in range(w):
            r = np.float64(src[i, j, 0])
            g = np.float64(src[i, j, 1])
            b = np.float64(src[i, j, 2])
            fx = _lab_f(m[0, 0] * r + m[0, 1] * g + m[0, 2] * b, epsilon, kappa)
            fy = _lab_f(m[1, 0] * r + m[1, 1] * g + m[1, 2] * b, epsilon, kappa)
            fz = _lab_f(m[2, 0] * r + m[2, 1] * g + m[2, 2] * b, epsilon, kappa)
            out[i, j, 0] = 116.0 * fy - 16.0
            out[i, j, 1] = 500.0 * (fx - fy)
            out[i, j, 2] = 200.0 * (fy - fz)


# float32 bit pattern trick for a first cube-root estimate (within ~4 % for normal floats):
# bits(t^(1/3)) ~ bits(t) / 3 + _CBRT_MAGIC
_CBRT_MAGIC = 709921077


@njit(cache=True, parallel=True)
def _lab_kernel_vec(src, m, epsilon, kappa, out):  # pragma: no cover - compiled
    """:func:`_lab_kernel` in SIMD-friendly passes over each row: the tristimulus ratios
    (float64), a bit-pattern estimate of their cube roots (float32), two Halley steps
    ``y <- y (y^3 + 2t) / (2y^3 + t)`` in float64 (cubic convergence: 4e-2 -> 1e-5 ->
    1e-15), the linear segment below ``epsilon`` by selection. No exp/log calls, so
    the loops vectorise; the result equals ``_lab_kernel``'s to ~1e-12."""
    h, w = src.shape[0], src.shape[1]
    n = 3 * w
    for i in prange(h):
        t64 = np.empty(n, dtype=np.float64)
        t32 = np.empty(n, dtype=np.float32)
        for j in range(w):
            r = np.float64(src[i, j, 0])
            g = np.float64(src[i, j, 1])
            b = np.float64(src[i, j, 2])
            for c in range(3):
                t = m[c, 0] * r + m[c, 1] * g + m[c, 2] * b
                t = 0.0 if t < 0.0 else t  # clip negative (non-physical) ratios; NaN passes
                t64[3 * j + c] = t
                t32[3 * j + c] = np.float32(t)
        bits = t32.view(np.int32)
        for k in range(n):
            bits[k] = bits[k] // 3 + _CBRT_MAGIC
        for k in range(n):
            t = t64[k]
            y = np.float64(t32[k])
            y3 = y * y * y
            y = y * (y3 + 2.0 * t) / (2.0 * y3 + t)
            y3 = y * y * y
            y = y * (y3 + 2.0 * t) / (2.0 * y3 + t)
            f = y if t > epsilon else kappa * t + 16.0 / 116.0
            t64[k] = t if t == np.inf else f
        for j in range(w):
            fx = t64[3 * j]
            fy = t64[3 * j + 1]
            fz = t64[3 * j + 2]
            out[i, j, 0] = 116.0 * fy - 16.0
            out[i, j, 1] = 500.0 * (fx - fy)
            out[i, j, 2] = 200.0 * (fy - fz)


# --------------------------------------------------------------------------------------------
# Cached colour-science matrices
# --------------------------------------------------------------------------------------------


@functools.cache
def _gamut_matrices(colourspace: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(to working space, from working space) float64 3x3 matrices; None for the identity."""
    if colourspace == _WORKING_COLOURSPACE:
        return None
    colour = _colour()  # deferred: importing colour-science takes ~0.8 s

    to_709 = np.ascontiguousarray(
        colour.matrix_RGB_to_RGB(colourspace, _WORKING_COLOURSPACE), dtype=np.float64)
    # The exact inverse rather than colour-science's reverse matrix: ARRI publishes both
    # AWG3 matrices to 6 digits, so they are inverses only to ~1e-6, which would break
    # encode -> decode round trips by ~1e-6 x the brightest channel.
    from_709 = np.ascontiguousarray(np.linalg.inv(to_709), dtype=np.float64)
    to_709.setflags(write=False)
    from_709.setflags(write=False)
    return to_709, from_709


@functools.cache
def _lab_matrix() -> np.ndarray:
    """diag(1 / XYZ_n(D65)) @ RGB_to_XYZ(Rec.709), float64."""
    colour = _colour()  # deferred: importing colour-science takes ~0.8 s

    rgb_to_xyz = colour.RGB_COLOURSPACES[_WORKING_COLOURSPACE].matrix_RGB_to_XYZ
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    white = colour.xyY_to_XYZ(colour.xy_to_xyY(d65))
    m = np.ascontiguousarray(rgb_to_xyz / white[:, None], dtype=np.float64)
    m.setflags(write=False)
    return m


_IDENTITY = np.eye(3, dtype=np.float64)

# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------

_FLOAT_DTYPES = (np.float16, np.float32, np.float64)


def _check_rgb(rgb, name: str) -> np.ndarray:
    """Validate an (H, W, 3) float array; return it as float32/float64 (float16 -> float32)."""
    arr = np.asarray(rgb)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ParameterError(
            f"{name}: expected an (H, W, 3) float array, found shape {arr.shape} "
            f"dtype {arr.dtype}")
    if arr.dtype not in _FLOAT_DTYPES:
        raise ParameterError(
            f"{name}: expected dtype float16, float32 or float64, found {arr.dtype} "
            f"(shape {arr.shape})")
    if arr.dtype == np.float16:
        arr = arr.astype(np.float32)
    return arr


def _lookup(encoding, where: str) -> _Encoding:
    key = encoding.strip().lower() if isinstance(encoding, str) else None
    spec = _ENCODINGS.get(key)
    if spec is None:
        raise ColorEncodingError(
            f"{where}: unknown colour encoding {encoding!r}; valid encodings: "
            f"{', '.join(_ENCODINGS)}")
    return spec


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def decode_to_linear(rgb, encoding: str = DEFAULT_ENCODING, *, where: str = "rgb") -> np.ndarray:
    """Decode a plate from its colour encoding to scene-linear Rec.709.

    The transfer function is decoded first (per channel), then the gamut is converted to
    ITU-R BT.709 primaries with a 3x3 matrix (colour-science ``matrix_RGB_to_RGB``, CAT02
    chromatic adaptation for the ACES spaces; the ARRI spaces are D65 like Rec.709).

    Parameters
    ----------
    rgb : (H, W, 3) ndarray of float16, float32 or float64
        Encoded plate. Not modified.
    encoding : str, optional
        One of :data:`COLOR_ENCODINGS` (case-insensitive). Default ``'linear-rec709'``.
    where : str, optional
        Where the encoding name came from (file, part, attribute), used in the error message.

    Returns
    -------
    (H, W, 3) ndarray of float32
        Scene-linear Rec.709 RGB, a new array (never a view of ``rgb``).

    Raises
    ------
    ColorEncodingError
        ``encoding`` is not one of :data:`COLOR_ENCODINGS`.
    ParameterError
        ``rgb`` is not an (H, W, 3) float16/float32/float64 array.

    Notes
    -----
    ============  =========================================================================
    **Domain**    code values as stored (LogC / ACEScct / sRGB code values nominally [0, 1];
                  linear encodings scene-linear, 0.18 = mid grey, values > 1 allowed)
    **Range**     scene-linear Rec.709, 0.18 = mid grey; unbounded (values > 1 and, after a
                  gamut conversion, small negative values are normal)
    ============  =========================================================================

    Non-finite values are not treated: they pass through the transfer function, and the gamut
    matrix spreads a NaN or inf in one channel to all three channels of that pixel. Finiteness
    is the plate reader's decision. The curves and the matrix are evaluated in float64; the
    result is rounded to float32. ``encode_from_linear(decode_to_linear(x, e), e)`` returns
    ``x`` within 1e-5 code, except in pixels that mix extreme code values (e.g. LogC4 1.0,
    ~470 linear, next to 0.0), where float32 rounding of the bright channel leaks ~1e-4 code
    into the dark one through the gamut matrix.

    References
    ----------
    .. [1] ARRI, "ALEXA Log C Curve - Usage in VFX", 2012 (LogC3, SUP 3.x, table 1).
    .. [2] ARRI, "ARRI LogC4 Logarithmic Color Space - Specification", 2022 (LogC4, AWG4).
    .. [3] IEC 61966-2-1:1999, "Default RGB colour space - sRGB".
    .. [4] Academy, "S-2016-001 ACEScct - A Quasi-Logarithmic Encoding of ACES Data", 2016.
    .. [5] ITU-R BT.709-6, "Parameter values for the HDTV standards", 2015 (primaries).
    """
    spec = _lookup(encoding, where)
    src = _check_rgb(rgb, "rgb")
    gamut = _gamut_matrices(spec.colourspace)
    if spec.curve == _LINEAR and gamut is None:
        return np.array(src, dtype=np.float32, copy=True)
    out = np.empty(src.shape, dtype=np.float32)
    m = _IDENTITY if gamut is None else gamut[0]
    _decode_kernel(src, spec.curve, _CURVE_PARAMS[spec.curve], m, gamut is not None, out)
    return out


def encode_from_linear(rgb, encoding: str = DEFAULT_ENCODING, *, where: str = "rgb") -> np.ndarray:
    """Encode scene-linear Rec.709 to a plate colour encoding (inverse of :func:`decode_to_linear`).

    The gamut is converted from Rec.709 first (3x3 matrix), then the transfer function is
    applied per channel.

    Parameters
    ----------
    rgb : (H, W, 3) ndarray of float16, float32 or float64
        Scene-linear Rec.709 RGB. Not modified.
    encoding : str, optional
        One of :data:`COLOR_ENCODINGS` (case-insensitive). Default ``'linear-rec709'``.
    where : str, optional
        Where the encoding name came from, used in the error message.

    Returns
    -------
    (H, W, 3) ndarray of float32
        Encoded values, a new array.

    Raises
    ------
    ColorEncodingError
        ``encoding`` is not one of :data:`COLOR_ENCODINGS`.
    ParameterError
        ``rgb`` is not an (H, W, 3) float16/float32/float64 array.

    Notes
    -----
    ============  ===========================================================================
    **Domain**    scene-linear Rec.709, 0.18 = mid grey, unbounded
    **Range**     code values of ``encoding`` (LogC3 / LogC4 / ACEScct / sRGB nominally [0, 1])
    ============  ===========================================================================

    Scene-linear values outside the domain of a log curve (below its linear toe) follow the
    curve's linear segment, so every finite input encodes to a finite code value.

    References
    ----------
    See :func:`decode_to_linear`.
    """
    spec = _lookup(encoding, where)
    src = _check_rgb(rgb, "rgb")
    gamut = _gamut_matrices(spec.colourspace)
    if spec.curve == _LINEAR and gamut is None:
        return np.array(src, dtype=np.float32, copy=True)
    out = np.empty(src.shape, dtype=np.float32)
    m = _IDENTITY if gamut is None else gamut[1]
    _encode_kernel(src, spec.curve, _CURVE_PARAMS[spec.curve], m, gamut is not None, out)
    return out


def rgb_to_lab(rgb_linear) -> np.ndarray:
    """Convert scene-linear Rec.709 RGB to CIE 1976 L*a*b* (D65).

    RGB is taken to CIE XYZ with colour-science's Rec.709 matrix (applied to the linear
    values), then to L*a*b* with the D65 white of the CIE 1931 2 degree observer, as
    ``colour.XYZ_to_Lab`` does.

    Parameters
    ----------
    rgb_linear : (H, W, 3) ndarray of float16, float32 or float64
        Scene-linear Rec.709 RGB (e.g. from :func:`decode_to_linear`). Not modified.

    Returns
    -------
    (H, W, 3) ndarray of float32
        L*, a*, b*.

    Raises
    ------
    ParameterError
        ``rgb_linear`` is not an (H, W, 3) float16/float32/float64 array.

    Notes
    -----
    ============  ==========================================================================
    **Domain**    scene-linear Rec.709; 1.0 = diffuse white; values above 1 allowed
    **Range**     L* 0..100 for 0..1 input (above 100 for scene-linear values above white),
                  a*, b* roughly -128..128 within the visible gamut
    ============  ==========================================================================

    Negative normalised tristimulus values X/Xn, Y/Yn, Z/Zn (non-physical; they arise from
    noise below black) are clipped to 0 before the cube-root function, so L* >= 0 always. The
    result equals ``colour.XYZ_to_Lab`` wherever X, Y, Z >= 0, which includes colours slightly
    outside Rec.709 that have negative RGB components. NaN propagates.

    References
    ----------
    .. [1] CIE 15:2004, "Colorimetry", 3rd ed., section 8.2.1, eq. 8.3-8.8 (CIE 1976 L*a*b*).
    .. [2] ITU-R BT.709-6, 2015 (primaries and D65 white for the RGB -> XYZ matrix).
    """
    src = _check_rgb(rgb_linear, "rgb_linear")
    out = np.empty(src.shape, dtype=np.float32)
    _lab_kernel_vec(src, _lab_matrix(), _LAB_EPSILON, _LAB_KAPPA, out)
    return out


def to_lab(rgb, encoding: str = DEFAULT_ENCODING, *, where: str = "rgb") -> np.ndarray:
    """Encoded plate -> CIE L*a*b*: :func:`decode_to_linear` then :func:`rgb_to_lab`.

    Parameters
    ----------
    rgb : (H, W, 3) ndarray of float16, float32 or float64
        Encoded plate. Not modified.
    encoding : str, optional
        One of :data:`COLOR_ENCODINGS`. Default ``'linear-rec709'``.
    where : str, optional
        Where the encoding name came from, used in the error message.

    Returns
    -------
    (H, W, 3) ndarray of float32
        L*, a*, b* (see :func:`rgb_to_lab` for the Range).

    Raises
    ------
    ColorEncodingError, ParameterError
        As :func:`decode_to_linear`.
    """
    return rgb_to_lab(decode_to_linear(rgb, encoding, where=where))
