"""The superpixel ML upscaler (Hach et al. 2016): edges at the colour edge, no in-between depths."""

import numpy as np
import pytest

from depthkey.upscale import upscale
from depthkey.upscale.superpixel import superpixel_modes


def _offset_step(W=192, H=108, f=12, xe=101, near=1.5, far=3.0):
    """Colour edge at x = xe (not on a ToF footprint boundary); ToF sees the mixed pixel."""
    rng = np.random.default_rng(0)
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:, :xe] = (0.6, 0.25, 0.1)
    rgb[:, xe:] = (0.1, 0.2, 0.45)
    rgb += rng.normal(0, 0.004, rgb.shape).astype(np.float32)
    gt = np.where(np.arange(W)[None, :] < xe, near, far).astype(np.float32) * np.ones((H, 1), np.float32)
    from depthkey.sim import simulate_tof

    cap = simulate_tof(gt, rgb, tof_size=(W // f, H // f), noise=0.0)
    return rgb, cap.depth, gt


def test_modes_hand_computed():
    labels = np.array([[0, 0, 0, 1], [0, 0, 1, 1]])
    depth = np.array([[1.0, 1.0, 2.0, 3.0], [1.0, np.nan, 3.0, 3.0]], np.float32)
    est, share = superpixel_modes(labels, depth, bins=4)
    # label 0: votes 1,1,2,1 -> mode bin of 1.0 with 3 of 4 votes; label 1: 3,3,3 -> 3.0, all votes
    np.testing.assert_allclose(est, [1.0, 3.0])
    np.testing.assert_allclose(share, [0.75, 1.0])


@pytest.mark.parametrize("segmentation", ["slic"])
def test_offset_step_edge_lands_on_colour_edge(segmentation):
    rgb, tof, gt = _offset_step()
    # superpixels several ToF pixels wide (the paper's regime): the modal depth is the plateau's
    d = upscale(rgb, tof, method="superpixel", segmentation=segmentation, n_segments=16)
    # the mixed ToF column produced in-between depths ...
    assert ((tof > 1.6) & (tof < 2.9)).any()
    # ... but the superpixel result has none: every pixel is one of the two planes
    assert np.all((np.abs(d - 1.5) < 0.02) | (np.abs(d - 3.0) < 0.02))
    # and the edge sits at the colour edge (x = 101) within a pixel on every row
    edge = np.argmax(d > 2.25, axis=1)
    assert np.all(np.abs(edge - 101) <= 1), np.unique(edge)


def test_invalid_samples_never_leak():
    rgb, tof, _ = _offset_step()
    tof = tof.copy()
    tof[3:5, 2:4] = np.nan
    d = upscale(rgb, tof, method="superpixel", n_segments=16)
    assert np.all(np.isfinite(d))
    assert np.all((np.abs(d - 1.5) < 0.02) | (np.abs(d - 3.0) < 0.02))


def test_given_labels_and_bins_validation():
    rgb, tof, _ = _offset_step()
    labels = np.zeros(rgb.shape[:2], np.int32)
    labels[:, 101:] = 1
    d = upscale(rgb, tof, method="superpixel", labels=labels, bins=64)
    assert abs(d[0, 0] - 1.5) < 0.02 and abs(d[0, -1] - 3.0) < 0.02
    from depthkey.errors import ParameterError

    with pytest.raises(ParameterError):
        upscale(rgb, tof, method="superpixel", bins=1)
    with pytest.raises(ParameterError):
        upscale(rgb, tof, method="superpixel", labels=labels[:10])
