"""Deep EXRs: sample tables, our writer/reader against OpenImageIO and OpenEXR, deep compositing."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from depthkey.deep import (
    DeepImage,
    _as_half,
    decode_id_manifest,
    deep_samples,
    encode_id_manifest,
    read_deep,
    write_deep,
    write_deep_image,
)
from depthkey.errors import OutputError, ParameterError, PlateError

oiio = pytest.importorskip("OpenImageIO")

FG = np.array([0.8, 0.3, 0.1], np.float32)
BG = np.array([0.1, 0.2, 0.6], np.float32)
OIIOTOOL = Path(sys.executable).with_name("oiiotool")


def disc_scene(W=64, H=48, seed=0):
    """A disc 'actor' at 1.5 m in front of a wall at 3 m; labels disc = 0, wall = 1 (left) / 2."""
    rng = np.random.default_rng(seed)
    ss = 8
    sy, sx = np.mgrid[0:H * ss, 0:W * ss]
    inside = ((sx + 0.5) / ss - 30.3) ** 2 + ((sy + 0.5) / ss - 22.7) ** 2 < 14.2 ** 2
    cov = inside.reshape(H, ss, W, ss).mean(axis=(1, 3)).astype(np.float32)
    rgb = (cov[..., None] * FG + (1 - cov[..., None]) * BG + rng.normal(0, 0.002, (H, W, 3))).astype(np.float32)
    depth = np.where(cov >= 0.5, 1.5, 3.0).astype(np.float32)
    xx = np.arange(W)[None, :] + np.zeros((H, 1), int)
    labels = np.where(cov >= 0.5, 0, np.where(xx < 32, 1, 2)).astype(np.int32)
    return rgb, depth, labels, cov


def expected_counts(depth, labels, threshold):
    """Independent count: 2 where a 4-neighbour has another label and a depth jump > threshold."""
    edge = np.zeros(depth.shape, bool)
    for sl_a, sl_b in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
                       ((slice(None, -1), slice(None)), (slice(1, None), slice(None)))):
        m = (labels[sl_a] != labels[sl_b]) & (np.abs(depth[sl_a] - depth[sl_b]) > threshold)
        edge[sl_a] |= m
        edge[sl_b] |= m
    return np.where(np.isfinite(depth), np.where(edge, 2, 1), 0)


def oiio_deep(path):
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    dd = inp.read_native_deep_image()
    inp.close()
    return spec, dd


def oiio_samples(dd, channel):
    get = dd.deep_value_uint if dd.channeltype(channel) == oiio.UINT else dd.deep_value
    return np.array([get(p, channel, s) for p in range(dd.pixels) for s in range(dd.samples(p))])


def header_attributes(path):
    """name -> (type, payload) of the first header, parsed independently of depthkey."""
    blob = Path(path).read_bytes()
    pos, attrs = 8, {}
    while blob[pos] != 0:
        name_end = blob.index(b"\0", pos)
        type_end = blob.index(b"\0", name_end + 1)
        (size,) = struct.unpack_from("<i", blob, type_end + 1)
        attrs[blob[pos:name_end].decode()] = (blob[name_end + 1:type_end].decode(),
                                              blob[type_end + 5:type_end + 5 + size])
        pos = type_end + 5 + size
    return attrs, pos + 1, blob


def without_attribute(path, name, out):
    """Copy a single-part EXR without one header attribute (chunk offsets shifted to match)."""
    attrs, end, blob = header_attributes(path)
    typ, payload = attrs[name]
    record = name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(payload)) + payload
    start = blob.index(record, 8, end)
    n = struct.unpack("<i", attrs["chunkCount"][1])[0]
    table = np.frombuffer(blob, "<u8", n, end) - len(record)
    Path(out).write_bytes(blob[:start] + blob[start + len(record):end] + table.astype("<u8").tobytes()
                          + blob[end + 8 * n:])
    return out


# ---------------------------------------------------------------------------- sample tables


def test_one_sample_inside_two_at_depth_edges_none_without_depth():
    rgb, depth, labels, _ = disc_scene()
    depth = depth.copy()
    depth[0, :3] = np.nan
    img = deep_samples(rgb, depth, labels=labels, threshold=0.05)
    np.testing.assert_array_equal(img.counts, expected_counts(depth, labels, 0.05))
    assert (img.counts == 2).sum() > 100
    # the wall's two superpixels meet without a depth jump (above the disc): one sample there
    assert np.all(labels[:6, 31:33] > 0) and np.all(img.counts[:6, 31:33] == 1)
    assert img.nsamples == int(img.counts.sum()) and img.state == "tidy"
    assert set(img.channels) == {"R", "G", "B", "A", "Z", "ZBack", "id"}
    assert img.channels["R"].dtype == np.float16 and img.channels["Z"].dtype == np.float32
    assert img.channels["id"].dtype == np.uint32
    assert img.manifest == {0: "superpixel/0", 1: "superpixel/1", 2: "superpixel/2"}


def test_samples_are_tidy_and_flatten_to_the_plate():
    rgb, depth, labels, cov = disc_scene()
    img = deep_samples(rgb, depth, labels=labels)
    off, z, zb = img.offsets, img.channels["Z"], img.channels["ZBack"]
    assert np.all(z <= zb)
    two = np.flatnonzero(img.counts.ravel() == 2)
    front, back = off[two], off[two] + 1
    assert np.all(zb[front] < z[back])
    np.testing.assert_array_equal(z[front], 1.5)
    np.testing.assert_array_equal(z[back], 3.0)
    np.testing.assert_array_equal(img.channels["A"][back], 1.0)
    # the front sample's id is the actor, the back one's a wall superpixel
    assert np.all(img.channels["id"][front] == 0) and np.all(img.channels["id"][back] > 0)
    # front coverage follows the true coverage of the disc
    a = img.channels["A"][front].astype(np.float32)
    assert np.abs(a - cov.ravel()[two]).mean() < 0.05
    flat = img.flatten()
    np.testing.assert_allclose(flat[..., :3], rgb, rtol=2e-3, atol=2e-4)
    np.testing.assert_allclose(flat[..., 3], 1.0, atol=1e-3)


def test_alpha_premultiplies_and_opacity_only():
    rgb, depth, labels, _ = disc_scene()
    alpha = np.random.default_rng(1).uniform(0.2, 1.0, depth.shape).astype(np.float32)
    flat = deep_samples(rgb, depth, labels=labels, alpha=alpha).flatten()
    np.testing.assert_allclose(flat[..., 3], alpha, rtol=2e-3, atol=1e-3)
    np.testing.assert_allclose(flat[..., :3], rgb * alpha[..., None], rtol=3e-3, atol=3e-4)
    op = deep_samples(rgb, depth, labels=labels, opacity_only=True)
    assert set(op.channels) == {"A", "Z", "ZBack"} and op.manifest == {}
    np.testing.assert_allclose(op.flatten()[..., 3], 1.0, atol=1e-3)


def test_float_colour_and_names():
    rgb, depth, labels, _ = disc_scene(16, 12)
    img = deep_samples(rgb, depth, labels=labels, half=False, names={1: "wall/left", 2: "wall/right"})
    assert img.channels["R"].dtype == np.float32
    assert img.manifest == {1: "wall/left", 2: "wall/right"}


def test_half_conversion_matches_numpy():
    rng = np.random.default_rng(0)
    x = (rng.normal(0, 1, 100000) * 10.0 ** rng.integers(-9, 6, 100000)).astype(np.float32)
    x = np.concatenate([x, np.array([0, -0.0, np.inf, -np.inf, np.nan, 65504, 65519, 65520, 1e-8,
                                     2.98e-8, 5.96e-8, 6.1e-5, 2 ** -24 * 1.5, 2 ** -24 * 2.5], np.float32)])
    with np.errstate(over="ignore"):
        np.testing.assert_array_equal(_as_half(x).view(np.uint16), x.astype(np.float16).view(np.uint16))


@pytest.mark.parametrize("kw,match", [
    (dict(labels=np.zeros((3, 3), np.int32)), "labels must have shape"),
    (dict(threshold=-0.1), "threshold"),
    (dict(alpha=np.full((12, 16), 2.0, np.float32)), r"alpha must lie in \[0, 1\]"),
])
def test_bad_sample_parameters(kw, match):
    rgb, depth, labels, _ = disc_scene(16, 12)
    kw = {"labels": labels, **kw}
    with pytest.raises(ParameterError, match=match):
        deep_samples(rgb, depth, **kw)


def test_negative_depths_are_refused():
    rgb, depth, labels, _ = disc_scene(16, 12)
    with pytest.raises(ParameterError, match="negative depths"):
        deep_samples(rgb, depth - 10, labels=labels)


# ---------------------------------------------------------------------------- files


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    rgb, depth, labels, cov = disc_scene()
    path = tmp_path_factory.mktemp("deep") / "plate.deep.exr"
    write_deep(path, rgb, depth, labels=labels, frame=1001)
    return path, rgb, depth, labels


def test_openimageio_reads_it_as_deep(scene_file):
    path, rgb, depth, labels = scene_file
    img = deep_samples(rgb, depth, labels=labels)
    spec, dd = oiio_deep(path)
    assert spec.deep
    assert list(spec.channelnames) == ["R", "G", "B", "A", "Z", "ZBack", "id"]
    assert [str(f) for f in spec.channelformats] == ["half"] * 4 + ["float", "float", "uint"]
    assert spec.get_string_attribute("compression") == "zips"
    assert spec.getattribute("depthkey:frame") == 1001
    counts = np.array([dd.samples(p) for p in range(dd.pixels)]).reshape(depth.shape)
    np.testing.assert_array_equal(counts, expected_counts(depth, labels, 0.05))
    ids = oiio_samples(dd, 6)
    np.testing.assert_array_equal(ids, img.channels["id"])
    np.testing.assert_array_equal(oiio_samples(dd, 4), img.channels["Z"])
    np.testing.assert_array_equal(oiio_samples(dd, 0).astype(np.float16), img.channels["R"])
    # OpenImageIO does not report deepImageState; the header holds it (3 = tidy)
    attrs, _, _ = header_attributes(path)
    assert attrs["deepImageState"] == ("deepImageState", b"\x03")
    assert attrs["idManifest"][0] == "idmanifest"
    assert read_deep(path).state == "tidy"


def test_openexr_reads_the_samples_and_the_id_manifest(scene_file, tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR")
    path, rgb, depth, labels = scene_file
    img = deep_samples(rgb, depth, labels=labels)
    # The OpenEXR Python bindings (3.5) refuse every file with a deepImageState attribute
    # ("unsupported attribute type"), so they read a copy without it.
    copy = without_attribute(path, "deepImageState", tmp_path / "no_state.exr")
    with OpenEXR.File(str(copy), separate_channels=True) as f:
        part = f.parts[0]
        manifest = part.header["idManifest"]
        group = manifest[0]
        assert set(group.getChannels()) == {"id"} and list(group.getComponents()) == ["name"]
        assert {int(e.id()): list(e.text()) for e in group} == {i: [f"superpixel/{i}"] for i in range(3)}
        ch = part.channels
        H, W = depth.shape
        z = ch["Z"].pixels
        counts = np.array([[0 if z[y, x] is None else len(z[y, x]) for x in range(W)] for y in range(H)])
        np.testing.assert_array_equal(counts, img.counts)
        ids = np.concatenate([ch["id"].pixels[y, x] for y in range(H) for x in range(W) if counts[y, x]])
        np.testing.assert_array_equal(ids, img.channels["id"])


def test_flatten_with_openimageio_matches_the_flat_plate(scene_file, tmp_path):
    path, rgb, depth, labels = scene_file
    if OIIOTOOL.exists():
        out = tmp_path / "flat.exr"
        run = subprocess.run([str(OIIOTOOL), str(path), "--flatten", "-o", str(out)], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        buf = oiio.ImageBuf(str(out))
    else:
        buf = oiio.ImageBufAlgo.flatten(oiio.ImageBuf(str(path)))
    assert not buf.deep
    px = np.asarray(buf.get_pixels(oiio.FLOAT))
    names = list(buf.spec().channelnames)
    rgba = px[..., [names.index(c) for c in "RGBA"]]
    np.testing.assert_allclose(rgba[..., :3], rgb, rtol=2e-3, atol=2e-4)
    np.testing.assert_allclose(rgba[..., 3], 1.0, atol=1e-3)


def _cg_element(shape, z, colour, box):
    """A flat CG card at depth z (metres) covering box = (y0, y1, x0, x1), as a deep ImageBuf
    with the plate's channels (deep_merge wants the same channel set)."""
    H, W = shape
    spec = oiio.ImageSpec(W, H, 7, "float")
    spec.channelnames = ("R", "G", "B", "A", "Z", "ZBack", "id")
    px = np.zeros((H, W, 7), np.float32)
    y0, y1, x0, x1 = box
    px[y0:y1, x0:x1, :3] = colour
    px[y0:y1, x0:x1, 3] = 1.0
    px[y0:y1, x0:x1, 4:6] = z
    px[y0:y1, x0:x1, 6] = 1000
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(), px)
    return oiio.ImageBufAlgo.deepen(buf)


