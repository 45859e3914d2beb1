"""The extension inside Blender (bpy 5.0): registration, the four operators, the node groups."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "samples" / "studio.1001.exr"

from blender_fixtures import addon, composite_blend, ensure_camera, fresh  # noqa: E402,F401 - pytest fixtures

import depthkey  # noqa: E402

OPERATORS = ("DEPTHKEY_OT_process_plate", "DEPTHKEY_OT_add_depth_key", "DEPTHKEY_OT_add_depth_layers",
             "DEPTHKEY_OT_pick_object_key")


def _render_group(tmp_path, result_exr, key, values, output, size):
    """Render the compositor: result EXR depth -> group ``key`` -> output socket; return the R channel."""
    import OpenImageIO as oiio

    from blender_addon import compat, nodes_build, results

    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    compat.standard_view(scene)
    ensure_camera(scene)
    tree = compat.compositor_tree(scene, create=True)
    image = results.load_image(str(result_exr))
    sockets = results.add_result_nodes(tree, image, scale=False)
    node = nodes_build.add_group_node(tree, key, values=values)
    tree.links.new(sockets["objectid" if key == "object_key" else "depth"], node.inputs[0])
    tree.links.new(node.outputs[output], compat.final_output_socket(tree))
    compat.enable_compositing(scene)
    compat.set_exr(scene.render.image_settings, alpha=False)
    scene.render.filepath = str(tmp_path / "group.exr")
    bpy.ops.render.render(write_still=True)
    inp = oiio.ImageInput.open(scene.render.filepath)
    px = inp.read_image("float")
    inp.close()
    return np.asarray(px)[..., 0]


def test_register_unregister_cleanly():
    import blender_addon

    was_registered = hasattr(bpy.types, "DEPTHKEY_OT_process_plate")
    if was_registered:
        blender_addon.unregister()
    blender_addon.register()
    try:
        for name in OPERATORS + ("DEPTHKEY_PT_panel", "NODE_MT_depthkey_add"):
            assert hasattr(bpy.types, name), name
        assert "depthkey_progress" in bpy.types.WindowManager.bl_rna.properties
    finally:
        blender_addon.unregister()
    for name in OPERATORS + ("DEPTHKEY_PT_panel", "NODE_MT_depthkey_add"):
        assert not hasattr(bpy.types, name), name
    assert "depthkey_progress" not in bpy.types.WindowManager.bl_rna.properties
    blender_addon.register()  # again: nothing was left behind that breaks a second registration
    if not was_registered:
        blender_addon.unregister()


def test_node_groups_build_from_specs(fresh):
    from blender_addon import nodes_build

    specs = nodes_build.load_specs()
    groups = nodes_build.ensure_all()
    assert set(groups) == set(specs) == {"depth_key", "depth_layers", "holdout_over", "object_key"}
    for key, tree in groups.items():
        spec = specs[key]
        assert tree.name == spec["name"] and tree["depthkey_version"] == spec["version"]
        ins = [i for i in tree.interface.items_tree if i.item_type == "SOCKET" and i.in_out == "INPUT"]
        assert [i.name for i in ins] == [s["name"] for s in spec["inputs"]]
        for item, sock in zip(ins, spec["inputs"]):
            if sock["type"] == "float":
                assert item.default_value == pytest.approx(sock["default"])
                assert item.min_value == pytest.approx(sock.get("min", item.min_value))
        assert len(tree.nodes) == len(spec["nodes"]) + 2
        assert len(tree.links) == len(spec["links"])
    # up to date: reused; outdated: rebuilt in place
    assert nodes_build.ensure_group("depth_key") == groups["depth_key"]
    groups["depth_key"]["depthkey_version"] = 0
    groups["depth_key"].nodes.clear()
    again = nodes_build.ensure_group("depth_key")
    assert again == groups["depth_key"] and len(again.nodes) == len(specs["depth_key"]["nodes"]) + 2


def test_depth_key_group_renders_the_core_key(fresh, tmp_path):
    """DK Depth Key in Blender's compositor == depthkey.key_depth, NaN depth included."""
    rng = np.random.default_rng(7)
    h, w = 36, 64
    depth = rng.uniform(0.8, 3.2, (h, w)).astype(np.float32)
    depth[:4, :10] = np.nan
    exr = depthkey.write_result(tmp_path / "r.exr", np.zeros((h, w, 3), np.float32), {"depth.Z": depth})
    for near, far, soft, inv in [(1.2, 2.05, 0.0, False), (1.0, 2.5, 0.4, True)]:
        bpy.ops.wm.read_homefile(use_empty=True)
        got = _render_group(tmp_path, exr, "depth_key",
                            {"Near": near, "Far": far, "Softness": soft, "Invert": float(inv)}, "Key", (w, h))
        want = depthkey.key_depth(depth, near=near, far=far, softness=soft, invert=inv)
        assert np.abs(got - want).max() < 1e-4


