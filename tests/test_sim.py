"""Tests of depthkey.sim (continuous-wave ToF capture simulator), with known answers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from depthkey.calib import Calibration, to_opencv_intrinsics
from depthkey.errors import ParameterError
from depthkey.sim import SPEED_OF_LIGHT, ToFCapture, simulate_tof, tof_centres_in_rgb, write_sim_plate

F = 20e6
WAVE = 4 * math.pi * F / SPEED_OF_LIGHT  # radians per metre of range


def mixed_depth(shares, depths, albedos=None):
    """Known answer: depth of the phasor mean of surfaces with the given footprint shares."""
    albedos = np.ones(len(depths)) if albedos is None else np.asarray(albedos, float)
    s = sum(w * a / d**2 * np.exp(1j * WAVE * d) for w, d, a in zip(shares, depths, albedos))
    return (np.angle(s) % (2 * math.pi)) / WAVE


# ---------------------------------------------------------------------------- flying pixels
def two_planes(k_per_row, scale=12, cols=8):
    """Near plane (1 m) left of RGB column 3*scale + k, far plane (3 m) right of it, per ToF row."""
    h = len(k_per_row)
    z = np.full((h * scale, cols * scale), 3.0, np.float32)
    for i, k in enumerate(k_per_row):
        z[i * scale:(i + 1) * scale, : 3 * scale + k] = 1.0
    return z


def test_edge_between_two_planes_gives_flying_pixels():
    ks = list(range(0, 13))  # near share k/12 of ToF column 3, from 0 to 1
    z = two_planes(ks)
    cap = simulate_tof(z, tof_size=(8, len(ks)), noise=0.0)
    assert cap.calib.model == "coaxial"
    d = cap.depth
    # pure pixels read their plane
    np.testing.assert_allclose(d[:, :3], 1.0, atol=1e-4)
    np.testing.assert_allclose(d[:, 4:], 3.0, atol=1e-4)
    col = d[:, 3].astype(np.float64)
    assert abs(col[0] - 3.0) < 1e-4 and abs(col[-1] - 1.0) < 1e-4
    mixed = col[1:-1]
    # flying pixels: strictly between the planes, moving toward the near plane with its share
    assert np.all((mixed > 1.0 + 1e-3) & (mixed < 3.0 - 1e-3))
    assert np.all(np.diff(col) < 0)
    # the known phasor-sum answer
    expected = [mixed_depth([k / 12, 1 - k / 12], [1.0, 3.0]) for k in ks]
    np.testing.assert_allclose(col, expected, atol=1e-4)
    # the near plane dominates (1/r^2): a half-half pixel reads well below the midpoint 2 m
    assert col[6] < 1.5
    # flying pixels lose coherence: amplitude < intensity and confidence < 1
    assert np.all(cap.amplitude[1:-1, 3] < cap.intensity[1:-1, 3] - 1e-6)
    assert np.all(cap.confidence[1:-1, 3] < 1.0 - 1e-4)
    np.testing.assert_allclose(cap.confidence[:, :3], 1.0, atol=1e-6)


def test_reference_amplitude_and_albedo_proxy():
    z = np.full((24, 48), 2.0, np.float32)
    rgb = np.zeros((24, 48, 3), np.float32)
    rgb[:, 24:] = 1.0  # white right half, black left half
    cap = simulate_tof(z, rgb, tof_size=(4, 2), noise=0.0)
    np.testing.assert_allclose(cap.amplitude[:, :2], 0.15 / 4, rtol=1e-5)  # proxy floor 0.15
    np.testing.assert_allclose(cap.amplitude[:, 2:], 1.0 / 4, rtol=1e-5)
    np.testing.assert_allclose(cap.coverage, 1.0)
    one = simulate_tof(np.ones((24, 48)), tof_size=(4, 2), noise=0.0)
    np.testing.assert_allclose(one.amplitude, 1.0, rtol=1e-6)  # the reference return


def test_phase_wraps_at_unambiguous_range():
    z = np.full((12, 24), 8.0)
    cap = simulate_tof(z, tof_size=(2, 1), noise=0.0)
    assert cap.unambiguous_range == pytest.approx(SPEED_OF_LIGHT / (2 * F))
    np.testing.assert_allclose(cap.depth, 8.0 - cap.unambiguous_range, atol=1e-4)


# ---------------------------------------------------------------------------- noise
@pytest.mark.parametrize("distance, albedo", [(1.0, 1.0), (2.0, 0.25), (1.0, 0.25)])
def test_noise_std_scales_with_distance_and_albedo(distance, albedo):
    noise = 0.01
    expected = noise * distance / math.sqrt(albedo)
    z = np.full((180, 240), distance, np.float32)
    cap = simulate_tof(z, tof_size=(80, 60), albedo=np.full(z.shape, albedo), noise=noise, seed=3)
    err = cap.depth.astype(np.float64) - distance
    assert np.all(np.isfinite(err))
    assert abs(err.std() / expected - 1) < 0.05  # 4800 samples: ~1 % standard error
    assert abs(err.mean()) < 4 * expected / math.sqrt(err.size)
    assert np.abs(err).max() < 4.5 * expected
    np.testing.assert_allclose(cap.sigma, expected, rtol=1e-5)
    assert np.all((cap.confidence > 0) & (cap.confidence <= 1))


def test_seed_determinism():
    z = np.full((48, 96), 1.5)
    a = simulate_tof(z, tof_size=(8, 4), seed=7)
    b = simulate_tof(z, tof_size=(8, 4), seed=7)
    c = simulate_tof(z, tof_size=(8, 4), seed=8)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.amplitude, b.amplitude)
    assert not np.array_equal(a.depth, c.depth)


# ---------------------------------------------------------------------------- invalid
def test_no_return_zero_albedo_and_far_dark_are_nan():
    H, W = 48, 96
    z = np.full((H, W), 2.0)
    z[:12, :12] = np.nan  # ToF (0, 0): no return
    z[:12, 12:24] = 0.0  # ToF (0, 1): no return (<= 0)
    z[:12, 24:30] = np.nan  # ToF (0, 2): half no return -> still the surface, half amplitude
    z[12:24, 48:60] = 6.0  # ToF (1, 4): dark (proxy 0.15) at 6 m -> 0.0042 < 5e-3
    z[12:24, 60:72] = 6.0  # ToF (1, 5): white at 6 m -> valid
    alb_zero = np.ones((H, W))
    alb_zero[24:36, :12] = 0.0  # ToF (2, 0): zero albedo
    rgb = np.ones((H, W, 3), np.float32)
    rgb[12:24, 48:60] = 0.0
    cap = simulate_tof(z, rgb, tof_size=(8, 4), noise=0.0)
    assert np.isnan(cap.depth[0, 0]) and np.isnan(cap.depth[0, 1])
    assert cap.depth[0, 2] == pytest.approx(2.0, abs=1e-4)
    assert cap.amplitude[0, 2] == pytest.approx(0.5 / 4, rel=1e-5)
    assert np.isnan(cap.depth[1, 4])
    assert cap.depth[1, 5] == pytest.approx(6.0, abs=1e-4)
    assert cap.confidence[0, 0] == 0 and cap.confidence[1, 4] == 0
    cap2 = simulate_tof(z, albedo=alb_zero, tof_size=(8, 4), noise=0.01)
    assert np.isnan(cap2.depth[2, 0]) and np.isnan(cap2.depth[0, 0])
    assert cap2.amplitude[2, 0] == 0
    assert cap2.valid.sum() == 32 - 3
    # the dark pixel is valid with a lower threshold
    cap3 = simulate_tof(z, rgb, tof_size=(8, 4), noise=0.0, min_amplitude=1e-3)
    assert cap3.depth[1, 4] == pytest.approx(6.0, abs=1e-4)


# ---------------------------------------------------------------------------- geometry
def footprint_centroids(rgb_w, rgb_h, tof_size, **kwargs):
    """Measure every ToF pixel's footprint centroid through the simulator itself.

    Depth ramps by 1e-4 m per RGB pixel along x (then y) with albedo = depth^2 (uniform return
    amplitude), so a noise-free ToF pixel reads 2 m + 1e-4 m * (mean RGB x of its footprint).
    """
    xs, ys = np.meshgrid(np.arange(rgb_w) + 0.5, np.arange(rgb_h) + 0.5)
    out = []
    for coord in (xs, ys):
        z = 2.0 + 1e-4 * coord
        cap = simulate_tof(z, tof_size=tof_size, albedo=z**2, noise=0.0, **kwargs)
        out.append((cap.depth.astype(np.float64) - 2.0) / 1e-4)
    return np.stack(out, axis=-1), cap


def calib_map(calib: Calibration, pts_tof: np.ndarray, tof_size, rgb_size) -> np.ndarray:
    """ToF px -> RGB px through the calibration, undistorting with OpenCV (independent code)."""
    pts = pts_tof.reshape(-1, 2).astype(np.float64)
    if calib.model == "homography" and calib.tof_distortion is not None:
        k_cv = to_opencv_intrinsics(calib.tof_intrinsics)
        und = cv2.undistortPointsIter(
            (pts - 0.5).reshape(-1, 1, 2), k_cv, calib.tof_distortion, None, k_cv,
            (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12),
        )
        pts = und.reshape(-1, 2) + 0.5
    hom = calib.tof_to_rgb_homography(tof_size, rgb_size)
    p = np.column_stack([pts, np.ones(len(pts))]) @ hom.T
    return (p[:, :2] / p[:, 2:]).reshape(pts_tof.shape)


def inside_pixels(calib, tof_size, rgb_size):
    """ToF pixels whose four corners all map inside the RGB raster (fully covered)."""
    w, h = tof_size
    corners = np.stack(np.meshgrid(np.arange(w + 1.0), np.arange(h + 1.0)), axis=-1)
    c = calib_map(calib, corners, tof_size, rgb_size)
    ok = (c[..., 0] >= 0) & (c[..., 0] <= rgb_size[0]) & (c[..., 1] >= 0) & (c[..., 1] <= rgb_size[1])
    return ok[:-1, :-1] & ok[1:, :-1] & ok[:-1, 1:] & ok[1:, 1:]


@pytest.mark.parametrize(
    "rgb_size, tof_size, kwargs, model",
    [
        ((240, 180), (20, 15), {}, "coaxial"),
        ((250, 190), (20, 15), {}, "homography"),  # sizes do not divide
        ((250, 190), (20, 15), {"offset": (0.3, -0.45)}, "homography"),
        ((240, 180), (20, 15), {"offset": (-1.25, 0.6)}, "homography"),
        ((240, 180), (20, 15), {"distortion": (-0.15, 0.02, 0.002, -0.001, 0.0)}, "homography"),
        ((240, 180), (20, 15), {"distortion": (0.12, 0.0, 0.0, 0.0, 0.01), "offset": (0.4, 0.2)}, "homography"),
    ],
)
def test_calib_maps_tof_centres_onto_their_footprints(rgb_size, tof_size, kwargs, model):
    centroids, cap = footprint_centroids(*rgb_size, tof_size, **kwargs)
    calib = cap.calib
    calib.validate()
    assert calib.model == model
    if "distortion" in kwargs:
        np.testing.assert_allclose(calib.tof_distortion, kwargs["distortion"])
        assert calib.tof_intrinsics is not None
    w, h = tof_size
    centres = np.stack(np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5), axis=-1)
    mapped = calib_map(calib, centres, tof_size, rgb_size)
    inside = inside_pixels(calib, tof_size, rgb_size)
    assert inside.sum() >= 0.5 * w * h
    err = np.abs(centroids - mapped)[inside]
    # whole RGB pixels are assigned by their centres: the centroid is off by < 0.5 px per axis
    assert err.max() < 0.6, err.max()
    # the public helper agrees with the independent OpenCV mapping
    np.testing.assert_allclose(tof_centres_in_rgb(calib, tof_size, rgb_size), mapped, atol=1e-6)
    # fully covered pixels have coverage ~1; distortion changes footprint sizes
    cov = cap.coverage[inside]
    assert np.all(cov > 0.5) and np.all(cov < 1.6)


def test_coaxial_centres_follow_the_convention():
    cap = simulate_tof(np.full((90, 160), 2.0), tof_size=(16, 9), noise=0.0)
    assert cap.calib.model == "coaxial"
    c = tof_centres_in_rgb(cap.calib, (16, 9), (160, 90))
    np.testing.assert_allclose(c[3, 5], [(5 + 0.5) * 10, (3 + 0.5) * 10])
    np.testing.assert_allclose(cap.depth, 2.0, atol=1e-5)


def test_offset_shifts_the_tof_raster():
    """A near square at known RGB columns shows up one ToF pixel earlier after offset dx=+1."""
    z = np.full((48, 96), 3.0)
    z[:, 36:48] = 1.0  # exactly ToF column 3 (scale 12)
    base = simulate_tof(z, tof_size=(8, 4), noise=0.0)
    shifted = simulate_tof(z, tof_size=(8, 4), noise=0.0, offset=(1.0, 0.0))
    np.testing.assert_allclose(base.depth[:, 3], 1.0, atol=1e-4)
    np.testing.assert_allclose(shifted.depth[:, 2], 1.0, atol=1e-4)  # ToF col 2 now sees RGB 36..47
    assert np.all(np.isnan(shifted.depth[:, 7]))  # beyond the RGB raster
    assert np.all(shifted.coverage[:, 7] == 0)
    np.testing.assert_allclose(shifted.calib.homography, [[12, 0, 12], [0, 12, 0], [0, 0, 1]])
    # half a ToF pixel beyond the raster: coverage 0.5, the seen half measured at full amplitude
    half = simulate_tof(z, tof_size=(8, 4), noise=0.0, offset=(0.5, 0.0))
    np.testing.assert_allclose(half.coverage[:, 7], 0.5)
    np.testing.assert_allclose(half.depth[:, 7], 3.0, atol=1e-4)
    np.testing.assert_allclose(half.amplitude[:, 7], 1 / 9, rtol=1e-5)


def test_planar_depth_with_rgb_intrinsics():
    H, W = 48, 96
    f = (W / 2) / math.tan(math.radians(25))
    k = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]])
    xs, ys = np.meshgrid((np.arange(W) + 0.5 - W / 2) / f, (np.arange(H) + 0.5 - H / 2) / f)
    # a fronto-parallel plane Z = 2 m comes back as Z = 2 m along each ToF pixel's ray (the
    # mixing of slightly different ranges within a footprint leaves a bias of about 1 mm)
    planar = simulate_tof(np.full((H, W), 2.0), tof_size=(8, 4), noise=0.0, rgb_intrinsics=k)
    np.testing.assert_allclose(planar.depth, 2.0, atol=3e-3)
    # a sphere of range 2 m (Z = 2 / |ray|) reads the planar Z of the ToF centre rays
    sphere = 2.0 / np.sqrt(1 + xs**2 + ys**2)
    cap = simulate_tof(sphere, tof_size=(8, 4), noise=0.0, rgb_intrinsics=k)
    cx, cy = np.meshgrid((np.arange(8) + 0.5) * 12, (np.arange(4) + 0.5) * 12)
    expected = 2.0 / np.sqrt(1 + ((cx - W / 2) / f) ** 2 + ((cy - H / 2) / f) ** 2)
    np.testing.assert_allclose(cap.depth, expected, atol=3e-3)
    assert cap.depth[0, 0] < 2.0 - 0.1  # not the range
    # without intrinsics the depth map is taken as range
    radial = simulate_tof(sphere, tof_size=(8, 4), noise=0.0)
    assert radial.depth[0, 0] == pytest.approx(sphere[:12, :12].mean(), abs=3e-3)


# ---------------------------------------------------------------------------- validation
Z = np.full((48, 96), 2.0, np.float32)


@pytest.mark.parametrize(
    "args, kwargs, name",
    [
        ((np.ones((4, 4, 4)),), {}, "depth"),
        ((Z, np.ones((48, 96))), {}, "rgb"),
        ((Z, np.ones((40, 96, 3))), {}, "rgb"),
        ((Z,), {"albedo": np.ones((40, 96))}, "albedo"),
        ((Z,), {"albedo": -np.ones((48, 96))}, "albedo"),
        ((Z,), {"tof_size": (200, 4)}, "tof_size"),
        ((Z,), {"tof_size": (8, 0)}, "tof_size"),
        ((Z,), {"tof_size": (8,)}, "tof_size"),
        ((Z,), {"tof_size": (8, 4.5)}, "tof_size"),
        ((Z,), {"modulation_hz": 0}, "modulation_hz"),
        ((Z,), {"modulation_hz": -1e6}, "modulation_hz"),
        ((Z,), {"noise": -0.01}, "noise"),
        ((Z,), {"min_amplitude": -1}, "min_amplitude"),
        ((Z,), {"distortion": (0.1, 0.0)}, "distortion"),
        ((Z,), {"offset": (0.1, np.nan)}, "offset"),
        ((Z,), {"rgb_intrinsics": np.eye(2)}, "rgb_intrinsics"),
        ((Z,), {"rgb_intrinsics": -np.eye(3)}, "rgb_intrinsics"),
        ((Z,), {"noise_cap": 0}, "noise_cap"),
        ((np.full((48, 96), np.nan),), {}, "depth"),
        ((np.zeros((48, 96)),), {}, "depth"),
    ],
)
def test_bad_input_raises_parameter_error(args, kwargs, name):
    kwargs.setdefault("tof_size", (8, 4))
    with pytest.raises(ParameterError, match=name) as info:
        simulate_tof(*args, **kwargs)
    assert "\n" not in str(info.value)


def test_inputs_are_not_modified():
    rng = np.random.default_rng(0)
    z = rng.uniform(0.5, 4.0, (48, 96)).astype(np.float32)
    z[:5, :5] = np.nan
    rgb = rng.random((48, 96, 3)).astype(np.float32)
    alb = rng.random((48, 96))
    k = np.array([[100.0, 0, 48], [0, 100.0, 24], [0, 0, 1]])
    dist = np.array([-0.1, 0.0, 0.0, 0.0, 0.0])
    copies = [a.copy() for a in (z, rgb, alb, k, dist)]
    simulate_tof(z, rgb, tof_size=(8, 4), rgb_intrinsics=k, distortion=dist, offset=(0.2, 0.1))
    simulate_tof(z, rgb, tof_size=(8, 4), albedo=alb)
    for a, b in zip((z, rgb, alb, k, dist), copies):
        np.testing.assert_array_equal(a, b)


def test_capture_fields():
    cap = simulate_tof(Z, tof_size=(8, 4))
    assert isinstance(cap, ToFCapture)
    assert cap.tof_size == (8, 4) and cap.modulation_hz == F
    for arr in (cap.depth, cap.amplitude, cap.confidence, cap.sigma, cap.intensity, cap.coverage):
        assert arr.shape == (4, 8) and arr.dtype == np.float32


# ---------------------------------------------------------------------------- plate output
def test_write_sim_plate_validates_before_writing(tmp_path):
    cap = simulate_tof(Z, tof_size=(8, 4))
    rgb = np.zeros((48, 96, 3), np.float32)
    with pytest.raises(ParameterError, match="depth_gt"):
        write_sim_plate(tmp_path / "a.exr", rgb, Z[:10], cap)
    with pytest.raises(ParameterError, match="masks"):
        write_sim_plate(tmp_path / "a.exr", rgb, Z, cap, masks={"fg": np.zeros((4, 4))})
    with pytest.raises(ParameterError, match="capture"):
        write_sim_plate(tmp_path / "a.exr", rgb, Z, cap.depth)
    assert not (tmp_path / "a.exr").exists()


def test_write_sim_plate_round_trip(tmp_path):
    plate_mod = pytest.importorskip("depthkey.plate")
    z = two_planes([3, 6, 9, 12], scale=12)
    rgb = np.full(z.shape + (3,), 0.5, np.float32)
    cap = simulate_tof(z, rgb, tof_size=(8, 4), offset=(0.25, 0.0), distortion=(-0.05, 0, 0, 0, 0))
    fg = (z < 2).astype(np.float32)
    path = write_sim_plate(tmp_path / "sim.exr", rgb, z, cap, masks={"fg": fg}, frame=12)
    plate = plate_mod.read_plate(path)
    assert plate.frame == 12
    np.testing.assert_allclose(plate.depth, cap.depth, rtol=1e-6, equal_nan=True)
    np.testing.assert_allclose(plate.confidence, cap.confidence, rtol=1e-6)
    np.testing.assert_allclose(plate.amplitude, cap.amplitude, rtol=1e-6)
    assert plate.calib.model == "homography"
    np.testing.assert_allclose(plate.calib.homography, cap.calib.homography, rtol=1e-6)
    np.testing.assert_allclose(plate.calib.tof_intrinsics, cap.calib.tof_intrinsics, rtol=1e-6)
    np.testing.assert_allclose(plate.calib.tof_distortion, cap.calib.tof_distortion, rtol=1e-6)
    assert set(plate.ground_truth) == {"Z", "mask.fg"}
    np.testing.assert_allclose(plate.ground_truth["Z"], z, rtol=1e-4)
    np.testing.assert_array_equal(plate.ground_truth["mask.fg"], fg)
