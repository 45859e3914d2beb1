"""Headless render of the sample composite (samples/make_composite_blend.py + blender_addon/render.py)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "samples" / "studio.1001.exr"

from blender_fixtures import addon, composite_blend, fresh  # noqa: E402,F401 - pytest fixtures

import depthkey  # noqa: E402

SCALE = 10  # render at 10 %: 192x108, one output pixel = a 10x10 block of the plate


def _read(path):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    px = np.asarray(inp.read_image("float"))
    inp.close()
    return px


def _blocks(a, reduce=np.mean):
    h, w = a.shape[0] // SCALE, a.shape[1] // SCALE
    return reduce(a.reshape(h, SCALE, w, SCALE, *a.shape[2:]), axis=(1, 3))


#: Output pixels a scaled-down plate may lie off its place: Blender 4.2's Scale node (render size)
#: puts it up to one output pixel down-left at 10 % (measured: 0.75 px down, 1 px left; 0.15 px at
#: 25 %, none at 100 %); 4.5 and 5.0 average each block in place.
REACH = 1 if bpy.app.version < (4, 5, 0) else 0


def _within_blocks(got, plate_rgb, where, tol=0.01):
    """True where the rendered pixel lies, per channel, within the range of its block of the plate
    (what any downscaling filter gives), or of the blocks within ``REACH`` of it."""
    from scipy.ndimage import maximum_filter, minimum_filter

    size = (2 * REACH + 1, 2 * REACH + 1, 1)
    lo = minimum_filter(_blocks(plate_rgb, np.min), size=size)[where]
    hi = maximum_filter(_blocks(plate_rgb, np.max), size=size)[where]
    return np.all((got >= lo - tol) & (got <= hi + tol), axis=1)


def test_sample_composite_puts_the_cg_between_actor_and_backdrop(composite_blend, tmp_path):
    mcb, blend = composite_blend
    from blender_addon import render

    out = tmp_path / "render.####.exr"
    code = render.main(["--scene", str(blend), "--plate", str(SAMPLE.parent / "studio.####.exr"), "--frames", "1001",
                        "--out", str(out), "--percentage", str(SCALE), "--samples", "2"])
    assert code == 0
    written = tmp_path / "render.1001.exr"  # #### = 4 digits
    assert written.is_file() and (tmp_path / "depthkey" / "studio.depthkey.1001.exr").is_file()
    assert sorted(os.listdir(tmp_path)) == ["depthkey", "render.1001.exr"]  # rendered to a temporary name, renamed
    px = _read(written)
    assert px.shape[:2] == (108, 192)

    plate = depthkey.read_plate(SAMPLE)
    actor = _blocks(plate.ground_truth["mask.actor"]) == 1
    backdrop = _blocks(plate.ground_truth["mask.backdrop"]) == 1
    # the sphere's disc in the output raster (shrunk by 20 %: away from its antialiased rim)
    u, v = mcb.SPHERE_PIXEL
    rad = mcb.FX * mcb.SPHERE_RADIUS / mcb.SPHERE_DEPTH / SCALE
    yy, xx = np.mgrid[0:108, 0:192] + 0.5
    disc = (xx - u / SCALE) ** 2 + (yy - v / SCALE) ** 2 < (0.8 * rad) ** 2
    # away from the actor's outline (the bicubic depth there still shows the ToF raster)
    from scipy.ndimage import binary_erosion

    actor_in = disc & binary_erosion(actor, iterations=3)
    backdrop_in = disc & binary_erosion(backdrop, iterations=3)
    assert actor_in.sum() > 20 and backdrop_in.sum() > 20
    cg = np.array(mcb.CG_COLOR, np.float32)
    # in front of the CG: the actor, as in the plate
    got = px[actor_in][:, :3]
    assert _within_blocks(got, plate.rgb, actor_in).all()
    assert np.all(np.abs(got - cg).max(axis=1) > 0.5)
    # behind the CG: the backdrop is covered by the sphere's colour
    assert np.abs(px[backdrop_in][:, :3] - cg).max() < 1e-3
    # outside the disc the plate shows through unchanged
    far = ~((xx - u / SCALE) ** 2 + (yy - v / SCALE) ** 2 < (1.3 * rad) ** 2) & backdrop
    if REACH:  # a plate moved in from the frame's edge leaves the edge pixels empty
        far[:REACH], far[-REACH:], far[:, :REACH], far[:, -REACH:] = False, False, False, False
    assert _within_blocks(px[far][:, :3], plate.rgb, far).all()


def test_render_fails_with_exit_status_1(composite_blend, tmp_path, capsys):
    _, blend = composite_blend
    from blender_addon import render

    base = ["--scene", str(blend), "--out", str(tmp_path / "r.####.exr"), "--percentage", "5", "--samples", "1"]
    assert render.main(base + ["--plate", str(tmp_path / "missing.####.exr"), "--frames", "1001"]) == 1
    err = capsys.readouterr().err
    assert "missing.1001.exr" in err and "Traceback" not in err
    # a plate missing late in the range fails before the first frame is rendered
    import shutil

    shutil.copy(SAMPLE, tmp_path / "seq.1001.exr")
    assert render.main(base + ["--plate", str(tmp_path / "seq.####.exr"), "--frames", "1001-1003"]) == 1
    assert "seq.1002.exr: plate for frame 1002 not found" in capsys.readouterr().err
    assert not (tmp_path / "depthkey").exists()
    assert render.main(base + ["--plate", str(SAMPLE), "--frames", "1001-1002", "--out", str(tmp_path / "r.exr")]) == 1
    assert "frame token" in capsys.readouterr().err
    assert render.main(["--scene", str(tmp_path / "nope.blend"), "--plate", str(SAMPLE), "--out", "x.exr"]) == 1
    assert render.main(base + ["--plate", str(SAMPLE), "--frames", "10-1"]) == 1
    assert not list(tmp_path.glob("r.*"))


def _broken_copy(blend, path, how):
    from blender_addon import compat

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    if how == "no camera":
        scene.camera = None  # the camera object stays: Blender does not pick it by itself
    else:
        tree = compat.compositor_tree(scene)
        for node in [n for n in tree.nodes if n.bl_idname in ("CompositorNodeComposite", "NodeGroupOutput")]:
            tree.nodes.remove(node)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


@pytest.mark.parametrize("how, message", [("no camera", "has no camera"),
                                          ("no output", "so the render would be written without the composite")])
def test_render_refuses_a_scene_that_cannot_composite(composite_blend, tmp_path, capsys, how, message):
    """Checked before any plate is processed: one line, exit status 1, nothing written."""
    _, blend = composite_blend
    from blender_addon import render

    broken = _broken_copy(blend, tmp_path / "broken.blend", how)
    out = tmp_path / "out" / "r.####.exr"
    code = render.main(["--scene", str(broken), "--plate", str(SAMPLE), "--out", str(out), "--percentage", "5",
                        "--samples", "1"])
    err = capsys.readouterr().err
    assert code == 1
    assert message in err and "broken.blend" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def _digests(folder):
    import hashlib

    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in Path(folder).iterdir() if p.is_file()}


@pytest.mark.parametrize("out, frames, message", [
    ("{d}/shot.####.exr", "1001-1002", "shot.1001.exr: the render of frame 1001 would overwrite the input plate"),
    ("{d}/shot.1002.exr", "1001", "the render of frame 1001 would overwrite the input plate {d}/shot.1002.exr;"),
    ("{d}/link.####.exr", "1001-1002", "link.1002.exr: the render of frame 1002 would overwrite the input plate"),
])
def test_render_never_overwrites_a_plate(composite_blend, tmp_path, capsys, out, frames, message):
    """Checked for the whole range before any plate is processed; the plates stay byte-identical."""
    import shutil

    _, blend = composite_blend
    from blender_addon import render

    for f in (1001, 1002):
        shutil.copy(SAMPLE, tmp_path / f"shot.{f}.exr")
    os.symlink(tmp_path / "shot.1001.exr", tmp_path / "link.1002.exr")
    before = _digests(tmp_path)
    code = render.main(["--scene", str(blend), "--plate", str(tmp_path / "shot.####.exr"), "--frames", frames,
                        "--out", out.format(d=tmp_path), "--percentage", "5", "--samples", "1"])
    err = capsys.readouterr().err
    assert code == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert message.format(d=tmp_path) in err, err
    assert _digests(tmp_path) == before and not (tmp_path / "depthkey").exists()


@pytest.mark.skipif(os.environ.get("DEPTHKEY_TEST_SCRIPT_MODE") == "0", reason="disabled")
def test_render_py_runs_as_a_script(composite_blend, tmp_path):
    """``blender -P blender_addon/render.py -- ...`` style: the file run as __main__, exit status passed on."""
    _, blend = composite_blend
    script = REPO / "blender_addon" / "render.py"
    args = [sys.executable, str(script), "--", "--scene", str(blend), "--plate", str(tmp_path / "no.####.exr"),
            "--frames", "1001", "--out", str(tmp_path / "r.####.exr")]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert "no.1001.exr" in proc.stderr and "Traceback" not in proc.stderr


def test_the_add_on_uses_the_core_frame_patterns():
    """blender_addon.frames resolves to depthkey.frames (one implementation), lazily."""
    from blender_addon import frames

    assert frames.expand is depthkey.frames.expand and frames.FrameSpecError is depthkey.frames.FrameSpecError
    assert frames.result_path("/p/shot.####.exr", "/o", 1001) == "/o/shot.depthkey.1001.exr"
    with pytest.raises(AttributeError):
        frames.nothing_of_that_name


def test_render_frames_its_results_for_blender():
    """render.py asks the core for results framed to the plate's display window (Blender's compositor
    ignores EXR windows: an overscan result's data window would be centred), with the key it was given."""
    from blender_addon import render

    args = render.build_parser().parse_args(["--scene", "s.blend", "--plate", "p.####.exr", "--out", "o.####.exr",
                                             "--near", "1.2", "--far", "2.05"])
    config = render._config(depthkey, args)
    assert config.window == "display" and (config.near, config.far) == (1.2, 2.05)
    assert config.min_confidence == 0.5 and config.temporal == 0
    config.validate()
    args = render.build_parser().parse_args(["--plate", "p.####.exr", "--out", "o.####.exr", "--temporal", "2"])
    assert render._config(depthkey, args).temporal == 2
    args = render.build_parser().parse_args(["--plate", "p.####.exr", "--out", "o.####.exr", "--temporal", "9"])
    with pytest.raises(depthkey.ParameterError, match="temporal: expected a whole number of frames from 0 to 8, found 9"):
        render._config(depthkey, args).validate()
    args = render.build_parser().parse_args(["--plate", "p.####.exr", "--out", "o.####.exr", "--min-confidence", "1.5"])
    with pytest.raises(depthkey.ParameterError, match="min_confidence: expected a number from 0 to 1, found 1.5"):
        render._config(depthkey, args).validate()


