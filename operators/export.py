"""File > Export entries for a baked caricature (the active object, or the caricature baked from
the active head): glTF 2.0 (Blender's own exporter: the mesh, its 46 shape keys as morph targets,
their keyed animation and the transform, with the eyeballs; the rig, since glTF has no per-frame
vertex cache), Alembic (the evaluated mesh on every frame: the exact result with the corrective at
its current factor) and the take's weights as an ARKit CSV (Live Link Face layout).

Exports select the caricature and its children for the exporter and restore the selection and
the active object afterwards; nothing in the scene changes. Each file is written under a temporary
name beside the target and renamed into place when complete (engine ``atomic.py``): a failed or
cancelled export never leaves a truncated file or replaces a good one (a ``.gltf``, whose
``.bin`` and textures are named after it, is written in place).
"""

from contextlib import contextmanager, nullcontext
from pathlib import Path

import bpy
from bpy.props import StringProperty
from bpy.types import Operator
from bpy_extras.io_utils import ExportHelper

from ..magic_mirror_addon.atomic import atomic_path
from .bake import BAKE_ID, BAKE_SOURCE, previous_bakes


def active_caricature(context):
    """The caricature the export is about: the active object if it is one, else the newest bake
    of the active head."""
    obj = context.active_object
    if obj is None:
        return None
    if obj.get(BAKE_ID) and obj.get(BAKE_SOURCE) is not None:
        return obj
    bakes = previous_bakes(obj)
    return bakes[-1] if bakes else None


@contextmanager
def selected_only(context, objects):
    """Select exactly ``objects`` (first one active) for an exporter, then restore the selection."""
    view_layer = context.view_layer
    before = [o for o in view_layer.objects if o.select_get()]
    active = view_layer.objects.active
    try:
        for o in before:
            o.select_set(False)
        for o in objects:
            o.select_set(True)
        view_layer.objects.active = objects[0]
        yield
    finally:
        for o in objects:
            if o.name in view_layer.objects:
                o.select_set(False)
        for o in before:
            if o.name in view_layer.objects:
                o.select_set(True)
        view_layer.objects.active = active


def _with_children(obj) -> list:
    return [obj] + [c for c in obj.children_recursive if c.get(BAKE_ID) == obj.get(BAKE_ID)]


def _frame_range(obj, scene) -> tuple[int, int]:
    mod = obj.modifiers.get("Magic Mirror Corrective")
    frames = int(obj.get("magic_mirror_frames", 0))
    if mod is not None and frames:
        return int(mod.frame_start), int(mod.frame_start) + frames - 1
    return scene.frame_start, scene.frame_end


class _CaricatureExport:
    @classmethod
    def poll(cls, context):
        if active_caricature(context) is None:
            cls.poll_message_set("Select a baked caricature (Bake Caricature) or the head it was baked from")
            return False
        return True

    def _export(self, context, label: str, write) -> set:
        """``write(obj, start, end, path)`` under one report: the exporter's last error line, or what
        was written; the caricature and its eyeballs are the only selection while it runs."""
        obj = active_caricature(context)
        start, end = _frame_range(obj, context.scene)
        path = Path(bpy.path.abspath(self.filepath))
        try:
            with selected_only(context, _with_children(obj)):
                write(obj, start, end, path)
        except (RuntimeError, OSError) as exc:
            self.report({"ERROR"}, f"{label} export to {path} failed: {str(exc).strip().splitlines()[-1]}")
            return {"CANCELLED"}
        self.report({"INFO"}, f'Exported "{obj.name}" (frames {start}-{end}) to {path}')
        return {"FINISHED"}


class MAGIC_MIRROR_OT_export_caricature_gltf(_CaricatureExport, Operator, ExportHelper):
    """Export the baked caricature as glTF 2.0: mesh, shape keys as morph targets with their animation, eyeballs"""

    bl_idname = "magic_mirror.export_caricature_gltf"
    bl_label = "Export Caricature (glTF)"
    bl_options = {"REGISTER"}
    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb;*.gltf", options={"HIDDEN"})

    def execute(self, context):
        scene = context.scene

        def write(obj, start, end, path):
            separate = path.suffix == ".gltf"
            saved = scene.frame_start, scene.frame_end
            try:
                scene.frame_start, scene.frame_end = start, end
                with nullcontext(path) if separate else atomic_path(path) as tmp:
                    bpy.ops.export_scene.gltf(
                        filepath=str(tmp), export_format="GLTF_SEPARATE" if separate else "GLB",
                        use_selection=True, export_animations=True, export_morph=True,
                        export_morph_animation=True, export_apply=False, export_frame_range=True,
                        export_force_sampling=True, export_animation_mode="ACTIONS")
            finally:
                scene.frame_start, scene.frame_end = saved

        return self._export(context, "glTF", write)


