"""docs/eyes_lid_fit.png: the lid fit on synthetic subject 0 of ``bench enroll`` (rendered by Blender,
the scikit-image astronaut's face on the skin; cached in models/cache/enroll_bench/).

Top: the front view with the detected eye contour (yellow) and the enrolled mesh's projected lid
margins, without (red) and with (green) the lid fit. Bottom: the enrolled head rendered frontally
with its photo texture and eyeballs, without the lid fit (and the photos' eyes baked onto the lids)
and with it.

    .venv/bin/python tools/eyes_figure.py [-o docs/eyes_lid_fit.png]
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
sys.path.insert(0, str(ROOT / "tools"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "eyes_lid_fit.png")
    args = ap.parse_args()

    from blender_render import render_views
    from PIL import Image

    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_addon.enroll import eyes, run_enrollment
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.texture.photo import bake_photo_texture
    from magic_mirror_dev.subjects import render_subject

    head = load_head()
    lm = FaceLandmarker()
    _, paths, _ = render_subject(head, 0, landmarker=lm)
    with tempfile.TemporaryDirectory() as tmp:
        e = run_enrollment(paths, Path(tmp) / "s0", head=head, landmarker=lm, fit_lids=False)
        images = [np.asarray(Image.open(p).convert("RGB")) for p in paths]
    after = eyes.fit_lids(head, e.neutral, e.cameras, e.view_landmarks, e.eyeball_centers)
    masks = [~eyes.eye_masks(l, c.width, c.height, eyes.EYE_MASK_GROW * float(np.linalg.norm(l[33] - l[263])))
             for l, c in zip(e.view_landmarks, e.cameras)]
    views = list(zip(images, e.cameras))
    tex_before = bake_photo_texture(e.neutral, head.triangles, head.uv, head.triangle_uv, views).texture
    tex_after = bake_photo_texture(after, head.triangles, head.uv, head.triangle_uv, views, view_masks=masks).texture

    # top: the front photo with contours, cropped to the eyes
    arcs = eyes.rim_arcs(head)
    img = images[0].copy()
    cam, l0 = e.cameras[0], e.view_landmarks[0]
    for side in range(2):
        for v, col in ((e.neutral, (230, 40, 40)), (after, (40, 200, 40))):
            c = eyes.rim_contour(v, arcs[side], cam)
            cv2.polylines(img, [np.rint(c * 16).astype(np.int32)], True, col, 2, cv2.LINE_AA, 4)
        for q in eyes.eye_contour(l0, side):
            cv2.circle(img, tuple(int(x) for x in np.rint(q * 16)), 3 * 16, (255, 220, 0), -1, cv2.LINE_AA, 4)
    d = float(np.linalg.norm(l0[33] - l0[263]))
    ctr = l0[[33, 263]].mean(0)
    x0, x1 = int(ctr[0] - 0.85 * d), int(ctr[0] + 0.85 * d)
    y0, y1 = int(ctr[1] - 0.3 * d), int(ctr[1] + 0.3 * d)
    top = cv2.resize(img[y0:y1, x0:x1], (1024, int(1024 * (y1 - y0) / (x1 - x0))), interpolation=cv2.INTER_AREA)

    # bottom: frontal renders of the enrolled head with its texture and eyeballs
    piv = head.landmarks(e.neutral)[[33, 263]].mean(0)
    rcam = orbit_camera(0.0, 0.0, 0.3, piv, 1500.0, 512, 200)
    renders = []
    for v, tex in ((e.neutral, tex_before), (after, tex_after)):
        renders.append(render_views(v, head.triangles, [rcam], uv=head.uv, triangle_uv=head.triangle_uv, texture=tex,
                                    samples=16, eyeball_centers=e.eyeball_centers[None],
                                    eyeball_radius=e.eyeball_radius)[0])
    bottom = np.concatenate(renders, 1)
    bottom = cv2.resize(bottom, (1024, int(bottom.shape[0] * 1024 / bottom.shape[1])))
    out = np.concatenate([top, np.full((6, 1024, 3), 255, np.uint8), bottom], 0)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(out).save(args.output, optimize=True)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
