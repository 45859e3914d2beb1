import os

import numpy as np
import OpenEXR
import pytest

import depthkey
from depthkey import Calibration, read_plate, write_plate
from depthkey.errors import CalibrationError, ColorEncodingError, PlateError

from conftest import step_scene, write_exr_parts


def test_independent_writer_is_read_exactly(independent_plate):
    rgb, z = step_scene()
    z[2, 3] = 0.0  # no measurement
    z[4, 5] = np.inf
    hm = np.array([[12, 0, 1.5], [0, 12, -0.5], [0, 0, 1]], np.float32)
    dist = np.array([-0.05, 0.01, 0.001, -0.002, 0.0], np.float32)
    kt = np.array([[20, 0, 8], [0, 20, 4.5], [0, 0, 1]], np.float32)
    path = independent_plate(
        rgb=rgb, z=z,
        rgb_extra={"depthkey:colorEncoding": "linear-rec709", "depthkey:frame": 1017},
        depth_extra={"depthkey:homography": hm, "depthkey:tofIntrinsics": kt, "depthkey:tofDistortion": dist},
        extra_depth_channels={"confidence": np.full(z.shape, 0.25, np.float32)},
    )
    plate = read_plate(path)
    assert plate.layout == "depthkey-v1"
    assert plate.rgb_size == (192, 108) and plate.tof_size == (16, 9)
    np.testing.assert_allclose(plate.rgb, rgb.astype(np.float16).astype(np.float32), atol=1e-6)
    assert np.isnan(plate.depth[2, 3]) and np.isnan(plate.depth[4, 5])
    ok = np.isfinite(z) & (z > 0)
    np.testing.assert_array_equal(plate.depth[ok], z[ok])
    assert plate.calib.model == "homography" and plate.calib.source == "header"
    np.testing.assert_allclose(plate.calib.homography, hm)
    np.testing.assert_allclose(plate.calib.tof_distortion, dist, rtol=1e-6)
    np.testing.assert_allclose(plate.calib.tof_intrinsics, kt)
    np.testing.assert_allclose(plate.confidence, 0.25)
    assert plate.frame == 1017 and plate.color_encoding == "linear-rec709"


def test_independent_two_lens_and_logc3(independent_plate):
    from depthkey.color import encode_from_linear

    rgb, z = step_scene()
    logc = encode_from_linear(rgb, "arri-logc3")
    t = np.eye(4, dtype=np.float32)
    t[0, 3] = 0.05
    k = np.array([[200, 0, 96], [0, 200, 54], [0, 0, 1]], np.float32)
    kt = np.array([[16.7, 0, 8], [0, 16.7, 4.5], [0, 0, 1]], np.float32)
    path = independent_plate(
        rgb=logc, z=z, rgb_type=np.float32,
        rgb_extra={"depthkey:colorEncoding": "arri-logc3"},
        depth_extra={"depthkey:tofIntrinsics": kt, "depthkey:rgbIntrinsics": k, "depthkey:rgbFromTof": t,
                     "depthkey:tofDistortion": np.zeros(5, np.float32), "depthkey:rgbDistortion": np.zeros(5, np.float32)},
    )
    plate = read_plate(path)
    assert plate.calib.model == "two-lens"
    np.testing.assert_allclose(plate.calib.rgb_from_tof, t)
    assert plate.color_encoding == "arri-logc3"
    # decoded back to scene-linear Rec.709 (AWG3 -> Rec.709 of a Rec.709 colour round-trips)
    np.testing.assert_allclose(plate.rgb, rgb, atol=2e-4)


