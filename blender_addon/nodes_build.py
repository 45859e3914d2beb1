"""Build depthkey's compositor node groups from the specs of ``nodes/`` (JSON data, see nodes/validate.py).

A built group is a ``CompositorNodeTree`` named after the spec (``DK Depth Key`` ...) that carries
the spec it came from in custom properties (``depthkey_spec``, ``depthkey_version``). Building
again reuses the group when the versions match and rebuilds it in place otherwise, so the group
nodes already using it pick up the new version.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import bpy

from . import compat

_HERE = Path(__file__).resolve().parent
COLUMN_WIDTH, ROW_HEIGHT = 230.0, 170.0
NODE_WIDTH = 180.0  # wide enough for the specs' labels ("Softness, at least 1 mm")


def spec_folder() -> Path:
    """The extension's copy of the specs (``<addon>/nodes``) or, in a source checkout, ``nodes/``."""
    for folder in (_HERE / "nodes", _HERE.parent / "nodes"):
        if (folder / "validate.py").is_file():
            return folder
    raise FileNotFoundError(f"no node specs next to {_HERE} (expected nodes/validate.py)")


def validator():
    """The pure-Python spec validator (``nodes/validate.py``), loaded from the spec folder."""
    name = "depthkey_nodes_validate"
    mod = sys.modules.get(name)
    if mod is None:
        path = spec_folder() / "validate.py"
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return mod


def load_specs() -> dict[str, dict]:
    """All specs keyed by file stem (``depth_key``, ``depth_layers``, ``holdout_over``, ``object_key``)."""
    return validator().load_specs(spec_folder())


def ensure_group(key: str, *, specs: dict | None = None):
    """The node group for spec ``key``: reused when up to date, (re)built otherwise."""
    spec = (specs or load_specs())[key]
    tree = bpy.data.node_groups.get(spec["name"])
    if tree is not None and tree.bl_idname != compat.COMPOSITOR_TREE:
        raise ValueError(f"a node group named {spec['name']!r} exists but is not a compositor group")
    if tree is not None and tree.get("depthkey_spec") == key and tree.get("depthkey_version") == spec["version"]:
        return tree
    if tree is None:
        tree = bpy.data.node_groups.new(spec["name"], compat.COMPOSITOR_TREE)
    build_group(tree, spec)
    tree["depthkey_spec"] = key
    tree["depthkey_version"] = spec["version"]
    return tree


def build_group(tree, spec: dict) -> None:
    """Fill ``tree`` (emptied first) with the interface, nodes and links of a validated spec."""
    compat.clear_group(tree)
    if hasattr(tree, "description"):
        tree.description = spec["description"]
    for sock in spec["inputs"]:
        compat.new_group_socket(tree, sock, "INPUT")
    for sock in spec["outputs"]:
        compat.new_group_socket(tree, sock, "OUTPUT")
    pos = validator().layout(spec)
    group_in = tree.nodes.new("NodeGroupInput")
    group_out = tree.nodes.new("NodeGroupOutput")
    group_in.location = (pos["input"][0] * COLUMN_WIDTH, 0)
    group_out.location = (pos["output"][0] * COLUMN_WIDTH, 0)
    made = {}
    for entry in spec["nodes"]:
        node = compat.new_node(tree, entry["kind"])
        node.name = entry["id"]
        node.label = entry.get("label", "")
        col, row = pos[entry["id"]]
        node.location = (col * COLUMN_WIDTH, -row * ROW_HEIGHT)
        node.width = NODE_WIDTH
        if entry["kind"] == "math":
            node.operation = entry["operation"]
            node.use_clamp = bool(entry.get("use_clamp", False))
        for sock, value in (entry.get("values") or {}).items():
            compat.node_input(node, entry["kind"], sock).default_value = value
        node.hide = False
        made[entry["id"]] = (node, entry["kind"])
    by_name_in = {s.name: s for s in group_in.outputs}
    by_name_out = {s.name: s for s in group_out.inputs}
    for src, dst in spec["links"]:
        (sn, ss), (dn, ds) = src.split(".", 1), dst.split(".", 1)
        out = by_name_in[ss] if sn == "input" else compat.node_output(made[sn][0], made[sn][1], ss)
        inp = by_name_out[ds] if dn == "output" else compat.node_input(made[dn][0], made[dn][1], ds)
        tree.links.new(out, inp)


def ensure_all() -> dict[str, object]:
    """Build (or update) every group of ``nodes/``; returns key -> node tree."""
    specs = load_specs()
    return {key: ensure_group(key, specs=specs) for key in specs}


def add_group_node(tree, key: str, *, location=(0.0, 0.0), values: dict | None = None):
    """Add a group node using spec ``key``'s group to ``tree``, with input values by socket name."""
    group = ensure_group(key)
    node = compat.new_node(tree, "group")
    node.node_tree = group
    node.location = location
    node.label = group.name
    for name, value in (values or {}).items():
        node.inputs[name].default_value = value
    return node
