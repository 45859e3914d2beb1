"""Tests of depthkey.superpixels: segment(), SLIC, SEEDS and the shared helpers."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from scipy import ndimage

from depthkey.errors import DepthKeyError, ParameterError
from depthkey.superpixels import SUPERPIXEL_METHODS, segment
from depthkey.superpixels._common import (
    enforce_connectivity,
    image_to_lab,
    relabel_sequential,
    validate_image,
)

OURS = ("slic", "seeds")


# ------------------------------------------------------------------------------------------
# fixtures and helpers
# ------------------------------------------------------------------------------------------


def rectangles(h=64, w=96, noise=0.0, seed=0):
    """Four flat, clearly different scene-linear colours in unequal rectangles + GT map."""
    gt = np.zeros((h, w), dtype=np.int32)
    gt[: h // 2 - 5, w // 3 + 7:] = 1
    gt[h // 2 - 5:, : w // 2 + 3] = 2
    gt[h // 2 - 5:, w // 2 + 3:] = 3
    colours = np.array([[0.80, 0.10, 0.05],   # red
                        [0.05, 0.60, 0.10],   # green
                        [0.05, 0.10, 0.70],   # blue
                        [0.90, 0.85, 0.20]],  # yellow
                       dtype=np.float32)
    img = colours[gt]
    if noise:
        img = img + np.random.default_rng(seed).normal(0, noise, img.shape).astype(np.float32)
    return np.ascontiguousarray(img, dtype=np.float32), gt


def textured(h=72, w=104, seed=3):
    """Smooth random colour field (seeded) with some structure, scene-linear."""
    rng = np.random.default_rng(seed)
    small = rng.random((h // 8 + 2, w // 8 + 2, 3)).astype(np.float32)
    img = np.kron(small, np.ones((8, 8, 1), dtype=np.float32))[:h, :w]
    img = ndimage.gaussian_filter(img, (2, 2, 0)) ** 2.2
    return np.ascontiguousarray(img, dtype=np.float32)


def assert_valid_labels(labels, shape):
    """int32, contiguous 0..n-1, and every label one 4-connected region."""
    assert labels.shape == shape
    assert labels.dtype == np.int32
    n = int(labels.max()) + 1
    assert labels.min() == 0
    assert np.array_equal(np.unique(labels), np.arange(n))
    # connectivity, vectorised: label the 4-connected components of the whole map at once
    # (components of different labels are separated by giving every label its own
    # "colour" through the boundary mask) -> the number of components must equal n
    boundary_h = labels[:, 1:] != labels[:, :-1]
    boundary_v = labels[1:, :] != labels[:-1, :]
    comp = _components(labels, boundary_h, boundary_v)
    assert comp == n, f"{comp} 4-connected components for {n} labels"


def _components(labels, bh, bv):
    """Number of 4-connected components of equal label (via scipy.ndimage.label on a
    2x upsampled grid in which label boundaries are walls)."""
    h, w = labels.shape
    grid = np.zeros((2 * h - 1, 2 * w - 1), dtype=bool)
    grid[::2, ::2] = True
    grid[::2, 1::2] = ~bh
    grid[1::2, ::2] = ~bv
    _, n = ndimage.label(grid, structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]])
    return n


def per_label_components(labels):
    """Per-label check with scipy.ndimage.label, vectorised over labels via find_objects."""
    counts = []
    for k, sl in enumerate(ndimage.find_objects(labels + 1)):
        if sl is None:
            counts.append(0)
            continue
        counts.append(ndimage.label(labels[sl] == k)[1])
    return np.array(counts)


def bfs_reference(labels, min_size):
    """Slow reference for the splitting part: raster-order flood fill, no merging."""
    h, w = labels.shape
    out = np.full((h, w), -1, np.int64)
    cur = 0
    for y0 in range(h):
        for x0 in range(w):
            if out[y0, x0] >= 0:
                continue
            lab = labels[y0, x0]
            out[y0, x0] = cur
            q = deque([(y0, x0)])
            while q:
                y, x = q.popleft()
                for yy, xx in ((y, x - 1), (y - 1, x), (y, x + 1), (y + 1, x)):
                    if 0 <= yy < h and 0 <= xx < w and out[yy, xx] < 0 \
                            and labels[yy, xx] == lab:
                        out[yy, xx] = cur
                        q.append((yy, xx))
            cur += 1
    return out


# ------------------------------------------------------------------------------------------
# segment(): every method of ours
# ------------------------------------------------------------------------------------------


def test_methods_table():
    assert set(SUPERPIXEL_METHODS) == {"slic", "seeds", "ers", "crs"}
    assert all(callable(f) for f in SUPERPIXEL_METHODS.values())


# OpenCV's SEEDS never block-updates the outermost blocks, so next to the frame edge only
# its pixel iterations move boundaries (one pixel or so each): give it enough of them.
EXACT_PARAMS = {"slic": {}, "seeds": {"iterations": 10}}


@pytest.mark.parametrize("method", OURS)
def test_flat_regions_recovered_exactly(method):
    img, gt = rectangles()
    labels = segment(img, method=method, n_segments=24, **EXACT_PARAMS[method])
    assert_valid_labels(labels, gt.shape)
    # the label map refines the ground-truth partition: each superpixel in one region
    pairs = np.unique(np.stack([labels.ravel(), gt.ravel()]), axis=1)
    assert pairs.shape[1] == labels.max() + 1
    # ... and every region boundary is a superpixel boundary (implied, checked directly)
    assert np.all((gt[:, 1:] != gt[:, :-1]) <= (labels[:, 1:] != labels[:, :-1]))


@pytest.mark.parametrize("method", OURS)
def test_flat_regions_with_noise(method):
    img, gt = rectangles(noise=0.01, seed=1)
    labels = segment(img, method=method, n_segments=24, **EXACT_PARAMS[method])
    assert_valid_labels(labels, gt.shape)
    # almost every pixel lies in a superpixel whose majority region is its own
    n = labels.max() + 1
    counts = np.zeros((n, 4), dtype=np.int64)
    np.add.at(counts, (labels.ravel(), gt.ravel()), 1)
    asa = counts.max(axis=1).sum() / gt.size
    assert asa > 0.99


@pytest.mark.parametrize("method", OURS)
@pytest.mark.parametrize("n_segments", [10, 60, 300])
def test_valid_and_about_n_segments(method, n_segments):
    img = textured()
    labels = segment(img, method=method, n_segments=n_segments)
    assert_valid_labels(labels, img.shape[:2])
    assert np.all(per_label_components(labels) == 1)
    n = labels.max() + 1
    assert n_segments / 2.5 <= n <= n_segments * 2.5, (n, n_segments)


@pytest.mark.parametrize("method", OURS)
def test_deterministic_and_input_untouched(method):
    img = textured()
    before = img.copy()
    a = segment(img, method=method, n_segments=80, seed=7)
    b = segment(img, method=method, n_segments=80, seed=7)
    assert np.array_equal(a, b)
    assert np.array_equal(img, before)


@pytest.mark.parametrize("method", OURS)
def test_float64_and_non_contiguous_input(method):
    img = textured()
    ref = segment(img, method=method, n_segments=50)
    big = np.zeros((img.shape[0], img.shape[1] * 2, 3), dtype=np.float64)
    big[:, ::2] = img
    view = big[:, ::2]
    assert not view.flags.c_contiguous
    assert np.array_equal(segment(view, method=method, n_segments=50), ref)


@pytest.mark.parametrize("method", OURS)
def test_tiny_images(method):
    img = textured()[:9, :7]
    for n in (1, 4, 63):
        labels = segment(img, method=method, n_segments=n)
        assert_valid_labels(labels, img.shape[:2])


def test_seeds_small_images_valid_or_clear_error():
    # OpenCV's SEEDS crashes (SIGSEGV) when it has to fall back to a single block level;
    # the wrapper must never let it get there
    img = textured()
    for h, w in [(6, 6), (7, 9), (9, 7), (5, 12), (12, 5), (8, 8), (13, 6)]:
        for n in (1, 3, 10, 30):
            n = min(n, h * w)
            labels = segment(img[:h, :w], method="seeds", n_segments=n)
            assert_valid_labels(labels, (h, w))
    for h, w in [(3, 3), (4, 4), (2, 40)]:
        with pytest.raises(ParameterError, match="too small"):
            segment(img[:h, :w], method="seeds", n_segments=2)


def test_slic_one_segment_per_pixel():
    img = textured()[:6, :5]
    labels = segment(img, method="slic", n_segments=30, min_size_factor=0.0)
    assert_valid_labels(labels, (6, 5))


def test_slic_compactness_makes_regular_segments():
    img = textured()
    loose = segment(img, method="slic", n_segments=60, compactness=1.0)
    tight = segment(img, method="slic", n_segments=60, compactness=200.0)

    def boundary_length(lab):
        return np.count_nonzero(lab[:, 1:] != lab[:, :-1]) + \
            np.count_nonzero(lab[1:] != lab[:-1])

    assert boundary_length(tight) < boundary_length(loose)


def test_slic_iteration_parameter():
    img = textured()
    one = segment(img, method="slic", n_segments=60, max_num_iter=1)
    ten = segment(img, method="slic", n_segments=60, max_num_iter=10)
    assert_valid_labels(one, img.shape[:2])
    assert not np.array_equal(one, ten)


def test_slic_independent_of_thread_count():
    import numba

    img = textured(96, 130, seed=4)
    n_threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = segment(img, method="slic", n_segments=90)
    finally:
        numba.set_num_threads(n_threads)
    assert np.array_equal(one, segment(img, method="slic", n_segments=90))


def test_slic_lab_argument_matches():
    img = textured()
    lab = image_to_lab(img)
    from depthkey.superpixels.slic import slic
    assert np.array_equal(slic(img, n_segments=70, lab=lab), slic(img, n_segments=70))


def test_seeds_parameters_used():
    img = textured()
    base = segment(img, method="seeds", n_segments=60)
    other = segment(img, method="seeds", n_segments=60, histogram_bins=3, prior=0,
                    iterations=1, num_levels=3)
    assert_valid_labels(other, img.shape[:2])
    assert not np.array_equal(base, other)


def test_seeds_compactness_accepted_but_validated():
    img = textured()
    a = segment(img, method="seeds", n_segments=40)
    assert np.array_equal(segment(img, method="seeds", n_segments=40, compactness=3.0), a)
    with pytest.raises(ParameterError, match="compactness"):
        segment(img, method="seeds", n_segments=40, compactness=-1.0)


# ------------------------------------------------------------------------------------------
# validation
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", OURS)
@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((8, 8), np.float32), "shape"),
        (np.zeros((8, 8, 4), np.float32), "shape"),
        (np.zeros((8, 8, 3), np.uint8), "dtype"),
        (np.zeros((8, 8, 3), np.int32), "dtype"),
        (np.zeros((0, 8, 3), np.float32), "non-empty"),
    ],
)
def test_bad_image(method, bad, match):
    with pytest.raises(ParameterError, match=match):
        segment(bad, method=method, n_segments=4)


@pytest.mark.parametrize("method", OURS)
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_image(method, value):
    img = textured()
    img[5, 7, 1] = value
    with pytest.raises(ParameterError, match="finite"):
        segment(img, method=method, n_segments=10)


@pytest.mark.parametrize("method", OURS)
@pytest.mark.parametrize("n", [0, -3, 72 * 104 + 1, 2.5, "10", True])
def test_bad_n_segments(method, n):
    with pytest.raises(ParameterError, match="n_segments"):
        segment(textured(), method=method, n_segments=n)


@pytest.mark.parametrize("c", [0.0, -1.0, np.nan, np.inf, "x"])
def test_bad_compactness(c):
    with pytest.raises(ParameterError, match="compactness"):
        segment(textured(), method="slic", n_segments=10, compactness=c)


def test_bad_method_lists_names():
    with pytest.raises(ParameterError, match="method") as info:
        segment(textured(), method="watershed")
    msg = str(info.value)
    assert all(name in msg for name in SUPERPIXEL_METHODS)
    assert "\n" not in msg
    assert isinstance(info.value, ValueError) and isinstance(info.value, DepthKeyError)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"method": "slic", "max_num_iter": 0}, "max_num_iter"),
        ({"method": "slic", "min_size_factor": 2.0}, "min_size_factor"),
        ({"method": "slic", "lab": np.zeros((3, 3, 3), np.float32)}, "lab"),
        ({"method": "seeds", "prior": 9}, "prior"),
        ({"method": "seeds", "histogram_bins": 1}, "histogram_bins"),
        ({"method": "seeds", "num_levels": 1}, "num_levels"),
        ({"method": "seeds", "iterations": -1}, "iterations"),
        ({"method": "slic", "seed": 1.5}, "seed"),
    ],
)
def test_bad_method_parameters(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        segment(textured(), n_segments=10, **kwargs)


def test_missing_method_module_is_a_clear_error(monkeypatch):
    import depthkey.superpixels as sp
    from depthkey.errors import MissingDependencyError

    monkeypatch.setitem(sp.SUPERPIXEL_METHODS, "ers", sp._lazy("no_such_module", "ers"))
    with pytest.raises(MissingDependencyError, match="no_such_module"):
        segment(textured(), method="ers", n_segments=10)


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError):
        segment(textured(), method="slic", n_segments=10, no_such_parameter=1)


# ------------------------------------------------------------------------------------------
# _common helpers
# ------------------------------------------------------------------------------------------


def test_validate_image_returns_float32_view_or_copy():
    img = textured()
    assert validate_image(img, "t") is img
    out = validate_image(img.astype(np.float64), "t")
    assert out.dtype == np.float32 and out.flags.c_contiguous
    with pytest.raises(ParameterError, match="^t: image"):
        validate_image(np.zeros((4, 4)), "t")


def test_enforce_connectivity_splits_like_flood_fill():
    rng = np.random.default_rng(5)
    for _ in range(30):
        h, w = rng.integers(1, 20, 2)
        labels = rng.integers(0, rng.integers(1, 5), (h, w)).astype(
            rng.choice([np.int32, np.int64, np.uint8]))
        out = enforce_connectivity(labels, min_size=0)
        assert np.array_equal(out, bfs_reference(labels, 0))
        assert out.dtype == np.int32


def test_enforce_connectivity_merges_small_fragments():
    rng = np.random.default_rng(6)
    for t in range(60):
        h, w = rng.integers(2, 24, 2)
        labels = rng.integers(0, rng.integers(1, 6), (h, w))
        feat = rng.random((h, w, 3)).astype(np.float32) if t % 2 else None
        min_size = int(rng.integers(1, 9))
        before = labels.copy()
        out = enforce_connectivity(labels, min_size=min_size, image=feat)
        assert np.array_equal(labels, before)
        assert_valid_labels(out, labels.shape)
        sizes = np.bincount(out.ravel())
        if sizes.size > 1:
            assert sizes.min() >= min_size
        # every output segment is a union of whole input components
        comps = bfs_reference(labels, 0)
        pairs = np.unique(np.stack([comps.ravel(), out.ravel()]), axis=1)
        assert pairs.shape[1] == comps.max() + 1


def test_enforce_connectivity_merges_into_most_similar_neighbour():
    # a 2-pixel fragment (label 9) on the boundary between a dark and a bright segment,
    # with the bright colour: it must join the bright one
    labels = np.zeros((6, 8), np.int64)
    labels[:, 4:] = 1
    labels[2:4, 4] = 9
    feat = np.zeros((6, 8, 1), np.float32)
    feat[:, 4:] = 1.0
    out = enforce_connectivity(labels, min_size=3, image=feat)
    assert out[2, 4] == out[0, 7] and out[3, 4] == out[0, 7]
    assert out.max() == 1
    # without features: the neighbour with the longest shared boundary (left: 2 + 0,
    # right: 2 + top 1 + bottom 1 = 4 pixels of boundary) -> right as well
    out = enforce_connectivity(labels, min_size=3)
    assert out[2, 4] == out[0, 7]


def test_enforce_connectivity_bad_input():
    with pytest.raises(ParameterError, match="labels"):
        enforce_connectivity(np.zeros((3, 3), np.float32), min_size=1)
    with pytest.raises(ParameterError, match="min_size"):
        enforce_connectivity(np.zeros((3, 3), np.int32), min_size=-1)
    with pytest.raises(ParameterError, match="image"):
        enforce_connectivity(np.zeros((3, 3), np.int32), min_size=1,
                             image=np.zeros((2, 3, 3), np.float32))


def test_slic_connectivity_matches_public_helper():
    # slic()'s connectivity step on the raw k-means labels must be what
    # enforce_connectivity(labels, image=lab) gives
    import math

    from depthkey.superpixels import _common, slic as slic_mod

    img = textured(90, 120, seed=8)
    lab = image_to_lab(img)
    h, w = lab.shape[:2]
    ny, nx = slic_mod._grid(h, w, 150)
    step = math.sqrt(h * w / (ny * nx))
    raw = np.empty((h, w), np.int32)
    slic_mod._slic_kernel(lab, ny, nx, (10.0 / step) ** 2, 10, np.empty((h, w), np.float32),
                          np.empty((h, w), np.float32), np.empty((h, w), np.float32), raw)
    min_size = int(0.5 * h * w / (ny * nx))
    expected = enforce_connectivity(raw, min_size=min_size, image=lab)
    got = raw.copy()
    _common._enforce_connectivity_kernel(got, min_size, lab, got)
    assert np.array_equal(got, expected)
    # slic() runs the in-place variant, which numbers the same segments differently
    assert same_partition(slic_mod.slic(img, n_segments=150), expected)


def test_slic_without_connectivity_is_the_raw_assignment():
    # enforce_connectivity=False returns the k-means labels as they are: the connectivity
    # step applied to them gives slic()'s default result
    from depthkey.superpixels import slic as slic_mod

    img = textured(90, 120, seed=8)
    lab = image_to_lab(img)
    h, w = lab.shape[:2]
    ny, nx = slic_mod._grid(h, w, 150)
    raw = slic_mod.slic(img, n_segments=150, enforce_connectivity=False)
    assert raw.dtype == np.int32 and raw.shape == (h, w)
    assert 0 <= raw.min() and raw.max() < ny * nx
    min_size = int(0.5 * h * w / (ny * nx))
    assert same_partition(enforce_connectivity(raw, min_size=min_size, image=lab),
                          slic_mod.slic(img, n_segments=150))
    # the raw assignment has fragments that the default merges: the two differ
    assert not same_partition(raw, slic_mod.slic(img, n_segments=150))
    with pytest.raises(ParameterError, match="enforce_connectivity"):
        slic_mod.slic(img, n_segments=150, enforce_connectivity=1)


def same_partition(a, b):
    """True if the label maps ``a`` and ``b`` cut the image into the same segments."""
    pairs = np.unique(np.stack([a.ravel().astype(np.int64), b.ravel().astype(np.int64)]),
                      axis=1)
    return pairs.shape[1] == np.unique(a).size == np.unique(b).size


def test_connectivity_in_place_matches_enforce_connectivity():
    # the in-place step of slic() / seeds() must make the segments of the public helper,
    # keep the label of the raster-first piece of every input label, and leave 0..n-1
    from depthkey.superpixels._common import connectivity_in_place

    rng = np.random.default_rng(11)
    for t in range(80):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        if t % 2:
            labels = rng.integers(0, int(rng.integers(1, 8)), (h, w)).astype(np.int32)
        else:  # blocky maps with a few holes in the label range
            labels = np.kron(rng.integers(0, 30, (h // 4 + 1, w // 4 + 1)),
                             np.ones((4, 4), int))[:h, :w].astype(np.int32)
        min_size = int(rng.integers(0, 8))
        feat = rng.random((h, w, 3)).astype(np.float32) if t % 3 else None
        expected = enforce_connectivity(labels, min_size=min_size, image=feat)
        got = labels.copy()
        n = connectivity_in_place(got, min_size, np.empty((h, w, 0), np.float32)
                                  if feat is None else feat)
        assert same_partition(got, expected)
        assert n == expected.max() + 1
        assert_valid_labels(got, labels.shape)
    # a map that is already connected and dense is left untouched
    labels = np.repeat(np.arange(6, dtype=np.int32), 5).reshape(6, 5)  # one per row
    got = labels.copy()
    assert connectivity_in_place(got, 2, np.empty((6, 5, 0), np.float32)) == 6
    assert np.array_equal(got, labels)
    # a split label: the raster-first piece keeps it, the other piece gets a new id
    labels = np.array([[0, 1, 0], [0, 1, 0]], np.int32)
    got = labels.copy()
    assert connectivity_in_place(got, 0, np.empty((2, 3, 0), np.float32)) == 3
    assert np.array_equal(got, [[0, 1, 2], [0, 1, 2]])


def test_relabel_sequential():
    labels = np.array([[5, 3, 3], [9, 5, -2]])
    out = relabel_sequential(labels)
    assert out.dtype == np.int32
    assert np.array_equal(out, [[2, 1, 1], [3, 2, 0]])
    sparse = np.array([0, 10**12, 7])
    assert np.array_equal(relabel_sequential(sparse), [0, 2, 1])


def test_image_to_lab_matches_colour_science():
    colour = pytest.importorskip("colour")
    rgb = np.random.default_rng(2).random((4, 5, 3)).astype(np.float32) * 1.5
    ref = colour.XYZ_to_Lab(colour.RGB_to_XYZ(rgb.astype(np.float64), "ITU-R BT.709"))
    np.testing.assert_allclose(image_to_lab(rgb), ref, atol=2e-3)


@pytest.mark.parametrize("method", OURS)
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_lab_argument(method, value):
    # slic() and seeds() check a given L*a*b* image inside their own passes (prefix sums,
    # OpenCV input conversion): it must still be a clear error
    img = textured()
    lab = image_to_lab(img)
    lab[9, 4, 2] = value
    with pytest.raises(ParameterError, match="lab.*finite"):
        segment(img, method=method, n_segments=10, lab=lab)
    with pytest.raises(ParameterError, match="lab"):
        segment(img, method=method, n_segments=10, lab=np.zeros(img.shape, np.int32))


def test_seeds_post_step_keeps_opencv_segments():
    # the in-place post-step must give the segments of enforce_connectivity on OpenCV's
    # raw labels (fragments below min_size merged by longest shared boundary)
    from depthkey.superpixels import seeds as seeds_mod

    img = textured(96, 128, seed=4)
    h, w = img.shape[:2]
    lab = image_to_lab(img)
    levels, request = seeds_mod._choose_levels(60, w, h, None)
    unit, n_bad = seeds_mod._lab_to_unit(lab)
    assert n_bad == 0 and unit.min() >= 0.0 and unit.max() <= 1.0
    raw = seeds_mod._opencv_seeds(unit, request, num_levels=levels, prior=2,
                                  histogram_bins=5, iterations=4, double_step=False)
    min_size = int(0.05 * h * w / (raw.max() + 1))
    expected = enforce_connectivity(raw, min_size=min_size)
    got = seeds_mod.seeds(img, n_segments=60, lab=lab)
    assert same_partition(got, expected)
    assert_valid_labels(got, (h, w))


def test_enforce_connectivity_tall_images_cut_into_bands():
    # the union-find works on bands of rows in parallel (>= 128 rows): components that
    # cross the seams must come out whole, numbered as a flood fill numbers them
    rng = np.random.default_rng(12)
    for h, w in ((300, 23), (517, 9)):
        labels = np.kron(rng.integers(0, 3, (h // 3 + 1, w // 3 + 1)),
                         np.ones((3, 3), int))[:h, :w]
        labels[:, w // 2] = 7  # a column crossing every seam: one component
        out = enforce_connectivity(labels, min_size=0)
        assert np.array_equal(out, bfs_reference(labels, 0))


def test_seeds_tiles_run_bands_in_parallel():
    # tiles=2: SEEDS on the two halves at once; labels stay valid, none crosses the seam,
    # each half gets its share of the superpixels; tiles=1 is the whole frame
    img = textured(256, 192, seed=5)
    one = segment(img, method="seeds", n_segments=400, tiles=1)
    two = segment(img, method="seeds", n_segments=400, tiles=2)
    assert_valid_labels(one, (256, 192))
    assert_valid_labels(two, (256, 192))
    assert not set(np.unique(two[127])) & set(np.unique(two[128]))
    assert set(np.unique(one[127])) & set(np.unique(one[128]))  # one band: superpixels cross row 128
    top, bottom = len(np.unique(two[:128])), len(np.unique(two[128:]))
    assert abs(top - bottom) <= 0.2 * max(top, bottom)
    assert abs((two.max() + 1) - (one.max() + 1)) <= 0.25 * (one.max() + 1)
    with pytest.raises(ParameterError, match="tiles"):
        segment(img, method="seeds", n_segments=400, tiles=0)
