"""The compositor operators: Process Plate, Add Depth Key, Add Depth Layers, Pick Object Key.

Operators gather their properties, call one depthkey core function, and write the result back
into the node tree. Every failure is ``self.report({'ERROR'}, message)`` and ``{'CANCELLED'}``:
a user never sees a traceback (an unexpected one is printed to the console, for a bug report).
"""

from __future__ import annotations

import functools
import os
import sys
import traceback

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from . import compat, core, frames, jobs, nodes_build, results

LENGTH = {"subtype": "DISTANCE", "unit": "LENGTH"}
_NAIVE_METHODS = ("bicubic", "bilinear", "nearest")
_method_items_cache: list = []


def _method_items(self, context):
    names = ["superpixel"] + list(_NAIVE_METHODS)  # the first item is the default
    try:
        from depthkey.upscale import UPSCALE_METHODS  # noqa: PLC0415 - optional, grows with the core

        names += [m for m in UPSCALE_METHODS if m not in names]
    except Exception:  # noqa: BLE001 - an older core offers the naive ones only
        pass
    _method_items_cache[:] = [(n, n, f"Upscale the ToF depth with {n!r}") for n in names]
    return _method_items_cache


def _report_failure(op, context, exc: BaseException):
    if isinstance(exc, core.error_types()):
        op.report({"ERROR"}, _one_line(exc))
    else:
        traceback.print_exception(exc, file=sys.stderr)
        op.report({"ERROR"}, f"depthkey internal error: {type(exc).__name__}: {_one_line(exc)} (details in the console)")
    cleanup = getattr(op, "_cleanup", None)
    if cleanup is not None:
        cleanup(context)
    return {"CANCELLED"}


def guarded(fn):
    """Turn any exception of ``execute(self, context)`` into an error report + ``{'CANCELLED'}``.

    (Blender checks the argument count of operator methods, hence two decorators.)
    """

    @functools.wraps(fn)
    def wrapper(self, context):
        try:
            return fn(self, context)
        except Exception as exc:  # noqa: BLE001 - never a traceback in the UI
            return _report_failure(self, context, exc)

    return wrapper


def guarded_event(fn):
    """:func:`guarded` for ``invoke``/``modal(self, context, event)``."""

    @functools.wraps(fn)
    def wrapper(self, context, event):
        try:
            return fn(self, context, event)
        except Exception as exc:  # noqa: BLE001
            return _report_failure(self, context, exc)

    return wrapper


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return " / ".join(line.strip() for line in text.splitlines() if line.strip())


def target_tree(context, *, create: bool = True):
    """The compositor tree being edited (node editor) or else the scene's, made when missing."""
    space = getattr(context, "space_data", None)
    if space is not None and space.type == "NODE_EDITOR" and space.tree_type == compat.COMPOSITOR_TREE:
        if space.edit_tree is not None:
            return space.edit_tree
    return compat.compositor_tree(context.scene, create=create)


def _cursor(context, fallback=(0.0, 0.0)):
    space = getattr(context, "space_data", None)
    if space is not None and space.type == "NODE_EDITOR":
        return tuple(space.cursor_location)
    return fallback


def _select_only(tree, node) -> None:
    for n in tree.nodes:
        n.select = False
    node.select = True
    tree.nodes.active = node


def _link(tree, src, dst) -> None:
    if src is not None and dst is not None:
        tree.links.new(src, dst)


def _blend_path(path: str) -> str:
    return bpy.path.abspath(path) if path.startswith("//") else path