def test_cg_between_actor_and_wall_goes_behind_the_actor(scene_file):
    path, rgb, depth, labels = scene_file
    H, W = depth.shape
    green = np.array([0.05, 0.9, 0.05], np.float32)
    box = (10, 38, 0, W)  # a band across the frame, behind the actor, in front of the wall
    cg = _cg_element((H, W), 2.2, green, box)
    plate = oiio.ImageBuf(str(path))
    merged = oiio.ImageBufAlgo.deep_merge(plate, cg)
    assert not merged.has_error, merged.geterror()
    flat = np.asarray(oiio.ImageBufAlgo.flatten(merged).get_pixels(oiio.FLOAT))[..., :4]
    actor = (depth < 2) & (expected_counts(depth, labels, 0.05) == 1)
    band = np.zeros((H, W), bool)
    band[box[0]:box[1], box[2]:box[3]] = True
    wall = (depth > 2) & (expected_counts(depth, labels, 0.05) == 1)
    assert (actor & band).sum() > 100 and (wall & band).sum() > 100
    np.testing.assert_allclose(flat[actor & band][:, :3], rgb[actor & band], rtol=3e-3, atol=3e-4)
    np.testing.assert_allclose(flat[wall & band][:, :3], np.broadcast_to(green, ((wall & band).sum(), 3)), atol=1e-3)
    np.testing.assert_allclose(flat[~band][:, :3], rgb[~band], rtol=3e-3, atol=3e-4)
    # at the actor's rim the CG shows through in proportion to (1 - the actor's coverage)
    img = deep_samples(rgb, depth, labels=labels)
    two = (img.counts == 2) & band
    a_front = img.channels["A"][img.offsets[:-1][two.ravel()]].astype(np.float32)
    front_rgb = np.stack([img.channels[c][img.offsets[:-1][two.ravel()]] for c in "RGB"], -1).astype(np.float32)
    expect = front_rgb + (1 - a_front)[:, None] * green
    np.testing.assert_allclose(flat[two][:, :3], expect, rtol=3e-3, atol=1e-3)
    # deep holdout: the plate holds the CG out where the actor is in front of it
    held = oiio.ImageBufAlgo.flatten(oiio.ImageBufAlgo.deep_holdout(cg, plate))
    hpx = np.asarray(held.get_pixels(oiio.FLOAT))
    np.testing.assert_allclose(hpx[actor & band][:, 3], 0.0, atol=1e-6)
    np.testing.assert_allclose(hpx[wall & band][:, 3], 1.0, atol=1e-6)


