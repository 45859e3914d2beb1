"""A fast all-finite test for large float32 arrays (shared by the superpixel engines and upscalers).

``np.isfinite(a).all()`` allocates a boolean array as large as the frame and runs on one core;
this parallel reduction answers the same question without the temporary. Callers count the bad
values (for the error message) only when it fails. :func:`not_finite_bits` is the per-value test
for kernels that read the data anyway.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["all_finite", "not_finite_bits"]


@njit(cache=True, inline="always")
def not_finite_bits(u):
    """The float32 of bit pattern ``u`` (``uint32``, e.g. from ``a.view(np.uint32)``) is NaN
    or +-inf: its exponent is all ones. An integer test, so a fast-math kernel that reads
    the values anyway can check them on the way (fast-math may fold ``x != x`` away)."""
    return (u & np.uint32(0x7F800000)) == np.uint32(0x7F800000)


@njit(cache=True, parallel=True, fastmath={"reassoc"})
def _all_finite_flat(flat):  # pragma: no cover - numba
    # x * 0 is 0 for finite x and NaN for NaN / +-inf; NaN survives the (vectorised) sum;
    # parallel over blocks of 64 Ki values
    n = flat.size
    n_blocks = (n + 65535) >> 16
    part = np.empty(n_blocks, dtype=np.float32)
    for b in prange(n_blocks):
        acc = np.float32(0.0)
        for i in range(b << 16, min(n, (b + 1) << 16)):
            acc += flat[i] * np.float32(0.0)
        part[b] = acc
    ok = True
    for b in range(n_blocks):
        ok = ok and part[b] == 0.0
    return ok


def all_finite(a) -> bool:
    """True when every value of the float32 array ``a`` is finite (no NaN, no +-inf)."""
    a = np.asarray(a)
    if a.dtype != np.float32:
        a = a.astype(np.float32)
    return bool(_all_finite_flat(np.ascontiguousarray(a).reshape(-1)))
