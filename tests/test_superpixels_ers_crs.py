"""Tests of depthkey.superpixels.ers (Entropy Rate) and depthkey.superpixels.crs (CRS)."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from scipy import ndimage

from depthkey.errors import ParameterError
from depthkey.superpixels import crs as crs_mod
from depthkey.superpixels import ers as ers_mod
from depthkey.superpixels import segment
from depthkey.superpixels._common import image_to_lab
from depthkey.superpixels.crs import crs
from depthkey.superpixels.ers import ers

H, W = 64, 96
SPLIT_Y, SPLIT_X = 27, 41  # not on any grid line of the tested counts
COLOURS = np.array(
    [[0.80, 0.10, 0.10], [0.10, 0.55, 0.10], [0.10, 0.10, 0.70], [0.60, 0.60, 0.20]],
    dtype=np.float32,
)


def _four_rectangles(noise=0.003, seed=1):
    """Four flat scene-linear colour rectangles with a little noise, and their GT."""
    gt = np.zeros((H, W), dtype=np.int32)
    gt[:SPLIT_Y, SPLIT_X:] = 1
    gt[SPLIT_Y:, :SPLIT_X] = 2
    gt[SPLIT_Y:, SPLIT_X:] = 3
    rng = np.random.default_rng(seed)
    img = COLOURS[gt] + rng.normal(0.0, noise, (H, W, 3)).astype(np.float32)
    return np.clip(img, 0.0, None).astype(np.float32), gt


def _textured(h=40, w=56, seed=3):
    """A smooth colour gradient with noise: no flat regions, no ties."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.stack([0.2 + 0.5 * xx / w, 0.3 + 0.4 * yy / h, 0.5 - 0.3 * xx / w], axis=-1)
    img = img + rng.normal(0.0, 0.03, img.shape)
    return np.clip(img, 0.0, None).astype(np.float32)


def _check_labels(labels, shape):
    assert labels.shape == shape
    assert labels.dtype == np.int32
    n = int(labels.max()) + 1
    assert labels.min() == 0
    assert np.array_equal(np.unique(labels), np.arange(n)), "labels are not 0..n-1"
    four = ndimage.generate_binary_structure(2, 1)
    for lab in range(n):
        _, n_comp = ndimage.label(labels == lab, structure=four)
        assert n_comp == 1, f"label {lab} has {n_comp} 4-connected components"
    return n


def _purity(labels, gt):
    """Every superpixel inside one ground-truth region?"""
    for lab in np.unique(labels):
        if len(np.unique(gt[labels == lab])) != 1:
            return False
    return True


# --------------------------------------------------------------------------------------
# recovery of flat regions, label properties
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"micro_size": 1}, {"connectivity": 4}, {"micro_size": 1, "connectivity": 4}],
    ids=["hierarchical-8", "exact-8", "hierarchical-4", "exact-4"],
)
def test_ers_recovers_flat_regions(kwargs):
    img, gt = _four_rectangles()
    labels = ers(img, n_segments=24, **kwargs)
    n = _check_labels(labels, (H, W))
    assert n == 24  # ERS stops at exactly n_segments clusters
    assert _purity(labels, gt)


def test_crs_recovers_flat_regions():
    img, gt = _four_rectangles()
    # the initial grid (6 x 4 cells of 16 x 16) straddles both GT borders
    labels = crs(img, n_segments=24)
    n = _check_labels(labels, (H, W))
    assert n == 24
    assert _purity(labels, gt)


@pytest.mark.parametrize("n_segments", [1, 7, 60, 300])
def test_counts_and_connectivity_textured(n_segments):
    img = _textured()
    e = ers(img, n_segments=n_segments)
    assert _check_labels(e, img.shape[:2]) == n_segments
    c = crs(img, n_segments=n_segments)
    n_c = _check_labels(c, img.shape[:2])
    assert abs(n_c - n_segments) <= max(2, 0.2 * n_segments)


