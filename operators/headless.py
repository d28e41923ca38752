"""Headless Blender for the command line: ``python operators/headless.py COMMAND ...`` loads this
checkout (or the installed package it sits in) as a Blender extension in the bpy module, in a
throw-away Blender user folder, and runs the add-on's own operators. The engine's ``bake`` and
``demo`` commands start it in a subprocess, so the engine itself never imports bpy.

Commands (JSON on the last stdout line: what was made, timings):
  bake SUBJECT_DIR TAKE.npz OUT.blend [--strength S] [--render OUT.mp4] [--gltf F.glb] [--abc F.abc]
       [--preview DIR --footage DIR]   (input | tracked head | caricature, PNG frames and an MP4)
  export SCENE.blend [--gltf F.glb] [--abc F.abc] [--csv F.csv]
  render-take SUBJECT_DIR TAKE.npz OUT_DIR [--size N]   (footage: the enrolled head performing the take)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODULE = "bl_ext.mm_headless.magic_mirror"


def load_extension():
    """Import bpy with an isolated user folder and enable this checkout as the extension; returns
    (bpy, the add-on package)."""
    import importlib

    user = tempfile.mkdtemp(prefix="mm-headless-blender-")
    os.environ["BLENDER_USER_RESOURCES"] = user  # never the user's own Blender settings
    repo = Path(user) / "repo"
    repo.mkdir()
    (repo / "magic_mirror").symlink_to(ROOT, target_is_directory=True)
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.preferences.extensions.repos.new(name="headless", module="mm_headless",
                                                 custom_directory=str(repo), source="USER")
    bpy.ops.preferences.addon_enable(module=MODULE)
    return bpy, importlib.import_module(MODULE)


def build_tracked_head(bpy, addon, subject: Path, take_path: Path, name: str):
    """The enrolled head from ``subject`` with the take keyed on it (the Track operator's keying)."""
    result = bpy.ops.magic_mirror.enroll(filepath=str(subject / "enrollment.npz"), subject_name=name)
    if result != {"FINISHED"}:
        raise RuntimeError(f"the Enroll operator returned {result}")
    head = bpy.context.view_layer.objects.active
    import importlib

    take = importlib.import_module(f"{MODULE}.magic_mirror_addon.track.take").load_take(take_path)
    track = importlib.import_module(f"{MODULE}.operators.track")
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = max(1, round(take.fps)), max(1, round(take.fps)) / take.fps
    scene.frame_start, scene.frame_end = 1, len(take.weights)
    track.key_take(head, take, bpy.context, name=take_path.stem, frame_start=1)
    track.add_take_camera(take, bpy.context, name=take_path.stem, frame_start=1)
    scene.frame_start, scene.frame_end = 1, len(take.weights)  # one scene frame per take frame
    return head


def _file_format(scene, fmt: str) -> None:
    """Set the output format; 5.0 first needs the media type (a video is no longer an image format)."""
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):
        settings.media_type = "VIDEO" if fmt == "FFMPEG" else "IMAGE"
    settings.file_format = fmt


def _workbench(scene, size: int | None = None) -> None:
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "TEXTURE"   # image textures, the eyeballs' iris included
    scene.display.shading.show_specular_highlight = False
    # the studio light's shadows and cavity shading: the eyes sit in their sockets under the lids
    # (without them the iris reads flat and pale against the skin)
    scene.display.shading.show_shadows = True
    scene.display.shadow_shift = 0.1
    scene.display.shading.show_cavity = True
    scene.display.shading.cavity_type = "BOTH"
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "Standard"
    if size:
        scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    if scene.world is None:  # a neutral grey backdrop instead of black
        scene.world = bpy_world(scene)


def bpy_world(scene):
    import bpy

    world = bpy.data.worlds.new("Magic Mirror Backdrop")
    world.color = (0.18, 0.19, 0.21)
    return world


def render_frames(bpy, out_dir: Path, show: list, prefix: str = "frame_") -> list[Path]:
    """Render the scene's frame range through its camera (Workbench) with only ``show`` visible
    in the render; PNGs ``out_dir/<prefix>000000.png``...; visibility is restored after."""
    scene = bpy.context.scene
    out_dir.mkdir(parents=True, exist_ok=True)
    keep = {o.name for o in show}
    hidden = {o.name: o.hide_render for o in scene.objects}
    for o in scene.objects:
        if o.type in {"MESH", "CURVE", "SURFACE", "META", "FONT"}:
            o.hide_render = o.name not in keep
    _file_format(scene, "PNG")
    scene.render.image_settings.color_mode = "RGB"
    paths = []
    try:
        for i, frame in enumerate(range(scene.frame_start, scene.frame_end + 1)):
            scene.frame_set(frame)
            path = out_dir / f"{prefix}{i:06d}.png"
            scene.render.filepath = str(path)
            bpy.ops.render.render(write_still=True)
            paths.append(path)
    finally:
        for o in scene.objects:
            if o.name in hidden:
                o.hide_render = hidden[o.name]
    return paths


