"""``magic_mirror.bake_caricature``: the sidebar's Bake Caricature button. A tracked head (the
enrolled "<Name> Head" with the take keyed on its shape keys and transform) -> "<Name> Caricature".

What the bake makes (every datablock tagged with ``obj["magic_mirror_bake_id"]``):

- the object "<Name> Caricature": the caricature's own mesh (the head's topology and UVs) with 47
  shape keys (Basis = the translated neutral, 46 = the translated expressions, engine
  ``bake.rig.make_rig``), its own Action "<Name> Caricature Take" keying the 46 values per scene
  frame (copied from the head's keyed values at bake time: the caricature is self-contained and
  exports as it is), and its transform keyed per frame as the head's (same parent as the head);
- the corrective: a Mesh Cache modifier "Magic Mirror Corrective" (a PC2 file of the exact
  translator result per frame) over the rig; its Factor f gives rig + f (exact - rig): 1 the exact
  result, 0 the rig alone (hand-edit the shape keys there), linear in between;
- the material "<Name> Caricature" with the enrollment's caricature texture (when the enrollment
  has none yet: the head's photo material, with a warning), and eyeballs when available.

Re-baking the same head removes only what the earlier bake made (objects and datablocks with its
tag that nothing else uses) and builds the new one. Nothing else is changed. The earlier bake's PC2
file is kept until the .blend is saved without it (``delete_unused_caches`` on save): reverting an
unsaved re-bake must find the cache the saved file plays. Caches go in ``<name>_magic_mirror/``
beside the saved .blend, with relative paths, so the scene moves with its folder (package.py).
The engine part (``bake.pipeline.bake_take``: the rig and the streamed corrective, no Blender data)
runs in a worker thread in the UI (``BakeJob``; progress bar, Esc cancels and nothing is created)
and in the calling thread headless (scripts, tests). ``bake_caricature()`` is the same as a plain function.
"""

import time
import uuid
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, FloatProperty, PointerProperty
from bpy.types import Operator, Panel, PropertyGroup

from . import animation
from .common import ENROLLMENT_PROPERTY, SUBJECT_PROPERTY, load_image
from .head_object import new_head_object
from .jobs import BackgroundJob, ModalJobMixin
from .panels import SidebarPanel

BAKE_ID = "magic_mirror_bake_id"  # on every datablock a bake made
BAKE_SOURCE = "magic_mirror_bake_source"  # on the caricature: the head object it was baked from
BAKE_CACHE = "magic_mirror_bake_cache"  # on the caricature: the PC2 file (absolute path)
BAKE_STATS = "magic_mirror_rig_vs_exact_mm"  # on the caricature: mean distance rig alone vs exact
BAKE_TIMINGS = "magic_mirror_bake_timings"  # on the caricature: seconds of the engine part and the Blender part
CORRECTIVE = "Magic Mirror Corrective"
CARICATURE_TEXTURE = "caricature_texture.png"


from ..magic_mirror_addon.errors import MagicMirrorError
from ..magic_mirror_addon.translate.regions import REGIONS  # the translator's per-region strengths
from ..magic_mirror_addon.translate.smoothing import SMOOTH_MU


class BakeError(MagicMirrorError, RuntimeError):
    """The bake cannot run; the message says what to do."""


# ---- reading the tracked head ----------------------------------------------------------------

def tracked_head(obj):
    """The enrolled head ``obj`` is, or was baked from (a caricature), or None."""
    if obj is None:
        return None
    source = obj.get(BAKE_SOURCE)
    if source is not None and getattr(source, "type", None) == "MESH":
        obj = source
    if obj.type == "MESH" and obj.get(ENROLLMENT_PROPERTY) and obj.data.shape_keys is not None:
        return obj
    return None


def keyed_frames(head) -> tuple[int, int]:
    """First and last scene frame keyed on the head's shape keys (the take's range)."""
    curves = [fc for fc in animation.fcurves(head.data.shape_keys) if fc.data_path.startswith("key_blocks[")]
    if not curves:
        raise BakeError(f'"{head.name}" has no keyed expressions: track a video onto it first (Track)')
    lo = min(fc.range()[0] for fc in curves)
    hi = max(fc.range()[1] for fc in curves)
    return int(np.floor(lo + 1e-6)), int(np.ceil(hi - 1e-6))


