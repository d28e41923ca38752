"""docs/caricature_likeness.jpg: six real people, each as input | strength 1 | strength 2, textured
with their own photo texture, from the front and from 40 degrees (issue 16's README picture).

People, all enrolled from development media whose sources allow redistribution (the README of the
media folder lists them; the media themselves are never committed): the astronaut (scikit-image's
public-domain photo), the official portrait of Barack Obama (public domain, one photo), the mvfnet
man (MIT, three views) and three people of LivePortrait's driving videos (MIT; views picked from the
video by the enroll step). The media are read from ``--media`` (default ../shared/media beside the
checkout); the enrollments are cached in models/cache/bench_translate/<name>/, where ``bench
translate`` finds them for its real-people likeness rows. The heads are rendered by headless
Blender (tools/blender_render.py, Cycles on the CPU) with their photo texture.

    .venv/bin/python -m magic_mirror_dev.likeness_sheet [--media DIR] [--out docs/caricature_likeness.jpg]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from magic_mirror_addon.camera import orbit_camera
from magic_mirror_addon.paths import CACHE_DIR, ROOT_DIR

STRENGTHS = (0.0, 1.0, 2.0)
YAWS = (0.0, 40.0)
DISTANCE = 0.40  # m from the orbit pivot: the head fills the frame at the subjects' 50 mm lens
WORK = CACHE_DIR / "bench_translate"  # where bench translate finds enrolled people (its likeness rows)
# (label, bench translate's name for the person): MIT or public-domain sources only
SHEET = (("astronaut (1 photo, public domain)", "astronaut"), ("Obama (1 photo, public domain)", "obama"),
         ("mvfnet (3 photos, MIT)", "mvfnet"), ("LivePortrait d3 (video, MIT)", "lp_d3"),
         ("LivePortrait d0 (video, MIT)", "lp_d0"), ("LivePortrait d19 (video, MIT)", "lp_d19"))
# not lp_d6: its video is all grimaces, so the enrolled neutral keeps an open mouth (the mouth cavity shows)


def _enroll(head, landmarker, name: str, media: Path):
    """The cached enrollment of bench translate's person ``name``, made from the media when absent."""
    from magic_mirror_addon.enroll import load_enrollment, run_enrollment
    from magic_mirror_dev.bench.translate import PEOPLE, VIDEO_SUFFIXES

    folder = WORK / name
    if (folder / "enrollment.npz").is_file():
        return load_enrollment(folder)
    files = [media / f for f in PEOPLE[name]]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise SystemExit(f"error: {', '.join(missing)} not found: pass --media, the folder of the development media")
    video = files[0] if files[0].suffix.lower() in VIDEO_SUFFIXES else None
    return run_enrollment([] if video else files, folder, video=video, head=head, landmarker=landmarker,
                          texture_size=1024, overwrite=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT_DIR / "docs" / "caricature_likeness.jpg"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--samples", type=int, default=12)
    ap.add_argument("--media", type=Path, default=None, help="folder of the development media (read only)")
    args = ap.parse_args(argv)

    from magic_mirror_addon.face import FaceLandmarker, read_image
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.translate import load_translator
    from magic_mirror_addon.head.complete import place_eyeballs
    from magic_mirror_dev.bench.translate import DEFAULT_MEDIA
    from magic_mirror_dev.head_build import renders as head_renders
    from magic_mirror_dev.subjects import LENS_MM, SENSOR_MM, face_pivot

    sys.path.insert(0, str(ROOT_DIR / "tools"))
    from blender_render import render_views

    head, lm = load_head(), FaceLandmarker()
    translator = load_translator()
    f = LENS_MM / SENSOR_MM * args.size
    pivot = face_pivot(head)
    rows = []
    media = args.media or DEFAULT_MEDIA
    for name, key in SHEET:
        e = _enroll(head, lm, key, media)
        print(f"[likeness sheet] {name}: enrolled", file=sys.stderr, flush=True)
        shapes = [e.neutral if s == 0 else translator.translate(e.neutral[None], s)[0] for s in STRENGTHS]
        texture = read_image(e.photo_texture_path)
        cams, verts, eyes, cavities = [], [], [], []
        for shape in shapes:
            # the eyeballs in each shape's own sockets, the mouth cavity behind its own lips
            eyeballs = place_eyeballs(head, shape)
            cavity = shape[head_renders.mouth_loop(head)].mean(0) + head_renders.MOUTH_CAVITY_OFFSET
            for yaw in YAWS:
                cams.append(orbit_camera(yaw, 0.0, DISTANCE, pivot, f, args.size, args.size))
                verts.append(shape)
                eyes.append(eyeballs.centers)
                cavities.append(cavity)
        images = render_views(np.stack(verts), head.triangles, cams, uv=head.uv, triangle_uv=head.triangle_uv,
                              texture=texture, samples=args.samples, threads=2, cavity_centers=np.stack(cavities),
                              eyeball_centers=np.stack(eyes), eyeball_radius=eyeballs.radius)
        row = np.concatenate(images, axis=1)
        label = np.full((28, row.shape[1], 3), 255, np.uint8)
        cv2.putText(label, name, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        rows.append(np.concatenate([label, row], axis=0))
    header = np.full((30, rows[0].shape[1], 3), 255, np.uint8)
    for k, s in enumerate(STRENGTHS):
        text = "input" if s == 0 else f"strength {s:g}"
        cv2.putText(header, f"{text}: front | 40 deg", (k * 2 * args.size + 8, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (0, 0, 0), 1, cv2.LINE_AA)
    sheet = np.concatenate([header] + rows, axis=0)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 88])
    print(f"[likeness sheet] {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
