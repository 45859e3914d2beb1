import numpy as np
import pytest

from depthkey import Calibration, ParameterError, register_depth
from depthkey.register import distort, undistort


def _calib(**kw):
    return Calibration.from_mapping(kw, where="test", source="test")


def test_distort_undistort_inverse():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.6, 0.6, (2, 1000))
    c = (-0.2, 0.05, 0.001, -0.002, 0.01)
    xd, yd = distort(x, y, c)
    xu, yu = undistort(xd, yd, c)
    assert np.abs(xu - x).max() < 1e-10 and np.abs(yu - y).max() < 1e-10


def test_distort_matches_opencv():
    import cv2

    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.5, 0.5, (50, 3))
    pts[:, 2] = 1
    c = np.array([-0.1, 0.02, 0.001, 0.002, 0.003])
    proj, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), c)
    xd, yd = distort(pts[:, 0], pts[:, 1], c)
    np.testing.assert_allclose(np.stack([xd, yd], 1), proj[:, 0], atol=1e-12)


def test_coaxial_positions_and_base():
    z = np.full((9, 16), 2.0, np.float32)
    z[3, 4] = np.nan
    reg = register_depth(z, Calibration(), (192, 108))
    pts = reg.points.reshape(9, 16, 2)
    np.testing.assert_allclose(pts[0, 0], (6, 6))
    np.testing.assert_allclose(pts[8, 15], (186, 102))
    assert reg.valid.sum() == 16 * 9 - 1
    np.testing.assert_array_equal(reg.grid[np.isfinite(z)], 2.0)
    # base is 2 everywhere except the invalid sample's cell, which stays NaN (never leaks)
    assert np.isnan(reg.base[3 * 12 + 6, 4 * 12 + 6])
    assert np.nanmax(np.abs(reg.base - 2)) < 1e-5
    assert np.isnan(reg.base).sum() <= 12 * 12


def test_bicubic_base_aligned_on_ramp():
    jj = np.arange(16, dtype=np.float32)
    z = np.tile(1 + 0.1 * jj, (9, 1))
    reg = register_depth(z, Calibration(), (192, 108), base="bicubic")
    # at each sample's centre pixel pair the base equals the sample (linear ramp is reproduced)
    x = (jj[2:-2] * 12 + 6).astype(int)
    centre = 0.5 * (reg.base[54, x - 1] + reg.base[54, x])
    np.testing.assert_allclose(centre, z[4, 2:-2], atol=1e-4)


def test_homography_with_distortion_positions_are_analytic():
    hm = np.array([[11.8, 0.15, 4.0], [-0.1, 12.1, -3.0], [1e-5, 0, 1]])
    kt = np.array([[150.0, 0, 80.0], [0, 150.0, 45.0], [0, 0, 1]])
    dist = np.array([-0.08, 0.01, 0.0005, -0.0004, 0.0])
    cal = _calib(homography=hm, tofIntrinsics=kt, tofDistortion=dist)
    z = np.full((90, 160), 3.0, np.float32)
    reg = register_depth(z, cal, (1920, 1080), base="bilinear")
    # analytic: undistort the ToF pixel centre with OpenCV, then apply the homography
    import cv2

    jj, ii = np.meshgrid(np.arange(160) + 0.5, np.arange(90) + 0.5)
    pix = np.stack([jj.ravel() - 0.5, ii.ravel() - 0.5], 1)[:, None, :]
    kcv = kt.copy()
    kcv[0, 2] -= 0.5
    kcv[1, 2] -= 0.5
    und = cv2.undistortPointsIter(pix, kcv, dist, None, kcv, (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))[:, 0] + 0.5
    p = np.c_[und, np.ones(len(und))] @ hm.T
    p = p[:, :2] / p[:, 2:]
    inside = reg.valid
    err = np.abs(reg.points[inside] - p[inside]).max()
    assert err < 0.05, err
    assert np.nanmax(np.abs(reg.base - 3.0)) < 1e-5


def _two_lens(baseline=0.06):
    kt = np.array([[140.0, 0, 80], [0, 140.0, 45], [0, 0, 1]])
    kr = np.array([[1700.0, 0, 960], [0, 1700.0, 540], [0, 0, 1]])
    t = np.eye(4)
    t[0, 3] = -baseline
    return kt, kr, t


