"""Headless render: process the plates of a frame range, feed the compositor, render, write the composite.

With Blender::

    blender -b scene.blend --python-exit-code 1 -P blender_addon/render.py -- \\
        --plate shot.####.exr --frames 1001-1010 --out render.####.exr [--near 1.2 --far 2.05 ...]

With the ``bpy`` module, from any Python that can import it (``python -m depthkey.blender_render``
calls :func:`main`)::

    main(["--scene", "scene.blend", "--plate", "shot.####.exr", "--frames", "1001-1010", "--out", "render.####.exr"])

``####`` is the frame padded to 4 digits (one ``#`` per digit; ``%04d`` works too), as Blender and
Nuke mean it. The scene's compositor must hold a depthkey result image (made by the add-on's
Process Plate, or by ``samples/make_composite_blend.py``): each frame's result replaces it, and
``--near``/``--far``/``--softness``/``--invert`` set every DK Depth Key group node. Exit status
is 0 when every frame was written, 1 on any failure (one line on stderr, no traceback; ``--debug``
shows it).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
import traceback

try:
    from . import compat, frames, results
    from .core import CoreMissing, depthkey
except ImportError:  # run as a script (blender -P render.py): load this folder as a private package
    import importlib.util

    _here = os.path.dirname(os.path.abspath(__file__))
    _spec = importlib.util.spec_from_file_location(
        "_depthkey_addon", os.path.join(_here, "__init__.py"), submodule_search_locations=[_here]
    )
    _pkg = importlib.util.module_from_spec(_spec)
    sys.modules["_depthkey_addon"] = _pkg
    _spec.loader.exec_module(_pkg)
    from _depthkey_addon import compat, frames, results  # type: ignore[no-redef]
    from _depthkey_addon.core import CoreMissing, depthkey  # type: ignore[no-redef]

PROG = "depthkey render"


class RenderError(Exception):
    """A failure the user can act on; its message is printed as it is."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Process RGBD plates and render the scene's depthkey composite.")
    p.add_argument("--scene", metavar="BLEND", help="the .blend to render (default: the one Blender has open)")
    p.add_argument("--plate", required=True, metavar="PATTERN", help="plate file or pattern, e.g. shot.####.exr")
    p.add_argument("--frames", metavar="LIST", help="e.g. 1001-1010, 1001-1010x2, 1001,1005 (default: the plate's frame, or the scene range)")
    p.add_argument("--out", required=True, metavar="PATTERN", help="composite file pattern, e.g. render.####.exr")
    p.add_argument("--work-dir", metavar="DIR", help="where the processed plates go (default: <out folder>/depthkey)")
    p.add_argument("--method", default="superpixel", help="depth upscaler (default: superpixel)")
    p.add_argument("--fast", action="store_true", help="the superpixel upscaler's preview setting (about 3x faster)")
    p.add_argument("--min-confidence", type=float, default=0.5, metavar="C",
                   help="superpixel upscaler: ToF samples of the plate's confidence channel below C between two "
                        "surfaces never vote (default 0.5; 0 ignores the channel)")
    p.add_argument("--temporal", type=int, default=0, metavar="N",
                   help="pool each ToF sample with up to N frames before and after (the plates on disk) where the "
                        "depths agree within the noise: a steadier key on static or slow shots (default 0: off)")
    p.add_argument("--near", type=float, metavar="M", help="depth key near (metres): sets the result's key and every DK Depth Key node")
    p.add_argument("--far", type=float, metavar="M", help="depth key far (metres)")
    p.add_argument("--softness", type=float, metavar="M", help="depth key softness (metres)")
    p.add_argument("--invert", action="store_true", help="invert the DK Depth Key nodes")
    p.add_argument("--calibration", metavar="JSON", help="calibration overriding the plates'")
    p.add_argument("--samples", type=int, metavar="N", help="override the render samples (Cycles / EEVEE)")
    p.add_argument("--percentage", type=int, metavar="P", help="override the render resolution percentage")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


