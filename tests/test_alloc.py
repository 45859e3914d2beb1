"""The allocator setting that keeps a frame's working memory mapped (depthkey._alloc)."""

import os
import subprocess
import sys

import pytest

from depthkey import _alloc

pytestmark = pytest.mark.skipif(_alloc._mallopt() is None, reason="no glibc mallopt here")

_PROBE = """
import resource, sys
import numpy as np
from depthkey import _alloc
ok = _alloc.keep_heap(256 * 2**20)
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
counts = []
for _ in range(3):
    f0 = faults()
    a = np.ones(50 * 2**20 // 8)  # 50 MB, touched
    counts.append(faults() - f0)
    del a
print(ok, *counts)
"""


def _probe(**env):
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True,
                         env=dict(os.environ, **env)).stdout.split()
    return out[0] == "True", [int(c) for c in out[1:]]


def test_kept_heap_serves_the_next_frame_without_page_faults():
    ok, counts = _probe()
    assert ok
    assert counts[0] > 100  # the first 50 MB are fresh pages
    assert counts[1] < 20 and counts[2] < 20  # then the freed memory is reused as it is


def test_the_environment_can_leave_the_allocator_alone():
    ok, counts = _probe(DEPTHKEY_MALLOC_PAD="0")
    assert not ok
    assert min(counts) > 100  # glibc gives the block back and maps it afresh every time


def test_pad_is_sized_to_the_frame_within_bounds():
    assert _alloc.pad_for(1920 * 1080) == 160 * 1920 * 1080
    assert _alloc.pad_for(10) == _alloc.PAD_MIN
    assert _alloc.pad_for(10**9) == _alloc.PAD_MAX
