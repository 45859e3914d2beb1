"""Screenshots of depthkey's node trees in Blender's compositor node editor (README images).

Run by a real Blender with a window (not the ``bpy`` module, which has no UI), e.g. under Xvfb;
``screenshot_nodes.sh`` next to this file shows the whole recipe. The script

1. registers the add-on from this checkout and builds the node groups of ``nodes/``;
2. builds the compositor of ``samples/make_composite_blend.py`` around an existing depthkey result
   EXR (``--result``, e.g. the ``studio.depthkey.1001.exr`` that script writes): the result's Image
   nodes and Scale nodes, *DK Depth Key* on the actor, *DK Depth Layers* and *DK Holdout Over*
   putting the Render Layers' CG between the actor and the backdrop, a Composite and a Viewer;
3. turns the biggest area of the window into a Compositor node editor, frames all nodes and saves
   two screenshots: the inside of the *DK Depth Key* group (``blender_node_tree.png``) and the
   composite tree using it (``blender_composite_tree.png``, with the depthkey sidebar tab);
4. quits (exit code 1 on any failure).

The processing itself (depthkey's core) is not needed: the result EXR is made beforehand by the
project's Python, so the Blender's own Python version does not matter. Made with Blender 4.3.2
(Debian 13) under Xvfb; the version differences go through ``compat`` as in the add-on.

Usage::

    blender --factory-startup --python blender_addon/tools/screenshot_nodes.py -- \\
        --result out/composite/studio.depthkey.1001.exr --out-dir docs/images
"""

from __future__ import annotations

import argparse
import array
import os
import subprocess
import sys
import traceback
from pathlib import Path

import bpy

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import blender_addon  # noqa: E402
from blender_addon import compat, nodes_build, results  # noqa: E402

GROUP_IMAGE = "blender_node_tree.png"
TREE_IMAGE = "blender_composite_tree.png"
#: Depth-key range on the sample plate's actor (metres) and the CG sphere's depth.
NEAR, FAR, CG_DEPTH = 1.2, 2.05, 2.5


def parse_args() -> argparse.Namespace:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    parser = argparse.ArgumentParser(prog="screenshot_nodes.py", description=__doc__.split("\n")[0])
    parser.add_argument("--result", type=Path, required=True, help="a depthkey result EXR (RGB, depth.Z, key.A)")
    parser.add_argument("--out-dir", type=Path, required=True, help="where the two PNGs go")
    parser.add_argument("--ui-scale", type=float, default=1.0, help="Blender's resolution scale (default 1)")
    parser.add_argument("--capture", choices=("auto", "blender", "x11"), default="auto",
                        help="how to grab the pixels (default auto: Blender's screenshot, X server's if black)")
    parser.add_argument("--redraws", type=int, default=3, help="timer ticks to wait before each screenshot, once framed")
    return parser.parse_args(argv)


# ------------------------------------------------------------------------------------------ scene


