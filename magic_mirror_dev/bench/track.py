"""``bench track``: the tracker and the tracking energy, on real footage and on synthetic truth.

Sections (``--only a,b``; default all):

``parity``     landmarks on video vs MediaPipe's own video mode (``.side-venv-mediapipe``), every frame of
               ``../shared/media/lp_*.mp4`` (development footage, read only): our tracker with its
               periodic safety check, and without any periodic detection as the reference.
``synthetic``  a synthetic subject far from the template and the template head, rendered by Blender
               performing the strong performance (every unit up to 1, yaw +-30; weights, pose, vertices
               known): per performed unit corr and slope, weight_mae beside the all-zero floor and the
               template tracked with itself, vertex_error_mm, pose_error_deg, solve_ms; a held-out subject's
               still face (still_face_weight_mean: track_heldout.py, rendered once and cached).
``real``       lp_*.mp4 with the template head: reprojection_nme_pct_median, jitter.
``hamilton``   the Hamilton clip (cuts, several faces): lost and other-person frames.
``speed``      end_to_end_fps (decode -> keyed weights) at 480x480, 1 and 2 threads, decode + landmarks beside.
``gaze``       the gaze from the iris on synthetic truth with turning eyeballs (track_gaze.py).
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
    from magic_mirror_addon.mesh.align import umeyama

    face = np.flatnonzero(model.head.groups["face"])
    est, gt = [], []
    for r, V, R, t in zip(results, truth["vertices"], truth["rotation"], truth["translation"]):
        est.append(model.vertices(r.weights)[face] @ r.rotation.T + r.translation)
        gt.append(V[face] @ R.T + t)
    est, gt = np.concatenate(est).astype(np.float64), np.concatenate(gt).astype(np.float64)
    s, R, t = umeyama(est, gt)
    return float(1000 * np.linalg.norm(s * est @ R.T + t - gt, axis=1).mean())


def _shape_error_mm(model, results, truth) -> float:
    """The same with one similarity per frame: the expression and identity error without the pose's."""
    from magic_mirror_addon.mesh.align import umeyama

    face = np.flatnonzero(model.head.groups["face"])
    out = []
    for r, V in zip(results, truth["vertices"]):
        est = model.vertices(r.weights)[face].astype(np.float64)
        gt = V[face].astype(np.float64)
        s, R, t = umeyama(est, gt)
        out.append(np.linalg.norm(s * est @ R.T + t - gt, axis=1).mean())
    return float(1000 * np.mean(out))


SUBJECT_SEED, SUBJECT_SIGMA = 0, 1.667  # x identity_sigma: MakeHuman slider sigma 0.5, far from the template


def _synthetic_subject(head, log, seed: int = SUBJECT_SEED, sigma: float = SUBJECT_SIGMA):
    """(shape for the renderer, the tracker's model) of a synthetic subject, sealed (its free-form
    detail kept off the lids and lips, so that its blinks close and its lips meet: subjects.py): its
    true neutral with the template's 46 expressions and the astronaut texture performs; the tracker
    uses its enrollment from its own 5 neutral views (magic_mirror_dev.subjects, cached)."""
    from magic_mirror_addon.track import subject_model

    from .. import subjects

    verts, out = subjects.enrolled_subject(head, seed, sigma, log)
    tex = subjects.astronaut_texture(head, 1024)
    return (verts, head.expression_deltas, tex), subject_model(out)


def unit_stats(W: np.ndarray, gt: np.ndarray, names: list[str], moving: np.ndarray) -> dict:
    """Per performed unit: (correlation, least-squares slope of tracked on true, MAE, all-zero MAE)."""
    out = {}
    for k in np.flatnonzero(moving):
        w, g = W[:, k].astype(np.float64), gt[:, k].astype(np.float64)
        corr = float(np.corrcoef(w, g)[0, 1]) if w.std() > 1e-6 else 0.0
        slope = float(np.polyfit(g, w, 1)[0])
        out[names[k]] = (corr, slope, float(np.abs(w - g).mean()), float(g.mean()))
    return out


