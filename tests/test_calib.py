import json

import numpy as np
import pytest

from depthkey import Calibration, CalibrationError, load_calibration


def test_models_from_keys():
    assert Calibration.from_mapping({}, where="t", source="t").model == "coaxial"
    c = Calibration.from_mapping({"depthkey:homography": np.eye(3)}, where="t", source="t")
    assert c.model == "homography"
    two = {"tofIntrinsics": np.eye(3) * 100, "rgbIntrinsics": np.eye(3) * 1000, "rgbFromTof": np.eye(4)}
    c = Calibration.from_mapping(two, where="t", source="t")
    assert c.model == "two-lens" and np.all(c.tof_distortion == 0)


def test_header_json_round_trip(tmp_path):
    c = Calibration.from_mapping({"homography": [[12, 0, 1], [0, 12, 2], [0, 0, 1]],
                                  "tofIntrinsics": np.diag([100, 100, 1]), "tofDistortion": [0.1, 0, 0, 0, 0]},
                                 where="t", source="t")
    path = tmp_path / "c.json"
    path.write_text(json.dumps(c.to_json()))
    assert load_calibration(path) == c
    assert Calibration.from_mapping(c.to_header(), where="h", source="h") == c


def test_coaxial_homography_scales():
    h = Calibration().tof_to_rgb_homography((160, 90), (1920, 1080))
    np.testing.assert_allclose(h, np.diag([12, 12, 1]))


@pytest.mark.parametrize("data,match", [
    ({"homography": [[1, 2, 3], [2, 4, 6], [0, 0, 0]]}, "singular"),
    ({"homography": [1, 2, 3]}, "must have 9 values"),
    ({"homography": [[1, 0, 0], [0, 1, 0], [0, 0, float("nan")]]}, "non-finite"),
    ({"tofIntrinsics": np.eye(3)}, "missing depthkey:rgbIntrinsics, depthkey:rgbFromTof"),
    ({"homography": np.eye(3), "tofDistortion": [0.1, 0, 0, 0, 0]}, "tofIntrinsics is missing"),
    ({"tofIntrinsics": -np.eye(3), "rgbIntrinsics": np.eye(3), "rgbFromTof": np.eye(4)}, "positive focal"),
    ({"tofIntrinsics": np.eye(3), "rgbIntrinsics": np.eye(3), "rgbFromTof": np.diag([2.0, 2, 2, 1])}, "rigid"),
    ({"tofIntrinsics": np.eye(3), "rgbIntrinsics": np.eye(3), "rgbFromTof": np.eye(4) * 2}, "last row"),
    ({"version": 7}, "unsupported depthkey:version 7"),
])
def test_bad_calibration(data, match):
    with pytest.raises(CalibrationError, match=match) as info:
        Calibration.from_mapping(data, where="shot.exr", source="t")
    assert str(info.value).startswith("shot.exr: ")


def test_bad_json(tmp_path):
    p = tmp_path / "c.json"
    p.write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_calibration(p)
    with pytest.raises(CalibrationError, match="not found"):
        load_calibration(tmp_path / "missing.json")
