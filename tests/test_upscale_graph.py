"""The superpixel-graph surfaces of the superpixel upscaler (depthkey.upscale._graph)."""

import numpy as np

from depthkey.upscale._graph import graph_surfaces
from depthkey.upscale.superpixel import _raster_stats


def label_neighbours(labels):
    """The 4-adjacency lists of a label map, as the superpixel upscaler builds them."""
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    H, W = labels.shape
    out = _raster_stats(labels, int(labels.max()) + 1, np.zeros((H, W, 3), np.float32),
                        np.arange(W), np.arange(H), False, True, 32, 2, np.zeros((1, 1), np.uint8))
    return out[4], out[5]


def _grid_labels(ny, nx, s):
    """ny x nx square superpixels of s x s pixels, labels row by row."""
    return np.kron(np.arange(ny * nx).reshape(ny, nx), np.ones((s, s), int)).astype(np.int32)


def _pairs(neighbours):
    nb, n_nb = neighbours
    return [(i, int(nb[i, t])) for i in range(len(n_nb)) for t in range(n_nb[i])]


def _render(labels, z, gx, gy, cx, cy):
    yy, xx = np.mgrid[0:labels.shape[0], 0:labels.shape[1]] + 0.5
    return z[labels] + gx[labels] * (xx - cx[labels]) + gy[labels] * (yy - cy[labels])


def test_label_neighbours_hand_computed():
    labels = np.array([[0, 0, 1],
                       [2, 3, 1],
                       [2, 3, 3]], np.int32)
    pairs = _pairs(label_neighbours(labels))
    got = {(a, b) for a, b in pairs if a < b}
    assert got == {(0, 1), (0, 2), (0, 3), (1, 3), (2, 3)}
    assert len(pairs) == 2 * 5  # each pair once per side: the lists are symmetric
    assert set(pairs) == {(b, a) for a, b in pairs}


def _centres(labels):
    n = labels.max() + 1
    yy, xx = np.mgrid[0:labels.shape[0], 0:labels.shape[1]]
    cnt = np.bincount(labels.ravel(), minlength=n).astype(float)
    cx = np.bincount(labels.ravel(), (xx + 0.5).ravel(), n) / cnt
    cy = np.bincount(labels.ravel(), (yy + 0.5).ravel(), n) / cnt
    return cx, cy, cnt


def test_noisy_plane_is_smoothed_and_a_step_stays_hard():
    # 12 x 12 superpixels of 8 px: the left half a slanted plane z = 2 + 0.001 x with noise,
    # the right half a wall 1 m behind; the noise tolerance 1.5 cm
    labels = _grid_labels(12, 12, 8)
    cx, cy, cnt = _centres(labels)
    rng = np.random.default_rng(3)
    left = cx < 48
    truth = np.where(left, 2.0 + 0.001 * cx, 3.0)
    noisy = truth + rng.normal(0, 0.005, truth.shape)
    z, gx, gy, zlo, zhi = graph_surfaces(noisy, cx, cy, cnt, label_neighbours(labels), 0.015, iterations=1)
    out = _render(labels, z, gx, gy, cx, cy)
    yy, xx = np.mgrid[0:96, 0:96]
    gt = np.where(xx + 0.5 < 48, 2.0 + 0.001 * (xx + 0.5), 3.0)
    before = _render(labels, noisy, np.zeros_like(z), np.zeros_like(z), cx, cy)
    err_after = np.sqrt(np.mean((out - gt) ** 2))
    err_before = np.sqrt(np.mean((before - gt) ** 2))
    assert err_after < 0.6 * err_before
    # hard edge: no depth between the surfaces (2.05 .. 2.95) anywhere
    assert not ((out > 2.1) & (out < 2.9)).any()
    # interior slopes recovered (x slope 0.001 per pixel, none in y)
    inner = left & (cx > 12) & (cx < 36) & (cy > 12) & (cy < 84)
    assert abs(np.median(gx[inner]) - 0.001) < 3e-4 and abs(np.median(gy[inner])) < 3e-4
    assert (zlo <= z + 1e-12).all() and (z <= zhi + 1e-12).all()


def test_unknown_superpixels_neither_give_nor_take():
    labels = _grid_labels(3, 3, 4)
    cx, cy, cnt = _centres(labels)
    depth = np.full(9, 2.0)
    depth[4] = np.nan
    z, gx, gy, _, _ = graph_surfaces(depth, cx, cy, cnt, label_neighbours(labels), 0.01, iterations=3)
    assert np.isnan(z[4]) and np.allclose(np.delete(z, 4), 2.0)
    assert np.allclose(gx[np.isfinite(z)], 0) and np.allclose(gy[np.isfinite(z)], 0)


