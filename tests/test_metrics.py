"""Tests of depthkey.metrics: hand-computed small examples (arithmetic in the comments)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from depthkey.errors import ParameterError
from depthkey.metrics import (
    NadecResult,
    achievable_segmentation_accuracy,
    boundary_recall,
    corrected_undersegmentation_error,
    coverage,
    depth_edges,
    depth_segments,
    flying_pixel_rate,
    label_boundaries,
    mad,
    nadec,
    rmse,
    undersegmentation_error,
)

# --------------------------------------------------------------------------------------------
# NADEC
# --------------------------------------------------------------------------------------------


def _nadec_scene():
    """6x6 patch: object = columns 0-2 (18 px), remainder = columns 3-5 (18 px).

    base, object area:    rows 0-2 = 1.0, rows 3-5 = 1.2 -> mu = 1.1, sigma = 0.1 -> 3 sigma: [0.8, 1.4]
    base, remainder area: rows 0-2 = 2.0, rows 3-5 = 2.4 -> mu = 2.2, sigma = 0.2 -> 3 sigma: [1.6, 2.8]
    """
    mask = np.zeros((6, 6), dtype=bool)
    mask[:, :3] = True
    base = np.empty((6, 6), dtype=np.float32)
    base[:3, :3], base[3:, :3] = 1.0, 1.2
    base[:3, 3:], base[3:, 3:] = 2.0, 2.4
    depth = base.copy()
    depth[0, 2] = 2.0    # object area, |2.0 - 1.1| = 0.90 > 0.3               -> f_n
    depth[1, 2] = 1.35   # object area, |1.35 - 1.1| = 0.25 <= 0.3             -> ok
    depth[5, 0] = np.nan  # object area, invalid, in no interval                 -> f_n
    depth[2, 3] = 1.1    # remainder,   |1.1 - 2.2| = 1.10 > 0.6               -> f_p
    depth[3, 3] = 1.7    # remainder,   |1.7 - 2.2| = 0.50 <= 0.6 (in between!) -> ok (own-area rule)
    depth[4, 3] = 1.5    # remainder,   |1.5 - 2.2| = 0.70 > 0.6               -> f_p
    return depth, mask, base


def test_nadec_hand_computed():
    depth, mask, base = _nadec_scene()
    before = depth.copy()
    res = nadec(depth, mask, base, patch=(0, 6, 0, 6))
    assert isinstance(res, NadecResult)
    # f_n = 2, f_p = 2, N = 36 -> NADEC = 4 / 36
    assert (res.fn, res.fp, res.n, res.n_object, res.n_remainder, res.n_invalid) == (2, 2, 36, 18, 18, 1)
    assert res.nadec == pytest.approx(4 / 36)
    assert float(res) == pytest.approx(4 / 36)
    assert res.percent == pytest.approx(400 / 36)
    assert res.object_mu == pytest.approx(1.1, abs=1e-6)
    assert res.object_sigma == pytest.approx(0.1, abs=1e-6)
    assert res.remainder_mu == pytest.approx(2.2, abs=1e-6)
    assert res.remainder_sigma == pytest.approx(0.2, abs=1e-6)
    np.testing.assert_array_equal(depth, before)  # input untouched


def test_nadec_map_marks_the_false_pixels():
    depth, mask, base = _nadec_scene()
    res, false = nadec(depth, mask, base, patch=(0, 6, 0, 6), return_map=True)
    assert false.shape == (6, 6) and false.dtype == bool
    expected = np.zeros((6, 6), bool)
    expected[0, 2] = expected[5, 0] = True  # f_n (the NaN is one)
    expected[2, 3] = expected[4, 3] = True  # f_p; (3, 3) lies in its own interval
    np.testing.assert_array_equal(false, expected)
    assert int(false.sum()) == res.fn + res.fp == 4
    _, sub = nadec(depth, mask, base, patch=(1, 6, 1, 5), return_map=True)
    np.testing.assert_array_equal(sub, expected[1:6, 1:5])
    with pytest.raises(ParameterError, match="return_map"):
        nadec(depth, mask, base, return_map="yes")


def test_nadec_default_patch_is_grown_bounding_box():
    depth, mask, base = _nadec_scene()
    # bbox of the object = rows 0-5, cols 0-2; grown by 24 px and clipped -> the whole 6x6 image
    res = nadec(depth, mask, base)
    assert res.patch == (0, 6, 0, 6)
    assert res.nadec == pytest.approx(4 / 36)
    # margin 1 on a bigger canvas: bbox rows 0-5, cols 0-2 -> (0, 7, 0, 4) on an 8x8 image
    big = np.full((8, 8), 5.0, dtype=np.float32)
    bmask = np.zeros((8, 8), dtype=bool)
    bmask[:6, :3] = True
    assert nadec(big, bmask, big + np.float32(0), margin=1).patch == (0, 7, 0, 4)


def test_nadec_sigmas_two():
    depth, mask, base = _nadec_scene()
    # 2 sigma: object [0.9, 1.3] -> 2.0, 1.35, NaN false (f_n = 3)
    #          remainder [1.8, 2.6] -> 1.1, 1.7, 1.5 false (f_p = 3)  -> 6 / 36
    res = nadec(depth, mask, base, patch=(0, 6, 0, 6), sigmas=2.0)
    assert (res.fn, res.fp) == (3, 3)
    assert res.nadec == pytest.approx(6 / 36)


def test_nadec_sub_patch_with_zero_sigma():
    depth, mask, base = _nadec_scene()
    # rows 0-2 only: base object = 1.0 everywhere (sigma 0), remainder = 2.0 (sigma 0)
    # object: 2.0 and 1.35 differ from 1.0 -> f_n = 2; remainder: 1.1 differs from 2.0 -> f_p = 1
    # N = 3 * 6 = 18 -> 3 / 18
    res = nadec(depth, mask, base, patch=(0, 3, 0, 6))
    assert (res.fn, res.fp, res.n) == (2, 1, 18)
    assert res.nadec == pytest.approx(3 / 18)


def test_nadec_of_base_itself_is_zero_and_mask_may_be_numbers():
    _, mask, base = _nadec_scene()
    res = nadec(base, mask.astype(np.uint8), base)
    assert res.nadec == 0.0 and res.fn == 0 and res.fp == 0


@pytest.mark.parametrize(
    "case, word",
    [
        ("mask_values", "mask"),
        ("mask_empty", "mask"),
        ("mask_full_patch", "mask"),
        ("base_nan", "base"),
        ("shape", "base"),
        ("depth_int", "depth"),
        ("sigmas", "sigmas"),
        ("patch", "patch"),
        ("mask_3d", "mask"),
    ],
)
def test_nadec_bad_input(case, word):
    depth, mask, base = _nadec_scene()
    kw = {}
    if case == "mask_values":
        mask = mask.astype(np.int32) * 2
    elif case == "mask_empty":
        mask = np.zeros_like(mask)
    elif case == "mask_full_patch":
        kw["patch"] = (0, 6, 0, 3)  # only object pixels
    elif case == "base_nan":
        base = base.copy()
        base[5, 5] = np.nan
    elif case == "shape":
        base = base[:5]
    elif case == "depth_int":
        depth = np.ones((6, 6), dtype=np.int32)
    elif case == "sigmas":
        kw["sigmas"] = 0.0
    elif case == "patch":
        kw["patch"] = (0, 7, 0, 6)
    elif case == "mask_3d":
        mask = mask[..., None]
    with pytest.raises(ParameterError, match=word) as info:
        nadec(depth, mask, base, **kw)
    assert "\n" not in str(info.value)


def test_nadec_base_nan_outside_patch_is_fine():
    depth, mask, base = _nadec_scene()
    base = base.copy()
    base[5, 5] = np.nan
    assert nadec(depth, mask, base, patch=(0, 3, 0, 6)).nadec == pytest.approx(3 / 18)


# --------------------------------------------------------------------------------------------
# RMSE / MAD / coverage
# --------------------------------------------------------------------------------------------


def _errors_scene():
    gt = np.array([[1.0, 2.0, 3.0], [4.0, np.nan, 6.0]], dtype=np.float32)
    depth = np.array([[1.1, 1.8, 3.0], [np.nan, 5.0, 6.0]], dtype=np.float32)
    return depth, gt


def test_rmse_mad_coverage_hand_computed():
    depth, gt = _errors_scene()
    # valid gt: 5 px; depth finite on 4 of them: diffs 0.1, -0.2, 0, 0
    # rmse = sqrt((0.01 + 0.04) / 4) ; mad = 0.3 / 4 ; coverage = 4 / 5 ; (5.0 on NaN gt ignored)
    assert rmse(depth, gt) == pytest.approx(math.sqrt(0.05 / 4), rel=1e-5)
    assert mad(depth, gt) == pytest.approx(0.3 / 4, rel=1e-5)
    assert coverage(depth, gt) == pytest.approx(0.8)
    # mask = first row: diffs 0.1, -0.2, 0 -> rmse sqrt(0.05 / 3), mad 0.1, coverage 1
    m = np.array([[1, 1, 1], [0, 0, 0]], dtype=bool)
    assert rmse(depth, gt, mask=m) == pytest.approx(math.sqrt(0.05 / 3), rel=1e-5)
    assert mad(depth, gt, mask=m) == pytest.approx(0.1, rel=1e-5)
    assert coverage(depth, gt, mask=m) == 1.0


def test_rmse_no_comparable_pixel_is_nan():
    _, gt = _errors_scene()
    depth = np.full_like(gt, np.nan)
    assert math.isnan(rmse(depth, gt)) and math.isnan(mad(depth, gt))
    assert coverage(depth, gt) == 0.0


@pytest.mark.parametrize("fn", [rmse, mad, coverage])
def test_depth_errors_bad_input(fn):
    depth, gt = _errors_scene()
    with pytest.raises(ParameterError, match="depth"):
        fn(np.ones(gt.shape, dtype=np.int64), gt)
    with pytest.raises(ParameterError, match="depth"):
        fn(depth[:, :2], gt)
    with pytest.raises(ParameterError, match="mask"):
        fn(depth, gt, mask=np.full(gt.shape, 0.5))
    with pytest.raises(ParameterError, match="mask"):
        fn(depth, gt, mask=np.zeros(gt.shape, dtype=bool))
    with pytest.raises(ParameterError, match="gt"):
        fn(depth, np.full_like(gt, np.nan))


# --------------------------------------------------------------------------------------------
# depth edges / segments
# --------------------------------------------------------------------------------------------


def _step(h=6, w=8, near=1.0, far=2.0):
    gt = np.full((h, w), far, dtype=np.float32)
    gt[:, : w // 2] = near
    return gt


def test_depth_edges_step_marks_both_sides():
    edges = depth_edges(_step())
    expected = np.zeros((6, 8), dtype=bool)
    expected[:, 3:5] = True  # |1 - 2| = 1 > 0.05 * 1
    np.testing.assert_array_equal(edges, expected)


def test_depth_edges_relative_and_absolute_threshold():
    gt = _step(near=1.0, far=1.04)  # jump 0.04 m
    assert not depth_edges(gt).any()  # 0.04 <= 0.05 * 1.0
    assert depth_edges(gt, threshold=0.03).any()  # 0.04 > 0.03
    assert not depth_edges(gt, threshold=0.03, min_jump=0.05).any()  # floor 0.05 wins
    assert depth_edges(gt, threshold=0.0, min_jump=0.02).any()
    gt_nan = _step()
    gt_nan[:, 4] = np.nan  # no jump is detected across an invalid pixel
    assert not depth_edges(gt_nan).any()
    with pytest.raises(ParameterError, match="threshold"):
        depth_edges(gt, threshold=0.0)
    with pytest.raises(ParameterError, match="gt_depth"):
        depth_edges(gt.astype(np.int32))


def test_depth_segments_object_ramp_and_holes():
    gt = np.full((6, 6), 3.0, dtype=np.float32)
    gt[2:4, 2:4] = 1.0  # an object in front of a wall
    gt[5, 5] = np.nan
    seg = depth_segments(gt)
    assert seg.dtype == np.int32
    expected = np.zeros((6, 6), dtype=np.int32)  # wall = 0 (first pixel (0, 0))
    expected[2:4, 2:4] = 1  # object = 1 (first pixel (2, 2))
    expected[5, 5] = -1
    np.testing.assert_array_equal(seg, expected)
    # a ramp of 2 % steps is one segment although it spans 1.0 .. ~1.10
    ramp = np.tile(1.02 ** np.arange(6, dtype=np.float32), (4, 1)).astype(np.float32)
    assert np.all(depth_segments(ramp) == 0)
    # a wall split by a full-height jump gives two segments
    np.testing.assert_array_equal(depth_segments(_step()), (np.arange(8) >= 4)[None].repeat(6, 0).astype(np.int32))


# --------------------------------------------------------------------------------------------
# flying pixels
# --------------------------------------------------------------------------------------------


def test_flying_pixel_rate_clean_step_is_zero():
    gt = _step()
    assert flying_pixel_rate(gt.copy(), gt, edge_width=1) == 0.0


def test_flying_pixel_rate_hand_computed():
    gt = _step()  # near 1.0 in cols 0-3, far 2.0 in cols 4-7; edges at cols 3, 4
    depth = gt.copy()
    depth[:, 3] = 1.5      # 6 in-between pixels: 1.01 < 1.5 < 1.99 -> flying
    depth[0, 4] = 1.995    # within noise of the far surface (1.995 > 1.99) -> not flying
    depth[1, 4] = 1.02     # 1.02 > 1.0 + 0.01 -> flying
    depth[0, 0] = 1.5      # outside the band (col 0; band = cols 2-5) -> not counted
    # edge_width 1: band = cols 2..5 = 4 * 6 = 24 px; window radius 2 sees both surfaces
    rate, fmap = flying_pixel_rate(depth, gt, edge_width=1, noise=0.01, return_map=True)
    assert rate == pytest.approx(7 / 24)
    expected = np.zeros(gt.shape, dtype=bool)
    expected[:, 3] = True
    expected[1, 4] = True
    np.testing.assert_array_equal(fmap, expected)
    # relative noise only: tol(lo) = 0.05 * 1 = 0.05, tol(hi) = 0.05 * 2 = 0.1
    # 1.02 < 1.05 -> not flying; 1.5 in (1.05, 1.9) -> flying; 1.995 not -> 6 / 24
    assert flying_pixel_rate(depth, gt, edge_width=1, noise=0.0, noise_relative=0.05) == pytest.approx(6 / 24)
    # a hole in the band leaves the denominator: 7 / 23
    depth[5, 5] = np.nan
    assert flying_pixel_rate(depth, gt, edge_width=1) == pytest.approx(7 / 23)


def test_flying_pixel_rate_orphan_rule_spares_slanted_surfaces():
    # a slanted surface (1.0 -> 1.35 m over 8 columns) beside a far wall at 3.0 m
    gt = np.tile(np.float32([1.0, 1.05, 1.1, 1.15, 1.2, 1.25, 1.3, 1.35, 3.0, 3.0, 3.0, 3.0]), (4, 1))
    # the ground truth itself: between the window's extremes near the edge, but on a surface
    assert flying_pixel_rate(gt.copy(), gt, edge_width=2, rule="between") > 0
    assert flying_pixel_rate(gt.copy(), gt, edge_width=2, rule="orphan") == 0.0
    depth = gt.copy()
    depth[:, 7] = 2.2      # a mixed depth at the edge: between and on no surface -> flying
    depth[0, 6] = 1.2      # wrong by 10 cm but the depth of the slanted surface two pixels left -> not flying
    rate, fmap = flying_pixel_rate(depth, gt, edge_width=2, noise=0.01, rule="orphan", return_map=True)
    expected = np.zeros(gt.shape, dtype=bool)
    expected[:, 7] = True
    np.testing.assert_array_equal(fmap, expected)
    _, between = flying_pixel_rate(depth, gt, edge_width=2, noise=0.01, return_map=True)
    assert between[0, 6] and between[:, 7].all()  # "between" also flags the slanted surface's depth
    with pytest.raises(ParameterError, match="rule: expected one of 'between', 'orphan', found 'x'"):
        flying_pixel_rate(depth, gt, rule="x")


def test_flying_pixel_rate_flat_gt_is_nan_and_bad_input():
    flat = np.ones((5, 5), dtype=np.float32)
    assert math.isnan(flying_pixel_rate(flat, flat))
    with pytest.raises(ParameterError, match="edge_width"):
        flying_pixel_rate(flat, flat, edge_width=-1)
    with pytest.raises(ParameterError, match="noise"):
        flying_pixel_rate(flat, flat, noise=-0.1)
    with pytest.raises(ParameterError, match="edge_threshold"):
        flying_pixel_rate(flat, flat, edge_threshold=0.0)
    with pytest.raises(ParameterError, match="gt"):
        flying_pixel_rate(flat, flat[:4])
    with pytest.raises(ParameterError, match="gt"):
        flying_pixel_rate(flat, np.ones((5, 5), dtype=np.uint16))


# --------------------------------------------------------------------------------------------
# superpixel metrics
# --------------------------------------------------------------------------------------------

# ground truth: left half (cols 0-2) = segment 0, right half (cols 3-5) = segment 1; N = 36
GT_HALVES = np.repeat(np.array([[0, 0, 0, 1, 1, 1]], dtype=np.int32), 6, axis=0)


def test_label_boundaries():
    b = label_boundaries(GT_HALVES)
    expected = np.zeros((6, 6), dtype=bool)
    expected[:, 2:4] = True
    np.testing.assert_array_equal(b, expected)
    # every negative label is one "unassigned" region: no boundary between -1 and -5
    lab = np.array([[-1, -5, 0]], dtype=np.int64)
    np.testing.assert_array_equal(label_boundaries(lab), [[False, True, True]])


def test_perfect_segmentation_scores():
    # four 3x3 quadrants nested in the two halves
    sp = np.zeros((6, 6), dtype=np.int32)
    sp[:3, 3:], sp[3:, :3], sp[3:, 3:] = 1, 2, 3
    assert undersegmentation_error(sp, GT_HALVES) == 0.0
    assert corrected_undersegmentation_error(sp, GT_HALVES) == 0.0
    assert achievable_segmentation_accuracy(sp, GT_HALVES) == 1.0
    assert boundary_recall(sp, GT_HALVES, tolerance=0) == 1.0
    assert boundary_recall(GT_HALVES, GT_HALVES) == 1.0


def test_straddling_superpixel_penalty():
    # s0 = cols 0-1 (12 px), s1 = cols 2-3 (12 px: 6 on g0, 6 on g1), s2 = cols 4-5 (12 px)
    sp = np.repeat(np.array([[0, 0, 1, 1, 2, 2]], dtype=np.int32), 6, axis=0)
    # UE (Papon Eq. 5): g0 needs s0, s1 -> 24; g1 needs s1, s2 -> 24; (48 - 36) / 36 = 1/3
    assert undersegmentation_error(sp, GT_HALVES) == pytest.approx(1 / 3)
    # CUE (Morris): s1 assigned to a half, 6 px outside -> 6 / 36
    assert corrected_undersegmentation_error(sp, GT_HALVES) == pytest.approx(6 / 36)
    # ASA: (12 + 6 + 12) / 36
    assert achievable_segmentation_accuracy(sp, GT_HALVES) == pytest.approx(30 / 36)


def test_one_pixel_leak_ue_versus_cue():
    # s0 = left half + pixel (0, 3) (19 px), s1 = right half without it (17 px)
    sp = GT_HALVES.copy()
    sp[0, 3] = 0
    # UE: g0 <- s0 (19); g1 <- s0 + s1 (19 + 17 = 36); (55 - 36) / 36 = 19/36 (whole s0 counted twice)
    assert undersegmentation_error(sp, GT_HALVES) == pytest.approx(19 / 36)
    # CUE: s0 -> g0, 1 px outside; s1 -> g1, 0 -> 1/36 ; ASA = (18 + 17) / 36
    assert corrected_undersegmentation_error(sp, GT_HALVES) == pytest.approx(1 / 36)
    assert achievable_segmentation_accuracy(sp, GT_HALVES) == pytest.approx(35 / 36)


def test_background_handling():
    # gt: cols 0-1 background (-1), cols 2-3 = g0, cols 4-5 = g1; N = 24 labelled pixels
    gt = np.repeat(np.array([[-1, -1, 0, 0, 1, 1]], dtype=np.int32), 6, axis=0)
    # s0 = cols 0-2 (18 px: 12 bg + 6 g0), s1 = cols 3-5 (18 px: 6 g0 + 12 g1)
    sp = np.repeat(np.array([[0, 0, 0, 1, 1, 1]], dtype=np.int32), 6, axis=0)
    # UE literal: g0 <- s0, s1 (18 + 18); g1 <- s1 (18); (54 - 24) / 24 = 1.25
    assert undersegmentation_error(sp, gt) == pytest.approx(30 / 24)
    # CUE: s0 -> background (12 > 6), error 6; s1 -> g1, error 6; 12 / 24
    assert corrected_undersegmentation_error(sp, gt) == pytest.approx(12 / 24)
    # ASA over labelled pixels: s0 best 6 (g0), s1 best 12 (g1); 18 / 24
    assert achievable_segmentation_accuracy(sp, gt) == pytest.approx(18 / 24)
    # the background value is configurable
    assert corrected_undersegmentation_error(sp, gt + 1, background=0) == pytest.approx(0.5)


def test_unassigned_superpixel_pixels():
    # halves, but the band cols 2-3 is unassigned (-1): each such pixel is its own superpixel
    sp = np.repeat(np.array([[0, 0, -1, -1, 1, 1]], dtype=np.int32), 6, axis=0)
    # UE: g0 <- s0 (12) + 6 singletons; g1 <- 6 singletons + s1 (12); (36 - 36) / 36 = 0
    assert undersegmentation_error(sp, GT_HALVES) == 0.0
    assert corrected_undersegmentation_error(sp, GT_HALVES) == 0.0
    assert achievable_segmentation_accuracy(sp, GT_HALVES) == 1.0
    # boundaries at cols 1|2 and 3|4 -> sp boundary cols 1-4 cover gt boundary cols 2-3
    assert boundary_recall(sp, GT_HALVES, tolerance=0) == 1.0


def test_boundary_recall_hand_computed():
    # gt boundary = cols 2 and 3, all rows: 12 px
    shifted = np.repeat(np.array([[0, 0, 0, 0, 1, 1]], dtype=np.int32), 6, axis=0)
    # sp boundary = cols 3, 4: exact hits = col 3 (6 px) -> 6/12 ; col 2 at distance 1
    assert boundary_recall(shifted, GT_HALVES, tolerance=0) == pytest.approx(0.5)
    assert boundary_recall(shifted, GT_HALVES, tolerance=1) == 1.0
    # top half split like the gt, bottom half one superpixel:
    #   rows 0-2: labels 0 | 1 -> boundary at cols 2, 3; rows 2, 3 are boundary rows (0/1 vs 2)
    sp = np.full((6, 6), 2, dtype=np.int32)
    sp[:3, :3], sp[:3, 3:] = 0, 1
    # gt boundary px (rows x cols 2, 3): rows 0-2 hit (6), row 3 on the horizontal boundary (2),
    # row 4 at distance 1 (2), row 5 at distance 2 (2)
    assert boundary_recall(sp, GT_HALVES, tolerance=0) == pytest.approx(8 / 12)
    assert boundary_recall(sp, GT_HALVES, tolerance=1) == pytest.approx(10 / 12)
    assert boundary_recall(sp, GT_HALVES, tolerance=1.5) == pytest.approx(10 / 12)  # diagonal sqrt(5) > 1.5
    assert boundary_recall(sp, GT_HALVES, tolerance=2) == 1.0
    # a bool boundary map gives the same answer; a single superpixel recalls nothing
    assert boundary_recall(sp, label_boundaries(GT_HALVES), tolerance=1) == pytest.approx(10 / 12)
    assert boundary_recall(np.zeros((6, 6), dtype=np.int32), GT_HALVES) == 0.0


def _reference(labels, gt, background=-1):
    """Straightforward loops over superpixels and segments (each unassigned pixel a singleton)."""
    lab = labels.astype(np.int64).copy()
    neg = np.flatnonzero(lab.ravel() < 0)
    lab.ravel()[neg] = lab.max() + 1 + np.arange(neg.size)
    sps = np.unique(lab)
    segs = [g for g in np.unique(gt) if g != background]
    n = int(np.count_nonzero(gt != background))
    ue = sum(int(np.count_nonzero(lab == s)) for g in segs for s in sps if np.any((lab == s) & (gt == g)))
    ue = (ue - n) / n
    cue = asa = 0
    unassigned = set(lab.ravel()[neg].tolist())
    for s in sps:
        in_s = lab == s
        overlaps = [int(np.count_nonzero(in_s & (gt == g))) for g in np.unique(gt)]
        if s not in unassigned:
            cue += int(in_s.sum()) - max(overlaps)
        asa += max([int(np.count_nonzero(in_s & (gt == g))) for g in segs] or [0])
    return ue, cue / n, asa / n


@pytest.mark.parametrize("big_labels", [False, True])
def test_superpixel_metrics_match_reference_loops(big_labels):
    rng = np.random.default_rng(7)
    for _ in range(5):
        gt = rng.integers(-1, 3, size=(7, 9)).astype(np.int32)
        labels = rng.integers(-1, 6, size=(7, 9)).astype(np.int64)
        if big_labels:  # sparse, huge label values take the np.unique path
            labels = np.where(labels >= 0, labels * 10**12, -1)
        ue, cue, asa = _reference(labels, gt)
        assert undersegmentation_error(labels, gt) == pytest.approx(ue)
        assert corrected_undersegmentation_error(labels, gt) == pytest.approx(cue)
        assert achievable_segmentation_accuracy(labels, gt) == pytest.approx(asa)


@pytest.mark.parametrize(
    "fn",
    [undersegmentation_error, corrected_undersegmentation_error, achievable_segmentation_accuracy, boundary_recall],
)
def test_superpixel_metrics_bad_input(fn):
    with pytest.raises(ParameterError, match="labels"):
        fn(GT_HALVES.astype(np.float32), GT_HALVES)
    with pytest.raises(ParameterError, match="labels"):
        fn(GT_HALVES.astype(bool), GT_HALVES)
    with pytest.raises(ParameterError, match="gt_"):
        fn(GT_HALVES, GT_HALVES[:, :5])
    with pytest.raises(ParameterError, match="gt_"):
        fn(GT_HALVES, GT_HALVES.astype(np.float64))


def test_superpixel_metrics_empty_ground_truth():
    for fn in (undersegmentation_error, corrected_undersegmentation_error, achievable_segmentation_accuracy):
        with pytest.raises(ParameterError, match="gt_segments"):
            fn(GT_HALVES, np.full((6, 6), -1, dtype=np.int32))
    with pytest.raises(ParameterError, match="gt_boundaries"):
        boundary_recall(GT_HALVES, np.zeros((6, 6), dtype=np.int32))
    with pytest.raises(ParameterError, match="tolerance"):
        boundary_recall(GT_HALVES, GT_HALVES, tolerance=-1)
