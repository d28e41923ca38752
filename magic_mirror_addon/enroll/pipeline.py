"""Enrollment: photos (or a video) of one person -> a folder with the person's head.

    detect -> choose views -> coarse fit (fit.py) -> different-person check -> refinement
    (refine.py) -> 46 expressions by deformation transfer -> photo + albedo textures -> folder

The folder is written atomically (a hidden temporary sibling renamed into place at the end), so a
run that fails or is cancelled leaves nothing behind, and an existing non-empty folder is only
replaced with ``overwrite=True``.

Folder: enrollment.npz (neutral (V,3), expression_deltas (46,V,3), expression_names, identity (K,),
camera_K (N,3,3), camera_R (N,3,3), camera_t (N,3), image_sizes (N,2), sh (N,9,3); extensions:
coarse_neutral (V,3), view_files (N,), view_landmarks (N,468,2) px, eyeball_centers (2,3),
eyeball_radius (2,), iris_rgb (3,) uint8 sRGB), photo_texture.png, albedo_texture.png, report.json, and
views/view_00.png ... (the N used views as fitted, RGB, upright: the caricature texture restyles
and fuses them again without the original files).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..camera import Camera
from ..errors import EnrollmentCancelled, EnrollmentError
from ..face.draw import write_png
from ..mesh.geometry import vertex_normals
from ..texture.color import linear_to_srgb, srgb_to_linear
from ..threads import bounded
from .fit import ViewObservation, camera_yaw_pitch, estimate_albedo_sh, fit_coarse, repose_to_landmarks, \
    reprojection_nme
from .report import REPORT_VERSION, Timer, summary, view_entry, write_report
from .views import View, choose_video_views, load_photo_views, observations, view_masks

# Different-person test: a view's landmarks under another view's identity (its pose refitted) are
# this much worse (NME points) than under its own. Measured on renders: same person 0.4-1.0 (frontal
# vs 30 degree views), a different identity 4+; a view is left out above max(ABS, RATIO x median).
DIFFERENT_PERSON_NME = 1.5
DIFFERENT_PERSON_RATIO = 2.5




@dataclass
class Enrollment:
    path: Path
    neutral: np.ndarray               # (V, 3) float32
    expression_deltas: np.ndarray     # (46, V, 3) float32
    expression_names: list[str]
    identity: np.ndarray              # (K,)
    cameras: list[Camera]
    sh: np.ndarray                    # (N, 9, 3)
    photo_texture_path: Path
    albedo_texture_path: Path
    report: dict
    coarse_neutral: np.ndarray | None = None
    view_landmarks: np.ndarray | None = None   # (N, 468, 2) detected px per used view
    eyeball_centers: np.ndarray | None = None  # (2, 3) subject's right, left
    eyeball_radius: np.ndarray | None = None   # (2,)
    iris_rgb: np.ndarray | None = None         # (3,) uint8 sRGB
    view_paths: list[Path] | None = None  # views/view_KK.png, one per camera (None: an older folder)


VIEWS_DIR = "views"
# what every enrollment.npz holds (load_enrollment refuses a file without them)
ENROLLMENT_KEYS = ("neutral", "expression_deltas", "expression_names", "identity", "camera_K", "camera_R", "camera_t",
                   "image_sizes", "sh")


def view_image_paths(path: Path, n_views: int) -> list[Path] | None:
    """views/view_00.png ... of an enrollment folder, or None when any is missing."""
    paths = [Path(path) / VIEWS_DIR / f"view_{k:02d}.png" for k in range(n_views)]
    return paths if all(p.is_file() for p in paths) else None


def load_enrollment(path: Path | str) -> Enrollment:
    """Read an enrollment folder written by :func:`run_enrollment`."""
    path = Path(path)
    npz = path / "enrollment.npz"
    if not npz.is_file():
        raise EnrollmentError(f"{path} is not an enrollment folder (no enrollment.npz): run `enroll` first")
    from ..checks import ArgumentError, load_npz

    try:
        d = load_npz(npz, ENROLLMENT_KEYS, "an enrollment", "enroll the person again (`enroll PHOTO... -o FOLDER`)")
    except ArgumentError as exc:
        raise EnrollmentError(str(exc)) from exc
    sizes = d["image_sizes"]
    n_v = len(d["neutral"])
    if d["neutral"].ndim != 2 or d["expression_deltas"].shape[1:] != (n_v, 3) or not np.isfinite(d["neutral"]).all() \
            or not np.isfinite(d["expression_deltas"]).all() or len(d["expression_names"]) != len(d["expression_deltas"]):
        raise EnrollmentError(f"{npz} is damaged (neutral {d['neutral'].shape}, expressions "
                              f"{d['expression_deltas'].shape}, or non-finite values): enroll the person again")
    cams = [Camera(d["camera_K"][i], d["camera_R"][i], d["camera_t"][i], int(sizes[i][0]), int(sizes[i][1]))
            for i in range(len(sizes))]
    report_path = path / "report.json"
    try:
        report = json.loads(report_path.read_text()) if report_path.is_file() else {}
    except (OSError, ValueError):  # the report is for reading only: a damaged one does not stop the work
        report = {}
    return Enrollment(path=path, neutral=d["neutral"], expression_deltas=d["expression_deltas"],
                      expression_names=[str(n) for n in d["expression_names"]], identity=d["identity"],
                      cameras=cams, sh=d["sh"], photo_texture_path=path / "photo_texture.png",
                      albedo_texture_path=path / "albedo_texture.png", report=report,
                      coarse_neutral=d.get("coarse_neutral"),
                      **{k: d[k] for k in ("view_landmarks", "eyeball_centers", "eyeball_radius", "iris_rgb")
                         if k in d},
                      view_paths=view_image_paths(path, len(cams)))


def _check_out_dir(out_dir: Path, overwrite: bool) -> None:
    if out_dir.exists():
        if not out_dir.is_dir():
            raise EnrollmentError(f"{out_dir} exists and is not a folder: choose another output folder")
        if any(out_dir.iterdir()) and not overwrite:
            raise EnrollmentError(f"{out_dir} already exists and is not empty: choose another folder or pass overwrite=True (--overwrite)")


def _check_writable(out_dir: Path) -> None:
    """Fail before any work when the folder cannot be made (``checks.writable_output``: its nearest
    existing ancestor must be a folder that takes new files)."""
    from ..checks import ArgumentError, writable_output

    try:
        writable_output("-o", out_dir, folder=True)
    except ArgumentError as exc:
        why = str(exc).split(": cannot write there ", 1)[-1].split(": choose another", 1)[0]
        raise EnrollmentError(f"cannot write the enrollment into {out_dir} {why}: choose another output folder") from None


def _commit(tmp: Path, out_dir: Path, overwrite: bool) -> None:
    """Move the finished temporary folder into place (rename; the old folder only goes at the end)."""
    _check_out_dir(out_dir, overwrite)
    trash = None
    if out_dir.exists():
        trash = out_dir.parent / f".{out_dir.name}.old-{uuid.uuid4().hex[:8]}"
        os.replace(out_dir, trash)
    os.replace(tmp, out_dir)
    if trash is not None:
        shutil.rmtree(trash, ignore_errors=True)


@bounded
def identity_check(head, obs: list[ViewObservation]) -> list[dict]:
    """Different-person test from identity residuals (needs >= 3 views).

    Each view j gets its own identity alpha_j (fit to view j alone). d_jk = NME of view j under
    alpha_k (pose refitted) - NME under alpha_j: how badly view k's face explains view j. A
    view's identity residual is min_k (N <= 4) or median_k (N >= 5) of (d_jk + d_kj) / 2 over the
    other views, so one odd view cannot make the others look odd. Pose-only refits are cheap
    (N (N-1) of them, 6-7 parameters each)."""
    n = len(obs)
    if n < 3:
        return [{"identity_residual_percent": None, "different_person": False} for _ in range(n)]
    singles = [_regroup([o]) for o in obs]
    own = [fit_coarse(head, s, photo_weight=0.0, outer_iterations=2) for s in singles]
    d = np.zeros((n, n))
    for j in range(n):
        for k in range(n):
            if j != k:
                f = fit_coarse(head, singles[j], photo_weight=0.0, outer_iterations=1, fixed_identity=own[k].identity,
                               init=own[j], max_nfev=15)
                d[j, k] = f.nme[0] - own[j].nme[0]
    sym = 0.5 * (d + d.T)
    score = np.array([(np.min if n <= 4 else np.median)(np.delete(sym[j], j)) for j in range(n)])
    thr = max(DIFFERENT_PERSON_NME, DIFFERENT_PERSON_RATIO * float(np.median(score)))
    return [{"identity_residual_percent": round(float(score[j]), 3), "different_person": bool(score[j] > thr),
             "threshold": round(thr, 3)} for j in range(n)]


def _regroup(obs: list[ViewObservation]) -> list[ViewObservation]:
    """Renumber focal groups 0..G-1 for a subset of views."""
    keys = {}
    out = []
    for o in obs:
        g = keys.setdefault(o.focal_group, len(keys))
        out.append(ViewObservation(o.landmarks, o.width, o.height, o.image, g, o.phi0, o.phi_known))
    return out


def albedo_texture(photo, vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray,
                   sh: np.ndarray) -> np.ndarray:
    """Albedo = photo texture / SH shading (eq:rendering divided out), in linear RGB. Per texel the
    shading of each view (its SH at the texel's normal) is blended with the bake's per-view weights."""
    from ..texture.photo import surface_samples, uv_raster
    from ..texture.sh import shade

    size = photo.texture.shape[0]
    r = uv_raster(uv, triangle_uv, size)
    _, normals = surface_samples(r, vertices, triangles)
    m = len(r.texels)
    n_views = len(sh)
    shading = np.zeros((m, 3))
    if photo.per_view_weight is not None:
        w = photo.per_view_weight.reshape(n_views, -1)[:, r.texels].astype(np.float64)
    else:
        w = np.zeros((n_views, m))
    wsum = w.sum(0)
    w[:, wsum < 1e-3] = 1.0 / n_views
    w /= w.sum(0, keepdims=True)
    for k in range(n_views):
        shading += w[k][:, None] * shade(1.0, normals, sh[k])
    lin = srgb_to_linear(photo.texture.reshape(-1, 3)[r.texels].astype(np.float64) / 255.0)
    seen = wsum >= 1e-3
    ref = np.median(shading[seen], axis=0) if seen.any() else np.ones(3)
    # where no view saw the texel (filled colour) the shading is taken as the median one, so the
    # fill and the UV gutters stay continuous with the divided texels: albedo = photo * ref / shading
    alpha = np.clip(photo.coverage.reshape(-1)[r.texels] / 0.25, 0.0, 1.0)[:, None]
    shading = alpha * np.maximum(shading, 0.2 * ref) + (1.0 - alpha) * ref
    alb = np.clip(lin * ref / shading, 0.0, 1.0)
    srgb = linear_to_srgb(alb)
    out = photo.texture.copy().reshape(-1, 3)
    out[r.texels] = np.clip(np.rint(srgb * 255), 0, 255).astype(np.uint8)
    return out.reshape(photo.texture.shape)


@dataclass
class _Run:
    """What every step of one enrollment shares: progress, cancellation, timings, warnings."""
    on_progress: Callable[[float, str], None] | None
    should_cancel: Callable[[], bool] | None
    timer: Timer = field(default_factory=Timer)
    warnings: list[str] = field(default_factory=list)

    def progress(self, frac: float, msg: str) -> None:
        if self.on_progress is not None:
            self.on_progress(float(min(max(frac, 0.0), 1.0)), msg)

    def check(self) -> None:
        if self.should_cancel is not None and self.should_cancel():
            raise EnrollmentCancelled("enrollment cancelled; nothing was written")


def _detect_views(run: _Run, photos: list[Path], video: Path | None, views: int, head, landmarker) -> list[View]:
    """Step 1: every input as a used or rejected View (faces and landmarks found)."""
    run.progress(0.0, "detecting faces")
    all_views: list[View] = []
    with run.timer.step("detect"):
        if photos:
            all_views += load_photo_views(photos, landmarker,
                                          on_step=lambda i, n: run.progress(0.12 * i / n, f"detected {i}/{n} photos"))
    run.check()
    if video is not None:
        run.progress(0.12, f"choosing {views} views from {Path(video).name}")
        with run.timer.step("choose_views"):
            try:
                notes: list[str] = []
                vv = choose_video_views(Path(video), head, landmarker, views, should_cancel=run.should_cancel,
                                        on_step=lambda i: run.progress(0.12 + 0.03 * min(i / 600, 1.0), f"video frame {i}"),
                                        notes=notes)
                run.warnings += notes
            except EnrollmentCancelled:
                raise
            except Exception as e:  # MediaError and decoder failures
                vv = []
                rej = View(source=Path(video).name, path=Path(video))
                rej.reject(f"unreadable video: {e}")
                all_views.append(rej)
            if not vv and not any(v.path == Path(video) for v in all_views):
                rej = View(source=Path(video).name, path=Path(video))
                rej.reject("no face found in the video")
                all_views.append(rej)
            all_views += vv
        run.check()
    for v in all_views:
        run.warnings += [f"{v.source}: {w}" for w in v.warnings]
    if not any(v.used for v in all_views):
        named = "; ".join(f"{v.source}: {v.reason}" for v in all_views)
        raise EnrollmentError(f"no usable face in any input ({named}). Use sharp, well-lit photos of one "
                              "person with a neutral face, the whole face visible")
    return all_views


def _coarse_fit(run: _Run, head, all_views: list[View], photo_weight: float):
    """Step 2: the coarse fit (eq:rendering) on the landmarks, the different-person check (views
    whose face does not fit the others' are left out), then the fit with the photo term.
    Returns (CoarseFit, observations of the used views)."""
    used = [v for v in all_views if v.used]
    run.progress(0.15, f"fitting the head to {len(used)} view(s)")
    with run.timer.step("coarse_fit"):
        obs = observations(all_views)
        lm_fit = fit_coarse(head, obs, photo_weight=0.0, outer_iterations=2)
    run.check()
    if len(used) >= 3:
        run.progress(0.3, "checking that every view shows the same person")
        with run.timer.step("identity_check"):
            id_info = identity_check(head, obs)
        for v, info in zip(used, id_info):
            v.extra.update({k: info[k] for k in ("identity_residual_percent",) if k in info})
            if info.get("different_person") and _same_video_track(v, used):
                # frames followed through one video without a loss or cut are one person: a frame
                # that fits the others poorly is kept, with a warning (motion blur, expression)
                run.warnings.append(f"{v.source}: fits the other frames poorly (identity residual "
                                    f"{info['identity_residual_percent']:.2f} NME points); kept, as the same "
                                    "person was followed through the video")
            elif info.get("different_person"):
                # an expressive view of the same person can score high too, but a smiling stranger
                # scores as high (measured: 1.9 vs 2.5 NME points): both are left out
                expressive = any(w.startswith(("mouth open", "eyes (nearly) closed")) for w in v.warnings)
                why = "a different person" + (", or an expression too strong to fit" if expressive else "")
                v.reject(f"looks like {why} (identity residual {info['identity_residual_percent']:.2f} "
                         f"NME points > {info['threshold']:.2f})")
                v.warnings.append(f"left out: {why}")
                run.warnings.append(f"{v.source}: left out, its face does not fit the other views' face ({why})")
        run.check()
    used = [v for v in all_views if v.used]
    obs = observations(all_views)
    with run.timer.step("coarse_fit"):
        coarse = fit_coarse(head, obs, photo_weight=photo_weight, outer_iterations=4,
                            init=lm_fit if len(used) == len(lm_fit.cameras) else None)
    run.check()
    return coarse, obs


def _same_video_track(view, used) -> bool:
    """Whether another used view is a frame of the same video, followed without a loss or cut."""
    seg = view.extra.get("video_segment")
    return seg is not None and any(u is not view and u.path == view.path and u.extra.get("video_segment") == seg
                                   for u in used)


# The refinement must never fit the landmarks worse than the coarse fit: per view and overall the
# refined reprojection NME may exceed the coarse one by at most this factor, else the coarse fit is kept.
REFINE_TOLERANCE = 1.02


def refinement_accepted(coarse_nme: np.ndarray, refined_nme: np.ndarray,
                        tolerance: float = REFINE_TOLERANCE) -> tuple[bool, list[int]]:
    """(accepted, the views the refinement made worse than ``tolerance`` x their coarse NME)."""
    coarse_nme, refined_nme = np.asarray(coarse_nme, float), np.asarray(refined_nme, float)
    worse = [int(k) for k in np.flatnonzero(refined_nme > tolerance * coarse_nme)]
    overall_worse = float(refined_nme.mean()) > tolerance * float(coarse_nme.mean())
    return not worse and not overall_worse, worse


def guarded_refinement(head, coarse, ref, obs: list[ViewObservation], coarse_nme: np.ndarray):
    """The refined shape the guard allows, each candidate with its folds taken out first
    (refine.unfold). First the refined surface with its vertices laid out
    again by the identity model (refine.relayout), its landmark term at RELAYOUT_LANDMARK_WEIGHTS
    in turn, the first that the guard passes in full. Else the points alone (ref.vertices), then
    with a landmark weight (refine.landmark_deform) for the views the guard refuses,
    LANDMARK_WEIGHT_START times LANDMARK_WEIGHT_STEP each round, LANDMARK_ROUNDS solves at most;
    the last one at the largest share that passes (limit_refinement). Returns (vertices, cameras,
    NME per view, share, landmark weight per view, relayout landmark weight or None)."""
    from . import refine as rf
    from .refine import landmark_deform, relayout, unfold

    def unfolded(v):
        # the folds are taken out before the guard looks (fr_obama + fr_obama2: the guard passed
        # 3.28 / 3.15 % against 3.69 / 3.12, then unfolding 8 triangles gave 4.25 / 4.89 and the
        # refinement fell back to the coarse fit)
        return unfold(v, coarse.vertices, head.triangles)[0]

    if len(ref.point_ids) >= 20:
        posed = repose_to_landmarks(head, ref.vertices, ref.cameras, obs)
        for wl in RELAYOUT_LANDMARK_WEIGHTS:
            cand = unfolded(relayout(head, ref.vertices, coarse.identity, posed, obs, landmark_weight=wl))
            vertices, cameras, refined_nme, scale = limit_refinement(head, coarse.vertices, coarse.cameras, cand,
                                                                     ref.cameras, obs, coarse_nme, (1.0,))
            if refinement_accepted(coarse_nme, refined_nme)[0]:
                return vertices, cameras, refined_nme, scale, np.zeros(len(obs)), wl
    w = np.zeros(len(obs))
    for k in range(rf.LANDMARK_ROUNDS):
        last = k == rf.LANDMARK_ROUNDS - 1
        cand = unfolded(ref.vertices if not w.any() else landmark_deform(head, coarse.vertices, ref.cameras, obs,
                                                                          ref.point_ids, ref.points, landmark_weight=w))
        vertices, cameras, refined_nme, scale = limit_refinement(head, coarse.vertices, coarse.cameras, cand,
                                                                 ref.cameras, obs, coarse_nme,
                                                                 REFINE_SCALES if last else (1.0,))
        ok, worse = refinement_accepted(coarse_nme, refined_nme)
        if ok or last:
            break
        for j in (worse or range(len(obs))):
            w[j] = rf.LANDMARK_WEIGHT_START if w[j] == 0 else rf.LANDMARK_WEIGHT_STEP * w[j]
    return vertices, cameras, refined_nme, scale, w, None


# refine.relayout's landmark weight w_l, tried in turn. On the tuning subjects 3-5 of `bench enroll`
# the ground-truth mesh itself fits the detected landmarks 1.4-2.6x worse than the coarse fit (true
# or re-posed cameras), so the layout the surface alone asks for (w_l = 0) never passed the guard;
# 0.3 passed on subject 4 (1.106 -> 1.052 mm), on 3 and 5 nothing passed (1, 3 neither). Heavier
# weights pull the layout toward the detector's landmarks, which cost surface error (subject 3:
# sliding the refined mesh onto them, 1.74 -> 1.88 mm at 1.5, 2.03 at 10), so they are not tried.
RELAYOUT_LANDMARK_WEIGHTS = (0.3,)


def _refine(run: _Run, head, coarse, obs: list[ViewObservation], refine: bool, sources: list[str]):
    """Step 3: the multi-view refinement (eq:correspondence, eq:bundle, Laplacian deformation),
    applied at the largest share that fits no view's landmarks worse than the coarse fit
    (limit_refinement, REFINE_TOLERANCE), else dropped for the coarse fit; either is said in a
    warning. Returns (neutral, cameras, refinement stats or None)."""
    if len(obs) == 1:
        run.warnings.append("only one view: the depth of the face is guessed from the head model; "
                            "add photos from the side (about 30 degrees left and right) for a faithful shape")
        return coarse.vertices, coarse.cameras, None
    if not refine:
        return coarse.vertices, coarse.cameras, None
    run.progress(0.45, "refining the shape from all views")
    with run.timer.step("refine"):
        from .refine import refine as refine_fn, unfold
        ref = refine_fn(head, coarse.vertices, coarse.cameras, obs, [o.image for o in obs], coarse.phi)
        if ref.stats.get("points", 0) == 0:
            run.warnings.append("the multi-view refinement found no reliable correspondences between the views "
                                "(blurry, textureless or very different photos?): the shape is the coarse fit")
        coarse_nme = reprojection_nme(head, coarse.vertices, coarse.cameras, obs)
        if ref.stats.get("points", 0):
            vertices, cameras, refined_nme, scale, w, wl = guarded_refinement(head, coarse, ref, obs, coarse_nme)
            ref.stats["landmark_weight"] = [round(float(x), 3) for x in w]
            ref.stats["relayout_landmark_weight"] = wl
            vertices, ref.stats["unfolded_triangles"] = unfold(vertices, coarse.vertices, head.triangles)
            refined_nme = reprojection_nme(head, vertices, cameras, obs)
        else:
            vertices, cameras, scale = ref.vertices, ref.cameras, 1.0
            refined_nme = reprojection_nme(head, vertices, cameras, obs)
    run.check()
    stats = dict(ref.stats, coarse_nme_percent=[round(float(x), 3) for x in coarse_nme],
                 refined_nme_percent=[round(float(x), 3) for x in refined_nme], refinement_scale=round(scale, 2))
    accepted, worse = refinement_accepted(coarse_nme, refined_nme)
    stats["fallback"] = not accepted
    if not accepted:
        named = ", ".join(f"{sources[k]} ({refined_nme[k]:.2f} % against {coarse_nme[k]:.2f} %)" for k in worse) \
            or f"overall ({refined_nme.mean():.2f} % against {coarse_nme.mean():.2f} %)"
        run.warnings.append(f"the multi-view refinement fitted the landmarks worse than the coarse fit in {named}: "
                            "the shape is the coarse fit (photos with very different lighting, focus or expression "
                            "confuse the refinement)")
        return coarse.vertices, coarse.cameras, stats
    if scale < 1.0:
        run.warnings.append(f"the multi-view refinement was applied at {100 * scale:.0f} %: in full it would have "
                            "fitted some view's landmarks worse than the coarse fit")
    return vertices, cameras, stats


REFINE_SCALES = tuple(np.round(np.linspace(1.0, 0.1, 10), 2))


def limit_refinement(head, coarse_vertices: np.ndarray, coarse_cameras: list, refined_vertices: np.ndarray,
                     refined_cameras: list, obs: list[ViewObservation], coarse_nme: np.ndarray,
                     scales: tuple = REFINE_SCALES):
    """The largest share beta of the refinement's shape change (coarse + beta (refined - coarse), beta
    in REFINE_SCALES) whose landmark fit is within REFINE_TOLERANCE of the coarse fit in every view.
    Each share is tried with two families of cameras, one focal each: eq:bundle's focal (its own
    poses, or each view re-posed on the landmarks from its bundle or its coarse pose) and the coarse
    fit's (its poses, or re-posed); within a family each view keeps the best-fitting pose. Returns (vertices, cameras, NME per view,
    beta); beta = 1 with the full refinement's figures when no share passes (the caller falls back)."""
    first = None
    for beta in scales:
        v = (coarse_vertices + beta * (refined_vertices - coarse_vertices)).astype(np.float32)
        bundle = [refined_cameras] if beta == 1.0 else []
        bundle += [repose_to_landmarks(head, v, refined_cameras, obs),
                   repose_to_landmarks(head, v, [Camera(r.K, c.R, c.t, c.width, c.height)
                                                 for r, c in zip(refined_cameras, coarse_cameras)], obs)]
        families = [bundle, [coarse_cameras, repose_to_landmarks(head, v, coarse_cameras, obs)]]
        picks = []
        for family in families:
            best_cams, best_nme = None, None
            for cams in family:
                nme = reprojection_nme(head, v, cams, obs)
                if best_nme is None:
                    best_cams, best_nme = list(cams), nme
                else:
                    better = nme < best_nme
                    best_cams = [c if b else o for c, o, b in zip(cams, best_cams, better)]
                    best_nme = np.where(better, nme, best_nme)
            picks.append((best_cams, best_nme))
        if first is None:
            first = (v, *picks[0], float(beta))
        for cams, nme in picks:
            if refinement_accepted(coarse_nme, nme)[0]:
                return v, cams, nme, float(beta)
    return first