class DEPTHKEY_OT_process_plate(bpy.types.Operator):
    """Process an RGBD plate (or its whole sequence) with depthkey and add its passes as Image nodes"""

    bl_idname = "depthkey.process_plate"
    bl_label = "Process Plate"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Plate", subtype="FILE_PATH", description="A plate EXR (one frame of a sequence)")
    filter_glob: StringProperty(default="*.exr", options={"HIDDEN"})
    sequence: BoolProperty(name="Whole Sequence", default=True,
                           description="Process every frame on disk of the chosen frame's sequence (or the Frames below)")
    frames: StringProperty(name="Frames", default="", description="Frames to process, e.g. 1001-1010 (empty: all on disk)")
    method: EnumProperty(name="Upscaler", items=_method_items, description="How the ToF depth is upscaled to the RGB raster")
    fast: BoolProperty(name="Fast (Preview)", default=False,
                       description="Superpixel upscaler's preview setting: half-resolution segmentation, about 3x faster")
    min_confidence: FloatProperty(name="Min ToF Confidence", default=0.5, min=0.0, max=1.0,
                                  description="Superpixel upscaler: samples of the plate's ToF confidence channel below "
                                              "this that lie between two surfaces are flying pixels and never vote "
                                              "(0 ignores the channel)")
    temporal: IntProperty(name="Temporal Frames", default=0, min=0, max=8,
                          description="Pool each ToF sample with the same sensor pixel in up to this many frames "
                                      "before and after (the plate's neighbours on disk) where the depths agree "
                                      "within the noise: a steadier key on static or slow shots; what moves keeps "
                                      "its own frame (0: off)")
    use_key: BoolProperty(name="Key", default=True, description="Also write a depth key pass (key.A)")
    near: FloatProperty(name="Near", default=1.2, min=0.0, description="Near end of the key (metres)", **LENGTH)
    far: FloatProperty(name="Far", default=2.05, min=0.0, description="Far end of the key (metres)", **LENGTH)
    softness: FloatProperty(name="Softness", default=0.0, min=0.0, description="Key falloff (metres)", **LENGTH)
    invert: BoolProperty(name="Invert", default=False)
    calibration: StringProperty(name="Calibration", subtype="FILE_PATH", default="",
                                description="Calibration JSON overriding the plate's (optional)")
    output_dir: StringProperty(name="Output Folder", subtype="DIR_PATH", default="//depthkey/",
                               options=compat.PATH_OPTIONS,
                               description="Where the result EXRs go (// = next to the .blend)")
    match_resolution: BoolProperty(name="Match Render Size", default=True,
                                   description="Set the scene's render size to the plate's")
    add_key_node: BoolProperty(name="Add Depth Key Node", default=True,
                               description="Also add a DK Depth Key group on the depth pass")
    synchronous: BoolProperty(default=False, options={"HIDDEN", "SKIP_SAVE"},
                              description="Process in the calling thread (scripts, tests)")

    _job = None
    _timer = None

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def _output_dir(self) -> str:
        out = self.output_dir or "//depthkey/"
        if out.startswith("//") and not bpy.data.filepath:
            out = os.path.join(bpy.app.tempdir or os.path.join(os.path.expanduser("~"), "tmp"), "depthkey")
        return os.path.abspath(_blend_path(out))

    def _plan(self) -> list[tuple[int | None, str, str]]:
        """(frame, plate, result) for every frame to process."""
        if not self.filepath:
            raise ValueError("choose a plate file")
        plate = os.path.abspath(_blend_path(self.filepath))
        out_dir = self._output_dir()
        if frames.has_token(plate):
            pattern, on_disk = plate, None
        elif self.sequence and frames.split_numbered(plate):
            pattern, on_disk = frames.find_sequence(plate)
        else:
            if not os.path.isfile(plate):
                raise FileNotFoundError(f"{plate}: file not found")
            num = frames.split_numbered(plate)
            f = int(num[1]) if num else None
            return [(f, plate, frames.result_path(plate, out_dir, f))]
        wanted = frames.parse_frames(self.frames) if self.frames.strip() else on_disk
        if not wanted:
            raise ValueError(f"{pattern}: no frames given and none found on disk")
        plan = []
        for f in wanted:
            path = frames.expand(pattern, f)
            if not os.path.isfile(path):
                raise FileNotFoundError(f"{path}: frame {f} of the sequence is missing")
            plan.append((f, path, frames.result_path(pattern, out_dir, f)))
        return plan

    def _config(self):
        dk = core.depthkey()
        if self.use_key and self.near >= self.far:
            raise ValueError(f"Near ({self.near:g} m) must be less than Far ({self.far:g} m)")
        return dk.ProcessConfig(
            method=self.method,
            fast=self.fast,
            near=self.near if self.use_key else None,
            far=self.far if self.use_key else None,
            softness=self.softness,
            invert=self.invert,
            min_confidence=float(self.min_confidence),
            temporal=int(self.temporal),
            window="display",  # Blender's compositor ignores EXR windows: overscan results framed for it
        )

    @guarded
    def execute(self, context):
        plan = self._plan()
        config = self._config()
        dk = core.depthkey()
        calibration = _blend_path(self.calibration) if self.calibration else None
        os.makedirs(plan[0][2].rsplit(os.sep, 1)[0], exist_ok=True)

        # temporal pooling: each plate is read once while it is in the window of the frames around
        window = dk.pipeline.PlateWindow(config.temporal, calibration=calibration) if config.temporal else None

        def task(plate, out):
            return lambda: dk.process_file(plate, out, config, calibration=calibration,
                                           read=window.centred(plate) if window else None)["exr"]

        self._plan_done = plan
        self._job = jobs.Job([jobs.Task(f"frame {f}" if f is not None else os.path.basename(p), task(p, o)) for f, p, o in plan])
        if self.synchronous or bpy.app.background:
            self._job.run()
            return self._finish(context)
        wm = context.window_manager
        self._job.start()
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        wm.depthkey_progress = 0.0
        wm.depthkey_status = f"processing {len(plan)} frame(s)"
        return {"RUNNING_MODAL"}

    @guarded_event
    def modal(self, context, event):
        job = self._job
        wm = context.window_manager
        if event.type == "ESC" and not job.cancelled:
            job.cancel()
            wm.depthkey_status = "cancelling after the current frame"
            self.report({"WARNING"}, "depthkey: cancelling after the current frame")
        if event.type != "TIMER":
            return {"RUNNING_MODAL"} if job.running else {"PASS_THROUGH"}
        wm.progress_update(int(100 * job.progress))
        wm.depthkey_progress = job.progress
        if job.running:
            wm.depthkey_status = f"{job.current} ({job.done}/{len(job.tasks)}) - Esc cancels"
            for area in context.screen.areas if context.screen else ():
                if area.type == "NODE_EDITOR":
                    area.tag_redraw()
            return {"RUNNING_MODAL"}
        return self._finish(context)

    def _cleanup(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
            wm.progress_end()
        wm.depthkey_progress = -1.0
        wm.depthkey_status = ""
        for area in (context.screen.areas if context.screen else ()):
            area.tag_redraw()

    def _finish(self, context):
        job = self._job
        self._cleanup(context)
        if job.error is not None:
            if not isinstance(job.error, core.error_types()):
                print(job.error_trace, file=sys.stderr)
                raise RuntimeError(f"{job.current}: {type(job.error).__name__}: {job.error}")
            raise job.error
        if job.cancelled:
            self.report({"WARNING"}, f"depthkey: cancelled after {job.done} of {len(job.tasks)} frame(s) (written ones are kept)")
            return {"CANCELLED"}
        plan = self._plan_done
        self._add_to_tree(context, plan)
        where = os.path.dirname(plan[0][2])
        self.report({"INFO"}, f"depthkey: processed {len(plan)} frame(s) into {where}")
        if compat.missing_camera(context.scene):
            self.report({"WARNING"}, f"depthkey: the scene has no camera; Blender {bpy.app.version_string} "
                                     "renders this compositor only with one")
        return {"FINISHED"}

    def _add_to_tree(self, context, plan) -> None:
        scene = context.scene
        numbers = [f for f, _, _ in plan if f is not None]
        image = results.load_image(plan[0][2], frames=numbers)
        image["depthkey_layers"] = core.result_channels(plan[0][2])
        image["depthkey_plate"] = plan[0][1]
        tree = target_tree(context)
        compat.enable_compositing(scene)
        x, y = _cursor(context, (-900.0, 300.0))
        sockets = results.add_result_nodes(tree, image, location=(x, y), frames=numbers)
        if self.match_resolution:
            scene.render.resolution_x, scene.render.resolution_y = core.result_size(plan[0][2])
        if len(numbers) > 1:
            scene.frame_start, scene.frame_end = numbers[0], numbers[-1]
        if numbers:
            scene.frame_current = numbers[0]
        if self.add_key_node:
            node = nodes_build.add_group_node(
                tree, "depth_key", location=(x + 600, y),
                values={"Near": self.near, "Far": self.far, "Softness": self.softness, "Invert": float(self.invert)},
            )
            _link(tree, sockets.get("depth"), node.inputs["Depth"])
            _select_only(tree, node)

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "sequence")
        if self.sequence:
            layout.prop(self, "frames")
        layout.prop(self, "method")
        row = layout.row()
        row.active = self.method == "superpixel"
        row.prop(self, "fast")
        row = layout.row()
        row.active = self.method == "superpixel"
        row.prop(self, "min_confidence")
        layout.prop(self, "temporal")
        layout.prop(self, "use_key")
        col = layout.column()
        col.active = self.use_key
        col.prop(self, "near")
        col.prop(self, "far")
        col.prop(self, "softness")
        col.prop(self, "invert")
        layout.prop(self, "calibration")
        layout.prop(self, "output_dir")
        layout.prop(self, "match_resolution")
        layout.prop(self, "add_key_node")


