"""Check that depthkey's node groups compute, in a given Blender binary, what their specs say.

Each group of ``nodes/`` is built by the add-on, fed small synthetic images (depth with NaN rows,
per-pixel CG depth, premultiplied colours, object ids), composited by a background render and
compared with ``nodes/validate.evaluate`` (the specs' reference semantics). The ``bpy``-module
tests do the same on 5.0; this runs on any Blender binary whose Python has numpy (the official
builds bundle it; Debian's Blender needs ``python3-numpy``), and with the ``bpy`` module::

    blender -b --factory-startup --python-exit-code 1 --python blender_addon/tools/check_groups.py
    .venv/bin/python blender_addon/tools/check_groups.py

Prints one ``CHECK`` line per case and exits 1 on any mismatch.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import traceback
from pathlib import Path

import bpy
import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
import blender_addon  # noqa: E402
from blender_addon import compat, nodes_build  # noqa: E402

OUT = Path(tempfile.mkdtemp(prefix="depthkey-check-groups-"))
W, H = 16, 8
V = nodes_build.validator()
specs = nodes_build.load_specs()


def float_image(name, arr):
    """A generated float image (scene linear): (H, W) values go to R, G and B."""
    arr = np.asarray(arr, np.float32)
    if arr.ndim == 2:
        rgba = np.stack([arr, arr, arr, np.ones_like(arr)], -1)
    else:
        rgba = arr
    img = bpy.data.images.new(name, W, H, alpha=True, float_buffer=True)
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1]).ravel())  # Blender rows bottom-up
    return img


def render_group(key, inputs, output, tag):
    """Render the compositor ``inputs`` -> group ``key`` -> Composite; the (H, W, 4) result."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    compat.standard_view(scene)
    tree = compat.compositor_tree(scene, create=True)
    compat.enable_compositing(scene)
    for n in list(tree.nodes):
        tree.nodes.remove(n)
    g = nodes_build.add_group_node(tree, key)
    for name, value in inputs.items():
        if np.ndim(value) == 0:
            g.inputs[name].default_value = float(value)
        else:
            node = compat.new_node(tree, "image")
            node.image = float_image(f"{tag} {name}", value)
            tree.links.new(node.outputs["Image"], g.inputs[name])
    tree.links.new(g.outputs[output], compat.final_output_socket(tree))
    compat.set_exr(scene.render.image_settings, alpha=True)
    scene.render.filepath = str(OUT / f"{tag}.exr")
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(scene.render.filepath)
    buf = np.empty(W * H * 4, np.float32)
    img.pixels.foreach_get(buf)
    return buf.reshape(H, W, 4)[::-1]


def cases(rng):
    """(group key, inputs, output) triples; arrays are (H, W) floats or (H, W, 4) RGBA."""
    depth = rng.uniform(0.5, 3.5, (H, W)).astype(np.float32)
    depth[0] = np.nan  # invalid depth: keyed out
    depth[1, :4] = [1.2, 2.05, 1.15, 2.1]  # on and just outside the range ends
    out = []
    for near, far, soft, inv in [(1.2, 2.05, 0.0, 0.0), (1.0, 2.0, 0.3, 0.0), (1.5, 1.6, 0.05, 1.0)]:
        out.append(("depth_key", {"Depth": depth, "Near": near, "Far": far, "Softness": soft, "Invert": inv}, "Key"))
    cg = rng.uniform(1.0, 3.0, (H, W)).astype(np.float32)
    for name in ("Front", "Back"):
        out.append(("depth_layers", {"Depth": depth, "Insert Depth": cg, "Softness": 0.1}, name))
        out.append(("depth_layers", {"Depth": depth, "Insert Depth": 2.4, "Softness": 0.0}, name))
    bg = np.concatenate([rng.uniform(0, 1, (H, W, 3)), np.ones((H, W, 1))], -1).astype(np.float32)
    a = rng.uniform(0, 1, (H, W, 1)).astype(np.float32)
    fg = np.concatenate([rng.uniform(0, 1, (H, W, 3)) * a, a], -1).astype(np.float32)
    hold = (rng.uniform(0, 1, (H, W)) > 0.5).astype(np.float32)
    out.append(("holdout_over", {"Background": bg, "Foreground": fg, "Holdout": hold}, "Image"))
    ids = rng.integers(-1, 5, (H, W)).astype(np.float32)
    out.append(("object_key", {"Object ID": ids, "ID": 3.0}, "Matte"))
    return out


def main() -> int:
    failures = 0
    blender_addon.register()
    try:
        for i, (key, inputs, output) in enumerate(cases(np.random.default_rng(3))):
            want = V.evaluate(specs[key], inputs)[output]
            got = render_group(key, inputs, output, f"{key}_{i}")
            got = got if want.ndim == 3 else got[..., 0]
            err = float(np.nanmax(np.abs(got - want)))
            nans = int(np.isnan(got).sum())
            ok = err < 1e-4 and nans == 0
            failures += not ok
            print(f"CHECK {key:13s} {output:6s} case {i}: max |blender - spec| = {err:.2e}, "
                  f"NaN out = {nans} -> {'ok' if ok else 'FAIL'}", flush=True)
            for y, x in np.argwhere(~(np.abs(got - want) <= 1e-4))[:5] if not ok else []:
                print("   pixel", y, x, {k: (v[y, x] if np.ndim(v) else v) for k, v in inputs.items()},
                      "got", got[y, x], "want", want[y, x])
    except Exception:
        traceback.print_exc()
        failures += 1
    finally:
        blender_addon.unregister()
        shutil.rmtree(OUT, ignore_errors=True)
    print(f"CHECK Blender {bpy.app.version_string}: {failures} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