def test_every_pixel_its_own_segment():
    img = _textured(6, 7)
    assert _check_labels(ers(img, n_segments=42), (6, 7)) == 42
    assert _check_labels(crs(img, n_segments=42), (6, 7)) == 42


def test_single_row_image():
    img = _textured(1, 50)
    assert _check_labels(ers(img, n_segments=5), (1, 50)) == 5
    assert _check_labels(crs(img, n_segments=5), (1, 50)) == 5


# --------------------------------------------------------------------------------------
# ERS: exact mode equals the reference greedy; hierarchical mode keeps the objective
# --------------------------------------------------------------------------------------


def _reference_ers(lab, k, lam=0.5, sigma=5.0):
    """Plain Python transcription of the paper's lazy greedy on a 4-connected grid."""
    h, w, _ = lab.shape
    n = h * w
    lab = lab.astype(np.float64).reshape(n, 3)
    edges = []
    for y in range(h):
        for x in range(w):
            p = y * w + x
            if x + 1 < w:
                edges.append((p, p + 1))
            if y + 1 < h:
                edges.append((p, p + w))
    wt = [math.exp(-np.sum((lab[a] - lab[b]) ** 2) / (2 * sigma**2)) for a, b in edges]
    loop = np.zeros(n)
    for (a, b), we in zip(edges, wt):
        loop[a] += we
        loop[b] += we

    def xlogx(v):
        return v * math.log(v) if v > 0 else 0.0

    def er(i):
        a, b = edges[i]
        we = wt[i]
        return (xlogx(loop[a]) - xlogx(loop[a] - we) + xlogx(loop[b]) - xlogx(loop[b] - we)
                - 2 * xlogx(we))

    def hbits(sa, sb):
        return ((sa + sb) * math.log2(sa + sb) - sa * math.log2(sa) - sb * math.log2(sb))

    max_er = max(er(i) for i in range(len(edges)))
    beta = lam * k * max_er / (1 - 2 / n) / n
    parent = list(range(n))
    size = [1] * n

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i

    heap = [(-(er(i) - beta * 2.0), i) for i in range(len(edges))]
    heapq.heapify(heap)
    count = n
    while count > k and heap:
        _, i = heap[0]
        a, b = edges[i]
        ra, rb = find(a), find(b)
        if ra == rb:
            heapq.heappop(heap)
            continue
        g = er(i) - beta * hbits(size[ra], size[rb])
        heapq.heappop(heap)
        if not heap or g >= -heap[0][0]:
            parent[rb] = ra
            size[ra] += size[rb]
            loop[a] -= wt[i]
            loop[b] -= wt[i]
            count -= 1
        else:
            heapq.heappush(heap, (-g, i))
    return np.array([find(p) for p in range(n)]).reshape(h, w)


def _same_partition(a, b):
    pairs = np.unique(np.stack([a.ravel(), b.ravel()]), axis=1)
    return pairs.shape[1] == len(np.unique(a)) == len(np.unique(b))


def test_ers_exact_mode_matches_reference_greedy():
    img = _textured(12, 15, seed=5)
    lab = image_to_lab(img)
    ours = ers(img, n_segments=9, micro_size=1, connectivity=4)
    ref = _reference_ers(lab, 9)
    assert _same_partition(ours, ref)


