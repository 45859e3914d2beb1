"""``python -m depthkey.blender_render``: the headless render script, through the ``bpy`` module.

The logic lives in ``blender_addon/render.py`` (it runs inside Blender as well, via
``blender -b scene.blend -P blender_addon/render.py -- ...``); this thin launcher imports ``bpy``
on demand and runs it, so that the core package itself never imports Blender.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys


def _render_script() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.join(os.path.dirname(here), "blender_addon", "render.py")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        importlib.import_module("bpy")  # Blender as a Python module (pip install bpy); never at import time
    except ImportError:
        print("depthkey render: error: Blender's bpy module is not installed (pip install 'depthkey[blender]')", file=sys.stderr)
        return 1
    path = _render_script()
    if not os.path.exists(path):
        print(f"depthkey render: error: {path} not found (the render script ships with the repository's blender_addon/)", file=sys.stderr)
        return 1
    spec = importlib.util.spec_from_file_location("depthkey_blender_render_impl", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return int(mod.main(argv))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