def build_scene(result: Path):
    """The compositor of samples/make_composite_blend.py, around an already processed result."""
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 1920, 1080
    scene.render.resolution_percentage = 100
    scene.frame_start = scene.frame_end = scene.frame_current = 1001
    compat.standard_view(scene)
    bpy.context.view_layer.use_pass_z = True
    tree = compat.compositor_tree(scene, create=True)
    compat.enable_compositing(scene)
    for node in list(tree.nodes):  # the default Render Layers -> Composite pair
        tree.nodes.remove(node)

    # What Process Plate adds once the core has run (operators.DEPTHKEY_OT_process_plate._add_to_tree).
    image = results.load_image(str(result))
    x, y = -900.0, 300.0
    sockets = results.add_result_nodes(tree, image, location=(x, y))
    key = nodes_build.add_group_node(
        tree, "depth_key", location=(x + 600, y + 250),
        values={"Near": NEAR, "Far": FAR, "Softness": 0.0, "Invert": 0.0},
    )
    tree.links.new(sockets["depth"], key.inputs["Depth"])

    # Add Depth Layers (the operator itself, as the sample does), at the node editor's cursor.
    with node_editor_context():
        r = bpy.ops.depthkey.add_depth_layers(insert_depth=CG_DEPTH, use_cg_depth=True, add_over=True)
    if r != {"FINISHED"}:
        raise RuntimeError(f"Add Depth Layers: {r}")
    over = tree.nodes.active
    layers = next(n for n in tree.nodes if getattr(n, "node_tree", None) is not None
                  and n.node_tree.get("depthkey_spec") == "depth_layers")
    rl = next(n for n in tree.nodes if n.bl_idname == compat.node_type("render_layers"))
    final = compat.final_output_socket(tree)
    tree.links.new(over.outputs["Image"], final)
    viewer = compat.new_node(tree, "viewer")
    tree.links.new(over.outputs["Image"], viewer.inputs[0])

    # A tidy layout for the picture (the add-on stacks the Scale nodes 120 units apart, which
    # overlaps them), and nodes wide enough to read the image and group names.
    images = [n for n in tree.nodes if n.get(results.ROLE) == "image"]
    scales = [n for n in tree.nodes if n.get(results.ROLE) in ("rgb",) + results.PASSES]
    for i, node in enumerate(images):
        node.location, node.width = (x, y - 330 * i), 260
    role = {n.get(results.ROLE): n for n in scales}
    rows = [role.pop("rgb"), rl, role.pop("depth"), *role.values()]
    for i, node in enumerate(rows):
        node.location = (x + 340, y - 230 * i)
    col = x + 340 + 320
    over.location = (col + 290, y)
    layers.location, key.location = (col, y - 250), (col, y - 520)
    final.node.location = (col + 560, y)
    viewer.location = (col + 560, y - 170)
    for node in (key, layers, over):
        node.width = 200
    for node in tree.nodes:
        node.select = False
    return tree, key


# ------------------------------------------------------------------------------------------ UI


def main_window():
    return bpy.context.window_manager.windows[0]


def node_area():
    """The biggest area of the main window (made a node editor by prepare_area)."""
    return max(main_window().screen.areas, key=lambda a: a.width * a.height)


def region_of(area, kind="WINDOW"):
    return next(r for r in area.regions if r.type == kind)


class node_editor_context:
    """``context.temp_override`` on the node editor's main region (for operators)."""

    def __init__(self):
        self.area = node_area()

    def __enter__(self):
        window = main_window()
        self._cm = bpy.context.temp_override(
            window=window, screen=window.screen, area=self.area, region=region_of(self.area),
            space_data=self.area.spaces.active, scene=window.scene,
        )
        return self._cm.__enter__()

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)


def prepare_area():
    """Make the biggest area a Compositor editor and close the others (header and sidebar kept).

    ``screen.area_close`` rather than ``screen.screen_full_area``: the latter crashes Blender 4.3
    when run from a timer.
    """
    area = node_area()
    area.type = "NODE_EDITOR"
    area.ui_type = compat.COMPOSITOR_TREE
    window = main_window()
    for other in list(window.screen.areas):
        if other != area:
            with bpy.context.temp_override(window=window, screen=window.screen, area=other):
                bpy.ops.screen.area_close()
    area = node_area()
    area.spaces.active.show_backdrop = False
    return area


def show_sidebar(area, tab: str | None):
    space = area.spaces.active
    space.show_region_ui = tab is not None
    if tab is not None:
        ui = region_of(area, "UI")
        if hasattr(ui, "active_panel_category"):
            try:
                ui.active_panel_category = tab
            except (AttributeError, TypeError):
                pass


def enter_group(area, tree, group_node):
    """Show the inside of ``group_node``, as Tab on the node does (with the breadcrumbs)."""
    space = area.spaces.active
    for node in tree.nodes:
        node.select = node is group_node
    tree.nodes.active = group_node
    try:
        with node_editor_context():
            bpy.ops.node.group_edit(exit=False)
    except RuntimeError as exc:  # poll failed: the editor has no tree yet
        print(f"screenshot_nodes: node.group_edit: {exc}")
    if space.edit_tree is not group_node.node_tree:  # fall back on the path API
        space.path.append(group_node.node_tree, node=group_node)
    for node in group_node.node_tree.nodes:
        node.select = False


def leave_group(area):
    space = area.spaces.active
    while len(space.path) > 1:
        space.path.pop()