def _objective(labels, lab, k, lam=0.5, sigma=5.0):
    """ERS objective (up to constants) of a partition, all intra-cluster edges selected."""
    h, w = labels.shape
    wt, loop, _floop, max_er = ers_mod._build_graph(np.ascontiguousarray(lab), sigma, 4)
    n = h * w
    beta = lam * k * max_er / (1 - 2 / n) / n
    wts = wt.reshape(h, w, 4)
    same = np.zeros((h, w, 4), dtype=bool)
    same[:, :-1, 0] = labels[:, :-1] == labels[:, 1:]
    same[:-1, :, 1] = labels[:-1, :] == labels[1:, :]
    same[:-1, :-1, 2] = labels[:-1, :-1] == labels[1:, 1:]
    same[1:, :-1, 3] = labels[1:, :-1] == labels[:-1, 1:]
    sel = np.where(same, wts, 0.0)
    rest = loop.reshape(h, w) - sel.sum(axis=2)
    rest[:, 1:] -= sel[:, :-1, 0]
    rest[1:, :] -= sel[:-1, :, 1]
    rest[1:, 1:] -= sel[:-1, :-1, 2]
    rest[:-1, 1:] -= sel[1:, :-1, 3]

    def xlogx(v):
        v = np.asarray(v, dtype=np.float64)
        out = np.zeros_like(v)
        pos = v > 0
        out[pos] = v[pos] * np.log(v[pos])
        return out

    entropy = xlogx(loop).sum() - xlogx(np.maximum(rest, 0.0)).sum() - 2 * xlogx(sel).sum()
    sizes = np.bincount(labels.ravel()).astype(np.float64)
    return entropy - beta * np.sum(sizes * np.log2(sizes))


def test_ers_hierarchical_objective_close_to_exact():
    img = _textured(96, 128, seed=7)
    lab = image_to_lab(img)
    k = 48  # S = 256: tile and block stages both run
    exact = ers(img, n_segments=k, micro_size=1)
    fast = ers(img, n_segments=k)
    f_exact = _objective(exact, lab, k)
    f_fast = _objective(fast, lab, k)
    assert abs(f_fast - f_exact) <= 0.01 * abs(f_exact)


# --------------------------------------------------------------------------------------
# CRS: the relaxation lowers the energy of Eq. 1-2; simple-point table
# --------------------------------------------------------------------------------------


def _crs_energy(labels, lab, kappa, beta, vmin=crs_mod._MIN_VARIANCE):
    f = labels.ravel()
    k = f.max() + 1
    n = np.bincount(f, minlength=k).astype(np.float64)
    data = 0.0
    for c in range(3):
        v = lab[..., c].ravel().astype(np.float64)
        s1 = np.bincount(f, v, k)
        s2 = np.bincount(f, v * v, k)
        var = np.maximum(s2 / n - (s1 / n) ** 2, vmin)
        data += 0.5 * np.sum(n * np.log(var))
    yy, xx = np.mgrid[0 : labels.shape[0], 0 : labels.shape[1]]
    comp = 0.0
    for q in (xx.ravel().astype(np.float64), yy.ravel().astype(np.float64)):
        s1 = np.bincount(f, q, k)
        s2 = np.bincount(f, q * q, k)
        comp += np.sum(s2 - s1**2 / n)
    direct = (labels[:, 1:] != labels[:, :-1]).sum() + (labels[1:] != labels[:-1]).sum()
    diag = (labels[1:, 1:] != labels[:-1, :-1]).sum() + (labels[1:, :-1] != labels[:-1, 1:]).sum()
    return data + kappa * comp + beta * direct + beta / math.sqrt(2) * diag


def test_crs_lowers_energy():
    img = _textured(48, 64, seed=11)
    lab = image_to_lab(img)
    ny, nx = crs_mod._grid(48, 64, 30)
    grid = crs_mod._grid_labels(48, 64, ny, nx)
    e0 = _crs_energy(grid, lab, 0.005, 0.3)
    e1 = _crs_energy(crs(img, n_segments=30, iterations=1), lab, 0.005, 0.3)
    e3 = _crs_energy(crs(img, n_segments=30, iterations=3), lab, 0.005, 0.3)
    assert e1 < e0
    assert e3 <= e1 + 1e-6 * abs(e1)


