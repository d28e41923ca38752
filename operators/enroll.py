"""``magic_mirror.enroll``: the sidebar's Enroll button. Photos (or a head-turn video) of one person
-> an enrollment folder (engine: ``magic_mirror_addon.enroll.run_enrollment``) -> "<Name> Head".

The head object: the person's neutral mesh with the template's hm08 quads and UVs, 47 shape keys
(Basis + the 46 expressions, named as in the head model), a material "<Name> Photo" with the photo
texture (packed into the .blend), eyeballs and a mouth interior as children (operators/eyes.py), and the enrollment folder's path in
``obj["magic_mirror_enrollment"]`` for Track and Bake. Existing objects, meshes, materials and
images are never overwritten (Blender gives new datablocks unique ".001" names; the enrollment
folder gets a "-2", "-3"... suffix when the name is taken).

Picking an ``enrollment.npz`` (or a folder holding one) in the file browser builds the head from an
existing enrollment without running it again. The work lives in plain functions
(``enroll_files``, ``build_head_object``) that tests and scripts call directly; the operator only
wraps them with the file browser, the progress bar and the reports. In the UI the enrollment runs
in a worker thread (``EnrollJob``, engine only, no Blender data) while a timer-driven modal
handler updates the progress bar and the status text; Esc cancels (nothing is written). Without
an event loop (``bpy.app.background``: scripts, tests) it runs in the calling thread.
"""

import re
from pathlib import Path

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, IntProperty, StringProperty
from bpy.types import Operator, OperatorFileListElement

from ..magic_mirror_addon import media_types as media
from ..magic_mirror_addon.errors import EnrollmentError, MagicMirrorError
from .common import ENROLLMENT_PROPERTY, SUBJECT_PROPERTY, load_image, textured_material
from .head_object import new_head_object
from .jobs import BackgroundJob, ModalJobMixin

IMAGE_EXTENSIONS = set(media.IMAGE_EXTENSIONS)
VIDEO_EXTENSIONS = set(media.VIDEO_EXTENSIONS)
ENROLLMENT_FILE = "enrollment.npz"
FILTER_GLOB = ";".join(f"*{e}" for e in sorted(IMAGE_EXTENSIONS | VIDEO_EXTENSIONS)) + f";{ENROLLMENT_FILE}"

class EnrollInputError(MagicMirrorError, ValueError):
    """The chosen files cannot be enrolled; the message says what to pick instead."""


def _safe_name(name: str) -> str:
    clean = re.sub(r"[^\w\- ]+", "_", name.strip()).strip(" ._")
    return clean or "Subject"


def default_enrollment_root() -> Path:
    """Where enrollments go when the user gives no folder: beside the saved .blend
    ("//Magic Mirror/"), else the extension's user folder (kept across sessions)."""
    if bpy.data.filepath:
        return Path(bpy.path.abspath("//")) / "Magic Mirror"
    package = __package__.rpartition(".")[0] if __package__ else ""
    try:
        return Path(bpy.utils.extension_path_user(package, path="enrollments", create=True))
    except (ValueError, TypeError, AttributeError):  # not installed as an extension (e.g. a dev checkout)
        return Path(bpy.utils.user_resource("DATAFILES", path="magic_mirror/enrollments", create=True))


def unique_folder(root: Path, name: str) -> Path:
    """``root/name``, or ``root/name-2``, ``-3``... : the first that does not exist or is empty."""
    base = root / _safe_name(name)
    candidate, k = base, 1
    while candidate.exists() and (not candidate.is_dir() or any(candidate.iterdir())):
        k += 1
        candidate = base.with_name(f"{base.name}-{k}")
    return candidate


def split_inputs(paths: list[Path]) -> tuple[list[Path], Path | None, Path | None]:
    """(photos, video, existing enrollment folder) from the files the user picked."""
    photos, videos, existing = [], [], []
    for p in paths:
        ext = p.suffix.lower()
        if p.is_dir() and (p / ENROLLMENT_FILE).is_file():
            existing.append(p)
        elif p.name == ENROLLMENT_FILE:
            existing.append(p.parent)
        elif ext in VIDEO_EXTENSIONS:
            videos.append(p)
        elif ext in IMAGE_EXTENSIONS:
            photos.append(p)
        elif p.is_dir():
            raise EnrollInputError(f"{p} is a folder without {ENROLLMENT_FILE}: select the photos inside it")
        else:
            raise EnrollInputError(f"{p.name} is neither a photo nor a video ({', '.join(sorted(IMAGE_EXTENSIONS))}; "
                                   f"{', '.join(sorted(VIDEO_EXTENSIONS))})")
    if existing and (photos or videos or len(existing) > 1):
        raise EnrollInputError(f"pick either one existing {ENROLLMENT_FILE} or new photos / a video, not both")
    if len(videos) > 1:
        raise EnrollInputError(f"pick one video at a time (got {len(videos)}: {', '.join(v.name for v in videos)})")
    if not (photos or videos or existing):
        raise EnrollInputError("no files chosen: select a few photos of the person (or one video) in the file browser")
    return photos, (videos[0] if videos else None), (existing[0] if existing else None)