def test_process_plate_operator(fresh, tmp_path, capfd):
    from blender_addon import compat, results

    capfd.readouterr()
    fresh.render.resolution_x, fresh.render.resolution_y = 640, 360  # Match Render Size sets the plate's
    assert bpy.ops.depthkey.process_plate(filepath=str(SAMPLE), output_dir=str(tmp_path), near=1.2, far=2.05,
                                          synchronous=True) == {"FINISHED"}
    # the empty scene has no camera: 4.2 / 4.5 would not render it, 5.0 renders a compositor without Render Layers
    reports = capfd.readouterr().out
    assert "depthkey: processed 1 frame(s)" in reports
    assert ("the scene has no camera" in reports) == (bpy.app.version < (5, 0, 0))
    out = tmp_path / "studio.depthkey.1001.exr"
    assert out.is_file()
    image = results.result_images()[0]
    assert "depth.Z" in image["depthkey_layers"] and "key.A" in image["depthkey_layers"]
    tree = compat.compositor_tree(fresh)
    found = results.find_result_sockets(tree)
    assert {"rgb", "depth", "key"} <= set(found)
    key = next(n for n in tree.nodes if getattr(n, "node_tree", None) is not None)
    assert key.node_tree.name == "DK Depth Key" and key.inputs["Depth"].is_linked
    assert key.inputs["Near"].default_value == pytest.approx(1.2)
    assert (fresh.render.resolution_x, fresh.render.resolution_y) == (1920, 1080)
    assert fresh.frame_current == 1001


def test_process_plate_job_runs_off_the_main_thread(tmp_path):
    """The modal path's worker: a thread runs the core, progress reaches 1, cancel stops between frames."""
    from blender_addon import jobs

    ran = []
    job = jobs.Job([jobs.Task(f"frame {i}", lambda i=i: ran.append(i) or i) for i in range(3)]).start()
    job.wait(10)
    assert job.results == [0, 1, 2] and job.progress == 1.0 and job.error is None
    job = jobs.Job([jobs.Task("bad", lambda: depthkey.read_plate(tmp_path / "missing.exr"))]).start()
    job.wait(10)
    assert isinstance(job.error, depthkey.PlateError)
    job = jobs.Job([jobs.Task("a", lambda: 1), jobs.Task("b", lambda: 2)])
    job.cancel()
    job.run()
    assert job.results == [] and job.cancelled


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"filepath": "/nonexistent/plate.1001.exr", "sequence": False}, "file not found"),
        ({"filepath": str(SAMPLE), "near": 3.0, "far": 2.0}, "must be less than"),
        ({"filepath": str(SAMPLE), "frames": "1001-1003"}, "frame 1002 of the sequence is missing"),
        ({"filepath": str(SAMPLE), "frames": "abc"}, "cannot read"),
    ],
)
def test_process_plate_reports_errors(fresh, tmp_path, kwargs, message, capsys):
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.depthkey.process_plate(output_dir=str(tmp_path), synchronous=True, **kwargs)
    assert "Traceback" not in capsys.readouterr().err


def test_process_plate_reports_a_broken_plate(fresh, tmp_path, capsys):
    bad = tmp_path / "broken.1001.exr"
    bad.write_bytes(SAMPLE.read_bytes()[:5000])
    with pytest.raises(RuntimeError, match="broken.1001.exr"):
        bpy.ops.depthkey.process_plate(filepath=str(bad), output_dir=str(tmp_path), sequence=False, synchronous=True)
    assert "Traceback" not in capsys.readouterr().err
    assert not list(tmp_path.glob("*.depthkey*"))