def test_round_trip_write_read(tmp_path):
    rng = np.random.default_rng(1)
    rgb = rng.random((108, 192, 3)).astype(np.float32)
    z = rng.uniform(0.5, 4, (9, 16)).astype(np.float32)
    z[0, 0] = np.nan
    conf = rng.random((9, 16)).astype(np.float32)
    calib = Calibration.from_mapping({"homography": np.diag([12.0, 12.0, 1.0])}, where="t", source="t")
    gt = {"Z": rng.uniform(0.5, 4, (108, 192)).astype(np.float32), "mask.actor": (rng.random((108, 192)) > 0.5).astype(np.float32)}
    out = write_plate(tmp_path / "rt.exr", rgb, z, calib=calib, confidence=conf, frame=1001,
                      timecode="01:02:03:04", fps=23.976, ground_truth=gt)
    p = read_plate(out)
    np.testing.assert_allclose(p.rgb, rgb, atol=1e-3)  # half
    assert np.isnan(p.depth[0, 0])
    np.testing.assert_array_equal(p.depth[1:], z[1:])
    np.testing.assert_array_equal(p.confidence, conf)
    assert p.calib == calib
    assert (p.frame, p.timecode) == (1001, "01:02:03:04")
    assert abs(p.fps - 24000 / 1001) < 1e-9
    np.testing.assert_allclose(p.ground_truth["Z"], gt["Z"], rtol=1e-4)  # pxr24
    np.testing.assert_array_equal(p.ground_truth["mask.actor"], gt["mask.actor"])
    # no temporary files left next to the output
    assert sorted(os.listdir(tmp_path)) == ["rt.exr"]


def test_inputs_not_modified(tmp_path):
    rgb, z = step_scene()
    z[0, 0] = np.nan
    rgb0, z0 = rgb.copy(), z.copy()
    write_plate(tmp_path / "a.exr", rgb, z)
    np.testing.assert_array_equal(rgb, rgb0)
    np.testing.assert_array_equal(z, z0)


def test_nuke_and_blender_multilayer(tmp_path):
    rgb, _ = step_scene()
    H, W = rgb.shape[:2]
    zfull = np.full((H, W), 2.0, np.float32)
    # (the OpenEXR bindings group dotted channels: pass one (H, W, 3) array per layer)
    nuke = write_exr_parts(tmp_path / "nuke.exr", [("", {}, {"RGB": rgb, "depth.Z": zfull}, (W, H), (W, H))])
    p = read_plate(nuke)
    assert p.layout == "nuke" and p.tof_size == (W, H) and p.calib.model == "coaxial"
    np.testing.assert_allclose(p.depth, 2.0)
    # Blender 5.0 style: one part per pass
    blender = write_exr_parts(tmp_path / "bl.exr", [
        ("ViewLayer.Combined", {}, {"ViewLayer.Combined": rgb}, (W, H), (W, H)),
        ("ViewLayer.Depth", {}, {"ViewLayer.Depth.Z": zfull}, (W, H), (W, H)),
    ])
    p = read_plate(blender)
    assert p.layout == "blender"
    np.testing.assert_allclose(p.rgb, rgb, atol=1e-6)
    # Blender 4.x style: one part
    single = write_exr_parts(tmp_path / "bl4.exr", [
        ("", {}, {"RenderLayer.Combined": rgb, "RenderLayer.Depth.Z": zfull}, (W, H), (W, H))])
    p = read_plate(single)
    assert p.layout == "blender"
    np.testing.assert_allclose(p.rgb, rgb, atol=1e-6)


def test_sidecar_and_explicit_calibration_override(independent_plate, tmp_path):
    import json

    path = independent_plate(depth_extra={"depthkey:homography": np.diag([12, 12, 1]).astype(np.float32)})
    side = str(path) + ".calib.json"
    with open(side, "w") as fh:
        json.dump({"version": 1, "homography": [[12, 0, 2], [0, 12, 0], [0, 0, 1]]}, fh)
    p = read_plate(path)
    assert p.calib.source.startswith("sidecar:") and p.calib.homography[0, 2] == 2
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"depthkey:homography": [[12, 0, 3], [0, 12, 0], [0, 0, 1]]}))
    p = read_plate(path, calibration=other)
    assert p.calib.source.startswith("file:") and p.calib.homography[0, 2] == 3


# ---------------------------------------------------------------- bad input

def _expect(exc, match, fn, *a, **k):
    with pytest.raises(exc, match=match) as info:
        fn(*a, **k)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_missing_file(tmp_path):
    msg = _expect(PlateError, "file not found", read_plate, tmp_path / "nope.exr")
    assert "nope.exr" in msg


