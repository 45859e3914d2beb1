import numpy as np
import pytest

from depthkey import ParameterError, key_depth


def test_hard_key_is_binary_and_follows_depth():
    d = np.array([[0.5, 1.0, 1.5, 2.0, np.nan]], np.float32)
    k = key_depth(d, near=1.0, far=1.5)
    np.testing.assert_array_equal(k, [[0, 1, 1, 0, 0]])
    np.testing.assert_array_equal(key_depth(d, near=1.0, far=1.5, invert=True), [[1, 0, 0, 1, 1]])


def test_soft_key_trapezoid():
    d = np.array([[0.75, 1.0, 1.25, 2.0, 2.25, 2.5]], np.float32)
    k = key_depth(d, near=1.0, far=2.0, softness=0.5)
    np.testing.assert_allclose(k, [[0.5, 1, 1, 1, 0.5, 0]])


def test_garbage_and_holdout():
    d = np.ones((2, 2), np.float32)
    g = np.array([[1, 0], [1, 1]], np.float32)
    h = np.array([[0, 0], [1, 0]], np.float32)
    np.testing.assert_array_equal(key_depth(d, near=0.5, far=2, garbage=g, holdout=h), [[1, 0], [0, 1]])


@pytest.mark.parametrize("kw,match", [
    (dict(near=2.0, far=1.0), "near must be less than far"),
    (dict(near=-1.0, far=1.0), "must not be negative"),
    (dict(near=1.0, far=2.0, softness=-1), "softness"),
    (dict(near=float("nan"), far=2.0), "near must be a finite"),
])
def test_bad_parameters(kw, match):
    with pytest.raises(ParameterError, match=match):
        key_depth(np.ones((2, 2)), **kw)


# ---------------------------------------------------------------------------- anti-aliasing, mattes

from depthkey.errors import ParameterError as _PE  # noqa: E402
from depthkey.key import (  # noqa: E402
    antialias_matte,
    edge_coverage,
    finish_matte,
    label_edges,
    superpixel_means,
)

FG = np.array([0.8, 0.3, 0.1], np.float32)
BG = np.array([0.1, 0.2, 0.6], np.float32)


def disc_scene(W=64, H=48, seed=0, noise=0.002):
    """A disc 'actor' (1.5 m) in front of a wall (3 m): RGB with true (supersampled) edge
    coverage, per-pixel depth and labels (disc = 0, wall = 1 left / 2 right)."""
    rng = np.random.default_rng(seed)
    ss = 8
    sy, sx = np.mgrid[0:H * ss, 0:W * ss]
    inside = ((sx + 0.5) / ss - 30.3) ** 2 + ((sy + 0.5) / ss - 22.7) ** 2 < 14.2 ** 2
    cov = inside.reshape(H, ss, W, ss).mean(axis=(1, 3)).astype(np.float32)
    rgb = cov[..., None] * FG + (1 - cov[..., None]) * BG
    rgb = (rgb + rng.normal(0, noise, rgb.shape)).astype(np.float32)
    depth = np.where(cov >= 0.5, 1.5, 3.0).astype(np.float32)
    xx = np.arange(W)[None, :] + np.zeros((H, 1), int)
    labels = np.where(cov >= 0.5, 0, np.where(xx < 32, 1, 2)).astype(np.int32)
    return rgb, depth, labels, cov


def _rim(labels, key):
    """Pixels with a 4-neighbour of another label whose key differs."""
    rim = np.zeros(labels.shape, bool)
    for a, b, ka, kb, sa, sb in (
        (labels[:, :-1], labels[:, 1:], key[:, :-1], key[:, 1:], np.s_[:, :-1], np.s_[:, 1:]),
        (labels[:-1], labels[1:], key[:-1], key[1:], np.s_[:-1], np.s_[1:]),
    ):
        m = (a != b) & (ka != kb)
        rim[sa] |= m
        rim[sb] |= m
    return rim


def test_antialiased_key_is_binary_away_from_its_rim_and_estimates_coverage():
    rgb, depth, labels, cov = disc_scene()
    hard = key_depth(depth, near=1.0, far=2.0)
    aa = key_depth(depth, near=1.0, far=2.0, labels=labels, rgb=rgb)
    rim = _rim(labels, hard)
    assert rim.sum() > 50
    assert set(np.unique(aa[~rim])) <= {0.0, 1.0}
    np.testing.assert_array_equal(aa[~rim], hard[~rim])
    frac = (aa > 0) & (aa < 1)
    assert frac.any() and not (frac & ~rim).any()
    # the rim follows the true coverage much better than the hard key does
    err_hard = np.abs(hard - cov)[rim].mean()
    err_aa = np.abs(aa - cov)[rim].mean()
    assert err_aa < 0.35 * err_hard
    assert np.abs(aa - cov)[rim].max() < 0.1