def test_add_depth_key_and_layers(fresh, tmp_path):
    from blender_addon import compat

    bpy.ops.depthkey.process_plate(filepath=str(SAMPLE), output_dir=str(tmp_path), add_key_node=False, synchronous=True)
    assert bpy.ops.depthkey.add_depth_key(near=1.0, far=2.0, softness=0.05, invert=True) == {"FINISHED"}
    tree = compat.compositor_tree(fresh)
    key = tree.nodes.active
    assert key.node_tree.name == "DK Depth Key" and key.inputs["Depth"].is_linked
    assert key.inputs["Invert"].default_value == 1.0 and key.inputs["Softness"].default_value == pytest.approx(0.05)
    with pytest.raises(RuntimeError, match="must be less than"):
        bpy.ops.depthkey.add_depth_key(near=2.0, far=1.0)

    assert bpy.ops.depthkey.add_depth_layers(insert_depth=2.4, use_cg_depth=True, add_over=True) == {"FINISHED"}
    over = tree.nodes.active
    assert over.node_tree.name == "DK Holdout Over"
    layers = over.inputs["Holdout"].links[0].from_node
    assert layers.node_tree.name == "DK Depth Layers"
    assert layers.inputs["Depth"].is_linked and layers.inputs["Insert Depth"].links[0].from_socket.name == "Depth"
    assert over.inputs["Background"].is_linked and over.inputs["Foreground"].is_linked
    assert fresh.view_layers[0].use_pass_z


def test_pick_object_key(fresh, tmp_path, capsys):
    from blender_addon import compat, operators

    # the sample result has no object-id pass: the operator is greyed out with a reason
    bpy.ops.depthkey.process_plate(filepath=str(SAMPLE), output_dir=str(tmp_path), synchronous=True)
    assert not bpy.ops.depthkey.pick_object_key.poll()
    with pytest.raises(RuntimeError, match="object-id pass"):
        bpy.ops.depthkey.pick_object_key(x=10, y=10)

    # a result with a supervoxel label pass (objectid.id): pick the object under a pixel
    bpy.ops.wm.read_homefile(use_empty=True)
    h, w = 36, 64
    labels = np.full((h, w), 3, np.float32)
    labels[10:20, 30:50] = 7
    labels[:, :5] = -1
    depth = np.full((h, w), 2.0, np.float32)
    plate = tmp_path / "ids"
    plate.mkdir()
    exr = depthkey.write_result(plate / "ids.depthkey.exr", np.zeros((h, w, 3), np.float32),
                                {"depth.Z": depth, "objectid.id": labels})
    from blender_addon import results

    image = results.load_image(exr)
    image["depthkey_layers"] = ["R", "G", "B", "depth.Z", "objectid.id"]
    tree = compat.compositor_tree(bpy.context.scene, create=True)
    results.add_result_nodes(tree, image, scale=False)
    assert bpy.ops.depthkey.pick_object_key.poll()
    assert bpy.ops.depthkey.pick_object_key(x=40, y=15) == {"FINISHED"}
    node = tree.nodes.active
    assert node.node_tree.name == "DK Object Key" and node.inputs["ID"].default_value == 7.0
    assert node.inputs["Object ID"].is_linked
    with pytest.raises(RuntimeError, match="belongs to no object"):
        bpy.ops.depthkey.pick_object_key(x=2, y=2)
    with pytest.raises(RuntimeError, match="outside"):
        bpy.ops.depthkey.pick_object_key(x=999, y=2)
    got = _render_group(tmp_path, exr, "object_key", {"ID": 7.0}, "Matte", (w, h))
    assert np.array_equal(got, (labels == 7).astype(np.float32))
    assert "Traceback" not in capsys.readouterr().err
    assert operators.DEPTHKEY_OT_pick_object_key.NO_PASS


@pytest.mark.parametrize("part_name", [None, "result"])
def test_result_passes_load_with_or_without_a_part_name(fresh, tmp_path, part_name):
    """Blender 5.0 prefixes a named part as a layer: the loader finds RGB and passes either way."""
    import OpenImageIO as oiio

    from blender_addon import compat, results

    h, w = 8, 12
    names = ["R", "G", "B", "depth.Z", "key.A"]
    spec = oiio.ImageSpec(w, h, len(names), "float")
    spec.channelnames = tuple(names)
    if part_name:
        spec.attribute("name", part_name)
    path = str(tmp_path / f"r_{part_name}.exr")
    out = oiio.ImageOutput.create(path)
    out.open(path, spec)
    out.write_image(np.ones((h, w, len(names)), np.float32))
    out.close()
    tree = compat.compositor_tree(bpy.context.scene, create=True)
    sockets = results.add_result_nodes(tree, results.load_image(path), scale=False)
    assert {"rgb", "depth", "key"} <= set(sockets)
    assert sockets["rgb"].type == "RGBA" and sockets["depth"].name == "depth" and sockets["key"].name == "key"
    assert len([n for n in sockets["nodes"] if n.bl_idname == "CompositorNodeImage"]) == (2 if part_name else 1)