def test_result_does_not_depend_on_label_order():
    # the same superpixels numbered in another order give the same planes (every fit reads the
    # smoothed depths, never a plane fitted earlier in the same pass)
    labels = _grid_labels(6, 6, 6)
    cx, cy, cnt = _centres(labels)
    rng = np.random.default_rng(5)
    depth = 2.0 + 0.002 * cx + 0.001 * cy + rng.normal(0, 0.003, cx.shape)
    ref = graph_surfaces(depth, cx, cy, cnt, label_neighbours(labels), 0.02, iterations=2)
    perm = rng.permutation(labels.max() + 1)  # old label i becomes perm[i]
    inv = np.argsort(perm)
    relabelled = perm[labels].astype(np.int32)
    got = graph_surfaces(depth[inv], cx[inv], cy[inv], cnt[inv], label_neighbours(relabelled), 0.02, iterations=2)
    for a, b in zip(ref, got):
        np.testing.assert_allclose(b[perm], a, rtol=0, atol=1e-12)


def test_colour_weights_hand_computed():
    # two superpixels side by side, 1 cm apart (within the 2 cm tolerance), 8 L*a*b* units apart
    # in colour: one Jacobi step gives each (z_own + w z_other) / (1 + w), w = exp(-8^2 / (2 8^2))
    labels = _grid_labels(1, 2, 4)
    cx, cy, cnt = _centres(labels)
    depth = np.array([2.0, 2.01])
    colour = np.array([[50.0, 0.0, 0.0], [50.0, 8.0, 0.0]])
    z, *_ = graph_surfaces(depth, cx, cy, cnt, label_neighbours(labels), 0.02, iterations=1, planes=False,
                           colour=colour, colour_sigma=8.0)
    w = np.exp(-0.5)
    np.testing.assert_allclose(z, [(2.0 + w * 2.01) / (1 + w), (2.01 + w * 2.0) / (1 + w)], rtol=0, atol=1e-12)
    plain, *_ = graph_surfaces(depth, cx, cy, cnt, label_neighbours(labels), 0.02, iterations=1, planes=False)
    np.testing.assert_allclose(plain, [2.005, 2.005], rtol=0, atol=1e-12)


def test_a_hole_of_its_own_colour_is_not_smoothed_into_its_surround():
    # a flat board at 2.0 m with a 2 x 2-superpixel hole 2 cm behind it, within the 3 cm
    # tolerance: without colour the diffusion pulls the hole towards the board; with the hole's
    # own colour (40 units away) it stays; in one colour the colour term changes nothing
    labels = _grid_labels(6, 6, 8)
    cx, cy, cnt = _centres(labels)
    hole = (cx > 16) & (cx < 32) & (cy > 16) & (cy < 32)
    depth = np.where(hole, 2.02, 2.0)
    nbs = label_neighbours(labels)
    colour = np.zeros((36, 3))
    colour[:, 0] = 50.0
    colour[hole, 0] = 90.0
    plain = graph_surfaces(depth, cx, cy, cnt, nbs, 0.03, iterations=2)
    assert (np.abs(plain[0][hole] - 2.02) > 0.004).all()  # pulled by at least 4 mm
    z, gx, gy, _, _ = graph_surfaces(depth, cx, cy, cnt, nbs, 0.03, iterations=2, colour=colour)
    out = _render(labels, z, gx, gy, cx, cy)
    np.testing.assert_allclose(out[np.kron(hole.reshape(6, 6), np.ones((8, 8), bool))], 2.02, atol=1e-5)
    np.testing.assert_allclose(out[~np.kron(hole.reshape(6, 6), np.ones((8, 8), bool))], 2.0, atol=1e-5)
    same = graph_surfaces(depth, cx, cy, cnt, nbs, 0.03, iterations=2, colour=np.full((36, 3), 50.0))
    for a, b in zip(plain, same):
        np.testing.assert_array_equal(a, b)


def test_colour_weight_grows_with_the_depth_difference():
    # neighbours 5 mm apart under a 2 cm tolerance: a quarter of it, half of the ramp (half the
    # tolerance), so the colour weight w counts half: 1 - 0.5 (1 - w); with colour_ramp=0 in full
    labels = _grid_labels(1, 2, 4)
    cx, cy, cnt = _centres(labels)
    depth = np.array([2.0, 2.005])
    colour = np.array([[50.0, 0.0, 0.0], [50.0, 8.0, 0.0]])
    nbs = label_neighbours(labels)
    w = np.exp(-0.5)
    for ramp, c in ((0.5, 1 - 0.5 * (1 - w)), (0.0, w)):
        z, *_ = graph_surfaces(depth, cx, cy, cnt, nbs, 0.02, iterations=1, planes=False, colour=colour,
                               colour_ramp=ramp)
        np.testing.assert_allclose(z, [(2.0 + c * 2.005) / (1 + c), (2.005 + c * 2.0) / (1 + c)], rtol=0, atol=1e-12)
