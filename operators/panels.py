"""The "Magic Mirror" tab of the 3D View sidebar (N panel): the workflow and the face check.

The workflow reads top to bottom, one button per step. A step whose operator has not landed yet is
a placeholder operator (see ``placeholder_operators``): Blender greys its button out and the tooltip
says why (the poll message). Tools add their own panels to the tab by
deriving from ``SidebarPanel`` (with ``bl_parent_id = "MAGIC_MIRROR_PT_workflow"`` for a sub-panel).
"""

import os
from dataclasses import dataclass

from bpy.types import Operator, Panel

CATEGORY = "Magic Mirror"


class SidebarPanel:
    """Mixin for a panel of the "Magic Mirror" sidebar tab: ``class MAGIC_MIRROR_PT_x(SidebarPanel, Panel)``.
    Its ``bl_idname`` is its class name (the one name is not typed twice)."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        cls.bl_idname = cls.__name__


@dataclass(frozen=True)
class Step:
    idname: str
    label: str
    icon: str
    description: str


WORKFLOW = (
    Step(
        "magic_mirror.enroll",
        "Enroll",
        "USER",
        "Build the person's head from a few neutral photos or a head-turn video: "
        "47 shape keys, UVs, photo and caricature textures",
    ),
    Step(
        "magic_mirror.track",
        "Track",
        "TRACKING",
        "Track a video of the person: keyframes on the 46 expression shape keys and the head transform",
    ),
    Step(
        "magic_mirror.bake_caricature",
        "Bake Caricature",
        "SHAPEKEY_DATA",
        "Bake the tracked performance to an animated caricature object you can edit and render",
    ),
)


def _placeholder_poll(cls, context):
    cls.poll_message_set(cls.unavailable_message)  # Blender shows it in the disabled button's tooltip
    return False


def _placeholder_execute(self, context):
    return {"CANCELLED"}


def placeholder_operators(exclude: set[str]) -> list[type]:
    """Disabled stand-ins for the workflow steps whose operator no module registers yet."""
    result = []
    for step in WORKFLOW:
        if step.idname in exclude:
            continue
        result.append(
            type(
                "MAGIC_MIRROR_OT_" + step.idname.partition(".")[2],
                (Operator,),
                {
                    "bl_idname": step.idname,
                    "bl_label": step.label,
                    "bl_description": step.description,
                    "poll": classmethod(_placeholder_poll),
                    "execute": _placeholder_execute,
                    "is_placeholder": True,
                    "unavailable_message": f"{step.label} lands in a later release of Magic Mirror",
                },
            )
        )
    return result


class MAGIC_MIRROR_PT_workflow(SidebarPanel, Panel):
    bl_label = "Workflow"

    def draw(self, context):
        col = self.layout.column(align=True)
        col.scale_y = 1.4
        for step in WORKFLOW:
            op = col.operator(step.idname, text=step.label, icon=step.icon)
            if step.idname == "magic_mirror.track" and hasattr(op, "performer"):
                row = col.row(align=True)  # Performer: the enrolled person (Track) / someone else (retarget)
                row.scale_y = 0.8
                other = row.operator(step.idname, text="Performer: Someone Else", icon="USER")
                other.performer = "OTHER"
        row = self.layout.row()
        row.operator("magic_mirror.apply_arkit_csv", text="Apply ARKit CSV...", icon="IMPORT")


class MAGIC_MIRROR_PT_face_check(SidebarPanel, Panel):
    bl_label = "Face Check"

    def draw(self, context):
        layout = self.layout
        layout.operator("magic_mirror.detect_face", text="Check Photo...", icon="FILE_IMAGE")
        check = context.scene.magic_mirror.face_check
        if not check.filepath:
            return
        box = layout.box()
        col = box.column(align=True)
        width, height = check.image_size
        col.label(text=os.path.basename(check.filepath), icon="IMAGE_DATA")
        if check.error:
            col.label(text=check.error, icon="ERROR")
            return
        col.label(text=f"{width} x {height} px, {check.elapsed_ms:.0f} ms")
        if not len(check.faces):
            col.label(text="No face found", icon="ERROR")
            return
        for i, face in enumerate(check.faces, 1):
            row = col.row()
            row.label(text=f"Face {i}", icon="USER")
            row.label(text=f"score {face.score:.2f}")
            row.label(text=f"presence {face.presence:.2f}")


classes = (MAGIC_MIRROR_PT_workflow, MAGIC_MIRROR_PT_face_check)

ICONS = {step.icon for step in WORKFLOW} | {"FILE_IMAGE", "IMAGE_DATA", "ERROR", "USER", "IMPORT"}
