"""Render docs/shape_keys.png: the 47 shape keys of the template head (Basis + 46), labelled.

Each tile shows the key dialled to 1, the skin tinted red where the key moves it (per key, relative
to its largest displacement), so that even motions untextured shading hides (brows) show where they
act. Renders are cached in models/cache/head_renders/sheet/ (Cycles CPU, 2 threads, fixed seed).

    .venv/bin/python tools/head_contact_sheet.py [--out docs/shape_keys.png]
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

import blender_render  # noqa: E402
from magic_mirror_addon.head import load_head  # noqa: E402
from magic_mirror_dev.head_build.renders import RENDER_CACHE, RenderSpec, camera_for, mouth_loop, MOUTH_CAVITY_OFFSET, eyeball_centers  # noqa: E402

TILE = 256
COLUMNS = 8
LABEL_H = 22
YAW, PITCH, ZOOM = 20.0, 0.0, 1.9  # three-quarter view, the face filling most of the tile
TEXTURE = 512
SKIN_SRGB = np.array([231, 194, 178], float)  # ~ the untextured skin colour, as a texture
TINT = np.array([215, 30, 30], float)


def heat_texture(head, magnitude: np.ndarray) -> np.ndarray:
    """Skin-coloured texture tinted by a per-vertex magnitude in [0, 1] (flat per triangle)."""
    img = np.tile(SKIN_SRGB, (TEXTURE, TEXTURE, 1))
    a = magnitude[head.triangles].mean(1)
    pts = head.uv[head.triangle_uv] * TEXTURE
    pts[..., 1] = TEXTURE - pts[..., 1]
    for tri, alpha in zip(pts, a):
        if alpha > 0.02:
            colour = (SKIN_SRGB * (1 - alpha) + TINT * alpha).tolist()
            cv2.fillConvexPoly(img, np.round(tri * 4).astype(np.int32), colour, lineType=cv2.LINE_AA, shift=2)
    return np.clip(img, 0, 255).astype(np.uint8)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "shape_keys.png")
    args = ap.parse_args(argv)
    head = load_head()
    names = ["Basis"] + head.expression_names
    cam = camera_for(RenderSpec(YAW, PITCH, size=TILE, zoom=ZOOM))
    shapes, textures = [], []
    for n in names:
        d = np.zeros_like(head.vertices) if n == "Basis" else head.expression_deltas[head.expression_names.index(n)]
        m = np.linalg.norm(d, axis=1)
        shapes.append(head.vertices + d)
        textures.append(heat_texture(head, np.clip(m / max(m.max(), 1e-9), 0, 1) ** 0.6 * 0.8))
    cache = RENDER_CACHE / "sheet"
    cache.mkdir(parents=True, exist_ok=True)
    tool_hash = blender_render.LOOK_VERSION
    keys = [hashlib.sha1(np.asarray(v, np.float32).tobytes() + t.tobytes() + f"{YAW}{PITCH}{ZOOM}{TILE}{tool_hash}".encode()).hexdigest()[:20]
            for v, t in zip(shapes, textures)]
    todo = [i for i, k in enumerate(keys) if not (cache / f"{k}.png").is_file()]
    if todo:
        print(f"rendering {len(todo)} tiles into {cache}")
        mloop = mouth_loop(head)
        blender_render.render_views(
            np.stack([shapes[i] for i in todo]), head.triangles, [cam] * len(todo), cache,
            uv=head.uv, triangle_uv=head.triangle_uv, texture=np.stack([textures[i] for i in todo]),
            samples=16, threads=2, seed=0, names=[f"{keys[i]}.png" for i in todo], read=False,
            cavity_centers=np.stack([shapes[i][mloop].mean(0) + MOUTH_CAVITY_OFFSET for i in todo]),
            eyeball_centers=np.stack([eyeball_centers(head, shapes[i]) for i in todo]),
            eyeball_radius=head.extras["eyeball_radius"])
    rows = -(-len(names) // COLUMNS)
    sheet = Image.new("RGB", (COLUMNS * TILE, rows * (TILE + LABEL_H)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    try:
        font = ImageFont.load_default(size=16)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    for i, (name, key) in enumerate(zip(names, keys)):
        x, y = (i % COLUMNS) * TILE, (i // COLUMNS) * (TILE + LABEL_H)
        sheet.paste(Image.open(cache / f"{key}.png").convert("RGB"), (x, y))
        w = draw.textlength(name, font=font)
        draw.text((x + (TILE - w) / 2, y + TILE + 2), name, fill=(0, 0, 0), font=font)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    sheet.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(args.out, optimize=True)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
