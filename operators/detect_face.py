"""``magic_mirror.detect_face``: run the face front-end on a photo the user picks and say what it found.

A quick check before enrolling: is the face found, how confident is the detector. The result is
reported in the status bar / Info log and kept on ``scene.magic_mirror.face_check`` for the
"Face Check" panel; optionally the photo with the landmarks drawn on it (the engine's overlay) is
shown in the scene as an image empty, "Face Check", upright and facing the Front view. One such
object and one image are reused by every check, so checking many photos does not clutter the file.
"""

import math
import os
import time

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy.types import Operator
from bpy_extras.io_utils import ImportHelper

from ..magic_mirror_addon.media_types import IMAGE_EXTENSIONS

IMAGE_GLOB = ";".join(f"*{e}" for e in IMAGE_EXTENSIONS)

OVERLAY_NAME = "Face Check"
OVERLAY_MAX_SIDE = 2048  # the overlay is for looking at: keep huge photos light in the .blend

_landmarker = None  # loading the two models costs ~0.1 s: keep one for the session


def _get_landmarker():
    global _landmarker
    if _landmarker is None:
        from ..magic_mirror_addon.face import FaceLandmarker

        _landmarker = FaceLandmarker()
    return _landmarker


def _summary(name: str, width: int, height: int, faces) -> str:
    if not faces:
        return (
            f"No face found in {name} ({width} x {height} px): try a sharper, well-lit photo "
            "where the face is large and seen from the front"
        )
    scores = ", ".join(f"{f.score:.2f}" for f in faces)
    noun = "face" if len(faces) == 1 else "faces (largest first)"
    return f"Found {len(faces)} {noun} in {name} ({width} x {height} px), detection score {scores}"


def _show_overlay(context, rgb):
    """Put ``rgb`` (the overlay picture) in the scene as the "Face Check" image empty (reused)."""
    import cv2  # bundled wheel (the engine's dependency)
    import numpy as np

    height, width = rgb.shape[:2]
    if max(width, height) > OVERLAY_MAX_SIDE:
        f = OVERLAY_MAX_SIDE / max(width, height)
        rgb = cv2.resize(rgb, (max(1, round(width * f)), max(1, round(height * f))), interpolation=cv2.INTER_AREA)
        height, width = rgb.shape[:2]
    image = bpy.data.images.get(OVERLAY_NAME)
    if image is not None and tuple(image.size) != (width, height):
        image.scale(width, height)
    if image is None:
        image = bpy.data.images.new(OVERLAY_NAME, width, height, alpha=False)
    rgba = np.ones((height, width, 4), np.float32)
    rgba[..., :3] = rgb[::-1] / np.float32(255.0)  # Blender's rows start at the bottom
    image.pixels.foreach_set(rgba.ravel())
    image.pack()  # saved inside the .blend, like any generated image

    obj = bpy.data.objects.get(OVERLAY_NAME)
    if obj is None or obj.type != "EMPTY":
        obj = bpy.data.objects.new(OVERLAY_NAME, None)
        obj.location = context.scene.cursor.location
        obj.rotation_euler = (math.pi / 2, 0.0, 0.0)  # upright, facing -Y: see it in the Front view
        obj.empty_display_size = 1.0  # the picture's longer side, in metres
    if context.scene not in obj.users_scene:
        (context.collection or context.scene.collection).objects.link(obj)
    obj.empty_display_type = "IMAGE"
    obj.data = image
    return obj


class MAGIC_MIRROR_OT_detect_face(Operator, ImportHelper):
    """Find the faces and their 468 landmarks in a photo, to check it before enrolling"""

    bl_idname = "magic_mirror.detect_face"
    bl_label = "Detect Face"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default=IMAGE_GLOB, options={"HIDDEN"})
    filter_image: BoolProperty(default=True, options={"HIDDEN"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN"})
    refine: BoolProperty(
        name="Refine Landmarks",
        description="Run a second landmark pass on a crop re-centred on the first pass's landmarks "
        "(steadier, as used for enrollment photos)",
        default=True,
    )
    show_overlay: BoolProperty(
        name="Show in Scene",
        description=f'Show the photo with the found landmarks drawn on it as the "{OVERLAY_NAME}" '
        "image empty (reused by every check), facing the Front view",
        default=True,
    )

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        check = context.scene.magic_mirror.face_check
        check.filepath = path
        check.faces.clear()
        check.image_size = (0, 0)
        check.error = ""
        if not self.filepath:
            return self._fail(check, "No photo chosen: pick the image to check in the file browser")
        try:
            from ..magic_mirror_addon.errors import MagicMirrorError
            from ..magic_mirror_addon.face import read_image
        except ImportError as exc:  # a bundled wheel failed to install or load
            return self._fail(check, f"Magic Mirror's engine cannot load ({exc}): reinstall the extension")
        try:
            start = time.perf_counter()
            rgb = read_image(path)
            faces = _get_landmarker().detect(rgb, refine=self.refine)
            check.elapsed_ms = (time.perf_counter() - start) * 1000.0
        except MagicMirrorError as exc:  # unreadable photo, missing or corrupt model file
            return self._fail(check, str(exc))

        height, width = rgb.shape[:2]
        check.image_size = (width, height)
        for face in faces:
            item = check.faces.add()
            item.score = face.score
            item.presence = face.presence
            item.bbox = [float(v) for v in face.bbox]
            item.landmark_count = len(face.landmarks)
        if self.show_overlay:
            from ..magic_mirror_addon.face.draw import draw_faces

            _show_overlay(context, draw_faces(rgb, faces))
        self.report({"INFO"} if faces else {"WARNING"}, _summary(os.path.basename(path), width, height, faces))
        return {"FINISHED"}

    def _fail(self, check, message: str) -> set[str]:
        check.error = message
        self.report({"ERROR"}, message)
        return {"CANCELLED"}


classes = (MAGIC_MIRROR_OT_detect_face,)