def _engine():
    from ..magic_mirror_addon import enroll, head

    return enroll, head


def enroll_files(paths: list[Path], out_dir: Path, views: int = 5, on_progress=None, should_cancel=None, **kwargs):
    """Run (or, for an existing enrollment, load) the enrollment of the given files -> Enrollment."""
    enroll, _ = _engine()
    photos, video, existing = split_inputs([Path(p) for p in paths])
    if existing is not None:
        return enroll.load_enrollment(existing)
    return enroll.run_enrollment(photos, Path(out_dir), video=video, views=views, on_progress=on_progress,
                                 should_cancel=should_cancel, **kwargs)


class EnrollJob(BackgroundJob):
    """One enrollment (``enroll_files``) that a modal operator runs in a worker thread and polls.

    The worker touches no Blender data; ``progress`` / ``message`` are written by the engine's
    progress callback, ``result`` (an Enrollment) or ``error`` (the exception) when it ends.
    ``cancel()`` makes the engine stop at its next check and write nothing.
    ``run()`` does the same work in the calling thread (no event loop: scripts, tests).
    """

    thread_name = "magic-mirror-enroll"

    def __init__(self, paths: list[Path], out_dir: Path, **kwargs):
        super().__init__()
        self.paths = [Path(p) for p in paths]
        self.out_dir = Path(out_dir)
        self.kwargs = kwargs

    def work(self):
        return enroll_files(self.paths, self.out_dir, on_progress=self._on_progress, should_cancel=self.cancelled,
                            **self.kwargs)


def build_head_object(enrollment, name: str, context=None, head=None):
    """Create "<name> Head" from an Enrollment: mesh (hm08 quads), UVs, Basis + 46 shape keys, the
    head model's vertex groups, the "<name> Photo" material, the enrollment path as a custom
    property, and as children the eyeballs (the photos' iris colour) and the mouth interior
    (operators/eyes.py). Linked into the active collection, selected and made active. Returns the
    head object.

    What can fail before the object exists (a shape mismatch, a missing or unreadable texture) is
    checked first; on an error nothing new is left in the file (EnrollmentError)."""
    import numpy as np

    from ..magic_mirror_addon.head.blender_mesh import head_mesh_data

    if head is None:
        _, head_module = _engine()
        head = head_module.load_head()
    context = context or bpy.context
    neutral = np.asarray(enrollment.neutral, np.float32)
    deltas = np.asarray(enrollment.expression_deltas, np.float32)
    names = list(enrollment.expression_names)
    n_vertices = len(head.vertices)
    if neutral.shape != (n_vertices, 3):
        raise EnrollmentError(f"{enrollment.path}: the neutral has {neutral.shape[0]} vertices, the head model "
                         f"{n_vertices}: this enrollment was made with another head model, enroll again")
    if deltas.shape != (len(names), n_vertices, 3):
        raise EnrollmentError(f"{enrollment.path}: expression deltas {deltas.shape} do not match "
                         f"{len(names)} names and {n_vertices} vertices: enroll again")
    if names != list(head.expression_names):
        raise EnrollmentError(f"{enrollment.path}: expression names differ from the head model's: enroll again")

    label = name.strip() or "Subject"
    data = head_mesh_data(head, neutral, deltas, names)
    photo = load_image(enrollment.photo_texture_path, f"{label} Photo")
    albedo = None
    try:
        albedo_path = getattr(enrollment, "albedo_texture_path", None)
        albedo = load_image(albedo_path, f"{label} Albedo") if albedo_path and Path(albedo_path).is_file() else None
        # the unlit albedo beside the photo, ready to swap in
        material = textured_material(f"{label} Photo", photo, "Photo", 0.55,
                                     spare={"Albedo (unlit)": albedo} if albedo is not None else None)
    except BaseException:
        for image in (photo, albedo):
            if image is not None:
                bpy.data.images.remove(image)
        raise
    obj = new_head_object(data, f"{label} Head", context, key_set_name=f"{label} Expressions")
    obj.data.materials.append(material)
    obj[ENROLLMENT_PROPERTY] = str(Path(enrollment.path).resolve())
    obj[SUBJECT_PROPERTY] = label
    from .eyes import add_eyes_and_mouth

    try:
        add_eyes_and_mouth(obj, context, head=head, iris_rgb=getattr(enrollment, "iris_rgb", None),
                           eyeball_centers=getattr(enrollment, "eyeball_centers", None),
                           eyeball_radius=getattr(enrollment, "eyeball_radius", None))
    except BaseException:
        mesh = obj.data
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
        bpy.data.materials.remove(material)
        for image in (photo, albedo):
            if image is not None:
                bpy.data.images.remove(image)
        raise
    from ..magic_mirror_addon.caricature_texture.pipeline import latest_texture

    caricature = latest_texture(enrollment.path)
    if caricature is not None:  # made earlier by the Style panel or the `texture` command (the newest)
        from .caricature_texture import apply_caricature_texture

        apply_caricature_texture(obj, caricature, label)
    return obj


