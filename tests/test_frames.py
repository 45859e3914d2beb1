"""Frame numbers and file-name patterns (depthkey.frames), for the CLI, the add-on and render.py."""

from __future__ import annotations

from pathlib import Path

import pytest

from depthkey import frames
from depthkey.errors import ParameterError

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "studio.1001.exr"


def test_frame_patterns():
    assert frames.expand("/a/shot.####.exr", 1001) == "/a/shot.1001.exr"
    assert frames.expand("/a/shot.####.exr", 7) == "/a/shot.0007.exr"
    assert frames.expand("shot.%04d.exr", 12) == "shot.0012.exr"
    assert frames.expand("shot.#.exr", 12) == "shot.12.exr"
    assert frames.expand("/a.####/shot.##.exr", 5) == "/a.####/shot.05.exr"
    assert frames.parse_frames("1001-1005") == [1001, 1002, 1003, 1004, 1005]
    assert frames.parse_frames("1001-1010x3, 1020") == [1001, 1004, 1007, 1010, 1020]
    for bad in ("10-1", "a", "1-5x0"):
        with pytest.raises(frames.FrameSpecError):
            frames.parse_frames(bad)
    assert frames.find_sequence(str(SAMPLE)) == (str(SAMPLE.parent / "studio.####.exr"), [1001])
    assert frames.result_path("/p/shot.####.exr", "/o", 1001) == "/o/shot.depthkey.1001.exr"
    assert frames.result_path("/p/shot.1001.exr", "/o", 1001) == "/o/shot.depthkey.1001.exr"
    assert frames.result_path("/p/take_2.exr", "/o", None) == "/o/take_2.depthkey.exr"
    assert issubclass(frames.FrameSpecError, ParameterError)  # a user's error: one line in the CLI


def test_sequence_files(tmp_path):
    for name in ("shot.1001.exr", "shot.0999.exr", "shot.12345.exr", "shot.-0001.exr", "shot.1001.exr.bak",
                 "shot.abcd.exr", "shotX1001.exr", "take.1001.exr", "shot.998.exr", "shot.00997.exr"):
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "shot.1002.exr").mkdir()  # a folder is no plate
    # shot.998.exr / shot.00997.exr are not what #### expands 998 / 997 to
    want = [str(tmp_path / n) for n in ("shot.-0001.exr", "shot.0999.exr", "shot.1001.exr", "shot.12345.exr")]
    assert frames.sequence_files(str(tmp_path / "shot.####.exr")) == want
    assert frames.sequence_files(str(tmp_path / "shot.%04d.exr")) == want
    assert frames.sequence_files(str(tmp_path / "take.1001.exr")) == [str(tmp_path / "take.1001.exr")]
    assert frames.sequence_files(str(tmp_path / "none.exr")) == []
    assert frames.sequence_files(str(tmp_path / "nofolder" / "s.####.exr")) == []
    assert frames.sequence_frames(str(tmp_path / "shot.####.exr")) == [-1, 999, 1001, 12345]
    assert frames.sequence_frames(str(tmp_path / "take.1001.exr")) == []
    assert frames.sequence_frames(str(tmp_path / "shot.%d.exr")) == [998, 1001, 12345]  # unpadded names only
    (tmp_path / "two.0007.v0007.exr").write_bytes(b"")
    (tmp_path / "two.0007.v0008.exr").write_bytes(b"")  # the tokens of one name are one frame
    assert frames.sequence_frames(str(tmp_path / "two.####.v####.exr")) == [7]


def test_find_sequence_takes_the_frames_the_pattern_names(tmp_path):
    """From one chosen file (the add-on's Whole Sequence) to its pattern and frames: the same frames
    as the pattern's (a sequence running past 9999 keeps its 5-digit frames)."""
    for name in ("shot.9998.exr", "shot.9999.exr", "shot.10000.exr", "shot.999.exr", "shot.09997.exr"):
        (tmp_path / name).write_bytes(b"")
    pattern, found = frames.find_sequence(str(tmp_path / "shot.9999.exr"))
    assert pattern == str(tmp_path / "shot.####.exr") and found == [9998, 9999, 10000]
    assert found == frames.sequence_frames(pattern)
    assert frames.find_sequence(str(tmp_path / "take.exr")) == (str(tmp_path / "take.exr"), [])
