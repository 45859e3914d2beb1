"""Fixtures for the tests that run inside Blender through the ``bpy`` module.

Imported by the test modules (not a conftest.py: tests/conftest.py is imported by name as
``conftest`` by the core tests, and a second one here would shadow it).

Each test module starts with ``pytest.importorskip("bpy")``, so the folder skips cleanly where
``bpy`` is not installed. Renders are tiny (Cycles CPU, a few samples, 10 % of 1920x1080).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "samples" / "studio.1001.exr"
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


def ensure_camera(scene):
    """Give ``scene`` a camera: Blender 4.2 / 4.5 refuse to render without one, even when only the
    compositor draws the image (5.0 renders such a scene)."""
    import bpy

    if scene.camera is None:
        cam = bpy.data.objects.new("test camera", bpy.data.cameras.new("test camera"))
        scene.collection.objects.link(cam)
        scene.camera = cam
    return scene.camera


@pytest.fixture(scope="session")
def addon():
    """The add-on, registered for the session (from the source tree, as Blender loads an extension)."""
    import bpy  # noqa: F401

    import bpy

    import blender_addon

    owned = not hasattr(bpy.types, "DEPTHKEY_OT_process_plate")  # each test module imports this fixture
    if owned:
        blender_addon.register()
    yield blender_addon
    if owned:
        blender_addon.unregister()


@pytest.fixture
def fresh(addon):
    """An empty Blender file (the add-on stays registered)."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0
    return bpy.context.scene


@pytest.fixture(scope="session")
def composite_blend(tmp_path_factory, addon):
    """samples/make_composite_blend.py's scene (processes the sample plate once for the session)."""
    sys.path.insert(0, str(REPO / "samples"))
    try:
        import make_composite_blend
    finally:
        sys.path.remove(str(REPO / "samples"))
    out = tmp_path_factory.mktemp("composite")
    return make_composite_blend, make_composite_blend.build(out, samples=2)