def movie_from_frames(bpy, frames: list[Path], out: Path, fps: float) -> Path:
    """An H.264 MP4 of PNG frames, made by Blender's sequencer (in a scene of its own)."""
    first = bpy.data.images.load(str(frames[0]))
    w, h = first.size
    bpy.data.images.remove(first)
    main = bpy.context.window.scene if bpy.context.window else bpy.context.scene
    scene = bpy.data.scenes.new("Magic Mirror Preview")
    try:
        editor = scene.sequence_editor_create()
        strips = editor.strips if hasattr(editor, "strips") else editor.sequences  # 5.0: strips; 4.x: sequences
        strip = strips.new_image(name="frames", filepath=str(frames[0]), channel=1, frame_start=1)
        for f in frames[1:]:
            strip.elements.append(f.name)
        scene.frame_start, scene.frame_end = 1, len(frames)
        scene.render.fps = max(1, round(fps))
        scene.render.fps_base = scene.render.fps / fps
        scene.render.resolution_x, scene.render.resolution_y = w, h
        scene.render.resolution_percentage = 100
        _file_format(scene, "FFMPEG")
        scene.render.ffmpeg.format = "MPEG4"
        scene.render.ffmpeg.codec = "H264"
        scene.render.ffmpeg.constant_rate_factor = "HIGH"
        scene.render.filepath = str(out)
        scene.render.use_file_extension = False
        scene.view_settings.view_transform = "Standard"
        bpy.ops.render.render(animation=True, scene=scene.name)
    finally:
        bpy.data.scenes.remove(scene)
        if bpy.context.window:
            bpy.context.window.scene = main
    return out


@contextmanager
def photo_material(head):
    """Show the head with its photo material (the slot whose texture node is "Photo") while the
    block runs; its faces' material slots are restored after."""
    import numpy as np

    slot = next((i for i, s in enumerate(head.material_slots) if s.material is not None and s.material.node_tree
                 and s.material.node_tree.nodes.get("Photo") is not None), None)
    polys = head.data.polygons
    before = np.zeros(len(polys), np.int32)
    polys.foreach_get("material_index", before)
    try:
        if slot is not None:
            polys.foreach_set("material_index", np.full(len(polys), slot, np.int32))
            head.data.update()
        yield
    finally:
        polys.foreach_set("material_index", before)
        head.data.update()


def preview(bpy, head, caricature, footage_dir: Path, out_dir: Path, fps: float, size: int = 320) -> dict:
    """Side by side per frame: the input footage | the tracked head | the textured caricature ->
    ``out_dir/preview_000000.png``... and ``out_dir/preview.mp4``."""
    import numpy as np
    from PIL import Image

    scene = bpy.context.scene
    _workbench(scene, size)
    parts = [caricature] + [c for c in caricature.children_recursive]
    with photo_material(head):  # the tracked head as the person looks, not with the caricature texture
        heads = render_frames(bpy, out_dir / "head", [head] + list(head.children_recursive), "head_")
    carics = render_frames(bpy, out_dir / "caricature", parts, "caricature_")
    footage = sorted(Path(footage_dir).glob("*.png"))
    frames = []
    for i, (a, b) in enumerate(zip(heads, carics)):
        src = Image.open(footage[min(i, len(footage) - 1)]).convert("RGB").resize((size, size)) if footage else None
        row = [np.asarray(src)] if src is not None else []
        row += [np.asarray(Image.open(a).convert("RGB")), np.asarray(Image.open(b).convert("RGB"))]
        path = out_dir / f"preview_{i:06d}.png"
        Image.fromarray(np.concatenate(row, 1)).save(path)
        frames.append(path)
    movie = movie_from_frames(bpy, frames, out_dir / "preview.mp4", fps)
    return {"preview_frames": len(frames), "preview_mp4": str(movie), "preview_dir": str(out_dir)}


def save(bpy, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)


def render_animation(bpy, out: Path) -> Path:
    """The scene's animation through its camera with Workbench (textured, studio light) -> MP4."""
    scene = bpy.context.scene
    if scene.camera is None:
        raise RuntimeError("the scene has no camera to render from")
    _workbench(scene, None)
    _file_format(scene, "FFMPEG")
    scene.render.ffmpeg.format = "MPEG4"
    scene.render.ffmpeg.codec = "H264"
    scene.render.filepath = str(out)
    scene.render.use_file_extension = False
    bpy.ops.render.render(animation=True)
    return out


def export(bpy, addon, gltf: Path | None = None, abc: Path | None = None, csv: Path | None = None) -> dict:
    """Export the caricature (the active object's bake) with the add-on's export operators."""
    made = {}
    if gltf is not None:
        bpy.ops.magic_mirror.export_caricature_gltf(filepath=str(gltf))
        made["gltf"] = str(gltf)
    if abc is not None:
        bpy.ops.magic_mirror.export_caricature_alembic(filepath=str(abc))
        made["alembic"] = str(abc)
    if csv is not None:
        bpy.ops.magic_mirror.export_arkit_csv(filepath=str(csv))
        made["csv"] = str(csv)
    return made


