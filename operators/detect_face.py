"""``magic_mirror.detect_face``: run the face front-end on a photo the user picks and say what it found.

A quick check before enrolling: is the face found, how confident is the detector. The result is
reported in the status bar / Info log and kept on ``scene.magic_mirror.face_check`` for the
"Face Check" panel.
"""

from __future__ import annotations

import os
import time

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy.types import Operator
from bpy_extras.io_utils import ImportHelper

IMAGE_GLOB = "*.jpg;*.jpeg;*.png;*.tif;*.tiff;*.bmp;*.webp;*.jp2;*.exr;*.hdr;*.pbm;*.pgm;*.ppm"

_landmarker = None  # loading the two models costs ~0.1 s: keep one for the session


def _get_landmarker():
    global _landmarker
    if _landmarker is None:
        from ..magic_mirror_addon.face import FaceLandmarker

        _landmarker = FaceLandmarker()
    return _landmarker


def _summary(name: str, width: int, height: int, faces) -> str:
    if not faces:
        return (f"No face found in {name} ({width} x {height} px): try a sharper, well-lit photo "
                "where the face is large and seen from the front")
    scores = ", ".join(f"{f.score:.2f}" for f in faces)
    noun = "face" if len(faces) == 1 else "faces (largest first)"
    return f"Found {len(faces)} {noun} in {name} ({width} x {height} px), detection score {scores}"


class MAGIC_MIRROR_OT_detect_face(Operator, ImportHelper):
    """Find the faces and their 468 landmarks in a photo, to check it before enrolling"""

    bl_idname = "magic_mirror.detect_face"
    bl_label = "Detect Face"
    bl_options = {'REGISTER', 'UNDO'}

    filter_glob: StringProperty(default=IMAGE_GLOB, options={'HIDDEN'})
    filter_image: BoolProperty(default=True, options={'HIDDEN'})
    filter_folder: BoolProperty(default=True, options={'HIDDEN'})
    refine: BoolProperty(
        name="Refine Landmarks",
        description="Run a second landmark pass on a crop re-centred on the first pass's landmarks "
                    "(steadier, as used for enrollment photos)",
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
            from ..magic_mirror_addon.face import MediaError, read_image
            from ..magic_mirror_addon.paths import ModelFileError

            start = time.perf_counter()
            rgb = read_image(path)
            faces = _get_landmarker().detect(rgb, refine=self.refine)
            check.elapsed_ms = (time.perf_counter() - start) * 1000.0
        except ImportError as exc:  # a bundled wheel failed to install or load
            return self._fail(check, f"Magic Mirror's engine cannot load ({exc}): reinstall the extension")
        except (MediaError, ModelFileError) as exc:
            return self._fail(check, str(exc))

        height, width = rgb.shape[:2]
        check.image_size = (width, height)
        for face in faces:
            item = check.faces.add()
            item.score = face.score
            item.presence = face.presence
            item.bbox = [float(v) for v in face.bbox]
            item.landmark_count = len(face.landmarks)
        self.report({'INFO'} if faces else {'WARNING'}, _summary(os.path.basename(path), width, height, faces))
        return {'FINISHED'}

    def _fail(self, check, message: str) -> set[str]:
        check.error = message
        self.report({'ERROR'}, message)
        return {'CANCELLED'}


classes = (MAGIC_MIRROR_OT_detect_face,)