def test_two_lens_matches_analytic_projection():
    kt, kr, t = _two_lens()
    dt = np.array([-0.05, 0.01, 0, 0, 0])
    dr = np.array([0.02, 0, 0, 0, 0])
    cal = _calib(tofIntrinsics=kt, tofDistortion=dt, rgbIntrinsics=kr, rgbDistortion=dr, rgbFromTof=t)
    rng = np.random.default_rng(3)
    z = rng.uniform(2.0, 2.2, (90, 160)).astype(np.float32)
    reg = register_depth(z, cal, (1920, 1080))
    import cv2

    jj, ii = np.meshgrid(np.arange(160) + 0.5, np.arange(90) + 0.5)
    kcv = kt.copy()
    kcv[:2, 2] -= 0.5
    pix = np.stack([jj.ravel() - 0.5, ii.ravel() - 0.5], 1)[:, None, :]
    n = cv2.undistortPointsIter(pix, kcv, dt, None, None, (3, 100, 1e-12))[:, 0]
    P = np.c_[n * z.reshape(-1, 1), z.reshape(-1, 1)]
    krcv = kr.copy()
    krcv[:2, 2] -= 0.5
    proj, _ = cv2.projectPoints(P, cv2.Rodrigues(t[:3, :3])[0], t[:3, 3], krcv, dr)
    proj = proj[:, 0] + 0.5
    v = reg.valid
    assert v.mean() > 0.9
    assert np.abs(reg.points[v] - proj[v]).max() < 0.05
    np.testing.assert_allclose(reg.depth[v], z.ravel()[v], rtol=1e-6)  # pure x translation keeps Z


def test_two_lens_agrees_with_opencv_register_depth():
    import cv2

    kt, kr, t = _two_lens()
    cal = _calib(tofIntrinsics=kt, rgbIntrinsics=kr, rgbFromTof=t)
    z = np.full((90, 160), 3.0, np.float32)
    z[30:60, 50:100] = 1.5  # a box in front: parallax shifts it against the wall
    reg = register_depth(z, cal, (1920, 1080), base=None)
    kt_cv, kr_cv = kt.copy(), kr.copy()
    kt_cv[:2, 2] -= 0.5
    kr_cv[:2, 2] -= 0.5
    ocv = cv2.rgbd.registerDepth(kt_cv, kr_cv, np.zeros(5), t, z, (1920, 1080), depthDilation=False)
    # OpenCV rounds each sample to the nearest pixel; compare where both give a value
    x = np.floor(reg.points[reg.valid, 0]).astype(int)
    y = np.floor(reg.points[reg.valid, 1]).astype(int)
    ours = reg.depth[reg.valid]
    theirs = ocv[y, x]
    both = np.isfinite(theirs) & (theirs > 0)
    assert both.sum() > 0.8 * reg.valid.sum()
    np.testing.assert_allclose(ours[both], theirs[both], rtol=1e-5)


def test_two_lens_zbuffer_drops_occluded():
    kt, kr, t = _two_lens(baseline=0.3)  # wide baseline: the box hides part of the wall
    cal = _calib(tofIntrinsics=kt, rgbIntrinsics=kr, rgbFromTof=t)
    z = np.full((90, 160), 4.0, np.float32)
    z[20:70, 60:100] = 1.0
    reg = register_depth(z, cal, (1920, 1080))
    wall = (z.ravel() > 2)
    # wall samples that land inside the box's projected region must be dropped
    box_pts = reg.points[(z.ravel() < 2) & reg.valid]
    x0, x1 = box_pts[:, 0].min() + 12, box_pts[:, 0].max() - 12
    y0, y1 = box_pts[:, 1].min() + 12, box_pts[:, 1].max() - 12
    p = reg.points
    hidden = wall & (p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y0) & (p[:, 1] < y1)
    assert hidden.sum() > 10
    assert not reg.valid[hidden].any()
    # the box itself stays in the base
    cx, cy = int(box_pts[:, 0].mean()), int(box_pts[:, 1].mean())
    assert abs(reg.base[cy, cx] - 1.0) < 1e-3


def test_bad_input():
    z = np.ones((9, 16), np.float32)
    with pytest.raises(ParameterError, match="2-D"):
        register_depth(np.ones(5), Calibration(), (192, 108))
    with pytest.raises(ParameterError, match="at least the ToF raster"):
        register_depth(z, Calibration(), (8, 4))
    with pytest.raises(ParameterError, match="base must be one of"):
        register_depth(z, Calibration(), (192, 108), base="lanczos")
    with pytest.raises(ParameterError, match="no valid sample"):
        register_depth(np.zeros_like(z), Calibration(), (192, 108))


@pytest.mark.parametrize("rig", ["coaxial", "homography", "two-lens"])
def test_confidence_is_registered_with_its_sample(rig):
    # every sample's depth is distinct and its confidence a function of it: each grid cell must
    # carry the confidence of the very sample whose depth it took
    rng = np.random.default_rng(5)
    z = rng.uniform(2.0, 2.2, (90, 160)).astype(np.float32)
    z[40, 70] = np.nan  # no measurement: confidence 0 on the grid
    conf = (z - 2.0) / 0.2
    if rig == "coaxial":
        cal = Calibration()
    elif rig == "homography":
        hm = np.array([[11.8, 0.15, 4.0], [-0.1, 12.1, -3.0], [1e-5, 0, 1]])
        kt = np.array([[150.0, 0, 80.0], [0, 150.0, 45.0], [0, 0, 1]])
        cal = _calib(homography=hm, tofIntrinsics=kt, tofDistortion=np.array([-0.08, 0.01, 0.0005, -0.0004, 0.0]))
    else:
        kt, kr, t = _two_lens()
        cal = _calib(tofIntrinsics=kt, rgbIntrinsics=kr, rgbFromTof=t)  # pure x shift: Z unchanged
    reg = register_depth(z, cal, (1920, 1080), base=None, confidence=conf)
    assert reg.confidence.shape == reg.grid.shape and reg.confidence.dtype == np.float32
    ok = np.isfinite(reg.grid)
    assert ok.mean() > 0.8
    np.testing.assert_allclose(reg.confidence[ok], (reg.grid[ok] - 2.0) / 0.2, atol=1e-5)
    assert (reg.confidence[~ok] == 0).all()
    assert register_depth(z, cal, (1920, 1080), base=None).confidence is None


