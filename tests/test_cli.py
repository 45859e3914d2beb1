import os
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest

from conftest import step_scene


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "depthkey", *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize("args", [["--help"], ["info", "--help"], ["process", "--help"]])
def test_help_everywhere(args):
    r = run(*args)
    assert r.returncode == 0 and "usage: depthkey" in r.stdout


def test_no_command_prints_help():
    r = run()
    assert r.returncode == 2 and "COMMAND" in r.stdout


def test_info(independent_plate):
    hm = np.diag([12, 12, 1]).astype(np.float32)
    path = independent_plate(rgb_extra={"depthkey:colorEncoding": "srgb", "depthkey:frame": 1001},
                             depth_extra={"depthkey:homography": hm})
    r = run("info", path)
    assert r.returncode == 0, r.stderr
    assert "rgb raster:   192x108" in r.stdout
    assert "tof raster:   16x9 (144 of 144 samples valid)" in r.stdout
    assert "encoding:     srgb" in r.stdout and "model: homography" in r.stdout and "frame:        1001" in r.stdout


def test_process_writes_depth_and_key(independent_plate, tmp_path):
    path = independent_plate()
    out = tmp_path / "out" / "res.exr"
    out.parent.mkdir()
    r = run("process", path, "-o", out, "--near", "0.5", "--far", "2", "--preview", tmp_path / "out" / "p.png")
    assert r.returncode == 0, r.stderr
    assert "wrote exr:" in r.stdout and "wrote preview:" in r.stdout
    inp = oiio.ImageInput.open(str(out))
    spec = inp.spec()
    names = list(spec.channelnames)
    assert names == ["R", "G", "B", "confidence.A", "depth.Z", "key.A", "superpixel.id"]
    assert spec.getattribute("depthkey:method") == "superpixel"
    px = inp.read_image(0, 0, 0, len(names), "float")
    inp.close()
    rgb, _ = step_scene()
    np.testing.assert_allclose(px[..., :3], rgb, atol=1e-3)
    conf, z, key, ids = (px[..., names.index(n)] for n in ("confidence.A", "depth.Z", "key.A", "superpixel.id"))
    assert abs(z[50, 10] - 1.0) < 1e-4 and abs(z[50, 180] - 3.0) < 1e-4
    assert key[50, 10] == 1 and key[50, 180] == 0
    assert set(np.unique(key)) <= {0.0, 1.0}
    assert 0.0 <= conf.min() and conf.max() <= 1.0 and conf[50, 10] > 0.5
    assert np.array_equal(ids, np.round(ids)) and ids.min() == 0 and ids.max() >= 4
    # every superpixel has one depth (a constant or plane per region): ids never straddle the step
    assert ids[50, 10] != ids[50, 180]
    assert sorted(os.listdir(out.parent)) == ["p.png", "res.exr"]
    png = oiio.ImageInput.open(str(tmp_path / "out" / "p.png"))
    assert png.spec().width == 3 * 192  # RGB | depth | key
    png.close()


def test_process_other_method_and_fast(independent_plate, tmp_path):
    path = independent_plate()
    out = tmp_path / "bicubic.exr"
    r = run("process", path, "-o", out, "--method", "bicubic")
    assert r.returncode == 0, r.stderr
    inp = oiio.ImageInput.open(str(out))
    assert list(inp.spec().channelnames) == ["R", "G", "B", "depth.Z"]
    inp.close()
    fast = tmp_path / "fast.exr"
    r = run("process", path, "-o", fast, "--fast", "--superpixels", "50", "--key", "0.5:2")
    assert r.returncode == 0, r.stderr
    inp = oiio.ImageInput.open(str(fast))
    spec = inp.spec()
    names = list(spec.channelnames)
    assert spec.getattribute("depthkey:method") == "superpixel (fast)"
    px = inp.read_image(0, 0, 0, len(names), "float")
    inp.close()
    z = px[..., names.index("depth.Z")]
    assert abs(z[50, 10] - 1.0) < 1e-3 and abs(z[50, 180] - 3.0) < 1e-3