@pytest.mark.parametrize("compression", ["zips", "rle", "none"])
def test_round_trip_and_openimageio_agree(tmp_path, compression):
    rgb, depth, labels, _ = disc_scene()
    img = deep_samples(rgb, depth, labels=labels)
    path = write_deep(tmp_path / f"d_{compression}.exr", rgb, depth, labels=labels, compression=compression)
    back = read_deep(path)
    np.testing.assert_array_equal(back.counts, img.counts)
    for name, arr in img.channels.items():
        np.testing.assert_array_equal(back.channels[name], arr)
        assert back.channels[name].dtype == arr.dtype
    assert back.manifest == img.manifest and back.state == "tidy"
    assert back.attributes["depthkey:version"] == 1
    spec, dd = oiio_deep(path)
    assert spec.get_string_attribute("compression") == compression
    np.testing.assert_array_equal(oiio_samples(dd, 5), img.channels["ZBack"])
    # a file read back can be written again
    again = write_deep_image(tmp_path / "again.exr", back)
    assert read_deep(again).nsamples == img.nsamples


def test_opacity_only_file(tmp_path):
    rgb, depth, labels, _ = disc_scene()
    path = write_deep(tmp_path / "opacity.exr", rgb, depth, labels=labels, opacity_only=True)
    spec, dd = oiio_deep(path)
    assert list(spec.channelnames) == ["A", "Z", "ZBack"]
    attrs, _, _ = header_attributes(path)
    assert "idManifest" not in attrs


