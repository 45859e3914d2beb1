"""The superpixel ML upscaler (Hach et al. 2016) and its extensions: edges at the colour edge,
no in-between depths, planes stay planes, invalid samples never leak."""

import numpy as np
import pytest

from depthkey.errors import ParameterError
from depthkey.sim import simulate_tof
from depthkey.upscale import upscale
from depthkey.upscale.interp import base_depth
from depthkey.upscale.superpixel import PAPER, SPLIT_FOOTPRINTS, fast_lab, superpixel_modes

NEAR, FAR = 1.5, 3.0


def _offset_step(W=192, H=108, f=12, xe=101, near=NEAR, far=FAR, noise=0.0, seed=0):
    """Colour edge at x = xe (not on a ToF footprint boundary); ToF sees the mixed pixel."""
    rng = np.random.default_rng(seed)
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:, :xe] = (0.6, 0.25, 0.1)
    rgb[:, xe:] = (0.1, 0.2, 0.45)
    rgb += rng.normal(0, 0.004, rgb.shape).astype(np.float32)
    gt = np.where(np.arange(W)[None, :] < xe, near, far).astype(np.float32) * np.ones((H, 1), np.float32)
    cap = simulate_tof(gt, rgb, tof_size=(W // f, H // f), noise=noise, seed=seed)
    return rgb, cap.depth, gt


def _in_between(d, tol):
    return ~((np.abs(d - NEAR) < tol) | (np.abs(d - FAR) < tol))


def _edge_error(d, xe):
    return np.abs(np.argmax(d > 0.5 * (NEAR + FAR), axis=1) - xe)


def test_modes_hand_computed():
    labels = np.array([[0, 0, 0, 1], [0, 0, 1, 1]])
    depth = np.array([[1.0, 1.0, 2.0, 3.0], [1.0, np.nan, 3.0, 3.0]], np.float32)
    est, share = superpixel_modes(labels, depth, bins=4)
    # label 0: votes 1,1,2,1 -> mode bin of 1.0 with 3 of 4 votes; label 1: 3,3,3 -> 3.0, all votes
    np.testing.assert_allclose(est, [1.0, 3.0])
    np.testing.assert_allclose(share, [0.75, 1.0])


@pytest.mark.parametrize("settings", [{}, PAPER], ids=["default", "paper"])
def test_offset_step_edge_lands_on_colour_edge(settings):
    rgb, tof, gt = _offset_step()
    # superpixels several ToF pixels wide (the paper's regime): the modal depth is the plateau's
    d = upscale(rgb, tof, method="superpixel", n_segments=16, **settings)
    # the mixed ToF column produced in-between depths ...
    assert ((tof > 1.6) & (tof < 2.9)).any()
    # ... but the superpixel result has none: every pixel is one of the two planes
    assert not _in_between(d, 0.02).any()
    # and the edge sits at the colour edge (x = 101) within a pixel on every row
    assert _edge_error(d, 101).max() <= 1


@pytest.mark.parametrize("noise", [0.0, 0.01])
@pytest.mark.parametrize("xe", [97, 101, 106])
def test_small_superpixels_no_in_between_depths(xe, noise):
    # superpixels of one ToF pixel (12x12 px): the paper's vote is captured by the mixed
    # footprint; with the extensions the edge is at the colour edge with no in-between depth
    rgb, tof, gt = _offset_step(xe=xe, noise=noise)
    n = tof.size
    tol = 0.02 if noise == 0 else 0.15
    d = upscale(rgb, tof, method="superpixel", n_segments=n)
    assert not _in_between(d, tol).any()
    assert _edge_error(d, xe).max() <= (1 if noise == 0 else 2)
    paper = upscale(rgb, tof, method="superpixel", n_segments=n, **PAPER)
    assert _in_between(paper, tol).sum() > 100


def test_each_extension_alone_keeps_the_edge_hard():
    rgb, tof, _ = _offset_step(xe=101)
    for switch in (dict(votes="native"), dict(reject_flying=True), dict(ambiguous="split"), dict(surface="plane"),
                   dict(neighbours=0.5), dict(votes="native", reject_flying=True)):
        d = upscale(rgb, tof, method="superpixel", n_segments=16, **{**PAPER, **switch})
        assert not _in_between(d, 0.02).any(), switch


@pytest.mark.parametrize("segmentation", ["slic", "seeds", "ers", "crs"])
def test_every_segmentation_engine(segmentation):
    rgb, tof, _ = _offset_step(noise=0.01)
    d = upscale(rgb, tof, method="superpixel", segmentation=segmentation, n_segments=144)
    assert not _in_between(d, 0.15).any()
    if segmentation != "seeds":  # SEEDS' block grid does not follow this edge to the pixel
        assert _edge_error(d, 101).max() <= 1


def _slanted_plane(noise=0.01, seed=1):
    H, W, f = 216, 384, 12
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    gt = (2.0 + 0.002 * xx + 0.0015 * yy).astype(np.float32)  # 2.0 .. 3.1 m
    rgb = (0.3 + 0.1 * rng.random((H, W, 3))).astype(np.float32)  # texture, no edges
    cap = simulate_tof(gt, rgb, tof_size=(W // f, H // f), noise=noise, seed=seed)
    inner = np.zeros((H, W), bool)
    inner[f:-f, f:-f] = True
    sample_noise = float(np.nanstd(cap.depth - gt[f // 2::f, f // 2::f]))
    return rgb, cap.depth, gt, inner, sample_noise


@pytest.mark.parametrize("surface", ["graph", "plane"])
def test_slanted_plane_stays_a_plane(surface):
    rgb, tof, gt, inner, sample_noise = _slanted_plane()
    d = upscale(rgb, tof, method="superpixel", surface=surface)
    res = (d - gt)[inner]
    # the residual is within the noise of the plane fit (well below one sample's noise) ...
    assert np.sqrt(np.mean(res**2)) < 0.5 * sample_noise
    # ... without steps: (all but a superpixel dominated by a 4-sigma noise sample) within
    # two sample noise stds of the plane
    assert np.percentile(np.abs(res), 99.5) < 2 * sample_noise
    # the constant surface puts a staircase into it
    c = upscale(rgb, tof, method="superpixel", surface="constant")
    assert np.sqrt(np.mean(((c - gt)[inner]) ** 2)) > 1.5 * np.sqrt(np.mean(res**2))


def test_noise_free_plane_is_exact():
    rgb, tof, gt, inner, _ = _slanted_plane(noise=0.0)
    d = upscale(rgb, tof, method="superpixel", surface="plane")
    assert np.abs(d - gt)[inner].max() < 2e-3
    # the graph surfaces join neighbours only within the noise tolerance (2 mm at least): on a
    # noise-free slope rising more than that per superpixel they keep the modes (a staircase)
    g = upscale(rgb, tof, method="superpixel", surface="graph")
    c = upscale(rgb, tof, method="superpixel", surface="constant")
    assert np.allclose(g[inner], c[inner], atol=1e-4)


@pytest.mark.parametrize("settings", [{}, PAPER], ids=["default", "paper"])
def test_invalid_samples_never_leak(settings):
    rgb, tof, _ = _offset_step()
    tof = tof.copy()
    tof[3:5, 2:4] = np.nan  # inside the near plane
    tof[2:6, 8] = np.nan  # the mixed column itself: its hole filling would mix both sides
    d = upscale(rgb, tof, method="superpixel", n_segments=16, **settings)
    assert np.all(np.isfinite(d))
    assert not _in_between(d, 0.02).any()


def test_region_without_data_is_nan_and_has_no_confidence():
    rgb, tof, _ = _offset_step()
    tof = tof.copy()
    tof[:, 12:] = np.nan  # beyond hole_radius = 2 samples from any valid one
    d, conf = upscale(rgb, tof, method="superpixel", hole_radius=2, return_confidence=True)
    assert np.isnan(d[:, 15 * 12:]).all()
    assert (conf[:, 15 * 12:] == 0).all()
    assert np.isfinite(d[:, :8 * 12]).all()


def test_paper_path_is_the_histogram_mode_of_the_base():
    rgb, tof, _ = _offset_step(noise=0.01)
    labels = (np.arange(rgb.shape[1])[None, :] // 20 + 10 * (np.arange(rgb.shape[0])[:, None] // 27)).astype(np.int32)
    lo, hi = float(np.nanmin(tof)), float(np.nanmax(tof))
    base = base_depth(tof, rgb.shape[:2])[0]
    base = np.where((base >= lo) & (base <= hi), base, np.nan)  # the cubic overshoot is no vote
    for bins in (64, 1024):
        d = upscale(rgb, tof, method="superpixel", labels=labels, bins=bins, **PAPER)
        est, _ = superpixel_modes(labels, base, bins=bins, value_range=(lo, hi))
        np.testing.assert_allclose(d, est[labels], atol=1e-6)


def test_bimodal_superpixel_is_split_at_the_colour_edge():
    rgb, tof, _ = _offset_step(noise=0.0)
    H, W = rgb.shape[:2]
    x = np.arange(W)[None, :] * np.ones((H, 1), int)
    labels = np.where(x < 84, 0, np.where(x < 120, 1, 2)).astype(np.int32)  # 1 straddles x = 101
    d = upscale(rgb, tof, method="superpixel", labels=labels, ambiguous="split")
    assert _edge_error(d, 101).max() <= 1
    assert not _in_between(d, 0.02).any()
    for mode in ("off", "grow"):  # grow only fills superpixels without votes (and no pixel edges)
        one = upscale(rgb, tof, method="superpixel", labels=labels, ambiguous=mode, refine_edges=0, coverage=False,
                    gaps=False)
        assert len(np.unique(one[:, 84:120].round(3))) == 1, mode  # one value for the superpixel
    # the default, "auto", splits superpixels this large (48 ToF pixels each)
    np.testing.assert_array_equal(upscale(rgb, tof, method="superpixel", labels=labels), d)


def test_pixel_edges_move_to_the_colour_edge():
    # the superpixel boundary is 2 px left of the colour edge (x = 101): the right superpixel's
    # first two columns have the near plane's colour but carry the far surface
    rgb, tof, _ = _offset_step(noise=0.0)
    H, W = rgb.shape[:2]
    x = np.arange(W)[None, :] * np.ones((H, 1), int)
    labels = np.where(x < 99, 0, 1).astype(np.int32)
    before = labels.copy()
    off = upscale(rgb, tof, method="superpixel", labels=labels, refine_edges=0, coverage=False, gaps=False)
    assert (_edge_error(off, 101) == 2).all()
    d, lab_out, conf = upscale(rgb, tof, method="superpixel", labels=labels, return_labels=True, return_confidence=True)
    assert (_edge_error(d, 101) == 0).all()  # two passes (the default): two pixels
    assert not _in_between(d, 0.02).any()
    np.testing.assert_array_equal(lab_out, np.where(x < 101, 0, 1))  # the pixels joined superpixel 0
    np.testing.assert_array_equal(conf[:, 99:101], conf[:, 98:99].repeat(2, 1))  # and took its confidence
    np.testing.assert_array_equal(labels, before)  # the caller's labels are not modified
    one = upscale(rgb, tof, method="superpixel", labels=labels, refine_edges=1, coverage=False, gaps=False)
    assert (_edge_error(one, 101) == 1).all()  # one pixel per pass


def test_refine_edges_parameter():
    rgb, tof, _ = _offset_step(noise=0.01)
    for bad in (-1, 1.5, 9, "2"):
        with pytest.raises(ParameterError, match="refine_edges"):
            upscale(rgb, tof, method="superpixel", refine_edges=bad)
    with pytest.raises(ParameterError, match="refine_edges.*scale=1"):
        upscale(rgb, tof, method="superpixel", scale=2, refine_edges=1)
    fast = upscale(rgb, tof, method="superpixel", preview=True)  # the preview leaves it out
    np.testing.assert_array_equal(fast, upscale(rgb, tof, method="superpixel", preview=True, refine_edges=0))


def test_auto_does_not_split_superpixels_of_one_tof_pixel():
    rgb, tof, _ = _offset_step(noise=0.0)
    H, W = rgb.shape[:2]
    y, x = np.mgrid[0:H, 0:W]
    labels = ((y // 12) * (W // 12) + x // 12).astype(np.int32)  # one per ToF pixel; 96..108 straddles x = 101
    assert tof.size < SPLIT_FOOTPRINTS * (int(labels.max()) + 1)
    # on the paper's base votes the straddling superpixels are bimodal, and "split" splits them
    out = {m: upscale(rgb, tof, method="superpixel", labels=labels, **dict(PAPER, ambiguous=m))
           for m in ("auto", "grow", "split")}
    assert not np.array_equal(out["split"], out["grow"])
    np.testing.assert_array_equal(out["auto"], out["grow"])


def test_superpixel_without_votes_takes_its_most_similar_neighbour():
    rgb, tof, _ = _offset_step(noise=0.0)
    tof = tof.copy()
    H, W = rgb.shape[:2]
    tof[:, 2:10] = np.nan  # a hole, x = 24..120, mostly over the near plane
    labels = np.zeros((H, W), np.int32)
    labels[:, 101:] = 1
    labels[20:80, 30:80] = 2  # inside the hole, in the far plane's colour, and linked to the
    labels[20:26, 80:115] = 2  # far superpixel by a strip that stays inside the hole
    rgb[labels == 2] = rgb[50, 150]
    # "off": the mode of the hole-filled samples, which the near plane's samples fill
    d = upscale(rgb, tof, method="superpixel", labels=labels, hole_radius=8, **PAPER)
    assert np.allclose(d[50, 50], NEAR, atol=0.02)
    for mode in ("grow", "split"):  # the surface of the measured neighbour of its colour
        d, conf = upscale(rgb, tof, method="superpixel", labels=labels, return_confidence=True, hole_radius=8,
                          **dict(PAPER, ambiguous=mode))
        assert np.allclose(d[50, 50], FAR, atol=0.02), mode
        assert conf[50, 50] == 0.0
        assert np.isfinite(d).all()
    d = upscale(rgb, tof, method="superpixel", labels=labels, hole_radius=8)  # default: neighbour support too
    assert np.allclose(d[50, 50], FAR, atol=0.02)


def test_confidence_is_the_share_of_the_winning_mode():
    rgb, tof, _ = _offset_step(noise=0.0)
    d, labels, conf = upscale(rgb, tof, method="superpixel", n_segments=16, return_labels=True,
                              return_confidence=True)
    assert conf.shape == d.shape and conf.dtype == np.float32
    assert conf.min() >= 0.0 and conf.max() <= 1.0
    assert np.allclose(conf[:, :60], 1.0)  # interior superpixels: every vote in the mode
    assert conf[:, 90:112].min() < 1.0  # the flying column's votes disagree
    _, conf_p = upscale(rgb, tof, method="superpixel", n_segments=16, return_confidence=True, **PAPER)
    assert np.allclose(conf_p[:, :60], 1.0)


def test_confidence_of_the_sensor_rejects_mixed_samples():
    rgb, tof, _ = _offset_step(noise=0.0)
    conf = np.ones_like(tof)
    conf[:, 8] = 0.2  # the mixed column, as the phasor coherence reports it
    d = upscale(rgb, tof, method="superpixel", confidence=conf, n_segments=tof.size)
    assert not _in_between(d, 0.02).any()
    with pytest.raises(ParameterError):
        upscale(rgb, tof, method="superpixel", confidence=conf[:-1])


def test_preview_setting():
    rgb, tof, _ = _offset_step(noise=0.01)
    d = upscale(rgb, tof, method="superpixel", preview=True)
    assert not _in_between(d, 0.15).any()
    assert _edge_error(d, 101).max() <= 2
    d3 = upscale(rgb[:-1, :-3], tof, method="superpixel", scale=2, iterations=2)  # odd sizes
    assert d3.shape == rgb[:-1, :-3].shape[:2] and np.isfinite(d3).all()
    # the preview skips SLIC's connectivity step; connected=True brings it back
    from depthkey.superpixels.slic import slic

    d_c, lab_c = upscale(rgb, tof, method="superpixel", preview=True, connected=True, return_labels=True)
    _, lab_p = upscale(rgb, tof, method="superpixel", preview=True, return_labels=True)
    small, lab_small = fast_lab(rgb, scale=2)
    raw = slic(small, n_segments=tof.size, lab=lab_small, max_num_iter=1, enforce_connectivity=False)
    assert np.array_equal(lab_p, np.repeat(np.repeat(raw, 2, 0), 2, 1)[: rgb.shape[0], : rgb.shape[1]])
    assert not _in_between(d_c, 0.15).any()
    with pytest.raises(ParameterError, match="connected"):
        upscale(rgb, tof, method="superpixel", connected="no")


def test_inputs_not_modified_and_outputs_typed():
    rgb, tof, _ = _offset_step(noise=0.01)
    rgb0, tof0 = rgb.copy(), tof.copy()
    d, labels = upscale(rgb, tof, method="superpixel", return_labels=True)
    assert np.array_equal(rgb, rgb0) and np.array_equal(tof, tof0, equal_nan=True)
    assert d.dtype == np.float32 and d.shape == rgb.shape[:2]
    assert labels.dtype == np.int32 and labels.shape == rgb.shape[:2]


def test_fast_lab_matches_depthkey_color():
    from depthkey.color import rgb_to_lab

    rng = np.random.default_rng(0)
    rgb = np.concatenate([rng.random((20, 30, 3)), 4 * rng.random((20, 30, 3)), rng.random((20, 30, 3)) * 0.01], 0)
    rgb = rgb.astype(np.float32)
    rgb[0, 0] = (-0.01, 0.5, 0.2)
    _, lab = fast_lab(rgb)
    np.testing.assert_allclose(lab, rgb_to_lab(rgb), atol=2e-3)
    small, lab2 = fast_lab(rgb, scale=2)
    assert small.shape == (30, 15, 3)
    np.testing.assert_allclose(small[0, 0], rgb[:2, :2].mean((0, 1)), rtol=1e-5)
    np.testing.assert_allclose(lab2, rgb_to_lab(small), atol=2e-3)
    none, lab2b = fast_lab(rgb, scale=2, with_small=False)  # the means are not kept
    assert none is None and np.array_equal(lab2b, lab2)
    small3, lab3 = fast_lab(rgb[:-1, :-2], scale=3)  # partial blocks at the far edges
    assert small3.shape == (20, 10, 3)
    np.testing.assert_allclose(small3[-1, -1], rgb[57:59, 27:28].mean((0, 1)), rtol=1e-5)
    np.testing.assert_allclose(lab3, rgb_to_lab(small3), atol=2e-3)
    # HDR values: the same to float32 precision; absurd finite ones still give finite L*a*b*
    hdr = rgb * np.float32(1e4)
    np.testing.assert_allclose(fast_lab(hdr)[1], rgb_to_lab(hdr), rtol=1e-5, atol=1e-2)  # a*, b*: differences of f ~ 20
    huge = rgb.copy()
    huge[:2, :2] = 3e38  # its block's mean overflows to inf
    assert np.isfinite(fast_lab(huge)[1]).all() and np.isfinite(fast_lab(huge, scale=2)[1]).all()


def test_given_labels_and_bins_validation():
    rgb, tof, _ = _offset_step()
    labels = np.zeros(rgb.shape[:2], np.int32)
    labels[:, 101:] = 1
    d = upscale(rgb, tof, method="superpixel", labels=labels, bins=64)
    assert abs(d[0, 0] - 1.5) < 0.02 and abs(d[0, -1] - 3.0) < 0.02
    for bad in (
        dict(bins=1),
        dict(bins=70000),
        dict(labels=labels[:10]),
        dict(labels=labels - 1),
        dict(labels=labels.astype(np.float32)),
        dict(surface="curved"),
        dict(votes="bilinear"),
        dict(ambiguous="yes"),
        dict(reject_flying="yes"),
        dict(support=-1),
        dict(tolerance=0),
        dict(scale=0),
        dict(iterations=0),
        dict(segmentation="watershed"),
        dict(neighbours=-1),
    ):
        with pytest.raises(ParameterError):
            upscale(rgb, tof, method="superpixel", **bad)


def _random_labels(rng, H=37, W=53, n=40):
    """A random label map of n blob-like regions (nearest of n random centres), labels 0..n-1."""
    cy, cx = rng.random(n) * H, rng.random(n) * W
    yy, xx = np.mgrid[:H, :W] + 0.5
    d = (yy[..., None] - cy) ** 2 + (xx[..., None] - cx) ** 2
    lab = np.argmin(d, axis=-1)
    return np.unique(lab, return_inverse=True)[1].reshape(H, W).astype(np.int32)


def test_raster_stats_match_brute_force():
    from depthkey.upscale.superpixel import _raster_stats

    rng = np.random.default_rng(3)
    labels = _random_labels(rng)
    H, W = labels.shape
    n = int(labels.max()) + 1
    lab_img = rng.random((H, W, 3)).astype(np.float32)
    lab_img[..., 0] *= 100.0
    l8 = np.zeros((H, W), np.uint8)
    count, cen, pbox, mlab, nb, n_nb, runs = _raster_stats(
        labels, n, lab_img, np.arange(W), np.arange(H), True, True, 32, 2, l8)
    # the 8-bit L* of the thin-structure detector, written on the way
    np.testing.assert_array_equal(l8, np.clip(np.floor(lab_img[..., 0] * np.float32(2.55) + np.float32(0.5)), 0, 255))
    yy, xx = np.mgrid[:H, :W]
    pairs = set()
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1], labels[1:])):
        m = a != b
        pairs |= set(zip(a[m].tolist(), b[m].tolist())) | set(zip(b[m].tolist(), a[m].tolist()))
    for k in range(n):
        m = labels == k
        assert count[k] == m.sum()
        np.testing.assert_allclose(cen[k], [xx[m].mean() + 0.5, yy[m].mean() + 0.5])
        assert tuple(pbox[k]) == (yy[m].min(), yy[m].max(), xx[m].min(), xx[m].max())
        np.testing.assert_allclose(mlab[k], lab_img[m].mean(axis=0), rtol=1e-6)
        assert set(nb[k, : n_nb[k]].tolist()) == {b for a, b in pairs if a == k}
    # the runs cover every row exactly, in order
    run_x0, run_lab, row_beg, row_end = runs
    for y in range(H):
        xs = run_x0[row_beg[y]:row_end[y]].tolist() + [W]
        for r, x0 in enumerate(xs[:-1]):
            assert (labels[y, x0:xs[r + 1]] == run_lab[row_beg[y] + r]).all()
            assert x0 == 0 or labels[y, x0 - 1] != labels[y, x0]


def test_ensemble_tent_weights_sum_to_pixel_counts():
    # every pixel's tent weights sum to one (clamped at the border), so with all samples valid a
    # superpixel's ensemble weighs its pixel count; footprint weights count its pixels exactly
    from depthkey.upscale.superpixel import _ensembles, _raster_stats

    rng = np.random.default_rng(4)
    H, W, h, w = 48, 64, 6, 8
    labels = _random_labels(rng, H, W, 30)
    n = int(labels.max()) + 1
    count, _, pbox, _, _, _, runs = _raster_stats(
        labels, n, np.zeros((1, 1, 3), np.float32), np.zeros(W, np.int64), np.zeros(H, np.int64), False, False, 1, 2,
        np.zeros((1, 1), np.uint8))
    sxp = (np.arange(W) + 0.5) * (w / W) - 0.5
    syp = (np.arange(H) + 0.5) * (h / H) - 0.5
    j0, i0 = np.floor(sxp).astype(np.int64), np.floor(syp).astype(np.int64)
    ix = np.clip(np.floor((np.arange(W) + 0.5) * (w / W)), 0, w - 1).astype(np.int64)
    iy = np.clip(np.floor((np.arange(H) + 0.5) * (h / H)), 0, h - 1).astype(np.int64)
    z = (1.0 + rng.random((h, w))).astype(np.float32)
    dummy = np.zeros((1, 1), np.float32), np.zeros((1, 1), bool), np.zeros((1, 1), bool)
    for mode in (1, 2):
        e_start, val, wgt, ex, ey, smp, w_all, w_vote, sbox = _ensembles(
            runs, W, count, pbox, ix, iy, j0, sxp - j0, i0, syp - i0, z, z, *dummy, mode)
        np.testing.assert_allclose(w_all, count, rtol=1e-12)
        np.testing.assert_allclose(w_vote, count, rtol=1e-12)
        if mode == 1:  # each footprint entry counts the superpixel's pixels in it
            for k in range(n):
                for e in range(e_start[k], e_start[k + 1]):
                    i, j = divmod(smp[e], w)
                    assert wgt[e] == ((labels == k) & (iy[:, None] == i) & (ix[None, :] == j)).sum()


@pytest.mark.parametrize(
    "kwargs, crop",
    [
        ({}, False),  # full resolution Lab
        ({"preview": True}, False),  # 2x2 blocks
        ({"preview": True}, True),  # odd sizes: the general block path
        ({"labels": "given"}, False),  # the caller's labels, Lab for the colour terms
        ({"labels": "given", **PAPER}, False),  # the caller's labels, no colour read at all
    ],
)
def test_non_finite_rgb_is_one_clear_error_on_every_path(kwargs, crop):
    rgb, tof, _ = _offset_step(noise=0.0)
    if crop:
        rgb = rgb[:-1, :-3]
    rgb = rgb.copy()
    rgb[7, 9, 1] = np.nan
    rgb[-1, -1, 2] = np.inf
    kw = dict(kwargs)
    if kw.get("labels") == "given":
        kw["labels"] = np.arange(rgb.shape[0] * rgb.shape[1], dtype=np.int32).reshape(rgb.shape[:2]) // 97
    with pytest.raises(ParameterError, match=r"^rgb: expected finite values, found 2 NaN/inf values, "
                                             r"the first at x=9, y=7 \(channel G\)$"):
        upscale(rgb, tof, method="superpixel", **kw)


def test_sigma_rel_sets_the_tolerances():
    """The tolerances follow the noise they are given: by default the frame's own (estimated), so a
    4 cm step under 1 mm of noise stays two surfaces; told the noise is 5 % (a 20 cm graph
    tolerance at 2 m), the graph takes both sides for one surface and smooths across the step,
    colour or not (the step is under half the tolerance: noise, whatever the colour says); told
    1 % (the step right at the 4 cm tolerance), only the colour term (the two sides' colours
    differ by about 90 L*a*b* units) holds them apart."""
    from depthkey.facets import estimate_noise

    H, W = 108, 192
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:, :96] = (0.6, 0.25, 0.1)
    rgb[:, 96:] = (0.1, 0.2, 0.45)
    rgb += np.random.default_rng(0).normal(0, 0.004, rgb.shape).astype(np.float32)
    z = np.where(np.arange(16)[None, :] < 8, 2.0, 2.04).astype(np.float32) * np.ones((9, 1), np.float32)
    z *= 1 + 0.001 * np.random.default_rng(1).standard_normal(z.shape).astype(np.float32)
    own = upscale(rgb, z, method="superpixel", n_segments=144)
    np.testing.assert_array_equal(upscale(rgb, z, method="superpixel", n_segments=144, sigma_rel=estimate_noise(z)), own)
    assert not ((own > 2.008) & (own < 2.032)).any()
    def between(d):
        return ((d > 2.008) & (d < 2.032)).sum()

    for colour in (False, True):
        assert between(upscale(rgb, z, method="superpixel", n_segments=144, sigma_rel=0.05, graph_colour=colour)) > 1000
    assert between(upscale(rgb, z, method="superpixel", n_segments=144, sigma_rel=0.01, graph_colour=False)) > 1000
    assert between(upscale(rgb, z, method="superpixel", n_segments=144, sigma_rel=0.01)) == 0
    for bad in (0, -0.01, "x"):
        with pytest.raises(ParameterError, match="sigma_rel"):
            upscale(rgb, z, method="superpixel", sigma_rel=bad)
    for bad in (1, "yes"):
        with pytest.raises(ParameterError, match="graph_colour"):
            upscale(rgb, z, method="superpixel", graph_colour=bad)


def _strands(n=16, seed=0, strand_z=2.0, far=3.0):
    """A flat backdrop at ``far`` with ``n`` 1-px dark strands at ``strand_z`` in front of its
    left part (x < 300): thinner than a ToF pixel (12 px), never a superpixel of their own."""
    import cv2

    H, W = 216, 384
    rng = np.random.default_rng(seed)
    rgb = np.full((H, W, 3), 0.3, np.float32)
    gt = np.full((H, W), far, np.float32)
    mask = np.zeros((H, W), np.uint8)
    for _ in range(n):
        y0, slope = rng.uniform(10, 206), rng.uniform(-0.25, 0.25)
        xs = np.arange(0, rng.uniform(0.6, 1.0) * 300)
        pts = np.stack([xs, y0 + slope * xs + 4 * np.sin(xs / 25 + y0)], 1).astype(np.int32)
        cv2.polylines(mask, [pts], False, 1, 1)
    s = mask > 0
    rgb[s] = 0.04
    gt[s] = strand_z
    cap = simulate_tof(gt, rgb, tof_size=(32, 18), seed=1, noise=0.01)
    return rgb, cap, s


def test_thin_structures_no_longer_pull_the_surface_behind_them():
    """Strands cover 6-7 % of the left part: every ToF sample there mixes them in and reads
    nearer than the backdrop. Without the correction the backdrop comes out 4 cm forward, 39 %
    of it by more than 5 cm; with it, within 2 cm, and only a few % beyond 5 cm. The strands'
    own pixels keep the backdrop's depth (no depth is invented for them)."""
    rgb, cap, s = _strands()
    left = np.zeros_like(s)
    left[:, :240] = True
    bg = ~s & left
    # the edge alpha off in both: it re-decides edge pixels of whichever surfaces it is given
    off = upscale(rgb, cap.depth, method="superpixel", confidence=cap.confidence, thin=False, edge_alpha=None)
    on = upscale(rgb, cap.depth, method="superpixel", confidence=cap.confidence, edge_alpha=None)  # thin: default
    e_off, e_on = off[bg] - 3.0, on[bg] - 3.0
    assert np.median(e_off) < -0.03 and np.mean(np.abs(e_off) > 0.05) > 0.3
    assert abs(np.median(e_on)) < 0.02 and np.mean(np.abs(e_on) > 0.05) < 0.15
    assert (on >= off - 1e-6).all()  # the surface is only ever pushed back, never pulled forward
    assert np.abs(on[s] - 3.0).max() < np.abs(off[s] - 3.0).max() + 1e-6


def test_thin_correction_leaves_texture_edges_and_the_preview_alone():
    """Texture without depth of its own, a step edge and the preview: nothing moves."""
    H, W = 216, 384
    yy, xx = np.mgrid[0:H, 0:W]
    rgb = (0.3 * (1 + 0.3 * np.sin(xx / 9.0 + 2 * np.sin(yy / 13.0))))[..., None] * np.ones(3, np.float32)
    rgb = rgb.astype(np.float32)
    rgb[::7] *= 0.3  # thin dark lines: marked, but on the surface itself
    cap = simulate_tof(np.full((H, W), 3.0, np.float32), rgb, tof_size=(32, 18), seed=1)
    np.testing.assert_array_equal(upscale(rgb, cap.depth, method="superpixel"),
                                  upscale(rgb, cap.depth, method="superpixel", thin=False))
    rgb, tof, _ = _offset_step(noise=0.01)
    np.testing.assert_array_equal(upscale(rgb, tof, method="superpixel"),
                                  upscale(rgb, tof, method="superpixel", thin=False))
    rgb, cap, _ = _strands()
    fast = upscale(rgb, cap.depth, method="superpixel", preview=True)
    np.testing.assert_array_equal(fast, upscale(rgb, cap.depth, method="superpixel", preview=True, thin=False))
    for bad in (1, "yes", None.__class__):
        with pytest.raises(ParameterError, match="thin"):
            upscale(rgb, cap.depth, method="superpixel", thin=bad)
    with pytest.raises(ParameterError, match="thin.*scale=1"):
        upscale(rgb, cap.depth, method="superpixel", scale=2, thin=True)


def test_thin_mask_marks_lines_not_areas():
    from depthkey.upscale._thin import thin_mask

    L = np.full((60, 80), 50.0, np.float32)
    L[20, :] = 30.0  # a dark line, 1 px
    L[:, 40] = 75.0  # a bright line, 1 px
    L[35:55, 5:30] = 20.0  # a dark area, 20 px: wider than half a footprint (12 px)
    m = thin_mask(L, 12.0)
    assert m[20, :35].all() and m[20, 45:].all() and m[:, 40].all()
    assert not m[38:52, 8:27].any()  # the area's inside
    assert m.sum() < 60 + 80 + 4 * 25  # lines (and at most the area's corners)
    assert not thin_mask(np.full((60, 80), 50.0, np.float32), 12.0).any()


def test_thin_window_regression_recovers_the_surface_behind():
    """Noise-free samples of a slanted plane pulled forward by 0.5 m per unit share of thin
    structure (noise 3 %: the window's 27 cm tolerance holds the pull and the slope): every centre with a full window gets back exactly the pull it suffered; pulled
    back (structures behind: gaps) or with an edge in the window, nothing is corrected."""
    from depthkey.upscale._thin import _spread, _windows

    rng = np.random.default_rng(3)
    h, w = 9, 11
    yy, xx = np.mgrid[0:h, 0:w]
    share = rng.uniform(0.0, 0.2, (h, w))
    plane = 3.0 + 0.01 * xx - 0.005 * yy
    z = plane - 0.5 * share
    delta, tested = _windows(z, share, z, z, z, 0.03, 2, 3.0, 3.0, 0.05)
    inner = (yy >= 2) & (yy < h - 2) & (xx >= 2) & (xx < w - 2)
    np.testing.assert_allclose(delta[inner], 0.5 * share[inner], atol=1e-9)
    assert tested[inner].all() and not tested[0, 0]  # a corner's window holds 9 samples, fewer than 10
    z_back = plane + 0.5 * share  # the structures behind the surface: not this correction's case
    d_back, _ = _windows(z_back, share, z_back, z_back, z_back, 0.03, 2, 3.0, 3.0, 0.05)
    assert not d_back.any()
    zmax = z.copy()
    zmax[4, 9] = 4.0  # a nearer surface in one footprint: no window that holds it is used
    d_edge, t_edge = _windows(z, share, z, z, zmax, 0.03, 2, 3.0, 3.0, 0.05)
    assert not d_edge[2:7, 7:].any() and not t_edge[2:7, 7:].any() and d_edge[2:7, 2:5].all()
    # an untested superpixel (2) next to tested ones on its surface takes their pixel-weighted
    # shift; one on another surface (3) does not
    nb = np.array([[1, 2, 0], [0, 2, 0], [0, 1, 3], [2, 0, 0]], np.int32)
    n_nb = np.array([2, 2, 3, 1], np.int32)
    shifts = _spread(np.array([0.04, 0.1, 0.0, 0.0]), np.array([True, True, False, False]),
                     np.array([2.9, 2.9, 2.9, 1.5]), np.array([100.0, 300.0, 50.0, 50.0]), nb, n_nb, 0.01, 3.0, 2)
    np.testing.assert_allclose(shifts, [0.04, 0.1, (100 * 0.04 + 300 * 0.1) / 400, 0.0])


def test_snap_between_known_answers():
    """Kernel: a chain of in-between superpixels with the backdrop's colour snaps to the
    backdrop from its end inwards, one a round; a stick with nothing nearer stays; colour
    that does not decide, a surface of its own colour at its depth, slanted surfaces and NaN
    are left alone."""
    from depthkey.upscale._snap import snap_between

    def run(z, mlab, nbs, rounds=6):
        cap = max(map(len, nbs))
        nb = np.zeros((len(nbs), cap), np.int32)
        for i, row in enumerate(nbs):
            nb[i, :len(row)] = row
        return snap_between(np.array(z, float), np.array(mlab, float), (nb, np.array([len(r) for r in nbs], np.int32)),
                            0.02, rounds=rounds)

    back, skin = (60.0, 0.0, -10.0), (65.0, 20.0, 25.0)
    gap = (61.0, 0.0, -10.0)
    # 0 backdrop 3.0 | 1, 2 the gap (mixed 2.4) | 3 a stick 1.6
    z, mlab, nbs = [3.0, 2.4, 2.4, 1.6], [back, gap, back, skin], [[1], [0, 2, 3], [1, 3], [1, 2]]
    np.testing.assert_array_equal(run(z, mlab, nbs), [3.0, 3.0, 3.0, 1.6])
    np.testing.assert_array_equal(run(z, mlab, nbs, rounds=1), [3.0, 3.0, 2.4, 1.6])
    # a colour halfway between the two sides decides nothing
    half = tuple((a + b) / 2 for a, b in zip(back, skin))
    np.testing.assert_array_equal(run([3.0, 2.4, 1.6], [back, half, skin], [[1], [0, 2], [1]]), [3.0, 2.4, 1.6])
    # an object at 2.4 whose colour resembles the stick's, next to more of itself: it stays
    obj = (62.0, 18.0, 22.0)
    z, nbs = [3.0, 2.4, 2.41, 1.6], [[1], [0, 2, 3], [1], [1]]
    np.testing.assert_array_equal(run(z, [back, obj, obj, skin], nbs), z)
    np.testing.assert_array_equal(run(z[:2] + [2.0] + z[3:], [back, obj, back, skin], nbs)[1], 1.6)  # no such neighbour
    # slanted surfaces: gentle (within the tolerance) and steep (same colour on both sides)
    for z in ([2.0, 2.05, 2.1], [2.0, 2.3, 2.6]):
        np.testing.assert_array_equal(run(z, [back] * 3, [[1], [0, 2], [1]]), z)
    out = run([np.nan, 2.4, 1.6], [back, gap, skin], [[1], [0, 2], [1]])
    assert np.isnan(out[0]) and out[1] == 2.4


def test_snap_holds_only_measured_surfaces():
    """A run of gap superpixels at one mixed depth and colour holds itself (a surface of its
    own) only where that depth was measured: a superpixel covering a pure footprint, or the
    neighbour at its depth and colour of one. Known answers of :func:`measured` on a label map
    of three footprints, and the snap of a two-superpixel gap with and without it."""
    from depthkey.upscale._snap import measured, snap_between

    back, skin, gap = (60.0, 0.0, -10.0), (65.0, 20.0, 25.0), (61.0, 0.0, -10.0)
    # footprints of 4 x 4 pixels, left to right: [0 | 1 1 2 2 (two depths) | 3 3 4 4 (one depth)]
    labels = np.zeros((4, 12), np.int32)
    labels[:, 4:6], labels[:, 6:8], labels[:, 8:10], labels[:, 10:12] = 1, 2, 3, 4
    z = np.array([3.0, 2.4, 1.6, 2.4, 2.41])
    mlab = np.array([back, gap, skin, gap, gap])
    nb = np.array([[1, 0], [0, 2], [1, 3], [2, 4], [3, 0]], np.int32)
    n_nb = np.array([1, 2, 2, 2, 1], np.int32)
    np.testing.assert_array_equal(measured(z, mlab, labels, (1, 3), (nb, n_nb), 0.02), [1, 0, 0, 1, 1])
    mlab[4] = skin  # footprint 2 is no longer one colour
    np.testing.assert_array_equal(measured(z, mlab, labels, (1, 3), (nb, n_nb), 0.02), [1, 0, 0, 0, 0])
    # one hop: 1 at the depth and colour of 3 (which covers a pure footprint) is measured too
    mlab[4] = gap
    nb2 = np.array([[1, 0], [0, 3], [1, 3], [1, 4], [3, 0]], np.int32)
    np.testing.assert_array_equal(measured(z, mlab, labels, (1, 3), (nb2, np.array([1, 2, 2, 2, 1], np.int32)), 0.02),
                                  [1, 1, 0, 1, 1])
    z[3] = np.nan  # no depth: nothing about it is measured, and its footprint is not pure
    np.testing.assert_array_equal(measured(z, mlab, labels, (1, 3), (nb, n_nb), 0.02), [1, 0, 0, 0, 0])
    # the gap between a backdrop (0) and a stick (3): two superpixels (1, 2) at a mixed depth
    zg = np.array([3.0, 2.4, 2.41, 1.6])
    mg = np.array([back, gap, gap, skin])
    nbg = np.array([[1, 0, 0], [0, 2, 3], [1, 3, 0], [1, 2, 0]], np.int32)
    n_g = np.array([1, 3, 2, 2], np.int32)
    np.testing.assert_array_equal(snap_between(zg, mg, (nbg, n_g), 0.02), zg)  # all measured: they hold each other
    held = np.array([True, False, False, True])
    np.testing.assert_array_equal(snap_between(zg, mg, (nbg, n_g), 0.02, held=held), [3.0, 3.0, 3.0, 1.6])


def _comb(stick=8, gap=11, seed=0, H=216, W=384):
    """Sticks (1.6 m, skin) narrower than a ToF pixel (12 px) rising from a palm, with gaps
    about one ToF pixel wide onto a backdrop (3.0 m): every sample over the comb mixes them."""
    rng = np.random.default_rng(seed)
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:] = (0.15, 0.2, 0.32)
    gt = np.full((H, W), 3.0, np.float32)
    sticks = np.zeros((H, W), bool)
    x = 60
    while x + stick < W - 60:
        sticks[60:, x:x + stick] = True
        x += stick + gap
    sticks[150:, 40:W - 40] = True
    rgb[sticks] = (0.6, 0.4, 0.3)
    gt[sticks] = 1.6
    rgb += rng.normal(0, 0.004, rgb.shape).astype(np.float32)
    cap = simulate_tof(gt, rgb, tof_size=(W // 12, H // 12), seed=1, noise=0.01)
    gaps = np.zeros((H, W), bool)
    gaps[60:150, 60:x - gap] = True
    return rgb, cap, gaps & ~sticks


def test_gaps_between_sticks_snap_to_the_backdrop():
    """Without the snap 90 % of the gaps between the sticks come out between stick and
    backdrop; with it, the superpixels that move land on one of the two surfaces (over 85 %),
    under 60 % of the gaps stay between (44 %; 75 % when the gap's superpixels, at one mixed
    depth and colour, held each other as a surface of their own though no footprint of theirs
    is pure), and at a step edge it only moves what lay between onto a surface."""
    rgb, cap, gaps = _comb()
    off = upscale(rgb, cap.depth, method="superpixel", confidence=cap.confidence, snap=False)
    on = upscale(rgb, cap.depth, method="superpixel", confidence=cap.confidence)  # the default

    def between(d):
        return ~((np.abs(d - 3.0) < 0.05) | (np.abs(d - 1.6) < 0.05))

    moved = on != off
    assert moved.sum() > 1000 and not moved[:50].any()  # in the comb only
    assert between(off)[moved].mean() > 0.95 and between(on)[moved].mean() < 0.15
    assert between(off)[gaps].mean() > 0.85 and between(on)[gaps].mean() < 0.6
    assert between(on).mean() < between(off).mean() - 0.02
    rgb, tof, _ = _offset_step(noise=0.01)
    # at the step the snap only moves what lay between (a superpixel at 2.88 m) onto a surface;
    # 5 SLIC iterations make that superpixel (at the default 4 no superpixel lies between there)
    on = upscale(rgb, tof, method="superpixel", iterations=5)
    off = upscale(rgb, tof, method="superpixel", snap=False, iterations=5)
    changed = on != off
    assert changed.mean() < 0.01 and not _in_between(on, 0.05)[changed].any()
    assert _in_between(on, 0.05).sum() < _in_between(off, 0.05).sum()
    assert PAPER["snap"] is False
    for bad in (1, "yes"):
        with pytest.raises(ParameterError, match="snap"):
            upscale(rgb, tof, method="superpixel", snap=bad)


# ---- coverage: the flying samples' readings fix the share of each side in their footprints


def _coverage_scene(true_edge=13, painted_edge=10, coloured=True, F=1.0, B=2.0, fp=8, h=4, w=4):
    """A vertical step (F left of ``true_edge``, B right of it) seen by h x w samples of
    fp x fp pixels; the readings mix the true coverage (weights 1 / z^2); the painted output
    has its edge at ``painted_edge``. Colour red for the truth's F, blue for its B."""
    H, W = h * fp, w * fp
    xs = np.arange(W)
    truth = np.where(xs < true_edge, F, B).astype(np.float32)[None, :].repeat(H, 0)
    painted = np.where(xs < painted_edge, F, B).astype(np.float32)[None, :].repeat(H, 0)
    wt = 1.0 / truth.astype(np.float64) ** 2
    reading = ((truth * wt).reshape(h, fp, w, fp).sum((1, 3)) / wt.reshape(h, fp, w, fp).sum((1, 3)))
    lab = np.zeros((H, W, 3), np.float32)
    lab[..., 0] = 50.0
    if coloured:
        lab[..., 1] = np.where(truth == F, 60.0, -20.0)
        lab[..., 2] = np.where(truth == F, 40.0, -60.0)
    labels = np.where(painted == F, 0, 1).astype(np.int32)
    return truth, painted, reading, lab, labels


def test_measured_matches_a_direct_reading_of_its_rule():
    """:func:`measured` (which walks each footprint's labels a run at a time, from runs found
    here or given by the upscaler) against the rule read directly: a footprint is pure when
    its superpixels all have depths, within the noise tolerance of the nearest, and their mean
    colours within ``colour`` per channel; its superpixels are measured, and so is a neighbour
    at the depth and colour of a measured one. Random label maps whose runs cross the
    footprints' edges, footprints of unequal widths."""
    from depthkey.facets import noise_tolerance
    from depthkey.upscale._snap import SNAP_COLOUR, SNAP_SIGMAS, label_runs, measured

    rng = np.random.default_rng(5)
    for H, W, h, w in ((24, 40, 4, 6), (30, 33, 5, 4), (16, 50, 2, 7)):
        # blocky labels: 4 x 7 pixel tiles with random ids (equal neighbours merge into runs
        # across the tiles), mostly one depth and one colour
        tiles = rng.integers(0, 25, size=(-(-H // 4), -(-W // 7)))
        labels = np.repeat(np.repeat(tiles, 4, 0), 7, 1)[:H, :W].astype(np.int32)
        n = 25
        z = np.where(rng.random(n) < 0.8, 2.0, 2.04) + 0.001 * rng.random(n)
        z[rng.random(n) < 0.05] = np.nan
        mlab = 50.0 + (rng.random((n, 1)) < 0.15) * 9.0 + rng.random((n, 3))
        nb = np.full((n, 4), -1, np.int32)
        n_nb = np.zeros(n, np.int32)
        for i in range(n):
            others = rng.choice([k for k in range(n) if k != i], 4, replace=False)
            nb[i] = others
            n_nb[i] = rng.integers(0, 5)
        sig = 0.003
        tol = SNAP_SIGMAS * sig
        ry = (np.arange(h + 1) * H) // h
        rx = (np.arange(w + 1) * W) // w
        wide = np.zeros(n, bool)
        for i in range(h):
            for j in range(w):
                ks = np.unique(labels[ry[i]:ry[i + 1], rx[j]:rx[j + 1]])
                zs = z[ks]
                if not np.isfinite(zs).all():
                    continue
                if zs.max() - zs.min() >= noise_tolerance(zs.min(), tol, 0.002):
                    continue
                if (np.ptp(mlab[ks], axis=0) >= SNAP_COLOUR).any():
                    continue
                wide[ks] = True
        expected = wide.copy()
        for i in range(n):
            if wide[i] or not np.isfinite(z[i]):
                continue
            for k in nb[i, :n_nb[i]]:
                if wide[k] and abs(z[k] - z[i]) < noise_tolerance(z[i], tol, 0.002) \
                        and ((mlab[i] - mlab[k]) ** 2).sum() < SNAP_COLOUR**2:
                    expected[i] = True
        got = measured(z, mlab, labels, (h, w), (nb, n_nb), sig)
        np.testing.assert_array_equal(got, expected)
        assert 0 < expected.sum() < n and (expected & ~wide).any()  # not trivial, and the hop is used
        np.testing.assert_array_equal(measured(z, mlab, labels, (h, w), (nb, n_nb), sig, runs=label_runs(labels)),
                                      expected)


def test_thin_label_shifts_average_over_the_tested_samples_only():
    """Known answers of the thin correction's per-superpixel shift: the mean of its samples'
    corrections over its pixels in tested samples (an untested sample's pixels do not count),
    and whether it has any such pixel."""
    from depthkey.upscale._thin import _label_shifts

    labels = np.zeros((4, 8), np.int32)
    labels[:, 4:] = 1
    labels[:2, 3] = 1  # superpixel 1 reaches 2 pixels into sample 0
    row0, col0 = np.array([0, 4]), np.array([0, 4, 8])
    count = np.array([14, 18], np.int64)
    s, known = _label_shifts(labels, row0, col0, np.array([[0.1, 0.0]]), np.array([[True, False]]), count)
    np.testing.assert_allclose(s, [0.1, 0.1])  # 1: its 2 tested pixels, not its 16 untested ones
    assert known.tolist() == [True, True]
    s, known = _label_shifts(labels, row0, col0, np.array([[0.0, 0.3]]), np.array([[False, True]]), count)
    np.testing.assert_allclose(s, [0.0, 0.3])
    assert known.tolist() == [False, True]
    s, known = _label_shifts(labels, row0, col0, np.array([[0.1, 0.3]]), np.array([[True, True]]), count)
    np.testing.assert_allclose(s, [0.1, (2 * 0.1 + 16 * 0.3) / 18])
    s, known = _label_shifts(labels, row0, col0, np.array([[0.0, 0.0]]), np.array([[True, False]]), count)
    np.testing.assert_allclose(s, [0.0, 0.0])  # tested without a correction: known, no shift
    assert known.tolist() == [True, True]


def test_coverage_moves_a_misplaced_edge_to_the_share_the_reading_measured():
    from depthkey.upscale._coverage import coverage_consistent

    truth, out, reading, lab, labels = _coverage_scene()
    conf = np.where(out == 1.0, 0.9, 0.4).astype(np.float32)
    n = coverage_consistent(out, reading, 0.0005, lab, labels=labels, conf=conf)
    # sample column 1 (pixels 8..15) reads 5/8 of F: columns 10..12 join F, in every row (the
    # nearest bound of the reading's noise interval is met: at 0.05 % noise that is 40 of 64)
    assert n == 3 * out.shape[0]
    np.testing.assert_array_equal(out, truth)
    assert (labels[:, :13] == 0).all() and (labels[:, 13:] == 1).all()
    assert (conf[:, :13] == np.float32(0.9)).all() and (conf[:, 13:] == np.float32(0.4)).all()
    # the other way round: F painted too far right
    truth, out, reading, lab, _ = _coverage_scene(true_edge=10, painted_edge=14)
    assert coverage_consistent(out, reading, 0.0005, lab) == 4 * out.shape[0]
    np.testing.assert_array_equal(out, truth)
    # at 0.5 % noise the move stops at the interval's bound: one pixel short in some rows
    truth, out, reading, lab, _ = _coverage_scene()
    n = coverage_consistent(out, reading, 0.005, lab)
    assert 2 * out.shape[0] < n < 3 * out.shape[0]
    assert not ((out != truth) & (truth == 2.0)).any()  # never a wrong pixel moved


def test_coverage_leaves_footprints_alone_that_agree_or_whose_colour_does_not_say():
    from depthkey.upscale._coverage import coverage_consistent

    truth, out, reading, lab, _ = _coverage_scene(painted_edge=13)
    before = out.copy()
    assert coverage_consistent(out, reading, 0.005, lab) == 0  # the painting agrees with the readings
    np.testing.assert_array_equal(out, before)
    # one pixel column off is 1/8 of the footprint: within the readings' noise at 6 %
    _, out, reading, lab, _ = _coverage_scene(painted_edge=12)
    before = out.copy()
    assert coverage_consistent(out, reading, 0.06, lab) == 0
    np.testing.assert_array_equal(out, before)
    # the count alone never moves a pixel: one colour on both sides
    _, out, reading, lab, _ = _coverage_scene(coloured=False)
    before = out.copy()
    assert coverage_consistent(out, reading, 0.005, lab) == 0
    np.testing.assert_array_equal(out, before)
    # invalid readings are no measurement
    _, out, reading, lab, _ = _coverage_scene()
    before = out.copy()
    assert coverage_consistent(out, np.full_like(reading, np.nan), 0.005, lab) == 0
    np.testing.assert_array_equal(out, before)


def test_coverage_keeps_a_right_edge_and_is_off_in_the_paper():
    rgb, tof, gt = _offset_step()
    on = upscale(rgb, tof, method="superpixel")
    off = upscale(rgb, tof, method="superpixel", coverage=False)
    np.testing.assert_array_equal(on, off)  # the edge is at the colour edge: the readings agree
    assert PAPER["coverage"] is False


def _gap_scene(hole=(18, 23, 18, 23), coloured=(18, 23, 18, 23), painted_island=False, behind_from=32,
               F=1.0, B=2.0, fp=8, n=6):
    """An object at ``F`` with a gap (``hole``: rows y0:y1, columns x0:x1) onto ``B``, and ``B``
    also seen right of x = ``behind_from``; n x n samples of fp x fp pixels whose readings mix
    the true coverage (weights 1 / z^2). The painted output has the gap filled with ``F`` (or
    painted at its footprint's mixed reading). Colour: red for ``F``, blue for ``B`` and for
    the ``coloured`` box."""
    H = W = n * fp
    truth = np.full((H, W), F, np.float32)
    truth[:, behind_from:] = B
    y0, y1, x0, x1 = hole
    truth[y0:y1, x0:x1] = B
    wt = 1.0 / truth.astype(np.float64) ** 2
    reading = (truth * wt).reshape(n, fp, n, fp).sum((1, 3)) / wt.reshape(n, fp, n, fp).sum((1, 3))
    painted = np.full((H, W), F, np.float32)
    painted[:, behind_from:] = B
    if painted_island:
        painted[y0:y1, x0:x1] = reading[y0 // fp, x0 // fp]
    lab = np.zeros((H, W, 3), np.float32)
    lab[..., 0] = 50.0
    blue = truth == B
    c0, c1, c2, c3 = coloured
    blue[c0:c1, c2:c3] = True
    lab[..., 1] = np.where(blue, -20.0, 60.0)
    lab[..., 2] = np.where(blue, -60.0, 40.0)
    labels = np.zeros((H, W), np.int32)
    labels[:, behind_from:] = 1
    labels[y0:y1, x0:x1] = 2
    return truth, painted, reading, lab, labels


@pytest.mark.parametrize("painted_island", [False, True], ids=["filled", "mixed-island"])
def test_gaps_open_where_the_reading_and_the_colour_say_so(painted_island):
    from depthkey.upscale._gaps import fill_gaps

    truth, out, reading, lab, labels = _gap_scene(painted_island=painted_island)
    conf = np.where(out == 2.0, 0.9, 0.6).astype(np.float32)
    # sample (2, 2) reads 1.138 m: 25 of its 64 pixels on B; its 5 x 5 blue pixels open, whole
    assert fill_gaps(out, reading, 0.0005, lab, labels=labels, conf=conf) == 25
    np.testing.assert_array_equal(out, truth)
    assert (labels[18:23, 18:23] == 1).all()  # the superpixel and confidence of the surface behind
    assert (conf[18:23, 18:23] == np.float32(0.9)).all()
    assert (labels[truth == 1.0] == 0).all() and (conf[truth == 1.0] == np.float32(0.6)).all()  # nothing else


def test_gaps_stay_closed_without_agreeing_reading_colour_and_surface_behind():
    from depthkey.upscale._gaps import fill_gaps

    def unchanged(out, reading, sigma_rel, lab):
        before = out.copy()
        assert fill_gaps(out, reading, sigma_rel, lab) == 0
        np.testing.assert_array_equal(out, before)

    # the gap has the object's colour: the reading alone never opens it
    _, out, reading, lab, _ = _gap_scene(coloured=(0, 0, 0, 0))
    lab[18:23, 18:23, 1:] = (60.0, 40.0)
    unchanged(out, reading, 0.0005, lab)
    # a gap of 5 x 2 pixels that is blue over 5 x 8: the reading asks for 10, the colour says 40
    _, out, reading, lab, _ = _gap_scene(hole=(18, 23, 20, 22), coloured=(18, 23, 16, 24))
    unchanged(out, reading, 0.0005, lab)
    # the noise: at 5 % the reading (0.14 m behind) is within 4 stds of the painting
    _, out, reading, lab, _ = _gap_scene()
    unchanged(out, reading, 0.05, lab)
    # the surface behind shows only three footprints away (x >= 40): beyond the reach of two
    _, out, reading, lab, _ = _gap_scene(behind_from=40)
    unchanged(out, reading, 0.0005, lab)
    # a reading nearer than the painting (something in front, also seen right of x = 32) is not a gap
    _, out, reading, lab, _ = _gap_scene(B=0.5)
    unchanged(out, reading, 0.0005, lab)
    # invalid readings are no measurement
    _, out, reading, lab, _ = _gap_scene()
    unchanged(out, np.full_like(reading, np.nan), 0.0005, lab)


def _gap_plate(noise=0.0, seed=0):
    """An orange board at NEAR, the blue backdrop at FAR right of x = 130 and through a 9 x 10
    pixel gap at rows 38:47, columns 100:110 (under one ToF pixel of 12 x 12)."""
    W, H, f = 192, 108, 12
    rng = np.random.default_rng(seed)
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:] = (0.6, 0.25, 0.1)
    gt = np.full((H, W), NEAR, np.float32)
    gt[:, 130:] = FAR
    gt[38:47, 100:110] = FAR
    rgb[gt == FAR] = (0.1, 0.2, 0.45)
    rgb += rng.normal(0, 0.004, rgb.shape).astype(np.float32)
    cap = simulate_tof(gt, rgb, tof_size=(W // f, H // f), noise=noise, seed=seed)
    return rgb, cap, gt


@pytest.mark.parametrize("noise", [0.0, 0.005])
def test_gap_under_a_tof_pixel_opens_in_the_upscale(noise):
    rgb, cap, gt = _gap_plate(noise)
    gap = np.zeros(gt.shape, bool)
    gap[38:47, 100:110] = True
    on = upscale(rgb, cap.depth, method="superpixel", confidence=cap.confidence)
    off = upscale(rgb, cap.depth, method="superpixel", confidence=cap.confidence, gaps=False)
    # without the pass the gap is filled: with the board, or with the mixed reading (a flying island)
    assert not (np.abs(off[gap] - FAR) < 0.1).any()
    assert (np.abs(on[gap] - FAR) < 0.1).mean() > 0.75
    assert not (np.abs(on - gt) > 0.1)[~gap].any()  # nothing outside the gap goes wrong
    assert PAPER["gaps"] is False


def test_gaps_leave_a_plate_without_gaps_alone():
    rgb, tof, gt = _offset_step()
    np.testing.assert_array_equal(upscale(rgb, tof, method="superpixel"),
                                  upscale(rgb, tof, method="superpixel", gaps=False))