def sample_weights(head, names: list[str], frames: np.ndarray) -> np.ndarray:
    """(F, 46) the head's shape-key values at the given frames (keyed curves; unkeyed keys keep
    their current value)."""
    keys = head.data.shape_keys.key_blocks
    out = np.zeros((len(frames), len(names)), np.float32)
    curves = {fc.data_path: fc for fc in animation.fcurves(head.data.shape_keys)}
    for j, name in enumerate(names):
        fc = curves.get(animation.shape_key_path(name))
        if fc is not None:
            out[:, j] = [fc.evaluate(float(f)) for f in frames]
        elif name in keys:
            out[:, j] = keys[name].value
    return out


def sample_transform(obj, frames: np.ndarray) -> dict[str, np.ndarray]:
    """data path -> (F, n) values of the object's keyed transform channels at the frames."""
    curves = {(fc.data_path, fc.array_index): fc for fc in animation.fcurves(obj)}
    paths = ["location", "scale", {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}
             .get(obj.rotation_mode, "rotation_euler")]
    out = {}
    for path in paths:
        current = list(getattr(obj, path))
        cols = []
        for i, value in enumerate(current):
            fc = curves.get((path, i))
            cols.append([fc.evaluate(float(f)) for f in frames] if fc is not None else [value] * len(frames))
        out[path] = np.asarray(cols, np.float32).T
    return out


def sample_gaze(obj, frames: np.ndarray) -> dict[str, np.ndarray]:
    """data path -> (F,) values of the object's keyed gaze properties (operators/eyes.py: GAZE_YAW,
    GAZE_PITCH, which its eyeballs' drivers read) at the frames; {} where none is keyed."""
    from .eyes import GAZE_PITCH, GAZE_YAW

    out = {}
    for prop in GAZE_YAW + GAZE_PITCH:
        fc = animation.find_fcurve(obj, f'["{prop}"]')
        if fc is not None:
            out[f'["{prop}"]'] = np.array([fc.evaluate(float(f)) for f in frames], np.float32)
    return out


# ---- the engine part -------------------------------------------------------------------------

class BakeJob(BackgroundJob):
    """The rig and the streamed corrective for one head's take: the engine's
    ``bake.pipeline.bake_take`` in a worker thread (no Blender data).

    ``progress``/``message`` for the UI, ``result`` (enrollment, rig, stats) or ``error`` when done;
    ``cancel()`` stops after the current chunk and removes the partial cache file."""

    thread_name = "magic-mirror-bake"

    def __init__(self, enrollment_dir: Path, weights: np.ndarray, first_frame: int, cache_path: Path,
                 strength: float = 1.0, region_strengths: dict | None = None, mu: float | None = None):
        super().__init__()
        self.enrollment_dir = Path(enrollment_dir)
        self.weights = weights
        self.first_frame = first_frame
        self.cache_path = Path(cache_path)
        self.strength = strength
        self.region_strengths = region_strengths
        self.mu = mu
        self.seconds = 0.0

    def work(self):
        from ..magic_mirror_addon.bake.pipeline import BakeSettings, bake_take

        def on_progress(fraction, message):
            self.progress, self.message = fraction, message

        settings = BakeSettings(self.strength, self.region_strengths, self.mu, self.cache_path, self.first_frame)
        result = bake_take(self.enrollment_dir, self.weights, settings, on_progress=on_progress,
                           should_cancel=self.cancelled)
        self.seconds = result.timings["total_s"]
        return result.enrollment, result.rig, result.stats


# ---- the Blender part ------------------------------------------------------------------------

def _tag(idblock, bake_id: str):
    idblock[BAKE_ID] = bake_id
    return idblock


def previous_bakes(head) -> list:
    """Caricature objects baked from ``head``."""
    return [o for o in bpy.data.objects if o.get(BAKE_SOURCE) is not None and o.get(BAKE_SOURCE) == head]


