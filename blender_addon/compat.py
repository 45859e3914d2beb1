"""Every difference between the supported Blender versions (4.2 LTS, 4.5 LTS, 5.0), in one place.

The rest of the add-on never looks at ``bpy.app.version``; it asks this module. Where possible the
checks test for the feature (an attribute, a node type) rather than a version number.

==========================  ===================================  ====================================
what                        Blender 4.2 / 4.5                    Blender 5.0
==========================  ===================================  ====================================
scene compositor tree       ``scene.use_nodes = True``,          ``scene.compositing_node_group``
                            ``scene.node_tree``                  (a node group made by the caller)
final image                 ``CompositorNodeComposite``          a Group Output with an Image socket
Math / Map Range            ``CompositorNodeMath`` ...           the shared ``ShaderNodeMath`` ...
Alpha Over inputs           ``Fac``, ``Image``, ``Image_001``    ``Fac``, ``Background``, ``Foreground``
Scale to render size        ``space``, ``frame_method`` props    ``Type`` / ``Frame Type`` menu inputs
multilayer EXR output       ``file_format`` only                 ``media_type`` then ``file_format``
==========================  ===================================  ====================================

``make test`` runs the add-on's tests on all three (``bpy`` 5.0.1, 4.5.17 and 4.2.23). Two more
differences found there: 4.2 / 4.5 render only with a camera in the scene, even when the compositor
alone makes the image (:func:`missing_camera`), and 4.2's Scale node puts a plate scaled down
to a render percentage below 100 % up to one output pixel off (the tests allow for it).
"""

from __future__ import annotations

import re

import bpy

#: The header menu the "Add > depthkey" entries are appended to (all versions).
ADD_MENU = "NODE_MT_add"
COMPOSITOR_TREE = "CompositorNodeTree"


def version() -> tuple[int, int, int]:
    return tuple(bpy.app.version)


#: ``StringProperty`` options for paths that may start with ``//`` (the flag exists from 4.5 on).
PATH_OPTIONS = {"PATH_SUPPORTS_BLEND_RELATIVE"} if tuple(bpy.app.version) >= (4, 5, 0) else set()


def missing_camera(scene) -> bool:
    """True when ``scene`` has no camera and rendering it needs one: always in 4.2 / 4.5, and in
    5.0 when its compositor renders the scene's layers (a Render Layers node); measured with
    ``bpy`` 4.2.23, 4.5.17 and 5.0.1 ("Cannot render, no camera"). A camera object in the scene is
    not enough: ``scene.camera`` must be set."""
    if scene.camera is not None:
        return False
    if not has_group_compositor():
        return True
    tree = compositor_tree(scene)
    return tree is None or any(n.bl_idname == node_type("render_layers") for n in tree.nodes)


def has_group_compositor() -> bool:
    """True where the scene's compositor is a node group (Blender 5.0+)."""
    return "compositing_node_group" in bpy.types.Scene.bl_rna.properties


def compositor_tree(scene, *, create: bool = False):
    """The scene's compositor node tree (``None`` when there is none and ``create`` is False)."""
    if has_group_compositor():
        tree = scene.compositing_node_group
        if tree is None and create:
            tree = bpy.data.node_groups.new(f"{scene.name} Compositing", COMPOSITOR_TREE)
            scene.compositing_node_group = tree
        return tree
    if create and not scene.use_nodes:
        scene.use_nodes = True
    return scene.node_tree if scene.use_nodes else None


def enable_compositing(scene) -> None:
    """Make a render run the compositor (5.0 runs it when a compositor group is set)."""
    scene.render.use_compositing = True
    if not has_group_compositor():
        scene.use_nodes = True


def _final_output_type() -> str:
    return "NodeGroupOutput" if has_group_compositor() else "CompositorNodeComposite"


def final_output_socket(tree):
    """The input socket that receives the final image (made when missing)."""
    kind = _final_output_type()
    if has_group_compositor() and not any(i.item_type == "SOCKET" and i.in_out == "OUTPUT" for i in tree.interface.items_tree):
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    node = next((n for n in tree.nodes if n.bl_idname == kind), None) or tree.nodes.new(kind)
    if has_group_compositor():
        node.is_active_output = True
    return node.inputs[0]


def final_output_linked(tree) -> bool:
    """True when something feeds the compositor's final image (without it Blender writes the bare
    render, not the composite)."""
    kind = _final_output_type()
    return any(n.bl_idname == kind and n.inputs and n.inputs[0].is_linked for n in tree.nodes)


_NODE_TYPES = {
    "math": ("CompositorNodeMath", "ShaderNodeMath"),
    "map_range": ("CompositorNodeMapRange", "ShaderNodeMapRange"),
    "alpha_over": ("CompositorNodeAlphaOver",),
    "group": ("CompositorNodeGroup",),
    "image": ("CompositorNodeImage",),
    "render_layers": ("CompositorNodeRLayers",),
    "viewer": ("CompositorNodeViewer",),
    "scale": ("CompositorNodeScale",),
    "frame": ("NodeFrame",),
}