def _argv_from_sys() -> list[str]:
    argv = sys.argv
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def _frames(args, scene) -> list[int | None]:
    if args.frames:
        return frames.parse_frames(args.frames)
    if not frames.has_token(args.plate):
        num = frames.split_numbered(args.plate)
        return [int(num[1]) if num else scene.frame_current]
    return list(range(scene.frame_start, scene.frame_end + 1, scene.frame_step))


def _set_output_format(scene, out_pattern: str) -> None:
    ext = os.path.splitext(out_pattern)[1].lower()
    settings = scene.render.image_settings
    if ext == ".exr":
        if settings.file_format != "OPEN_EXR":
            compat.set_exr(settings)
    elif ext == ".png":
        if hasattr(settings, "media_type"):
            settings.media_type = "IMAGE"
        settings.file_format = "PNG"
    elif ext:
        raise RenderError(f"--out {out_pattern}: write .exr or .png (found {ext})")
    scene.render.use_file_extension = True


def _config(dk, args):
    """The core's settings for each frame. Results are framed to the plate's display window: Blender's
    compositor ignores EXR windows, and would centre an overscan result's data window."""
    return dk.ProcessConfig(method=args.method, fast=args.fast, near=args.near, far=args.far,
                            softness=args.softness or 0.0, invert=args.invert, min_confidence=args.min_confidence,
                            temporal=args.temporal, window="display")


def _feed(bpy, scene, result: str, args) -> None:
    images = results.result_images()
    if not images:
        raise RenderError(
            f"{bpy.data.filepath or 'the scene'}: no depthkey result image to feed (add one with the add-on's "
            "Process Plate, or build the scene with samples/make_composite_blend.py)"
        )
    for image in images:
        image.source = "FILE"
        image.filepath = result
        image.reload()
    tree = compat.compositor_tree(scene)  # there is one: _check_scene
    values = {"Near": args.near, "Far": args.far, "Softness": args.softness, "Invert": 1.0 if args.invert else None}
    for node in tree.nodes:
        group = getattr(node, "node_tree", None)
        if group is not None and group.get("depthkey_spec") == "depth_key":
            for name, value in values.items():
                if value is not None:
                    node.inputs[name].default_value = value
    compat.enable_compositing(scene)


def _check_scene(bpy, scene) -> None:
    """What would make every frame fail, or render without the composite: found before any plate is processed."""
    name = bpy.data.filepath or "the scene"
    tree = compat.compositor_tree(scene)
    if tree is None:
        raise RenderError(f"{name}: has no compositor node tree")
    if not compat.final_output_linked(tree):
        raise RenderError(f"{name}: its compositor's final output (Composite / Group Output node) is missing or "
                          "unlinked, so the render would be written without the composite")
    if compat.missing_camera(scene):
        raise RenderError(f"{name}: scene '{scene.name}' has no camera, and Blender {bpy.app.version_string} "
                          "renders this compositor only with one (set the scene's camera)")