def remove_bake(caricature) -> None:
    """Remove what the bake of ``caricature`` made: its tagged objects, then its tagged datablocks
    that nothing uses any more, and its PC2 file: at once in an unsaved file, else when the .blend is
    next saved (delete_unused_caches). Untagged data is never touched."""
    bake_id = caricature.get(BAKE_ID)
    cache = caricature.get(BAKE_CACHE)
    if not bake_id:
        return
    for obj in [o for o in bpy.data.objects if o.get(BAKE_ID) == bake_id]:
        bpy.data.objects.remove(obj, do_unlink=True)
    for collection in (bpy.data.meshes, bpy.data.actions, bpy.data.materials, bpy.data.images):
        for block in [b for b in collection if b.get(BAKE_ID) == bake_id and b.users == 0]:
            collection.remove(block)
    if cache and not any(o.get(BAKE_CACHE) == cache for o in bpy.data.objects):
        if bpy.data.filepath:  # the saved .blend may still play it: deleted once it is saved without it
            _PENDING.add(str(Path(cache).resolve()))
        else:  # no saved file can play it
            Path(cache).unlink(missing_ok=True)


_PENDING: set[str] = set()  # caches of replaced bakes that the saved .blend may still play


def cache_folder(head) -> Path:
    """Where the corrective's PC2 file goes: "<name>_magic_mirror" beside the saved <name>.blend
    (a relative path: the scene moves with its folder), else the enrollment folder."""
    from .package import cache_dir_name

    if bpy.data.filepath:
        return Path(bpy.path.abspath("//")) / cache_dir_name(Path(bpy.data.filepath).stem)
    return Path(head[ENROLLMENT_PROPERTY])


def delete_unused_caches(blend_path: str | Path) -> list[Path]:
    """After ``blend_path`` is saved: delete the bake caches in its "<name>_magic_mirror" folder
    that no Mesh Cache modifier of the open file plays any more -> the deleted paths."""
    from .package import cache_dir_name, mesh_caches

    if not blend_path:
        return []
    folder = Path(blend_path).parent / cache_dir_name(Path(blend_path).stem)
    used = {p for _, _, p in mesh_caches()}
    candidates = {Path(p) for p in _PENDING} | (set(folder.glob("*-caricature-*.pc2")) if folder.is_dir() else set())
    gone = []
    for path in sorted(candidates):
        if path.resolve() not in used:
            path.unlink(missing_ok=True)
            gone.append(path)
        _PENDING.discard(str(path))
    return gone


def adopt_caches(blend_path: str | Path) -> list[Path]:
    """Before ``blend_path`` is saved: copy every bake cache that is not yet in its
    "<name>_magic_mirror" folder there (a bake made before the file was first saved keeps its cache
    in the enrollment folder) and point the modifier at it with a path relative to ``blend_path``,
    so the saved scene moves with its folder. Returns the copies made."""
    import os
    import shutil

    from .package import cache_dir_name

    if not blend_path:
        return []
    new_dir = Path(blend_path).absolute().parent
    folder = new_dir / cache_dir_name(Path(blend_path).stem)
    old_dir = Path(bpy.data.filepath).absolute().parent if bpy.data.filepath else None
    made = []
    for obj in bpy.data.objects:
        mod = obj.modifiers.get(CORRECTIVE) if obj.get(BAKE_ID) else None
        if mod is None or not mod.filepath or obj.library is not None:
            continue
        src = Path(bpy.path.abspath(mod.filepath)).resolve()
        if not src.is_file():
            continue
        dst = folder / src.name
        if src != dst.resolve():
            folder.mkdir(parents=True, exist_ok=True)
            if not dst.is_file():
                shutil.copy2(src, dst)
                made.append(dst)
        # relative to where Blender resolves it now: a Save As elsewhere rebases relative paths
        # from the old folder to the new one; an unsaved file has no old folder
        base = old_dir if old_dir is not None and old_dir != new_dir else new_dir
        mod.filepath = "//" + os.path.relpath(dst, base).replace(os.sep, "/")
        obj[BAKE_CACHE] = str(dst)
    return made


@bpy.app.handlers.persistent
def _on_save_pre(filepath, *_):
    from .package import saving_copy

    if not saving_copy():
        adopt_caches(filepath)


@bpy.app.handlers.persistent
def _on_save_post(filepath, *_):
    from .package import saving_copy

    if not saving_copy():
        delete_unused_caches(filepath or bpy.data.filepath)