def test_render_refuses_a_bad_setting_before_any_work(composite_blend, tmp_path, capsys):
    _, blend = composite_blend
    from blender_addon import render

    code = render.main(["--scene", str(blend), "--plate", str(SAMPLE), "--out", str(tmp_path / "r.####.exr"),
                        "--min-confidence", "2", "--samples", "1", "--percentage", "5"])
    assert code == 1
    err = capsys.readouterr().err
    assert "min_confidence: expected a number from 0 to 1, found 2.0" in err and "Traceback" not in err
    assert os.listdir(tmp_path) == []  # no work folder, no frame


def test_render_pools_the_tof_over_the_plates_around(composite_blend, tmp_path):
    """--temporal reaches the core: the processed plate of the rendered frame names the frames around
    it whose ToF it pooled."""
    import OpenImageIO as oiio

    _, blend = composite_blend
    from blender_addon import render

    plate = depthkey.read_plate(SAMPLE)
    for f in (1000, 1001, 1002):  # the sample's frame, numbered as a sequence (header and name)
        depthkey.write_plate(tmp_path / f"studio.{f}.exr", plate.rgb, plate.depth, calib=plate.calib,
                             confidence=plate.confidence, frame=f)
    out = tmp_path / "out" / "render.####.exr"
    code = render.main(["--scene", str(blend), "--plate", str(tmp_path / "studio.####.exr"), "--frames", "1001",
                        "--out", str(out), "--percentage", "5", "--samples", "1", "--temporal", "1"])
    assert code == 0
    inp = oiio.ImageInput.open(str(tmp_path / "out" / "depthkey" / "studio.depthkey.1001.exr"))
    assert inp.spec().getattribute("depthkey:temporalFrames") == "1000,1002"
    inp.close()
