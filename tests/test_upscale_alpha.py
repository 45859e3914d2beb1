"""The edge alpha of the superpixel upscaler (depthkey.upscale._alpha): near-side edge pixels
mostly of the far side's colour are given back to the far surface."""

import numpy as np
import pytest

from depthkey.errors import ParameterError
from depthkey.upscale import upscale
from depthkey.upscale._alpha import alpha_edges

F = np.array([0.8, 0.2, 0.1], np.float32)  # the near side's colour
B = np.array([0.1, 0.3, 0.6], np.float32)  # the far side's
K = 0.02  # noise tolerance per metre


def _step(share, *, H=6, W=12, edge=6, col=None):
    """Near (1 m, colour F) left of ``edge``, far (2 m, colour B) from it on; column ``col``
    (default ``edge - 1``, the near side's last) has the colour ``share F + (1 - share) B``."""
    col = edge - 1 if col is None else col
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:, :edge] = F
    rgb[:, edge:] = B
    rgb[:, col] = share * F + (1 - share) * B
    out = np.full((H, W), 2.0, np.float32)
    out[:, :edge] = 1.0
    labels = np.where(np.arange(W) < edge, 0, 1).astype(np.int32)[None].repeat(H, 0)
    conf = np.where(np.arange(W) < edge, 0.9, 0.4).astype(np.float32)[None].repeat(H, 0)
    return rgb, out, labels, conf


def test_mostly_far_coloured_near_pixel_goes_to_the_far_surface():
    rgb, out, labels, conf = _step(0.3)
    n = alpha_edges(out, rgb, K, labels=labels, conf=conf)
    assert n == 6
    assert (out[:, 5] == 2.0).all() and (labels[:, 5] == 1).all() and (conf[:, 5] == np.float32(0.4)).all()
    assert (out[:, :5] == 1.0).all() and (out[:, 6:] == 2.0).all()  # nothing else moves
    assert (labels[:, :5] == 0).all() and (conf[:, :5] == np.float32(0.9)).all()


@pytest.mark.parametrize("threshold, moves", [(0.25, False), (0.35, True), (0.5, True)])
def test_the_share_is_measured_against_the_threshold(threshold, moves):
    """The pixel is 30 % the near side's colour: it moves exactly when that is below the threshold."""
    rgb, out, _, _ = _step(0.3)
    alpha_edges(out, rgb, K, threshold=threshold)
    assert (out[:, 5] == (2.0 if moves else 1.0)).all()


def test_mostly_near_coloured_pixels_stay():
    rgb, out, _, _ = _step(0.7)
    before = out.copy()
    assert alpha_edges(out, rgb, K) == 0
    np.testing.assert_array_equal(out, before)


def test_only_the_near_side_gives_pixels_up():
    """The far side's first column carries 80 % of the near side's colour: it stays far unless
    ``grow`` re-decides the far side too."""
    rgb, out, _, _ = _step(0.8, col=6)
    alpha_edges(out, rgb, K)
    assert (out[:, 6] == 2.0).all()
    alpha_edges(out, rgb, K, grow=0.5)
    assert (out[:, 6] == 1.0).all()
    assert (out[:, 7:] == 2.0).all()


def test_exposure_does_not_change_the_decision():
    for gain in (1e-3, 1.0, 1e3):
        rgb, out, _, _ = _step(0.3)
        alpha_edges(out, rgb * np.float32(gain), K)
        assert (out[:, 5] == 2.0).all(), gain


def test_sides_too_alike_in_colour_decide_nothing():
    rgb, out, _, _ = _step(0.3)
    rgb[:, 6:] = F * np.float32(1.01)  # the far side 1 % brighter: below the contrast
    rgb[:, 5] = F * np.float32(1.007)
    assert alpha_edges(out, rgb, K) == 0


def test_no_depth_step_no_change():
    """A colour edge without a depth edge (texture) and a step within the noise: nothing moves."""
    rgb, out, _, _ = _step(0.3)
    flat = np.full(out.shape, 1.0, np.float32)
    assert alpha_edges(flat, rgb, K) == 0
    small = np.where(out > 1.5, 1.015, 1.0).astype(np.float32)  # 1.5 cm under the 2 cm tolerance
    assert alpha_edges(small, rgb, K) == 0


def test_the_reference_colours_must_lie_on_the_two_surfaces():
    """The colour two pixels out on the far side belongs to a third surface: no measurement."""
    rgb, out, _, _ = _step(0.3, W=12, edge=6)
    out[:, 7:] = 3.0  # only column 6 is at 2 m: B would be read at 3 m
    assert alpha_edges(out, rgb, K) == 0


