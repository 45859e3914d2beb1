"""Continuous-wave Time-of-Flight capture simulator.

A monocular RGBD cine camera records RGB (e.g. 1920x1080) and, through the same lens, ToF
depth at a much lower resolution (e.g. 160x90). Each ToF pixel integrates the modulated
light returned by its whole footprint in the scene; where the footprint straddles a depth
edge, the returns of the foreground and the background add as phasors and the sensor
reports a depth somewhere in between (a *flying pixel*). :func:`simulate_tof` turns a
high-resolution metric depth map (and its RGB, for an IR albedo proxy) into what such a
sensor records, together with the exact :class:`~depthkey.calib.Calibration` that maps the
simulated ToF raster onto the RGB raster, so that benchmarks get realistic inputs with
ground truth. :func:`write_sim_plate` stores the result as a plate with its ground truth.

Model (per ToF pixel ``t`` with footprint ``F(t)``, the set of RGB pixels whose centres
fall into ToF pixel ``t``; ``N(t) = |F(t)|``)::

    a_p   = albedo_p / r_p**2                      return amplitude of RGB pixel p
    phi_p = 4 * pi * f * r_p / c                   phase of its return (r_p = radial range)
    S_t   = (1 / N(t)) * sum_{p in F(t)} a_p * exp(i * phi_p)     mixed phasor
    I_t   = (1 / N(t)) * sum_{p in F(t)} a_p                      mean intensity
    S~_t  = S_t + n_t,   n_t ~ CN(0, 2 * (k * sqrt(I_t))**2),  k = noise * 4 * pi * f / c
    range = (angle(S~_t) mod 2*pi) * c / (4 * pi * f)             (wraps at c / (2 f))

RGB pixels without a surface (NaN / <= 0 depth) return nothing (``a_p = 0``) but still count
in ``N(t)``, so a half-empty footprint measures the surface it sees at half the amplitude.
Amplitudes are in units of the *reference return*: a fully covered ToF pixel looking at a
fronto-parallel surface of albedo 1 at 1 m has ``amplitude == intensity == 1``. The noise is
shot noise (per-component std proportional to ``sqrt(I_t)``), scaled so that the reference
surface has a depth noise std of exactly ``noise`` metres; for a flat surface of albedo
``rho`` at range ``r`` the std is therefore ``noise * r / sqrt(rho)``.

Not simulated: two-lens (side-by-side) rigs and their occlusions, multipath / subsurface
scattering, ambient light and read noise (the noise is pure shot noise of the signal, so a
zero-intensity pixel is noise-free and reads NaN), lens blur / point-spread functions,
multi-frequency phase unwrapping, temporal effects (motion blur, tap mismatch) and depth
quantisation.

References
----------
.. [1] R. Lange and P. Seitz, "Solid-state time-of-flight range camera", IEEE Journal of
   Quantum Electronics 37(3), 390-397, 2001 (phase-to-distance relation and the shot-noise
   limited range resolution, std proportional to sqrt(B) / A).
.. [2] M. Hansard, S. Lee, O. Choi and R. Horaud, "Time-of-Flight Cameras: Principles,
   Methods and Applications", Springer Briefs in Computer Science, 2012 (ch. 1: the
   continuous-wave measurement principle and mixed / flying pixels as phasor sums).
.. [3] D. C. Brown, "Decentering distortion of lenses", Photogrammetric Engineering 32(3),
   444-462, 1966 (the k1 k2 p1 p2 k3 model, in OpenCV's order and normalisation).
.. [4] T. Hach, J. Steurer and S. Knob, "High-Fidelity Time-of-Flight Edge Sampling Using
   Superpixels", 2016 (the monocular 160x90 ToF / 1920x1080 RGB rig and its flying pixels,
   which motivate the defaults).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .calib import Calibration
from .errors import ParameterError

__all__ = [
    "SPEED_OF_LIGHT",
    "ToFCapture",
    "simulate_tof",
    "write_sim_plate",
    "tof_centres_in_rgb",
]

SPEED_OF_LIGHT = 299_792_458.0  # m/s

#: Horizontal field of view (degrees) of the default ToF pinhole used with ``distortion``
#: when neither ``tof_intrinsics`` nor ``rgb_intrinsics`` is given (a normal cine lens).
DEFAULT_TOF_HFOV_DEG = 50.0

#: Depth-noise std (metres) at which :attr:`ToFCapture.confidence` reaches 0.
DEFAULT_NOISE_CAP = 0.25

# Rec.709 luminance weights (scene-linear).
_LUMA = np.array([0.2126, 0.7152, 0.0722])


@dataclass(frozen=True, eq=False)
class ToFCapture:
    """What the simulated ToF sensor records for one frame.

    All arrays are ``(h, w)`` float32 on the ToF raster (``tof_size == (w, h)``).

    Attributes
    ----------
    depth : (h, w) float32
        Measured depth in metres: planar Z along the ToF pixel's ray when the simulation was
        given ``rgb_intrinsics``, radial range otherwise. Wrapped into
        ``[0, unambiguous_range)``. NaN where the amplitude is below ``min_amplitude`` or
        nothing returned.
    amplitude : (h, w) float32
        Magnitude of the (noisy) mixed phasor, in units of the reference return (albedo 1 at
        1 m, fully covered = 1.0). Flying pixels have a lower amplitude than intensity because
        their phasors partly cancel.
    confidence : (h, w) float32 in [0, 1]
        ``coherence * clip(1 - sigma_est / noise_cap, 0, 1)``, computed from what a sensor can
        measure: ``coherence = clip(amplitude / intensity, 0, 1)`` (1 on a single surface,
        lower on mixed / flying pixels) and ``sigma_est`` the shot-noise depth std predicted
        from the measured amplitude and intensity. 0 where ``depth`` is NaN.
    calib : Calibration
        The exact ToF -> RGB mapping the simulation used.
    modulation_hz : float
        Modulation frequency in Hz.
    sigma : (h, w) float32
        Expected depth-noise std in metres (from the noise-free phasor; ground truth for
        benchmarks). ``inf`` where the noise-free amplitude is 0; 0 everywhere if ``noise == 0``.
    intensity : (h, w) float32
        Mean received intensity over the footprint (the DC / "grey" image), same units as
        ``amplitude``.
    coverage : (h, w) float32
        Number of RGB pixels in the footprint divided by the nominal number
        ``(W * H) / (w * h)``; < 1 where the ToF pixel sees beyond the RGB raster (sensor
        offset, distortion), 0 where it sees nothing of it (those pixels read NaN).
    noise : float
        The ``noise`` parameter (depth std at the reference, metres).
    min_amplitude : float
        The validity threshold that was applied to ``amplitude``.
    """

    depth: np.ndarray
    amplitude: np.ndarray
    confidence: np.ndarray
    calib: Calibration
    modulation_hz: float
    sigma: np.ndarray
    intensity: np.ndarray
    coverage: np.ndarray
    noise: float
    min_amplitude: float

    @property
    def valid(self) -> np.ndarray:
        """``(h, w)`` bool, True where ``depth`` is a measurement."""
        return np.isfinite(self.depth)

    @property
    def tof_size(self) -> tuple[int, int]:
        """``(width, height)`` of the ToF raster."""
        return int(self.depth.shape[1]), int(self.depth.shape[0])

    @property
    def unambiguous_range(self) -> float:
        """``c / (2 f)`` in metres: measured ranges wrap at this distance."""
        return SPEED_OF_LIGHT / (2.0 * self.modulation_hz)


# ---------------------------------------------------------------------------- validation
def _err(msg: str) -> ParameterError:
    return ParameterError(msg)


def _finite_float(value: Any, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise _err(f"{name} must be a number, found {value!r}") from None
    if not math.isfinite(out):
        raise _err(f"{name} must be finite, found {value!r}")
    return out


def _float_vector(value: Any, n: int, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _err(f"{name} must be {n} numbers, found {value!r}") from None
    if arr.shape != (n,):
        raise _err(f"{name} must have shape ({n},), found shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise _err(f"{name} must be finite, found {arr.tolist()}")
    return arr


def _intrinsics(value: Any, name: str) -> np.ndarray:
    try:
        k = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _err(f"{name} must be a 3x3 matrix of numbers, found {value!r}") from None
    if k.shape != (3, 3):
        raise _err(f"{name} must have shape (3, 3), found shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise _err(f"{name} must be finite")
    if k[0, 0] <= 0 or k[1, 1] <= 0 or abs(np.linalg.det(k)) < 1e-12:
        raise _err(f"{name} must have positive focal lengths and be invertible, found fx={k[0, 0]:g} fy={k[1, 1]:g}")
    if not np.allclose(k[2], [0.0, 0.0, 1.0]):
        raise _err(f"{name} last row must be 0 0 1, found {k[2].tolist()}")
    return k


def _tof_size(value: Any, rgb_w: int, rgb_h: int) -> tuple[int, int]:
    try:
        w, h = value
        wi, hi = int(w), int(h)
    except (TypeError, ValueError):
        raise _err(f"tof_size must be (width, height) integers, found {value!r}") from None
    if wi != w or hi != h:
        raise _err(f"tof_size must be integers, found {value!r}")
    if wi <= 0 or hi <= 0:
        raise _err(f"tof_size must be positive, found {value!r}")
    if wi > rgb_w or hi > rgb_h:
        raise _err(f"tof_size {wi}x{hi} must not exceed the RGB raster {rgb_w}x{rgb_h}")
    return wi, hi


# ---------------------------------------------------------------------------- geometry
def _distort_normalized(x: np.ndarray, y: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brown-Conrady forward model (OpenCV order k1 k2 p1 p2 k3) on normalized coordinates [3]."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xy2 = 2.0 * x * y
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2
    return xd, yd


def _undistort_normalized(xd: np.ndarray, yd: np.ndarray, dist: np.ndarray, *, iterations: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Invert :func:`_distort_normalized` by fixed-point iteration (as OpenCV's undistortPoints)."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    x = np.array(xd, dtype=np.float64)
    y = np.array(yd, dtype=np.float64)
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        x_new = (xd - dx) / radial
        y_new = (yd - dy) / radial
        done = max(float(np.max(np.abs(x_new - x), initial=0.0)), float(np.max(np.abs(y_new - y), initial=0.0))) < 1e-14
        x, y = x_new, y_new
        if done:
            break
    return x, y


def tof_centres_in_rgb(calib: Calibration, tof_size: tuple[int, int], rgb_size: tuple[int, int]) -> np.ndarray:
    """Map the ToF pixel centres to continuous RGB pixel coordinates.

    Parameters
    ----------
    calib : Calibration
        ``coaxial`` or ``homography`` model (ToF lens distortion, if present, is removed first,
        by fixed-point iteration).
    tof_size, rgb_size : (width, height)

    Returns
    -------
    (h, w, 2) float64
        ``[..., 0]`` = x, ``[..., 1]`` = y in RGB pixels, centres at +0.5.
    """
    w, h = tof_size
    xs, ys = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    if calib.model == "homography" and calib.tof_distortion is not None:
        k = calib.tof_intrinsics
        xn = (xs - k[0, 2]) / k[0, 0]
        yn = (ys - k[1, 2]) / k[1, 1]
        xu, yu = _undistort_normalized(xn, yn, calib.tof_distortion)
        xs = xu * k[0, 0] + k[0, 2]
        ys = yu * k[1, 1] + k[1, 2]
    hom = calib.tof_to_rgb_homography(tof_size, rgb_size)
    den = hom[2, 0] * xs + hom[2, 1] * ys + hom[2, 2]
    xr = (hom[0, 0] * xs + hom[0, 1] * ys + hom[0, 2]) / den
    yr = (hom[1, 0] * xs + hom[1, 1] * ys + hom[1, 2]) / den
    return np.stack([xr, yr], axis=-1)


def _footprint_index(rgb_w: int, rgb_h: int, w: int, h: int, hom: np.ndarray,
                     tof_k: np.ndarray | None, dist: np.ndarray | None) -> np.ndarray:
    """Flat ToF pixel index of every RGB pixel (``w * h`` = outside the ToF raster).

    RGB pixel centre -> inverse homography -> undistorted ToF px -> Brown-Conrady distortion
    (normalized with ``tof_k``) -> distorted ToF px -> floor.
    """
    sx, sy = hom[0, 0], hom[1, 1]
    ox, oy = hom[0, 2], hom[1, 2]
    xu = ((np.arange(rgb_w, dtype=np.float64) + 0.5) - ox) / sx  # (W,)
    yu = ((np.arange(rgb_h, dtype=np.float64) + 0.5) - oy) / sy  # (H,)
    outside = w * h
    if dist is None:
        ix = np.floor(xu).astype(np.int64)
        iy = np.floor(yu).astype(np.int64)
        okx = (ix >= 0) & (ix < w)
        oky = (iy >= 0) & (iy < h)
        idx = iy[:, None] * w + ix[None, :]
        ok = oky[:, None] & okx[None, :]
        if not ok.all():
            idx = np.where(ok, idx, outside)
        return idx.ravel()
    fx, fy, cx, cy = tof_k[0, 0], tof_k[1, 1], tof_k[0, 2], tof_k[1, 2]
    xn = ((xu - cx) / fx)[None, :]
    yn = ((yu - cy) / fy)[:, None]
    xd, yd = _distort_normalized(xn, yn, dist)
    px = np.floor(xd * fx + cx)
    py = np.floor(yd * fy + cy)
    ok = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    idx = np.where(ok, py * w + px, outside).astype(np.int64)
    return idx.ravel()


# ---------------------------------------------------------------------------- simulator
def simulate_tof(
    depth: np.ndarray,
    rgb: np.ndarray | None = None,
    *,
    tof_size: tuple[int, int] = (160, 90),
    albedo: np.ndarray | None = None,
    modulation_hz: float = 20e6,
    noise: float = 0.01,
    min_amplitude: float = 5e-3,
    distortion: Any = None,
    offset: tuple[float, float] = (0.0, 0.0),
    rgb_intrinsics: np.ndarray | None = None,
    tof_intrinsics: np.ndarray | None = None,
    noise_cap: float = DEFAULT_NOISE_CAP,
    seed: int | np.random.Generator | None = 0,
) -> ToFCapture:
    """Simulate a continuous-wave ToF capture of a scene given at the RGB raster.

    Every RGB pixel is assigned to the ToF pixel that contains its centre (through the
    inverse of the returned calibration), and each ToF pixel sums the complex returns of its
    footprint with :func:`numpy.bincount`; see the module docstring for the equations.

    Parameters
    ----------
    depth : (H, W) array_like, float, metres
        Ground-truth depth at the RGB raster: planar Z if ``rgb_intrinsics`` is given, radial
        range otherwise. NaN, inf or <= 0 means no surface (no return).
    rgb : (H, W, 3) array_like, float, scene-linear Rec.709, optional
        Used only for the IR albedo proxy when ``albedo`` is None:
        ``albedo = 0.15 + 0.85 * clip(Y, 0, 1)`` with Y the Rec.709 luminance (non-finite
        values count as 0), so that black surfaces still return 15 %.
        Without ``rgb`` and ``albedo`` the albedo is 1 everywhere.
    tof_size : (int, int)
        ``(width, height)`` of the ToF raster; at most the RGB raster.
    albedo : (H, W) array_like, float >= 0, optional
        IR reflectance at the RGB raster (1 = the reference surface); overrides the proxy.
    modulation_hz : float
        Modulation frequency f in Hz (> 0); the unambiguous range is ``c / (2 f)``
        (7.49 m at the default 20 MHz).
    noise : float
        Depth-noise std in metres of a fully covered flat surface of albedo 1 at 1 m (>= 0).
        Shot noise: the std scales as ``range / sqrt(albedo)``. 0 disables the noise.
    min_amplitude : float
        Pixels whose measured amplitude is below this (reference units: albedo 1 at 1 m = 1)
        are NaN. The default 5e-3 (0.5 % of the reference) keeps a white surface up to ~14 m
        and the darkest proxy albedo (0.15) up to ~5.5 m, where its noise std is ~14 noise.
    distortion : (5,) array_like, optional
        Brown-Conrady ``k1 k2 p1 p2 k3`` of the ToF lens path (OpenCV order, normalized
        coordinates of ``tof_intrinsics``). None or all zeros = no distortion.
    offset : (float, float)
        ``(dx, dy)`` sensor offset in ToF pixels: ToF pixel centre ``(j + 0.5, i + 0.5)``
        sits at RGB ``((j + 0.5 + dx) * W / w, (i + 0.5 + dy) * H / h)`` (before distortion).
    rgb_intrinsics : (3, 3) array_like, optional
        RGB camera matrix (pixels, centres at +0.5). If given, ``depth`` is planar Z; it is
        converted to range along each RGB pixel's ray, and the measured range back to planar
        Z along the ray of the ToF pixel's centre. If None, depth is treated as range.
    tof_intrinsics : (3, 3) array_like, optional
        Pinhole of the (undistorted) ToF raster, used to normalize coordinates for
        ``distortion``. Default: centred on the ToF raster, focal lengths from
        ``rgb_intrinsics`` scaled by ``w / W`` and ``h / H`` if given, else from a
        50 degree horizontal field of view (square pixels in RGB space).
    noise_cap : float
        Depth-noise std in metres at which ``confidence`` reaches 0 (> 0), default 0.25 m.
    seed : int, Generator or None
        Seed of the local ``numpy.random.default_rng`` that draws the noise.

    Returns
    -------
    ToFCapture
        ``depth``, ``amplitude``, ``confidence``, ``sigma``, ``intensity``, ``coverage``
        (all ``(h, w)`` float32) and the exact ``calib``: model ``'coaxial'`` when there is
        no offset and no distortion and ``W % w == 0 and H % h == 0``, otherwise
        ``'homography'`` (scale + offset matrix, ToF px -> RGB px) with ``tof_intrinsics`` and
        ``tof_distortion`` when distorted.

    Raises
    ------
    ParameterError
        Wrong shapes or types, an ``rgb`` / ``albedo`` raster that does not match ``depth``,
        a ``tof_size`` that is non-positive or larger than the RGB raster,
        ``modulation_hz <= 0``, ``noise < 0``, ``min_amplitude < 0``, ``noise_cap <= 0``,
        negative or non-finite albedo, or a depth map without any surface.

    Notes
    -----
    Two-lens (side-by-side) rigs are not simulated: the ToF pixel sees exactly the RGB
    pixels of its footprint, without parallax or occlusion. A ToF pixel that sees partly
    beyond the RGB raster measures the part it sees (``coverage`` < 1).

    References
    ----------
    See the module docstring: Lange & Seitz 2001 [1] (phase / distance, shot-noise range
    resolution), Hansard et al. 2012 [2] (mixed pixels), Brown 1966 [3] (distortion).

    Examples
    --------
    >>> z = np.full((90, 160), 2.0, np.float32)
    >>> cap = simulate_tof(z, tof_size=(16, 9), noise=0.0)
    >>> float(cap.depth[4, 8]), cap.calib.model
    (2.0, 'coaxial')
    """
    # --- data
    try:
        z = np.asarray(depth, dtype=np.float64)
    except (TypeError, ValueError):
        raise _err(f"depth must be a float array, found {type(depth).__name__}") from None
    if z.ndim != 2:
        raise _err(f"depth must have shape (H, W), found shape {z.shape}")
    rgb_h, rgb_w = z.shape
    if rgb_h == 0 or rgb_w == 0:
        raise _err(f"depth must not be empty, found shape {z.shape}")
    w, h = _tof_size(tof_size, rgb_w, rgb_h)

    f = _finite_float(modulation_hz, "modulation_hz")
    if f <= 0:
        raise _err(f"modulation_hz must be > 0, found {modulation_hz!r}")
    noise = _finite_float(noise, "noise")
    if noise < 0:
        raise _err(f"noise must be >= 0 metres, found {noise!r}")
    min_amplitude = _finite_float(min_amplitude, "min_amplitude")
    if min_amplitude < 0:
        raise _err(f"min_amplitude must be >= 0, found {min_amplitude!r}")
    noise_cap = _finite_float(noise_cap, "noise_cap")
    if noise_cap <= 0:
        raise _err(f"noise_cap must be > 0 metres, found {noise_cap!r}")
    off = _float_vector(offset, 2, "offset")
    dist = None if distortion is None else _float_vector(distortion, 5, "distortion")
    if dist is not None and not np.any(dist):
        dist = None
    k_rgb = None if rgb_intrinsics is None else _intrinsics(rgb_intrinsics, "rgb_intrinsics")
    k_tof_user = None if tof_intrinsics is None else _intrinsics(tof_intrinsics, "tof_intrinsics")

    if albedo is not None:
        try:
            alb = np.asarray(albedo, dtype=np.float64)
        except (TypeError, ValueError):
            raise _err(f"albedo must be a float array, found {type(albedo).__name__}") from None
        if alb.shape != z.shape:
            raise _err(f"albedo must have the depth raster shape {z.shape}, found shape {alb.shape}")
        if not np.all(np.isfinite(alb)) or np.any(alb < 0):
            raise _err("albedo must be finite and >= 0")
    elif rgb is not None:
        try:
            img = np.asarray(rgb, dtype=np.float64)
        except (TypeError, ValueError):
            raise _err(f"rgb must be a float array, found {type(rgb).__name__}") from None
        if img.ndim != 3 or img.shape[2] != 3:
            raise _err(f"rgb must have shape (H, W, 3), found shape {img.shape}")
        if img.shape[:2] != z.shape:
            raise _err(f"rgb raster {img.shape[1]}x{img.shape[0]} does not match depth raster {rgb_w}x{rgb_h}")
        lum = np.nan_to_num(img @ _LUMA, nan=0.0, posinf=1.0, neginf=0.0)
        alb = 0.15 + 0.85 * np.clip(lum, 0.0, 1.0)
    else:
        alb = None
    if rgb is not None and albedo is not None:
        shape = np.shape(rgb)
        if len(shape) != 3 or shape[2] != 3:
            raise _err(f"rgb must have shape (H, W, 3), found shape {shape}")
        if tuple(shape[:2]) != z.shape:
            raise _err(f"rgb raster {shape[1]}x{shape[0]} does not match depth raster {rgb_w}x{rgb_h}")

    surface = np.isfinite(z) & (z > 0)
    if not surface.any():
        raise _err("depth has no valid surface (all NaN, inf or <= 0)")

    # --- calibration (the exact mapping used below)
    sx, sy = rgb_w / w, rgb_h / h
    hom = np.array([[sx, 0.0, sx * off[0]], [0.0, sy, sy * off[1]], [0.0, 0.0, 1.0]])
    k_tof = None
    if dist is not None:
        if k_tof_user is not None:
            k_tof = k_tof_user
        else:
            if k_rgb is not None:
                fx, fy = k_rgb[0, 0] / sx, k_rgb[1, 1] / sy
            else:
                fx = (w / 2.0) / math.tan(math.radians(DEFAULT_TOF_HFOV_DEG) / 2.0)
                fy = fx * sx / sy  # square pixels in RGB space
            k_tof = np.array([[fx, 0.0, w / 2.0], [0.0, fy, h / 2.0], [0.0, 0.0, 1.0]])
        calib = Calibration(model="homography", homography=hom, tof_intrinsics=k_tof,
                            tof_distortion=dist.copy(), source="sim")
    elif np.any(off) or rgb_w % w or rgb_h % h:
        calib = Calibration(model="homography", homography=hom, source="sim")
    else:
        calib = Calibration(model="coaxial", source="sim")
    calib.validate("simulate_tof")

    # --- per RGB pixel: range, return amplitude, phasor
    if k_rgb is not None:
        kinv = np.linalg.inv(k_rgb)
        u = np.arange(rgb_w, dtype=np.float64) + 0.5
        v = np.arange(rgb_h, dtype=np.float64) + 0.5
        dx = kinv[0, 0] * u[None, :] + kinv[0, 1] * v[:, None] + kinv[0, 2]
        dy = kinv[1, 1] * v[:, None] + kinv[1, 0] * u[None, :] + kinv[1, 2]
        dz = kinv[2, 0] * u[None, :] + kinv[2, 1] * v[:, None] + kinv[2, 2]
        ray = np.sqrt(dx * dx + dy * dy + dz * dz) / dz  # range per unit planar Z
        r = np.where(surface, z, 0.0) * ray
    else:
        r = np.where(surface, z, 0.0)
    r_safe = np.where(surface, r, 1.0)
    a = np.where(surface, 1.0 if alb is None else alb, 0.0) / (r_safe * r_safe)
    wave = 4.0 * math.pi * f / SPEED_OF_LIGHT  # phase per metre of range
    phi = wave * r

    # --- accumulate footprints
    idx = _footprint_index(rgb_w, rgb_h, w, h, hom, k_tof, dist)
    n_bins = w * h + 1
    count = np.bincount(idx, minlength=n_bins)[: w * h].astype(np.float64)
    a_flat = a.ravel()
    phi_flat = phi.ravel()
    s_re = np.bincount(idx, weights=a_flat * np.cos(phi_flat), minlength=n_bins)[: w * h]
    s_im = np.bincount(idx, weights=a_flat * np.sin(phi_flat), minlength=n_bins)[: w * h]
    s_int = np.bincount(idx, weights=a_flat, minlength=n_bins)[: w * h]
    seen = count > 0
    norm = np.where(seen, 1.0 / np.maximum(count, 1.0), 0.0)
    s_re *= norm
    s_im *= norm
    intensity = s_int * norm
    amp_true = np.hypot(s_re, s_im)

    # --- shot noise: per-component std k * sqrt(I), k = noise * wave (reference: I = |S| = 1)
    rng = np.random.default_rng(seed)
    k_noise = noise * wave
    if k_noise > 0:
        std = k_noise * np.sqrt(intensity)
        n = rng.standard_normal((2, w * h))
        m_re = s_re + std * n[0]
        m_im = s_im + std * n[1]
    else:
        m_re, m_im = s_re, s_im
    amp = np.hypot(m_re, m_im)

    valid = seen & (intensity > 0) & (amp > 0) & (amp >= min_amplitude)
    phase = np.mod(np.arctan2(m_im, m_re), 2.0 * math.pi)
    rng_m = phase / wave
    rng_m = np.where(rng_m >= SPEED_OF_LIGHT / (2.0 * f), 0.0, rng_m)  # mod may round up to 2*pi
    if k_rgb is not None:
        centres = tof_centres_in_rgb(calib, (w, h), (rgb_w, rgb_h)).reshape(-1, 2)
        kinv = np.linalg.inv(k_rgb)
        d = np.column_stack([centres, np.ones(len(centres))]) @ kinv.T
        depth_out = rng_m * d[:, 2] / np.linalg.norm(d, axis=1)
    else:
        depth_out = rng_m
    depth_out = np.where(valid, depth_out, np.nan)

    # --- noise statistics and confidence
    with np.errstate(divide="ignore", invalid="ignore"):
        if k_noise > 0:
            sigma = np.where(amp_true > 0, k_noise * np.sqrt(intensity) / amp_true / wave, np.inf)
            sigma_est = np.where(amp > 0, k_noise * np.sqrt(intensity) / amp / wave, np.inf)
        else:
            sigma = np.zeros(w * h)
            sigma_est = np.zeros(w * h)
        coherence = np.clip(np.where(intensity > 0, amp / intensity, 0.0), 0.0, 1.0)
    confidence = coherence * np.clip(1.0 - sigma_est / noise_cap, 0.0, 1.0)
    confidence = np.where(valid, confidence, 0.0)
    nominal = (rgb_w * rgb_h) / (w * h)

    def img(x: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.reshape(x, (h, w)), dtype=np.float32)

    return ToFCapture(
        depth=img(depth_out),
        amplitude=img(amp),
        confidence=img(confidence),
        calib=calib,
        modulation_hz=f,
        sigma=img(sigma),
        intensity=img(intensity),
        coverage=img(count / nominal),
        noise=noise,
        min_amplitude=min_amplitude,
    )


# ---------------------------------------------------------------------------- plate output
def write_sim_plate(
    path: str | os.PathLike,
    rgb: np.ndarray,
    depth_gt: np.ndarray,
    capture: ToFCapture,
    *,
    masks: Mapping[str, np.ndarray] | None = None,
    color_encoding: str = "linear-rec709",
    frame: int | None = None,
    **kwargs: Any,
) -> str:
    """Write a simulated capture as a plate, with its ground truth.

    Parameters
    ----------
    path : str or os.PathLike
        Output plate (multi-part EXR).
    rgb : (H, W, 3) float32, scene-linear
        The RGB the capture was simulated from.
    depth_gt : (H, W) float, metres
        Ground-truth depth at the RGB raster, stored as channel ``Z`` of the ``groundtruth`` part.
    capture : ToFCapture
        Output of :func:`simulate_tof`: its depth, confidence, amplitude and calibration are
        stored in the plate's ToF parts.
    masks : mapping str -> (H, W) array, optional
        Ground-truth mattes, stored as ``mask.<name>`` channels of the ``groundtruth`` part.
    color_encoding : str
        Encoding of ``rgb`` (default ``'linear-rec709'``).
    frame : int, optional
        Frame number recorded in the plate.
    **kwargs
        Passed on to :func:`depthkey.plate.write_plate`.

    Returns
    -------
    str
        The absolute path written (from :func:`depthkey.plate.write_plate`).

    Raises
    ------
    ParameterError
        If ``capture`` is not a :class:`ToFCapture` or ``depth_gt`` / a mask does not have the
        RGB raster shape; plus whatever ``write_plate`` raises.
    """
    if not isinstance(capture, ToFCapture):
        raise _err(f"capture must be a ToFCapture, found {type(capture).__name__}")
    rgb_shape = np.shape(rgb)
    if len(rgb_shape) != 3 or rgb_shape[2] != 3:
        raise _err(f"rgb must have shape (H, W, 3), found shape {rgb_shape}")
    raster = tuple(rgb_shape[:2])
    if np.shape(depth_gt) != raster:
        raise _err(f"depth_gt must have the RGB raster shape {raster}, found shape {np.shape(depth_gt)}")
    masks = {} if masks is None else dict(masks)
    for name, m in masks.items():
        if not isinstance(name, str) or not name:
            raise _err(f"masks keys must be non-empty strings, found {name!r}")
        if np.shape(m) != raster:
            raise _err(f"masks[{name!r}] must have the RGB raster shape {raster}, found shape {np.shape(m)}")
    ground_truth = {"Z": depth_gt, **{f"mask.{name}": m for name, m in masks.items()}}
    from .plate import write_plate  # deferred: plate I/O pulls in OpenImageIO

    return write_plate(
        path,
        rgb,
        capture.depth,
        calib=capture.calib,
        confidence=capture.confidence,
        amplitude=capture.amplitude,
        color_encoding=color_encoding,
        frame=frame,
        ground_truth=ground_truth,
        **kwargs,
    )