LID_SHARES = tuple(np.round(np.linspace(1.0, 0.1, 10), 2))


def _eyes(run: _Run, head, neutral, cameras, obs: list[ViewObservation], fit_lids: bool,
          coarse_nme: np.ndarray | None = None, coarse_vertices: np.ndarray | None = None):
    """Step 3b: the lid contours onto the detected eye contours, eyeballs behind them, the iris
    colour. With ``coarse_nme`` the lid fit is held to the refinement guard too (it moves the
    embedded eye landmarks): applied at the largest share in LID_SHARES whose landmark fit is within
    REFINE_TOLERANCE of the coarse fit in every view, else left out; either is said in a warning.
    Returns (neutral, view landmarks (N,468,2), Eyeballs, eye-opening error, iris RGB)."""
    from ..head.complete import place_eyeballs
    from . import eyes as eyes_mod
    from .refine import folded_triangles

    view_landmarks = np.stack([np.asarray(o.landmarks, np.float32) for o in obs])
    eyeballs = place_eyeballs(head, neutral)
    eye_error = {"before": eyes_mod.eye_opening_error_px(head, neutral, cameras, view_landmarks)["mean"]}
    if fit_lids:
        with run.timer.step("lid_fit"):
            lids = eyes_mod.fit_lids(head, neutral, cameras, view_landmarks, eyeballs.centers)
            # the largest share that folds no triangle (a lid corner turned over) and, with
            # ``coarse_nme``, passes the refinement guard
            share = 0.0
            base = neutral if coarse_vertices is None else coarse_vertices  # no fold against the coarse fit
            for beta in LID_SHARES:
                v = (neutral + beta * (lids - neutral)).astype(np.float32)
                if folded_triangles(v, base, head.triangles) == 0 and (
                        coarse_nme is None or refinement_accepted(coarse_nme, reprojection_nme(head, v, cameras, obs))[0]):
                    share = beta
                    break
            if share < 1.0:
                run.warnings.append(
                    f"the eyelid fit was applied at {100 * share:.0f} %: in full it would have folded an eye "
                    "corner or fitted some view's landmarks worse than the coarse fit" if share > 0 else
                    "the eyelid fit was left out: it would have folded an eye corner or fitted some view's "
                    "landmarks worse than the coarse fit")
            neutral = (neutral + share * (lids - neutral)).astype(np.float32)
            eye_error["lid_fit_share"] = share
        eye_error["after"] = eyes_mod.eye_opening_error_px(head, neutral, cameras, view_landmarks)["mean"]
    iris = eyes_mod.iris_color([o.image for o in obs], view_landmarks)
    if iris is None:
        run.warnings.append("no eye is large enough in any view to read the iris colour: the eyes get a default brown")
        iris = eyes_mod.DEFAULT_IRIS_RGB
    run.check()
    return neutral, view_landmarks, eyeballs, eye_error, iris


