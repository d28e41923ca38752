"""Render docs/shape_keys.png: the 47 shape keys of the template head (Basis + 46), labelled.

    .venv/bin/python tools/head_contact_sheet.py [--out docs/shape_keys.png]
Renders are cached in models/cache/head_renders/ (Cycles CPU, 2 threads, fixed seed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from magic_mirror_addon.head import load_head  # noqa: E402
from magic_mirror_addon.head.renders import RenderSpec, render_specs  # noqa: E402

TILE = 256
COLUMNS = 8
LABEL_H = 22
YAW, PITCH, ZOOM = 20.0, 0.0, 1.9  # three-quarter-ish view, the face filling the tile


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "shape_keys.png")
    args = ap.parse_args(argv)
    head = load_head()
    names = ["Basis"] + head.expression_names
    specs = [RenderSpec(YAW, PITCH, () if n == "Basis" else ((n, 1.0),), size=TILE, zoom=ZOOM) for n in names]
    rendered = render_specs(head, specs)
    rows = -(-len(names) // COLUMNS)
    sheet = Image.new("RGB", (COLUMNS * TILE, rows * (TILE + LABEL_H)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    try:
        font = ImageFont.load_default(size=16)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    for i, (name, r) in enumerate(zip(names, rendered)):
        x, y = (i % COLUMNS) * TILE, (i // COLUMNS) * (TILE + LABEL_H)
        sheet.paste(Image.open(r.path).convert("RGB"), (x, y))
        w = draw.textlength(name, font=font)
        draw.text((x + (TILE - w) / 2, y + TILE + 2), name, fill=(0, 0, 0), font=font)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    sheet.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(args.out, optimize=True)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