@pytest.mark.parametrize("compression", ["zips", "none"])
def test_reads_files_written_by_openimageio(tmp_path, compression):
    H, W = 21, 37
    spec = oiio.ImageSpec(W, H, 3, "float")
    spec.channelnames = ("A", "Z", "id")
    spec.channelformats = (oiio.TypeDesc("half"), oiio.TypeDesc("float"), oiio.TypeDesc("uint"))
    spec.deep = True
    spec.attribute("compression", compression)
    rng = np.random.default_rng(2)
    counts = rng.integers(0, 4, H * W)
    dd = oiio.DeepData()
    dd.init(spec)
    a, z, ids = [], [], []
    for p in range(H * W):
        dd.set_samples(p, int(counts[p]))
        for s in range(int(counts[p])):
            v = float(np.float16(rng.random()))
            dd.set_deep_value(p, 0, s, v)
            dd.set_deep_value(p, 1, s, 1.0 + s)
            dd.set_deep_value_uint(p, 2, s, p * 4 + s)
            a.append(v), z.append(1.0 + s), ids.append(p * 4 + s)
    path = tmp_path / "oiio.exr"
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_deep_image(dd)
    out.close()
    img = read_deep(path)
    np.testing.assert_array_equal(img.counts.ravel(), counts)
    np.testing.assert_array_equal(img.channels["A"], np.array(a, np.float16))
    np.testing.assert_array_equal(img.channels["Z"], np.array(z, np.float32))
    np.testing.assert_array_equal(img.channels["id"], np.array(ids, np.uint32))