def _key_series(id_data, paths: dict[str, np.ndarray], frames: np.ndarray, action_name: str, bake_id: str):
    """Key ``id_data``'s properties (data path -> (F,) or (F, n) values) on every frame, in a new
    Action named ``action_name``."""
    action = _tag(animation.new_action(id_data, action_name), bake_id)
    frames = np.asarray(frames, np.float32)
    for path, values in paths.items():
        animation.key_values(id_data, path, frames, np.asarray(values, np.float32))
    return action


def _caricature_material(label: str, enrollment_dir: Path, head, bake_id: str):
    """(material, warning or None): the caricature material the head shows (its active slot, else
    its last caricature slot: the latest style run), shared; else a new one from the enrollment's
    newest caricature texture file; else the head's own photo material."""
    def is_caricature(mat):
        return mat is not None and mat.node_tree is not None and getattr(
            mat.node_tree.nodes.get("Caricature"), "image", None) is not None

    if is_caricature(head.active_material):
        return head.active_material, None
    shown = [s.material for s in head.material_slots if is_caricature(s.material)]
    if shown:
        return shown[-1], None
    from ..magic_mirror_addon.caricature_texture.pipeline import latest_texture

    path = latest_texture(enrollment_dir)
    if path is None:
        photo = head.active_material
        return photo, (f"{enrollment_dir} has no caricature texture yet: the caricature uses the photo "
                       f"material {photo.name!r} (make the caricature texture, then bake again)" if photo else
                       f"{enrollment_dir} has no caricature texture: the caricature has no material")
    from .caricature_texture import caricature_material, style_label

    name = " ".join(x for x in (f"{label} Caricature", style_label(path)) if x)
    image = _tag(load_image(path, name), bake_id)
    mat = _tag(caricature_material(name, image), bake_id)
    return mat, None


def _add_eyes(obj, context, bake_id: str, iris_rgb=None) -> list:
    """The eyeballs and the mouth interior on the caricature (placed on its own Basis), tagged."""
    from .eyes import add_eyes_and_mouth

    parts = list(add_eyes_and_mouth(obj, context, iris_rgb=iris_rgb).values())
    for part in parts:
        _tag(part, bake_id)
        data = getattr(part, "data", None)
        if data is not None:
            _tag(data, bake_id)
            for mat in getattr(data, "materials", ()):
                if mat is not None and mat.users == 1:  # made for this part, not shared
                    _tag(mat, bake_id)
    return parts


def build_caricature(context, head, job: BakeJob, frames: np.ndarray, bake_id: str) -> tuple[object, list[str]]:
    """Write the finished job into Blender: the object, its rig, keys, corrective, material, eyes.
    Returns (object, warnings)."""
    from ..magic_mirror_addon.head import load_head
    from ..magic_mirror_addon.head.blender_mesh import head_mesh_data

    e, caric, stats = job.result
    label = head.get(SUBJECT_PROPERTY) or head.name.removesuffix(" Head")
    warnings = []
    data = head_mesh_data(load_head(), caric.neutral, caric.deltas, caric.names)
    obj = new_head_object(data, f"{label} Caricature", context, key_set_name=f"{label} Caricature Expressions")
    _tag(obj, bake_id)
    _tag(obj.data, bake_id)
    obj[BAKE_SOURCE] = head
    obj[BAKE_CACHE] = str(stats.path)
    obj[BAKE_STATS] = stats.rig_vs_exact_mm
    obj["magic_mirror_frames"] = stats.frames
    obj["magic_mirror_strength"] = caric.strength
    obj["magic_mirror_region_strengths"] = dict(caric.region_strengths or {})
    obj[SUBJECT_PROPERTY] = label
    obj[ENROLLMENT_PROPERTY] = head[ENROLLMENT_PROPERTY]

    # the take: shape-key values and the transform, keyed per frame as on the head
    key_paths = {animation.shape_key_path(n): job.weights[:, j] for j, n in enumerate(caric.names)}
    _key_series(obj.data.shape_keys, key_paths, frames, f"{label} Caricature Take", bake_id)
    obj.parent = head.parent
    obj.parent_type = head.parent_type
    obj.matrix_parent_inverse = head.matrix_parent_inverse.copy()
    obj.rotation_mode = head.rotation_mode
    transform = sample_transform(head, frames)
    for path, values in transform.items():
        setattr(obj, path, values[0].tolist())
    gaze = sample_gaze(head, frames)  # the caricature's eyeballs follow the head's tracked gaze
    for path, values in gaze.items():
        obj[path[2:-2]] = float(values[0])
    if any(fc for fc in animation.fcurves(head)):
        _key_series(obj, {**transform, **gaze}, frames, f"{label} Caricature Motion", bake_id)

    # the corrective: rig + factor * (exact - rig)
    mod = obj.modifiers.new(CORRECTIVE, "MESH_CACHE")
    mod.cache_format = "PC2"
    mod.filepath = bpy.path.relpath(str(stats.path)) if bpy.data.filepath else str(stats.path)
    mod.deform_mode = "OVERWRITE"
    mod.time_mode = "FRAME"
    mod.play_mode = "SCENE"
    mod.frame_start = float(frames[0])
    mod.interpolation = "LINEAR"
    mod.factor = 1.0

    mat, warning = _caricature_material(label, e.path, head, bake_id)
    if mat is not None:
        obj.data.materials.append(mat)
    if warning:
        warnings.append(warning)
    iris = getattr(e, "iris_rgb", None)
    _add_eyes(obj, context, bake_id, None if iris is None else tuple(int(c) for c in np.asarray(iris).ravel()[:3]))
    return obj, warnings


