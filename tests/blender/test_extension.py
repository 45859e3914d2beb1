"""The extension zip: built by Blender's own builder (bpy's bl_pkg CLI), passes its validator, and its add-on loads."""

from __future__ import annotations

import importlib.util
import shutil
import sys
import tomllib
import zipfile

import pytest

bpy = pytest.importorskip("bpy")

from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "samples" / "studio.1001.exr"

from blender_fixtures import addon, composite_blend, fresh  # noqa: E402,F401 - pytest fixtures

sys.path.insert(0, str(REPO / "blender_addon"))
import build_extension  # noqa: E402

sys.path.remove(str(REPO / "blender_addon"))


def test_dependency_wheels_leave_blenders_numpy_alone():
    pins = build_extension.dependency_pins()
    assert "numpy" not in pins
    for need in ("scipy", "opencv-contrib-python-headless", "scikit-image", "openimageio", "openexr",
                 "colour-science", "numba", "llvmlite"):
        assert need in pins, need


def test_extension_zip_builds_and_validates(tmp_path):
    zip_path = build_extension.build(tmp_path / "dist", build_dir=tmp_path / "build")
    assert zip_path.name == "depthkey-0.1.0-linux-x64.zip"
    build_extension.validate(zip_path)  # raises BuildError when Blender's validator complains
    with zipfile.ZipFile(zip_path) as zf:
        names = set(zf.namelist())
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
        assert manifest["id"] == "depthkey" and manifest["blender_version_min"] == "4.2.0"
        assert manifest["platforms"] == ["linux-x64"]
        wheels = [w.split("/")[-1] for w in manifest["wheels"]]
        assert any(w.startswith("depthkey-0.1.0-") for w in wheels)
        assert not any(w.startswith("numpy-") for w in wheels)
        assert all(f"wheels/{w}" in names for w in wheels)
        for f in ("__init__.py", "compat.py", "operators.py", "render.py", "nodes/validate.py", "nodes/depth_key.json"):
            assert f in names, f
        assert "build_extension.py" not in names and not any("__pycache__" in n for n in names)
        # the packed add-on (without its wheels) registers, builds its node groups from its own
        # nodes/ copy, and unregisters
        root = tmp_path / "unpacked" / "dk_zip_addon"
        for n in names:
            if not n.startswith("wheels/"):
                zf.extract(n, root)
    spec = importlib.util.spec_from_file_location("dk_zip_addon", root / "__init__.py", submodule_search_locations=[str(root)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["dk_zip_addon"] = mod
    try:
        spec.loader.exec_module(mod)
        from dk_zip_addon import nodes_build

        assert nodes_build.spec_folder() == root / "nodes"
        registered = hasattr(bpy.types, "DEPTHKEY_OT_process_plate")
        if not registered:
            mod.register()
            mod.unregister()
        bpy.ops.wm.read_homefile(use_empty=True)
        assert set(nodes_build.ensure_all()) == {"depth_key", "depth_layers", "holdout_over", "object_key"}
    finally:
        for name in [m for m in sys.modules if m == "dk_zip_addon" or m.startswith("dk_zip_addon.")]:
            del sys.modules[name]
        shutil.rmtree(tmp_path, ignore_errors=True)  # ~400 MB of wheels and zip
