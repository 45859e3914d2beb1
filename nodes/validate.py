"""Validate, lay out and evaluate depthkey's compositor node-group specs (pure Python, no ``bpy``).

A spec is one JSON file in ``nodes/`` describing one node group as data::

    {
      "format": "depthkey-nodegroup", "format_version": 1,
      "name": "DK Depth Key", "version": 1, "description": "...",
      "inputs":  [{"name": "Depth", "type": "float", "subtype": "distance", "default": 0.0,
                   "min": 0.0, "max": 10000.0, "description": "..."}, ...],
      "outputs": [{"name": "Key", "type": "float", "description": "..."}],
      "nodes":   [{"id": "clean", "kind": "math", "operation": "MAXIMUM", "use_clamp": false,
                   "values": {"B": -1000000.0}, "label": "NaN to -1e6 m"}, ...],
      "links":   [["input.Depth", "clean.A"], ["clean.Value", "..."], ["key.Value", "output.Key"]]
    }

``format_version`` versions the file layout (old files are upgraded by :func:`upgrade`);
``version`` versions one group's behaviour: the add-on rebuilds a group in a .blend whose stored
version differs. Node kinds are Blender-version neutral (``math``, ``alpha_over``); the add-on's
``compat`` module maps them and their socket names onto the node types of each Blender version.
:func:`evaluate` computes a group on numpy arrays with Blender's semantics, so a spec can be
checked against the core (``depthkey.key_depth``) without Blender.
"""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "KINDS",
    "MATH_OPERATIONS",
    "SOCKET_TYPES",
    "SpecError",
    "validate",
    "upgrade",
    "load_spec",
    "load_specs",
    "spec_dir",
    "layout",
    "evaluate",
]

FORMAT = "depthkey-nodegroup"
FORMAT_VERSION = 1

#: Group socket types and the float subtypes (units) a group socket may carry.
SOCKET_TYPES = ("float", "color")
SUBTYPES = ("none", "distance", "factor")

#: Math operations the specs may use, with the number of inputs each reads.
MATH_OPERATIONS = {
    "ADD": 2,
    "SUBTRACT": 2,
    "MULTIPLY": 2,
    "DIVIDE": 2,
    "MULTIPLY_ADD": 3,
    "MINIMUM": 2,
    "MAXIMUM": 2,
    "LESS_THAN": 2,
    "GREATER_THAN": 2,
    "COMPARE": 3,
    "ABSOLUTE": 1,
}

#: Node kinds: input socket names (with their type), output socket names, and parameters.
KINDS: dict[str, dict[str, Any]] = {
    "math": {
        "inputs": {"A": "float", "B": "float", "C": "float"},
        "outputs": {"Value": "float"},
        "params": {"operation": tuple(MATH_OPERATIONS), "use_clamp": bool},
    },
    "alpha_over": {
        "inputs": {"Factor": "float", "Background": "color", "Foreground": "color"},
        "outputs": {"Image": "color"},
        "params": {},
    },
}


class SpecError(ValueError):
    """A node-group spec does not follow the format; the message names the file and the field."""


def _fail(where: str, msg: str):
    raise SpecError(f"{where}: {msg}")


def upgrade(spec: Mapping[str, Any]) -> dict[str, Any]:
    """Bring an older ``format_version`` up to :data:`FORMAT_VERSION` (there is only version 1 yet)."""
    spec = copy.deepcopy(dict(spec))
    if spec.get("format_version") == FORMAT_VERSION:
        return spec
    raise SpecError(
        f"{spec.get('name', '?')}: format_version {spec.get('format_version')!r} is not supported "
        f"(this depthkey reads format_version {FORMAT_VERSION})"
    )


