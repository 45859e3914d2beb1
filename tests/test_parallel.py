"""numba's parallel chunk size: depthkey neither changes a caller's setting nor runs under it."""

import inspect

import numba
import numpy as np
import pytest

from depthkey._parallel import chunksize, own_chunking
from depthkey.superpixels import segment
from depthkey.superpixels.slic import slic
from depthkey.upscale import upscale


@pytest.fixture(autouse=True)
def _default_chunksize():
    numba.set_parallel_chunksize(0)
    yield
    numba.set_parallel_chunksize(0)


def _frame(h=48, w=64):
    y, x = np.mgrid[0:h, 0:w]
    rgb = np.zeros((h, w, 3), np.float32)
    rgb[...] = 0.2
    rgb[:, w // 2:] = (0.6, 0.3, 0.1)
    depth = np.where(np.arange(w // 8) < w // 16, 1.0, 2.0)[None, :].repeat(h // 8, 0).astype(np.float32)
    return rgb + 0.001 * ((x + y) % 3)[..., None].astype(np.float32), depth


def test_chunksize_restores_when_nested_and_on_error():
    numba.set_parallel_chunksize(3)
    with chunksize(5):
        assert numba.get_parallel_chunksize() == 5
        with chunksize(1):
            assert numba.get_parallel_chunksize() == 1
        assert numba.get_parallel_chunksize() == 5
        with pytest.raises(RuntimeError):
            with chunksize(2):
                raise RuntimeError("boom")
        assert numba.get_parallel_chunksize() == 5
    assert numba.get_parallel_chunksize() == 3


def test_engine_leaves_the_callers_numba_block_intact():
    # SLIC runs its passes with a chunk size of 1 inside; numba's own context manager keeps a
    # single saved value, so a nested use of it would leave the caller's thread at 4 for good
    rgb, _ = _frame()
    with numba.parallel_chunksize(4):
        slic(rgb, n_segments=12)
        assert numba.get_parallel_chunksize() == 4
    assert numba.get_parallel_chunksize() == 0
    numba.set_parallel_chunksize(7)
    segment(rgb, method="slic", n_segments=12)
    assert numba.get_parallel_chunksize() == 7


def test_own_chunking_runs_with_static_scheduling_and_keeps_the_signature():
    @own_chunking
    def probe(a, *, b=1):
        """Doc."""
        return numba.get_parallel_chunksize()

    numba.set_parallel_chunksize(1)
    assert probe(0) == 0
    assert numba.get_parallel_chunksize() == 1
    assert probe.__doc__ == "Doc." and list(inspect.signature(probe).parameters) == ["a", "b"]
    from depthkey.upscale import superpixel

    assert "thin" in inspect.signature(superpixel).parameters


def test_upscale_under_a_callers_chunk_size_is_unchanged():
    rgb, depth = _frame()
    ref = upscale(rgb, depth, method="superpixel", n_segments=24)
    numba.set_parallel_chunksize(1)
    got = upscale(rgb, depth, method="superpixel", n_segments=24)
    assert numba.get_parallel_chunksize() == 1
    np.testing.assert_array_equal(got, ref)
    # the dispatcher still checks the method's keywords through the wrapper
    with pytest.raises(Exception, match="takes"):
        upscale(rgb, depth, method="superpixel", no_such_param=1)