def prepare(head, strength: float = 1.0, region_strengths: dict | None = None, mu: float | None = None):
    """(job, frames, bake_id) for ``head``: the keyed weights read, the cache path chosen."""
    from ..magic_mirror_addon.head import load_head

    names = list(load_head().expression_names)
    first, last = keyed_frames(head)
    frames = np.arange(first, last + 1)
    weights = sample_weights(head, names, frames)
    bake_id = uuid.uuid4().hex[:12]
    cache = cache_folder(head) / f"{bpy.path.clean_name(head.name)}-caricature-{bake_id}.pc2"
    job = BakeJob(Path(head[ENROLLMENT_PROPERTY]), weights, first, cache, strength, region_strengths, mu)
    return job, frames, bake_id


STAGE_LIGHT = "Magic Mirror Key Light"
STAGE_WORLD = "Magic Mirror World"
STAGE_TAG = "magic_mirror_stage"


def hide_source(head) -> None:
    """The source head and its eyes and mouth hidden in the viewport and the render (kept: the
    take's keys live on it; unhide it in the outliner), so it does not overlap the caricature."""
    for o in [head] + list(head.children_recursive):
        try:
            o.hide_set(True)
        except RuntimeError:  # not in the view layer
            pass
        o.hide_render = True


STAGE_CAMERA = "Magic Mirror Camera"
STAGE_LENS_MM = 50.0


def frame_camera(context, caricature):
    """A camera "Magic Mirror Camera" for a scene that has none (a take keyed from a CSV, or Track
    without its camera): in front of the caricature's face (its -Y) at the distance where a 50 mm
    lens shows its bounding box at ~85 % of the frame's height, made the scene camera. Returns it."""
    from mathutils import Vector

    scene = context.scene
    context.view_layer.update()
    corners = [caricature.matrix_world @ Vector(c) for c in caricature.bound_box]
    centre = sum(corners, Vector()) / 8.0
    size = max(max(c[i] for c in corners) - min(c[i] for c in corners) for i in (0, 2))
    front = (caricature.matrix_world.to_3x3() @ Vector((0.0, -1.0, 0.0))).normalized()
    data = bpy.data.cameras.new(STAGE_CAMERA)
    data.lens, data.sensor_width, data.sensor_fit = STAGE_LENS_MM, 36.0, "AUTO"
    data.clip_start, data.clip_end = 0.01, 100.0
    cam = bpy.data.objects.new(STAGE_CAMERA, data)
    cam[STAGE_TAG] = "camera"
    scene.collection.objects.link(cam)
    fit = min(1.0, scene.render.resolution_y / max(scene.render.resolution_x, 1))   # the frame's height over the sensor's
    cam.location = centre + front * (size / 0.85) * STAGE_LENS_MM / (36.0 * fit)
    cam.rotation_euler = (-front).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    return cam


FACTORY_LIGHT_LOCATION = (4.0762, 1.0055, 5.9039)   # the factory startup scene's point light "Light", 1000 W


