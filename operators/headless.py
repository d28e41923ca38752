"""Headless Blender for the command line: ``python operators/headless.py COMMAND ...`` loads this
checkout (or the installed package it sits in) as a Blender extension in the bpy module, in a
throw-away Blender user folder, and runs the add-on's own operators. The engine's ``bake`` and
``demo`` commands start it in a subprocess, so the engine itself never imports bpy.

Commands (JSON on the last stdout line: what was made, timings):
  bake SUBJECT_DIR TAKE.npz OUT.blend [--strength S] [--render OUT.mp4] [--gltf F.glb] [--abc F.abc]
       [--package DIR] [--preview DIR --footage DIR]   (input | tracked head | caricature, PNG frames and an MP4)
  export SCENE.blend [--gltf F.glb] [--abc F.abc] [--csv F.csv]
  render-take SUBJECT_DIR TAKE.npz OUT_DIR [--size N]   (footage: the enrolled head performing the take)

Outputs are all-or-nothing (the engine's atomic.py): the .blend is saved as
``.<name>.mm-tmp-<token>/<name>.blend`` beside the target with its caches in
``<name>_magic_mirror/`` next to it (relative paths), the exports under temporary names, and
everything is renamed into place together at the end; a failure or Ctrl-C leaves the old files
byte-identical. Blender keeps no ``.blend1`` backups here (``save_version = 0``) and its user folder
is removed when the process ends. Errors are one line (JSON ``{"error": ...}``, exit code 1;
Ctrl-C 130); the traceback only with MM_DEBUG=1.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODULE = "bl_ext.mm_headless.magic_mirror"
_OWN_USER_DIRS: list[str] = []  # Blender user folders this process made (removed when it ends)


def load_extension():
    """Import bpy with an isolated user folder and enable this checkout as the extension; returns
    (bpy, the add-on package)."""
    import importlib

    user = os.environ.get("MM_HEADLESS_USER")  # made (and removed) by the calling command
    if not user:
        user = tempfile.mkdtemp(prefix="mm-headless-blender-")
        _OWN_USER_DIRS.append(user)
        atexit.register(shutil.rmtree, user, True)  # removed even when the run fails
    os.environ["BLENDER_USER_RESOURCES"] = user  # never the user's own Blender settings
    repo = Path(user) / "repo"
    repo.mkdir()
    (repo / "magic_mirror").symlink_to(ROOT, target_is_directory=True)
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0  # no .blend1 backups beside the user's files
    bpy.context.preferences.extensions.repos.new(name="headless", module="mm_headless",
                                                 custom_directory=str(repo), source="USER")
    bpy.ops.preferences.addon_enable(module=MODULE)
    return bpy, importlib.import_module(MODULE)


def build_tracked_head(bpy, addon, subject: Path, take_path: Path, name: str, frame_head: bool = True):
    """The enrolled head from ``subject`` with the take keyed on it (the Track operator's keying);
    ``frame_head`` False: its camera shows the take's whole frame (footage made from the take)."""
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
    track.add_take_camera(take, bpy.context, name=take_path.stem, frame_start=1, frame_head=frame_head)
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


def _engine(addon, name: str):
    import importlib

    return importlib.import_module(f"{addon.__name__}.magic_mirror_addon.{name}")


def _token() -> str:
    import uuid

    return os.environ.get("MM_OUTPUT_TOKEN") or uuid.uuid4().hex[:10]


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


def export(bpy, addon, gltf: Path | None = None, abc: Path | None = None, csv: Path | None = None,
           outs=None) -> dict:
    """Export the caricature (the active object's bake) with the add-on's export operators; with
    ``outs`` (atomic.Outputs) each file is written at a temporary name and committed by the caller."""
    made = {}
    for key, path, op in (("gltf", gltf, bpy.ops.magic_mirror.export_caricature_gltf),
                          ("alembic", abc, bpy.ops.magic_mirror.export_caricature_alembic),
                          ("csv", csv, bpy.ops.magic_mirror.export_arkit_csv)):
        if path is not None:
            target = outs.add(path) if outs is not None else path
            if op(filepath=str(target)) != {"FINISHED"} or not Path(target).is_file():
                raise RuntimeError(f"the {key} export to {path} failed")
            made[key] = str(path)
    return made


def _staged_cache_files(stage: Path, blend: Path) -> list[Path]:
    from_addon = stage / (blend.stem + "_magic_mirror")
    return sorted(from_addon.iterdir()) if from_addon.is_dir() else []


def cmd_bake(args) -> dict:
    bpy, addon = load_extension()
    atomic = _engine(addon, "atomic")
    package = __import__(f"{addon.__name__}.operators.package", fromlist=["write_package"])
    t0 = time.perf_counter()
    folder = Path(args.subject).resolve().name
    name = args.name or folder[:1].upper() + folder[1:]
    out = Path(args.output).resolve()
    token = _token()
    # the .blend is built under its own name in a hidden folder beside the target, so the caches
    # land in <name>_magic_mirror/ beside it with relative paths that stay right once both are
    # renamed into place; the user's .blend is not touched until then
    stage = out.parent / f".{out.stem}{atomic.TMP_TAG}{token}"
    stage.mkdir(parents=True)
    try:
        with atomic.Outputs(token) as outs:
            staged = stage / out.name
            save(bpy, staged)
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
            bpy.context.scene.render.filepath = f"//render/{out.stem}_"  # a farm renders beside the .blend
            save(bpy, staged)
            cache_dir = out.parent / package.cache_dir_name(out.stem)
            cache = Path(caricature.get(addon.operators.bake.BAKE_CACHE))
            made = {"blend": str(out), "head": head.name, "caricature": caricature.name,
                    "cache": str(cache_dir / cache.name), "frames": int(caricature.get("magic_mirror_frames", 0)),
                    "rig_vs_exact_mm": float(caricature.get(addon.operators.bake.BAKE_STATS, float("nan"))),
                    "head_s": t_head, "bake_s": t_bake,
                    **{k: float(v) for k, v in caricature.get(addon.operators.bake.BAKE_TIMINGS, {}).items()}}
            made.update(export(bpy, addon, Path(args.gltf) if args.gltf else None,
                               Path(args.abc) if args.abc else None, outs=outs))
            if args.package:  # before the render settings below change the scene
                pkg = Path(args.package).resolve()
                blend = package.stage_package(outs.add(pkg), out.stem)
                made["package"] = str(pkg / blend.name)
            if args.render:
                t2 = time.perf_counter()
                render_animation(bpy, outs.add(Path(args.render).resolve()))
                made["render"] = str(Path(args.render).resolve())
                made["render_s"] = time.perf_counter() - t2
            if args.preview:
                t3 = time.perf_counter()
                scene = bpy.context.scene
                made.update(preview(bpy, head, caricature, Path(args.footage or ""), Path(args.preview).resolve(),
                                    scene.render.fps / scene.render.fps_base))
                made["preview_s"] = time.perf_counter() - t3
                bpy.context.view_layer.objects.active = caricature
                save(bpy, staged)
            # commit together: the exports, the caches (into <name>_magic_mirror/), the .blend
            staged_caches = stage / package.cache_dir_name(out.stem)
            for f in sorted(staged_caches.iterdir()) if staged_caches.is_dir() else ():
                outs.add(cache_dir / f.name, f)
            outs.add(out, staged)
            outs.commit()
        # the old .blend's caches: gone, now that the .blend that played them is replaced
        for old in cache_dir.glob("*-caricature-*.pc2"):
            if old.name != cache.name:
                old.unlink(missing_ok=True)
    finally:
        atomic._remove(stage)
    return made


def cmd_render_take(args) -> dict:
    """Footage of the enrolled head performing a take (the demo's input video)."""
    bpy, addon = load_extension()
    t0 = time.perf_counter()
    head = build_tracked_head(bpy, addon, Path(args.subject).resolve(), Path(args.take).resolve(),
                              args.name or "Performer", frame_head=False)
    scene = bpy.context.scene
    _workbench(scene, None)
    frames = render_frames(bpy, Path(args.output).resolve(), [head] + list(head.children_recursive))
    return {"frames": len(frames), "folder": str(Path(args.output).resolve()), "seconds": time.perf_counter() - t0}


def cmd_export(args) -> dict:
    bpy, addon = load_extension()
    atomic = _engine(addon, "atomic")
    try:
        bpy.ops.wm.open_mainfile(filepath=str(Path(args.blend).resolve()), load_ui=False)
    except RuntimeError as exc:
        raise RuntimeError(f"{args.blend} cannot be opened as a .blend ({_report(exc)}): give the .blend written "
                           "by bake") from None
    caricatures = [o for o in bpy.data.objects if o.get(addon.operators.bake.BAKE_SOURCE) is not None]
    if not caricatures:
        raise RuntimeError(f"{args.blend} has no baked caricature: run bake first")
    bpy.context.view_layer.objects.active = caricatures[0]
    with atomic.Outputs(_token()) as outs:  # all the exports appear together or none does
        made = export(bpy, addon, Path(args.gltf) if args.gltf else None, Path(args.abc) if args.abc else None,
                      Path(args.csv) if args.csv else None, outs=outs)
        outs.commit()
    return made


def _report(exc: BaseException) -> str:
    """An operator's error report without Blender's "Error: " prefix and trailing lines."""
    text = str(exc).strip().splitlines()
    return " ".join(line.removeprefix("Error: ").strip() for line in text if line.strip()) or type(exc).__name__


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
    b.add_argument("--package", default=None)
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
    except KeyboardInterrupt:
        print(json.dumps({"error": "cancelled; nothing was replaced"}))
        return 130
    except Exception as exc:  # one clear line for the calling CLI; the traceback only when asked for
        if os.environ.get("MM_DEBUG"):
            import traceback

            traceback.print_exc()
        print(json.dumps({"error": _report(exc)}))
        return 1
    print(json.dumps(made))
    return 0


if __name__ == "__main__":
    code = main()
    # bpy 4.2 can crash (SIGSEGV) while the interpreter tears its modules down after the glTF
    # exporter ran, after everything was written and reported: end here, with the real exit code
    sys.stdout.flush()
    sys.stderr.flush()
    for folder in _OWN_USER_DIRS:
        shutil.rmtree(folder, ignore_errors=True)
    os._exit(code)