def test_corrupt_and_truncated(independent_plate, tmp_path):
    good = independent_plate()
    data = open(good, "rb").read()
    (tmp_path / "trunc.exr").write_bytes(data[: len(data) // 2])
    _expect(PlateError, r"trunc\.exr.*(truncated|corrupt|cannot)", read_plate, tmp_path / "trunc.exr")
    (tmp_path / "junk.exr").write_bytes(b"this is not an exr at all")
    _expect(PlateError, r"junk\.exr: not an OpenEXR", read_plate, tmp_path / "junk.exr")
    (tmp_path / "head.exr").write_bytes(data[:40])
    _expect(PlateError, r"head\.exr", read_plate, tmp_path / "head.exr")


@pytest.mark.parametrize("drop,match", [
    ("rgb", "missing part 'rgb'"),
    ("depth", "missing part 'depth'"),
    ("G", "part 'rgb' is missing channel 'G'"),
    ("Z", "part 'depth' is missing channel 'Z'"),
])
def test_missing_parts_and_channels(independent_plate, drop, match):
    path = independent_plate(drop=(drop,))
    msg = _expect(PlateError, match, read_plate, path)
    assert os.path.basename(path) in msg


def test_wrong_channel_types(independent_plate):
    _expect(PlateError, "channel 'Z' must be float, found half", read_plate, independent_plate(z_type=np.float16))
    _expect(PlateError, "channel 'R' must be half or float, found uint", read_plate, independent_plate(name="u.exr", rgb_type=np.uint32))


def test_depth_all_invalid(independent_plate):
    rgb, z = step_scene()
    _expect(PlateError, "no valid sample", read_plate, independent_plate(rgb=rgb, z=np.zeros_like(z)))
    _expect(PlateError, "no valid sample", read_plate, independent_plate(name="n.exr", rgb=rgb, z=np.full_like(z, np.nan)))


def test_bad_calibration(independent_plate):
    k = np.eye(3, dtype=np.float32)
    _expect(CalibrationError, "missing depthkey:rgbFromTof", read_plate,
            independent_plate(depth_extra={"depthkey:tofIntrinsics": k * 10, "depthkey:rgbIntrinsics": k * 100}))
    sing = np.array([[1, 2, 0], [2, 4, 0], [0, 0, 0]], np.float32)
    _expect(CalibrationError, "homography is singular", read_plate,
            independent_plate(name="s.exr", depth_extra={"depthkey:homography": sing}))
    _expect(CalibrationError, "unsupported depthkey:version 2", read_plate,
            independent_plate(name="v.exr", depth_extra={"depthkey:version": 2}))


def test_unknown_encoding(independent_plate):
    msg = _expect(ColorEncodingError, "arri-logc9", read_plate,
                  independent_plate(rgb_extra={"depthkey:colorEncoding": "arri-logc9"}))
    assert "linear-rec709" in msg and "plate.exr" in msg


def test_mismatched_aspect_without_calibration(independent_plate):
    rgb, _ = step_scene()
    z = np.full((10, 16), 2.0, np.float32)
    _expect(PlateError, "does not scale uniformly", read_plate, independent_plate(rgb=rgb, z=z))


def test_write_errors_leave_nothing(tmp_path):
    rgb, z = step_scene()
    with pytest.raises(depthkey.OutputError, match="does not exist"):
        write_plate(tmp_path / "no" / "dir.exr", rgb, z)
    with pytest.raises(depthkey.ParameterError, match="depth raster"):
        write_plate(tmp_path / "x.exr", rgb, np.ones((200, 400), np.float32))
    with pytest.raises(ColorEncodingError):
        write_plate(tmp_path / "x.exr", rgb, z, color_encoding="bogus")
    assert os.listdir(tmp_path) == []


def test_exr_writers_refuse_a_name_of_another_format(tmp_path):
    """OpenImageIO picks the format by the name: x.tif would silently be a TIFF, without parts."""
    from depthkey import write_result
    from depthkey.errors import OutputError

    rgb, z = step_scene()
    for name, found in (("x.tif", "'.tif'"), ("x", "no extension"), ("x.exr.png", "'.png'")):
        with pytest.raises(OutputError, match=f"{name}: the OpenEXR output needs a .exr file name, found {found}"):
            write_plate(tmp_path / name, rgb, z)
        with pytest.raises(OutputError, match=f"{name}: the OpenEXR output needs"):
            write_result(tmp_path / name, rgb, {"depth.Z": np.ones(rgb.shape[:2], np.float32)})
    assert os.listdir(tmp_path) == []
    write_plate(tmp_path / "X.EXR", rgb, z)  # the case of the extension does not matter
    assert read_plate(tmp_path / "X.EXR").depth.shape == z.shape


def test_write_result_attributes_of_every_kind_or_a_clear_error(tmp_path):
    import OpenImageIO as oiio

    from depthkey import write_result
    from depthkey.errors import ParameterError

    rgb, _ = step_scene()
    z = {"depth.Z": np.ones(rgb.shape[:2], np.float32)}
    path = write_result(tmp_path / "r.exr", rgb, z, attributes={"a:s": "x", "a:i": 3, "a:f": 0.5, "a:v": (1, 2.5),
                                                               "a:f32": np.float32(0.25), "a:i64": np.int64(7),
                                                               "a:arr": np.array([1.5, 2.0], np.float32)})
    spec = oiio.ImageInput.open(path).spec()
    assert (spec.getattribute("a:s"), spec.getattribute("a:i"), spec.getattribute("a:f")) == ("x", 3, 0.5)
    assert tuple(spec.getattribute("a:v")) == (1.0, 2.5) and tuple(spec.getattribute("a:arr")) == (1.5, 2.0)
    assert (spec.getattribute("a:f32"), spec.getattribute("a:i64")) == (0.25, 7)
    for bad in ({"a:d": {"k": 1}}, {"a:n": None}, {"a:e": ()}, {"a:m": ("x", 1)}):
        with pytest.raises(ParameterError, match="must be a str, int, float or a sequence of numbers"):
            write_result(tmp_path / "bad.exr", rgb, z, attributes=bad)  # was silently dropped
    assert sorted(os.listdir(tmp_path)) == ["r.exr"]


def test_a_failing_exr_write_names_the_file_asked_for(tmp_path):
    """OpenImageIO's own failure (here: the temporary file's folder is gone) is reported under the
    output name, never the hidden temporary one."""
    import OpenImageIO as oiio

    from depthkey.errors import OutputError
    from depthkey.plate import _write_parts

    tmp = str(tmp_path / "gone" / ".r.abc123.tmp.exr")
    spec = oiio.ImageSpec(4, 2, 1, "float")
    with pytest.raises(OutputError) as err:
        _write_parts(tmp, [spec], [np.zeros((2, 4, 1), np.float32)], tmp_path / "r.exr")
    msg = str(err.value)
    assert msg.startswith(f"{tmp_path / 'r.exr'}: cannot open for writing") and ".tmp" not in msg, msg


def test_atomic_output_removes_temp_on_failure(tmp_path):
    from depthkey._io import atomic_output

    with pytest.raises(RuntimeError):
        with atomic_output(tmp_path / "f.exr") as tmp:
            open(tmp, "wb").write(b"partial")
            raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []


def test_confidence_on_another_scale_is_refused(independent_plate, tmp_path):
    """The upscaler compares the confidence with 0.5: a camera SDK's 0..255 would disable that test
    silently, so the reader refuses it with the range found; NaN reads as 0."""
    rgb, z = step_scene()
    conf = np.full_like(z, 200.0)
    conf[0, 0] = 3.0
    path = independent_plate(rgb=rgb, z=z, extra_depth_channels={"confidence": conf})
    _expect(PlateError, "plate.exr: part 'depth' channel 'confidence' must lie in 0..1, found 3..200", read_plate, path)
    ok = np.full_like(z, 0.75)
    ok[1, 2] = np.nan
    plate = read_plate(independent_plate(name="ok.exr", rgb=rgb, z=z, extra_depth_channels={"confidence": ok}))
    assert plate.confidence[1, 2] == 0.0 and plate.confidence[0, 0] == 0.75
    with pytest.raises(depthkey.ParameterError, match=r"confidence must lie in 0\.\.1, found 0\.75\.\.200"):
        write_plate(tmp_path / "w.exr", rgb, z, confidence=np.where(conf > 100, 0.75, 200.0))
    assert not (tmp_path / "w.exr").exists()