def _track_synthetic(model, rendered, truth, flow: bool) -> tuple[dict, list]:
    from magic_mirror_addon.track import TrackInfo, track_video
    from magic_mirror_addon.track.solve import rotation_angle_deg

    info = TrackInfo()
    results = list(track_video(rendered.video, model, K=truth["K"], landmarker=FaceLandmarker(threads=1), info=info,
                               flow=flow))
    W = np.stack([r.weights for r in results])
    gt = truth["weights"]
    moving = gt.max(0) > 0.05
    units = unit_stats(W, gt, list(model.expression_names), moving)
    return {
        "units": units,
        "mae": float(np.abs(W - gt).mean()),
        "floor": float(gt.mean()),
        "mae_moving": float(np.abs(W - gt)[:, moving].mean()),
        "floor_moving": float(gt[:, moving].mean()),
        "moving": int(moving.sum()),
        "pose": float(np.mean([rotation_angle_deg(r.rotation, R) for r, R in zip(results, truth["rotation"])])),
        "vertex": _vertex_error_mm(model, results, truth),
        "shape": _shape_error_mm(model, results, truth),
        "corr": float(np.mean([v[0] for v in units.values()])),
        "solve_ms": float(np.median(info.solve_ms)),
    }, results


TARGET_CORR, TARGET_SLOPE = 0.85, (0.7, 1.3)


def _unit_rows(sub: dict, tpl: dict) -> list[Row]:
    rows = []
    for name, (corr, slope, mae, zero) in sub["units"].items():
        ok = corr >= TARGET_CORR and TARGET_SLOPE[0] <= slope <= TARGET_SLOPE[1]
        t = tpl["units"].get(name, (0.0, 0.0, 0.0, 0.0))
        rows.append(Row(f"unit_{name}", corr, "corr", f"slope {slope:+.2f}; MAE {mae:.3f} (all-zero {zero:.3f}); "
                        f"template: corr {t[0]:.2f} slope {t[1]:+.2f}; {'met' if ok else 'NOT met'} "
                        f"(corr >= {TARGET_CORR}, slope {TARGET_SLOPE[0]}-{TARGET_SLOPE[1]})"))
    return rows


