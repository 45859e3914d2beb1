"""Depth-image facet superpixels (Morris et al. 2016) and flying-sample detection."""

import numpy as np
import pytest

from depthkey.errors import ParameterError
from depthkey.facets import estimate_noise, facet_superpixels, flying_pixels
from depthkey.sim import simulate_tof


def _step(noise=0.0, seed=0, near=1.5, far=3.0, xe=101):
    W, H, f = 192, 108, 12
    gt = np.where(np.arange(W)[None, :] < xe, near, far).astype(np.float32) * np.ones((H, 1), np.float32)
    return simulate_tof(gt, tof_size=(W // f, H // f), noise=noise, seed=seed).depth


def _plane(h=30, w=40, noise=0.0, seed=0):
    i, j = np.mgrid[0:h, 0:w]
    z = 2.0 + 0.03 * j + 0.02 * i  # a steep slope: 3 cm and 2 cm per sample
    rng = np.random.default_rng(seed)
    return (z * (1 + noise * rng.standard_normal(z.shape))).astype(np.float32)


def test_estimate_noise_recovers_the_relative_noise():
    for sigma in (0.005, 0.02):
        z = _plane(noise=sigma, seed=1)
        assert abs(estimate_noise(z) - sigma) < 0.15 * sigma
    assert estimate_noise(_plane()) == pytest.approx(1e-4)  # noise-free: the floor
    z = _plane(noise=0.01)
    z[:, 20:] += 1.0  # a depth edge is an outlier of the second differences
    assert abs(estimate_noise(z) - 0.01) < 0.2 * 0.01


def test_facets_cover_planes_and_recover_their_slopes():
    z = _plane()
    fac = facet_superpixels(z, cell=5)
    assert (fac.labels >= 0).all()
    np.testing.assert_allclose(fac.planes[:, 1], 0.03, atol=1e-6)
    np.testing.assert_allclose(fac.planes[:, 2], 0.02, atol=1e-6)
    assert fac.labels.max() + 1 == len(fac.planes)


def test_facets_do_not_span_a_depth_jump():
    z = _step()
    fac = facet_superpixels(z)
    lab = fac.labels
    # the mixed column (8) is claimed by no facet; no facet holds samples of both sides
    assert (lab[:, 8] == -1).all()
    near = set(lab[:, :8].ravel()) - {-1}
    far = set(lab[:, 9:].ravel()) - {-1}
    assert not near & far


def test_flying_samples_of_a_step_are_exactly_the_mixed_column():
    for noise in (0.0, 0.01):
        fl = flying_pixels(_step(noise=noise, seed=2))
        assert fl[:, 8].all()
        assert not fl[:, :8].any() and not fl[:, 9:].any()


def test_a_steep_slope_is_not_flying():
    # every sample of a slope steeper than the threshold lies between its neighbours; the
    # continuation test keeps it (noise-free: all; at 3-4 noise stds per sample: but a few %)
    assert not flying_pixels(_plane()).any()
    z = _plane(noise=0.003, seed=3)
    assert flying_pixels(z).sum() <= 0.05 * z.size
    assert flying_pixels(z, continuation=2.5).sum() <= 0.01 * z.size


def test_invalid_samples_are_never_flying():
    z = _step()
    z[:, 8] = np.nan
    fl = flying_pixels(z)
    assert not fl.any()


def test_low_confidence_between_two_surfaces_is_flying():
    z = _step(xe=106)  # the mixed column is 10/12 near: close to the near surface
    conf = np.ones_like(z)
    conf[:, 8] = 0.1
    conf[:, 2] = 0.1  # low confidence inside a surface is not flying
    fl = flying_pixels(z, confidence=conf, min_confidence=0.5)
    assert fl[:, 8].all() and not fl[:, 2].any()


def test_flying_pixels_can_return_the_facets():
    z = _step()
    fl, fac = flying_pixels(z, return_facets=True)
    assert fac.labels.shape == z.shape
    # the facets are grown over the samples the first test left: none claims a flying one
    assert (fac.labels[fl] == -1).all()


def test_validation():
    with pytest.raises(ParameterError):
        facet_superpixels(np.zeros((2, 2), np.float32))
    with pytest.raises(ParameterError):
        facet_superpixels(np.zeros((5, 5), np.int32))
    with pytest.raises(ParameterError):
        facet_superpixels(_plane(), cell=0)
    with pytest.raises(ParameterError):
        flying_pixels(_plane(), confidence=np.ones((3, 3)))
    with pytest.raises(ParameterError):
        flying_pixels(np.full((5, 5), np.inf, np.float32))
    z = _plane()
    z0 = z.copy()
    facet_superpixels(z)
    flying_pixels(z)
    assert np.array_equal(z, z0)