def run(args) -> int:
    import bpy

    dk = depthkey()
    if args.scene:
        if not os.path.isfile(args.scene):
            raise RenderError(f"{args.scene}: .blend not found")
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.scene))
    scene = bpy.context.scene
    _check_scene(bpy, scene)
    if (args.near is None) != (args.far is None):
        raise RenderError("--near and --far go together (metres)")
    wanted = _frames(args, scene)
    out_pattern = os.path.abspath(args.out)
    if len(wanted) > 1 and "#" not in os.path.basename(out_pattern) and not frames.has_token(out_pattern):
        raise RenderError(f"--out {args.out}: rendering {len(wanted)} frames needs a frame token (####)")
    if frames.has_token(out_pattern) and "%" in os.path.basename(out_pattern):  # %04d -> #### for Blender
        folder, name = os.path.split(out_pattern)
        out_pattern = os.path.join(folder, re.sub(r"%0?(\d*)d", lambda m: "#" * int(m.group(1) or 1), name))
    _set_output_format(scene, out_pattern)  # before _target: Blender's frame_path adds the format's extension
    plan = [(f, frames.expand(args.plate, f) if frames.has_token(args.plate) else args.plate,
             _target(scene, out_pattern, f)) for f in wanted]
    for f, plate, _ in plan:  # every plate of the range, before the first render
        if not os.path.isfile(plate):
            raise RenderError(f"{plate}: plate for frame {f} not found")
    _check_targets(bpy, dk, plan, args)
    config = _config(dk, args)
    config.validate()  # a bad setting fails before any folder is made or frame rendered
    work = os.path.abspath(args.work_dir or os.path.join(os.path.dirname(out_pattern), "depthkey"))
    os.makedirs(work, exist_ok=True)
    os.makedirs(os.path.dirname(out_pattern), exist_ok=True)
    if args.samples is not None:
        if scene.render.engine == "CYCLES":
            scene.cycles.samples = args.samples
        elif hasattr(scene, "eevee"):
            scene.eevee.taa_render_samples = args.samples
    if args.percentage is not None:
        scene.render.resolution_percentage = args.percentage
    # temporal pooling: each plate is read once while it is in the window of the frames around
    window = dk.pipeline.PlateWindow(config.temporal, calibration=args.calibration) if config.temporal else None
    for f, plate, target in plan:
        t0 = time.time()
        result = dk.process_file(plate, frames.result_path(args.plate, work, f), config, calibration=args.calibration,
                                 read=window.centred(plate) if window else None)["exr"]
        _feed(bpy, scene, result, args)
        if f is not None:
            scene.frame_set(f)
        _render_to(bpy, scene, target, out_pattern, f)
        print(f"{PROG}: frame {f}: {os.path.basename(plate)} -> {target} ({time.time() - t0:.1f} s)", flush=True)
    return 0


def _target(scene, out_pattern: str, f: int | None) -> str:
    """The file frame ``f`` renders to: ``out_pattern`` with ``#`` expanded as Blender does."""
    if "#" not in os.path.basename(out_pattern):
        return out_pattern
    scene.render.filepath = out_pattern
    return scene.render.frame_path(frame=f if f is not None else scene.frame_current)


def _check_targets(bpy, dk, plan, args) -> None:
    """No frame's render may overwrite a file of the plate sequence (in the range or not), the scene,
    the calibration or another frame's render; checked before any work."""
    inputs = [("plate", path) for path in frames.sequence_files(args.plate)]  # the whole sequence, not only the range
    inputs += [("scene", bpy.data.filepath or None), ("calibration", args.calibration)]
    dk._io.check_distinct([(f"render of frame {f}", target) for f, _, target in plan], inputs)


def _render_to(bpy, scene, target: str, out_pattern: str, f: int | None) -> None:
    """Render the frame into a temporary file next to ``target``, then rename it: a render that fails
    or is killed half-way leaves no partial frame for the farm to mistake for a finished one."""
    folder, name = os.path.split(target)
    stem, ext = os.path.splitext(name)
    tmp = os.path.join(folder, f".{stem}.{os.getpid()}.tmp{ext}")
    scene.render.filepath = tmp
    try:
        bpy.ops.render.render(write_still=True)
        if not os.path.isfile(tmp):
            raise RenderError(f"{target}: the render wrote no file")
        os.replace(tmp, target)
    except RuntimeError as exc:  # Blender's own report ("Error: ..."): the user's to act on
        raise RenderError(f"frame {f}: Blender did not render: {str(exc).strip().removeprefix('Error: ')}") from None
    finally:
        scene.render.filepath = out_pattern
        if os.path.exists(tmp):
            os.unlink(tmp)


def main(argv: list[str] | None = None) -> int:
    """Run the headless render; returns the exit status (0 = every frame written)."""
    parser = build_parser()
    argv = _argv_from_sys() if argv is None else list(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    try:
        return run(args)
    except Exception as exc:  # noqa: BLE001 - one line for the farm log, no traceback
        if args.debug:
            traceback.print_exc()
        known = (RenderError, CoreMissing, OSError, ValueError)  # FrameSpecError is a ValueError
        try:
            known += (depthkey().errors.DepthKeyError,)
        except CoreMissing:
            pass
        kind = "error" if isinstance(exc, known) else f"internal error: {type(exc).__name__}"
        print(f"{PROG}: {kind}: {exc}", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