def section_synthetic(args, log) -> list[Row]:
    """Two synthetic subjects rendered by Blender performing the strong performance (every unit up to 1,
    yaw +-30; 120 frames 256 x 256 at 30 fps, tracked with the true K): a synthetic subject far from
    the template tracked with its own 5-view enrollment (the figures), and the template head tracked
    with itself (model error excluded)."""
    import time

    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.performance import strong_performance
    from magic_mirror_addon.threads import bounded_blas
    from magic_mirror_addon.track import Solver, template_model

    from .. import subjects
    from ..performance import cached_performance, load_truth

    head = load_head()
    perf = strong_performance(SYNTH_FRAMES, 30.0)
    shape, enrolled_model = _synthetic_subject(head, log)
    r_sub = cached_performance(perf, size=256, samples=4, shape=shape)
    r_tpl = cached_performance(perf, size=256, samples=4)
    t_sub, t_tpl = load_truth(r_sub.truth), load_truth(r_tpl.truth)
    tpl_model = template_model(texture=subjects.astronaut_texture(head, 1024))
    sub, res_sub = _track_synthetic(enrolled_model, r_sub, t_sub, False)
    tpl, res_tpl = _track_synthetic(tpl_model, r_tpl, t_tpl, False)
    log(f"synthetic: subject {sub}; template {tpl}")
    # retargeting: the subject's clip read with the performer's identity fitted from it (no enrollment)
    from magic_mirror_addon.track import resolve_frames
    from magic_mirror_addon.track.identity import face_landmarks, fit_identity, performer_model, pick_frames

    # as `track --retarget` runs it (track/cli.py): a first pass on the template head (no texture: no
    # brows from the image, no occlusion check), then its frames re-solved with the fitted performer
    from magic_mirror_addon.track import TrackInfo, track_video

    res_first = list(track_video(r_sub.video, template_model(head), K=t_sub["K"], landmarker=FaceLandmarker(threads=1),
                                 info=TrackInfo()))
    performer, _ = performer_model(head, t_sub["K"], pick_frames(face_landmarks(res_first)))
    from magic_mirror_addon.track.identity import retarget_brows

    resolved = retarget_brows(r_sub.video, resolve_frames(res_first, performer, t_sub["K"]), performer,
                              t_sub["K"])  # the brows against the footage's own neutral frame
    W_rt = np.stack([r.weights for r in resolved])
    moving = t_sub["weights"].max(0) > 0.05
    rt = unit_stats(W_rt, t_sub["weights"], list(head.expression_names), moving)
    rt_corr = float(np.mean([v[0] for v in rt.values()]))
    # the enrolled track's frames re-solved instead (its brows, read against the subject's own look, kept)
    W_rs = np.stack([r.weights for r in resolve_frames(res_sub, performer, t_sub["K"])])
    rs = unit_stats(W_rs, t_sub["weights"], list(head.expression_names), moving)
    # the units the landmarks show at all: those the enrolled track reads (the rest read 0 whoever's model)
    readable = [k for k, v in sub["units"].items() if v[0] != 0.0]
    rt_read = float(np.mean([rt[k][0] for k in readable])) if readable else float("nan")
    rs_read = float(np.mean([rs[k][0] for k in readable])) if readable else float("nan")
    sub_read = float(np.mean([sub["units"][k][0] for k in readable])) if readable else float("nan")
    # who is it: the identity change each clip asks of each model (right person / someone else)
    gaps = {(clip, who): fit_identity(m, t["K"], pick_frames(face_landmarks(res))).gap
            for clip, res, t in (("subject", res_sub, t_sub), ("template", res_tpl, t_tpl))
            for who, m in (("subject", enrolled_model), ("template", tpl_model))}
    # the solve alone, timed again on the same landmarks (best of 3 passes: the cores are shared)
    lms = [r.landmarks for r in res_sub]
    best, best_cpu = [], []
    for _ in range(3):
        solver = Solver(enrolled_model, t_sub["K"])
        ms, cpu = [], []
        for u in lms:
            t0, c0 = time.perf_counter(), time.process_time()
            with bounded_blas(1):  # as the tracker solves each frame (track/pipeline.py)
                solver.solve(u)
            ms.append(1000 * (time.perf_counter() - t0))
            cpu.append(1000 * (time.process_time() - c0))
        best.append(float(np.median(ms)))
        best_cpu.append(float(np.median(cpu)))
    met = sum(c >= TARGET_CORR and TARGET_SLOPE[0] <= s <= TARGET_SLOPE[1] for c, s, _, _ in sub["units"].values())
    still = _still_face(log)
    src = (f"strong performance, {SYNTH_FRAMES} frames 256x256 rendered by Blender, subject (sigma "
           f"{SUBJECT_SIGMA:.2f} x identity sigma) enrolled from its own 5 views")
    return [
        Row("weight_mae", sub["mae"], "", f"target <= 0.4 x all-zero = {0.4 * sub['floor']:.4f}; all-zero weights "
            f"{sub['floor']:.4f} (46 units); template tracked with itself {tpl['mae']:.4f}; {src}"),
        Row("weight_mae_ratio", sub["mae"] / sub["floor"], "", "weight MAE / all-zero MAE (target <= 0.4)"),
        Row("weight_mae_performed", sub["mae_moving"], "", f"over the {sub['moving']} performed units; all-zero "
            f"{sub['floor_moving']:.4f}; template {tpl['mae_moving']:.4f}"),
        Row("units_met", f"{met}/{len(sub['units'])}", "", f"performed units with corr >= {TARGET_CORR} and slope "
            f"{TARGET_SLOPE[0]}-{TARGET_SLOPE[1]}"),
        *_unit_rows(sub, tpl),
        Row("weight_corr", sub["corr"], "", f"mean correlation over the performed units; template {tpl['corr']:.3f}"),
        Row("retarget_corr", rt_corr, "", f"the subject's clip read with the performer's identity fitted from the "
            f"footage, as track --retarget runs it (a first pass on the template head, the brows against the "
            f"footage's own most neutral frame), mean corr over "
            f"the performed units (enrolled: {sub['corr']:.3f}; the enrolled track's frames re-solved, its brows "
            f"kept: {np.mean([v[0] for v in rs.values()]):.3f}); target >= 0.8; jawOpen {rt.get('jawOpen', (0,))[0]:.2f}"),
        Row("retarget_corr_readable", rt_read, "", f"the same over the {len(readable)} performed units the enrolled "
            f"track reads ({', '.join(readable)}); enrolled {sub_read:.3f}; the enrolled track's frames re-solved "
            f"{rs_read:.3f}; the other {len(rt) - len(readable)} read 0 with either model"),
        Row("identity_gap_right", max(gaps[("subject", "subject")], gaps[("template", "template")]), "",
            f"identity change the footage asks of its own model (subject {gaps[('subject', 'subject')]:.3f}, template "
            f"{gaps[('template', 'template')]:.3f}); someone else: subject clip on the template "
            f"{gaps[('subject', 'template')]:.3f}, template clip on the subject {gaps[('template', 'subject')]:.3f}; "
            f"refused above OTHER_PERSON_GAP"),
        *still,
        Row("vertex_error_mm", sub["vertex"], "mm", f"face region, one similarity for the take; template "
            f"{tpl['vertex']:.3f}"),
        Row("vertex_error_mm_per_frame", sub["shape"], "mm", f"one similarity per frame (pose error removed); "
            f"template {tpl['shape']:.3f}"),
        Row("pose_error_deg", sub["pose"], "deg", f"mean rotation error, yaw up to 30 deg; template {tpl['pose']:.3f}"),
        Row("solve_ms", min(best_cpu), "ms", f"target <= 3 ms per frame; the process's CPU time, 1 thread, median, "
            f"best of 3 (wall {min(best):.2f} ms on the shared cores)"),
    ]


