"""Depth layers: slicing by planes and histogram valleys, anti-aliased mattes, multilayer EXRs."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from depthkey.errors import OutputError, ParameterError
from depthkey.layers import depth_layers, depth_planes, layer_name, write_layers

FG = np.array([0.8, 0.3, 0.1], np.float32)
BG = np.array([0.1, 0.2, 0.6], np.float32)


def disc_scene(W=64, H=48, seed=0):
    """A disc 'actor' at 1.5 m in front of a wall at 3 m (edge coverage supersampled)."""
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


def test_planes_slice_the_plate_into_premultiplied_layers():
    rgb, depth, _, _ = disc_scene()
    depth = depth.copy()
    depth[0, 0] = np.nan
    layers = depth_layers(rgb, depth, planes=[2.0])
    assert [(ly.index, ly.name, ly.near, ly.far) for ly in layers] == [
        (0, "layer0_0m00_to_2m00", 0.0, 2.0), (1, "layer1_2m00_to_inf", 2.0, np.inf)]
    np.testing.assert_array_equal(layers[0].matte, (depth < 2).astype(np.float32))
    np.testing.assert_array_equal(layers[1].matte, (depth >= 2).astype(np.float32))
    for ly in layers:
        assert set(np.unique(ly.matte)) <= {0.0, 1.0}
        np.testing.assert_array_equal(ly.rgba[..., :3], rgb * ly.matte[..., None])
    total = sum(ly.rgba for ly in layers)
    assert total[0, 0, 3] == 0  # no depth: in no layer
    np.testing.assert_allclose(total[1:, :, :3], rgb[1:], atol=1e-7)


def test_half_open_slices_and_three_planes():
    d = np.array([[0.5, 1.0, 1.5, 2.0, 2.5, 4.0]], np.float32)
    rgb = np.ones((1, 6, 3), np.float32)
    layers = depth_layers(rgb, d, planes=(1.0, 2.0, 3.0))
    which = np.argmax(np.stack([ly.matte for ly in layers]), axis=0)
    np.testing.assert_array_equal(which, [[0, 1, 1, 2, 2, 3]])
    assert layers[-1].name == "layer3_3m00_to_inf"


def test_antialiased_layers_still_sum_to_one():
    rgb, depth, labels, cov = disc_scene()
    layers = depth_layers(rgb, depth, planes=[2.0], labels=labels)
    s = layers[0].matte + layers[1].matte
    np.testing.assert_allclose(s, 1.0, atol=1e-6)
    frac = (layers[0].matte > 0) & (layers[0].matte < 1)
    assert frac.sum() > 30
    # fractional only on the rim: pixels with a 4-neighbour of another label and slice
    hard = (depth < 2)
    rim = np.zeros_like(hard)
    rim[:, :-1] |= (labels[:, :-1] != labels[:, 1:]) & (hard[:, :-1] != hard[:, 1:])
    rim[:, 1:] |= (labels[:, :-1] != labels[:, 1:]) & (hard[:, :-1] != hard[:, 1:])
    rim[:-1] |= (labels[:-1] != labels[1:]) & (hard[:-1] != hard[1:])
    rim[1:] |= (labels[:-1] != labels[1:]) & (hard[:-1] != hard[1:])
    assert not (frac & ~rim).any()
    assert np.abs(layers[0].matte - cov)[rim].mean() < 0.35 * np.abs(hard - cov)[rim].mean()
    np.testing.assert_allclose(sum(ly.rgba[..., :3] for ly in layers), rgb, atol=1e-6)


def test_alpha_multiplies_every_layer():
    rgb, depth, _, _ = disc_scene()
    alpha = np.full(depth.shape, 0.5, np.float32)
    layers = depth_layers(rgb, depth, planes=[2.0], alpha=alpha)
    np.testing.assert_allclose(sum(ly.matte for ly in layers), 0.5)


def test_automatic_planes_at_histogram_valleys():
    rng = np.random.default_rng(3)
    d = np.concatenate([rng.normal(1.2, 0.05, 3000), rng.normal(2.0, 0.05, 3000),
                        rng.normal(3.5, 0.1, 4000)]).astype(np.float32).reshape(100, 100)
    planes = depth_planes(d, 3)
    assert planes.shape == (2,)
    assert 1.35 < planes[0] < 1.85 and 2.2 < planes[1] < 3.2
    layers = depth_layers(np.zeros((100, 100, 3), np.float32), d, n_layers=3)
    counts = [int(ly.matte.sum()) for ly in layers]
    assert counts == [3000, 3000, 4000]
    assert depth_planes(d, 1).size == 0


def test_automatic_planes_fall_back_to_medians_without_valleys():
    d = np.linspace(1.0, 3.0, 400, dtype=np.float32).reshape(20, 20)  # flat histogram
    planes = depth_planes(d, 3)
    assert planes.shape == (2,) and np.all(np.diff(planes) > 0)
    assert 1.0 < planes[0] < planes[1] < 3.0


def test_the_disc_scene_splits_between_actor_and_wall():
    rgb, depth, _, _ = disc_scene()
    (plane,) = depth_planes(depth, 2)
    assert 1.5 < plane < 3.0


def test_layer_names_are_safe_for_blender_and_nuke():
    for args in ((0, 0.0, 1.8), (3, 2.505, np.inf), (12, 10.0, 125.25)):
        name = layer_name(*args)
        assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name), name
    assert layer_name(0, 0.0, 1.8) == "layer0_0m00_to_1m80"


@pytest.mark.parametrize("kw,match", [
    (dict(planes=[2.0, 1.0]), "sorted ascending"),
    (dict(planes=[1.0, 1.0]), "sorted ascending"),
    (dict(planes=[-1.0, 1.0]), "positive"),
    (dict(planes=[1.0, np.nan]), "finite"),
    (dict(planes=[[1.0]]), "1-D"),
    (dict(), "exactly one of planes"),
    (dict(planes=[1.0], n_layers=2), "exactly one of planes"),
    (dict(n_layers=0), "n_layers"),
    (dict(n_layers=2.5), "n_layers"),
])
def test_bad_layer_parameters(kw, match):
    rgb, depth, _, _ = disc_scene(16, 12)
    with pytest.raises(ParameterError, match=match):
        depth_layers(rgb, depth, **kw)


def test_bad_inputs():
    rgb, depth, _, _ = disc_scene(16, 12)
    with pytest.raises(ParameterError, match="negative depths"):
        depth_layers(rgb, depth - 5.0, planes=[1.0])
    with pytest.raises(ParameterError, match="rgb must be"):
        depth_layers(rgb[:-1], depth, planes=[1.0])
    with pytest.raises(ParameterError, match="every valid depth"):
        depth_planes(np.ones((4, 4), np.float32), 2)
    with pytest.raises(ParameterError, match="no valid"):
        depth_planes(np.full((4, 4), np.nan, np.float32), 2)


def _channels(path):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    px = np.asarray(inp.read_image("float"))
    inp.close()
    return list(spec.channelnames), [str(f) for f in spec.channelformats], px, spec


def test_write_layers_multilayer_exr(tmp_path):
    rgb, depth, labels, _ = disc_scene()
    layers = depth_layers(rgb, depth, planes=[2.0], labels=labels)
    path = write_layers(tmp_path / "layers.exr", layers, depth=depth, frame=1001)
    names, formats, px, spec = _channels(path)
    expect = ["R", "G", "B", "depth.Z"] + [f"{ly.name}.{c}" for ly in layers for c in "RGBA"]
    assert sorted(names) == sorted(expect)
    fmt = dict(zip(names, formats))
    assert fmt["depth.Z"] == "float" and fmt["layer0_0m00_to_2m00.A"] == "half"
    assert "layer0_0m00_to_2m00=0..2" in spec.get_string_attribute("depthkey:layers")
    a = px[..., names.index("layer0_0m00_to_2m00.A")]
    np.testing.assert_allclose(a, layers[0].matte, atol=1e-3)
    np.testing.assert_allclose(px[..., names.index("R")], rgb[..., 0], rtol=1e-3, atol=1e-4)
    assert os.listdir(tmp_path) == ["layers.exr"]


def test_write_layers_keeps_a_plates_windows(tmp_path):
    from depthkey.errors import ParameterError

    rgb, depth, _, _ = disc_scene(16, 12)
    layers = depth_layers(rgb, depth, planes=[2.0])
    path = write_layers(tmp_path / "l.exr", layers, origin=(-2, -1), display_window=(0, 0, 12, 10))
    spec = _channels(path)[3]
    assert (spec.x, spec.y, spec.width, spec.height) == (-2, -1, 16, 12)
    assert (spec.full_x, spec.full_y, spec.full_width, spec.full_height) == (0, 0, 12, 10)
    for bad in ({"origin": (0.5, 0)}, {"origin": (0,)}, {"display_window": (0, 0, 0, 10)}):
        with pytest.raises(ParameterError, match="origin|display_window"):
            write_layers(tmp_path / "bad.exr", layers, **bad)
    assert sorted(os.listdir(tmp_path)) == ["l.exr"]


def test_write_layers_refuses_an_unwritable_path(tmp_path):
    rgb, depth, _, _ = disc_scene(16, 12)
    layers = depth_layers(rgb, depth, planes=[2.0])
    with pytest.raises(OutputError, match="does not exist"):
        write_layers(tmp_path / "missing" / "layers.exr", layers)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if not os.access(ro, os.W_OK):  # (root may write anywhere)
            with pytest.raises(OutputError, match="not writable"):
                write_layers(ro / "layers.exr", layers)
            assert os.listdir(ro) == []
    finally:
        ro.chmod(0o700)
    with pytest.raises(ParameterError, match="at least one"):
        write_layers(tmp_path / "x.exr", [])
    if os.path.isdir("/proc/self"):  # a folder that refuses new files, even to root
        with pytest.raises(OutputError, match="cannot create a file"):
            write_layers("/proc/depthkey-layers.exr", layers)


def test_blender_image_node_shows_each_layer_as_a_pass(tmp_path):
    bpy = pytest.importorskip("bpy")
    rgb, depth, labels, _ = disc_scene()
    layers = depth_layers(rgb, depth, planes=[2.0], labels=labels)
    path = write_layers(tmp_path / "layers.exr", layers, depth=depth)
    image = bpy.data.images.load(str(path))
    try:
        image.reload()
        image.size[:]  # reading the size makes Blender load the file
        assert image.type == "MULTILAYER"
        tree = bpy.data.node_groups.new("depthkey layers test", "CompositorNodeTree")
        node = tree.nodes.new("CompositorNodeImage")
        node.image = image
        # the layers Blender offers (a dynamic enum, listed in the error of an impossible value)
        try:
            node.layer = "\x7f no such layer"
            offered = []
        except TypeError as exc:
            offered = re.findall(r"'([^']*)'", str(exc).split("not found in", 1)[-1])
        sockets = {}
        for layer in offered or [None]:
            if layer is not None:
                node.layer = layer
            sockets.update({o.name: o.type for o in node.outputs})
        for ly in layers:
            assert sockets.get(ly.name) == "RGBA", (ly.name, sockets)
        assert sockets.get("depth") == "VALUE", sockets
    finally:
        bpy.data.images.remove(image)
        for tree in [t for t in bpy.data.node_groups if t.name.startswith("depthkey layers test")]:
            bpy.data.node_groups.remove(tree)