class MAGIC_MIRROR_OT_export_caricature_alembic(_CaricatureExport, Operator, ExportHelper):
    """Export the baked caricature as Alembic: the evaluated mesh on every frame (the exact result with the corrective)"""

    bl_idname = "magic_mirror.export_caricature_alembic"
    bl_label = "Export Caricature (Alembic)"
    bl_options = {"REGISTER"}
    filename_ext = ".abc"
    filter_glob: StringProperty(default="*.abc", options={"HIDDEN"})

    def execute(self, context):
        def write(obj, start, end, path):
            with atomic_path(path) as tmp:
                result = bpy.ops.wm.alembic_export(filepath=str(tmp), start=start, end=end, selected=True,
                                                   uvs=True, normals=True, face_sets=False, apply_subdiv=False,
                                                   evaluation_mode="RENDER")
                if result != {"FINISHED"} or not tmp.is_file():
                    raise RuntimeError("the Alembic exporter wrote nothing")

        return self._export(context, "Alembic", write)


class MAGIC_MIRROR_OT_export_arkit_csv(_CaricatureExport, Operator, ExportHelper):
    """Export the caricature's keyed expressions and head rotation as an ARKit CSV (Live Link Face layout)"""

    bl_idname = "magic_mirror.export_arkit_csv"
    bl_label = "Export ARKit CSV"
    bl_options = {"REGISTER"}
    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv", options={"HIDDEN"})

    def execute(self, context):
        import numpy as np

        from ..magic_mirror_addon.head import load_head
        from ..magic_mirror_addon.track import Take, write_arkit_csv
        from ..magic_mirror_addon.track.scene import CAMERA_R
        from .bake import sample_weights

        obj = active_caricature(context)
        head = load_head()
        start, end = _frame_range(obj, context.scene)
        frames = np.arange(start, end + 1)
        weights = sample_weights(obj, list(head.expression_names), frames)
        scene = context.scene
        fps = scene.render.fps / scene.render.fps_base
        current = scene.frame_current
        R = np.zeros((len(frames), 3, 3))
        t = np.zeros((len(frames), 3))
        try:
            for i, f in enumerate(frames):  # the world pose as the take's head->camera pose
                scene.frame_set(int(f))
                M = np.array(obj.matrix_world)
                R[i] = CAMERA_R @ M[:3, :3] / np.linalg.norm(M[:3, 0])
                t[i] = CAMERA_R @ M[:3, 3]
        finally:
            scene.frame_set(current)
        n = len(frames)
        take = Take(fps=fps, time=(frames - start) / fps, rotation=R, translation=t, weights=weights,
                    valid=np.ones(n, bool), flagged=np.zeros(n, bool), residual=np.zeros(n),
                    landmarks=np.full((n, 468, 2), np.nan, np.float32), K=np.eye(3), image_size=np.zeros(2),
                    source=obj.name, frame_index=np.arange(n), expression_names=list(head.expression_names))
        path = Path(bpy.path.abspath(self.filepath))
        try:
            with atomic_path(path) as tmp:
                write_arkit_csv(take, tmp, head.expression_to_arkit, head.arkit_names)
        except OSError as exc:
            self.report({"ERROR"}, f"Cannot write {path} ({exc.strerror or exc}): choose a folder you can write to")
            return {"CANCELLED"}
        self.report({"INFO"}, f'Exported the expressions of "{obj.name}" (frames {start}-{end}) to {path}')
        return {"FINISHED"}


def _menu(self, context):
    self.layout.operator(MAGIC_MIRROR_OT_export_caricature_gltf.bl_idname, text="Magic Mirror Caricature (.glb)")
    self.layout.operator(MAGIC_MIRROR_OT_export_caricature_alembic.bl_idname, text="Magic Mirror Caricature (.abc)")
    self.layout.operator(MAGIC_MIRROR_OT_export_arkit_csv.bl_idname, text="Magic Mirror ARKit CSV (.csv)")


classes = (MAGIC_MIRROR_OT_export_caricature_gltf, MAGIC_MIRROR_OT_export_caricature_alembic,
           MAGIC_MIRROR_OT_export_arkit_csv)


def register() -> None:
    bpy.types.TOPBAR_MT_file_export.append(_menu)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_export.remove(_menu)
