"""numba's parallel chunk size, set and restored safely (shared by the engines and upscalers).

numba's chunk size (``numba.set_parallel_chunksize``) is per calling thread and applies to
every parallel kernel that thread launches. Its context manager ``numba.parallel_chunksize``
is one shared object that keeps a single saved value, so nested uses do not restore: after

    with numba.parallel_chunksize(4):
        with numba.parallel_chunksize(1):
            ...

the thread's chunk size stays 4 (numba 0.68). A library that used it inside a caller's
block would leave the caller's setting changed for good. :func:`chunksize` keeps the previous
value on its own stack frame instead. :func:`own_chunking` runs a public function's kernels
with numba's default (static) scheduling whatever the caller set: the kernels of depthkey
choose their own partitioning (a chunk size of 1 made the superpixel upscaler ten times
slower), and the caller's setting is back in place when the function returns.
"""

from __future__ import annotations

import functools
from contextlib import contextmanager

import numba

__all__ = ["chunksize", "own_chunking"]


@contextmanager
def chunksize(n: int):
    """Run the block with numba's parallel chunk size ``n`` (0 = static) on this thread and
    restore the previous value after it, also when nested or on an exception."""
    old = numba.set_parallel_chunksize(n)
    try:
        yield
    finally:
        numba.set_parallel_chunksize(old)


def own_chunking(fn):
    """Decorator: ``fn`` runs with chunk size 0 (see the module notes); the signature and
    docstring are ``fn``'s."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with chunksize(0):
            return fn(*args, **kwargs)

    return wrapper