def _node_box(tree):
    """The bounding box of ``tree``'s nodes in region pixels (x0, y0, x1, y1), or None."""
    nodes = [n for n in tree.nodes if n.bl_idname != "NodeFrame" or not n.parent]
    if not nodes:
        return None
    # Nodes are drawn at location * UI scale (``dimensions`` are already scaled): the view's units.
    scale = next((n.dimensions.x / n.width for n in nodes if n.dimensions.x and n.width), 1.0)
    xs, ys = [], []
    for n in nodes:
        x, y = n.location.x * scale, n.location.y * scale  # top-left corner
        w, h = n.dimensions.x or n.width * scale, n.dimensions.y or 100.0 * scale
        xs += [x, x + w]
        ys += [y, y - h]
    v2d = region_of(node_area()).view2d
    (x0, y0), (x1, y1) = (v2d.view_to_region(min(xs), min(ys), clip=False),
                          v2d.view_to_region(max(xs), max(ys), clip=False))
    return x0, y0, x1, y1


def frame_all(tree, *, margin: int = 24, top: int = 64) -> tuple | None:
    """Frame every node of ``tree`` so they fill the editor's main region.

    ``margin`` pixels are kept around the nodes and ``top`` pixels above them, clear of the
    breadcrumbs that the editor draws in its top-left corner. ``node.view_all`` leaves a wide
    margin, so the view is then zoomed in on a box around the nodes with ``view2d.zoom_border``.
    Node sizes are known once drawn: call this on a few redraws. Returns the nodes' box (region
    pixels) after the zoom.
    """
    with node_editor_context():
        bpy.ops.node.view_all()
    region = region_of(node_area())
    rw, rh = region.width, region.height
    box = _node_box(tree)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    f = min((rw - 2 * margin) / max(x1 - x0, 1), (rh - margin - top) / max(y1 - y0, 1))
    if f <= 1.0:  # view_all already shows them as large as they can be
        return box
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    tx, ty = rw / 2, (rh - top + margin) / 2  # where the nodes' centre should land
    bx, by = cx - (tx - rw / 2) / f, cy - (ty - rh / 2) / f  # the box (region's aspect) maps onto the region
    hw, hh = rw / (2 * f), rh / (2 * f)
    with node_editor_context():
        bpy.ops.view2d.zoom_border(xmin=round(bx - hw), xmax=round(bx + hw), ymin=round(by - hh),
                                   ymax=round(by + hh), wait_for_input=False, zoom_out=False)
    box = _node_box(tree)
    if os.environ.get("DK_DEBUG"):
        print(f"screenshot_nodes: nodes at {tuple(round(v) for v in box)} in a {rw} x {rh} region", flush=True)
    return box


def _is_black(path: Path) -> bool:
    image = bpy.data.images.load(str(path))
    try:
        buf = array.array("f", [0.0]) * (image.size[0] * image.size[1] * image.channels)
        image.pixels.foreach_get(buf)
        return max(buf[i] for i in range(0, len(buf), 4 * 97)) == 0.0  # R of every 97th pixel
    finally:
        bpy.data.images.remove(image)


