"""The pipeline (``process_file``) on real EXR plates: what reaches the upscaler from the plate."""

import numpy as np
import OpenImageIO as oiio
import pytest

from depthkey import ProcessConfig, process_file, write_plate
from depthkey.sim import simulate_tof

NEAR, FAR = 1.5, 3.0


def _blurred_edge_plate(path, *, with_confidence):
    """A colour edge at x = 101 and a ToF whose edge is blurred over two samples (2.0, 2.5 m):
    a ramp, so the geometric tests take the mixed samples for a slanted surface; only the
    sensor's confidence (low there) tells them apart."""
    H, W, f, xe = 108, 192, 12, 101
    rng = np.random.default_rng(0)
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:, :xe] = (0.6, 0.25, 0.1)
    rgb[:, xe:] = (0.1, 0.2, 0.45)
    rgb += rng.normal(0, 0.004, rgb.shape).astype(np.float32)
    gt = np.where(np.arange(W)[None, :] < xe, NEAR, FAR).astype(np.float32) * np.ones((H, 1), np.float32)
    tof = simulate_tof(gt, rgb, tof_size=(W // f, H // f), noise=0.0).depth
    tof[:, 8], tof[:, 9] = 2.0, 2.5
    conf = np.ones_like(tof)
    conf[:, 8:10] = 0.2
    write_plate(path, np.clip(rgb, 0, None), tof, confidence=conf if with_confidence else None, rgb_half=False)
    return path


def _depth(path):
    inp = oiio.ImageInput.open(str(path))
    try:
        spec = inp.spec()
        z = inp.read_image(0, 0, spec.channelnames.index("depth.Z"), spec.channelnames.index("depth.Z") + 1,
                           oiio.FLOAT)
    finally:
        inp.close()
    return np.asarray(z)[..., 0]


def _in_between(d, tol=0.02):
    return ~((np.abs(d - NEAR) < tol) | (np.abs(d - FAR) < tol))


@pytest.mark.parametrize("fast", [False, True])
def test_the_plates_confidence_rejects_mixed_samples(tmp_path, fast):
    cfg = ProcessConfig(n_segments=144, fast=fast)
    with_conf = _blurred_edge_plate(tmp_path / "c.exr", with_confidence=True)
    without = _blurred_edge_plate(tmp_path / "n.exr", with_confidence=False)
    process_file(with_conf, tmp_path / "c_out.exr", cfg)
    process_file(without, tmp_path / "n_out.exr", cfg)
    assert not _in_between(_depth(tmp_path / "c_out.exr")).any()  # the channel removes the ramp
    # without it, the ramp stays (the snap moves a part of it by colour: about 460 px stay in preview)
    assert _in_between(_depth(tmp_path / "n_out.exr")).sum() > 300
    # min_confidence=0 ignores the channel
    off = ProcessConfig(n_segments=144, fast=fast, min_confidence=0.0)
    process_file(with_conf, tmp_path / "off.exr", off)
    np.testing.assert_array_equal(_depth(tmp_path / "off.exr"), _depth(tmp_path / "n_out.exr"))


@pytest.mark.parametrize("value", [-0.1, 1.5, "high", True, float("nan")])
def test_min_confidence_out_of_range_is_refused(value):
    from depthkey import ParameterError

    with pytest.raises(ParameterError, match="min_confidence: expected a number from 0 to 1"):
        ProcessConfig(min_confidence=value).validate()


def test_a_tof_raster_translated_by_half_a_footprint_keeps_its_footprints():
    # a post with the backdrop's colour: only the ToF says where it is. The sensor is offset by
    # half a ToF pixel (6 px), so its footprints cover [12 k + 6, 12 k + 18) and the post, at
    # [66, 90), fills two of them exactly. Registered onto the aligned grid (cells [12 k, 12 k + 12))
    # every value would move by half a footprint; the raster's own footprints keep the post.
    from depthkey.pipeline import process_plate
    from depthkey.plate import Plate

    W, H, f = 192, 108, 12
    rng = np.random.default_rng(0)
    post = np.zeros((H, W), bool)
    post[:, 66:90] = True
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:] = (0.1, 0.2, 0.45)
    rgb += rng.normal(0, 0.004, rgb.shape).astype(np.float32)
    gt = np.where(post, 1.5, 3.0).astype(np.float32)
    cap = simulate_tof(gt, rgb, tof_size=(W // f, H // f), noise=0.0, offset=(0.5, 0.5), seed=0)
    assert cap.calib.model == "homography"
    res = process_plate(Plate(rgb=rgb, depth=cap.depth, calib=cap.calib, confidence=cap.confidence), ProcessConfig())
    wrong = np.abs(res.depth - gt) > 0.05
    assert wrong.sum() < 0.1 * post.sum()  # ~5 % (on the registered grid: ~45 %)
    assert res.labels.shape == (H, W) and res.confidence.shape == (H, W)
    # with a ToF lens distortion too the mapping is no translation: the RGB is resampled into the
    # ToF's geometry, and the post is kept as well (~5 %; on the registered grid: ~53 %)
    cap = simulate_tof(gt, rgb, tof_size=(W // f, H // f), noise=0.0, offset=(0.5, 0.5),
                       distortion=(-0.02, 0.0, 0.0, 0.0, 0.0), seed=0)
    assert cap.calib.tof_distortion is not None
    res = process_plate(Plate(rgb=rgb, depth=cap.depth, calib=cap.calib, confidence=cap.confidence), ProcessConfig())
    assert (np.abs(res.depth - gt) > 0.05).sum() < 0.1 * post.sum()
