"""Tests of depthkey.upscale: the comparison depth upscalers and their dispatcher."""

import cv2
import numpy as np
import pytest

from depthkey.errors import ParameterError
from depthkey.upscale import UPSCALE_METHODS, upscale
from depthkey.upscale.interp import fill_invalid, resample_matrix

H, W, h, w = 108, 192, 9, 16  # factor 12, as 1920x1080 / 160x90
# the comparison methods of depthkey.upscale.interp / .filters (the superpixel upscaler of
# Hach et al. has its own tests; here it only goes through the generic contract tests)
METHODS = (
    "nearest", "bilinear", "bicubic", "jbu", "gf1", "gf2", "nafdu", "wmf", "tgv", "sdis",
    "fgs", "fbs",
)
EDGE = 100  # colour and depth edge (RGB column), inside sample footprint 8 (96..107)
GUIDED = ("jbu", "gf1", "gf2", "nafdu", "wmf", "tgv", "sdis", "fgs", "fbs")

# (max, median) absolute error in metres away from the edge (>= 2 samples) and the border
# (>= 1 sample) on the slanted-plane step scene. Measured errors are about half of these;
# fgs / fbs spread the mixed edge sample over the whole same-coloured region and flatten
# slopes (normalised global smoothing), sdis ridge-regularises slopes, nearest steps.
TOLERANCE = {
    "nearest": (0.030, 0.010),
    "bilinear": (0.010, 0.003),
    "bicubic": (0.010, 0.003),
    "jbu": (0.010, 0.003),
    "gf1": (0.015, 0.003),
    "gf2": (0.015, 0.003),
    "nafdu": (0.010, 0.003),
    "wmf": (0.020, 0.005),
    "tgv": (0.030, 0.005),
    "sdis": (0.050, 0.015),
    "fgs": (0.150, 0.015),
    "fbs": (0.120, 0.030),
}


def step_scene(shape=(H, W), grid=(h, w), edge=EDGE, noise=0.002, seed=0):
    """Two slanted planes meeting at a vertical step with a matching colour edge.

    Depth is box-averaged over each sample's footprint (mixed depths at the edge, like a
    ToF sensor) plus seeded Gaussian noise.
    """
    HH, WW = shape
    hh, ww = grid
    f = WW // ww
    yy, xx = (np.mgrid[0:HH, 0:WW] + 0.5) * (12 / f)  # slopes per 1/12 sample
    gt = np.where(xx < edge * 12 / f, 3.2 - 0.002 * xx + 0.001 * yy, 1.5 + 0.001 * yy)
    rgb = np.empty((HH, WW, 3), np.float32)
    rgb[:] = (0.04, 0.05, 0.06)
    rgb[:, edge:] = (0.6, 0.3, 0.1)
    depth = gt.reshape(hh, f, ww, f).mean(axis=(1, 3))
    depth = depth + np.random.default_rng(seed).normal(0.0, noise, depth.shape)
    return rgb, depth.astype(np.float32), gt


def far_errors(out, gt, f=12, edge=EDGE):
    err = np.abs(out.astype(np.float64) - gt)
    rows = slice(f, out.shape[0] - f)
    left = err[rows, f : edge - 2 * f - 4]
    right = err[rows, edge + 2 * f + 4 : out.shape[1] - f]
    both = np.concatenate([left.ravel(), right.ravel()])
    return both.max(), np.median(both)


def test_method_table():
    assert set(METHODS) <= set(UPSCALE_METHODS)
    assert all(callable(fn) for fn in UPSCALE_METHODS.values())


@pytest.fixture(scope="module")
def scene():
    return step_scene()


@pytest.mark.parametrize("method", METHODS)
def test_step_edge(scene, method):
    rgb, depth, gt = scene
    out = upscale(rgb, depth, method=method)
    assert out.shape == (H, W)
    assert out.dtype == np.float32
    assert np.isfinite(out).all()
    worst, median = far_errors(out, gt)
    tol_max, tol_med = TOLERANCE[method]
    assert worst < tol_max, f"{method}: max error {worst:.4f} m away from the edge"
    assert median < tol_med, f"{method}: median error {median:.4f} m away from the edge"
    if method in GUIDED:
        # in every row the largest depth jump sits at the colour edge (bicubic puts it
        # at 97, in the middle of its ramp), and the mid depth is crossed there
        jump = np.argmax(np.abs(np.diff(out.astype(np.float64), axis=1)), axis=1) + 1
        assert np.all(np.abs(jump - EDGE) <= 1), f"{method}: jump at {np.unique(jump)}"
        mid = 0.5 * (gt[:, EDGE - 1] + gt[:, EDGE])
        cross = np.argmax(out < mid[:, None], axis=1)
        assert np.all(np.abs(cross - EDGE) <= 2), f"{method}: edge at {np.unique(cross)}"