@pytest.mark.parametrize("args, needle", [
    (["--superpixels", "0"], "--superpixels: expected at least 1, found 0"),
    (["--segmentation", "watershed"], "segmentation: expected one of 'slic', 'seeds', 'ers', 'crs', found 'watershed'"),
    (["--min-confidence", "1.5"], "--min-confidence: expected a number from 0 to 1, found 1.5"),
    (["--min-confidence", "most"], "--min-confidence: expected a number from 0 to 1, found 'most'"),
])
def test_process_bad_superpixel_options(independent_plate, tmp_path, args, needle):
    out = tmp_path / "o.exr"
    r = run("process", independent_plate(), "-o", out, *args)
    assert r.returncode != 0 and needle in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def _bad_plates(independent_plate, tmp_path):
    rgb, z = step_scene()
    good = independent_plate(name="good.exr")
    data = open(good, "rb").read()
    (tmp_path / "trunc.exr").write_bytes(data[: len(data) * 2 // 3])
    (tmp_path / "corrupt.exr").write_bytes(b"v/1\x01" + bytes(range(256)) * 4)
    return {
        "missing": (tmp_path / "missing.exr", "file not found"),
        "truncated": (tmp_path / "trunc.exr", "trunc.exr"),
        "corrupt": (tmp_path / "corrupt.exr", "corrupt.exr"),
        "no-rgb-part": (independent_plate(name="norgb.exr", drop=("rgb",)), "missing part 'rgb'"),
        "no-depth-part": (independent_plate(name="nodepth.exr", drop=("depth",)), "missing part 'depth'"),
        "no-Z": (independent_plate(name="noz.exr", drop=("Z",)), "missing channel 'Z'"),
        "no-B": (independent_plate(name="nob.exr", drop=("B",)), "missing channel 'B'"),
        "half-Z": (independent_plate(name="halfz.exr", z_type=np.float16), "must be float, found half"),
        "uint-rgb": (independent_plate(name="uint.exr", rgb_type=np.uint32), "must be half or float, found uint"),
        "all-invalid": (independent_plate(name="inv.exr", rgb=rgb, z=np.zeros_like(z)), "no valid sample"),
        "calib-missing": (independent_plate(name="cm.exr", depth_extra={"depthkey:tofIntrinsics": np.eye(3, dtype=np.float32)}),
                          "two-lens calibration is missing"),
        "calib-singular": (independent_plate(name="cs.exr", depth_extra={"depthkey:homography": np.zeros((3, 3), np.float32)}),
                           "singular"),
        "encoding": (independent_plate(name="enc.exr", rgb_extra={"depthkey:colorEncoding": "redlog9"}), "redlog9"),
    }


@pytest.mark.parametrize("case", ["missing", "truncated", "corrupt", "no-rgb-part", "no-depth-part", "no-Z", "no-B",
                                  "half-Z", "uint-rgb", "all-invalid", "calib-missing", "calib-singular", "encoding"])
@pytest.mark.parametrize("command", ["info", "process"])
def test_bad_input_one_line_error_no_output(independent_plate, tmp_path, case, command):
    path, match = _bad_plates(independent_plate, tmp_path)[case]
    outdir = tmp_path / "results"
    outdir.mkdir()
    before = sorted(os.listdir(tmp_path))
    args = ["info", path] if command == "info" else ["process", path, "-o", outdir / "r.exr", "--near", "1", "--far", "2"]
    r = run(*args)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("depthkey: error: ")
    assert os.path.basename(path) in lines[0] and match in lines[0]
    assert "Traceback" not in r.stderr
    assert os.listdir(outdir) == []
    assert sorted(os.listdir(tmp_path)) == before  # inputs untouched, nothing added


def test_bad_parameters_and_output(independent_plate, tmp_path):
    path = independent_plate()
    r = run("process", path, "-o", tmp_path / "r.exr", "--near", "2", "--far", "1")
    assert r.returncode == 1 and "near must be less than far" in r.stderr
    r = run("process", path, "-o", tmp_path / "nodir" / "r.exr")
    assert r.returncode == 1 and "does not exist" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("process", path, "-o", tmp_path / "r.exr", "--near", "abc", "--far", "1")
    assert r.returncode == 2 and "expected metres" in r.stderr
    assert not (tmp_path / "r.exr").exists()


def test_process_sample_plate_keys_the_actor(tmp_path):
    """The demo command on the bundled 1080p sample: the key covers the actor's ground-truth mask."""
    sample = os.path.join(os.path.dirname(__file__), "..", "samples", "studio.1001.exr")
    out = tmp_path / "demo.exr"
    r = run("process", sample, "-o", out, "--near", "1.2", "--far", "2.05")
    assert r.returncode == 0, r.stderr
    from depthkey import read_plate

    gt = read_plate(sample).ground_truth["mask.actor"] > 0.5
    inp = oiio.ImageInput.open(str(out))
    assert (inp.spec().width, inp.spec().height) == (1920, 1080)
    names = list(inp.spec().channelnames)
    k = names.index("key.A")
    key = inp.read_image(0, 0, k, k + 1, "float")[..., 0] > 0.5
    inp.close()
    iou = (key & gt).sum() / (key | gt).sum()
    assert iou > 0.9, iou


def test_process_key_layers_deep(independent_plate, tmp_path):
    path = independent_plate()
    out = tmp_path / "r.exr"
    r = run("process", path, "-o", out, "--key", "0.5:2", "--antialias", "--layers", "2", "--deep")
    assert r.returncode == 0, r.stderr
    spec = oiio.ImageInput.open(str(out)).spec()
    names = list(spec.channelnames)
    assert names[:3] == ["R", "G", "B"]
    assert {"depth.Z", "key.A", "confidence.A", "superpixel.id"} <= set(names)
    layer_alpha = [n for n in names if n.startswith("layer") and n.endswith(".A")]
    assert len(layer_alpha) == 2
    deep = oiio.ImageInput.open(str(tmp_path / "r.deep.exr"))
    assert deep.spec().deep and list(deep.spec().channelnames) == ["R", "G", "B", "A", "Z", "ZBack", "id"]
    deep.close()
    assert sorted(os.listdir(tmp_path)) == ["plate.exr", "r.deep.exr", "r.exr"]


@pytest.mark.parametrize("args,match", [
    (["--layers", "2.6,1.8"], "sorted"),
    (["--key", "2:1"], "near must be less than far"),
    (["--key", "1:2", "--near", "1"], "not both"),
])
def test_process_bad_layer_and_key_options(independent_plate, tmp_path, args, match):
    path = independent_plate()
    r = run("process", path, "-o", tmp_path / "r.exr", *args)
    assert r.returncode == 1 and match in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["plate.exr"]


def _digest(path):
    import hashlib

    return hashlib.sha256(open(path, "rb").read()).hexdigest()


@pytest.mark.parametrize("case", ["result-is-plate", "deep-is-plate", "via-symlink", "via-hardlink",
                                  "result-is-calibration", "result-is-sidecar", "preview-is-result"])
def test_process_never_overwrites_an_input_or_its_own_output(independent_plate, tmp_path, case):
    """Every output name is checked against the inputs (links resolved) and the other outputs,
    before any work: the plate, calibration and sidecar stay byte-identical and nothing is written."""
    import json

    plate = independent_plate(name="shot.exr")
    extra = []
    if case == "result-is-plate":
        out, match = plate, "the result EXR would overwrite the input plate"
    elif case == "deep-is-plate":  # -o r.exr --deep also writes r.deep.exr
        plate = independent_plate(name="r.deep.exr")
        out, extra, match = tmp_path / "r.exr", ["--deep"], "the deep EXR would overwrite the input plate"
    elif case == "via-symlink":
        os.symlink(plate, tmp_path / "link.exr")
        out, match = tmp_path / "link.exr", "would overwrite the input plate"
    elif case == "via-hardlink":
        os.link(plate, tmp_path / "hard.exr")
        out, match = tmp_path / "hard.exr", "would overwrite the input plate"
    elif case == "result-is-calibration":
        cal = tmp_path / "cal.exr"
        cal.write_text(json.dumps({"model": "coaxial"}))
        out, extra, match = cal, ["--calibration", cal], "would overwrite the input calibration"
    elif case == "result-is-sidecar":  # the sidecar ends in .json: reachable through a link
        sidecar = tmp_path / "shot.exr.calib.json"
        sidecar.write_text(json.dumps({"model": "coaxial"}))
        os.symlink(sidecar, tmp_path / "sc.exr")
        out, match = tmp_path / "sc.exr", "would overwrite the input calibration sidecar"
    else:  # an existing result, and a preview name that links to it
        (tmp_path / "r.exr").write_bytes(b"an earlier result")
        os.symlink(tmp_path / "r.exr", tmp_path / "p.png")
        out, extra, match = tmp_path / "r.exr", ["--preview", tmp_path / "p.png"], \
            "given as both the result EXR and the preview image"
    before = {p: _digest(tmp_path / p) for p in os.listdir(tmp_path)}
    r = run("process", plate, "-o", out, "--near", "0.5", "--far", "2", *extra)
    assert r.returncode == 1, r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert {p: _digest(tmp_path / p) for p in os.listdir(tmp_path)} == before


@pytest.mark.parametrize("args,match", [
    (["-o", "{d}/r.png"], "r.png: the result EXR needs a .exr file name, found '.png'"),
    (["-o", "{d}/r"], "the result EXR needs a .exr file name, found no extension"),
    (["-o", "{d}/r.exr", "--preview", "{d}/p.tif"], "p.tif: the preview image needs a .png or .jpg or .jpeg file name"),
])
def test_process_refuses_output_names_of_the_wrong_kind(independent_plate, tmp_path, args, match):
    path = independent_plate()
    r = run("process", path, *[a.format(d=tmp_path) for a in args])
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert match in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["plate.exr"]


def test_process_accepts_an_upper_case_extension_and_a_jpeg_preview(independent_plate, tmp_path):
    path = independent_plate()
    r = run("process", path, "-o", tmp_path / "R.EXR", "--preview", tmp_path / "p.jpg")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["R.EXR", "p.jpg", "plate.exr"]
    assert open(tmp_path / "p.jpg", "rb").read(3) == b"\xff\xd8\xff"  # a JPEG, as named


def _sequence(independent_plate, frames=(1001, 1002, 1003), name="shot"):
    """A plate per frame; frame f's background lies at 2 + (f - 1000) / 10 metres."""
    paths = {}
    for f in frames:
        rgb, _ = step_scene()
        _, z = step_scene(far=2.0 + (f - 1000) / 10)
        paths[f] = independent_plate(name=f"{name}.{f:04d}.exr", rgb=rgb, z=z, rgb_extra={"depthkey:frame": f})
    return paths


def _far_depth(path):
    inp = oiio.ImageInput.open(str(path))
    names = list(inp.spec().channelnames)
    frame = inp.spec().getattribute("depthkey:frame")
    z = inp.read_image(0, 0, 0, len(names), "float")[..., names.index("depth.Z")]
    inp.close()
    return float(z[50, 180]), frame


def test_process_a_sequence_frame_by_frame(independent_plate, tmp_path):
    _sequence(independent_plate)
    out = tmp_path / "out"
    out.mkdir()
    r = run("process", tmp_path / "shot.####.exr", "-o", out / "res.####.exr", "--near", "0.5", "--far", "2",
            "--preview", out / "p.%04d.png")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert [ln.split(" (")[0] for ln in lines[:3]] == ["frame 1001", "frame 1002", "frame 1003"]
    assert "(1/3, " in lines[0] and f"exr {out / 'res.1001.exr'}" in lines[0] and "preview" in lines[0]
    assert lines[3] == "3 frames written"
    assert sorted(os.listdir(out)) == ["p.1001.png", "p.1002.png", "p.1003.png", "res.1001.exr", "res.1002.exr",
                                       "res.1003.exr"]
    for f in (1001, 1002, 1003):  # each result comes from its own plate
        z, frame = _far_depth(out / f"res.{f}.exr")
        assert abs(z - (2.0 + (f - 1000) / 10)) < 1e-4 and frame == f
    # a frame list with a step, a plain output name for one frame
    r = run("process", tmp_path / "shot.%04d.exr", "-o", out / "sub.####.exr", "--frames", "1001-1003x2")
    assert r.returncode == 0, r.stderr
    assert sorted(p for p in os.listdir(out) if p.startswith("sub")) == ["sub.1001.exr", "sub.1003.exr"]
    r = run("process", tmp_path / "shot.####.exr", "-o", out / "one.exr", "--frames", "1002")
    assert r.returncode == 0 and abs(_far_depth(out / "one.exr")[0] - 2.2) < 1e-4, r.stderr
    # plates without a frame number in the header: the results take the file name's
    rgb, z = step_scene()
    for f in (7, 8):
        independent_plate(name=f"bare.{f:04d}.exr", rgb=rgb, z=z)
    r = run("process", tmp_path / "bare.####.exr", "-o", out / "bare.####.exr")
    assert r.returncode == 0, r.stderr
    assert [_far_depth(out / f"bare.{f:04d}.exr")[1] for f in (7, 8)] == [7, 8]
    r = run("process", tmp_path / "bare.0007.exr", "-o", out / "single.exr")  # one plate: its header only
    assert r.returncode == 0 and _far_depth(out / "single.exr")[1] is None


@pytest.mark.parametrize("args, match", [
    (["{d}/shot.####.exr", "-o", "{d}/out/r.exr"], "output {d}/out/r.exr: 3 frames need a frame token in the name"),
    (["{d}/shot.####.exr", "-o", "{d}/out/r.####.exr", "--preview", "{d}/out/p.png"], "preview {d}/out/p.png: 3 frames"),
    (["{d}/shot.####.exr", "-o", "{d}/out/r.####.exr", "--frames", "1002-1004"], "frame 1004: {d}/shot.1004.exr: file not found"),
    (["{d}/shot.####.exr", "-o", "{d}/shot.1003.exr", "--frames", "1001"],
     "the result EXR of frame 1001 would overwrite the input plate {d}/shot.1003.exr"),
    (["{d}/shot.####.exr", "-o", "{d}/out/r.####.exr", "--deep", "--preview", "{d}/out/r.####.deep.png"], None),
    (["{d}/shot.####.exr", "-o", "{d}/out/r.####.exr", "--frames", "1001-1003", "--preview", "{d}/out/r.####.tif"],
     "{d}/out/r.1001.tif: the preview image needs a .png"),
    (["{d}/none.####.exr", "-o", "{d}/out/r.####.exr"], "{d}/none.####.exr: no frame of the sequence found"),
    (["{d}/shot.1001.exr", "-o", "{d}/out/r.exr", "--frames", "1001"], "--frames: the plate {d}/shot.1001.exr has no frame token"),
    (["{d}/shot.####.exr", "-o", "{d}/out/r.####.exr", "--frames", "1003-1001"], "runs backwards"),
    (["{d}/shot.####.exr", "-o", "{d}/nodir/r.####.exr"], "{d}/nodir/r.1001.exr: output folder {d}/nodir does not exist"),
])
def test_a_sequence_is_checked_whole_before_any_frame(independent_plate, tmp_path, args, match):
    _sequence(independent_plate)
    (tmp_path / "out").mkdir()
    before = {p: _digest(tmp_path / p) for p in os.listdir(tmp_path) if p.endswith(".exr")}
    r = run("process", *[a.format(d=tmp_path) for a in args])
    if match is None:  # a legal combination: deep and preview names of their own
        assert r.returncode == 0, r.stderr
        assert len(os.listdir(tmp_path / "out")) == 9
        return
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert match.format(d=tmp_path) in r.stderr, r.stderr
    assert os.listdir(tmp_path / "out") == [] and not (tmp_path / "nodir").exists()
    assert {p: _digest(tmp_path / p) for p in os.listdir(tmp_path) if p.endswith(".exr")} == before


def test_a_failing_frame_stops_the_sequence_and_names_the_frame(independent_plate, tmp_path):
    plates = _sequence(independent_plate)
    data = open(plates[1002], "rb").read()
    open(plates[1002], "wb").write(data[: len(data) // 2])  # truncated on the way from the stage
    out = tmp_path / "out"
    out.mkdir()
    r = run("process", tmp_path / "shot.####.exr", "-o", out / "r.####.exr")
    assert r.returncode == 1
    assert r.stdout.startswith("frame 1001 (1/3") and "1002" not in r.stdout
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("depthkey: error: frame 1002: ") and "shot.1002.exr" in err[0], r.stderr
    assert os.listdir(out) == ["r.1001.exr"]  # the frame before is complete; nothing partial, nothing after


def test_process_sequence_api(independent_plate, tmp_path):
    import depthkey
    from depthkey.errors import PlateError

    plates = _sequence(independent_plate, frames=(7, 8))
    seen = []
    done = depthkey.process_sequence(tmp_path / "shot.####.exr", tmp_path / "r.##.exr", frames=[8, 7, 8],
                                     progress=lambda f, i, n, written, s: seen.append((f, i, n, written["exr"])))
    assert [d["exr"] for d in done] == [str(tmp_path / "r.07.exr"), str(tmp_path / "r.08.exr")]
    assert seen == [(7, 0, 2, done[0]["exr"]), (8, 1, 2, done[1]["exr"])]
    for bad in ([7.5], [None], 1001, []):
        with pytest.raises(depthkey.errors.ParameterError, match="frames: expected"):
            depthkey.process_sequence(tmp_path / "shot.####.exr", tmp_path / "x.####.exr", frames=bad)
    open(plates[8], "wb").write(b"not an exr")
    with pytest.raises(PlateError, match=r"^frame 8: .*shot\.0008\.exr"):  # the error's kind is kept
        depthkey.process_sequence(tmp_path / "shot.####.exr", tmp_path / "s.####.exr")


def test_an_overscan_plate_keeps_its_windows_in_every_result(independent_plate, tmp_path):
    """A plate whose RGB data window overscans the display window (as after undistortion): the
    result EXR and the deep EXR carry the same data and display windows, so they line up with the
    plate in a compositor; info reports them."""
    from depthkey import read_deep, read_plate

    rgb, z = step_scene()
    H, W = rgb.shape[:2]
    extra = {"dataWindow": ((-8, -4), (W - 9, H - 5)), "displayWindow": ((0, 0), (W - 17, H - 9))}
    path = independent_plate(rgb=rgb, z=z, rgb_extra=extra, depth_extra={"displayWindow": extra["displayWindow"]})
    plate = read_plate(path)
    assert plate.origin == (-8, -4) and plate.display_window == (0, 0, W - 16, H - 8) and plate.rgb.shape == rgb.shape
    r = run("info", path)
    assert r.returncode == 0 and f"windows:      data {W}x{H} at (-8,-4), display {W - 16}x{H - 8} at (0,0)" in r.stdout
    r = run("process", path, "-o", tmp_path / "r.exr", "--deep", "--near", "0.5", "--far", "2")
    assert r.returncode == 0, r.stderr
    spec = oiio.ImageInput.open(str(tmp_path / "r.exr")).spec()
    assert (spec.x, spec.y, spec.width, spec.height) == (-8, -4, W, H)
    assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, W - 16, H - 8)
    deep = read_deep(tmp_path / "r.deep.exr")
    assert deep.origin == (-8, -4) and deep.display_origin == (0, 0) and deep.display_size == (W - 16, H - 8)
    dspec = oiio.ImageInput.open(str(tmp_path / "r.deep.exr")).spec()  # and OpenImageIO reads it so
    assert (dspec.x, dspec.y, dspec.full_width, dspec.full_height) == (-8, -4, W - 16, H - 8)
    # a plain plate keeps plain windows
    r = run("process", independent_plate(name="plain.exr"), "-o", tmp_path / "p.exr")
    spec = oiio.ImageInput.open(str(tmp_path / "p.exr")).spec()
    assert (spec.x, spec.y, spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, 0, 0, W, H)


def test_a_plate_with_nan_pixels_is_refused_with_where_they_are(independent_plate, tmp_path):
    rgb, z = step_scene()
    rgb[10, 12, 0] = np.nan
    rgb[40, 30] = np.inf
    H, W = rgb.shape[:2]
    extra = {"dataWindow": ((-5, -2), (W - 6, H - 3)), "displayWindow": ((0, 0), (W - 11, H - 5))}
    path = independent_plate(rgb=rgb, z=z, rgb_extra=extra, depth_extra={"displayWindow": extra["displayWindow"]})
    r = run("process", path, "-o", tmp_path / "r.exr")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    # positions in the file's pixel coordinates (the data window starts at -5, -2)
    assert f"{path}: its RGB has 4 NaN/inf values, the first at x=7, y=8 (channel R)" in r.stderr, r.stderr
    assert not (tmp_path / "r.exr").exists()
    r = run("info", path)
    assert r.returncode == 0 and "warning:      the RGB has 4 NaN/inf values, the first at x=7, y=8" in r.stdout


def test_results_in_another_linear_gamut_say_so(independent_plate, tmp_path):
    """--rgb-encoding linear-acescg: the plate's RGB, the layers' RGB and the deep samples are
    converted to ACEScg; depthkey:colorEncoding and the standard chromaticities attribute name it.
    The default results carry Rec.709 / D65 chromaticities."""
    import colour

    from depthkey import read_deep, read_plate
    from depthkey.color import encode_from_linear

    path = independent_plate()
    r = run("process", path, "-o", tmp_path / "a.exr", "--rgb-encoding", "linear-acescg", "--layers", "1.5", "--deep",
            "--near", "0.5", "--far", "2")
    assert r.returncode == 0, r.stderr
    inp = oiio.ImageInput.open(str(tmp_path / "a.exr"))
    spec = inp.spec()
    names = list(spec.channelnames)
    px = inp.read_image(0, 0, 0, len(names), "float")
    inp.close()
    ap1 = colour.RGB_COLOURSPACES["ACEScg"]
    assert spec.getattribute("depthkey:colorEncoding") == "linear-acescg"
    np.testing.assert_allclose(spec.getattribute("chromaticities"),
                               np.concatenate([ap1.primaries.ravel(), ap1.whitepoint]), atol=1e-6)
    plate_rgb = read_plate(path).rgb
    want = encode_from_linear(plate_rgb, "linear-acescg")
    got = px[..., [names.index(c) for c in "RGB"]]
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-4)
    assert np.abs(got - plate_rgb).max() > 0.05  # really converted (the orange side moves)
    # the near layer holds the orange half, premultiplied: its RGB converted like the plate's
    near = [n for n in names if n.startswith("layer0") and n.endswith(".R")][0][:-2]
    layer = px[..., [names.index(f"{near}.{c}") for c in "RGB"]]
    np.testing.assert_allclose(layer[50, 10], want[50, 10], rtol=2e-3, atol=1e-4)
    deep = read_deep(tmp_path / "a.deep.exr")
    assert deep.attributes["depthkey:colorEncoding"] == "linear-acescg"
    np.testing.assert_allclose(deep.attributes["chromaticities"], spec.getattribute("chromaticities"))
    first = deep.offsets[50 * deep.counts.shape[1] + 10]  # an interior pixel: one opaque sample
    np.testing.assert_allclose([deep.channels[c][first] for c in "RGB"], want[50, 10], rtol=2e-3, atol=1e-3)
    # default: Rec.709 primaries, D65
    r = run("process", path, "-o", tmp_path / "d.exr")
    spec = oiio.ImageInput.open(str(tmp_path / "d.exr")).spec()
    np.testing.assert_allclose(spec.getattribute("chromaticities"), (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290),
                               atol=1e-4)
    assert spec.getattribute("depthkey:colorEncoding") == "linear-rec709"
    r = run("process", path, "-o", tmp_path / "e.exr", "--rgb-encoding", "acescct")
    assert r.returncode == 1 and "rgb_encoding: expected a scene-linear encoding" in r.stderr and "found 'acescct'" in r.stderr
    assert not (tmp_path / "e.exr").exists()


def test_results_keep_the_plates_metadata(independent_plate, tmp_path):
    """Camera and production metadata on the plate's RGB part (as OpenEXR writes it) reach the
    result EXR unchanged; depthkey's own attributes and the file's structure are its own."""
    import OpenEXR

    m = np.arange(16, dtype=np.float32).reshape(4, 4)
    extra = {"owner": "Studio A", "capDate": "2026:12:01 10:11:12", "pixelAspectRatio": 2.0,
             "com.arri.camera.serial": "K1.71234", "camera:iso": 800, "worldToCamera": m,
             "lens:focus": np.array([1.5, 2.5], np.float32), "depthkey:method": "stale", "compression": OpenEXR.PIZ_COMPRESSION}
    path = independent_plate(rgb_extra=extra, depth_extra={"pixelAspectRatio": 2.0})  # shared by all parts
    r = run("process", path, "-o", tmp_path / "r.exr")
    assert r.returncode == 0, r.stderr
    h = OpenEXR.File(str(tmp_path / "r.exr")).header()
    for key in ("owner", "capDate", "com.arri.camera.serial", "camera:iso"):
        assert h[key] == extra[key], key
    assert h["pixelAspectRatio"] == 2.0
    np.testing.assert_array_equal(np.asarray(h["worldToCamera"]), m)
    np.testing.assert_array_equal(np.asarray(h["lens:focus"]), [1.5, 2.5])
    assert h["depthkey:method"] == "superpixel" and h["compression"] == OpenEXR.ZIP_COMPRESSION


def test_the_deep_exr_keeps_the_plates_simple_metadata(independent_plate, tmp_path):
    """The deep EXR (written by depthkey's own writer) takes the plate's string and number
    attributes under their OpenEXR names, and its pixel aspect ratio: an anamorphic plate's deep
    image is anamorphic too. Matrices and vectors are left out."""
    from test_deep import header_attributes

    import struct

    extra = {"owner": "Studio A", "capDate": "2026:12:01 10:11:12", "comments": "take 3", "expTime": 0.02,
             "aperture": 2.8, "xDensity": 72.0, "pixelAspectRatio": 2.0, "screenWindowWidth": 1.5,
             "com.arri.camera.serial": "K1.71234", "camera:iso": 800,
             "worldToCamera": np.eye(4, dtype=np.float32), "depthkey:method": "stale"}
    path = independent_plate(rgb_extra=extra, depth_extra={"pixelAspectRatio": 2.0, "screenWindowWidth": 1.5})
    r = run("process", path, "-o", tmp_path / "r.exr", "--deep")
    assert r.returncode == 0, r.stderr
    attrs, _, _ = header_attributes(tmp_path / "r.deep.exr")
    value = {"string": lambda p: p.decode(), "int": lambda p: struct.unpack("<i", p)[0],
             "float": lambda p: struct.unpack("<f", p)[0]}
    got = {k: value[t](p) for k, (t, p) in attrs.items() if t in value}
    for key in ("owner", "capDate", "comments", "com.arri.camera.serial", "camera:iso"):
        assert got[key] == extra[key], key
    for key in ("expTime", "aperture", "xDensity", "pixelAspectRatio", "screenWindowWidth"):
        assert got[key] == pytest.approx(extra[key]), key
    assert attrs["pixelAspectRatio"][0] == "float"
    assert not {"worldToCamera", "Copyright", "DateTime", "YResolution", "ResolutionUnit"} & set(attrs)
    assert got["depthkey:source"] == "plate.exr" and "depthkey:method" not in got


def test_info_on_a_sequence_reports_its_frames_and_gaps(independent_plate, tmp_path):
    _sequence(independent_plate, frames=(1001, 1002, 1003, 1007, 1010, 1011))
    r = run("info", tmp_path / "shot.####.exr")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == f"sequence:     {tmp_path / 'shot.####.exr'}: 6 frames, 1001-1011, missing 1004-1006, 1008-1009"
    assert lines[1] == f"plate:        {tmp_path / 'shot.1001.exr'}" and "frame:        1001" in lines
    r = run("info", tmp_path / "shot.%04d.exr")
    assert r.returncode == 0 and r.stdout.splitlines()[0].endswith("6 frames, 1001-1011, missing 1004-1006, 1008-1009")
    r = run("info", tmp_path / "none.####.exr")
    assert r.returncode == 1 and "none.####.exr: no frame of the sequence found" in r.stderr


def test_a_closed_pipe_ends_the_output_quietly(independent_plate):
    """depthkey info ... | head: the reader has gone; no 'internal error', no traceback."""
    path = independent_plate()
    rfd, wfd = os.pipe()
    os.close(rfd)  # every write to the pipe now fails with EPIPE
    try:
        r = subprocess.run([sys.executable, "-m", "depthkey", "info", str(path)], stdout=wfd, stderr=subprocess.PIPE,
                           text=True)
    finally:
        os.close(wfd)
    assert r.returncode == 141 and r.stderr == "", r.stderr


def test_process_min_confidence_reaches_the_upscaler(tmp_path):
    from test_pipeline import _blurred_edge_plate, _depth, _in_between

    plate = _blurred_edge_plate(tmp_path / "p.exr", with_confidence=True)
    for name, extra in (("on.exr", []), ("off.exr", ["--min-confidence", "0"])):
        r = run("process", plate, "-o", tmp_path / name, "--superpixels", "144", *extra)
        assert r.returncode == 0, r.stderr
    assert not _in_between(_depth(tmp_path / "on.exr")).any()  # default 0.5: the mixed samples never vote
    assert _in_between(_depth(tmp_path / "off.exr")).sum() > 500  # 0: the channel ignored, the ramp stays


@pytest.mark.parametrize("data_window, display", [(((-12, -2), None), (0, 0, -16, -8)), (((3, 5), None), (0, 0, 10, 12))],
                         ids=["overscan", "inset"])
def test_window_display_crops_or_pads_every_result_to_the_display_window(independent_plate, tmp_path, data_window,
                                                                          display):
    """--window display (what the Blender add-on asks for): every result covers the display window
    exactly, each pixel where the plate's is, nothing where the plate's data window does not reach."""
    from depthkey import read_deep, read_plate

    rgb, z = step_scene()
    H, W = rgb.shape[:2]
    (ox, oy), _ = data_window
    dw, dh = W + display[2], H + display[3]
    extra = {"dataWindow": ((ox, oy), (ox + W - 1, oy + H - 1)), "displayWindow": ((0, 0), (dw - 1, dh - 1))}
    path = independent_plate(rgb=rgb, z=z, rgb_extra=extra, depth_extra={"displayWindow": extra["displayWindow"]})
    plate = read_plate(path)
    r = run("process", path, "-o", tmp_path / "d.exr", "--window", "data", "--deep", "--near", "0.5", "--far", "2")
    assert r.returncode == 0, r.stderr
    r = run("process", path, "-o", tmp_path / "s.exr", "--window", "display", "--deep", "--near", "0.5", "--far", "2")
    assert r.returncode == 0, r.stderr
    full = _read_all(tmp_path / "d.exr")
    inp = oiio.ImageInput.open(str(tmp_path / "s.exr"))
    spec = inp.spec()
    assert (spec.x, spec.y, spec.width, spec.height) == (0, 0, dw, dh)
    assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, dw, dh)
    inp.close()
    shown = _read_all(tmp_path / "s.exr")
    ys, xs = np.mgrid[0:dh, 0:dw]
    u, v = xs - ox, ys - oy
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    for name, arr in shown.items():
        np.testing.assert_array_equal(arr[inside], full[name][v[inside], u[inside]], err_msg=name)
        outside = arr[~inside]
        if name == "depth.Z":
            assert np.isnan(outside).all()
        elif name == "superpixel.id":
            assert (outside == -1).all()
        else:
            assert (outside == 0).all(), name
    np.testing.assert_allclose(shown["R"][inside], plate.rgb[v[inside], u[inside], 0], atol=1e-3)
    deep = read_deep(tmp_path / "s.deep.exr")
    assert deep.origin == (0, 0) and deep.shape == (dh, dw) and deep.display_size == (dw, dh)
    assert (deep.counts[~inside] == 0).all() and (deep.counts[inside] > 0).all()
    # a plate without overscan is the same either way
    plain = independent_plate(name="plain.exr")
    run("process", plain, "-o", tmp_path / "p1.exr")
    run("process", plain, "-o", tmp_path / "p2.exr", "--window", "display")
    a, b = _read_all(tmp_path / "p1.exr"), _read_all(tmp_path / "p2.exr")
    assert all(np.array_equal(a[n], b[n], equal_nan=True) for n in a)


def _read_all(path):
    inp = oiio.ImageInput.open(str(path))
    try:
        names = list(inp.spec().channelnames)
        px = np.asarray(inp.read_image(0, 0, 0, len(names), oiio.FLOAT))
    finally:
        inp.close()
    return {n: px[..., i] for i, n in enumerate(names)}


def test_info_describes_a_result_and_a_deep_exr(independent_plate, tmp_path):
    """depthkey info on what depthkey process wrote: a result (channels, depth, key, layers) and a
    deep EXR (samples), not a misreading of them as plates. The step plate: 1 m left, 3 m right."""
    path = independent_plate(name="step.exr")
    r = run("process", path, "-o", tmp_path / "r.exr", "--key", "0.5:2", "--layers", "2", "--deep")
    assert r.returncode == 0, r.stderr
    r = run("info", tmp_path / "r.exr")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert f"result:       {tmp_path / 'r.exr'}" in out and "method superpixel, from step.exr" in out
    assert "raster:       192x108" in out and "+ 2 depth layers (RGBA)" in out
    assert "channels:     R, G, B, confidence.A, depth.Z, key.A, superpixel.id" in out
    assert "depth range:  1.000 .. 3.000 m" in out
    assert "key:          0.5 .. 2 m, 50.0 % of the pixels keyed" in out
    assert "layers:       layer0" in out and "tof raster" not in out
    r = run("info", tmp_path / "r.deep.exr")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert f"deep image:   {tmp_path / 'r.deep.exr'}" in out and "from step.exr" in out
    assert "raster:       192x108" in out and "state tidy" in out and "0 px empty" in out
    assert "channels:     A, B, G, R, Z, ZBack, id" in out and "depth range:  1.000 .. 3.000 m" in out
    # a plate is still described as a plate
    assert "tof raster:   16x9" in run("info", path).stdout
