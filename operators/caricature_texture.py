"""``magic_mirror.caricature_texture`` and the sidebar's **Style** panel: re-style the enrolled
head's views and fuse them into the caricature texture (engine:
``magic_mirror_addon.caricature_texture``), without enrolling again.

The result is the material "<Name> Caricature <Style>" on the head (the texture, written to a new
``caricature_<style>.png`` of the enrollment folder, packed into the .blend), added as a new
material slot and assigned to every face; the photo material and earlier styles stay in their
slots, so switching back is one click in the material slots, and Bake uses the one the head shows.
Every run makes new datablocks and a new file: nothing existing is replaced. In the UI the work runs in a worker thread (engine only) while a
timer-driven modal handler shows the progress; Esc cancels and nothing changes. Without an event
loop (scripts, tests) it runs in the calling thread. One run is one undo step.
"""

import os
from pathlib import Path

import bpy
from bpy.props import EnumProperty, FloatProperty, PointerProperty, StringProperty
from bpy.types import Operator, Panel, PropertyGroup

from ..magic_mirror_addon import media_types as media
from ..magic_mirror_addon.atomic import temp_path
from ..magic_mirror_addon.errors import MagicMirrorError
from .common import ENROLLMENT_PROPERTY, SUBJECT_PROPERTY, load_image, textured_material
from .jobs import BackgroundJob, ModalJobMixin
from .panels import SidebarPanel

STYLE_SETTINGS = "magic_mirror_style"
IMAGE_EXTENSIONS = set(media.IMAGE_EXTENSIONS)


def _engine():
    from ..magic_mirror_addon.caricature_texture import pipeline as caricature, stylize

    return caricature, stylize


def _style_items(self, context):
    try:
        _, stylize = _engine()
        styles = stylize.available_styles()
    except Exception:  # the engine cannot load: the operator reports why
        styles = {}
    items = [(name, s.label, s.description) for name, s in styles.items()]
    items.append(("reference", "Reference Image", "the look of a caricature or painting you pick (colour "
                  "statistics and the nearest built-in style)"))
    items.append(("images", "Own Images", "your own stylized views (any 2D tool), one per enrollment view, "
                  "in the order of the enrollment's views/ folder"))
    _style_items.cache = items  # Blender needs the strings kept alive
    return items


class MagicMirrorStyleSettings(PropertyGroup):
    """The Style panel's settings (``scene.magic_mirror_style``)."""

    style: EnumProperty(name="Style", items=_style_items, description="How each view is stylized before fusing")
    strength: FloatProperty(name="Strength", default=1.0, min=0.0, max=1.0, subtype="FACTOR",
                            description="0: the photos, 1: the full style")
    reference: StringProperty(name="Reference", subtype="FILE_PATH",
                              description="A caricature or painting whose look the texture takes")
    images_dir: StringProperty(name="Own Images", subtype="DIR_PATH",
                               description="Folder with your stylized views, one per enrollment view, sorted by "
                               "name in the order of the enrollment's views/ (same size as the views)")
    size: EnumProperty(name="Size", items=[("1024", "1024", ""), ("2048", "2048", ""), ("4096", "4096", "")],
                       default="2048", description="Width and height of the caricature texture")


def own_images(folder: str) -> list[Path]:
    """The image files of a folder, sorted by name."""
    root = Path(bpy.path.abspath(folder)) if folder else None
    if root is None or not root.is_dir():
        raise ValueError("pick the folder with your stylized views (Own Images)")
    files = sorted(p for p in root.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)
    if not files:
        raise ValueError(f"{root} has no images ({', '.join(sorted(IMAGE_EXTENSIONS))})")
    return files


def caricature_material(name: str, image):
    """A Principled material whose base colour is ``image`` (node "Caricature") through the "UVMap" UVs."""
    return textured_material(name, image, "Caricature", 0.6)


def style_label(texture_path: Path) -> str:
    """"Cartoon", "Toon 2"... from caricature_<style>[_N].png ("" for the older caricature_texture.png)."""
    stem = Path(texture_path).stem.removeprefix("caricature_")
    if stem == "texture":
        return ""
    try:
        _, stylize = _engine()
        styles = stylize.available_styles()
    except Exception:
        styles = {}
    base, _, run = stem.rpartition("_")
    name, suffix = (base, f" {run}") if base and run.isdigit() else (stem, "")
    return (styles[name].label if name in styles else name.replace("_", " ").title()) + suffix


def apply_caricature_texture(obj, texture_path: Path, label: str, named_after: Path | None = None):
    """Add "<label> Caricature <Style>" (the texture packed; named after the style of its file)
    as a new material slot of ``obj`` and assign it to every face; the other slots (the photo
    material, earlier styles) stay. Returns the material."""
    name = " ".join(x for x in (f"{label} Caricature", style_label(named_after or texture_path)) if x)
    image = load_image(texture_path, name)
    mat = caricature_material(name, image)
    obj.data.materials.append(mat)
    index = len(obj.data.materials) - 1
    polys = obj.data.polygons
    polys.foreach_set("material_index", [index] * len(polys))
    obj.active_material_index = index
    obj.data.update()
    return mat


def enrollment_of(obj) -> Path | None:
    path = obj.get(ENROLLMENT_PROPERTY) if obj is not None else None
    return Path(path) if path else None


