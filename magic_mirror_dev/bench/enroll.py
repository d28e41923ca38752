"""``bench enroll``: reconstruction error and speed of the enrollment on synthetic subjects.

Subjects and the surface error: ``magic_mirror_dev/subjects.py``, here the hard subjects of issue 20
(3 subjects at slider sigma 0.5 with 2 mm of free-form detail, 5 views at 1024x1024; the 3-view and
1-view variants use subsets of them). The mean head and the coarse (identity-space)
fit are printed beside the refined result. Also enrolls ../shared/media/mvfnet_{left,front,right}.jpg
when present (development media, read only, never committed) and prints the per-view reprojection NME.

Sections (``--only a,b``; default accuracy and busy): ``accuracy`` (the above) and ``busy``: the 5-view enrollment
of subject 0 timed on an idle machine and beside one and two competing busy processes (plain
``while True: pass`` loops, the stand-in for the user's own renders in Blender), interleaved, median
of ``--frames`` runs each (default 3). Targets: under 1.3x and under 2x the idle time (one thread's
fair share of two busy cores is 1.5x). The load average before the section is printed beside them.
``landmark_oracle`` (only when named): the tuning subjects 3-5 enrolled as they are and with their own
detector offsets (``magic_mirror_dev/landmark_bias.py``, an oracle from the truth): the headroom a model
of where the detector puts the landmarks on non-average faces would open.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from magic_mirror_addon.paths import ROOT_DIR

from ..subjects import N_SUBJECTS, VIEWS_1, VIEWS_3, render_subject, surface_error_mm
from . import Row


# --------------------------------------------------------------------------------------- run ----

# The hard subjects of issue 20: identities at MakeHuman slider sigma 0.5 (the head prior's sigma is
# slider sigma 0.3, so 0.5 / 0.3 of it), 2 mm RMS of free-form detail the identity space cannot express.
HARD_SIGMA = 0.5 / 0.3
HARD_PERTURB_RMS = 0.002
HARD_SEEDS = (0, 1, 2)


def section_accuracy(args, head, lm) -> list[Row]:
    from magic_mirror_addon.enroll import run_enrollment

    res = {k: [] for k in ("mean", "coarse5", "ref5", "ref3", "ref1", "coarse3", "sec5", "nme5", "cnme5", "fallback")}
    work = Path(tempfile.mkdtemp(prefix="mm_bench_enroll_"))
    nme_rows = []
    try:
        for seed in HARD_SEEDS:
            print(f"[bench enroll] subject {seed}: rendering / cache", file=sys.stderr, flush=True)
            gt, paths, _ = render_subject(head, seed, landmarker=lm, sigma=HARD_SIGMA, perturb_rms=HARD_PERTURB_RMS)
            res["mean"].append(surface_error_mm(head, head.vertices, gt))
            for n_views, sel in ((5, list(range(5))), (3, VIEWS_3), (1, VIEWS_1)):
                t = time.perf_counter()
                e = run_enrollment([paths[i] for i in sel], work / f"s{seed}_{n_views}", head=head, landmarker=lm)
                dt = time.perf_counter() - t
                err = surface_error_mm(head, e.neutral, gt)
                coarse = surface_error_mm(head, e.coarse_neutral, gt)
                print(f"[bench enroll] subject {seed} {n_views} views: {err:.3f} mm (coarse {coarse:.3f}, mean head "
                      f"{res['mean'][-1]:.3f}); NME {e.report['reprojection_nme_percent']:.2f} % (coarse "
                      f"{e.report['coarse_reprojection_nme_percent']:.2f}); fallback "
                      f"{e.report.get('refinement_fallback')}; in {dt:.1f} s", file=sys.stderr, flush=True)
                if n_views == 5:
                    res["coarse5"].append(coarse)
                    res["sec5"].append(dt)
                    res["ref5"].append(err)
                    res["nme5"].append(e.report["reprojection_nme_percent"])
                    res["cnme5"].append(e.report["coarse_reprojection_nme_percent"])
                    res["fallback"].append(bool(e.report.get("refinement_fallback")))
                elif n_views == 3:
                    res["ref3"].append(err)
                    res["coarse3"].append(coarse)
                else:
                    res["ref1"].append(err)
        media = ROOT_DIR.parent / "shared" / "media"
        mv = [media / f"mvfnet_{n}.jpg" for n in ("left", "front", "right")]
        if all(p.is_file() for p in mv):
            print(f"[bench enroll] reading development media from {media} (not part of the project)", file=sys.stderr)
            e = run_enrollment(mv, work / "mvfnet", head=head, landmarker=lm)
            for v in e.report["views"]:
                nme_rows.append(Row(f"mvfnet_{v['source'].split('_')[-1].split('.')[0]}_nme_percent",
                                    v["reprojection_nme_percent"], "%",
                                    f"{v['status']}; shared/media (read only); coarse {v['coarse_reprojection_nme_percent']}"))
            nme_rows.append(Row("mvfnet_refinement_fallback", int(bool(e.report.get("refinement_fallback"))), "",
                                "1: the refinement fitted worse than the coarse fit and was dropped"))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    m = lambda k: float(np.mean(res[k]))
    n = len(HARD_SEEDS)
    base = f"mean head {m('mean'):.2f} mm (same {n} subjects: sigma 0.5, 2 mm detail)"
    each = ", ".join(f"{x:.2f}" for x in res["ref5"])
    rows = [
        Row("surface_error_mm_5views", m("ref5"), "mm", f"target <= 1.0 mean, <= 1.2 each ({each}); {base}; "
                                                       f"coarse {m('coarse5'):.2f}"),
        Row("surface_error_mm_5views_worst", float(np.max(res["ref5"])), "mm", "target <= 1.2"),
        Row("surface_error_mm_3views", m("ref3"), "mm", f"{base}; coarse {m('coarse3'):.2f}"),
        Row("surface_error_mm_1view", m("ref1"), "mm", base),
        Row("coarse_surface_error_mm_5views", m("coarse5"), "mm", base),
        Row("mean_head_surface_error_mm", m("mean"), "mm", "baseline: the template's mean head"),
        Row("reprojection_nme_percent_5views", m("nme5"), "%", f"coarse fit {m('cnme5'):.2f} %; refinement dropped "
                                                              f"for {sum(res['fallback'])} of {n}"),
        Row("enroll_seconds_5views", m("sec5"), "s", "target <= 15 s idle; paper ~180 s (GTX 1070)"),
    ]
    return rows + nme_rows


def section_busy(args, head, lm) -> list[Row]:
    from magic_mirror_addon.enroll import run_enrollment

    runs = args.frames or 3
    _, paths, _ = render_subject(head, 0, landmarker=lm)
    work = Path(tempfile.mkdtemp(prefix="mm_bench_enroll_busy_"))
    times: dict[int, list[float]] = {0: [], 1: [], 2: []}
    load = os.getloadavg()
    try:
        run_enrollment(paths, work / "warm", head=head, landmarker=lm)  # imports, caches
        for r in range(runs):
            for competing in (0, 1, 2):
                busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(competing)]
                try:
                    time.sleep(0.3)
                    t = time.perf_counter()
                    run_enrollment(paths, work / f"r{r}_{competing}", head=head, landmarker=lm)
                    times[competing].append(time.perf_counter() - t)
                finally:
                    for b in busy:
                        b.kill()
                        b.wait()
                print(f"[bench enroll] run {r}: {competing} busy process(es): {times[competing][-1]:.2f} s",
                      file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    med = {k: float(np.median(v)) for k, v in times.items()}
    loaded = f"load average {load[0]:.1f} on {os.cpu_count()} cores before the runs"
    return [
        Row("enroll_seconds_5views_idle", med[0], "s", f"subject 0, median of {runs}; {loaded}"),
        Row("enroll_seconds_5views_busy1", med[1], "s", "beside 1 busy process"),
        Row("enroll_seconds_5views_busy2", med[2], "s", "beside 2 busy processes"),
        Row("enroll_busy1_ratio", med[1] / med[0], "x", "target < 1.3"),
        Row("enroll_busy2_ratio", med[2] / med[0], "x", "target < 2 (fair share of 2 busy cores: 1.5)"),
        Row("load_average_1min", round(load[0], 2), "", loaded),
    ]


# The tuning subjects (same recipe as HARD_SEEDS, never the reported ones) for the oracle section.
TUNING_SEEDS = (3, 4, 5)


def section_landmark_oracle(args, head, lm) -> list[Row]:
    """How much of the accuracy target a model of where the detector puts the landmarks on
    non-average faces could give (issue 20 (a)), measured on the tuning subjects: each enrolled as
    it is and with its own detector offsets (magic_mirror_dev/landmark_bias.py: measured with the
    true mesh and cameras, so an oracle no enrollment can have), beside the mean head and the
    coarse fits of the same run."""
    from magic_mirror_addon.enroll import run_enrollment
    from magic_mirror_addon.enroll.views import load_photo_views

    from ..landmark_bias import detector_offsets, landmark_nme, with_landmark_offsets

    res = {k: [] for k in ("mean", "ours", "coarse", "oracle", "oracle_coarse", "gt_nme", "gt_nme_oracle",
                           "coarse_nme", "oracle_nme", "oracle_coarse_nme")}
    work = Path(tempfile.mkdtemp(prefix="mm_bench_enroll_oracle_"))
    try:
        for seed in TUNING_SEEDS:
            gt, paths, cams = render_subject(head, seed, landmarker=lm, sigma=HARD_SIGMA, perturb_rms=HARD_PERTURB_RMS)
            dets = [v.landmarks[:, :2] for v in load_photo_views(paths, lm)]
            offsets = detector_offsets(head, gt, cams, dets)
            res["mean"].append(surface_error_mm(head, head.vertices, gt))
            res["gt_nme"].append(float(landmark_nme(head, gt, cams, dets).mean()))
            res["gt_nme_oracle"].append(float(landmark_nme(head, gt, cams, dets, offsets).mean()))
            for key, h in (("ours", head), ("oracle", with_landmark_offsets(head, offsets))):
                e = run_enrollment(paths, work / f"s{seed}_{key}", head=h, landmarker=lm)
                res[key].append(surface_error_mm(head, e.neutral, gt))
                pre = "oracle_" if key == "oracle" else ""
                res[pre + "coarse"].append(surface_error_mm(head, e.coarse_neutral, gt))
                res[pre + "coarse_nme"].append(e.report["coarse_reprojection_nme_percent"])
                if key == "oracle":
                    res["oracle_nme"].append(e.report["reprojection_nme_percent"])
            print(f"[bench enroll] tuning subject {seed}: ours {res['ours'][-1]:.3f} mm (coarse {res['coarse'][-1]:.3f}), "
                  f"with its detector offsets {res['oracle'][-1]:.3f} (coarse {res['oracle_coarse'][-1]:.3f}); the true mesh "
                  f"fits the detections at {res['gt_nme'][-1]:.2f} % NME (true cameras), {res['gt_nme_oracle'][-1]:.2f} % "
                  f"with the offsets; coarse fit {res['coarse_nme'][-1]:.2f} %", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    m = lambda k: float(np.mean(res[k]))
    each = lambda k: " / ".join(f"{x:.2f}" for x in res[k])
    seeds = ", ".join(map(str, TUNING_SEEDS))
    return [
        Row("oracle_surface_error_mm_5views", m("oracle"), "mm",
            f"({each('oracle')}); ours {m('ours'):.3f} ({each('ours')}) and mean head {m('mean'):.2f} in the same run; "
            f"tuning subjects {seeds}, each enrolled with its own detector offsets (from the truth: an oracle)"),
        Row("oracle_coarse_surface_error_mm_5views", m("oracle_coarse"), "mm",
            f"({each('oracle_coarse')}); ours {m('coarse'):.3f} ({each('coarse')})"),
        Row("gt_landmark_nme_percent", m("gt_nme"), "%",
            f"the true mesh at the true cameras against the detections; coarse fit {m('coarse_nme'):.2f} % (its own "
            f"cameras); the true mesh with its offsets {m('gt_nme_oracle'):.2f} %"),
        Row("oracle_reprojection_nme_percent_5views", m("oracle_nme"), "%",
            f"with the offsets: coarse fit {m('oracle_coarse_nme'):.2f} %"),
    ]


SECTIONS = {"accuracy": section_accuracy, "busy": section_busy, "landmark_oracle": section_landmark_oracle}
DEFAULT_SECTIONS = ("accuracy", "busy")


def run(args) -> list[Row]:
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.head import load_head

    head = load_head()
    lm = FaceLandmarker()
    only = getattr(args, "only", None)
    rows: list[Row] = []
    for name in (only.split(",") if only else DEFAULT_SECTIONS):
        rows += SECTIONS[name](args, head, lm)
    return rows
