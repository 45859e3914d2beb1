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
