"""Scene settings and results of Magic Mirror: ``scene.magic_mirror`` (a MagicMirrorSettings).

A tool with settings of its own keeps them in its own module: its PropertyGroup goes in that
module's ``classes`` and its ``register()`` hook adds
``bpy.types.Scene.magic_mirror_<tool> = PointerProperty(type=...)`` (``unregister()`` deletes it).
"""

import bpy
from bpy.props import (
    CollectionProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    IntVectorProperty,
    PointerProperty,
    StringProperty,
)
from bpy.types import PropertyGroup


class MagicMirrorFaceCheckFace(PropertyGroup):
    """One face the last face check found (pixels of the checked image)."""

    score: FloatProperty(name="Detection Score", min=0.0, max=1.0, description="Face detector confidence")
    presence: FloatProperty(
        name="Landmark Presence",
        min=0.0,
        max=1.0,
        description="Landmark model's confidence that a face fills its crop",
    )
    bbox: FloatVectorProperty(
        name="Bounding Box",
        size=4,
        description="x0, y0, x1, y1 in image pixels (origin top left)",
    )
    landmark_count: IntProperty(name="Landmarks", min=0)


class MagicMirrorFaceCheck(PropertyGroup):
    """What ``magic_mirror.detect_face`` found in the last image it checked."""

    filepath: StringProperty(name="Image", subtype="FILE_PATH", description="Last image checked")
    image_size: IntVectorProperty(name="Image Size", size=2, min=0, description="Width, height in pixels")
    faces: CollectionProperty(type=MagicMirrorFaceCheckFace)
    error: StringProperty(name="Error", description="Why the last check failed, empty if it ran")
    elapsed_ms: FloatProperty(name="Time", min=0.0, subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE")


class MagicMirrorSettings(PropertyGroup):
    """Per-scene Magic Mirror state (``scene.magic_mirror``)."""

    face_check: PointerProperty(type=MagicMirrorFaceCheck)


classes = (MagicMirrorFaceCheckFace, MagicMirrorFaceCheck, MagicMirrorSettings)


def register() -> None:
    bpy.types.Scene.magic_mirror = PointerProperty(type=MagicMirrorSettings, name="Magic Mirror")


def unregister() -> None:
    del bpy.types.Scene.magic_mirror