class _AddGroup:
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if getattr(context, "scene", None) is None:
            return False
        space = getattr(context, "space_data", None)
        if space is not None and space.type == "NODE_EDITOR" and space.tree_type != compat.COMPOSITOR_TREE:
            compat.poll_message(cls, "depthkey nodes go into the compositor")
            return False
        return True


class DEPTHKEY_OT_add_depth_key(_AddGroup, bpy.types.Operator):
    """Add a DK Depth Key group (near, far, softness in metres, invert) on the depth pass"""

    bl_idname = "depthkey.add_depth_key"
    bl_label = "Add Depth Key"

    near: FloatProperty(name="Near", default=1.2, min=0.0, **LENGTH)
    far: FloatProperty(name="Far", default=2.05, min=0.0, **LENGTH)
    softness: FloatProperty(name="Softness", default=0.0, min=0.0, **LENGTH)
    invert: BoolProperty(name="Invert", default=False)

    @guarded
    def execute(self, context):
        if self.near >= self.far:
            raise ValueError(f"Near ({self.near:g} m) must be less than Far ({self.far:g} m)")
        tree = target_tree(context)
        node = nodes_build.add_group_node(
            tree, "depth_key", location=_cursor(context),
            values={"Near": self.near, "Far": self.far, "Softness": self.softness, "Invert": float(self.invert)},
        )
        _link(tree, results.find_result_sockets(tree).get("depth"), node.inputs["Depth"])
        _select_only(tree, node)
        return {"FINISHED"}


