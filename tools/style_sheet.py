"""docs/styles.jpg and docs/eyes_closeup.jpg: every caricature style on two enrolled people, and
their eyes up close, as the add-on shows them in Blender (issue 18's README pictures).

People, from photos that may be redistributed: scikit-image's public-domain astronaut (Eileen
Collins) and the official, public-domain portrait of Barack Obama (``fr_obama.jpg`` of the
development media); each enrolled from that one photo (``./mm cli enroll PHOTO -o DIR``). Only
renders of the enrolled heads go into the pictures. For each person and style the caricature
texture is made by the engine (``build_caricature_texture``, 1024^2), put on the enrolled head
by the add-on's own Enroll operator and material code (``apply_caricature_texture``) and rendered
from the front with Workbench (Blender's default viewport and the demo's preview renderer: the
texture's own colours under the studio light); the eyes up close with the photo texture in
Workbench, EEVEE and Cycles (lit by the bake's stage light), and in Workbench in Toon and Cartoon.

    .venv/bin/python tools/style_sheet.py ENROLLMENT_DIR NAME [ENROLLMENT_DIR NAME ...] [--size 192]

Textures are written beside each enrollment (caricature_<style>.png, one per run, as the add-on does).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "operators"))


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (0, 0), (out.shape[1], 20), (255, 255, 255), -1)
    cv2.putText(out, text, (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def _textures(folder: Path, styles: list[str], reuse: bool = False) -> dict[str, Path]:
    """style -> its caricature texture (made now, 1024^2, with the style's defaults; with ``reuse``
    an existing caricature_<style>.png of the folder is taken as it is)."""
    from magic_mirror_addon.caricature_texture.pipeline import build_caricature_texture, style_texture_path, write_png_atomic
    from magic_mirror_addon.head import load_head

    head, out = load_head(), {}
    for name in styles:
        if reuse and (folder / f"caricature_{name}.png").is_file():
            out[name] = folder / f"caricature_{name}.png"
            continue
        print(f"[style sheet] {folder.name}: {name}", file=sys.stderr, flush=True)
        path = style_texture_path(folder, name)
        write_png_atomic(path, build_caricature_texture(folder, name, 1.0, size=1024, head=head).texture)
        out[name] = path
    return out


def _render(bpy, path: Path, engine: str, size: int) -> np.ndarray:
    scene = bpy.context.scene
    scene.render.engine = engine
    if engine == "BLENDER_WORKBENCH":
        scene.display.shading.light = "STUDIO"
        scene.display.shading.color_type = "TEXTURE"
    if engine == "CYCLES":
        scene.cycles.samples, scene.cycles.device = 16, "CPU"
    if engine == "BLENDER_EEVEE":
        scene.eevee.taa_render_samples = 16
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard" if engine == "BLENDER_WORKBENCH" else "AgX"
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


def _camera(bpy, location, lens: float):
    scene = bpy.context.scene
    cam = scene.camera
    if cam is None:
        cam = bpy.data.objects.new("Sheet Camera", bpy.data.cameras.new("Sheet Camera"))
        scene.collection.objects.link(cam)
        scene.camera = cam
    cam.location = tuple(float(x) for x in location)
    cam.rotation_euler = (np.pi / 2, 0.0, 0.0)   # looks toward +Y, at the face
    cam.data.lens = lens
    cam.data.clip_start = 0.005
    return cam


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("people", nargs="+", help="ENROLLMENT_DIR NAME pairs")
    ap.add_argument("--size", type=int, default=192)
    ap.add_argument("--styles", default="")
    ap.add_argument("--reuse", action="store_true", help="take the folders' existing caricature_<style>.png")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "styles.jpg")
    ap.add_argument("--eyes-out", type=Path, default=ROOT / "docs" / "eyes_closeup.jpg")
    ap.add_argument("--speckles-out", type=Path, default=None,
                    help="also the first person's face textures with and without the fleck clean-up, speckles circled")
    args = ap.parse_args(argv)
    people = [(Path(args.people[i]), args.people[i + 1]) for i in range(0, len(args.people), 2)]

    from magic_mirror_addon.caricature_texture.stylize import available_styles

    styles = args.styles.split(",") if args.styles else [s for s in available_styles() if s != "photo"]
    textures = {name: _textures(folder, styles, args.reuse) for folder, name in people}
    if args.speckles_out is not None:
        _speckle_figure(people[0][0], args.speckles_out)

    import headless

    bpy, addon = headless.load_extension()
    cari = sys.modules[f"{headless.MODULE}.operators.caricature_texture"]
    bake = sys.modules.get(f"{headless.MODULE}.operators.bake") or __import__("importlib").import_module(
        f"{headless.MODULE}.operators.bake")
    labels = {k: s.label for k, s in available_styles().items()}
    work = Path(tempfile.mkdtemp(prefix="mm_style_sheet_"))
    rows, eye_rows = [], []
    for folder, name in people:
        bpy.ops.wm.read_homefile(use_empty=True)
        assert bpy.ops.magic_mirror.enroll(filepath=str(folder / "enrollment.npz"), subject_name=name) == {"FINISHED"}
        head = bpy.context.view_layer.objects.active
        centre = np.array(head.matrix_world @ sum((__import__("mathutils").Vector(c) for c in head.bound_box),
                                                  __import__("mathutils").Vector()) / 8.0)
        _camera(bpy, centre + (0.0, -0.36, 0.01), 50.0)
        bake.stage(bpy.context, head)
        tiles, eye_tiles = [], []
        photo = cv2.cvtColor(cv2.imread(str(sorted((folder / "views").glob("view_*.png"))[0])), cv2.COLOR_BGR2RGB)
        tiles.append(_label(cv2.resize(_face_crop(photo, folder), (args.size, args.size), interpolation=cv2.INTER_AREA),
                            f"{name}: photo"))
        photo_slot = next(i for i, m in enumerate(head.data.materials) if m is not None and m.name.endswith("Photo"))
        head.data.polygons.foreach_set("material_index", np.full(len(head.data.polygons), photo_slot, np.int32))
        head.data.update()
        tiles.append(_label(_render(bpy, work / "photo.png", "BLENDER_WORKBENCH", args.size), "photo texture"))
        eyes = [c for c in head.children if "Eye" in c.name]
        if eyes:
            c = np.mean([np.array(e.matrix_world.translation) for e in eyes], axis=0)
            _camera(bpy, c + (0.0, -0.16, 0.004), 50.0)
            for engine, text in (("BLENDER_WORKBENCH", "Workbench"), ("BLENDER_EEVEE", "EEVEE"), ("CYCLES", "Cycles")):
                eye_tiles.append(_label(_render(bpy, work / f"eye_{engine}.png", engine, 3 * args.size // 2),
                                        f"{name}, photo: {text}"))
            _camera(bpy, centre + (0.0, -0.36, 0.01), 50.0)
        for style in styles:
            cari.apply_caricature_texture(head, textures[name][style], name)
            tiles.append(_label(_render(bpy, work / f"{style}.png", "BLENDER_WORKBENCH", args.size), labels.get(style, style)))
            if eyes and style in ("toon", "cartoon"):
                _camera(bpy, c + (0.0, -0.16, 0.004), 50.0)
                eye_tiles.append(_label(_render(bpy, work / f"eye_{style}.png", "BLENDER_WORKBENCH", 3 * args.size // 2),
                                        f"{name}, {labels.get(style, style)}: Workbench"))
                _camera(bpy, centre + (0.0, -0.36, 0.01), 50.0)
        per_row = (len(tiles) + 1) // 2
        tiles += [np.full_like(tiles[0], 255)] * (2 * per_row - len(tiles))
        rows.append(np.concatenate([np.concatenate(tiles[:per_row], 1), np.concatenate(tiles[per_row:], 1)], 0))
        eye_rows.append(np.concatenate(eye_tiles, 1))
    sheet = np.concatenate(rows, 0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 88])
    width = max(r.shape[1] for r in eye_rows)
    eye_rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in eye_rows]
    cv2.imwrite(str(args.eyes_out), cv2.cvtColor(np.concatenate(eye_rows, 0), cv2.COLOR_RGB2BGR),
                [cv2.IMWRITE_JPEG_QUALITY, 88])
    print(f"[style sheet] {args.out}, {args.eyes_out}", file=sys.stderr)
    return 0


SPECKLE_STYLES = ("cartoon", "watercolour", "comic")


def _speckle_figure(folder: Path, out: Path) -> None:
    """The face of each SPECKLE_STYLES texture (1024) without and with the fleck clean-up, every
    speckle the bench counts circled in green, the count per 10k face texels in the label."""
    from magic_mirror_addon.caricature_texture.pipeline import build_caricature_texture
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.texture.fill import TextureGeometry, face_texels
    from magic_mirror_dev.bench.texture import SPECKLE_SIZE, speckle_blobs

    head = load_head()
    face = face_texels(TextureGeometry.from_head(head), 1024)
    rows, cols = np.nonzero(cv2.resize(face.astype(np.uint8), (SPECKLE_SIZE, SPECKLE_SIZE), interpolation=cv2.INTER_NEAREST))
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    tiles = []
    for style in SPECKLE_STYLES:
        for clean in (False, True):
            tex = build_caricature_texture(folder, style, 1.0, size=1024, head=head, clean=clean).texture
            found, n_face = speckle_blobs(tex, face)
            img = cv2.resize(tex, (SPECKLE_SIZE, SPECKLE_SIZE), interpolation=cv2.INTER_AREA)
            for x, y in found:
                cv2.circle(img, (x, y), 9, (0, 255, 0), 1, cv2.LINE_AA)
            img = img[r0:r1, c0:c1]   # the face chart's box, then its face
            h, w = img.shape[:2]
            img = np.ascontiguousarray(img[int(0.02 * h):int(0.8 * h), int(0.36 * w):int(0.8 * w)])
            text = f"{style}{'' if clean else ', no clean-up'}: {1e4 * len(found) / max(n_face, 1):.2f}"
            tiles.append(_label(cv2.resize(img, (img.shape[1] * 3 // 4, img.shape[0] * 3 // 4),
                                           interpolation=cv2.INTER_AREA), text))
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(np.concatenate(tiles, 1), cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])


def _face_crop(img: np.ndarray, folder: Path) -> np.ndarray:
    """The photo's head (the enrollment's landmarks of view 0, the texture pipeline's head box)."""
    from magic_mirror_addon.caricature_texture.pipeline import head_box
    from magic_mirror_addon.enroll import load_enrollment

    lm = load_enrollment(folder).view_landmarks[0]
    x0, y0, x1, y1 = head_box(lm, img.shape[1], img.shape[0], 0.8)
    return img[y0:y1, x0:x1]


if __name__ == "__main__":
    raise SystemExit(main())