def test_edge_coverage_is_the_projection_on_the_colour_line():
    labels = np.array([[0, 0, 0, 1, 1, 1]], np.int32)
    rgb = np.zeros((1, 6, 3), np.float32)
    rgb[0, :3] = FG
    rgb[0, 3:] = BG
    rgb[0, 2] = 0.3 * FG + 0.7 * BG  # a mixed pixel inside superpixel 0
    partner, pv = label_edges(labels, labels.astype(np.float32))
    np.testing.assert_array_equal(partner, [[-1, -1, 1, 0, -1, -1]])
    np.testing.assert_array_equal(pv[0, 2:4], [1, 0])
    means = np.stack([FG, BG])
    alpha = edge_coverage(rgb, labels, partner, means=means)
    np.testing.assert_allclose(alpha[0], [1, 1, 0.3, 1, 1, 1], atol=1e-6)
    # off the line: clipped to [0, 1]
    rgb[0, 2] = 2 * FG - BG
    assert edge_coverage(rgb, labels, partner, means=means)[0, 2] == 1.0
    # equal colours: undetermined -> the pixel keeps its own superpixel
    same = np.stack([FG, FG])
    assert edge_coverage(rgb, labels, partner, means=same)[0, 2] == 1.0


def test_superpixel_means_use_interior_pixels():
    labels = np.zeros((5, 5), np.int32)
    labels[:, 3:] = 1
    labels[0, 0] = -1
    rgb = np.zeros((5, 5, 3), np.float32)
    rgb[..., 0] = 1.0
    rgb[:, 2, 0] = 9.0  # label 0's rim column: not interior, ignored
    rgb[:, 3:, 0] = 2.0
    m = superpixel_means(rgb, labels)
    np.testing.assert_allclose(m[:, 0], [1.0, 2.0])  # label 1 has no interior pixel -> all pixels


def test_label_edges_threshold_unassigned_and_nan():
    labels = np.array([[0, 1, -1, 2]], np.int32)
    depth = np.array([[1.0, 1.2, 5.0, np.nan]], np.float32)
    partner, _ = label_edges(labels, depth, threshold=0.1)
    np.testing.assert_array_equal(partner, [[1, 0, -1, -1]])
    partner, _ = label_edges(labels, depth, threshold=0.5)
    np.testing.assert_array_equal(partner, [[-1, -1, -1, -1]])
    with pytest.raises(_PE, match="threshold"):
        label_edges(labels, depth, threshold=-1)


def test_any_matte_gets_the_same_outputs_as_a_depth_key():
    rgb, depth, labels, _ = disc_scene()
    raw = (depth < 2).astype(np.float32)  # e.g. an object key from 3D segments
    g = np.ones_like(raw)
    g[:, :5] = 0
    h = np.zeros_like(raw)
    h[:4] = 1
    kw = dict(labels=labels, rgb=rgb, garbage=g, holdout=h, invert=True)
    np.testing.assert_array_equal(finish_matte(raw, **kw), key_depth(depth, near=1.0, far=2.0, **kw))
    out = finish_matte(raw, labels=labels, rgb=rgb, garbage=g, holdout=h)
    assert np.all(out[:, :5] == 0) and np.all(out[:4] == 0)
    np.testing.assert_array_equal(antialias_matte(raw, labels=labels, rgb=rgb),
                                  finish_matte(raw, labels=labels, rgb=rgb))


def test_inputs_are_not_modified():
    rgb, depth, labels, _ = disc_scene()
    copies = [a.copy() for a in (rgb, depth, labels)]
    key_depth(depth, near=1.0, far=2.0, labels=labels, rgb=rgb, garbage=np.ones_like(depth))
    for a, b in zip((rgb, depth, labels), copies):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kw,match", [
    (dict(labels=np.zeros((2, 2), np.int32)), "labels and rgb must be given together"),
    (dict(rgb=np.zeros((2, 2, 3), np.float32)), "labels and rgb must be given together"),
    (dict(labels=np.zeros((3, 2), np.int32), rgb=np.zeros((2, 2, 3), np.float32)), "labels must have shape"),
    (dict(labels=np.zeros((2, 2), np.float32), rgb=np.zeros((2, 2, 3), np.float32)), "integer array"),
    (dict(labels=np.zeros((2, 2), np.int32), rgb=np.zeros((2, 2), np.float32)), "rgb must be an"),
    (dict(garbage=np.ones((3, 3))), "garbage matte must have shape"),
])
def test_bad_mattes(kw, match):
    with pytest.raises(ParameterError, match=match):
        key_depth(np.ones((2, 2), np.float32), near=0.5, far=2.0, **kw)


def test_negative_depths_are_refused():
    d = np.array([[1.0, -0.5], [np.nan, 2.0]], np.float32)
    with pytest.raises(ParameterError, match="negative depths"):
        key_depth(d, near=0.5, far=2.0)