NARROW_YAW_DEG = 20.0     # views spanning less head turn than this leave the depth poorly determined
SIDE_YAW_DEG = 12.0       # a view turned more than this shows one side of the face
POOR_FIT_NME = 3.0        # a view whose NME exceeds this and POOR_FIT_RATIO x the others' median ...
POOR_FIT_RATIO = 2.0      # ... is suspected of a strong expression or an occlusion


def view_coverage_warnings(yaws: list[float]) -> list[str]:
    """Warnings on the head turn the views cover (yaw: orbit_camera's convention, positive = the
    camera on the subject's left): every view on one side (and which to add), or too narrow a span."""
    out = []
    yaws = [float(y) for y in yaws]
    if yaws and (all(y > SIDE_YAW_DEG for y in yaws) or all(y < -SIDE_YAW_DEG for y in yaws)):
        side, other = ("left", "right") if yaws[0] > 0 else ("right", "left")
        out.append(f"every photo shows the person's {side} side (yaw {min(yaws):+.0f} to {max(yaws):+.0f} degrees): "
                   f"their {other} side is mirrored from it; add a photo from the front and one from their {other} "
                   "side (about 30 degrees) for a faithful head and texture")
    if len(yaws) >= 2 and max(yaws) - min(yaws) < NARROW_YAW_DEG:
        out.append(f"the views cover only {max(yaws) - min(yaws):.0f} degrees of head turn: the depth of the face is "
                   "poorly determined; add views from about 30 degrees left and right")
    return out


