"""Blender half of ``./mm demo``: load this checkout as a Blender extension (the real bpy module,
headless), build the enrolled head with the add-on's own Enroll operator, save a .blend and a preview
render. Run by ``magic_mirror_addon.demo`` in a subprocess, so the engine never imports bpy.

usage: python tools/demo_blend.py ENROLLMENT_DIR OUT.blend PREVIEW.png NAME
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(enrollment_dir: Path, blend_path: Path, preview_path: Path, name: str) -> int:
    user = tempfile.mkdtemp(prefix="mm-demo-blender-")
    os.environ["BLENDER_USER_RESOURCES"] = user  # never touch the user's own Blender settings
    repo_dir = Path(user) / "dev_repo"
    repo_dir.mkdir()
    (repo_dir / "magic_mirror").symlink_to(ROOT, target_is_directory=True)

    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.preferences.extensions.repos.new(
        name="dev", module="mm_dev", custom_directory=str(repo_dir), source="USER")
    bpy.ops.preferences.addon_enable(module="bl_ext.mm_dev.magic_mirror")
    result = bpy.ops.magic_mirror.enroll(filepath=str(enrollment_dir / "enrollment.npz"), subject_name=name)
    if result != {"FINISHED"}:
        print(f"error: the Enroll operator returned {result}", file=sys.stderr)
        return 1
    head = bpy.context.view_layer.objects.active
    keys = head.data.shape_keys.key_blocks
    print(f"[demo] Blender: {head.name!r}, {len(head.data.vertices)} vertices, {len(keys)} shape keys, "
          f"material {head.active_material.name!r}")

    # A front camera and soft light for a preview the artist can open at once.
    scene = bpy.context.scene
    centre = sum((head.matrix_world @ v.co for v in head.data.vertices), start=head.location * 0) / len(head.data.vertices)
    cam_data = bpy.data.cameras.new("Preview Camera")
    cam_data.lens = 85
    cam = bpy.data.objects.new("Preview Camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = (centre.x, centre.y - 0.75, centre.z + 0.02)
    cam.rotation_euler = (math.radians(90), 0.0, 0.0)
    scene.camera = cam
    light_data = bpy.data.lights.new("Preview Light", "AREA")
    light_data.energy = 12
    light_data.size = 0.6
    light = bpy.data.objects.new("Preview Light", light_data)
    light.location = (centre.x + 0.35, centre.y - 0.6, centre.z + 0.3)
    light.rotation_euler = (math.radians(60), 0.0, math.radians(30))
    scene.collection.objects.link(light)
    world = bpy.data.worlds.new("Preview World")
    world.color = (0.25, 0.25, 0.25)
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 16
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = 512
    scene.render.filepath = str(preview_path)
    scene.view_settings.view_transform = "Standard"
    bpy.ops.render.render(write_still=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(blend_path), compress=True)
    print(f"[demo] Blender: saved {blend_path} and preview {preview_path}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 5:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4]))