def cmd_bake(args) -> dict:
    bpy, addon = load_extension()
    t0 = time.perf_counter()
    folder = Path(args.subject).resolve().name
    name = args.name or folder[:1].upper() + folder[1:]
    out = Path(args.output).resolve()
    save(bpy, out)  # first, so the corrective's cache lands beside the .blend with a relative path
    head = build_tracked_head(bpy, addon, Path(args.subject).resolve(), Path(args.take).resolve(), name)
    t_head = time.perf_counter() - t0
    bpy.context.view_layer.objects.active = head
    settings = bpy.context.scene.magic_mirror_bake
    if args.strength is not None:
        settings.strength = args.strength
    t1 = time.perf_counter()
    if bpy.ops.magic_mirror.bake_caricature() != {"FINISHED"}:
        raise RuntimeError("the Bake Caricature operator did not finish")
    t_bake = time.perf_counter() - t1
    caricature = bpy.context.view_layer.objects.active
    save(bpy, out)
    made = {"blend": str(out), "head": head.name, "caricature": caricature.name,
            "cache": caricature.get(addon.operators.bake.BAKE_CACHE),
            "frames": int(caricature.get("magic_mirror_frames", 0)),
            "rig_vs_exact_mm": float(caricature.get(addon.operators.bake.BAKE_STATS, float("nan"))),
            "head_s": t_head, "bake_s": t_bake,
            **{k: float(v) for k, v in caricature.get(addon.operators.bake.BAKE_TIMINGS, {}).items()}}
    made.update(export(bpy, addon, Path(args.gltf) if args.gltf else None, Path(args.abc) if args.abc else None))
    if args.render:
        t2 = time.perf_counter()
        made["render"] = str(render_animation(bpy, Path(args.render).resolve()))
        made["render_s"] = time.perf_counter() - t2
    if args.preview:
        t3 = time.perf_counter()
        scene = bpy.context.scene
        made.update(preview(bpy, head, caricature, Path(args.footage or ""), Path(args.preview).resolve(),
                            scene.render.fps / scene.render.fps_base))
        made["preview_s"] = time.perf_counter() - t3
        bpy.context.view_layer.objects.active = caricature
        save(bpy, out)
    return made


def cmd_render_take(args) -> dict:
    """Footage of the enrolled head performing a take (the demo's input video)."""
    bpy, addon = load_extension()
    t0 = time.perf_counter()
    head = build_tracked_head(bpy, addon, Path(args.subject).resolve(), Path(args.take).resolve(),
                              args.name or "Performer")
    scene = bpy.context.scene
    _workbench(scene, None)
    frames = render_frames(bpy, Path(args.output).resolve(), [head] + list(head.children_recursive))
    return {"frames": len(frames), "folder": str(Path(args.output).resolve()), "seconds": time.perf_counter() - t0}


def cmd_export(args) -> dict:
    bpy, addon = load_extension()
    bpy.ops.wm.open_mainfile(filepath=str(Path(args.blend).resolve()))
    caricatures = [o for o in bpy.data.objects if o.get(addon.operators.bake.BAKE_SOURCE) is not None]
    if not caricatures:
        raise RuntimeError(f"{args.blend} has no baked caricature: run bake first")
    bpy.context.view_layer.objects.active = caricatures[0]
    return export(bpy, addon, Path(args.gltf) if args.gltf else None, Path(args.abc) if args.abc else None,
                  Path(args.csv) if args.csv else None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="headless.py", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("bake")
    b.add_argument("subject")
    b.add_argument("take")
    b.add_argument("output")
    b.add_argument("--name", default=None)
    b.add_argument("--strength", type=float, default=None)
    b.add_argument("--render", default=None)
    b.add_argument("--gltf", default=None)
    b.add_argument("--abc", default=None)
    b.add_argument("--preview", default=None)
    b.add_argument("--footage", default=None)
    b.set_defaults(func=cmd_bake)
    r = sub.add_parser("render-take")
    r.add_argument("subject")
    r.add_argument("take")
    r.add_argument("output")
    r.add_argument("--name", default=None)
    r.set_defaults(func=cmd_render_take)
    e = sub.add_parser("export")
    e.add_argument("blend")
    e.add_argument("--gltf", default=None)
    e.add_argument("--abc", default=None)
    e.add_argument("--csv", default=None)
    e.set_defaults(func=cmd_export)
    args = parser.parse_args(argv)
    try:
        made = args.func(args)
    except Exception as exc:  # one clear line for the calling CLI; the traceback above it
        import traceback

        traceback.print_exc()
        print(json.dumps({"error": str(exc)}))
        return 1
    print(json.dumps(made))
    return 0


if __name__ == "__main__":
    sys.exit(main())