def _is_factory_light(obj) -> bool:
    """The factory startup scene's "Light" (a 1000 W point light at its place), untouched."""
    from mathutils import Vector

    data = getattr(obj, "data", None)
    return (obj.type == "LIGHT" and obj.name.split(".")[0] == "Light" and data.type == "POINT"
            and abs(data.energy - 1000.0) < 1e-3
            and (obj.matrix_world.translation - Vector(FACTORY_LIGHT_LOCATION)).length < 0.01)


def _is_factory_cube(obj) -> bool:
    """The factory startup scene's "Cube" (2 m, 8 vertices, at the origin), untouched."""
    import numpy as np

    if obj.type != "MESH" or obj.name.split(".")[0] != "Cube" or len(obj.data.vertices) != 8:
        return False
    co = np.array([obj.matrix_world @ v.co for v in obj.data.vertices])
    return bool(np.allclose(np.abs(co), 1.0, atol=1e-4))


def _encloses(obj, points) -> bool:
    from mathutils import Vector

    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    lo = [min(c[i] for c in corners) for i in range(3)]
    hi = [max(c[i] for c in corners) for i in range(3)]
    return any(all(lo[i] - 1e-4 <= p[i] <= hi[i] + 1e-4 for i in range(3)) for p in points)


def clear_view(context, points, keep=(), hide_lights: bool = True) -> list[str]:
    """The factory startup scene's cube and (with ``hide_lights``) light hidden (viewport and render; kept in the file:
    unhide them in the outliner), so the result does not depend on the startup scene: the cube
    holds the origin, where the take camera sits, and with it the face (it shuts out the world and
    the key light); the 1000 W light would outshine the key light. Any other mesh whose bounding
    box holds one of ``points`` (the camera, the face) is the user's (a set, a room) and only named
    in a warning. Objects in ``keep``, their children and the add-on's own are never touched.
    Returns the warnings."""
    context.view_layer.update()
    kept = set()
    for o in keep:
        if o is not None:
            kept |= {o.name} | {c.name for c in o.children_recursive}
    hidden, enclosing = [], []
    for o in context.scene.objects:
        if o.name in kept or o.get(STAGE_TAG) or o.hide_render or o.get(BAKE_SOURCE) is not None:
            continue
        if (hide_lights and _is_factory_light(o)) or (_is_factory_cube(o) and _encloses(o, points)):
            try:
                o.hide_set(True)
            except RuntimeError:   # not in the view layer
                pass
            o.hide_render = True
            hidden.append(o.name)
        elif o.type == "MESH" and _encloses(o, points):
            enclosing.append(o.name)
    out = []
    if hidden:
        why = "the cube enclosed the camera and the face" + (
            ", the light would outshine the caricature's key light" if hide_lights else "")
        out.append(f"hid the startup scene's {', '.join(repr(n) for n in hidden)} (kept; unhide in the outliner): {why}")
    if enclosing:
        out.append(f"{', '.join(repr(n) for n in enclosing)} enclose the camera or the caricature and may block its "
                   "view or light: hide them for a clear render")
    return out