@pytest.mark.parametrize("method", list(UPSCALE_METHODS))
def test_constant_depth_stays_constant(scene, method):
    rgb = scene[0]
    depth = np.full((h, w), 2.5, np.float32)
    out = upscale(rgb, depth, method=method)
    np.testing.assert_allclose(out, 2.5, atol=1e-4)


@pytest.mark.parametrize("method", list(UPSCALE_METHODS))
def test_nan_samples_do_not_leak(scene, method):
    rgb, depth, gt = scene
    depth = depth.copy()
    for i, j in ((0, 0), (2, 3), (4, 8), (6, 12), (8, 15), (5, 2)):
        depth[i, j] = np.nan
    rgb_before, depth_before = rgb.copy(), depth.copy()
    out = upscale(rgb, depth, method=method)
    assert out.shape == (H, W) and out.dtype == np.float32
    assert np.isfinite(out).all()
    worst, median = far_errors(out, gt)
    tol_max, tol_med = TOLERANCE.get(method, (0.1, 0.02))
    assert worst < 2 * tol_max and median < 2 * tol_med
    # inputs are never modified
    np.testing.assert_array_equal(rgb, rgb_before)
    np.testing.assert_array_equal(depth, depth_before)


@pytest.mark.parametrize("method", METHODS)
def test_region_without_data_is_nan(scene, method):
    rgb, depth, _ = scene
    depth = depth.copy()
    depth[2:7, 3:8] = np.nan  # 5x5 hole: with hole_radius=1 its inner 3x3 has no data
    out = upscale(rgb, depth, method=method, hole_radius=1)
    expected = np.zeros((H, W), bool)
    expected[3 * 12 : 6 * 12, 4 * 12 : 7 * 12] = True
    np.testing.assert_array_equal(np.isnan(out), expected)


def test_fill_invalid_rings():
    depth = np.ones((7, 7), np.float32)
    depth[1:6, 1:6] = np.nan
    depth[3, 3] = np.nan
    filled, valid, far = fill_invalid(depth, hole_radius=1)
    assert valid.sum() == 24
    np.testing.assert_array_equal(far, np.pad(np.ones((3, 3), bool), 2))
    np.testing.assert_allclose(filled, 1.0)


def ramp(grid):
    ii, jj = np.mgrid[0 : grid[0], 0 : grid[1]].astype(np.float64)
    return (1.0 + 0.1 * jj + 0.05 * ii).astype(np.float32)


def test_bicubic_ramp_alignment():
    # odd factor 9: every sample centre ((j + 0.5) * 9) is the centre of pixel 9 j + 4
    d = ramp((9, 16))
    rgb = np.zeros((81, 144, 3), np.float32)
    out = upscale(rgb, d, method="bicubic")
    np.testing.assert_allclose(out[4::9, 4::9], d, atol=1e-5)
    # and between the samples the Keys kernel (a = -1/2) reproduces the ramp exactly,
    # at the continuous sample position of every pixel centre (away from the border)
    sx = (np.arange(144) + 0.5) / 9 - 0.5
    sy = (np.arange(81) + 0.5) / 9 - 0.5
    exact = 1.0 + 0.1 * sx[None, :] + 0.05 * sy[:, None]
    inner = (slice(18, -18), slice(18, -18))
    np.testing.assert_allclose(out[inner], exact[inner], atol=1e-5)


def test_bilinear_matches_opencv_half_pixel_convention():
    rng = np.random.default_rng(3)
    d = rng.uniform(1.0, 4.0, (9, 16)).astype(np.float32)
    rgb = np.zeros((108, 192, 3), np.float32)
    out = upscale(rgb, d, method="bilinear")
    ref = cv2.resize(d, (192, 108), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(out, ref, atol=1e-4)


def test_nearest_takes_the_footprint_sample():
    # non-integer factor 2.5: pixel x belongs to sample floor((x + 0.5) / 2.5)
    d = np.arange(80, dtype=np.float32).reshape(8, 10)
    rgb = np.zeros((20, 25, 3), np.float32)
    out = upscale(rgb, d, method="nearest")
    ix = np.floor((np.arange(25) + 0.5) / 2.5).astype(int)
    iy = np.floor((np.arange(20) + 0.5) / 2.5).astype(int)
    np.testing.assert_array_equal(out, d[iy[:, None], ix[None, :]])


def test_resample_rows_sum_to_one():
    for kind in ("linear", "cubic"):
        m = resample_matrix(50, 7, kind)
        np.testing.assert_allclose(m.sum(axis=1), 1.0)


def test_float64_inputs_accepted(scene):
    rgb, depth, _ = scene
    out = upscale(rgb.astype(np.float64), depth.astype(np.float64), method="jbu")
    ref = upscale(rgb, depth, method="jbu")
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, ref, atol=1e-5)


