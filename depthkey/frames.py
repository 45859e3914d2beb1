"""Frame numbers and file-name patterns, as Blender and Nuke mean them.

Shared by ``depthkey process`` (plate sequences), the Blender add-on and its headless render.

``####`` is a frame number padded to 4 digits (one ``#`` per digit), ``%04d`` the printf form Nuke
also writes; ``1001-1010``, ``1001-1010x2`` and ``1001,1003,1010`` are frame lists.
"""

from __future__ import annotations

import os
import re

from .errors import ParameterError

__all__ = ["FrameSpecError", "has_token", "expand", "parse_frames", "split_numbered", "find_sequence",
           "sequence_files", "sequence_frames", "result_path"]

_TOKEN = re.compile(r"#+|%0?(\d*)d")
_NUMBERED = re.compile(r"^(.*?)(\d+)(\.[A-Za-z0-9]+)$")


class FrameSpecError(ParameterError):
    """A frame list or a file-name pattern cannot be understood."""


def has_token(pattern: str) -> bool:
    return _TOKEN.search(os.path.basename(pattern)) is not None


def expand(pattern: str, frame: int) -> str:
    """``shot.####.exr`` / ``shot.%04d.exr`` with frame 1001 -> ``shot.1001.exr`` (only the file name is expanded)."""
    folder, name = os.path.split(pattern)
    tokens = list(_TOKEN.finditer(name))
    if not tokens:
        raise FrameSpecError(f"{pattern!r} has no frame number token (#### or %04d)")

    def pad(m: re.Match) -> str:
        width = len(m.group(0)) if m.group(0).startswith("#") else int(m.group(1) or 1)
        return f"-{abs(frame):0{width}d}" if frame < 0 else f"{frame:0{width}d}"

    return os.path.join(folder, _TOKEN.sub(pad, name))


def parse_frames(text: str) -> list[int]:
    """``1001-1010``, ``1001-1010x2``, ``1001,1005,1010-1012`` or ``1001`` -> sorted unique frames."""
    frames: set[int] = set()
    for part in str(text).replace(" ", "").split(","):
        m = re.fullmatch(r"(-?\d+)(?:-(-?\d+)(?:x(\d+))?)?", part)
        if not m:
            raise FrameSpecError(f"frames {text!r}: cannot read {part!r} (expected e.g. 1001-1010, 1001-1010x2, 1001,1003)")
        first = int(m.group(1))
        last = int(m.group(2)) if m.group(2) is not None else first
        step = int(m.group(3) or 1)
        if last < first or step < 1:
            raise FrameSpecError(f"frames {text!r}: range {part!r} runs backwards or has a zero step")
        frames.update(range(first, last + 1, step))
    return sorted(frames)


def split_numbered(path: str) -> tuple[str, str, str] | None:
    """``/p/shot.1001.exr`` -> (``/p/shot.``, ``1001``, ``.exr``); None without a frame number."""
    folder, name = os.path.split(path)
    m = _NUMBERED.match(name)
    if not m:
        return None
    return os.path.join(folder, m.group(1)), m.group(2), m.group(3)


def find_sequence(path: str) -> tuple[str, list[int]]:
    """The ``####`` pattern and the frames on disk of the sequence that ``path`` (one frame) belongs to."""
    parts = split_numbered(path)
    if parts is None:
        return path, []
    head, digits, ext = parts
    pattern = head + "#" * len(digits) + ext
    # the frames whose names expand() gives, as for any pattern: frame 10000 of shot.####.exr too
    return pattern, sequence_frames(pattern)


def _on_disk(pattern: str) -> list[tuple[int, str]]:
    folder, name = os.path.split(pattern)
    parts = _TOKEN.split(name)[::2]  # split() also returns the token's group: keep the literal parts
    rx = re.compile("(-?\\d+)".join(re.escape(p or "") for p in parts))
    try:
        names = os.listdir(folder or ".")
    except OSError:
        return []
    found = []
    for n in names:
        m = rx.fullmatch(n)
        path = os.path.join(folder, n)
        # the name expand() gives that frame (so shot.999.exr is no frame of shot.####.exr)
        if m and expand(name, int(m.group(1))) == n and os.path.isfile(path):
            found.append((int(m.group(1)), path))
    return sorted(found)


def sequence_files(pattern: str) -> list[str]:
    """The files on disk that ``pattern`` names: every frame of ``shot.####.exr`` named as
    :func:`expand` names it (at least 4 digits), or the one file of a pattern without a token."""
    if not has_token(pattern):
        return [pattern] if os.path.isfile(pattern) else []
    return [path for _, path in _on_disk(pattern)]


def sequence_frames(pattern: str) -> list[int]:
    """The frame numbers of ``pattern`` (``shot.####.exr``) found on disk, sorted."""
    return [f for f, _ in _on_disk(pattern)] if has_token(pattern) else []  # one name per frame: unique


def result_path(plate: str, out_dir: str, frame: int | None) -> str:
    """Where a plate's result goes: ``shot.1001.exr`` -> ``<out_dir>/shot.depthkey.1001.exr``.

    The frame number stays right before the extension, so Blender and Nuke see a sequence.
    """
    name = os.path.basename(plate)
    stem = re.sub(r"(\.exr)$", "", _TOKEN.sub("", name), flags=re.I)
    stem = re.sub(r"[._-]?\d+$", "", stem) if frame is not None else stem
    stem = stem.rstrip("._-") or "plate"
    suffix = f".{frame:04d}" if frame is not None else ""
    return os.path.join(out_dir, f"{stem}.depthkey{suffix}.exr")