def stage(context, caricature) -> list[str]:
    """A light and world of the add-on's own, so the caricature renders lit whatever the scene
    held: an area key light 1 m from the face toward the scene camera (``frame_camera`` adds one
    framing the face where the scene has none),
    30 degrees up and to the side, aimed at the caricature; a neutral grey world. Made once per
    scene and reused by later bakes; the scene's earlier world is kept (fake user). What would
    block the view or outshine the key light is hidden (``clear_view``). Returns its warnings."""
    from mathutils import Vector

    scene = context.scene
    context.view_layer.update()
    centre = caricature.matrix_world @ (sum((Vector(c) for c in caricature.bound_box), Vector()) / 8.0)
    cam = scene.camera if scene.camera is not None else frame_camera(context, caricature)
    towards = (cam.matrix_world.translation - centre) if cam is not None else Vector((0.0, -1.0, 0.0))
    if towards.length < 1e-6:
        towards = Vector((0.0, -1.0, 0.0))
    towards.normalize()
    side = towards.cross(Vector((0.0, 0.0, 1.0)))
    if side.length < 1e-6:
        side = Vector((1.0, 0.0, 0.0))
    side.normalize()
    where = centre + 1.0 * (0.75 * towards + 0.45 * side + 0.5 * Vector((0.0, 0.0, 1.0))).normalized()
    light = next((o for o in scene.objects if o.get(STAGE_TAG) == "light"), None)
    if light is None:
        data = bpy.data.lights.new(STAGE_LIGHT, "AREA")
        # ~3 W/m^2 on the face at 1 m (P / pi for an area light): skin about mid-grey; 60 W burnt it white
        data.energy, data.size = 10.0, 0.6
        light = bpy.data.objects.new(STAGE_LIGHT, data)
        light[STAGE_TAG] = "light"
        scene.collection.objects.link(light)
    light.location = where
    light.rotation_euler = (centre - where).to_track_quat("-Z", "Y").to_euler()
    world = bpy.data.worlds.get(STAGE_WORLD)
    if world is None:
        world = bpy.data.worlds.new(STAGE_WORLD)
        world.color = (0.18, 0.19, 0.21)
        if world.node_tree is None:
            world.use_nodes = True
        bg = next((n for n in world.node_tree.nodes if n.type == "BACKGROUND"), None)
        if bg is not None:
            bg.inputs["Color"].default_value = (0.18, 0.19, 0.21, 1.0)
            bg.inputs["Strength"].default_value = 1.0
    if scene.world is not None and scene.world != world:
        scene.world.use_fake_user = True   # the scene's own world stays in the file
    scene.world = world
    points = [centre] + ([cam.matrix_world.translation.copy()] if cam is not None else [])
    return clear_view(context, points, keep=[caricature, cam, caricature.get(BAKE_SOURCE)])


def finish(context, head, job: BakeJob, frames, bake_id):
    """Replace the earlier bakes of ``head`` with the finished job's result -> (object, warnings)."""
    t0 = time.perf_counter()
    for old in previous_bakes(head):
        remove_bake(old)
    try:
        obj, warnings = build_caricature(context, head, job, frames, bake_id)
    except BaseException:
        Path(job.result[2].path).unlink(missing_ok=True)
        raise
    hide_source(head)
    warnings = warnings + stage(context, obj)
    obj[BAKE_TIMINGS] = {"engine_s": job.seconds, "blender_s": time.perf_counter() - t0}
    return obj, warnings


def bake_caricature(context, head, strength: float = 1.0, region_strengths: dict | None = None,
                    mu: float | None = None):
    """Bake in the calling thread (scripts, tests) -> (object, warnings, stats)."""
    job, frames, bake_id = prepare(head, strength, region_strengths, mu)
    job.run()
    if job.error is not None:
        raise job.error
    obj, warnings = finish(context, head, job, frames, bake_id)
    return obj, warnings, job.result[2]


def region_strengths_of(settings) -> dict[str, float]:
    return {r: float(getattr(settings, f"region_{r}")) for r in REGIONS if abs(getattr(settings, f"region_{r}") - 1.0) > 1e-6}


class MagicMirrorBakeSettings(PropertyGroup):
    """The bake's exaggeration settings (``scene.magic_mirror_bake``), shown in the Bake panel."""

    strength: FloatProperty(name="Strength", default=1.0, min=0.0, max=2.0,
                            description="Exaggeration: 0 the person's own face, 1 the translator, above 1 stronger")
    smoothing: FloatProperty(name="Smoothing", default=SMOOTH_MU, min=0.0, max=100.0, precision=3,
                             description="Temporal smoothing of the caricature in the translator's latent space "
                             "(mu of the paper's smoothing, in the translator's units; 0: off)")
    show_regions: BoolProperty(name="Regions", default=False)
    region_nose: FloatProperty(name="Nose", default=1.0, min=0.0, max=2.0)
    region_chin_jaw: FloatProperty(name="Chin and Jaw", default=1.0, min=0.0, max=2.0)
    region_forehead: FloatProperty(name="Forehead", default=1.0, min=0.0, max=2.0)
    region_ears: FloatProperty(name="Ears", default=1.0, min=0.0, max=2.0)
    region_eyes: FloatProperty(name="Eyes", default=1.0, min=0.0, max=2.0)
    region_mouth: FloatProperty(name="Mouth", default=1.0, min=0.0, max=2.0)