class DEPTHKEY_OT_add_depth_layers(_AddGroup, bpy.types.Operator):
    """Add DK Depth Layers (front/back holdouts at a depth) and DK Holdout Over to put CG behind the plate's nearer parts"""

    bl_idname = "depthkey.add_depth_layers"
    bl_label = "Add Depth Layers"

    insert_depth: FloatProperty(name="Insert Depth", default=2.4, min=0.0,
                                description="Depth of the CG (metres) when no CG Depth pass is used", **LENGTH)
    softness: FloatProperty(name="Softness", default=0.0, min=0.0, **LENGTH)
    use_cg_depth: BoolProperty(name="Per-Pixel CG Depth", default=True,
                               description="Compare with the Depth pass of the scene's render (enables the pass)")
    add_over: BoolProperty(name="Add Holdout Over", default=True,
                           description="Also add DK Holdout Over: the CG over the plate, held out by Front")

    @guarded
    def execute(self, context):
        tree = target_tree(context)
        x, y = _cursor(context)
        found = results.find_result_sockets(tree)
        layers = nodes_build.add_group_node(
            tree, "depth_layers", location=(x, y), values={"Insert Depth": self.insert_depth, "Softness": self.softness}
        )
        _link(tree, found.get("depth"), layers.inputs["Depth"])
        rl = next((n for n in tree.nodes if n.bl_idname == compat.node_type("render_layers")), None)
        if self.use_cg_depth:
            context.view_layer.use_pass_z = True
            if rl is None:
                rl = compat.new_node(tree, "render_layers")
                rl.location = (x - 400, y - 350)
            _link(tree, rl.outputs.get("Depth"), layers.inputs["Insert Depth"])
        last = layers
        if self.add_over:
            over = nodes_build.add_group_node(tree, "holdout_over", location=(x + 250, y))
            _link(tree, found.get("rgb"), over.inputs["Background"])
            _link(tree, rl.outputs["Image"] if rl is not None else None, over.inputs["Foreground"])
            _link(tree, layers.outputs["Front"], over.inputs["Holdout"])
            last = over
        _select_only(tree, last)
        return {"FINISHED"}


