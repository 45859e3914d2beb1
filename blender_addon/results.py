"""Load depthkey result EXRs into Blender: images, Image nodes with their passes, Scale-to-render nodes.

A result is the single-part multilayer EXR that ``depthkey.process_file`` writes: ``R, G, B``
(scene-linear Rec.709), ``depth.Z`` (metres), ``key.A`` and, when the supervoxel key exists,
``objectid.id``. Blender's Image node shows the layers ``depth``, ``key``, ``objectid`` as outputs;
when the file names its part (Blender 5.0 then prefixes the part name as a layer) the RGB and the
passes come from two Image nodes on the same image.
"""

from __future__ import annotations

import os

import bpy

from . import compat

#: Result passes the add-on knows: Image node output name -> role.
PASSES = ("depth", "key", "objectid")
ROLE = "depthkey_role"  # custom property on the nodes the add-on adds
IMAGE_TAG = "depthkey_result"  # custom property on result images


def load_image(path: str, *, frames: list[int] | None = None):
    """The Blender image of a result file (or of the first file of a result sequence)."""
    path = os.path.abspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: result file not found")
    image = bpy.data.images.load(path, check_existing=True)
    image.reload()
    if frames and len(frames) > 1:
        image.source = "SEQUENCE"
    image.colorspace_settings.name = _linear_colorspace(image)
    image[IMAGE_TAG] = True
    return image


def _linear_colorspace(image) -> str:
    names = [i.identifier for i in image.colorspace_settings.bl_rna.properties["name"].enum_items]
    for name in ("Linear Rec.709", "Linear", "Linear CIE-XYZ E"):
        if name in names:
            return name
    return image.colorspace_settings.name


def _image_node(tree, image, layer: str | None, location, frames):
    node = compat.new_node(tree, "image")
    node.image = image
    if layer is not None:
        node.layer = layer
    if frames and len(frames) > 1:
        node.frame_start = frames[0]
        node.frame_duration = frames[-1] - frames[0] + 1
        node.frame_offset = frames[0] - 1
    node.location = location
    return node


def add_result_nodes(tree, image, *, location=(-900.0, 300.0), frames=None, scale=True) -> dict:
    """Add Image nodes (and Scale-to-render-size nodes) for a result image.

    Returns a dict role -> output socket: ``rgb`` and whichever of ``depth``, ``key``,
    ``objectid`` the result holds; plus ``nodes``, the nodes added.
    """
    x, y = location
    nodes = []
    first = _image_node(tree, image, None, (x, y), frames)
    nodes.append(first)
    sockets: dict = {}
    for out in first.outputs:
        if out.name in PASSES:
            sockets[out.name] = out
        elif out.type == "RGBA" and "rgb" not in sockets:
            sockets["rgb"] = out
    layers = compat.image_node_layers(first)
    for i, layer in enumerate(layers):
        if all(p in sockets for p in PASSES):
            break
        node = _image_node(tree, image, layer, (x, y - 320 * (i + 1)), frames)
        found = [o for o in node.outputs if o.name in PASSES and o.name not in sockets]
        if not found:
            tree.nodes.remove(node)
            continue
        for out in found:
            sockets[out.name] = out
        nodes.append(node)
    if "rgb" not in sockets or "depth" not in sockets:
        for n in nodes:
            tree.nodes.remove(n)
        raise ValueError(f"{image.filepath}: Blender shows no RGB and depth pass in this file (is it a depthkey result?)")
    for n in nodes:
        n[ROLE] = "image"
        n.label = f"depthkey {os.path.basename(image.filepath)}"
    if scale:
        for i, role in enumerate(["rgb"] + [p for p in PASSES if p in sockets]):
            s = compat.new_node(tree, "scale")
            compat.set_scale_to_render_size(s, nearest=role == "objectid")
            s.location = (x + 300, y - 220 * i)  # a Scale node is ~190 units tall
            s.label = f"{role} to render size"
            s[ROLE] = role
            tree.links.new(sockets[role], s.inputs[0])
            sockets[role] = s.outputs[0]
            nodes.append(s)
    sockets["nodes"] = nodes
    return sockets


def find_result_sockets(tree) -> dict:
    """The sockets the add-on's result nodes offer in ``tree`` (role -> output socket), newest first."""
    found: dict = {}
    for node in reversed(list(tree.nodes)):
        role = node.get(ROLE)
        if role in ("rgb",) + PASSES and role not in found:
            found[role] = node.outputs[0]
    if not found:  # Image nodes without Scale nodes
        for node in reversed(list(tree.nodes)):
            if node.get(ROLE) == "image":
                for out in node.outputs:
                    role = out.name if out.name in PASSES else ("rgb" if out.type == "RGBA" else None)
                    if role and role not in found:
                        found[role] = out
    return found


def result_images() -> list:
    return [img for img in bpy.data.images if img.get(IMAGE_TAG)]


def image_has_pass(image, name: str) -> bool:
    """Whether a result image offers pass ``name`` (e.g. ``objectid``), from its channel list."""
    layers = image.get("depthkey_layers")
    return bool(layers) and any(str(c).split(".")[0] == name for c in layers)
