"""The core must never import Blender's bpy (only blender_addon/ may)."""

import pkgutil
import subprocess
import sys

import depthkey


def test_importing_depthkey_and_every_submodule_does_not_import_bpy():
    names = [m.name for m in pkgutil.walk_packages(depthkey.__path__, "depthkey.")]
    code = (
        "import importlib, sys\n"
        f"for n in {names!r}:\n"
        "    if n.endswith('__main__'): continue\n"
        "    importlib.import_module(n)\n"
        "bad = [m for m in sys.modules if m == 'bpy' or m.startswith('bpy.')]\n"
        "print(len(sys.modules)); sys.exit(3 if bad else 0)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr or "depthkey imported bpy"


def test_bpy_detection_works():
    # the check above can fail: importing bpy is seen
    run = subprocess.run([sys.executable, "-c", "import sys, bpy; sys.exit(3 if 'bpy' in sys.modules else 0)"],
                         capture_output=True, text=True)
    assert run.returncode == 3


def test_public_api_declared():
    for name in depthkey.__all__:
        assert hasattr(depthkey, name), name
