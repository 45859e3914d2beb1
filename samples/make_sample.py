"""Render the depthkey sample plate ``studio.1001.exr`` with Blender (``bpy``) and the ToF simulator.

The scene is a small virtual studio (metres, Blender Z up, camera looking along +Y):

* a textured backdrop, a fronto-parallel plane 3.0 m in front of the camera that fills the frame;
* a slanted floor ramp receding from the camera, visible in the lower part of the frame;
* an actor at 1.5 - 2.0 m: torso, neck, head and hair cap from simple meshes, an arm raised with
  a hand whose fingers are thin cylinders (about 5 mm across: ~6 RGB pixels, half a ToF pixel),
  and a few hair strands (1 mm across: about one RGB pixel);
* a prop (a box on a stand) at a middle depth, about 2.3 m.

The backdrop's procedural texture reuses the actor's colours (skin, shirt, hair) in places, so
colour alone cannot separate the actor from the backdrop everywhere.

Two Cycles renders are made on the CPU:

1. the *beauty* render: Combined pass, ``--samples`` samples with OpenImageDenoise, Blackman-Harris
   pixel filter (1.5 px), ``Standard`` view transform so the pass is scene-linear Rec.709;
2. the *data* render: 1 sample with a (near) zero-width pixel filter, so that the Depth (Z) and
   Object Index passes are point samples at the pixel centres (Cycles writes both passes from the
   first sample only; with the default filter that sample is jittered across 1.5 px, which makes
   thin strands dotted and the masks ragged).

Cycles' Depth pass is *planar* Z (distance along the camera axis, not along the ray). The script
checks this on every run: the backdrop is fronto-parallel at 3.0 m, so its Z must be 3.0 m in
every pixel, whereas the ray distance would grow to 3.0 / cos(31 deg) = 3.5 m in the corners.

The ground truth (planar depth in metres, per-object masks) and the RGB go through
``depthkey.sim.simulate_tof`` (a 160x90 ToF capture, seeded) and ``depthkey.sim.write_sim_plate``.

Usage::

    .venv/bin/python samples/make_sample.py                 # full 1920x1080 sample into samples/
    .venv/bin/python samples/make_sample.py --scale 25 --out /tmp/s   # quick 480x270 look

Blender is used only here: the depthkey package itself never imports ``bpy``. All seeds are
fixed (Cycles seed, strand shapes, ToF noise). A rebuild reproduces the depth and the masks
bit for bit; Cycles' multi-threaded CPU render varies by ~1e-4 (scene-linear) between runs, and
the ToF capture, whose albedo proxy is the RGB, by as little.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
if str(REPO) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO))

#: Bumped whenever the scene changes, so a cached render is not reused for another scene.
SCENE_VERSION = 7

FULL_SIZE = (1920, 1080)  # (W, H) at 100 %
TOF_PIXEL = 12  # RGB pixels per ToF pixel (1920 / 160)
FRAME = 1001
CYCLES_SEED = 1001
TOF_SEED = 1001

# camera: 35 mm lens on a 36 mm wide sensor (horizontal fit), 1.1 m above the studio floor origin,
# looking along +Y, no tilt and no lens shift (so cx, cy are the image centre).
LENS_MM = 35.0
SENSOR_WIDTH_MM = 36.0
CAMERA_LOCATION = (0.0, 0.0, 1.1)
BACKDROP_Y = 3.0

#: Object index (pass index) of each mask; every mesh/curve object gets one of these.
OBJECT_INDEX = {"actor": 1, "prop": 2, "backdrop": 3, "floor": 4}

# colours (scene-linear Rec.709) shared by the actor and the backdrop texture
SKIN = (0.50, 0.29, 0.20)
SHIRT = (0.06, 0.17, 0.26)
HAIR = (0.11, 0.055, 0.03)
GREY = (0.30, 0.30, 0.29)


# ---------------------------------------------------------------------------------------------
# scene construction (bpy)
# ---------------------------------------------------------------------------------------------
def _mesh_object(bpy, bm, name, material, index, *, smooth=True):
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    if smooth:
        mesh.shade_smooth()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    obj.pass_index = index
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _ellipsoid(bpy, bmesh, name, centre, radii, material, index, *, segments=48):
    from mathutils import Matrix

    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=segments, v_segments=segments // 2, radius=1.0)
    scale = Matrix.Diagonal((*radii, 1.0))
    bmesh.ops.transform(bm, matrix=Matrix.Translation(centre) @ scale, verts=bm.verts)
    return _mesh_object(bpy, bm, name, material, index)


def _capsule(bpy, bmesh, name, start, end, radius, material, index, *, radius_end=None, segments=24):
    """A cylinder from ``start`` to ``end`` with spheres on both ends (one mesh)."""
    from mathutils import Matrix, Vector

    start, end = Vector(start), Vector(end)
    r1 = radius
    r2 = radius if radius_end is None else radius_end
    axis = end - start
    bm = bmesh.new()
    bmesh.ops.create_cone(
        bm, cap_ends=True, segments=segments, radius1=r1, radius2=r2, depth=axis.length
    )
    rot = Vector((0.0, 0.0, 1.0)).rotation_difference(axis.normalized()).to_matrix().to_4x4()
    bmesh.ops.transform(bm, matrix=Matrix.Translation((start + end) / 2) @ rot, verts=bm.verts)
    for centre, r in ((start, r1), (end, r2)):
        ret = bmesh.ops.create_uvsphere(bm, u_segments=segments, v_segments=segments // 2, radius=r)
        bmesh.ops.translate(bm, vec=centre, verts=ret["verts"])
    return _mesh_object(bpy, bm, name, material, index)


def _box(bpy, bmesh, name, centre, size, rotation_deg, material, index):
    from mathutils import Euler, Matrix

    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    rot = Euler([math.radians(a) for a in rotation_deg]).to_matrix().to_4x4()
    m = Matrix.Translation(centre) @ rot @ Matrix.Diagonal((*size, 1.0))
    bmesh.ops.transform(bm, matrix=m, verts=bm.verts)
    return _mesh_object(bpy, bm, name, material, index, smooth=False)


def _quad(bpy, bmesh, name, corners, material, index, *, cuts=0):
    bm = bmesh.new()
    verts = [bm.verts.new(c) for c in corners]
    bm.faces.new(verts)
    if cuts:
        bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=cuts, use_grid_fill=True)
    return _mesh_object(bpy, bm, name, material, index, smooth=False)


def _strand(bpy, name, points, radius, material, index):
    """A hair strand: a 3D Bezier curve with a round bevel (rendered as a thin tube)."""
    curve = bpy.data.curves.new(name, type="CURVE")
    curve.dimensions = "3D"
    curve.bevel_mode = "ROUND"
    curve.bevel_depth = radius
    curve.bevel_resolution = 2
    curve.resolution_u = 12
    curve.use_fill_caps = True
    spline = curve.splines.new("BEZIER")
    spline.bezier_points.add(len(points) - 1)
    for bp, co in zip(spline.bezier_points, points):
        bp.co = co
        bp.handle_left_type = "AUTO"
        bp.handle_right_type = "AUTO"
    curve.materials.append(material)
    obj = bpy.data.objects.new(name, curve)
    obj.pass_index = index
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _socket(sockets, name, kind=None):
    for s in sockets:
        if s.name == name and (kind is None or s.type == kind):
            return s
    raise KeyError(f"no socket {name!r} ({kind})")


def _principled(bpy, name, *, roughness=0.5, specular=0.5):
    mat = bpy.data.materials.new(name)  # Blender 5.0: new materials always have a node tree
    nodes = mat.node_tree.nodes
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Specular IOR Level"].default_value = specular
    return mat, bsdf


def _flat_material(bpy, name, colour, *, roughness=0.5, specular=0.5):
    mat, bsdf = _principled(bpy, name, roughness=roughness, specular=specular)
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    return mat


def _ramp(nodes, stops):
    ramp = nodes.new("ShaderNodeValToRGB")
    elems = ramp.color_ramp.elements
    while len(elems) < len(stops):
        elems.new(0.5)
    for elem, (pos, colour) in zip(elems, stops):
        elem.position = pos
        elem.color = (*colour, 1.0)
    return ramp


def _mix_colour(nodes, links, fac_out, a_out, b_out):
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MIX"
    links.new(fac_out, _socket(mix.inputs, "Factor", "VALUE"))
    links.new(a_out, _socket(mix.inputs, "A", "RGBA"))
    links.new(b_out, _socket(mix.inputs, "B", "RGBA"))
    return _socket(mix.outputs, "Result", "RGBA")


def _backdrop_material(bpy):
    """Noise + Voronoi + wave mix; its palette contains the actor's skin, shirt and hair colours."""
    mat, bsdf = _principled(bpy, "backdrop", roughness=0.8, specular=0.3)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    coord = nodes.new("ShaderNodeTexCoord")
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 1.6
    noise.inputs["Detail"].default_value = 6.0
    noise.inputs["Roughness"].default_value = 0.55
    links.new(coord.outputs["Object"], noise.inputs["Vector"])
    ramp = _ramp(
        nodes,
        [(0.30, GREY), (0.42, SHIRT), (0.50, (0.20, 0.21, 0.22)), (0.58, SKIN), (0.68, HAIR), (0.80, (0.42, 0.40, 0.36))],
    )
    links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    vor = nodes.new("ShaderNodeTexVoronoi")
    vor.inputs["Scale"].default_value = 5.0
    vor.inputs["Randomness"].default_value = 0.9
    links.new(coord.outputs["Object"], vor.inputs["Vector"])
    vramp = _ramp(nodes, [(0.0, SKIN), (0.35, (0.36, 0.25, 0.19)), (0.7, SHIRT), (1.0, HAIR)])
    links.new(vor.outputs["Distance"], vramp.inputs["Fac"])
    wave = nodes.new("ShaderNodeTexWave")
    wave.inputs["Scale"].default_value = 1.3
    wave.inputs["Distortion"].default_value = 4.0
    wave.inputs["Detail"].default_value = 3.0
    links.new(coord.outputs["Object"], wave.inputs["Vector"])
    wmask = _ramp(nodes, [(0.55, (0.0, 0.0, 0.0)), (0.75, (1.0, 1.0, 1.0))])
    links.new(wave.outputs["Fac"], wmask.inputs["Fac"])
    colour = _mix_colour(nodes, links, wmask.outputs["Color"], ramp.outputs["Color"], vramp.outputs["Color"])
    fine = nodes.new("ShaderNodeTexNoise")  # fine grain so every region has some texture
    fine.inputs["Scale"].default_value = 40.0
    fine.inputs["Detail"].default_value = 2.0
    links.new(coord.outputs["Object"], fine.inputs["Vector"])
    grain = nodes.new("ShaderNodeMix")
    grain.data_type = "RGBA"
    grain.blend_type = "MULTIPLY"
    _socket(grain.inputs, "Factor", "VALUE").default_value = 0.35
    links.new(colour, _socket(grain.inputs, "A", "RGBA"))
    links.new(fine.outputs["Color"], _socket(grain.inputs, "B", "RGBA"))
    links.new(_socket(grain.outputs, "Result", "RGBA"), bsdf.inputs["Base Color"])
    return mat