class MAGIC_MIRROR_OT_bake_caricature(ModalJobMixin, Operator):
    """Bake the tracked performance to an animated caricature object you can edit and render"""

    bl_idname = "magic_mirror.bake_caricature"
    bl_label = "Bake Caricature"
    bl_description = "Bake the tracked performance to an animated caricature object you can edit and render"
    bl_options = {"REGISTER", "UNDO"}

    strength: FloatProperty(name="Strength", default=-1.0, min=-1.0, max=2.0,
                            description="Exaggeration (negative: the scene's Bake settings)")

    @classmethod
    def poll(cls, context):
        if tracked_head(context.active_object) is None:
            cls.poll_message_set("Select an enrolled, tracked head (Enroll, then Track)")
            return False
        return True

    def execute(self, context):
        head = tracked_head(context.active_object)
        settings = context.scene.magic_mirror_bake
        strength = settings.strength if self.strength < 0 else self.strength
        try:
            self._job, self._frames, self._bake_id = prepare(head, strength, region_strengths_of(settings),
                                                             settings.smoothing)
        except BakeError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        except ImportError as exc:
            self.report({"ERROR"}, f"Magic Mirror's engine cannot load ({exc}): reinstall the extension")
            return {"CANCELLED"}
        except MagicMirrorError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._head_name = head.name
        return self.run_job(context, self._job)

    def _finish(self, context):
        job = self._job
        failed = self._job_failed("Bake cancelled; nothing was changed", (OSError,))  # OSError: e.g. the disk is full
        if failed:
            return failed
        head = bpy.data.objects.get(self._head_name)
        if head is None:
            Path(job.result[2].path).unlink(missing_ok=True)
            self.report({"ERROR"}, "The head was deleted during the bake; nothing was made")
            return {"CANCELLED"}
        obj, warnings = finish(context, head, job, self._frames, self._bake_id)
        for w in warnings:
            self.report({"WARNING"}, w)
        stats = job.result[2]
        self.report({"INFO"}, f'Baked "{obj.name}": {stats.frames} frames, rig alone vs exact '
                              f'{stats.rig_vs_exact_mm:.2f} mm mean (the corrective adds the difference)')
        return {"FINISHED"}


class MAGIC_MIRROR_PT_bake(SidebarPanel, Panel):
    bl_label = "Bake Caricature"
    bl_parent_id = "MAGIC_MIRROR_PT_workflow"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.magic_mirror_bake
        col = layout.column(align=True)
        col.prop(settings, "strength", slider=True)
        col.prop(settings, "smoothing")
        box = layout.box()
        box.prop(settings, "show_regions", icon="TRIA_DOWN" if settings.show_regions else "TRIA_RIGHT", emboss=False)
        if settings.show_regions:
            sub = box.column(align=True)
            for r in REGIONS:
                sub.prop(settings, f"region_{r}", slider=True)
        layout.operator("magic_mirror.bake_caricature", text="Bake Again" if _active_caricature(context) else "Bake",
                        icon="SHAPEKEY_DATA")
        obj = _active_caricature(context)
        if obj is not None:
            mod = obj.modifiers.get(CORRECTIVE)
            if mod is not None:
                layout.prop(mod, "factor", text="Corrective", slider=True)
            layout.label(text=f"Rig alone vs exact: {obj.get(BAKE_STATS, 0.0):.2f} mm", icon="INFO")


def _active_caricature(context):
    obj = context.active_object
    return obj if obj is not None and obj.get(BAKE_ID) and obj.get(BAKE_SOURCE) is not None else None


classes = (MagicMirrorBakeSettings, MAGIC_MIRROR_OT_bake_caricature, MAGIC_MIRROR_PT_bake)


def register() -> None:
    bpy.types.Scene.magic_mirror_bake = PointerProperty(type=MagicMirrorBakeSettings, name="Magic Mirror Bake")
    bpy.app.handlers.save_pre.append(_on_save_pre)
    bpy.app.handlers.save_post.append(_on_save_post)


def unregister() -> None:
    for handlers, name in ((bpy.app.handlers.save_pre, "_on_save_pre"), (bpy.app.handlers.save_post, "_on_save_post")):
        for handler in [h for h in handlers if getattr(h, "__name__", "") == name]:
            handlers.remove(handler)
    del bpy.types.Scene.magic_mirror_bake
