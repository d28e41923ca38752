"""``bench track``: the tracker and the tracking energy, on real footage and on synthetic truth.

Sections (``--only a,b``; default all):

``parity``     landmarks on video vs MediaPipe's own video mode (``.side-venv-mediapipe``), every frame of
               ``../shared/media/lp_*.mp4`` (development footage, read only): our tracker with its
               periodic safety check, and without any periodic detection as the reference.
``synthetic``  the template head rendered by Blender performing the scripted sequence (weights, pose,
               vertices known): weight_mae (+ the all-zero floor), vertex_error_mm, pose_error_deg, solve_ms.
``real``       lp_*.mp4 with the template head: reprojection_nme_pct_median, jitter.
``hamilton``   the Hamilton clip (cuts, several faces): lost and other-person frames.
``speed``      end_to_end_fps (decode -> keyed weights) at 480x480, 1 and 2 threads, decode + landmarks beside.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from magic_mirror_addon.face import FaceLandmarker, FaceTracker, iter_video_frames
from magic_mirror_addon.face.metrics import nme
from magic_mirror_addon.paths import ROOT_DIR

from .. import oracle
from . import Row

MEDIA = ROOT_DIR.parent / "shared" / "media"
if not MEDIA.is_dir():  # a worktree beside the project: the shared media sit two levels up
    MEDIA = ROOT_DIR.parents[1] / "shared" / "media"
PARITY_FRAMES = 150  # per clip (the longest clip has 1008): 5 periodic checks each
TARGET_PARITY_MEAN, TARGET_PARITY_MAX = 0.05, 0.5


def media_clips(pattern: str = "lp_*.mp4") -> list[Path]:
    return sorted(MEDIA.glob(pattern)) if MEDIA.is_dir() else []


def read_frames(path: Path, limit: int | None = None) -> list[np.ndarray]:
    frames = []
    for rgb in iter_video_frames(path):
        frames.append(rgb)
        if limit and len(frames) >= limit:
            break
    return frames


def parity_errors(frames: list[np.ndarray], reference: list, landmarker, redetect_every: int) -> list[float]:
    """Per-frame NME (%) of our tracker vs MediaPipe video mode, on frames where both see a face."""
    tracker = FaceTracker(landmarker, redetect_every=redetect_every)
    out = []
    for rgb, ref in zip(frames, reference):
        face = tracker.update(rgb)
        if face is not None and ref:
            out.append(100.0 * nme(face.landmarks, np.asarray(ref[0], np.float32)))
    return out


def section_parity(args, log) -> list[Row]:
    clips = media_clips()
    if not clips or not oracle.available():
        why = "no ../shared/media clips" if not clips else f"no {oracle.SIDE_VENV.name} (tools/make_mediapipe_fixture.py)"
        return [Row("video_parity_nme_pct_mean", None, "%", f"not measured: {why}")]
    lm = FaceLandmarker(threads=1)
    ours, never = [], []
    for clip in clips:
        frames = read_frames(clip, PARITY_FRAMES)
        ref = oracle.run_face_mesh(frames, static=False, max_faces=1)["frames"]
        ours += parity_errors(frames, ref, lm, 30)
        never += parity_errors(frames, ref, lm, 10**9)
        log(f"parity {clip.name}: {len(frames)} frames, mean {np.mean(ours):.4f} %")
    src = f"{len(clips)} clips of ../shared/media (read only), {len(ours)} frames"
    return [
        Row("video_parity_nme_pct_mean", float(np.mean(ours)), "%",
            f"target <= {TARGET_PARITY_MEAN}; no periodic check {np.mean(never):.4f}; {src}"),
        Row("video_parity_nme_pct_max", float(np.max(ours)), "%",
            f"target <= {TARGET_PARITY_MAX}; no periodic check {np.max(never):.4f}"),
        Row("video_parity_nme_pct_p99", float(np.percentile(ours, 99)), "%", "MediaPipe video mode, every frame"),
    ]


def _vertex_error_mm(model, results, truth) -> float:
    """Posed face vertices (camera frame) vs the truth after one similarity alignment for the take."""
    from magic_mirror_addon.enroll.fit import umeyama

    face = np.flatnonzero(model.head.groups["face"])
    est, gt = [], []
    for r, V, R, t in zip(results, truth["vertices"], truth["rotation"], truth["translation"]):
        est.append(model.vertices(r.weights)[face] @ r.rotation.T + r.translation)
        gt.append(V[face] @ R.T + t)
    est, gt = np.concatenate(est).astype(np.float64), np.concatenate(gt).astype(np.float64)
    s, R, t = umeyama(est, gt)
    return float(1000 * np.linalg.norm(s * est @ R.T + t - gt, axis=1).mean())


def section_synthetic(args, log) -> list[Row]:
    """The template head with the astronaut's face, rendered by Blender (magic_mirror_dev.performance)
    performing the scripted sequence, tracked with the true K."""
    import time

    from magic_mirror_addon.track import TrackInfo, template_model, track_video
    from magic_mirror_addon.track.solve import rotation_angle_deg

    from ..performance import cached_performance, load_truth, scripted_performance

    rendered = cached_performance(scripted_performance(SYNTH_FRAMES, 24.0), size=256, samples=4)
    truth = load_truth(rendered.truth)
    model = template_model()
    info = TrackInfo()
    results = list(track_video(rendered.video, model, K=truth["K"], landmarker=FaceLandmarker(threads=1), info=info))
    W = np.stack([r.weights for r in results])
    gt = truth["weights"]
    moving = gt.max(0) > 0.05
    mae = float(np.abs(W - gt)[:, moving].mean())
    floor = float(gt[:, moving].mean())
    pose = float(np.mean([rotation_angle_deg(r.rotation, R) for r, R in zip(results, truth["rotation"])]))
    # the solve alone, timed again on the cached landmarks (best of 3 passes: the cores are shared)
    from magic_mirror_addon.track import Solver

    lms = [r.landmarks for r in results]
    best = []
    for _ in range(3):
        solver = Solver(model, truth["K"])
        ms = []
        for u in lms:
            t0 = time.perf_counter()
            solver.solve(u)
            ms.append(1000 * (time.perf_counter() - t0))
        best.append(float(np.median(ms)))
    src = f"{len(results)} frames 256x256, template head, Blender Cycles"
    return [
        Row("weight_mae", mae, "", f"target <= 0.05; all-zero weights {floor:.4f}; {int(moving.sum())} moving units; {src}"),
        Row("weight_mae_zero_floor", floor, "", "MAE of all-zero weights over the same units"),
        Row("vertex_error_mm", _vertex_error_mm(model, results, truth), "mm", "face region, one similarity for the take"),
        Row("pose_error_deg", pose, "deg", "mean rotation error; head turns up to 40 deg"),
        Row("solve_ms", min(best), "ms", "target <= 3 ms per frame; 1 thread, median, best of 3"),
        Row("flow_term_gain", None, "", "not measured: the E_flow targets are not computed in this version"),
    ]


def _jitter_mm(model, results) -> float:
    V = np.stack([model.vertices(r.weights)[model.head.groups["face"]] for r in results if r.valid]).astype(np.float64)
    if len(V) < 3:
        return float("nan")
    return float(1000 * np.linalg.norm(V[:-2] - 2 * V[1:-1] + V[2:], axis=2).mean())


def section_real(args, log) -> list[Row]:
    """lp_*.mp4 tracked with the template head (K estimated): reprojection NME and jitter."""
    from magic_mirror_addon.track import TrackInfo, template_model, track_video

    clips = media_clips()
    if not clips:
        return [Row("reprojection_nme_pct_median", None, "%", "not measured: no ../shared/media clips")]
    model = template_model()
    lm = FaceLandmarker(threads=1)
    nmes, jit = [], []
    for clip in clips:
        info = TrackInfo()
        res = []
        for r in track_video(clip, model, landmarker=lm, info=info):
            res.append(r)
            if len(res) >= REAL_FRAMES:
                break
        nmes += [100 * r.residual for r in res if r.valid]
        jit.append(_jitter_mm(model, res))
        log(f"real {clip.name}: {len(res)} frames, NME median {np.median([100 * r.residual for r in res if r.valid]):.3f} %, "
            f"K {info.intrinsics_source} {info.K[0, 0]:.0f} px")
    return [
        Row("reprojection_nme_pct_median", float(np.median(nmes)), "%",
            f"target <= 2 %; {len(clips)} lp clips x {REAL_FRAMES} frames, template head (not enrolled), K estimated"),
        Row("jitter", float(np.nanmean(jit)), "mm/frame^2", "mean second difference of the face vertices (whole clips)"),
    ]


def section_hamilton(args, log) -> list[Row]:
    from magic_mirror_addon.track import TrackInfo, template_model, track_video

    clip = MEDIA / "fr_short_hamilton_clip.mp4"
    if not clip.is_file():
        return [Row("hamilton_lost_frames", None, "", "not measured: no Hamilton clip")]
    info = TrackInfo()
    res = list(track_video(clip, template_model(), landmarker=FaceLandmarker(threads=1), info=info))
    events = {}
    for r in res:
        events[r.event or "ok"] = events.get(r.event or "ok", 0) + 1
    return [
        Row("hamilton_lost_frames", int(sum(not r.valid for r in res)), "frames", f"of {len(res)}; events {events}"),
        Row("hamilton_other_person_frames", int(events.get("other person", 0)), "frames", "residual above OTHER_PERSON_NME"),
        Row("hamilton_cuts", int(info.cuts), "", "scene cuts seen (the clip has 3)"),
        Row("hamilton_wrongly_followed", None, "", "not measured: no per-frame identity labels; template head"),
    ]


def section_speed(args, log) -> list[Row]:
    import time

    from magic_mirror_addon.track import TrackInfo, template_model, track_video

    clip = MEDIA / "lp_d18.mp4"
    if not clip.is_file():
        return [Row("end_to_end_fps", None, "", "not measured: no lp_d18.mp4")]
    rows = []
    model = template_model()
    for threads in (1, 2):
        lm = FaceLandmarker(threads=threads)
        t0 = time.perf_counter()
        n = sum(1 for _ in track_video(clip, model, landmarker=lm, info=TrackInfo()))
        full = n / (time.perf_counter() - t0)
        tracker = FaceTracker(lm)
        t0 = time.perf_counter()
        m = sum(1 for rgb in iter_video_frames(clip) if tracker.update(rgb) is not None or True)
        ref = m / (time.perf_counter() - t0)
        target = 100 if threads == 2 else 60
        rows.append(Row(f"end_to_end_fps_{threads}t", full, "fps",
                        f"target >= {target}; decode + landmarks alone {ref:.1f} fps; lp_d18 480x480, {n} frames"))
    return rows


SYNTH_FRAMES = 48
REAL_FRAMES = 120
SECTIONS = {"parity": section_parity, "synthetic": section_synthetic, "real": section_real,
            "hamilton": section_hamilton, "speed": section_speed}


def run(args) -> list[Row]:
    only = getattr(args, "only", None)
    names = [s for s in (only.split(",") if only else SECTIONS)]
    rows: list[Row] = []
    for name in names:
        rows += SECTIONS[name](args, lambda m: print(f"[bench track] {m}", file=sys.stderr, flush=True))
    return rows