@pytest.mark.parametrize("name", ["RLE_COMPRESSION", "ZIPS_COMPRESSION"])
def test_reads_files_written_by_openexr(tmp_path, name):
    OpenEXR = pytest.importorskip("OpenEXR")
    H, W = 9, 13
    rng = np.random.default_rng(5)
    counts = rng.integers(0, 3, (H, W))
    A = np.empty((H, W), object)
    I = np.empty((H, W), object)  # noqa: E741
    for y in range(H):
        for x in range(W):
            n = counts[y, x]
            A[y, x] = rng.random(n).astype(np.float16) if n else None
            I[y, x] = rng.integers(0, 99, n).astype(np.uint32) if n else None
    header = {"compression": getattr(OpenEXR, name), "type": OpenEXR.deepscanline,
              "dataWindow": ((3, 5), (3 + W - 1, 5 + H - 1))}
    path = tmp_path / "exr.exr"
    OpenEXR.File(header, {"A": A, "id": I}).write(str(path))
    img = read_deep(path)
    assert img.origin == (3, 5)
    np.testing.assert_array_equal(img.counts, counts)
    flat = [(y, x) for y in range(H) for x in range(W) if counts[y, x]]
    np.testing.assert_array_equal(img.channels["A"], np.concatenate([A[p] for p in flat]))
    np.testing.assert_array_equal(img.channels["id"], np.concatenate([I[p] for p in flat]))


def test_reads_deep_tiled_files_through_openimageio(tmp_path):
    spec = oiio.ImageSpec(20, 10, 2, "float")
    spec.channelnames = ("A", "Z")
    spec.deep = True
    spec.tile_width = spec.tile_height = 8
    counts = np.random.default_rng(0).integers(0, 3, 200)
    dd = oiio.DeepData()
    dd.init(spec)
    for p in range(200):
        dd.set_samples(p, int(counts[p]))
        for s in range(int(counts[p])):
            dd.set_deep_value(p, 0, s, 0.5)
            dd.set_deep_value(p, 1, s, p + s)
    path = tmp_path / "tiled.exr"
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_deep_image(dd)
    out.close()
    img = read_deep(path)
    np.testing.assert_array_equal(img.counts.ravel(), counts)
    assert img.channels["Z"][0] == np.flatnonzero(counts)[0]