def poor_fit_warnings(nme: np.ndarray, sources: list[str]) -> list[str]:
    """A view whose landmarks the fitted head explains much worse than the others'."""
    nme = np.asarray(nme, float)
    if len(nme) < 2:
        return []
    out = []
    for k, x in enumerate(nme):
        others = float(np.median(np.delete(nme, k)))
        if x > POOR_FIT_NME and x > POOR_FIT_RATIO * others:
            out.append(f"{sources[k]}: the head fits this view poorly (NME {x:.2f} % against {others:.2f} % for the "
                       "others): a strong expression, or something in front of the face (hair, a hand, glasses)? "
                       "Replace it with a neutral, unobstructed photo")
    return out


def _blendshapes(run: _Run, head, neutral) -> np.ndarray:
    """Step 4: the 46 expressions moved onto the person's neutral by deformation transfer."""
    run.progress(0.65, "moving the 46 expressions onto the face")
    with run.timer.step("blendshapes"):
        from .blendshapes import transfer_expressions
        deltas = transfer_expressions(head.vertices, head.expression_deltas, neutral, head.triangles)
    run.check()
    return deltas


def _textures(run: _Run, head, neutral, cameras, obs: list[ViewObservation], view_landmarks, texture_size: int,
              person_masks: bool):
    """Step 5: SH lighting per view, the photo texture and the albedo (eq:rendering divided out).
    Returns (PhotoTexture, albedo RGB, sh (N,9,3))."""
    run.progress(0.8, "baking the photo texture")
    with run.timer.step("texture"):
        from ..texture.photo import bake_photo_texture
        images = [o.image for o in obs]
        normals = vertex_normals(neutral.astype(np.float64), head.triangles)
        _, sh = estimate_albedo_sh(neutral.astype(np.float64), normals, cameras, images, head)
        # the photos' eyes (iris, sclera) belong on the eyeballs: lid texels that land inside a
        # detected eye contour are unseen there and filled from the skin around; only the person
        # goes into the texture (not the wall behind an ear)
        masks = view_masks(images, view_landmarks, person=person_masks)
        photo = bake_photo_texture(neutral, head.triangles, head.uv, head.triangle_uv,
                                   list(zip(images, cameras)), size=texture_size, view_masks=masks)
        # what no view saw: the mirror texel where that one was seen, else the skin tone, blended
        # in the gradient domain
        from ..texture.fill import TextureGeometry, fill_unseen
        photo.texture = fill_unseen(photo.texture, photo.coverage > 0, TextureGeometry.from_head(head, neutral))
        albedo = albedo_texture(photo, neutral, head.triangles, head.uv, head.triangle_uv, sh)
    run.check()
    return photo, albedo, sh