def test_confidence_of_another_shape_is_refused():
    z = np.ones((9, 16), np.float32)
    with pytest.raises(ParameterError, match=r"confidence: expected shape \(9, 16\)"):
        register_depth(z, Calibration(), (192, 108), confidence=np.ones((16, 9)))


# ---- ToF rasters translated against the aligned grid


def test_raster_shift_is_the_translation_at_the_grids_scale_or_nothing():
    from depthkey.register import raster_shift

    tof, rgb = (12, 10), (96, 80)
    assert raster_shift(Calibration(), tof, rgb) == (0, 0)  # coaxial: a plain rescale
    hm = np.array([[8.0, 0.0, 4.0], [0.0, 8.0, -11.2], [0.0, 0.0, 1.0]])
    assert raster_shift(Calibration(model="homography", homography=hm), tof, rgb) == (4, -11)
    assert raster_shift(Calibration(model="homography", homography=2.0 * hm), tof, rgb) == (4, -11)  # scale-free
    for bad in (np.array([[8.1, 0, 4], [0, 8, 2], [0, 0, 1]]),  # another scale
                np.array([[8, 0.2, 4], [-0.2, 8, 2], [0, 0, 1]]),  # a rotation
                np.array([[8, 0, 4], [0, 8, 2], [1e-3, 0, 1]])):  # a perspective term
        assert raster_shift(Calibration(model="homography", homography=bad.astype(float)), tof, rgb) is None
    k = np.array([[10.0, 0, 6], [0, 10.0, 5], [0, 0, 1]])
    distorted = Calibration(model="homography", homography=hm, tof_intrinsics=k, tof_distortion=np.array([-0.1, 0, 0, 0, 0]))
    assert raster_shift(distorted, tof, rgb) is None


def test_shift_raster_moves_and_repeats_the_border():
    from depthkey.register import shift_raster

    a = np.arange(20).reshape(4, 5)
    s = shift_raster(a, 2, -1)  # s[y, x] = a[y - 1, x + 2]
    np.testing.assert_array_equal(s, [[2, 3, 4, 4, 4], [2, 3, 4, 4, 4], [7, 8, 9, 9, 9], [12, 13, 14, 14, 14]])
    back = shift_raster(s, -2, 1)
    np.testing.assert_array_equal(back[:3, 2:], a[:3, 2:])  # what was not cut off comes back
    rgb = np.random.default_rng(0).random((4, 5, 3))
    np.testing.assert_array_equal(shift_raster(rgb, 1, 0)[:, :4], rgb[:, 1:])


def test_tof_raster_maps_of_a_translation_are_the_shift_and_of_a_two_lens_rig_none():
    from depthkey.register import shift_raster, tof_raster_maps

    tof, rgb_size = (12, 10), (96, 80)
    hm = np.array([[8.0, 0.0, 4.0], [0.0, 8.0, 2.0], [0.0, 0.0, 1.0]])
    maps = tof_raster_maps(Calibration(model="homography", homography=hm), tof, rgb_size)
    y, x = np.mgrid[0:80, 0:96]
    np.testing.assert_allclose(maps.to_rgb_x, x + 4.0, atol=1e-5)  # ToF-aligned pixel -> RGB pixel
    np.testing.assert_allclose(maps.to_rgb_y, y + 2.0, atol=1e-5)
    np.testing.assert_array_equal(maps.to_tof_x, np.clip(x - 4, 0, 95))  # and back
    np.testing.assert_array_equal(maps.to_tof_y, np.clip(y - 2, 0, 79))
    rgb = np.random.default_rng(1).random((80, 96, 3)).astype(np.float32)
    np.testing.assert_allclose(maps.rgb_to_tof(rgb), shift_raster(rgb, 4, 2), atol=1e-5)
    a = np.arange(80 * 96).reshape(80, 96)
    np.testing.assert_array_equal(maps.tof_to_rgb(a), shift_raster(a, -4, -2))
    ident = tof_raster_maps(Calibration(), tof, rgb_size)  # coaxial: the identity
    np.testing.assert_array_equal(ident.to_tof_x, x)
    np.testing.assert_array_equal(ident.tof_to_rgb(a), a)
    two = Calibration(model="two-lens", tof_intrinsics=np.eye(3), rgb_intrinsics=np.eye(3),
                      tof_distortion=np.zeros(5), rgb_distortion=np.zeros(5), rgb_from_tof=np.eye(4))
    assert tof_raster_maps(two, tof, rgb_size) is None