def test_id_manifest_round_trip_and_openexr_compatibility(tmp_path):
    names = {0: "actor", 3: "actor", 7: "x" * 300, 8: "x" * 300 + "/hand", 2 ** 40: "prop"}
    assert decode_id_manifest(encode_id_manifest(names)) == names
    assert decode_id_manifest(encode_id_manifest({})) == {}
    OpenEXR = pytest.importorskip("OpenEXR")
    m = OpenEXR.IDManifest()
    g = m.add("id")
    g.setComponents(["model", "material"])
    g.setEncodingScheme("id")
    g.setHashScheme("none")
    for i, (a, b) in {1: ("merino/body", "wool"), 2: ("merino/body", "skin"), 40000: ("eye", "glass")}.items():
        g.insert(i, [a, b])
    path = tmp_path / "manifest.exr"
    OpenEXR.File({"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage, "idManifest": m},
                 {"Y": np.zeros((1, 1), np.float16)}).write(str(path))
    attrs, _, _ = header_attributes(path)
    assert decode_id_manifest(attrs["idManifest"][1]) == {
        1: "merino/body/wool", 2: "merino/body/skin", 40000: "eye/glass"}


def test_unwritable_output_leaves_nothing(tmp_path):
    rgb, depth, labels, _ = disc_scene(16, 12)
    with pytest.raises(OutputError, match="does not exist"):
        write_deep(tmp_path / "missing" / "d.exr", rgb, depth, labels=labels)
    (tmp_path / "folder.exr").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write_deep(tmp_path / "folder.exr", rgb, depth, labels=labels)
    with pytest.raises(ParameterError, match="compression"):
        write_deep(tmp_path / "d.exr", rgb, depth, labels=labels, compression="zip")
    with pytest.raises(ParameterError, match="set by the deep writer"):
        write_deep(tmp_path / "d.exr", rgb, depth, labels=labels, attributes={"chunkCount": 3})
    with pytest.raises(OutputError, match=r"d\.tif: the deep EXR needs a \.exr file name, found '\.tif'"):
        write_deep(tmp_path / "d.tif", rgb, depth, labels=labels)
    assert sorted(os.listdir(tmp_path)) == ["folder.exr"]


def test_a_failing_write_leaves_no_partial_file(tmp_path, monkeypatch):
    rgb, depth, labels, _ = disc_scene(16, 12)
    import depthkey.deep as deep

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(deep, "_write_file", boom)
    with pytest.raises(OutputError, match="No space left"):
        write_deep(tmp_path / "d.exr", rgb, depth, labels=labels)
    assert os.listdir(tmp_path) == []


def test_bad_files(tmp_path, scene_file):
    with pytest.raises(PlateError, match="not found"):
        read_deep(tmp_path / "nope.exr")
    (tmp_path / "text.exr").write_text("hello, this is not an image at all")
    with pytest.raises(PlateError, match="bad magic"):
        read_deep(tmp_path / "text.exr")
    flat = tmp_path / "flat.exr"
    spec = oiio.ImageSpec(4, 4, 3, "half")
    buf = oiio.ImageBuf(spec)
    buf.write(str(flat))
    with pytest.raises(PlateError, match="holds no deep image"):
        read_deep(flat)
    path = scene_file[0]
    blob = Path(path).read_bytes()
    cut = tmp_path / "cut.exr"
    cut.write_bytes(blob[: len(blob) * 2 // 3])
    with pytest.raises(PlateError, match="truncated"):
        read_deep(cut)
    bad = bytearray(blob)
    bad[-200:-100] = b"\x17" * 100  # garble the last scanline's compressed data
    (tmp_path / "bad.exr").write_bytes(bytes(bad))
    with pytest.raises(PlateError, match="corrupt"):
        read_deep(tmp_path / "bad.exr")


def test_write_deep_image_validates_tables(tmp_path):
    counts = np.ones((2, 2), np.uint32)
    with pytest.raises(ParameterError, match="flat array of 4 samples"):
        write_deep_image(tmp_path / "x.exr", DeepImage(counts, {"A": np.ones(3, np.float16)}))
    with pytest.raises(ParameterError, match="float16, float32 or uint32"):
        write_deep_image(tmp_path / "x.exr", DeepImage(counts, {"A": np.ones(4, np.float64)}))
    assert os.listdir(tmp_path) == []


def test_both_deflate_backends_write_and_read_the_same_file(tmp_path, monkeypatch):
    import depthkey.deep as deep

    rgb, depth, labels, _ = disc_scene()
    zlib_backend = deep._Zlib()
    native = deep._deflate_backend()
    paths = {}
    for backend in {native.name: native, "zlib": zlib_backend}.values():
        monkeypatch.setattr(deep, "_BACKEND", backend)
        paths[backend.name] = write_deep(tmp_path / f"{backend.name}.exr", rgb, depth, labels=labels, level=6)
    for backend in (native, zlib_backend):
        monkeypatch.setattr(deep, "_BACKEND", backend)
        for path in paths.values():
            img = read_deep(path)
            np.testing.assert_array_equal(img.channels["R"], deep_samples(rgb, depth, labels=labels).channels["R"])
            spec, dd = oiio_deep(path)
            assert sum(dd.samples(p) for p in range(dd.pixels)) == img.nsamples


def test_a_folder_that_refuses_files_gives_an_output_error():
    rgb, depth, labels, _ = disc_scene(16, 12)
    if not os.path.isdir("/proc/self"):
        pytest.skip("needs /proc")
    with pytest.raises(OutputError, match="cannot create a file"):
        write_deep("/proc/depthkey-test.exr", rgb, depth, labels=labels)


def test_write_deep_keeps_a_plates_windows(tmp_path):
    """Data window origin and display window (with an offset) survive our writer and our reader,
    and OpenImageIO reads the same windows."""
    import OpenImageIO as oiio

    rgb, depth, labels, _ = disc_scene(16, 12)
    path = write_deep(tmp_path / "d.exr", rgb, depth, labels=labels, origin=(-3, -2), display_window=(2, 1, 10, 8))
    deep = read_deep(path)
    assert deep.origin == (-3, -2) and deep.display_origin == (2, 1) and deep.display_size == (10, 8)
    spec = oiio.ImageInput.open(str(path)).spec()
    assert (spec.x, spec.y, spec.width, spec.height) == (-3, -2, 16, 12)
    assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (2, 1, 10, 8)
    with pytest.raises(ParameterError, match="display_window: expected 4 integers"):
        write_deep(tmp_path / "e.exr", rgb, depth, labels=labels, display_window=(0, 0, 10))
    assert sorted(os.listdir(tmp_path)) == ["d.exr"]


def test_framing_attributes_replace_the_defaults_and_read_back(tmp_path):
    """pixelAspectRatio / screenWindowWidth / screenWindowCenter: 1, 1, (0, 0) unless given; given
    ones are written (OpenImageIO reads them), read back, and kept by a read-write round trip."""
    import OpenImageIO as oiio

    rgb, depth, labels, _ = disc_scene(16, 12)
    plain = write_deep(tmp_path / "plain.exr", rgb, depth, labels=labels)
    attrs, _, _ = header_attributes(plain)
    assert struct.unpack("<f", attrs["pixelAspectRatio"][1])[0] == 1.0
    assert struct.unpack("<ff", attrs["screenWindowCenter"][1]) == (0.0, 0.0)
    framed = write_deep(tmp_path / "ana.exr", rgb, depth, labels=labels,
                        attributes={"pixelAspectRatio": 2.0, "screenWindowWidth": 1.5, "screenWindowCenter": (0.25, -0.5)})
    spec, _ = oiio_deep(framed)
    assert spec.getattribute("PixelAspectRatio") == 2.0 and spec.getattribute("screenWindowWidth") == 1.5
    back = read_deep(framed)
    assert back.attributes["pixelAspectRatio"] == 2.0 and back.attributes["screenWindowCenter"] == (0.25, -0.5)
    again = write_deep_image(tmp_path / "again.exr", back)
    attrs, _, _ = header_attributes(again)
    assert struct.unpack("<f", attrs["pixelAspectRatio"][1])[0] == 2.0
    assert struct.unpack("<ff", attrs["screenWindowCenter"][1]) == (0.25, -0.5)
    for bad, match in [({"pixelAspectRatio": 0.0}, "'pixelAspectRatio' must be a finite positive number, found 0.0"),
                       ({"pixelAspectRatio": "wide"}, "'pixelAspectRatio' must be a finite positive number"),
                       ({"screenWindowWidth": float("inf")}, "'screenWindowWidth' must be a finite number"),
                       ({"screenWindowCenter": (1.0,)}, "'screenWindowCenter' must be two numbers")]:
        with pytest.raises(ParameterError, match=match):
            write_deep(tmp_path / "bad.exr", rgb, depth, labels=labels, attributes=bad)
    assert not (tmp_path / "bad.exr").exists()