def _write(run: _Run, out_dir: Path, overwrite: bool, arrays: dict, images: list, photo, albedo,
           report: dict) -> dict:
    """Step 6: the folder, written into a hidden temporary sibling and renamed into place."""
    run.progress(0.95, f"writing {out_dir}")
    parent = out_dir.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=parent))
    except OSError as e:
        raise EnrollmentError(f"cannot write the enrollment into {out_dir} ({e}): choose a folder you can write to") from e
    try:
        with run.timer.step("write"):
            np.savez_compressed(tmp / "enrollment.npz", **arrays)
            (tmp / VIEWS_DIR).mkdir()
            for k, image in enumerate(images):
                write_png(tmp / VIEWS_DIR / f"view_{k:02d}.png", image)
            write_png(tmp / "photo_texture.png", photo.texture)
            write_png(tmp / "albedo_texture.png", albedo)
        timings = dict(run.timer.steps)
        timings["total"] = run.timer.total()
        report = dict(report, warnings=run.warnings, timings_s=timings)
        write_report(tmp / "report.json", report)
        run.check()
        _commit(tmp, out_dir, overwrite)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise EnrollmentError(f"writing {out_dir} failed ({e}); nothing was written: free some disk space or choose "
                              "another folder") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return report


@bounded
def run_enrollment(photos: list[Path], out_dir: Path, video: Path | None = None, views: int = 5,
                   on_progress: Callable[[float, str], None] | None = None,
                   should_cancel: Callable[[], bool] | None = None, *, overwrite: bool = False,
                   refine: bool = True, texture_size: int = 1024, head=None, landmarker=None,
                   photo_weight: float = 2.0, person_masks: bool = True, fit_lids: bool = True) -> Enrollment:
    """Enroll one person from N >= 1 photos and/or one video (``views`` frames picked from it).

    The steps: _detect_views, _coarse_fit, _refine, _eyes, _blendshapes, _textures, _write.
    ``fit_lids``: fit the eye holes to the detected eye contours (enroll/eyes.py).
    Raises EnrollmentError (message says what to do) when no usable view remains or out_dir is in
    the way; EnrollmentCancelled when ``should_cancel()`` turns True (checked between steps)."""
    out_dir = Path(out_dir)
    photos = [Path(p) for p in (photos or [])]
    if not photos and video is None:
        raise EnrollmentError("nothing to enroll: give one or more photos of the person, or a video")
    _check_out_dir(out_dir, overwrite)
    _check_writable(out_dir)
    run = _Run(on_progress, should_cancel)
    if head is None:
        from ..head import load_head
        head = load_head()
    if landmarker is None:
        from ..face import FaceLandmarker
        landmarker = FaceLandmarker()

    all_views = _detect_views(run, photos, video, views, head, landmarker)
    coarse, obs = _coarse_fit(run, head, all_views, photo_weight)
    used = [v for v in all_views if v.used]
    neutral, cameras, refine_stats = _refine(run, head, coarse, obs, refine, [v.source for v in used])
    # with several views the lid fit is held to the refinement guard (coarse fit + 2 %); one view has
    # no refinement to guard and its lids only from the lid fit (held at 40 % on the demo's astronaut,
    # its eyes came out half shut: eye-dark share 0.25 -> 0.23 in the previews), so it gets it in full
    guard = reprojection_nme(head, coarse.vertices, coarse.cameras, obs) if len(obs) > 1 else None
    neutral, view_landmarks, eyeballs, eye_error, iris = _eyes(run, head, neutral, cameras, obs, fit_lids, guard,
                                                               coarse.vertices)
    nme = reprojection_nme(head, neutral, cameras, obs)
    run.warnings += view_coverage_warnings([camera_yaw_pitch(c)[0] for c in cameras])
    run.warnings += poor_fit_warnings(nme, [v.source for v in used])
    if video is not None:  # frames picked from the video and left out later (fewer picked: choose_video_views says why)
        picked = [v for v in all_views if v.path == Path(video) and v.frame is not None]
        kept = sum(v.used for v in picked)
        if kept < len(picked):
            run.warnings.append(f"{Path(video).name}: {kept} of the {views} views asked for were used "
                                f"({len(picked) - kept} picked frame(s) left out: see the views' reasons)")
    deltas = _blendshapes(run, head, neutral)
    photo, albedo, sh = _textures(run, head, neutral, cameras, obs, view_landmarks, texture_size, person_masks)

    entries, k = [], 0
    for v in all_views:
        if v.used:
            entries.append(view_entry(v, nme[k], coarse.nme[k], cameras[k]))
            k += 1
        else:
            entries.append(view_entry(v))
    arrays = dict(
        neutral=np.asarray(neutral, np.float32),
        expression_deltas=np.asarray(deltas, np.float32),
        expression_names=np.array(head.expression_names),
        identity=np.asarray(coarse.identity, np.float32),
        camera_K=np.stack([c.K for c in cameras]), camera_R=np.stack([c.R for c in cameras]),
        camera_t=np.stack([c.t for c in cameras]),
        image_sizes=np.array([[c.width, c.height] for c in cameras], np.int32),
        sh=np.asarray(sh, np.float32),
        coarse_neutral=np.asarray(coarse.vertices, np.float32),
        view_files=np.array([v.source for v in used]),
        view_landmarks=view_landmarks,
        eyeball_centers=np.asarray(eyeballs.centers, np.float32),
        eyeball_radius=np.asarray(eyeballs.radius, np.float32),
        iris_rgb=np.asarray(iris, np.uint8),
    )
    report = {
        "version": REPORT_VERSION,
        "views": entries,
        "views_used": len(used),
        "refined": refine_stats is not None and not refine_stats.get("fallback", False),
        "refinement_fallback": bool(refine_stats and refine_stats.get("fallback")),
        "refinement": refine_stats,
        "coarse_reprojection_nme_percent": round(float(np.mean(coarse.nme)), 3),
        "reprojection_nme_percent": round(float(np.mean(nme)), 3),
        "focal_px": [round(float(c.K[0, 0]), 2) for c in cameras],
        "eye_opening_error_px": {k: round(float(x), 2) for k, x in eye_error.items()},
        "iris_rgb": [int(x) for x in iris],
    }
    report = _write(run, out_dir, overwrite, arrays, [o.image for o in obs], photo, albedo, report)
    run.progress(1.0, "done")
    return Enrollment(path=out_dir, neutral=arrays["neutral"], expression_deltas=arrays["expression_deltas"],
                      expression_names=list(head.expression_names), identity=np.asarray(coarse.identity),
                      cameras=cameras, sh=np.asarray(sh), photo_texture_path=out_dir / "photo_texture.png",
                      albedo_texture_path=out_dir / "albedo_texture.png", report=report,
                      coarse_neutral=arrays["coarse_neutral"], view_landmarks=view_landmarks,
                      eyeball_centers=arrays["eyeball_centers"], eyeball_radius=arrays["eyeball_radius"],
                      iris_rgb=arrays["iris_rgb"], view_paths=view_image_paths(out_dir, len(cameras)))


__all__ = ["Enrollment", "EnrollmentError", "EnrollmentCancelled", "run_enrollment", "load_enrollment", "summary"]