class DEPTHKEY_OT_pick_object_key(_AddGroup, bpy.types.Operator):
    """Key the object under a clicked pixel of the result (needs the supervoxel object-id pass, objectid.id)"""

    bl_idname = "depthkey.pick_object_key"
    bl_label = "Pick Object Key"

    x: IntProperty(name="X", default=-1, description="Pixel column (0 = left); -1: use the clicked pixel")
    y: IntProperty(name="Y", default=-1, description="Pixel row (0 = top); -1: use the clicked pixel")

    NO_PASS = ("the depthkey result has no object-id pass (objectid.id): the supervoxel object key "
               "is not in this depthkey yet; process a plate with it to pick objects")

    @staticmethod
    def _image(context):
        space = getattr(context, "space_data", None)
        img = getattr(space, "image", None) if space is not None and space.type == "IMAGE_EDITOR" else None
        if img is not None and img.get(results.IMAGE_TAG):
            return img
        found = results.result_images()
        return found[-1] if found else None

    @classmethod
    def poll(cls, context):
        if not super().poll(context):
            return False
        img = cls._image(context)
        if img is None:
            compat.poll_message(cls, "process a plate first (no depthkey result in this file)")
            return False
        if not results.image_has_pass(img, "objectid"):
            compat.poll_message(cls, cls.NO_PASS)
            return False
        return True

    @guarded_event
    def invoke(self, context, event):
        if self.x < 0 or self.y < 0:
            img = self._image(context)
            region = context.region
            space = context.space_data
            if space is None or space.type != "IMAGE_EDITOR" or region is None or region.type != "WINDOW":
                raise ValueError("click on the depthkey result in an Image Editor (or give X and Y)")
            u, v = region.view2d.region_to_view(event.mouse_region_x, event.mouse_region_y)
            w, h = img.size[:]
            self.x, self.y = int(u * w), int((1.0 - v) * h)
        return self.execute(context)

    @guarded
    def execute(self, context):
        img = self._image(context)
        if img is None or not results.image_has_pass(img, "objectid"):
            raise ValueError(self.NO_PASS)
        path = bpy.path.abspath(img.filepath_from_user() if img.source == "SEQUENCE" else img.filepath)
        value = core.read_pixel(path, "objectid.id", self.x, self.y)
        if value < 0:
            raise ValueError(f"pixel ({self.x}, {self.y}) belongs to no object (object id {value:g})")
        tree = target_tree(context)
        node = nodes_build.add_group_node(tree, "object_key", location=_cursor(context), values={"ID": float(round(value))})
        node.label = f"DK Object Key {int(round(value))}"
        _link(tree, results.find_result_sockets(tree).get("objectid"), node.inputs["Object ID"])
        _select_only(tree, node)
        self.report({"INFO"}, f"depthkey: keyed object {int(round(value))} at pixel ({self.x}, {self.y})")
        return {"FINISHED"}


CLASSES = (
    DEPTHKEY_OT_process_plate,
    DEPTHKEY_OT_add_depth_key,
    DEPTHKEY_OT_add_depth_layers,
    DEPTHKEY_OT_pick_object_key,
)