def test_simple_point_table():
    table = crs_mod._SIMPLE
    bit = {name: 1 << k for k, name in enumerate(["N", "NE", "E", "SE", "S", "SW", "W", "NW"])}
    assert not table[0]  # no neighbour in the region: it would vanish
    assert table[bit["N"]]  # one side neighbour
    assert not table[bit["N"] | bit["S"]]  # a one-pixel-wide bridge
    assert table[bit["N"] | bit["NE"] | bit["E"]]  # connected around the corner
    assert not table[bit["N"] | bit["E"]]  # only diagonally joined: removal splits
    assert not table[bit["NE"]]  # diagonal only: not a side neighbour
    assert table[0xFF]


# --------------------------------------------------------------------------------------
# determinism, inputs, dispatcher
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("fn", [ers, crs], ids=["ers", "crs"])
def test_deterministic_and_input_unchanged(fn):
    img = _textured()
    before = img.copy()
    a = fn(img, n_segments=40, seed=3)
    b = fn(img, n_segments=40, seed=3)
    assert np.array_equal(a, b)
    assert np.array_equal(img, before)


@pytest.mark.parametrize("fn", [ers, crs], ids=["ers", "crs"])
def test_precomputed_lab_and_float64(fn):
    img = _textured()
    lab = image_to_lab(img)
    lab_before = lab.copy()
    ref = fn(img, n_segments=40)
    assert np.array_equal(fn(img, n_segments=40, lab=lab), ref)
    assert np.array_equal(lab, lab_before)
    assert np.array_equal(fn(img.astype(np.float64), n_segments=40), ref)


def test_segment_dispatcher():
    img, gt = _four_rectangles()
    assert np.array_equal(segment(img, method="ers", n_segments=24), ers(img, n_segments=24))
    assert np.array_equal(
        segment(img, method="crs", n_segments=24, compactness=0.01),
        crs(img, n_segments=24, compactness=0.01),
    )


@pytest.mark.parametrize("fn", [ers, crs], ids=["ers", "crs"])
@pytest.mark.parametrize(
    "image",
    [
        np.zeros((8, 8), np.float32),
        np.zeros((8, 8, 4), np.float32),
        np.zeros((0, 8, 3), np.float32),
        np.zeros((8, 8, 3), np.uint8),
        np.full((8, 8, 3), np.nan, np.float32),
    ],
    ids=["2d", "4ch", "empty", "uint8", "nan"],
)
def test_bad_image(fn, image):
    with pytest.raises(ParameterError, match="image"):
        fn(image, n_segments=4)


@pytest.mark.parametrize("fn", [ers, crs], ids=["ers", "crs"])
@pytest.mark.parametrize("n", [0, -3, 65, 2.5, True, "10"])
def test_bad_n_segments(fn, n):
    with pytest.raises(ParameterError, match="n_segments"):
        fn(np.zeros((8, 8, 3), np.float32), n_segments=n)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"balance": -1.0}, "balance"),
        ({"balance": float("nan")}, "balance"),
        ({"sigma": 0.0}, "sigma"),
        ({"sigma": "big"}, "sigma"),
        ({"connectivity": 6}, "connectivity"),
        ({"micro_size": 0}, "micro_size"),
        ({"compactness": -1.0}, "compactness"),
        ({"seed": 1.5}, "seed"),
        ({"lab": np.zeros((8, 7, 3), np.float32)}, "lab"),
        ({"lab": np.full((8, 8, 3), np.inf, np.float32)}, "lab"),
    ],
)
def test_ers_bad_parameters(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        ers(np.zeros((8, 8, 3), np.float32), n_segments=4, **kwargs)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"compactness": -0.1}, "compactness"),
        ({"compactness": float("inf")}, "compactness"),
        ({"iterations": 0}, "iterations"),
        ({"iterations": 2.0}, "iterations"),
        ({"clique_cost": -1.0}, "clique_cost"),
        ({"seed": "x"}, "seed"),
        ({"lab": np.zeros((8, 8), np.float32)}, "lab"),
    ],
)
def test_crs_bad_parameters(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        crs(np.zeros((8, 8, 3), np.float32), n_segments=4, **kwargs)