def _x11_capture(path: Path, area, window) -> None:
    """The area's pixels from the X server (ImageMagick ``import``), window at the screen's origin."""
    top = window.height - (area.y + area.height)
    geometry = f"{area.width}x{area.height}+{area.x}+{top}"
    cmd = ["import", "-window", "root", "-crop", geometry, "+repage", str(path)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {proc.stderr.strip()}")


def _keep_top(path: Path, height: int) -> None:
    """Crop the PNG at ``path`` to its top ``height`` rows (Blender's pixel rows run bottom-up)."""
    image = bpy.data.images.load(str(path))
    try:
        w, h, c = image.size[0], image.size[1], image.channels
        if height >= h:
            return
        buf = array.array("f", [0.0]) * (w * h * c)
        image.pixels.foreach_get(buf)
        top = buf[(h - height) * w * c:]
        out = bpy.data.images.new("screenshot_nodes crop", w, height, alpha=c == 4)
        try:
            out.pixels.foreach_set(top if c == 4 else _rgba(top, c))
            out.filepath_raw, out.file_format = str(path), "PNG"
            out.save()
        finally:
            bpy.data.images.remove(out)
    finally:
        bpy.data.images.remove(image)


def _rgba(buf, channels: int):
    out = array.array("f", [1.0]) * (len(buf) // channels * 4)
    for k in range(min(channels, 3)):
        out[k::4] = buf[k::channels]
    return out


def screenshot(path: Path, capture: str, *, height: int | None = None) -> None:
    """Save the node editor area to ``path`` (only its top ``height`` rows when given).

    ``capture``: ``blender`` (``screen.screenshot_area``), ``x11`` (read back from the X server), or
    ``auto``: Blender's, and the X server's when Blender's comes out black, as it does with Mesa's
    llvmpipe under Xvfb (Blender reads the GL front buffer, which that setup leaves empty).
    """
    area = node_area()
    window = main_window()
    how = capture
    if capture in ("blender", "auto"):
        with bpy.context.temp_override(window=window, screen=window.screen, area=area, region=region_of(area)):
            bpy.ops.screen.screenshot_area(filepath=str(path), check_existing=False)
        if capture == "auto" and _is_black(path):
            how = "x11"
            _x11_capture(path, area, window)
    else:
        _x11_capture(path, area, window)
    if height is not None:
        _keep_top(path, height)
    print(f"screenshot_nodes: wrote {path} ({area.width} x {height or area.height} of the area, {how} capture)")


def raise_to_top(tree, *, top: int = 64, bottom: int = 32) -> int:
    """Pan the nodes up to ``top`` pixels under the region's top (clear of the breadcrumbs).

    Returns the height of the area that shows the header and the nodes, ``bottom`` pixels under them.
    """
    area = node_area()
    region = region_of(area)
    x0, y0, x1, y1 = _node_box(tree)
    dy = (region.height - top) - y1
    if dy > 0:
        with node_editor_context():
            bpy.ops.view2d.pan(deltax=0, deltay=-round(dy))
        _, y0, _, y1 = _node_box(tree)
    return int(area.height - max(0, y0 - bottom))


# ------------------------------------------------------------------------------------------ steps


def frame(tree, redraws: int):
    """Frame ``tree``'s nodes on ``redraws`` redraws (sizes settle once drawn)."""
    for _ in range(max(redraws, 2)):
        frame_all(tree)
        yield


def run(args):
    """A generator of steps, one per timer tick, so Blender redraws between them."""
    args.out_dir.mkdir(parents=True, exist_ok=True)
    blender_addon.register()
    try:
        area = prepare_area()
        yield
        tree, key = build_scene(args.result.resolve())
        nodes_build.ensure_all()
        print(f"screenshot_nodes: Blender {bpy.app.version_string}, {len(tree.nodes)} nodes in the compositor")
        yield  # the editor picks up the scene's tree on redraw
        yield
        print(f"screenshot_nodes: editor shows {area.spaces.active.edit_tree!r}")

        enter_group(area, tree, key)
        show_sidebar(area, None)
        yield from frame(key.node_tree, args.redraws)
        height = raise_to_top(key.node_tree)  # the group is wide and flat: no empty band above it
        yield
        yield
        screenshot(args.out_dir / GROUP_IMAGE, args.capture, height=height)
        yield

        leave_group(area)
        show_sidebar(area, "depthkey")
        tree.nodes.active = key
        key.select = True
        yield from frame(tree, args.redraws)
        yield
        screenshot(args.out_dir / TREE_IMAGE, args.capture)
        yield
    finally:
        blender_addon.unregister()


def main() -> None:
    args = parse_args()
    view = bpy.context.preferences.view
    view.show_splash = False  # read after --python scripts, before the splash would open
    view.smooth_view = 0  # view_all jumps instead of animating
    view.ui_scale = args.ui_scale
    steps = run(args)

    def tick():
        try:
            next(steps)
        except StopIteration:
            bpy.ops.wm.quit_blender()
            return None
        except Exception:
            traceback.print_exc()
            sys.stderr.flush()
            os._exit(1)
        return 0.25

    bpy.app.timers.register(tick, first_interval=0.5)


if __name__ == "__main__":
    main()
