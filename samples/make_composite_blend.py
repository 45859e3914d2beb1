"""Build ``composite.blend``: a CG sphere composited between the sample plate's actor and its backdrop.

The sample plate (``samples/studio.1001.exr``) has the actor at 1.55-1.96 m and the backdrop at
3.0 m. This script makes a scene whose camera matches the plate's (35 mm lens, 36 mm sensor,
1.1 m high, looking along +Y; see ``studio.1001.camera.json``) with one CG object, an emissive
sphere (radius 0.2 m, centre 2.5 m away, so its surface lies at 2.3-2.5 m) that the actor's right
arm and shoulder overlap in the image. The compositor, built with the depthkey add-on's own
operators, does the rest:

* *Process Plate* writes the plate's result EXR (RGB, ``depth.Z`` in metres, ``key.A``) and adds its
  passes as Image nodes, scaled to the render size, plus a DK Depth Key on the actor (1.2-2.05 m);
* *Add Depth Layers* adds DK Depth Layers, comparing the plate depth with the sphere's Depth pass
  per pixel (Front = the plate is nearer than the CG), and DK Holdout Over, which puts the sphere
  over the plate held out by Front.

So the sphere shows over the backdrop and disappears behind the actor. The sphere is a pure
emitter of colour ``CG_COLOR`` on a transparent film, so its pixels have exactly that colour.

Usage::

    .venv/bin/python samples/make_composite_blend.py --out out/composite
    .venv/bin/python blender_addon/render.py --scene out/composite/composite.blend \\
        --plate samples/studio.####.exr --frames 1001 --out out/composite/render.####.exr

(or ``blender -b out/composite/composite.blend -P blender_addon/render.py -- --plate ...``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
if str(REPO) not in sys.path:  # run from a checkout
    sys.path.insert(0, str(REPO))

PLATE = HERE / "studio.1001.exr"
LENS_MM, SENSOR_WIDTH_MM = 35.0, 36.0
CAMERA_LOCATION = (0.0, 0.0, 1.1)
SIZE = (1920, 1080)
FX = LENS_MM / SENSOR_WIDTH_MM * SIZE[0]  # 1866.67 px
#: Sphere: image centre (pixels, +0.5 convention), centre depth and radius (metres).
SPHERE_PIXEL = (1150.0, 480.0)
SPHERE_DEPTH = 2.5
SPHERE_RADIUS = 0.2
CG_COLOR = (0.8, 0.1, 0.05)  # scene-linear emission


def sphere_location() -> tuple[float, float, float]:
    """World position of the sphere centre that projects to SPHERE_PIXEL at SPHERE_DEPTH (planar)."""
    u, v = SPHERE_PIXEL
    x = (u - SIZE[0] / 2) * SPHERE_DEPTH / FX
    z = CAMERA_LOCATION[2] + (SIZE[1] / 2 - v) * SPHERE_DEPTH / FX
    return (x, SPHERE_DEPTH, z)


def build(out_dir: Path, *, plate: Path = PLATE, samples: int = 16) -> Path:
    """Build and save ``out_dir/composite.blend`` (and the plate's result EXR next to it)."""
    import bpy

    import blender_addon
    from blender_addon import compat

    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0  # no composite.blend1 backups
    registered = hasattr(bpy.types, "DEPTHKEY_OT_process_plate")
    if not registered:
        blender_addon.register()
    try:
        scene = bpy.context.scene
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = samples
        scene.cycles.use_denoising = False
        scene.render.film_transparent = True
        scene.render.resolution_x, scene.render.resolution_y = SIZE
        scene.render.resolution_percentage = 100
        compat.standard_view(scene)
        scene.frame_start = scene.frame_end = scene.frame_current = 1001
        bpy.context.view_layer.use_pass_z = True

        cam_data = bpy.data.cameras.new("plate camera")
        cam_data.lens, cam_data.sensor_width, cam_data.sensor_fit = LENS_MM, SENSOR_WIDTH_MM, "HORIZONTAL"
        cam_data.clip_start, cam_data.clip_end = 0.05, 100.0
        cam = bpy.data.objects.new("plate camera", cam_data)
        cam.location = CAMERA_LOCATION
        cam.rotation_euler = (math.pi / 2, 0.0, 0.0)  # look along +Y, image up = +Z
        scene.collection.objects.link(cam)
        scene.camera = cam

        mesh = bpy.data.meshes.new("CG sphere")
        import bmesh

        bm = bmesh.new()
        bmesh.ops.create_uvsphere(bm, u_segments=64, v_segments=32, radius=SPHERE_RADIUS)
        bm.to_mesh(mesh)
        bm.free()
        for poly in mesh.polygons:
            poly.use_smooth = True
        mat = bpy.data.materials.new("CG emission")
        if mat.node_tree is None:  # Blender < 5.0
            mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        emit = nt.nodes.new("ShaderNodeEmission")
        emit.inputs["Color"].default_value = (*CG_COLOR, 1.0)
        emit.inputs["Strength"].default_value = 1.0
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        nt.links.new(emit.outputs[0], out.inputs["Surface"])
        mesh.materials.append(mat)
        sphere = bpy.data.objects.new("CG sphere", mesh)
        sphere.location = sphere_location()
        scene.collection.objects.link(sphere)
        world = bpy.data.worlds.new("black")
        if world.node_tree is None:  # Blender < 5.0
            world.use_nodes = True
        bg = world.node_tree.nodes.get("Background")
        if bg is not None:
            bg.inputs["Strength"].default_value = 0.0
        scene.world = world

        blend = out_dir / "composite.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend))  # so // paths resolve into out_dir
        r = bpy.ops.depthkey.process_plate(
            filepath=str(plate), output_dir="//", sequence=False, near=1.2, far=2.05, synchronous=True
        )
        if r != {"FINISHED"}:
            raise RuntimeError(f"Process Plate: {r}")
        bpy.ops.depthkey.add_depth_layers(insert_depth=SPHERE_DEPTH, use_cg_depth=True, add_over=True)
        tree = compat.compositor_tree(scene)
        over = tree.nodes.active
        rl = next(n for n in tree.nodes if n.bl_idname == compat.node_type("render_layers"))
        rl.location = (-900.0, -700.0)
        tree.links.new(over.outputs["Image"], compat.final_output_socket(tree))
        viewer = compat.new_node(tree, "viewer")
        viewer.location = (over.location.x + 250, over.location.y - 200)
        tree.links.new(over.outputs["Image"], viewer.inputs[0])
        for n in tree.nodes:
            if n.bl_idname == "NodeGroupOutput":
                n.location = (over.location.x + 250, over.location.y)
        for image in bpy.data.images:
            if image.filepath and not image.filepath.startswith("//"):
                image.filepath = bpy.path.relpath(image.filepath)
        compat.set_exr(scene.render.image_settings)
        scene.render.filepath = "//render.####.exr"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend))
        return blend
    finally:
        if not registered:
            blender_addon.unregister()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "composite", help="output folder (default out/composite)")
    parser.add_argument("--plate", type=Path, default=PLATE)
    parser.add_argument("--samples", type=int, default=16)
    args = parser.parse_args(argv)
    blend = build(args.out, plate=args.plate, samples=args.samples)
    print(f"wrote {blend}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