def test_full_hd_every_method():
    """Every comparison method on a 1920x1080 RGB with a 160x90 depth (~15-35 s in all)."""
    rgb, depth, gt = step_scene(shape=(1080, 1920), grid=(90, 160), edge=1000)
    for method in METHODS:
        out = upscale(rgb, depth, method=method)
        assert out.shape == (1080, 1920) and out.dtype == np.float32, method
        assert np.isfinite(out).all(), method
        _, median = far_errors(out, gt, edge=1000)
        assert median < TOLERANCE[method][0], method


# --------------------------------------------------------------------------------------
# errors


def test_unknown_method_lists_valid_names(scene):
    rgb, depth, _ = scene
    with pytest.raises(ParameterError) as exc:
        upscale(rgb, depth, method="lanczos")
    msg = str(exc.value)
    assert "method" in msg and "lanczos" in msg
    for name in UPSCALE_METHODS:
        assert repr(name) in msg


def test_unknown_parameter(scene):
    rgb, depth, _ = scene
    with pytest.raises(ParameterError, match="sigma_color"):
        upscale(rgb, depth, method="gf1", sigma_color=0.1)


@pytest.mark.parametrize(
    "rgb, depth, name",
    [
        (np.zeros((108, 192), np.float32), np.ones((9, 16), np.float32), "rgb"),
        (np.zeros((108, 192, 4), np.float32), np.ones((9, 16), np.float32), "rgb"),
        (np.zeros((108, 192, 3), np.uint8), np.ones((9, 16), np.float32), "rgb"),
        (np.zeros((108, 192, 3), np.float32), np.ones((9, 16, 1), np.float32), "depth"),
        (np.zeros((108, 192, 3), np.float32), np.ones((9, 16), np.int32), "depth"),
        (np.zeros((108, 192, 3), np.float32), np.ones((216, 384), np.float32), "depth"),
        (np.zeros((108, 192, 3), np.float32), np.ones((9, 12), np.float32), "depth"),
        (np.zeros((108, 192, 3), np.float32), np.ones((1, 2), np.float32), "depth"),
        (np.full((108, 192, 3), np.inf, np.float32), np.ones((9, 16), np.float32), "rgb"),
        (np.zeros((108, 192, 3), np.float32), np.full((9, 16), np.nan, np.float32), "depth"),
        (np.zeros((108, 192, 3), np.float32), np.full((9, 16), np.inf, np.float32), "depth"),
    ],
)
def test_bad_input(rgb, depth, name):
    with pytest.raises(ParameterError) as exc:
        upscale(rgb, depth, method="bicubic")
    msg = str(exc.value)
    assert msg.startswith(name + ":") and "expected" in msg and "found" in msg
    assert "\n" not in msg


@pytest.mark.parametrize(
    "method, params, name",
    [
        ("jbu", {"sigma_color": 0.0}, "sigma_color"),
        ("jbu", {"radius": 1.5}, "radius"),
        ("wmf", {"weight": "gauss"}, "weight"),
        ("tgv", {"num_iter": -1}, "num_iter"),
        ("bicubic", {"hole_radius": -2}, "hole_radius"),
        ("fbs", {"lambda_": "big"}, "lambda_"),
    ],
)
def test_bad_parameter(scene, method, params, name):
    rgb, depth, _ = scene
    with pytest.raises(ParameterError, match=f"^{name}:"):
        upscale(rgb, depth, method=method, **params)


def test_weighted_median_per_label():
    from depthkey.upscale.filters import _weighted_median

    labels = np.array([0, 0, 0, 1, 1])
    values = np.array([3.0, 1.0, 2.0, 5.0, 4.0])
    weights = np.array([1.0, 1.0, 1.0, 1.0, 3.0])
    med = _weighted_median(labels, values, weights, 3)
    np.testing.assert_array_equal(med[:2], [2.0, 4.0])
    assert np.isnan(med[2])


def test_robust_plane_fit_rejects_a_flying_sample():
    from depthkey.upscale.filters import _fit_planes

    rng = np.random.default_rng(5)
    x, y = rng.uniform(-2, 2, 12), rng.uniform(-2, 2, 12)
    z = 2.0 + 0.1 * x - 0.05 * y
    z[3] += 0.8  # a mixed (flying) sample
    lab = np.zeros(12, np.int64)
    theta, conf = _fit_planes(lab, x, y, z, np.ones(12), 1, 0.0, 6, 0.005)
    np.testing.assert_allclose(theta[0], [0.1, -0.05, 2.0], atol=1e-6)
    assert 10.5 < conf[0] < 11.5  # the outlier carries no weight
