"""Keep a frame's working memory mapped from one frame to the next (glibc malloc, Linux).

The superpixel upscaler allocates tens of megabytes of temporaries per 1080p frame (the label
map, the L*a*b* frame, the runs, the depth it paints) and frees them at the end. glibc gives
freed memory at the top of its heap back to the system (and serves large blocks by ``mmap``
each time), so the next frame touches fresh pages again: each first touch is a page fault,
and the kernel zeroes the page. On the 2-core benchmark machine that was about 3,800 faults
(15 MB) a full-setting 1080p frame, costing 45-60 ms of system CPU time a frame (none with the
memory kept; the preview's temporaries are small enough that glibc keeps them anyway).

:func:`keep_heap` asks glibc (``mallopt(M_TOP_PAD, n)``) to keep ``n`` bytes of freed heap
mapped and to grow the heap by that much at a time, and (``M_MMAP_THRESHOLD``) to serve
blocks of up to ``n / 2`` from the heap instead of mapping each one afresh. Only memory that was
touched stays resident, so the resident size after a frame is at most its peak, which it
reached anyway.
The setting is process-wide, like any allocator setting; the upscaler makes it once, sized to
the frame (:func:`pad_for`), and never lowers it. ``DEPTHKEY_MALLOC_PAD=0`` in the
environment leaves the allocator alone (``DEPTHKEY_MALLOC_PAD=<bytes>`` sets the pad). It is a
no-op where there is no glibc ``mallopt`` (macOS, Windows, musl).
"""

from __future__ import annotations

import ctypes
import os
import sys

__all__ = ["keep_heap", "pad_for"]

#: glibc's ``M_TOP_PAD`` and ``M_MMAP_THRESHOLD`` (malloc.h).
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3
#: Bytes of pad per pixel of the frame (a 1080p full-setting frame needs about 256 MB kept).
PAD_PER_PIXEL = 160
#: The pad's bounds, bytes (``mallopt`` takes a C int).
PAD_MIN = 64 * 2**20
PAD_MAX = 2**30

_pad_set = 0


def pad_for(n_pixels: int) -> int:
    """The pad for a frame of ``n_pixels``: :data:`PAD_PER_PIXEL` bytes a pixel, within
    :data:`PAD_MIN` .. :data:`PAD_MAX` (about 330 MB at 1080p)."""
    return int(min(max(PAD_PER_PIXEL * int(n_pixels), PAD_MIN), PAD_MAX))


def _mallopt():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # glibc only: musl's mallopt does nothing
        fn = libc.mallopt
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int]
    fn.restype = ctypes.c_int
    return fn


def keep_heap(pad: int) -> bool:
    """Keep at least ``pad`` bytes of freed heap mapped (module notes). Returns whether the
    allocator keeps a pad of at least that size now. ``DEPTHKEY_MALLOC_PAD`` overrides
    ``pad`` (0: do nothing)."""
    global _pad_set
    env = os.environ.get("DEPTHKEY_MALLOC_PAD")
    if env is not None:
        try:
            pad = int(env)
        except ValueError:
            pad = 0
    pad = int(min(max(pad, 0), PAD_MAX))
    if pad <= 0:
        return False
    if pad <= _pad_set:
        return True
    fn = _mallopt()
    # blocks above the mmap threshold are mapped and unmapped every time whatever the pad (and
    # setting the pad fixes the threshold where it is): blocks up to half the pad come from the heap
    if fn is None or fn(M_TOP_PAD, pad) != 1 or fn(M_MMAP_THRESHOLD, max(32 * 2**20, pad // 2)) != 1:
        return False
    _pad_set = pad
    return True
