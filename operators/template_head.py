"""``magic_mirror.add_template_head``: the template head as a Blender object (mesh with hm08 quads,
UVs, the 47 shape keys Basis + 46 expressions, vertex groups). Never replaces anything: Blender
gives a new object a unique name (".001" ...). A small "Template" panel in the Magic Mirror tab
holds the button."""

import bpy
from bpy.types import Operator, Panel

from ..magic_mirror_addon.errors import MagicMirrorError
from ..magic_mirror_addon.head import load_head
from ..magic_mirror_addon.head.blender_mesh import OBJECT_NAME, template_mesh_data
from .eyes import add_eyes_and_mouth
from .head_object import new_head_object
from .panels import SidebarPanel


def add_template_head(context, name: str = OBJECT_NAME):
    """Create and link the template head object with its eyeballs and mouth interior (children);
    returns the head (plain function: tests call it too)."""
    head = load_head()
    obj = new_head_object(template_mesh_data(head), name, context)
    add_eyes_and_mouth(obj, context, head=head)
    return obj


class MAGIC_MIRROR_OT_add_template_head(Operator):
    bl_idname = "magic_mirror.add_template_head"
    bl_label = "Add Template Head"
    bl_description = ("Add the Magic Mirror template head: hm08 quads, UVs, 47 shape keys "
                      "(Basis + 46 ARKit-named expressions), vertex groups, eyeballs and a mouth interior")
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            obj = add_template_head(context)
        except MagicMirrorError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Added {obj.name}: {len(obj.data.vertices)} vertices, "
                              f"{len(obj.data.shape_keys.key_blocks)} shape keys")
        return {"FINISHED"}


class MAGIC_MIRROR_PT_template(SidebarPanel, Panel):
    bl_label = "Template"
    bl_options = {"DEFAULT_CLOSED"}
    bl_order = 100  # below the workflow and face-check panels

    def draw(self, context):
        self.layout.operator(MAGIC_MIRROR_OT_add_template_head.bl_idname, text="Add Template Head", icon="MESH_MONKEY")


def _menu(self, context):
    self.layout.operator(MAGIC_MIRROR_OT_add_template_head.bl_idname, text="Magic Mirror Template Head",
                         icon="MESH_MONKEY")


classes = (MAGIC_MIRROR_OT_add_template_head, MAGIC_MIRROR_PT_template)


def register():
    bpy.types.VIEW3D_MT_mesh_add.append(_menu)


def unregister():
    bpy.types.VIEW3D_MT_mesh_add.remove(_menu)
