"""Tests of the committed sample plate ``samples/studio.1001.exr`` and of ``samples/make_sample.py``.

These read the committed files and never render (the script's Blender part is not imported).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from depthkey.plate import read_plate

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
PLATE = SAMPLES / "studio.1001.exr"
PREVIEW = SAMPLES / "studio.1001.preview.png"
CAMERA = SAMPLES / "studio.1001.camera.json"
MASKS = ("actor", "prop", "backdrop", "floor")


@pytest.fixture(scope="module")
def plate():
    assert PLATE.is_file(), f"{PLATE} is missing: rebuild it with samples/make_sample.py"
    return read_plate(PLATE)


@pytest.fixture(scope="module")
def make_sample():
    """The script as a module (its top level imports only numpy; bpy is imported lazily)."""
    spec = importlib.util.spec_from_file_location("make_sample", SAMPLES / "make_sample.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------------------- the committed plate
def test_rasters_and_metadata(plate):
    assert plate.rgb.shape == (1080, 1920, 3)
    assert plate.depth.shape == (90, 160)
    assert plate.rgb.dtype == np.float32 and plate.depth.dtype == np.float32
    assert plate.layout == "depthkey-v1"
    assert plate.frame == 1001
    assert plate.color_encoding == "linear-rec709"


def test_rgb_is_scene_linear_and_exposed(plate):
    rgb = plate.rgb
    assert np.isfinite(rgb).all()
    assert rgb.min() >= 0.0
    median = float(np.median(rgb))
    assert 0.05 < median < 0.5, f"median scene-linear value {median}"
    # denoised, no fireflies: (almost) no pixel is far brighter than its 5x5 neighbourhood
    import cv2

    peak = rgb.max(axis=-1)
    fireflies = int(np.sum(peak > 4.0 * cv2.medianBlur(peak, 5) + 0.5))
    assert fireflies < 50, f"{fireflies} isolated bright pixels"


def test_calibration_is_present_and_coaxial(plate):
    import OpenImageIO as oiio

    assert plate.calib.model == "coaxial"
    assert plate.calib.source == "header"
    np.testing.assert_allclose(plate.calib.tof_to_rgb_homography((160, 90), (1920, 1080)), np.diag([12.0, 12.0, 1.0]))
    inp = oiio.ImageInput.open(str(PLATE))
    try:
        names = []
        sub = 0
        while inp.seek_subimage(sub, 0):
            spec = inp.spec()
            names.append(spec.getattribute("name"))
            if spec.getattribute("name") == "depth":
                assert spec.getattribute("depthkey:version") == 1
            sub += 1
    finally:
        inp.close()
    assert names == ["rgb", "depth", "groundtruth"]


def test_camera_sidecar_holds_the_rgb_intrinsics():
    info = json.loads(CAMERA.read_text(encoding="utf-8"))
    k = np.array(info["rgbIntrinsics"])
    fx = 35.0 / 36.0 * 1920
    np.testing.assert_allclose(k, [[fx, 0, 960], [0, fx, 540], [0, 0, 1]])
    assert info["rgbSize"] == [1920, 1080]
    assert info["objectIndex"] == {"actor": 1, "prop": 2, "backdrop": 3, "floor": 4}


def test_ground_truth_depth_and_masks(plate):
    gt = plate.ground_truth
    assert set(gt) == {"Z", *(f"mask.{m}" for m in MASKS)}
    z = gt["Z"]
    assert z.shape == (1080, 1920)
    assert np.isfinite(z).all(), "every pixel must see a surface"
    assert 1.4 < float(z.min()) and float(z.max()) < 3.01
    masks = {m: gt[f"mask.{m}"] for m in MASKS}
    for name, m in masks.items():
        assert m.shape == (1080, 1920)
        assert set(np.unique(m)) <= {0.0, 1.0}, f"mask {name} is not binary"
        assert m.sum() > 1000, f"mask {name} is (nearly) empty"
    total = sum(masks.values())
    np.testing.assert_array_equal(total, 1.0)  # one object per pixel, all pixels covered
    ranges = {"actor": (1.5, 2.0), "prop": (2.05, 2.5), "backdrop": (2.999, 3.001), "floor": (2.4, 3.001)}
    for name, (lo, hi) in ranges.items():
        sel = masks[name] > 0
        assert lo <= float(z[sel].min()) and float(z[sel].max()) <= hi, (name, z[sel].min(), z[sel].max())


def test_backdrop_depth_is_planar_z(plate):
    """The fronto-parallel backdrop reads 3.0 m everywhere (planar Z, not ray length)."""
    z = plate.ground_truth["Z"]
    back = plate.ground_truth["mask.backdrop"] > 0
    assert back[:50, :50].all() and back[:50, -50:].all()  # the corners see the backdrop
    np.testing.assert_allclose(z[back], 3.0, atol=1e-3)


def test_masks_are_point_samples_at_pixel_centres(plate):
    """The backdrop/floor junction (y = 3 m, z = 0.55 m) projects to v = 540 + fy * 0.55 / 3 = 882.2.

    With point samples at the pixel centres (v + 0.5), row 882 is the first floor row in every
    column; a jittered or box-filtered mask would wander between rows 881 and 883.
    """
    floor = plate.ground_truth["mask.floor"][:, 1200:1900] > 0
    first = np.argmax(floor, axis=0)
    np.testing.assert_array_equal(first, 882)


def test_thin_structures_are_thinner_than_a_tof_pixel(plate):
    """Fingers and strands: actor pixels whose horizontal run is shorter than one ToF pixel (12 px)."""
    actor = plate.ground_truth["mask.actor"] > 0
    # horizontal run lengths of the actor mask in the rows above the shoulders
    rows = actor[:420]
    thin = 0
    for row in rows:
        padded = np.concatenate([[0], row.astype(np.int8), [0]])
        d = np.diff(padded)
        starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
        thin += int(np.sum((ends - starts) < 12))
    assert thin > 200, f"only {thin} thin actor runs: fingers / strands missing"


def test_tof_depth_is_a_noisy_measurement_of_the_ground_truth(plate):
    z_tof = plate.depth
    valid = np.isfinite(z_tof)
    assert valid.mean() > 0.95
    back = plate.ground_truth["mask.backdrop"].reshape(90, 12, 160, 12).min(axis=(1, 3)) > 0
    assert back.sum() > 1000
    assert abs(float(np.nanmedian(z_tof[back & valid])) - 3.0) < 0.02
    assert plate.confidence is not None and plate.confidence.shape == (90, 160)
    assert plate.amplitude is not None and plate.amplitude.shape == (90, 160)


def test_preview_and_sizes():
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(PREVIEW))
    assert inp is not None
    spec = inp.spec()
    inp.close()
    assert spec.width == 960 and spec.nchannels == 3
    total = sum(os.path.getsize(p) for p in (PLATE, PREVIEW, CAMERA))
    assert total < 15e6, f"committed sample files take {total / 1e6:.1f} MB"


# ---------------------------------------------------------------------------- the script's helpers
def test_script_help_does_not_render():
    out = subprocess.run(
        [sys.executable, str(SAMPLES / "make_sample.py"), "--help"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "--scale" in out.stdout and "--out" in out.stdout


def test_intrinsics_convention(make_sample):
    k = make_sample.intrinsics(1920, 1080)
    fx = 35.0 / 36.0 * 1920
    np.testing.assert_allclose(k, [[fx, 0, 960], [0, fx, 540], [0, 0, 1]])
    # the image centre (960, 540) is on the optical axis; a point 1 m right at 2 m depth
    x, y = make_sample.project(k, (1.0, 2.0, make_sample.CAMERA_LOCATION[2]))
    assert y == pytest.approx(540.0) and x == pytest.approx(960.0 + fx / 2.0)


def test_masks_from_index(make_sample):
    index = np.array([[1, 2], [3, 4]], np.int32)
    masks = make_sample.masks_from_index(index)
    assert set(masks) == set(MASKS)
    np.testing.assert_array_equal(masks["actor"], [[1, 0], [0, 0]])
    np.testing.assert_array_equal(masks["floor"], [[0, 0], [0, 1]])
    assert all(m.dtype == np.float32 for m in masks.values())


def test_ground_truth_check_tells_planar_from_radial(make_sample):
    h, w = 18, 32
    k = make_sample.intrinsics(w, h)
    index = np.full((h, w), 3, np.int32)
    planar = np.full((h, w), 3.0, np.float32)
    make_sample.check_ground_truth(planar, index, k)
    yy, xx = np.mgrid[0:h, 0:w]
    ray = np.sqrt(((xx + 0.5 - k[0, 2]) / k[0, 0]) ** 2 + ((yy + 0.5 - k[1, 2]) / k[1, 1]) ** 2 + 1.0)
    with pytest.raises(RuntimeError, match="not planar"):
        make_sample.check_ground_truth((planar * ray).astype(np.float32), index, k)
    holes = planar.copy()
    holes[0, 0] = np.inf
    with pytest.raises(RuntimeError, match="no surface"):
        make_sample.check_ground_truth(holes, index, k)
    index[0, 0] = 0
    with pytest.raises(RuntimeError, match="unknown object index"):
        make_sample.check_ground_truth(planar, index, k)
