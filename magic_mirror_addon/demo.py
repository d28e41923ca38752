"""``demo``: the main job end to end on the embedded default input.

The embedded default is the public-domain astronaut portrait that ships inside scikit-image (no
downloads, nothing from the development media). The demo runs every stage that has landed and
writes its results under ``out/demo/`` (or ``--out``):

1. ``landmarks``: faces and 468 landmarks (``landmarks.json``, ``overlay/``);
2. ``enroll``: the person's head from that one photo (``astronaut/``; one view, so depth is guessed);
3. Blender (the real bpy, headless, in a subprocess): the add-on's Enroll operator builds
   "Astronaut Head" with 47 shape keys and the photo material; saved as ``astronaut.blend`` with a
   preview render ``astronaut_preview.png``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from .paths import ROOT_DIR


def astronaut_path(out_dir: Path) -> Path:
    """Write scikit-image's astronaut to ``out_dir`` as a PNG (RGB) and return its path."""
    import cv2
    from skimage import data

    path = out_dir / "astronaut.png"
    if not path.exists():
        cv2.imwrite(str(path), cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    return path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the pipeline end to end on the embedded default (the astronaut photo)")
    p.add_argument("--out", type=Path, default=ROOT_DIR / "out" / "demo", help="output folder (default out/demo)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .cli import main as cli_main

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    photo = astronaut_path(out)
    t0 = time.perf_counter()
    rc = cli_main(["landmarks", str(photo), "--json", str(out / "landmarks.json"), "--overlay", str(out / "overlay")])
    if rc != 0:
        return rc
    faces = json.loads((out / "landmarks.json").read_text())["inputs"][0]["frames"][0]["faces"]
    print(f"[demo] landmarks: {len(faces)} face(s) in {photo.name} ({time.perf_counter() - t0:.2f} s)")
    if not faces:
        print("error: the demo photo gave no face; the landmark models may be damaged: run ./mm setup", file=sys.stderr)
        return 1

    t0 = time.perf_counter()
    enrollment = out / "astronaut"
    rc = cli_main(["enroll", str(photo), "-o", str(enrollment), "--overwrite"])
    if rc != 0:
        return rc
    print(f"[demo] enroll: {enrollment} ({time.perf_counter() - t0:.1f} s)")

    t0 = time.perf_counter()
    blend, preview = out / "astronaut.blend", out / "astronaut_preview.png"
    script = ROOT_DIR / "tools" / "demo_blend.py"
    rc = subprocess.run([sys.executable, str(script), str(enrollment), str(blend), str(preview), "Astronaut"]).returncode
    if rc != 0:
        print("error: the Blender step of the demo failed (see above)", file=sys.stderr)
        return rc
    print(f"[demo] Blender: {blend} ({time.perf_counter() - t0:.1f} s)")
    print(f"[demo] results in {out}")
    return 0