def _still_face(log) -> list[Row]:
    """A still face must stay still: held-out subject 1 (not the bench's subject; its 5-view
    enrollment) holding a neutral face through 60 frames of yaw +-30 (magic_mirror_dev/track_heldout.py,
    rendered and detected once, cached); its true weights are all 0, so the weight MAE is the mean
    tracked weight."""
    from magic_mirror_addon.threads import bounded_blas
    from magic_mirror_addon.track import Solver, subject_model

    from ..track_heldout import heldout_clip

    clip = heldout_clip(1, log, neutral=True)
    model = subject_model(clip["subject"])
    names = list(model.expression_names)
    solver = Solver(model, clip["truth"]["K"])
    with bounded_blas(1):
        W = np.stack([solver.solve(u).w for u in clip["landmarks"] if np.isfinite(u).all()])
    eye = np.array([n.startswith("eye") for n in names])
    top = int(np.argmax(W[:, ~eye].max(0)))
    worst = names[int(np.flatnonzero(~eye)[top])]
    rows = [Row("still_face_weight_mean", float(W.mean()), "", f"held-out still face, {len(W)} frames (truth: all 0, "
                f"so this is its weight MAE); without the eye units {W[:, ~eye].mean():.4f}, their largest "
                f"{W[:, ~eye].max():.2f} ({worst}); eye units' mean {W[:, eye].mean():.3f} (the solve alone)")]
    return rows + _still_brows(clip, model, log)


def _still_brows(clip, model, log) -> list[Row]:
    """The same still face's brows read from its frames (track/brows.py, as the tracker does after
    each solve): their weights should stay 0 (floor 0)."""
    import time

    from magic_mirror_addon.face import read_image
    from magic_mirror_addon.threads import bounded_blas
    from magic_mirror_addon.track import Solver
    from magic_mirror_addon.track.brows import BrowReader, brow_units, enrollment_views

    if model.texture is None:
        return []
    frames = sorted(clip["folder"].glob("frame_*.png"))
    reader = BrowReader(model, model.texture, enrollment_views(model))
    solver = Solver(model, clip["truth"]["K"])
    ks = [k for u in brow_units(list(model.expression_names)).values() for k in u]
    out, cpu = [], []
    with bounded_blas(1):
        for u, f in zip(clip["landmarks"], frames):
            if not np.isfinite(u).all():
                continue
            sol = solver.solve(u)
            rgb = read_image(f)
            c0 = time.process_time()
            out.append(reader.read(rgb, sol.R, sol.t, clip["truth"]["K"], sol.w)[ks])
            cpu.append(1000 * (time.process_time() - c0))
    B = np.stack(out)
    return [Row("still_face_brows_mean", float(B.mean()), "", f"the six brow units read from the image on the held-out "
                f"still face (floor 0: truth all 0), largest {B.max():.2f}, frames above 0.15: "
                f"{int((B.max(1) > 0.15).sum())} of {len(B)}; {np.median(cpu):.2f} ms per frame (process CPU time, "
                "median)")]


def _jitter_mm(model, results) -> float:
    V = np.stack([model.vertices(r.weights)[model.head.groups["face"]] for r in results if r.valid]).astype(np.float64)
    if len(V) < 3:
        return float("nan")
    return float(1000 * np.linalg.norm(V[:-2] - 2 * V[1:-1] + V[2:], axis=2).mean())