def node_type(kind: str) -> str:
    """The node type identifier of an abstract kind in the running Blender."""
    for name in _NODE_TYPES[kind]:
        if hasattr(bpy.types, name):
            return name
    raise RuntimeError(f"this Blender {bpy.app.version_string} has none of {', '.join(_NODE_TYPES[kind])}")


def new_node(tree, kind: str):
    return tree.nodes.new(node_type(kind))


_ALPHA_OVER_INPUTS = {  # abstract name -> identifiers, newest first
    "Factor": ("Fac",),
    "Background": ("Background", "Image"),
    "Foreground": ("Foreground", "Image_001"),
}


def _by_identifier(sockets, identifiers):
    for ident in identifiers:
        for s in sockets:
            if s.identifier == ident:
                return s
    raise KeyError(identifiers[0])


def node_input(node, kind: str, name: str):
    """Input socket ``name`` (a spec's abstract name) of a node of ``kind``."""
    if kind == "math":
        return node.inputs["ABC".index(name)]
    if kind == "alpha_over":
        return _by_identifier(node.inputs, _ALPHA_OVER_INPUTS[name])
    return node.inputs[name]


def node_output(node, kind: str, name: str):
    if kind in ("math", "alpha_over"):
        return node.outputs[0]
    return node.outputs[name]


def set_scale_to_render_size(node, *, nearest: bool = False) -> None:
    """Make a Scale node stretch its input to the render size (``nearest``: no filtering, 5.0 only)."""
    if "Type" in node.inputs:  # 5.0: menu sockets
        node.inputs["Type"].default_value = "Render Size"
        node.inputs["Frame Type"].default_value = "Stretch"
        if nearest and "Interpolation" in node.inputs:
            node.inputs["Interpolation"].default_value = "Nearest"
    else:
        node.space = "RENDER_SIZE"
        node.frame_method = "STRETCH"


_SOCKET_IDNAMES = {"float": "NodeSocketFloat", "color": "NodeSocketColor"}
_SUBTYPES = {"distance": "DISTANCE", "factor": "FACTOR", "none": "NONE"}


def new_group_socket(tree, sock: dict, in_out: str):
    """Add a group interface socket from a spec entry (name, type, default, min, max, subtype, description)."""
    item = tree.interface.new_socket(sock["name"], in_out=in_out, socket_type=_SOCKET_IDNAMES[sock["type"]])
    item.description = sock.get("description", "")
    if sock["type"] == "float" and hasattr(item, "subtype"):
        try:
            item.subtype = _SUBTYPES[sock.get("subtype", "none")]
        except (TypeError, AttributeError):  # read-only in some versions: the value still works
            pass
    if in_out == "INPUT" and "default" in sock:
        item.default_value = sock["default"]
    if sock["type"] == "float" and in_out == "INPUT":
        if "min" in sock:
            item.min_value = sock["min"]
        if "max" in sock:
            item.max_value = sock["max"]
    return item


def clear_group(tree) -> None:
    tree.nodes.clear()
    tree.interface.clear()


def group_input_defaults(tree) -> dict[str, float]:
    return {
        i.name: i.default_value
        for i in tree.interface.items_tree
        if i.item_type == "SOCKET" and i.in_out == "INPUT" and hasattr(i, "default_value")
    }


_ENUM_ITEMS = re.compile(r"not found in \((.*)\)")


def image_node_layers(node) -> list[str]:
    """Names of the layers a (multilayer) Image node offers.

    Blender has no Python access to this dynamic enum's items, so this reads them from the error
    that assigning an impossible name raises.
    """
    try:
        node.layer = "\x7f depthkey: no such layer"
    except TypeError as exc:
        m = _ENUM_ITEMS.search(str(exc))
        if m:
            return re.findall(r"'([^']*)'", m.group(1))
    return []


def set_multilayer_exr(image_settings, *, depth: str = "32", codec: str = "ZIP") -> None:
    """Configure render output (or a File Output node) for multilayer OpenEXR."""
    if hasattr(image_settings, "media_type"):  # 5.0
        image_settings.media_type = "MULTI_LAYER_IMAGE"
    image_settings.file_format = "OPEN_EXR_MULTILAYER"
    image_settings.color_depth = depth
    image_settings.exr_codec = codec


def set_exr(image_settings, *, depth: str = "32", codec: str = "ZIP", alpha: bool = True) -> None:
    """Configure render output for a single-layer RGB(A) OpenEXR."""
    if hasattr(image_settings, "media_type"):  # 5.0
        image_settings.media_type = "IMAGE"
    image_settings.file_format = "OPEN_EXR"
    image_settings.color_depth = depth
    image_settings.exr_codec = codec
    image_settings.color_mode = "RGBA" if alpha else "RGB"


def poll_message(cls, text: str) -> None:
    """Tell the user why an operator is greyed out (tooltip and report)."""
    if hasattr(cls, "poll_message_set"):
        cls.poll_message_set(text)


def standard_view(scene) -> None:
    """Scene-linear in, scene-linear out: no filmic/AgX look on the composite."""
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
