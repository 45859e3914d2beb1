"""The compositor's sidebar panel (N panel, tab "depthkey") and the Add menu entries."""

from __future__ import annotations

import bpy

from . import compat


def _is_compositor(context) -> bool:
    space = getattr(context, "space_data", None)
    return space is not None and getattr(space, "tree_type", "") == compat.COMPOSITOR_TREE


class DEPTHKEY_PT_panel(bpy.types.Panel):
    bl_idname = "DEPTHKEY_PT_panel"
    bl_label = "depthkey"
    bl_space_type = "NODE_EDITOR"
    bl_region_type = "UI"
    bl_category = "depthkey"

    @classmethod
    def poll(cls, context):
        return _is_compositor(context)

    def draw(self, context):
        layout = self.layout
        wm = context.window_manager
        col = layout.column(align=True)
        col.operator("depthkey.process_plate", icon="FILEBROWSER")
        if wm.depthkey_progress >= 0.0:
            if hasattr(col, "progress"):
                col.progress(factor=wm.depthkey_progress, type="BAR", text=wm.depthkey_status)
            else:
                col.label(text=f"{100 * wm.depthkey_progress:.0f}% {wm.depthkey_status}")
        col = layout.column(align=True)
        col.operator("depthkey.add_depth_key", icon="NODE")
        col.operator("depthkey.add_depth_layers", icon="RENDERLAYERS")
        col.operator("depthkey.pick_object_key", icon="EYEDROPPER")


class NODE_MT_depthkey_add(bpy.types.Menu):
    bl_idname = "NODE_MT_depthkey_add"
    bl_label = "depthkey"

    def draw(self, context):
        layout = self.layout
        layout.operator("depthkey.process_plate", text="Process Plate...")
        layout.separator()
        layout.operator("depthkey.add_depth_key")
        layout.operator("depthkey.add_depth_layers")
        layout.operator("depthkey.pick_object_key")


def draw_add_menu(self, context):
    if _is_compositor(context):
        self.layout.separator()
        self.layout.menu(NODE_MT_depthkey_add.bl_idname)


CLASSES = (DEPTHKEY_PT_panel, NODE_MT_depthkey_add)