def enrolled(clip: Path, log) -> Path:
    """The clip's person enrolled from its own frames (``enroll --video``, 5 views), cached under
    models/cache/track_bench/ by the clip's size and modification time."""
    from magic_mirror_addon.enroll import run_enrollment
    from magic_mirror_addon.paths import CACHE_DIR

    st = clip.stat()
    out = CACHE_DIR / "track_bench" / f"enroll_{clip.stem}_{st.st_size}_{int(st.st_mtime)}"
    if not (out / "enrollment.npz").is_file():
        log(f"enrolling {clip.name} from its own frames into {out}")
        run_enrollment([], out, video=clip, views=5, overwrite=True)
    return out


def section_real(args, log) -> list[Row]:
    """lp_*.mp4, each tracked with its person enrolled from its own frames (the enrollment's camera
    has the clip's size, so its K is used): reprojection NME and jitter, with and without E_flow."""
    from magic_mirror_addon.track import TrackInfo, subject_model, track_video

    clips = media_clips()
    if not clips:
        return [Row("reprojection_nme_pct_median", None, "%", "not measured: no ../shared/media clips")]
    lm = FaceLandmarker(threads=1)
    nmes = {False: [], True: []}
    jit = {False: [], True: []}
    sources = set()
    for clip in clips:
        model = subject_model(enrolled(clip, log))
        for flow in (False, True):
            info = TrackInfo()
            res = []
            for r in track_video(clip, model, landmarker=lm, info=info, flow=flow):
                res.append(r)
                if len(res) >= REAL_FRAMES:
                    break
            sources.add(info.intrinsics_source)
            nmes[flow] += [100 * r.residual for r in res if r.valid]
            jit[flow].append(_jitter_mm(model, res))
            log(f"real {clip.name} flow={flow}: {len(res)} frames, NME median "
                f"{np.median([100 * r.residual for r in res if r.valid]):.3f} %, K {info.intrinsics_source}")
    return [
        Row("reprojection_nme_pct_median", float(np.median(nmes[False])), "%",
            f"target <= 2 %; with E_flow {np.median(nmes[True]):.3f}; {len(clips)} lp clips x <= {REAL_FRAMES} frames, "
            f"each enrolled from its own frames; intrinsics {'/'.join(sorted(sources))}"),
        Row("jitter", float(np.nanmean(jit[False])), "mm/frame^2",
            f"with E_flow {np.nanmean(jit[True]):.4f}; mean second difference of the face vertices, whole clips"),
    ]


HAMILTON_CLOSEUP = (82, 211)  # the performer's close-up shot (between the clip's 2nd and 3rd cut)
HAMILTON_AUDIENCE = 211  # from here on: the audience, the performer is not in the picture (checked by eye)


def section_hamilton(args, log) -> list[Row]:
    """The Hamilton clip (tiny faces, profile close-ups, cuts, an audience): the performer enrolled
    from his close-up shot; lost frames inside that shot, and frames after the cut to the audience
    that still follow someone (wrongly followed: he is not there)."""
    from magic_mirror_addon.enroll import run_enrollment
    from magic_mirror_addon.paths import CACHE_DIR
    from magic_mirror_addon.track import TrackInfo, subject_model, track_video

    from ..performance import write_mp4

    clip = MEDIA / "fr_short_hamilton_clip.mp4"
    if not clip.is_file():
        return [Row("hamilton_lost_frames", None, "", "not measured: no Hamilton clip")]
    out = CACHE_DIR / "track_bench" / f"enroll_hamilton_{clip.stat().st_size}"
    if not (out / "enrollment.npz").is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        seg = out.parent / "hamilton_closeup.mp4"
        frames = read_frames(clip)
        write_mp4(seg, frames[HAMILTON_CLOSEUP[0]:HAMILTON_CLOSEUP[1]], 29.97)
        log(f"enrolling the performer from frames {HAMILTON_CLOSEUP} into {out}")
        run_enrollment([], out, video=seg, views=5, overwrite=True)
    info = TrackInfo()
    res = list(track_video(clip, subject_model(out), landmarker=FaceLandmarker(threads=1), info=info))
    events = {}
    for r in res:
        events[r.event or "ok"] = events.get(r.event or "ok", 0) + 1
    a, b = HAMILTON_CLOSEUP
    lost = sum(not r.valid for r in res if a <= r.index < b)
    wrong = sum(r.valid for r in res if r.index >= HAMILTON_AUDIENCE)
    early = sum(r.valid for r in res if r.index < a)
    return [
        Row("hamilton_lost_frames", int(lost), "frames", f"of {b - a} in the performer's close-up; all events {events}"),
        Row("hamilton_wrongly_followed", int(wrong), "frames", f"of {len(res) - HAMILTON_AUDIENCE} after the cut to "
            "the audience (the performer is not there)"),
        Row("hamilton_early_tracked", int(early), "frames", f"of {a} before the close-up (tiny faces, profiles)"),
        Row("hamilton_cuts", int(info.cuts), "", "scene cuts seen"),
    ]


