"""``texture --subject SUBJECT_DIR --style NAME [--strength S] [--reference IMG | --images IMG...] -o TEXTURE.png``:
the caricature texture of an enrollment (caricature_texture/pipeline.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    from .stylize import style_names

    p = sub.add_parser("texture", help="the caricature texture of an enrollment: stylized views fused by graph cut "
                       "and Poisson integration")
    p.add_argument("--subject", type=Path, required=True, help="enrollment folder (made by `enroll`)")
    p.add_argument("--style", default="cartoon", help=f"one of: {', '.join(style_names())}")
    p.add_argument("--strength", type=float, default=1.0, help="0 (the photos) .. 1 (the full style)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--reference", type=Path, help="a caricature or painting whose look to take (style 'reference')")
    g.add_argument("--images", type=Path, nargs="+", help="your own stylized views, one per enrollment view, in the "
                   "order of SUBJECT_DIR/views/ (style 'images')")
    p.add_argument("--size", type=int, default=2048, choices=[512, 1024, 2048, 4096])
    p.add_argument("--method", default="graphcut", choices=["graphcut", "best_view", "single_view"],
                   help="graphcut: the paper's labelling; best_view: view similarity only; single_view: the first view")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter of the style (e.g. --param levels=6 for cartoon); repeatable")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="output PNG (default: a new SUBJECT_DIR/caricature_<style>.png; earlier ones are kept)")
    p.set_defaults(func=run)


def _params(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--param {item!r}: write NAME=VALUE")
        low = value.lower()
        try:
            out[name] = True if low == "true" else False if low == "false" else float(value) if "." in value else int(value)
        except ValueError:
            try:
                out[name] = float(value)  # "nan", "1e3": refused or kept by the range check in run()
            except ValueError:
                raise ValueError(f"--param {item!r}: give NAME=NUMBER, NAME=true or NAME=false") from None
    return out


def run(args: argparse.Namespace) -> int:
    from ..errors import MagicMirrorError
    from .pipeline import build_caricature_texture, style_texture_path, write_png_atomic

    from .. import checks

    checks.number("--strength", args.strength, 0, 1)
    if not (args.subject / "enrollment.npz").is_file():
        raise checks.ArgumentError(f"--subject {args.subject} is not an enrollment folder (no enrollment.npz): "
                                   "run `enroll` first")
    checks.existing_file("--reference", args.reference, "caricature or painting to take the look from (a picture)")
    for image in args.images or ():
        checks.existing_file("--images", image, "stylized view (a picture)")
    style = args.style
    if args.reference is not None and style == "cartoon":
        style = "reference"
    if args.images and style == "cartoon":
        style = "images"
    out = args.output or style_texture_path(args.subject, style)   # a new file per run: none overwritten
    checks.writable_output("-o", out, inputs=[args.reference, *(args.images or ())])
    try:
        params = _params(args.param)
        for name, value in params.items():
            if not isinstance(value, bool):
                checks.number(f"--param {name}", value)
        result = build_caricature_texture(args.subject, style, args.strength, args.reference, args.images, args.size,
                                          params=params, method=args.method,
                                          on_progress=lambda f, m: print(f"[{100 * f:3.0f}%] {m}", file=sys.stderr))
        out.parent.mkdir(parents=True, exist_ok=True)
        write_png_atomic(out, result.texture)
    except (MagicMirrorError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    chosen = f" (nearest built-in style: {result.style})" if style == "reference" else ""
    t = result.timings
    print(f"wrote {out}: {args.size}x{args.size}, style {style}{chosen}, strength {args.strength}, "
          f"{len(result.stylized)} views, {t['total_s']:.1f} s")
    return 0
