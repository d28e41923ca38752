"""``bench eyes``: do the mesh's eye openings sit on the person's eyes? The eye-opening error of
the enrollment before and after its lid fit (magic_mirror_addon/enroll/eyes.py).

eye_opening_error_px: per view and eye (seen within 60 degrees of its front), the symmetric mean
distance between the projected lid margin of the enrolled mesh (fitted cameras) and the eye
contour the detector finds in that view, px at a long side of 1024; mean over views and eyes.

Subjects: the synthetic subjects of ``bench enroll`` (magic_mirror_dev/subjects.py: sampled
identities + a free-form perturbation, the scikit-image astronaut's face mapped onto the skin
through the 468 landmarks, rendered by Blender from 5 views at 1024x1024; cached), and
../shared/media/mvfnet_{left,front,right}.jpg when present (development media, read only, never
committed; 224x224). On the synthetic subjects the figure is also given against the
ground-truth mesh's lid margin (true cameras): the astronaut's eyes are painted onto the skin
where the landmark embedding puts her landmarks, i.e. 4-6 mm below hm08's lower lid, so there
the detector (and a viewer) sees a painted eye that the true mesh's opening does not match;
fitting the lids to the visible eye moves them away from that margin. The surface error
(face region, mm) before and after shows what the lid fit costs the shape.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from magic_mirror_addon.paths import ROOT_DIR

from . import Row

N_SUBJECTS = 3


def add_arguments(parser) -> None:
    parser.add_argument("--subjects", type=int, default=N_SUBJECTS, help="synthetic subjects (default 3)")
    parser.add_argument("--media", type=Path, default=ROOT_DIR.parent / "shared" / "media",
                        help="folder with the development media mvfnet_{left,front,right}.jpg (read only; "
                             "default ../shared/media)")


def _truth_error(head, eyes, recon, cams, gt, true_cams) -> float:
    """Eye-opening error of ``recon`` (fitted cameras) against the ground-truth lid margin (true cameras)."""
    from magic_mirror_addon.head.complete import place_eyeballs

    out = []
    centers = place_eyeballs(head, gt).centers
    for c, ct in zip(cams, true_cams):
        scale = eyes.ERROR_SIZE / max(c.width, c.height)
        for side, arc in enumerate(eyes.rim_arcs(head)):
            if eyes.eye_view_weight(ct, centers[side]) <= 0:
                continue
            out.append(scale * eyes.contour_distance(eyes.rim_contour(recon, arc, c), eyes.rim_contour(gt, arc, ct)))
    return float(np.mean(out))


def _enroll_both(head, landmarker, paths, out):
    """(unfitted neutral, fitted neutral, enrollment, lid-fit seconds): one enrollment without the lid
    fit, then the lid fit on what it stored (the same inputs run_enrollment's fit gets)."""
    from magic_mirror_addon.enroll import eyes, run_enrollment

    e = run_enrollment(paths, out, head=head, landmarker=landmarker, fit_lids=False)
    t = time.perf_counter()
    fitted = eyes.fit_lids(head, e.neutral, e.cameras, e.view_landmarks, e.eyeball_centers)
    return e.neutral, fitted, e, time.perf_counter() - t


def run(args) -> list[Row]:
    from magic_mirror_addon.enroll import eyes
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.head import load_head
    from magic_mirror_dev.subjects import render_subject, surface_error_mm

    head = load_head()
    lm = FaceLandmarker()
    n_subjects = getattr(args, "subjects", N_SUBJECTS)
    res = {k: [] for k in ("before", "after", "truth_before", "truth_after", "surf_before", "surf_after", "sec")}
    work = Path(tempfile.mkdtemp(prefix="mm_bench_eyes_"))
    rows_mv = []
    try:
        for seed in range(n_subjects):
            print(f"[bench eyes] subject {seed}: rendering / cache", file=sys.stderr, flush=True)
            gt, paths, true_cams = render_subject(head, seed, landmarker=lm)
            before, after, e, sec = _enroll_both(head, lm, paths, work / f"s{seed}")
            err = lambda v: eyes.eye_opening_error_px(head, v, e.cameras, e.view_landmarks)["mean"]
            vals = dict(before=err(before), after=err(after),
                        truth_before=_truth_error(head, eyes, before, e.cameras, gt, true_cams),
                        truth_after=_truth_error(head, eyes, after, e.cameras, gt, true_cams),
                        surf_before=surface_error_mm(head, before, gt), surf_after=surface_error_mm(head, after, gt),
                        sec=sec)
            for k, v in vals.items():
                res[k].append(v)
            print(f"[bench eyes] subject {seed}: " + ", ".join(f"{k} {v:.3f}" for k, v in vals.items()),
                  file=sys.stderr, flush=True)
        media = Path(getattr(args, "media", None) or ROOT_DIR.parent / "shared" / "media")
        mv = [media / f"mvfnet_{n}.jpg" for n in ("left", "front", "right")]
        if all(p.is_file() for p in mv):
            print(f"[bench eyes] reading development media from {media} (not part of the project)", file=sys.stderr)
            before, after, e, _ = _enroll_both(head, lm, mv, work / "mvfnet")
            b = eyes.eye_opening_error_px(head, before, e.cameras, e.view_landmarks)
            a = eyes.eye_opening_error_px(head, after, e.cameras, e.view_landmarks)
            per = "; ".join(f"{n} {np.nanmean(x):.2f} -> {np.nanmean(y):.2f}"
                            for n, x, y in zip(("left", "front", "right"), b["per_view"], a["per_view"]))
            rows_mv = [
                Row("eye_opening_error_px_mvfnet", a["mean"], "px@1024",
                    f"before the lid fit {b['mean']:.2f}; per view {per}; shared/media (read only)"),
                Row("eye_opening_error_px_mvfnet_before", b["mean"], "px@1024", "the same enrollment without the lid fit"),
            ]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    m = lambda k: float(np.mean(res[k]))
    n = f"{n_subjects} synthetic subjects, 5 views at 1024"
    return [
        Row("eye_opening_error_px", m("after"), "px@1024", f"before the lid fit {m('before'):.2f}; {n}"),
        Row("eye_opening_error_px_before", m("before"), "px@1024", "the same enrollments without the lid fit"),
        Row("eye_opening_truth_px", m("truth_after"), "px@1024",
            f"against the true mesh's lid margin (not the painted eye); before {m('truth_before'):.2f}"),
        Row("eye_opening_truth_px_before", m("truth_before"), "px@1024", "without the lid fit"),
        Row("surface_error_mm_lid_fit", m("surf_after"), "mm", f"without the lid fit {m('surf_before'):.3f} (bench enroll's metric)"),
        Row("surface_error_mm_no_lid_fit", m("surf_before"), "mm", ""),
        Row("lid_fit_seconds", m("sec"), "s", "5 views"),
    ] + rows_mv