def section_speed(args, log) -> list[Row]:
    """Frames per second from video decode to weights (track_video), 1 and 2 threads for the landmark
    model, beside decode + landmarks alone (FaceTracker) on the same frames. The machine's cores are
    shared while measuring, so the 1-thread rows also give the rate from the process's own CPU time
    (what one idle core would do)."""
    import os
    import time

    from magic_mirror_addon.track import TrackInfo, subject_model, track_video

    clip = MEDIA / "lp_d18.mp4"
    if not clip.is_file():
        return [Row("end_to_end_fps", None, "", "not measured: no lp_d18.mp4")]
    rows = []
    model = subject_model(enrolled(clip, log))  # its K, its texture (the occlusion check runs)
    for threads in (1, 2):
        os.environ["MM_THREADS"] = str(threads)  # the engine bounds its pools to this (threads.py)
        lm = FaceLandmarker(threads=threads)
        t0, c0 = time.perf_counter(), time.process_time()
        tinfo = TrackInfo()
        n = sum(1 for _ in track_video(clip, model, landmarker=lm, info=tinfo))
        full, full_cpu = n / (time.perf_counter() - t0), n / (time.process_time() - c0)
        tracker = FaceTracker(lm)
        t0, c0 = time.perf_counter(), time.process_time()
        m = 0
        for rgb in iter_video_frames(clip):
            tracker.update(rgb)
            m += 1
        ref, ref_cpu = m / (time.perf_counter() - t0), m / (time.process_time() - c0)
        if threads == 1:  # what the iris model adds per frame (both eyes), on the same frames
            from magic_mirror_addon.face.iris import IrisLandmarker

            iris, tracker, iris_cpu = IrisLandmarker(), FaceTracker(lm), []
            for rgb in iter_video_frames(clip):
                face = tracker.update(rgb)
                if face is not None:
                    c0 = time.process_time()
                    iris.refine(rgb, face.landmarks)
                    iris_cpu.append(1000 * (time.process_time() - c0))
            rows.append(Row("iris_ms", float(np.median(iris_cpu)), "ms", "iris model, both eyes, per frame (process CPU "
                            f"time, median over {len(iris_cpu)} frames); the tracker ran it on {tinfo.iris_runs} of "
                            f"{2 * n} eyes (GatedIris); decode + landmarks "
                            f"{1000 / ref_cpu:.2f} ms, whole tracker {1000 / full_cpu:.2f} ms per frame (CPU time)"))
        os.environ.pop("MM_THREADS", None)
        target = 60  # issue 17: >= 60 fps end to end at 480^2 on 2 threads (and the BRIEF: >= 60 with eyes and gaze)
        cpu = f"; from CPU time {full_cpu:.1f} fps (decode + landmarks {ref_cpu:.1f})" if threads == 1 else ""
        rows.append(Row(f"end_to_end_fps_{threads}t", full, "fps",
                        f"target >= {target}; decode + landmarks alone {ref:.1f} fps{cpu}; lp_d18 480x480, {n} frames, "
                        "shared cores"))
    return rows


SYNTH_FRAMES = 120
REAL_FRAMES = 120
def section_gaze(args, log) -> list[Row]:
    from .track_gaze import section_gaze as gaze

    return gaze(args, log)


SECTIONS = {"parity": section_parity, "synthetic": section_synthetic, "real": section_real,
            "hamilton": section_hamilton, "speed": section_speed, "gaze": section_gaze}


def run(args) -> list[Row]:
    only = getattr(args, "only", None)
    names = [s for s in (only.split(",") if only else SECTIONS)]
    rows: list[Row] = []
    for name in names:
        rows += SECTIONS[name](args, lambda m: print(f"[bench track] {m}", file=sys.stderr, flush=True))
    return rows
