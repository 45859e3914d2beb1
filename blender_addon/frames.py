"""Frame numbers and file-name patterns: the core's :mod:`depthkey.frames`, fetched when first used.

One implementation serves ``depthkey process``, the add-on and ``render.py``. The names resolve
lazily so that the add-on still registers, and reports a missing core where it is needed, when the
core cannot be imported.
"""

from __future__ import annotations

from .core import depthkey

__all__ = ["FrameSpecError", "has_token", "expand", "parse_frames", "split_numbered", "find_sequence",
           "sequence_files", "sequence_frames", "result_path"]


def __getattr__(name: str):
    if name in __all__:
        return getattr(depthkey().frames, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
