"""A fast all-finite test for large float32 arrays (shared by the superpixel engines and upscalers).

``np.isfinite(a).all()`` allocates a boolean array as large as the frame and runs on one core;
this parallel reduction answers the same question without the temporary. Callers count the bad
values (for the error message) only when it fails. :func:`not_finite_bits` is the per-value test
for kernels that read the data anyway.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["all_finite", "describe_not_finite", "not_finite_bits"]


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


def describe_not_finite(a, channels: str = "RGB", origin: tuple[int, int] = (0, 0)) -> str:
    """``"4 NaN/inf values, the first at x=10, y=10 (channel R)"`` for an (H, W[, C]) array with
    non-finite values (counted here, so call it only when :func:`all_finite` fails); ``origin``
    is added to the position (an EXR data window's top-left pixel)."""
    a = np.asarray(a)
    bad = ~np.isfinite(a)
    n = int(np.count_nonzero(bad))
    if n == 0:
        return "no NaN/inf value"
    first = np.unravel_index(int(np.argmax(bad)), a.shape)
    if a.ndim >= 2:
        where = f"the first at x={first[1] + origin[0]}, y={first[0] + origin[1]}"
    else:
        where = f"the first at index {first[0]}"
    if a.ndim == 3:
        c = int(first[2])
        where += f" (channel {channels[c] if c < len(channels) else c})"
    return f"{n} NaN/inf value{'s' if n != 1 else ''}, {where}"