def _floor_material(bpy):
    """Planks: a wave texture along the ramp with noise, in greys and browns."""
    mat, bsdf = _principled(bpy, "floor", roughness=0.45, specular=0.4)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    coord = nodes.new("ShaderNodeTexCoord")
    wave = nodes.new("ShaderNodeTexWave")
    wave.wave_type = "BANDS"
    wave.bands_direction = "X"
    wave.inputs["Scale"].default_value = 3.0
    wave.inputs["Distortion"].default_value = 2.0
    wave.inputs["Detail"].default_value = 4.0
    links.new(coord.outputs["Object"], wave.inputs["Vector"])
    ramp = _ramp(nodes, [(0.2, (0.16, 0.10, 0.06)), (0.6, (0.32, 0.21, 0.12)), (0.9, (0.22, 0.20, 0.18))])
    links.new(wave.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def _checker_material(bpy, name, c1, c2, scale):
    mat, bsdf = _principled(bpy, name, roughness=0.35, specular=0.5)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    coord = nodes.new("ShaderNodeTexCoord")
    checker = nodes.new("ShaderNodeTexChecker")
    checker.inputs["Scale"].default_value = scale
    checker.inputs["Color1"].default_value = (*c1, 1.0)
    checker.inputs["Color2"].default_value = (*c2, 1.0)
    links.new(coord.outputs["Object"], checker.inputs["Vector"])
    links.new(checker.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def _shirt_material(bpy):
    mat, bsdf = _principled(bpy, "shirt", roughness=0.7, specular=0.3)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 25.0
    noise.inputs["Detail"].default_value = 3.0
    ramp = _ramp(nodes, [(0.35, tuple(0.7 * c for c in SHIRT)), (0.65, tuple(1.3 * c for c in SHIRT))])
    links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def build_scene(bpy, *, width, height, samples, denoise):
    """Reset Blender and build the studio; returns the scene."""
    import bmesh
    from mathutils import Vector

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = "studio"
    rng = np.random.default_rng(7)  # strand shapes

    # ---- render settings
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.threads_mode = "FIXED"
    r.threads = 2
    r.use_persistent_data = False
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.seed = CYCLES_SEED
    c.use_animated_seed = False
    c.use_adaptive_sampling = False  # fixed work per pixel: same noise on every machine
    c.max_bounces = 3
    c.diffuse_bounces = 1
    c.glossy_bounces = 1
    c.transmission_bounces = 0
    c.volume_bounces = 0
    c.transparent_max_bounces = 2
    c.caustics_reflective = False
    c.caustics_refractive = False
    c.sample_clamp_indirect = 5.0
    c.pixel_filter_type = "BLACKMAN_HARRIS"
    c.filter_width = 1.5
    c.use_denoising = bool(denoise)
    if denoise:
        c.denoiser = "OPENIMAGEDENOISE"
        c.denoising_input_passes = "RGB_ALBEDO_NORMAL"
        c.denoising_prefilter = "ACCURATE"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    vl = scene.view_layers[0]
    vl.name = "ViewLayer"
    vl.use_pass_combined = True
    vl.use_pass_z = True
    vl.use_pass_object_index = True
    ims = r.image_settings
    ims.media_type = "MULTI_LAYER_IMAGE"
    ims.file_format = "OPEN_EXR_MULTILAYER"
    ims.color_depth = "32"
    ims.exr_codec = "ZIP"

    # ---- world: a dim, slightly blue studio
    world = bpy.data.worlds.new("studio")
    bg = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (0.020, 0.022, 0.028, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    scene.world = world

    # ---- camera
    cam_data = bpy.data.cameras.new("camera")
    cam_data.type = "PERSP"
    cam_data.lens = LENS_MM
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = SENSOR_WIDTH_MM
    cam_data.shift_x = cam_data.shift_y = 0.0
    cam_data.clip_start = 0.05
    cam_data.clip_end = 100.0
    cam = bpy.data.objects.new("camera", cam_data)
    cam.location = CAMERA_LOCATION
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)  # local -Z -> +Y, local +Y -> +Z
    scene.collection.objects.link(cam)
    scene.camera = cam

    # ---- lights
    def area_light(name, location, target, energy, size, colour, spread=180.0):
        data = bpy.data.lights.new(name, type="AREA")
        data.energy = energy
        data.size = size
        data.color = colour
        data.spread = math.radians(spread)
        obj = bpy.data.objects.new(name, data)
        obj.location = location
        direction = Vector(target) - Vector(location)
        obj.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
        scene.collection.objects.link(obj)
        return obj

    area_light("key", (1.6, 0.4, 2.4), (0.0, 1.9, 1.1), 80.0, 1.0, (1.0, 0.95, 0.88))
    area_light("fill", (-2.2, 0.6, 1.4), (-0.2, 2.2, 1.0), 35.0, 2.0, (0.85, 0.9, 1.0))
    area_light("rim", (0.3, 2.55, 2.5), (-0.05, 1.92, 1.4), 25.0, 0.4, (1.0, 0.97, 0.92), spread=40.0)

    # ---- materials
    m_backdrop = _backdrop_material(bpy)
    m_floor = _floor_material(bpy)
    m_skin = _flat_material(bpy, "skin", SKIN, roughness=0.45, specular=0.4)
    m_shirt = _shirt_material(bpy)
    m_hair = _flat_material(bpy, "hair", HAIR, roughness=0.55, specular=0.35)
    m_prop = _checker_material(bpy, "prop", (0.55, 0.12, 0.04), (0.60, 0.45, 0.30), 6.0)
    m_stand = _flat_material(bpy, "stand", (0.05, 0.05, 0.05), roughness=0.3)

    a, p = OBJECT_INDEX["actor"], OBJECT_INDEX["prop"]

    # ---- backdrop: fronto-parallel at y = BACKDROP_Y, larger than the frame
    _quad(bpy, bmesh, "backdrop",
          [(-2.4, BACKDROP_Y, -0.6), (2.4, BACKDROP_Y, -0.6), (2.4, BACKDROP_Y, 2.9), (-2.4, BACKDROP_Y, 2.9)],
          m_backdrop, OBJECT_INDEX["backdrop"])

    # ---- floor ramp: z = 0.55 m at the backdrop, falling 15 deg towards the camera
    slope = math.tan(math.radians(15.0))

    def floor_z(y):
        return 0.55 - slope * (BACKDROP_Y - y)

    _quad(bpy, bmesh, "floor",
          [(-2.6, 1.0, floor_z(1.0)), (2.6, 1.0, floor_z(1.0)), (2.6, 3.3, floor_z(3.3)), (-2.6, 3.3, floor_z(3.3))],
          m_floor, OBJECT_INDEX["floor"])

    # ---- actor (index 1) at 1.5 - 2.0 m
    bx, by = -0.05, 1.95
    _ellipsoid(bpy, bmesh, "torso", (bx, by, 0.86), (0.20, 0.12, 0.50), m_shirt, a)  # cut by the frame bottom
    _ellipsoid(bpy, bmesh, "shoulders", (bx, by, 1.18), (0.23, 0.11, 0.08), m_shirt, a)
    _capsule(bpy, bmesh, "neck", (bx, by - 0.01, 1.20), (bx, by - 0.01, 1.33), 0.048, m_skin, a)
    _ellipsoid(bpy, bmesh, "head", (bx, by - 0.03, 1.43), (0.092, 0.105, 0.118), m_skin, a)
    _ellipsoid(bpy, bmesh, "hair_cap", (bx, by - 0.005, 1.47), (0.099, 0.108, 0.10), m_hair, a)
    # raised left arm (screen right): shoulder -> elbow -> wrist, hand in front at ~1.55 m
    shoulder = Vector((0.15, 1.95, 1.20))
    elbow = Vector((0.38, 1.84, 0.99))
    wrist = Vector((0.52, 1.60, 1.22))
    _capsule(bpy, bmesh, "upper_arm", shoulder, elbow, 0.047, m_shirt, a, radius_end=0.040)
    _capsule(bpy, bmesh, "forearm", elbow, wrist, 0.038, m_skin, a, radius_end=0.024)
    palm = wrist + Vector((0.008, -0.02, 0.045))
    _ellipsoid(bpy, bmesh, "palm", palm, (0.032, 0.011, 0.040), m_skin, a, segments=32)
    # four fingers fanned upwards, curling slightly towards the camera; thin (r = 2.5 mm)
    finger_r = 0.0025
    for k, (dx, angle, length) in enumerate(
        [(-0.020, -24.0, 0.060), (-0.007, -8.0, 0.070), (0.007, 8.0, 0.068), (0.020, 24.0, 0.055)]
    ):
        base = palm + Vector((dx, 0.0, 0.030))
        t = math.radians(angle)
        d1 = Vector((math.sin(t), -0.10, math.cos(t))).normalized()
        d2 = Vector((math.sin(t * 1.15), -0.45, math.cos(t * 1.15))).normalized()
        mid = base + d1 * (0.55 * length)
        tip = mid + d2 * (0.45 * length)
        _capsule(bpy, bmesh, f"finger{k}_a", base, mid, finger_r * 1.08, m_skin, a, radius_end=finger_r, segments=16)
        _capsule(bpy, bmesh, f"finger{k}_b", mid, tip, finger_r, m_skin, a, radius_end=finger_r * 0.85, segments=16)
    thumb_base = palm + Vector((-0.026, -0.004, -0.008))
    thumb_mid = thumb_base + Vector((-0.030, -0.010, 0.018))
    thumb_tip = thumb_mid + Vector((-0.020, -0.018, 0.022))
    _capsule(bpy, bmesh, "thumb_a", thumb_base, thumb_mid, 0.0034, m_skin, a, radius_end=0.0030, segments=16)
    _capsule(bpy, bmesh, "thumb_b", thumb_mid, thumb_tip, 0.0030, m_skin, a, radius_end=0.0026, segments=16)
    # hair strands: flyaways from the left of the head (screen left), against the backdrop
    strand_r = 0.0005  # 1 mm across: ~1 RGB pixel at 1.9 m
    for k in range(9):
        phi = math.radians(110 + 14 * k + rng.uniform(-4, 4))  # around the head in the XZ plane
        root = Vector((bx + 0.095 * math.cos(phi), by - 0.02 + rng.uniform(-0.03, 0.03), 1.46 + 0.10 * math.sin(phi)))
        out = Vector((math.cos(phi), rng.uniform(-0.3, 0.1), math.sin(phi) * 0.6)).normalized()
        length = rng.uniform(0.14, 0.26)
        pts = []
        for s in np.linspace(0.0, 1.0, 6):
            sag = Vector((0.0, 0.0, -0.35 * length * s * s))  # droop under gravity
            wiggle = Vector((0.0, 0.0, 0.012 * math.sin(7.0 * s + k)))
            pts.append(root + out * (length * s) + sag + wiggle)
        _strand(bpy, f"strand{k}", pts, strand_r, m_hair, a)

    # ---- prop (index 2): a box on a thin stand at ~2.3 m, screen left
    box_c = Vector((-0.66, 2.30, 0.82))
    _box(bpy, bmesh, "prop_box", box_c, (0.26, 0.26, 0.26), (8.0, 0.0, 35.0), m_prop, p)
    _capsule(bpy, bmesh, "prop_stand", (box_c.x, box_c.y, floor_z(box_c.y) - 0.05), box_c, 0.015, m_stand, p)

    return scene


# ---------------------------------------------------------------------------------------------
# rendering and reading back
# ---------------------------------------------------------------------------------------------
def read_multilayer_exr(path):
    """Read a Blender multi-part EXR into ``{pass name: (H, W) or (H, W, C) float32}``."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise RuntimeError(f"{path}: cannot open ({oiio.geterror()})")
    out = {}
    try:
        sub = 0
        while inp.seek_subimage(sub, 0):
            spec = inp.spec()
            pixels = inp.read_image(sub, 0, 0, spec.nchannels, "float")
            pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
            for c, name in enumerate(spec.channelnames):
                layer, _, chan = name.rpartition(".")
                out.setdefault(layer, {})[chan] = pixels[:, :, c]
            sub += 1
    finally:
        inp.close()
    passes = {}
    for layer, chans in out.items():
        key = layer.split(".", 1)[1] if "." in layer else layer  # strip "ViewLayer."
        if set(chans) >= {"R", "G", "B"}:
            passes[key] = np.stack([chans["R"], chans["G"], chans["B"]], axis=-1)
        elif len(chans) == 1:
            passes[key] = next(iter(chans.values()))
        else:
            passes[key] = np.stack([chans[k] for k in sorted(chans)], axis=-1)
    return passes


def render(bpy, scene, path):
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    if not Path(path).is_file():
        raise RuntimeError(f"Blender did not write {path}")
    return read_multilayer_exr(path)


def render_raw(*, width, height, samples, denoise):
    """Both Cycles renders; returns ``rgb (H, W, 3)``, ``depth (H, W)``, ``index (H, W) int32``."""
    import bpy

    timings = {}
    with tempfile.TemporaryDirectory(prefix="depthkey_sample_") as tmp:
        scene = build_scene(bpy, width=width, height=height, samples=samples, denoise=denoise)
        t0 = time.perf_counter()
        beauty = render(bpy, scene, Path(tmp) / "beauty.exr")
        timings["beauty_s"] = time.perf_counter() - t0
        # data render: one centred sample per pixel (see the module docstring)
        c = scene.cycles
        c.samples = 1
        c.use_denoising = False
        c.filter_width = 0.01
        c.max_bounces = 0
        t0 = time.perf_counter()
        data = render(bpy, scene, Path(tmp) / "data.exr")
        timings["data_s"] = time.perf_counter() - t0
    rgb = np.ascontiguousarray(beauty["Combined"][..., :3], dtype=np.float32)
    depth = np.ascontiguousarray(data["Depth"], dtype=np.float32)
    index_f = data["Object Index"]
    index = np.rint(index_f).astype(np.int32)
    frac = float(np.abs(index_f - index).max())
    return {"rgb": rgb, "depth": depth, "index": index, "index_max_frac": frac, **timings}


def raw_cached(cache, **kwargs):
    """``render_raw`` with an optional .npz cache (keyed by the render parameters)."""
    key = "v{SCENE_VERSION}_{width}x{height}_s{samples}_d{denoise:d}".format(SCENE_VERSION=SCENE_VERSION, **kwargs)
    if cache:
        path = Path(cache) / f"studio_raw_{key}.npz"
        if path.is_file():
            with np.load(path) as z:
                print(f"using cached render {path}")
                return {k: (z[k] if z[k].ndim else z[k].item()) for k in z.files}
    raw = render_raw(**kwargs)
    if cache:
        Path(cache).mkdir(parents=True, exist_ok=True)
        np.savez(path, **raw)
        print(f"cached the raw render in {path}")
    return raw


# ---------------------------------------------------------------------------------------------
# ground truth, checks, simulator, preview
# ---------------------------------------------------------------------------------------------
def intrinsics(width, height):
    """3x3 RGB intrinsics in pixels, depthkey convention (pixel centres at +0.5)."""
    fx = LENS_MM / SENSOR_WIDTH_MM * width
    return np.array([[fx, 0.0, width / 2.0], [0.0, fx, height / 2.0], [0.0, 0.0, 1.0]])


def masks_from_index(index):
    return {name: (index == idx).astype(np.float32) for name, idx in OBJECT_INDEX.items()}


def check_ground_truth(depth, index, k):
    """Raise if the render is not what the sample promises; returns the planar-Z check numbers."""
    if not np.all(np.isfinite(depth)):
        raise RuntimeError(f"{int((~np.isfinite(depth)).sum())} pixels see no surface (depth not finite)")
    known = np.isin(index, list(OBJECT_INDEX.values()))
    if not known.all():
        raise RuntimeError(f"{int((~known).sum())} pixels have an unknown object index {np.unique(index[~known])}")
    # planar Z: the fronto-parallel backdrop must read BACKDROP_Y - camera y in every pixel
    h, w = depth.shape
    back = index == OBJECT_INDEX["backdrop"]
    z = depth[back]
    expected = BACKDROP_Y - CAMERA_LOCATION[1]
    yy, xx = np.nonzero(back)
    ray = np.hypot(np.hypot((xx + 0.5 - k[0, 2]) / k[0, 0], (yy + 0.5 - k[1, 2]) / k[1, 1]), 1.0)
    err_planar = float(np.abs(z - expected).max())
    err_radial = float(np.abs(z - expected * ray).max())
    if err_planar > 1e-3:
        raise RuntimeError(
            f"Depth pass is not planar Z: backdrop reads {z.min():.4f}..{z.max():.4f} m, expected {expected} m "
            f"(max error {err_planar:.4f} m; as ray distance the error would be {err_radial:.4f} m)"
        )
    return {"backdrop_planar_err_m": err_planar, "backdrop_radial_err_m": err_radial}


def _srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _depth_colour(depth, near, far):
    import cv2

    t = (np.clip((depth - near) / (far - near), 0.0, 1.0) * 255.0)
    t = np.nan_to_num(t, nan=0.0).astype(np.uint8)
    rgb = cv2.applyColorMap(255 - t, cv2.COLORMAP_TURBO)[..., ::-1].astype(np.float32) / 255.0
    rgb[~np.isfinite(depth)] = 0.0
    return rgb


#: 3D points (metres) the preview's 1:1 crops are centred on: the hand and the hair strands.
PREVIEW_CROPS = {"hand": (0.52, 1.57, 1.29), "strands": (-0.25, 1.93, 1.43)}


def project(k, point):
    """Pixel coordinates (x, y) (centres at +0.5) of a world point seen by the studio camera."""
    x, y, z = (point[0] - CAMERA_LOCATION[0], point[1] - CAMERA_LOCATION[1], point[2] - CAMERA_LOCATION[2])
    # camera axis +Y, image x along +X, image y along -Z
    return k[0, 0] * x / y + k[0, 2], k[1, 1] * (-z) / y + k[1, 2]


def write_preview(path, rgb, tof_depth, depth_gt, k, *, width=960):
    """A PNG contact sheet, ``width`` pixels wide (display sRGB, depth in a turbo ramp, near = red).

    Row 1: the RGB, downscaled. Row 2: the ToF depth (nearest-neighbour upscale) and the
    ground-truth depth, side by side, on one depth scale. Row 3: 1:1 crops of the RGB around the
    hand (fingers) and the hair strands.
    """
    import cv2

    h, w = depth_gt.shape
    half = width // 2
    top_h, half_h = round(width * h / w), round(half * h / w)
    top = cv2.resize(_srgb(rgb), (width, top_h), interpolation=cv2.INTER_AREA)
    near, far = float(np.nanmin(depth_gt)), float(np.nanmax(depth_gt))
    tof = cv2.resize(_depth_colour(tof_depth, near, far), (half, half_h), interpolation=cv2.INTER_NEAREST)
    gt = cv2.resize(_depth_colour(depth_gt, near, far), (half, half_h), interpolation=cv2.INTER_AREA)
    crops = []
    for point in PREVIEW_CROPS.values():
        cx, cy = project(k, point)
        cw, ch = min(half, w), min(half_h, h)
        x0 = int(np.clip(round(cx - cw / 2), 0, w - cw))
        y0 = int(np.clip(round(cy - ch / 2), 0, h - ch))
        crop = _srgb(rgb[y0:y0 + ch, x0:x0 + cw])
        crops.append(cv2.resize(crop, (half, half_h), interpolation=cv2.INTER_NEAREST))
    gap = 4
    canvas = np.ones((top_h + 2 * (gap + half_h), width, 3), np.float32)
    canvas[:top_h] = top
    r2, r3 = top_h + gap, top_h + 2 * gap + half_h
    canvas[r2:r2 + half_h, :half], canvas[r2:r2 + half_h, width - half:] = tof, gt
    canvas[r3:r3 + half_h, :half], canvas[r3:r3 + half_h, width - half:] = crops
    img = np.rint(canvas * 255.0).astype(np.uint8)
    cv2.imwrite(str(path), img[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def write_camera_json(path, k, *, width, height, samples, denoise):
    """The render camera and scene facts that the plate itself does not carry (human-readable JSON).

    The plate's calibration is ``coaxial`` (ToF and RGB share the lens), which needs no
    matrices; the RGB intrinsics are recorded here for back-projection in benchmarks.
    """
    import json

    info = {
        "scene": "studio",
        "sceneVersion": SCENE_VERSION,
        "frame": FRAME,
        "rgbSize": [width, height],
        "rgbIntrinsics": np.asarray(k).tolist(),
        "intrinsicsConvention": "pixels, pixel centres at +0.5; fx = lens / sensorWidth * W, cx = W/2, cy = H/2",
        "lensMm": LENS_MM,
        "sensorWidthMm": SENSOR_WIDTH_MM,
        "sensorFit": "HORIZONTAL",
        "cameraLocationM": list(CAMERA_LOCATION),
        "cameraLooksAlong": "+Y (Blender world, Z up); image x = +X, image y = -Z",
        "depth": "planar Z along the camera axis, metres (Cycles Depth pass, checked on the 3.0 m backdrop)",
        "objectIndex": OBJECT_INDEX,
        "cycles": {"samples": samples, "denoiser": "OPENIMAGEDENOISE" if denoise else None, "seed": CYCLES_SEED,
                   "pixelFilter": "BLACKMAN_HARRIS 1.5 px (beauty); 0.01 px, 1 sample (depth / index)",
                   "blender": _blender_version()},
        "tofSeed": TOF_SEED,
    }
    Path(path).write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")


def _blender_version():
    try:
        import bpy

        return bpy.app.version_string
    except ImportError:  # pragma: no cover
        return None


def main(argv=None):
    ap = argparse.ArgumentParser(
        description="Render the depthkey studio sample (Blender Cycles via bpy) and simulate its ToF capture.",
    )
    ap.add_argument("--out", default=str(HERE), help="output folder (default: %(default)s)")
    ap.add_argument("--scale", type=int, default=100,
                    help="resolution percentage of 1920x1080 (default 100; e.g. 25 for a quick look)")
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples of the beauty render (default 16)")
    ap.add_argument("--no-denoise", action="store_true", help="do not run OpenImageDenoise")
    ap.add_argument("--cache", default=None,
                    help="folder for a cached raw render (.npz); reused when the parameters match. "
                         "Keep it outside the repository, e.g. /tmp/depthkey_cache")
    ap.add_argument("--render-only", action="store_true", help="render (and cache) only; no simulation")
    args = ap.parse_args(argv)
    if not 1 <= args.scale <= 100:
        ap.error(f"--scale must be 1..100, found {args.scale}")
    if args.samples < 1:
        ap.error(f"--samples must be >= 1, found {args.samples}")

    width = FULL_SIZE[0] * args.scale // 100
    height = FULL_SIZE[1] * args.scale // 100
    tof_size = (max(1, width // TOF_PIXEL), max(1, height // TOF_PIXEL))
    denoise = not args.no_denoise
    if denoise:
        import bpy  # noqa: F401  (loads Cycles' _cycles module)
        import _cycles

        denoise = bool(getattr(_cycles, "with_openimagedenoise", False))
        if not denoise:
            print("OpenImageDenoise is not available in this bpy build: rendering without denoising")

    t0 = time.perf_counter()
    raw = raw_cached(args.cache, width=width, height=height, samples=args.samples, denoise=denoise)
    rgb, depth_gt, index = raw["rgb"], raw["depth"], raw["index"]
    if "beauty_s" in raw:
        print(f"rendered {width}x{height}: beauty {raw['beauty_s']:.1f} s ({args.samples} samples, "
              f"denoise={denoise}), data {raw['data_s']:.1f} s; object index max fraction {raw['index_max_frac']:.3g}")
    k = intrinsics(width, height)
    checks = check_ground_truth(depth_gt, index, k)
    masks = masks_from_index(index)
    print(f"planar Z check on the backdrop: max |Z - {BACKDROP_Y} m| = {checks['backdrop_planar_err_m']:.2e} m "
          f"(as ray distance it would be off by up to {checks['backdrop_radial_err_m']:.3f} m)")
    print(f"GT depth {float(depth_gt.min()):.3f} .. {float(depth_gt.max()):.3f} m; RGB "
          f"{float(rgb.min()):.3f} .. {float(rgb.max()):.3f} (scene-linear)")
    for name, m in masks.items():
        sel = m > 0
        print(f"  mask {name:8s} (index {OBJECT_INDEX[name]}): {int(sel.sum()):8d} px, depth "
              f"{float(depth_gt[sel].min()):.3f} .. {float(depth_gt[sel].max()):.3f} m")
    if args.render_only:
        return 0

    from depthkey.sim import simulate_tof, write_sim_plate

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cap = simulate_tof(depth_gt, rgb, tof_size=tof_size, rgb_intrinsics=k, seed=TOF_SEED)
    plate = out / f"studio.{FRAME}.exr"
    write_sim_plate(plate, rgb, depth_gt, cap, masks=masks, frame=FRAME)
    preview = out / f"studio.{FRAME}.preview.png"
    write_preview(preview, rgb, cap.depth, depth_gt, k)
    camera = out / f"studio.{FRAME}.camera.json"
    write_camera_json(camera, k, width=width, height=height, samples=args.samples, denoise=denoise)
    for p in (plate, preview, camera):
        print(f"wrote {p} ({p.stat().st_size / 1e6:.2f} MB)")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
