"""depthkey for Blender: process RGBD plates and key them by depth in the compositor.

Register-only: the operators live in ``operators.py``, the UI in ``panels.py``, the node groups in
``nodes_build.py`` (built from the specs in ``nodes/``), every Blender-version difference in
``compat.py``, and the headless render in ``render.py``.
"""

from __future__ import annotations

import bpy
from bpy.props import FloatProperty, StringProperty

from . import compat, operators, panels

_CLASSES = operators.CLASSES + panels.CLASSES


def register() -> None:
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.WindowManager.depthkey_progress = FloatProperty(default=-1.0, min=-1.0, max=1.0, options={"SKIP_SAVE"})
    bpy.types.WindowManager.depthkey_status = StringProperty(default="", options={"SKIP_SAVE"})
    getattr(bpy.types, compat.ADD_MENU).append(panels.draw_add_menu)


def unregister() -> None:
    getattr(bpy.types, compat.ADD_MENU).remove(panels.draw_add_menu)
    del bpy.types.WindowManager.depthkey_status
    del bpy.types.WindowManager.depthkey_progress
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