def _number(where: str, field: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(where, f"{field} must be a finite number, found {value!r}")
    return float(value)


def _check_socket(where: str, sock: Any, side: str, index: int) -> None:
    w = f"{where}: {side}[{index}]"
    if not isinstance(sock, dict):
        _fail(w, f"must be an object, found {type(sock).__name__}")
    known = {"name", "type", "subtype", "default", "min", "max", "description"}
    extra = set(sock) - known
    if extra:
        _fail(w, f"unknown field(s) {', '.join(sorted(extra))} (valid: {', '.join(sorted(known))})")
    name = sock.get("name")
    if not isinstance(name, str) or not name.strip() or "." in name:
        _fail(w, f"name must be a non-empty string without '.', found {name!r}")
    if sock.get("type") not in SOCKET_TYPES:
        _fail(w, f"({name}) type must be one of {', '.join(SOCKET_TYPES)}, found {sock.get('type')!r}")
    if not isinstance(sock.get("description", ""), str) or not sock.get("description"):
        _fail(w, f"({name}) needs a description (it becomes the socket tooltip)")
    if sock["type"] == "color":
        for f in ("subtype", "min", "max"):
            if f in sock:
                _fail(w, f"({name}) a color socket has no {f}")
        if "default" in sock:
            d = sock["default"]
            if not (isinstance(d, list) and len(d) == 4):
                _fail(w, f"({name}) default of a color socket must be [r, g, b, a], found {d!r}")
            for v in d:
                _number(w, f"({name}) default", v)
        return
    if sock.get("subtype", "none") not in SUBTYPES:
        _fail(w, f"({name}) subtype must be one of {', '.join(SUBTYPES)}, found {sock.get('subtype')!r}")
    if side == "outputs":
        for f in ("default", "min", "max"):
            if f in sock:
                _fail(w, f"({name}) an output has no {f}")
        return
    default = _number(w, f"({name}) default", sock.get("default", 0.0))
    lo = _number(w, f"({name}) min", sock.get("min", -math.inf)) if "min" in sock else -math.inf
    hi = _number(w, f"({name}) max", sock.get("max", math.inf)) if "max" in sock else math.inf
    if lo > hi:
        _fail(w, f"({name}) min {lo:g} is greater than max {hi:g}")
    if not lo <= default <= hi:
        _fail(w, f"({name}) default {default:g} is outside [min, max] = [{lo:g}, {hi:g}]")
    if sock.get("subtype") == "factor" and (lo < 0 or hi > 1):
        _fail(w, f"({name}) a factor must have min >= 0 and max <= 1, found [{lo:g}, {hi:g}]")


def _node_sockets(node: dict) -> tuple[list[str], list[str]]:
    kind = KINDS[node["kind"]]
    inputs = list(kind["inputs"])
    if node["kind"] == "math":
        inputs = inputs[: MATH_OPERATIONS[node["operation"]]]
    return inputs, list(kind["outputs"])


def validate(spec: Any, *, where: str | None = None) -> dict[str, Any]:
    """Check a spec and return it (upgraded to the current ``format_version``).

    Raises
    ------
    SpecError
        Naming the spec and the first problem: wrong format, unknown fields, sockets without
        descriptions, defaults outside [min, max], unknown node kinds or operations, links to
        missing nodes or sockets, inputs linked twice, unlinked outputs, cycles.
    """
    if not isinstance(spec, dict):
        raise SpecError(f"{where or 'spec'}: must be a JSON object, found {type(spec).__name__}")
    where = where or str(spec.get("name", "spec"))
    if spec.get("format") != FORMAT:
        _fail(where, f"format must be {FORMAT!r}, found {spec.get('format')!r}")
    if not isinstance(spec.get("format_version"), int):
        _fail(where, f"format_version must be an integer, found {spec.get('format_version')!r}")
    spec = upgrade(spec)
    known = {"format", "format_version", "name", "version", "description", "inputs", "outputs", "nodes", "links"}
    extra = set(spec) - known
    if extra:
        _fail(where, f"unknown field(s) {', '.join(sorted(extra))}")
    if not isinstance(spec.get("name"), str) or not spec["name"].startswith("DK "):
        _fail(where, f"name must be a string starting with 'DK ', found {spec.get('name')!r}")
    if isinstance(spec.get("version"), bool) or not isinstance(spec.get("version"), int) or spec["version"] < 1:
        _fail(where, f"version must be an integer >= 1, found {spec.get('version')!r}")
    if not isinstance(spec.get("description"), str) or not spec["description"].strip():
        _fail(where, "needs a description")
    for side in ("inputs", "outputs"):
        socks = spec.get(side)
        if not isinstance(socks, list) or (side == "outputs" and not socks):
            _fail(where, f"{side} must be a{' non-empty' if side == 'outputs' else ''} list")
        for i, s in enumerate(socks):
            _check_socket(where, s, side, i)
        names = [s["name"] for s in socks]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            _fail(where, f"{side} names must be unique, found {', '.join(dup)} twice")

    nodes = spec.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        _fail(where, "nodes must be a non-empty list")
    by_id: dict[str, dict] = {}
    for i, node in enumerate(nodes):
        w = f"{where}: nodes[{i}]"
        if not isinstance(node, dict):
            _fail(w, "must be an object")
        nid = node.get("id")
        if not isinstance(nid, str) or not nid.isidentifier() or nid in ("input", "output"):
            _fail(w, f"id must be an identifier other than 'input'/'output', found {nid!r}")
        if nid in by_id:
            _fail(w, f"id {nid!r} is used twice")
        kind = node.get("kind")
        if kind not in KINDS:
            _fail(w, f"({nid}) kind must be one of {', '.join(KINDS)}, found {kind!r}")
        params = KINDS[kind]["params"]
        allowed = {"id", "kind", "values", "label"} | set(params)
        extra = set(node) - allowed
        if extra:
            _fail(w, f"({nid}) unknown field(s) {', '.join(sorted(extra))} for kind {kind!r}")
        for p, rule in params.items():
            if rule is bool:
                if not isinstance(node.get(p, False), bool):
                    _fail(w, f"({nid}) {p} must be true or false, found {node[p]!r}")
            elif node.get(p) not in rule:
                _fail(w, f"({nid}) {p} must be one of {', '.join(rule)}, found {node.get(p)!r}")
        if not isinstance(node.get("label", ""), str):
            _fail(w, f"({nid}) label must be a string")
        ins, _ = _node_sockets(node)
        for sock, value in (node.get("values") or {}).items():
            if sock not in ins:
                _fail(w, f"({nid}) values: {kind} {node.get('operation', '')} has no input {sock!r} (inputs: {', '.join(ins)})")
            if KINDS[kind]["inputs"][sock] == "float":
                _number(w, f"({nid}) values.{sock}", value)
        by_id[nid] = node

    group_in = {s["name"] for s in spec["inputs"]}
    group_out = {s["name"] for s in spec["outputs"]}
    links = spec.get("links")
    if not isinstance(links, list) or not links:
        _fail(where, "links must be a non-empty list")
    linked_to: dict[str, str] = {}
    edges: dict[str, set[str]] = {nid: set() for nid in by_id}
    for i, link in enumerate(links):
        w = f"{where}: links[{i}]"
        if not (isinstance(link, list) and len(link) == 2 and all(isinstance(x, str) and "." in x for x in link)):
            _fail(w, f"must be [\"node.socket\", \"node.socket\"], found {link!r}")
        (src_node, src_sock), (dst_node, dst_sock) = (x.split(".", 1) for x in link)
        if src_node == "input":
            if src_sock not in group_in:
                _fail(w, f"group has no input {src_sock!r} (inputs: {', '.join(sorted(group_in)) or 'none'})")
        elif src_node in by_id:
            outs = _node_sockets(by_id[src_node])[1]
            if src_sock not in outs:
                _fail(w, f"node {src_node!r} has no output {src_sock!r} (outputs: {', '.join(outs)})")
        else:
            _fail(w, f"links from unknown node {src_node!r}")
        if dst_node == "output":
            if dst_sock not in group_out:
                _fail(w, f"group has no output {dst_sock!r} (outputs: {', '.join(sorted(group_out))})")
        elif dst_node in by_id:
            ins = _node_sockets(by_id[dst_node])[0]
            if dst_sock not in ins:
                _fail(w, f"node {dst_node!r} has no input {dst_sock!r} (inputs: {', '.join(ins)})")
            if dst_sock in (by_id[dst_node].get("values") or {}):
                _fail(w, f"input {link[1]} is linked and also has a value")
        else:
            _fail(w, f"links to unknown node {dst_node!r}")
        if link[1] in linked_to:
            _fail(w, f"input {link[1]} is linked twice (from {linked_to[link[1]]} and {link[0]})")
        linked_to[link[1]] = link[0]
        if src_node in by_id and dst_node in by_id:
            edges[src_node].add(dst_node)
    for name in sorted(group_out):
        if f"output.{name}" not in linked_to:
            _fail(where, f"group output {name!r} is not linked")
    used = {l[0].split(".")[0] for l in links}
    for nid in by_id:
        if nid not in used:
            _fail(where, f"node {nid!r} feeds nothing")
    _topological(by_id, edges, where)
    return spec


def _topological(by_id: dict, edges: dict[str, set[str]], where: str) -> list[str]:
    order, state = [], {}

    def visit(n: str, path: list[str]) -> None:
        if state.get(n) == 1:
            _fail(where, f"links form a cycle: {' -> '.join(path + [n])}")
        if state.get(n) == 2:
            return
        state[n] = 1
        for m in sorted(edges[n]):
            visit(m, path + [n])
        state[n] = 2
        order.append(n)

    for n in by_id:
        visit(n, [])
    return order[::-1]


def spec_dir() -> Path:
    """The folder holding the specs: this file's folder (``nodes/`` or the extension's copy)."""
    return Path(__file__).resolve().parent


def load_spec(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate one spec file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SpecError(f"{path}: cannot read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise SpecError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    return validate(data, where=path.name)


def load_specs(directory: str | os.PathLike | None = None) -> dict[str, dict[str, Any]]:
    """All specs of a folder, validated, keyed by file stem (``depth_key``, ...), in file-name order."""
    directory = Path(directory) if directory is not None else spec_dir()
    specs = {p.stem: load_spec(p) for p in sorted(directory.glob("*.json"))}
    names = [s["name"] for s in specs.values()]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SpecError(f"{directory}: group name(s) {', '.join(dup)} used by more than one spec")
    return specs


def layout(spec: Mapping[str, Any]) -> dict[str, tuple[int, int]]:
    """Column and row of every node (``input``/``output`` included): column = longest path from the inputs."""
    by_id = {n["id"]: n for n in spec["nodes"]}
    preds: dict[str, set[str]] = {nid: set() for nid in by_id}
    for src, dst in spec["links"]:
        s, d = src.split(".")[0], dst.split(".")[0]
        if d in by_id and s in by_id:
            preds[d].add(s)
    col: dict[str, int] = {}

    def column(n: str) -> int:
        if n not in col:
            col[n] = 1 + max((column(p) for p in preds[n]), default=0)
        return col[n]

    for n in by_id:
        column(n)
    last = max(col.values()) + 1
    pos = {"input": (0, 0), "output": (last, 0)}
    rows: dict[int, int] = {}
    for n in by_id:  # rows in spec order within a column
        c = col[n]
        pos[n] = (c, rows.get(c, 0))
        rows[c] = rows.get(c, 0) + 1
    return pos


# ---------------------------------------------------------------------------- evaluation


def _math(op: str, a, b, c, np):
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if op == "ADD":
            return a + b
        if op == "SUBTRACT":
            return a - b
        if op == "MULTIPLY":
            return a * b
        if op == "DIVIDE":  # Blender's safe divide: x / 0 = 0
            return np.where(b != 0, a / np.where(b != 0, b, 1), 0)
        if op == "MULTIPLY_ADD":
            return a * b + c
        if op == "MINIMUM":  # std::min, as Blender's compositor: b < a ? b : a (NaN in B gives A)
            return np.where(b < a, b, a)
        if op == "MAXIMUM":  # std::max, as Blender's compositor: a < b ? b : a (NaN in B gives A)
            return np.where(a < b, b, a)
        if op == "LESS_THAN":
            return (a < b).astype(np.float32)
        if op == "GREATER_THAN":
            return (a > b).astype(np.float32)
        if op == "COMPARE":
            return (np.abs(a - b) <= np.maximum(c, np.float32(1.1920929e-07))).astype(np.float32)
        if op == "ABSOLUTE":
            return np.abs(a)
    raise SpecError(f"evaluate: operation {op!r} has no evaluator")


def evaluate(spec: Mapping[str, Any], inputs: Mapping[str, Any]) -> dict[str, Any]:
    """Compute a group on numpy arrays with Blender's node semantics (float32).

    Float inputs are scalars or (H, W) arrays, colour inputs (H, W, 4) premultiplied RGBA;
    unconnected inputs take the spec's defaults. Returns the group outputs by name.
    """
    import numpy as np

    spec = validate(dict(spec))
    values: dict[str, Any] = {}
    for sock in spec["inputs"]:
        v = inputs.get(sock["name"], sock.get("default", 0.0 if sock["type"] == "float" else [0, 0, 0, 1]))
        values[f"input.{sock['name']}"] = np.asarray(v, dtype=np.float32)
    unknown = set(inputs) - {s["name"] for s in spec["inputs"]}
    if unknown:
        raise SpecError(f"{spec['name']}: evaluate got unknown input(s) {', '.join(sorted(unknown))}")
    source = {dst: src for src, dst in spec["links"]}
    by_id = {n["id"]: n for n in spec["nodes"]}
    edges = {nid: set() for nid in by_id}
    for src, dst in spec["links"]:
        s, d = src.split(".")[0], dst.split(".")[0]
        if s in by_id and d in by_id:
            edges[s].add(d)
    for nid in _topological(by_id, edges, spec["name"]):
        node = by_id[nid]
        ins, outs = _node_sockets(node)

        def arg(name, default=0.0):
            key = f"{nid}.{name}"
            if key in source:
                return values[source[key]]
            return np.asarray((node.get("values") or {}).get(name, default), dtype=np.float32)

        if node["kind"] == "math":
            r = _math(node["operation"], arg("A"), arg("B"), arg("C"), np).astype(np.float32)
            if node.get("use_clamp"):
                r = np.clip(r, 0, 1)
            values[f"{nid}.Value"] = r
        elif node["kind"] == "alpha_over":
            f = arg("Factor", 1.0)
            bg, fg = arg("Background", [0, 0, 0, 1]), arg("Foreground", [0, 0, 0, 0])
            f = f[..., None] if f.ndim == 2 else f
            values[f"{nid}.Image"] = (bg * (1 - f * fg[..., 3:4]) + f * fg).astype(np.float32)
    return {s["name"]: values[source[f"output.{s['name']}"]] for s in spec["outputs"]}