@pytest.mark.parametrize("origin, grow", [((-12, -2), -16), ((2, 5), 10)], ids=["overscan", "inset"])
def test_an_overscan_plate_lines_up_in_the_compositor(fresh, tmp_path, independent_plate, origin, grow):
    """A plate whose data window overscans (or sits inside) its display window, off-centre. Blender's
    compositor ignores EXR windows and centres an image's data window on the render, so Process
    Plate writes results framed to the display window: each pixel where the plate's is."""
    import OpenImageIO as oiio
    from conftest import step_scene

    from blender_addon import compat, results

    rgb, z = step_scene()
    rgb[..., 0] = np.arange(rgb.shape[1])[None, :] / 400.0  # R, G: the data window's column and row
    rgb[..., 1] = np.arange(rgb.shape[0])[:, None] / 400.0
    h, w = rgb.shape[:2]
    dw, dh = w + grow, h + grow // 2
    extra = {"dataWindow": (origin, (origin[0] + w - 1, origin[1] + h - 1)), "displayWindow": ((0, 0), (dw - 1, dh - 1))}
    plate = independent_plate(rgb=rgb, z=z, rgb_extra=extra, depth_extra={"displayWindow": extra["displayWindow"]})
    assert bpy.ops.depthkey.process_plate(filepath=str(plate), output_dir=str(tmp_path), synchronous=True) == {"FINISHED"}
    scene = bpy.context.scene
    assert (scene.render.resolution_x, scene.render.resolution_y) == (dw, dh)  # the display window
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.render.resolution_percentage = 100
    compat.standard_view(scene)
    ensure_camera(scene)
    tree = compat.compositor_tree(scene)
    tree.links.new(results.find_result_sockets(tree)["rgb"], compat.final_output_socket(tree))
    compat.set_exr(scene.render.image_settings, alpha=False)
    scene.render.filepath = str(tmp_path / "shown.exr")
    bpy.ops.render.render(write_still=True)
    inp = oiio.ImageInput.open(scene.render.filepath)
    got = np.asarray(inp.read_image("float"))[..., :2]
    inp.close()
    want = np.zeros((dh, dw, 2), np.float32)
    ys, xs = np.mgrid[0:dh, 0:dw]
    u, v = xs - origin[0], ys - origin[1]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    want[inside] = rgb[v[inside], u[inside], :2]
    assert got.shape == want.shape
    assert np.abs(got - want).max() < 2e-3  # half floats


def test_process_plate_passes_the_min_confidence(fresh, tmp_path):
    """Min ToF Confidence reaches the core: on an edge the ToF blurs over two samples (a ramp to the
    geometry, mixed to the sensor's confidence) the default rejects the mixed samples, 0 keeps them."""
    import OpenImageIO as oiio
    from test_pipeline import _blurred_edge_plate, _in_between

    plate = _blurred_edge_plate(tmp_path / "edge.exr", with_confidence=True)
    got = {}
    for value in (0.5, 0.0):
        out = tmp_path / f"out{value}"
        assert bpy.ops.depthkey.process_plate(filepath=str(plate), output_dir=str(out), min_confidence=value,
                                              use_key=False, sequence=False, synchronous=True) == {"FINISHED"}
        inp = oiio.ImageInput.open(str(out / "edge.depthkey.exr"))
        names = list(inp.spec().channelnames)
        got[value] = np.asarray(inp.read_image(0, 0, names.index("depth.Z"), names.index("depth.Z") + 1, "float"))[..., 0]
        inp.close()
    assert not _in_between(got[0.5]).any()
    assert _in_between(got[0.0]).sum() > 100


def test_process_plate_pools_the_tof_over_the_frames_around(fresh, tmp_path):
    """Temporal Frames reaches the core: each frame of the sequence pools its ToF with the plates
    around it on disk, and the result names them."""
    import OpenImageIO as oiio
    from test_temporal import _edge_frame

    for i in range(3):
        _edge_frame(tmp_path / f"shot.{1000 + i}.exr", 8, seed=i)
    out = tmp_path / "out"
    assert bpy.ops.depthkey.process_plate(filepath=str(tmp_path / "shot.1001.exr"), output_dir=str(out), temporal=1,
                                          use_key=False, sequence=True, synchronous=True) == {"FINISHED"}
    pooled = {}
    for f in (1000, 1001, 1002):
        inp = oiio.ImageInput.open(str(out / f"shot.depthkey.{f}.exr"))
        pooled[f] = inp.spec().getattribute("depthkey:temporalFrames")
        inp.close()
    assert pooled == {1000: "1001", 1001: "1000,1002", 1002: "1001"}