class CaricatureJob(BackgroundJob):
    """One caricature texture (engine only, no Blender data) that a modal operator polls.

    The PNG is written beside its final name (a new ``caricature_<style>.png``) under a temporary
    name (``staged``); the operator renames it into place only once the material is made (texture +
    material: all or nothing), and removes it otherwise."""

    thread_name = "magic-mirror-caricature"

    def __init__(self, enrollment_dir: Path, **kwargs):
        super().__init__()
        self.enrollment_dir = Path(enrollment_dir)
        self.kwargs = kwargs

    def work(self):
        caricature, _ = _engine()
        result = caricature.build_caricature_texture(self.enrollment_dir, on_progress=self._on_progress,
                                                     should_cancel=self.cancelled, **self.kwargs)
        if self.cancelled():
            raise caricature.CaricatureTextureCancelled("caricature texture cancelled; nothing was written")
        path = caricature.style_texture_path(self.enrollment_dir, self.kwargs["style"])   # never an earlier file
        self.staged = temp_path(path)
        caricature.write_png_atomic(self.staged, result.texture)
        return path, result

    staged: Path | None = None

    def discard(self) -> None:
        if self.staged is not None:
            self.staged.unlink(missing_ok=True)


class MAGIC_MIRROR_OT_caricature_texture(ModalJobMixin, Operator):
    """Stylize the enrolled views and fuse them (graph cut + Poisson) into the "<Name> Caricature"
    material on the active head, without enrolling again"""

    bl_idname = "magic_mirror.caricature_texture"
    bl_label = "Make Caricature Texture"
    bl_description = ("Stylize the enrolled views and fuse them into a caricature texture (graph cut, Poisson "
                      "integration): a new \"<Name> Caricature\" material on the active head")
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is None or enrollment_of(obj) is None:
            cls.poll_message_set("Select an enrolled head (made by Enroll)")
            return False
        return True

    def execute(self, context):
        obj = context.active_object
        folder = enrollment_of(obj)
        if folder is None or not (folder / "enrollment.npz").is_file():
            self.report({"ERROR"}, f"the enrollment folder {folder} of {obj.name} is missing: enroll again")
            return {"CANCELLED"}
        settings = getattr(context.scene, STYLE_SETTINGS)
        kwargs = {"style": settings.style, "strength": settings.strength, "size": int(settings.size)}
        try:
            _engine()
            if settings.style == "reference":
                if not settings.reference:
                    raise ValueError("pick a reference image (a caricature or painting) in the Style panel")
                kwargs["reference"] = Path(bpy.path.abspath(settings.reference))
            elif settings.style == "images":
                kwargs["images"] = own_images(settings.images_dir)
        except ImportError as exc:
            self.report({"ERROR"}, f"Magic Mirror's engine cannot load ({exc}): reinstall the extension")
            return {"CANCELLED"}
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._object_name = obj.name
        self._label = obj.get(SUBJECT_PROPERTY) or obj.name.removesuffix(" Head")
        return self.run_job(context, CaricatureJob(folder, **kwargs))

    def _finish(self, context):
        job = self._job
        failed = self._job_failed("Caricature texture cancelled; nothing changed", (ValueError, OSError))
        if failed:
            job.discard()
            return failed
        obj = bpy.data.objects.get(self._object_name)
        if obj is None:
            job.discard()
            self.report({"ERROR"}, f"{self._object_name} was removed while the texture was being made")
            return {"CANCELLED"}
        path, result = job.result
        try:
            mat = apply_caricature_texture(obj, job.staged, self._label, named_after=path)
        except MagicMirrorError as exc:
            job.discard()
            self.report({"ERROR"}, f"The caricature texture was not applied ({exc}); nothing changed")
            return {"CANCELLED"}
        image = mat.node_tree.nodes["Caricature"].image
        try:
            os.replace(job.staged, path)  # the material is made: now the texture file takes its (new) name
            image.filepath_raw = str(path)  # packed; the name on disk is the final one
        except OSError as exc:
            job.discard()
            self.report({"WARNING"}, f"The texture is applied (packed in the .blend) but {path} was not updated "
                                     f"({exc.strerror or exc}): bake uses the file, make the texture again")
        chosen = f" (nearest built-in style: {result.style})" if job.kwargs["style"] == "reference" else ""
        self.report({"INFO"}, f'"{mat.name}" on {obj.name}: style {job.kwargs["style"]}{chosen}, '
                              f'{result.texture.shape[0]} px, {result.timings.get("total_s", 0):.1f} s; saved {path}')
        return {"FINISHED"}


class MAGIC_MIRROR_PT_style(SidebarPanel, Panel):
    bl_label = "Style"
    bl_order = 10  # below the workflow

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        settings = getattr(context.scene, STYLE_SETTINGS)
        layout.prop(settings, "style")
        layout.prop(settings, "strength")
        if settings.style == "reference":
            layout.prop(settings, "reference")
        elif settings.style == "images":
            layout.prop(settings, "images_dir")
        layout.prop(settings, "size")
        layout.operator(MAGIC_MIRROR_OT_caricature_texture.bl_idname, icon="IMAGE_DATA")


classes = (MagicMirrorStyleSettings, MAGIC_MIRROR_OT_caricature_texture, MAGIC_MIRROR_PT_style)


def register() -> None:
    setattr(bpy.types.Scene, STYLE_SETTINGS, PointerProperty(type=MagicMirrorStyleSettings, name="Magic Mirror Style"))


def unregister() -> None:
    delattr(bpy.types.Scene, STYLE_SETTINGS)