def test_nan_depths_are_neither_edges_nor_references():
    rgb, out, _, _ = _step(0.3)
    out[:, 7] = np.nan  # B of the edge pixels is undefined
    assert alpha_edges(out, rgb, K) == 0
    assert np.isnan(out[:, 7]).all() and (out[:, 5] == 1.0).all()
    rgb, out, _, _ = _step(0.3)
    out[:, 6] = np.nan  # no farther neighbour, only a hole
    assert alpha_edges(out, rgb, K) == 0


def test_decisions_read_the_painted_depths_jacobi():
    """Two near-side columns, both mostly background: only the one at the edge moves (one pass
    moves an edge by one pixel at most)."""
    rgb, out, _, _ = _step(0.3)
    rgb[:, 4] = 0.3 * F + 0.7 * B
    alpha_edges(out, rgb, K)
    assert (out[:, 5] == 2.0).all() and (out[:, 4] == 1.0).all()


def _plate(share):
    """A bright near board (1.5 m) on the left of a dark backdrop (3 m), 64 x 96 pixels, ToF
    8 x 12 with the step at pixel column 48; column 48 is the edge pixel, ``share`` of the
    board's colour in linear light. The labels put column 48 with the board."""
    H, W = 64, 96
    rgb = np.full((H, W, 3), 0.02, np.float32)
    rgb[:, :48] = 0.8
    rgb[:, 48] = share * 0.8 + (1 - share) * 0.02
    depth = np.full((8, 12), 3.0, np.float32)
    depth[:, :6] = 1.5
    cols = np.minimum(np.arange(W) // 8, 11)
    cols[48] = 5  # the board's superpixel column
    labels = (np.arange(H)[:, None] // 8) * 12 + cols[None, :]
    return rgb, depth, labels.astype(np.int32)


def test_upscale_gives_the_edge_pixel_back_where_lab_would_keep_it():
    """45 % of the bright board's colour in linear light is nearer the board in L*a*b* (L* 67
    between 92 and 16), so the Lab-based steps keep it there; its linear share puts it behind."""
    rgb, depth, labels = _plate(0.45)
    given = labels.copy()
    off, lab_off = upscale(rgb, depth, method="superpixel", labels=labels, edge_alpha=None, return_labels=True)
    on, lab_on, conf = upscale(rgb, depth, method="superpixel", labels=labels, return_labels=True,
                               return_confidence=True)
    np.testing.assert_array_equal(labels, given)  # the caller's labels are not modified
    assert np.allclose(off[:, 48], 1.5, atol=1e-3)
    assert np.allclose(on[:, 48], 3.0, atol=1e-3)
    assert (lab_on[:, 48] == lab_on[:, 49]).all() and (lab_off[:, 48] == lab_off[:, 47]).all()
    assert (conf[:, 48] == conf[:, 49]).all()
    np.testing.assert_array_equal(on[:, :48], off[:, :48])
    np.testing.assert_array_equal(on[:, 49:], off[:, 49:])
    # no in-between depth anywhere
    assert ((np.abs(on - 1.5) < 0.01) | (np.abs(on - 3.0) < 0.01)).all()


def test_upscale_keeps_an_edge_pixel_mostly_of_the_board():
    rgb, depth, labels = _plate(0.7)
    on = upscale(rgb, depth, method="superpixel", labels=labels)
    assert np.allclose(on[:, 48], 1.5, atol=1e-3)


def test_preview_labels_follow_the_moved_pixels():
    """The preview segments at half resolution, where the board's last column (30 % its colour)
    joins the board; its returned (full-raster) labels follow each moved pixel to the
    superpixel whose depth it took."""
    rng = np.random.default_rng(3)
    H, W = 90, 160
    rgb = np.full((H, W, 3), 0.03, np.float32)
    rgb[20:70, 30:89] = 0.7
    rgb[20:70, 89] = 0.3 * 0.7 + 0.7 * 0.03  # mostly backdrop, paired with the board at half resolution
    rgb += rng.normal(0, 0.003, rgb.shape).astype(np.float32)
    depth = np.full((9, 16), 3.0, np.float32)
    depth[2:7, 3:9] = 1.5
    off = upscale(rgb, depth, method="superpixel", preview=True, edge_alpha=None)
    out, lab = upscale(rgb, depth, method="superpixel", preview=True, return_labels=True)
    assert (np.abs(out - off) > 0.5).sum() > 0  # some edge pixels moved
    near = out < 2.2
    for k in np.unique(lab):  # every superpixel is painted on one surface only
        v = near[lab == k]
        assert v.all() or not v.any(), k


@pytest.mark.parametrize("value", [0, -0.5, 1.5, float("nan"), "x"])
def test_bad_edge_alpha(value):
    rgb, depth, labels = _plate(0.45)
    with pytest.raises(ParameterError, match="edge_alpha"):
        upscale(rgb, depth, method="superpixel", edge_alpha=value)
