"""``enroll PHOTO... [--video V --views K] -o SUBJECT_DIR [--overwrite] [--no-refine] [--no-lid-fit]``"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("enroll", help="build a person's head (47 shape keys, textures) from photos or a video",
                       description="Enroll one person: a few photos with a neutral face from different views "
                                   "(e.g. left, front, right), or a video of them turning their head.")
    p.add_argument("photos", nargs="*", type=Path, metavar="PHOTO", help="photos of the person (any sizes)")
    p.add_argument("--video", type=Path, default=None, help="a video of the person turning their head")
    p.add_argument("--views", type=int, default=5, help="views to pick from the video (default 5)")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="SUBJECT_DIR", help="enrollment folder to write")
    p.add_argument("--overwrite", action="store_true", help="replace SUBJECT_DIR if it exists")
    p.add_argument("--no-refine", action="store_true", help="coarse fit only (skip the multi-view refinement)")
    p.add_argument("--no-lid-fit", action="store_true",
                   help="keep the head model's eye openings (skip fitting the lids to the eye landmarks)")
    p.add_argument("--texture-size", type=int, default=1024)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import checks
    from .pipeline import run_enrollment
    from .report import summary

    if not args.photos and args.video is None:
        raise checks.ArgumentError("give one or more photos, or --video")
    checks.integer("--views", args.views, 1, 60)
    checks.integer("--texture-size", args.texture_size, 64, 8192)
    for photo in args.photos:
        checks.existing_file("PHOTO", photo, "photo of the person (a picture file)")
    checks.existing_file("--video", args.video, "video of the person turning their head")
    tty = sys.stderr.isatty()

    def progress(frac: float, msg: str) -> None:
        line = f"[{int(100 * frac):3d}%] {msg}"
        if tty:
            print("\r" + line.ljust(72), end="", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    # errors (EnrollmentError, ModelFileError, ...: MagicMirrorError) are reported by cli.main
    e = run_enrollment(args.photos, args.output, video=args.video, views=args.views, on_progress=progress,
                       overwrite=args.overwrite, refine=not args.no_refine, texture_size=args.texture_size,
                       fit_lids=not args.no_lid_fit)
    if tty:
        print(file=sys.stderr)
    print(f"enrolled {e.report['views_used']} view(s) into {e.path}")
    print(summary(e.report))
    return 0