def report_lines(enrollment) -> list[tuple[str, str]]:
    """(level, message) for the UI: skipped / rejected views and the pipeline's warnings."""
    report = getattr(enrollment, "report", None) or {}
    lines = []
    for view in report.get("views", []):
        if view.get("status") == "rejected":
            lines.append(("WARNING", f"skipped {view.get('source') or view.get('file')}: {view.get('reason')}"))
    for warning in report.get("warnings", []):
        lines.append(("WARNING", str(warning)))
    return lines


class MAGIC_MIRROR_OT_enroll(ModalJobMixin, Operator):
    """Build the person's head from a few neutral photos from different views (or one video of them
    turning their head): 47 shape keys, UVs and a photo texture"""

    bl_idname = "magic_mirror.enroll"
    bl_label = "Enroll"
    bl_description = ("Build the person's head from a few neutral photos from different views (or one video "
                      "of them turning their head): 47 shape keys, UVs and a photo texture")
    bl_options = {"REGISTER", "UNDO"}

    files: CollectionProperty(type=OperatorFileListElement, options={"HIDDEN", "SKIP_SAVE"})
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    filepath: StringProperty(subtype="FILE_PATH", options={"HIDDEN", "SKIP_SAVE"})
    filter_glob: StringProperty(default=FILTER_GLOB, options={"HIDDEN"})
    filter_image: BoolProperty(default=True, options={"HIDDEN"})
    filter_movie: BoolProperty(default=True, options={"HIDDEN"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN"})

    subject_name: StringProperty(
        name="Name", default="Subject",
        description='Name of the person: the object is "<Name> Head", the folder "<Name>"',
    )
    views: IntProperty(
        name="Views", default=5, min=1, max=12,
        description="How many views to pick from a video (spread of yaw and pitch, sharp, neutral)",
    )
    output_dir: StringProperty(
        name="Enrollments Folder", subtype="DIR_PATH", default="",
        description='Folder for the enrollment (a "<Name>" folder is made in it, never overwritten). '
        'Empty: "Magic Mirror" beside the saved .blend, else the extension\'s user folder',
    )
    texture_size: EnumProperty(
        name="Texture Size",
        items=[("512", "512", "512 x 512"), ("1024", "1024", "1024 x 1024"), ("2048", "2048", "2048 x 2048")],
        default="1024",
    )
    refine: BoolProperty(
        name="Refine Shape", default=True,
        description="Multi-view refinement after the model fit (photo consistency, bundle adjustment, "
        "Laplacian deformation); off: the head model's fit only (faster)",
    )

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "subject_name")
        layout.prop(self, "views")
        layout.prop(self, "texture_size")
        layout.prop(self, "refine")
        layout.prop(self, "output_dir")

    def _chosen_paths(self) -> list[Path]:
        directory = bpy.path.abspath(self.directory) if self.directory else ""
        names = [f.name for f in self.files if f.name]
        if names:
            return [Path(directory) / n for n in names]
        if self.filepath:
            return [Path(bpy.path.abspath(self.filepath))]
        if directory:
            return [Path(directory)]
        return []

    def execute(self, context):
        name = self.subject_name.strip() or "Subject"
        try:
            paths = self._chosen_paths()
            split_inputs(paths)  # clear message before any work
        except EnrollInputError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        try:
            _engine()
        except ImportError as exc:
            self.report({"ERROR"}, f"Magic Mirror's engine cannot load ({exc}): reinstall the extension")
            return {"CANCELLED"}
        root = Path(bpy.path.abspath(self.output_dir)) if self.output_dir else default_enrollment_root()
        self._name = name
        return self.run_job(context, EnrollJob(paths, unique_folder(root, name), views=self.views, refine=self.refine,
                                               texture_size=int(self.texture_size)))

    def _finish(self, context):
        job = self._job
        failed = self._job_failed("Enrollment cancelled; nothing was written")
        if failed:
            return failed
        try:
            obj = build_head_object(job.result, self._name, context)
        except MagicMirrorError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for level, message in report_lines(job.result):
            self.report({level}, message)
        used = (job.result.report or {}).get("views_used", len(job.result.cameras))
        self.report({"INFO"}, f'Enrolled "{obj.name}" from {used} view(s); enrollment saved in {job.result.path}')
        return {"FINISHED"}


classes = (MAGIC_MIRROR_OT_enroll,)
