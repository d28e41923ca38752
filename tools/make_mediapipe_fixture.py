#!/usr/bin/env python3
"""Dev script: make the MediaPipe ground-truth fixture the face tests compare against.

Run with the project venv from the project root:

    .venv/bin/python tools/make_mediapipe_fixture.py

It
1. creates ``.side-venv-mediapipe/`` (git-ignored) with ``python3.11 -m venv`` and installs
   ``mediapipe==0.10.14`` into it (pip resolves its own numpy 2, jax and OpenCV 5). mediapipe is
   never installed into the project venv: it pulls jax and a second, non-headless OpenCV that
   overwrites the headless one;
2. takes the public-domain astronaut photo from scikit-image (``skimage.data.astronaut()``, in the
   project venv) and runs MediaPipe's own ``solutions.face_mesh`` on it in the side venv
   (static_image_mode=True, refine_landmarks=False, max_num_faces=4);
3. writes ``tests/fixtures/face/astronaut_mediapipe.json``: per face 468 landmarks in pixels with
   z = normalized z * image width (our convention), plus the versions and the image's md5 so a
   test can tell when scikit-image ships a different photo;
4. does the same for the scenes of ``magic_mirror_addon.face.samples`` (two faces of different
   sizes, a 4096 x 3072 picture, the photo rotated by 90 degrees) and, in MediaPipe's video mode
   (static_image_mode=False, max_num_faces=1), for the first frames of the synthetic 640 x 480
   clip: ``tests/fixtures/face/scenes_mediapipe.json``.

The fixture is committed; rerun this only when MediaPipe's version or the convention changes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from magic_mirror_dev import oracle  # noqa: E402

MEDIAPIPE_REQUIREMENT = "mediapipe==0.10.14"
FIXTURE_DIR = ROOT / "tests" / "fixtures" / "face"
FIXTURE = FIXTURE_DIR / "astronaut_mediapipe.json"
SCENES_FIXTURE = FIXTURE_DIR / "scenes_mediapipe.json"
CLIP_FRAMES, CLIP_LENGTH = 10, 60  # the first 10 frames of the 60-frame synthetic clip


def ensure_side_venv(python: str) -> None:
    """Create the side venv and install mediapipe into it, unless it already imports."""
    if oracle.available():
        return
    if shutil.which(python) is None:
        sys.exit(f"error: {python} not found; pass --python with a Python 3.11 interpreter")
    print(f"[fixture] creating {oracle.SIDE_VENV} ({MEDIAPIPE_REQUIREMENT}, ~1 GB)", file=sys.stderr)
    subprocess.run([python, "-m", "venv", str(oracle.SIDE_VENV)], check=True)
    pip = [str(oracle.SIDE_PYTHON), "-m", "pip", "install", "-q"]
    subprocess.run(pip + ["--upgrade", "pip"], check=True)
    subprocess.run(pip + [MEDIAPIPE_REQUIREMENT], check=True)
    if not oracle.available():
        sys.exit(f"error: mediapipe does not import in {oracle.SIDE_VENV}")


def _rounded(faces: list, decimals: int) -> list:
    return [[[round(v, decimals) for v in p] for p in face] for face in faces]


def make_fixture(out: Path) -> dict:
    """Run MediaPipe on the astronaut and write the fixture JSON; returns it."""
    import numpy as np

    from magic_mirror_addon.face import samples

    rgb = samples.astronaut()
    result = oracle.run_face_mesh([rgb], static=True, max_faces=4)
    faces = result["frames"][0]
    if not faces:
        sys.exit("error: MediaPipe found no face on the astronaut")
    fixture = {
        "about": "MediaPipe solutions.face_mesh on skimage.data.astronaut(); made by tools/make_mediapipe_fixture.py",
        "mediapipe": result["mediapipe"],
        "settings": {"static_image_mode": True, "refine_landmarks": False, "max_num_faces": 4},
        "image": {
            "source": "skimage.data.astronaut()",
            "shape": list(rgb.shape),
            "md5": hashlib.md5(np.ascontiguousarray(rgb).tobytes()).hexdigest(),
        },
        "convention": "pixels; x right, y down; z = normalized z * image width",
        "faces": _rounded(faces, 5),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(fixture) + "\n")
    return fixture


def make_scenes_fixture(out: Path) -> dict:
    """MediaPipe on the samples scenes (static mode) and on the synthetic clip (video mode)."""
    import numpy as np

    from magic_mirror_addon.face import samples

    photo = samples.astronaut()
    scenes = {
        "two_faces": samples.two_faces(photo),
        "large_picture": samples.large_picture(photo),
        "rotated_90": np.ascontiguousarray(np.rot90(photo)),
    }
    static = {}
    for name, image in scenes.items():
        faces = oracle.run_face_mesh([image], static=True, max_faces=4)["frames"][0]
        static[name] = {"shape": list(image.shape), "faces": _rounded(faces, 3)}
    clip = list(samples.synthetic_clip(photo, CLIP_LENGTH))[:CLIP_FRAMES]
    video = oracle.run_face_mesh(clip, static=False, max_faces=1)
    fixture = {
        "about": "MediaPipe solutions.face_mesh on magic_mirror_addon.face.samples scenes; "
        "made by tools/make_mediapipe_fixture.py",
        "mediapipe": video["mediapipe"],
        "convention": "pixels; x right, y down; z = normalized z * image width",
        "static": static,
        "clip": {
            "length": CLIP_LENGTH,
            "frames": CLIP_FRAMES,
            "settings": {"static_image_mode": False, "max_num_faces": 1},
            "faces": [_rounded(f, 3) for f in video["frames"]],
        },
    }
    out.write_text(json.dumps(fixture) + "\n")
    return fixture


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--python", default="python3.11", help="interpreter for the side venv")
    parser.add_argument("--out", type=Path, default=FIXTURE)
    args = parser.parse_args()
    ensure_side_venv(args.python)
    fixture = make_fixture(args.out)
    print(f"[fixture] wrote {args.out}: {len(fixture['faces'])} face(s), mediapipe {fixture['mediapipe']}")
    scenes = make_scenes_fixture(args.out.parent / SCENES_FIXTURE.name)
    counts = {k: len(v["faces"]) for k, v in scenes["static"].items()}
    print(f"[fixture] wrote {SCENES_FIXTURE.name}: static faces {counts}, clip {scenes['clip']['frames']} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
