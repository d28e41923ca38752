"""Footage -> per-frame pose + weights, streamed: ``track_video(...)`` yields one FrameResult per frame.

Hard footage: a frame without a face keeps the last pose and weights and is not valid (the take
interpolates it once the face is back); a scene cut or a loss restarts the pose from scratch; with
several people the face with the lowest identity residual (the reprojection NME left after solving
pose and weights with the enrolled person's model) is followed, and a face whose residual stays
averaged over its track above OTHER_PERSON_NME is another person (not valid); occlusions are outliers of the robust loss
(flagged), and so are frames whose mouth, eyes or nose do not look like the subject's texture
(occlusion.py); a video that stops early keeps what was read and the error says where it stopped.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from ..camera import intrinsics
from ..face import FaceLandmarker, FaceTracker, iter_video_frames
from ..face.media import video_info
from ..face.media import MediaError
from ..threads import bounded, bounded_blas
from .errors import TrackCancelled, TrackError
from .model import TrackModel
from .solve import FLAG_NME, OCCLUDED_FRACTION, Params, Solver

# Mean residual NME over the frames of one track (since its last cut, loss or switch) above which
# the followed face is not the enrolled person. On the Hamilton clip with the performer enrolled
# from his close-up: his frames 2.9 % median, 3.7 % at most (head turns, hand and microphone),
# the audience after the cut 5.3 % mean (single frames down to 2.6 %, hence the mean over a track).
OTHER_PERSON_NME = 0.042
FOCAL_FRAMES = 12  # frames whose landmarks estimate the focal length when the enrollment has none
FOCAL_RANGE = (0.5, 4.0)  # focal length in units of the image's larger side


@dataclass
class FrameResult:
    index: int  # frame number in the video
    time: float  # seconds
    valid: bool
    flagged: bool
    rotation: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,)
    weights: np.ndarray  # (46,)
    residual: float  # landmark reprojection NME, nan when no face
    landmarks: np.ndarray  # (468, 2) detected px, nan when no face
    event: str = ""  # "no face", "cut", "other person", "occluded", "residual"
    solve_ms: float = 0.0
    gaze: np.ndarray = field(default_factory=lambda: np.zeros((2, 2), np.float32))  # (2, 2) rad, track/eyes.py


@dataclass
class TrackInfo:
    """Filled in while tracking: the camera and what happened (for the report)."""

    K: np.ndarray | None = None
    intrinsics_source: str = ""  # "enrollment", "estimated", "given"
    image_size: tuple[int, int] = (0, 0)
    fps: float = 0.0
    frames_expected: int = 0
    frames_read: int = 0
    cuts: int = 0
    stopped_early: str = ""
    solve_ms: list[float] = field(default_factory=list)
    iris_runs: int = 0  # eyes the iris model ran on (GatedIris: when the mesh's lids moved)
    gaze_note: str = ""  # why no gaze was read, when it was not
    brow_ms: list[float] = field(default_factory=list)  # the brows from the image (track/brows.py), per frame
    pucker_ms: list[float] = field(default_factory=list)  # the pucker from the image (track/mouth.py), per frame


def enrollment_intrinsics(model: TrackModel, width: int, height: int) -> np.ndarray | None:
    """The enrollment camera's K when it has the footage's image size (same camera), else None."""
    for cam in model.cameras:
        if (int(cam.width), int(cam.height)) == (int(width), int(height)):
            return np.asarray(cam.K, np.float64)
    return None


@bounded
def estimate_intrinsics(model: TrackModel, landmark_sets: list[np.ndarray], width: int, height: int,
                        params: Params | None = None) -> np.ndarray:
    """K with the focal length that explains the first frames' landmarks best (golden-section search
    over the full per-frame solve's residual; principal point at the image centre)."""
    size = float(max(width, height))

    def cost(f: float) -> float:
        K = intrinsics(f * size, width, height)
        solver = Solver(model, K, params)
        res = []
        for u in landmark_sets:
            solver.reset()
            res.append(solver.solve(u).residual)
        return float(np.mean(res))

    lo, hi = np.log(FOCAL_RANGE[0]), np.log(FOCAL_RANGE[1])
    g = (np.sqrt(5) - 1) / 2
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    c1, c2 = cost(np.exp(x1)), cost(np.exp(x2))
    for _ in range(14):
        if c1 < c2:
            hi, x2, c2 = x2, x1, c1
            x1 = hi - g * (hi - lo)
            c1 = cost(np.exp(x1))
        else:
            lo, x1, c1 = x1, x2, c2
            x2 = lo + g * (hi - lo)
            c2 = cost(np.exp(x2))
    return intrinsics(float(np.exp((lo + hi) / 2)) * size, width, height)


def _nan_result(index: int, t: float, last, n: int, event: str) -> FrameResult:
    R = last.rotation if last is not None else np.eye(3)
    tr = last.translation if last is not None else np.zeros(3)
    w = last.weights if last is not None else np.zeros(n)
    g = last.gaze if last is not None else np.zeros((2, 2), np.float32)
    return FrameResult(index, t, False, True, R, tr, w, float("nan"), np.full((468, 2), np.nan, np.float32), event,
                       gaze=g)


# the eyeball centres moved by where the image shows the brows' surroundings beyond the pose
# (BrowReader.eye_offsets: the pose follows the lids when they follow a vertical gaze)
GAZE_OFFSETS = True
# the blinks also read from the image of the upper lids (track/lids.py), averaged with the lid refit's
# where that shows some closing: on held-out synthetic clips blink corr 0.63-0.89 -> 0.75-0.94, on real
# footage (each clip on its own enrollment) lp_d18 2 blinks and lp_d0 1, as by eye (docs/method.md section 5)
BLINKS_FROM_IMAGE = True
FLOW_GUARD = 1.3  # a flow solution whose landmark residual is this much worse than without is dropped
# mouthPucker read from the image of the lips (track/mouth.py; the landmarks do not show it): off: on the
# held-out clips it read the puckers (corr 0.88-0.95, still face mean 0.018), but on bench track's subject
# it read false puckers (corr 0.15, its MAE 0.105 against all-zero 0.050; docs/method.md section 5)
PUCKER_FROM_IMAGE = False


def _solve_with_flow(solver: Solver, flow_term, u: np.ndarray, rgb: np.ndarray, K: np.ndarray):
    """E_flow: the landmarks alone first (a trial), the texture rendered at that pose and weights,
    its flow into the frame as extra targets, then the full solve from the trial. Rendering at the
    trial rather than at the previous frame keeps the flow small under fast head turns; a flow
    solution that explains the landmarks clearly worse than the trial is not used."""
    trial = solver.solve(u, commit=False)
    targets = flow_term.targets(rgb, trial, K)
    if targets is None:
        solver.commit(trial)
        return trial
    sol = solver.solve(u, targets, init=trial, commit=False)
    if sol.residual > FLOW_GUARD * trial.residual + 0.002:
        sol = trial
    solver.commit(sol)
    return sol


def track_frames(frames: Iterable[np.ndarray], model: TrackModel, fps: float, *, K: np.ndarray | None = None,
                 landmarker: FaceLandmarker | None = None, params: Params | None = None, first_index: int = 0,
                 info: TrackInfo | None = None, flow: bool = False, should_cancel: Callable[[], bool] | None = None,
                 focal: float | None = None, occlusion_check: bool = True, eyes: bool = True,
                 brows: bool = True, brows_from_footage: bool = False) -> Iterator[FrameResult]:
    """Track RGB frames in order (a causal stream: each result depends on past frames only, except
    that when K must be estimated the first FOCAL_FRAMES frames are held back until it is).
    ``eyes``: the lids from the iris model (face/iris.py; the mesh model barely closes them), run
    when the mesh's lids move (GatedIris), and the gaze from its iris centres (track/eyes.py; the
    iris model then also runs on each eye every other frame, the eyes taking turns).
    ``brows``: the six brow units read from the frame against the subject's texture (track/brows.py;
    the landmarks barely see them), when the model has a texture; the solver's own past is left as
    it solved it. ``brows_from_footage``: for a model without a texture, the brows' reference is the
    first frame with a face (BrowReader.from_frame; it should hold the brows at rest)."""
    info = info if info is not None else TrackInfo()
    info.fps = fps
    lm = landmarker or FaceLandmarker(threads=1)
    params = params or Params()
    n = len(model.expression_names)
    state = {"solver": None, "probe": None}

    def identity_residual(face) -> float:
        probe = Solver(model, info.K, params)
        return probe.solve(face.landmarks[:, :2]).residual

    def choose(faces, last):
        if info.K is None:  # no camera yet (estimating it): the largest face
            return faces[0]
        return min(faces, key=identity_residual)

    tracker = FaceTracker(lm, choose=choose)
    iris = gaze = None
    if eyes:
        from ..face.iris import GatedIris
        from .eyes import GAZE_EVERY, GazeTracker, gaze_measurable

        if gaze_measurable(model):
            iris, gaze = GatedIris(gaze_every=GAZE_EVERY), GazeTracker(model)
        else:  # the lids still come from the iris model; the eyes look ahead (gaze_measurable)
            iris = GatedIris()
            info.gaze_note = "no gaze: a one-photo enrollment places the eyeballs too roughly (enroll more views)"
    appearance = None
    if model.texture is not None and occlusion_check:
        from .occlusion import AppearanceCheck

        appearance = AppearanceCheck(model, model.texture)
    brow_reader = blink_reader = pucker_reader = None
    if brows and model.texture is not None:
        from .brows import BrowReader, enrollment_views

        views = enrollment_views(model)
        brow_reader = BrowReader(model, model.texture, views)
        if eyes and BLINKS_FROM_IMAGE:
            from .lids import BlinkReader

            blink_reader = BlinkReader(model, model.texture, views)
        if PUCKER_FROM_IMAGE:
            from .mouth import PuckerReader

            pucker_reader = PuckerReader(model, model.texture, views)
    image_readers = [r for r in (brow_reader, blink_reader, pucker_reader) if r is not None]  # reset at a cut
    flow_term = None
    if flow:
        if model.texture is None:
            raise TrackError(f"{model.source}: the optical flow term needs the subject's texture: track an "
                             "enrolled head (its albedo_texture.png), or leave the flow term off")
        from .flow import FlowTerm

        flow_term = FlowTerm(model, model.texture)
    pending: list[tuple] = []
    last: FrameResult | None = None

    segment: list[float] = []  # residuals of the current track (one face since a cut, loss or switch)

    def solve(index, t, rgb, face_lm, cut, new_track=False, irises=None) -> FrameResult:
        # the small solves: BLAS on one thread whatever MM_THREADS says (46 x 46 and 936 x 46 products
        # lose from a second thread: measured 2.8 vs 16 frames/s with 2 BLAS threads on busy cores);
        # the landmark model keeps its own OpenCV threads
        with bounded_blas(1):
            return _solve(index, t, rgb, face_lm, cut, new_track, irises)

    def _solve(index, t, rgb, face_lm, cut, new_track=False, irises=None) -> FrameResult:
        nonlocal last, brow_reader
        solver = state["solver"]
        if face_lm is None:
            solver.reset()
            segment.clear()
            for reader in image_readers:
                reader.reset()
            res = _nan_result(index, t, last, n, "no face")
            return res
        if cut or new_track:
            solver.reset()
            segment.clear()
            for reader in image_readers:
                reader.reset()
        t0 = _time.perf_counter()
        if flow_term is not None and solver.prev is not None and rgb is not None:
            sol = _solve_with_flow(solver, flow_term, face_lm, rgb, info.K)
        else:
            sol = solver.solve(face_lm)
        ms = 1000.0 * (_time.perf_counter() - t0)
        info.solve_ms.append(ms)
        event = "cut" if cut else ""
        valid = True
        segment.append(sol.residual)
        if float(np.mean(segment)) > OTHER_PERSON_NME:
            valid, event = False, "other person"
        hidden = appearance.occluded(rgb, sol, info.K) if appearance is not None and rgb is not None else []
        flagged = not valid or sol.occluded > OCCLUDED_FRACTION or sol.residual > FLAG_NME or bool(hidden)
        if valid and flagged:
            if hidden:
                event = "occluded " + "+".join(hidden)
            else:
                event = "occluded" if sol.occluded > OCCLUDED_FRACTION else "residual"
        w, offsets = sol.w, None
        if brow_reader is None and brows and brows_from_footage and rgb is not None and valid:
            from .brows import BrowReader

            brow_reader = BrowReader.from_frame(model, rgb, sol.R, sol.t, info.K)
        if brow_reader is not None and rgb is not None:
            t1 = _time.perf_counter()
            w = brow_reader.read(rgb, sol.R, sol.t, info.K, sol.w)
            if blink_reader is not None:
                w = blink_reader.read(rgb, sol.R, sol.t, info.K, w, brow_reader.shift)
            t2 = _time.perf_counter()
            info.brow_ms.append(1000.0 * (t2 - t1))
            if pucker_reader is not None:
                w = pucker_reader.read(rgb, sol.R, sol.t, info.K, w, brow_reader.shift)
                info.pucker_ms.append(1000.0 * (_time.perf_counter() - t2))
            offsets = brow_reader.eye_offsets() if GAZE_OFFSETS else None
        g = (gaze(irises[0], sol, info.K, irises[1], offsets, irises[2]) if gaze is not None and irises is not None
             else np.zeros((2, 2)))
        res = FrameResult(index, t, valid, flagged, sol.R, sol.t, w.astype(np.float32), sol.residual,
                          face_lm.astype(np.float32), event, ms, g.astype(np.float32))
        if not valid:
            res = FrameResult(index, t, False, True, last.rotation if last else sol.R,
                              last.translation if last else sol.t, last.weights if last else np.zeros(n, np.float32),
                              sol.residual, face_lm.astype(np.float32), event, ms,
                              last.gaze if last else np.zeros((2, 2), np.float32))
        else:
            last = res
        return res

    for k, rgb in enumerate(frames):
        if should_cancel is not None and should_cancel():
            raise TrackCancelled(f"cancelled after {info.frames_read} frames")
        index = first_index + k
        t = index / fps if fps > 0 else float(k)
        if info.image_size == (0, 0):
            info.image_size = (int(rgb.shape[1]), int(rgb.shape[0]))
            if K is None and focal:
                K = intrinsics(float(focal), *info.image_size)
            if K is not None:
                info.K, info.intrinsics_source = np.asarray(K, np.float64), "given"
            else:
                Ke = enrollment_intrinsics(model, *info.image_size)
                if Ke is not None:
                    info.K, info.intrinsics_source = Ke, "enrollment"
        cuts_before, switches_before = tracker.stats.scene_cuts, tracker.stats.switches
        face = tracker.update(rgb)
        info.frames_read += 1
        cut = tracker.stats.scene_cuts > cuts_before
        switched = tracker.stats.switches > switches_before
        info.cuts += int(cut)
        face_lm = None
        if iris is not None and (face is None or cut or switched):
            iris.reset()
        if face is not None:
            face_lm = (iris.refine(rgb, face.landmarks) if iris is not None else face.landmarks)[:, :2].astype(np.float64)
            info.iris_runs = iris.runs if iris is not None else 0
        keep = flow_term is not None or appearance is not None or brow_reader is not None or (
            brows and brows_from_footage)
        # this frame's iris centres, lid openness and iris darkness (GatedIris moves on while frames wait for K)
        irises = (iris.iris_centers.copy(), iris.openness(), iris.darkness.copy()) if iris is not None and face is not None else None
        pending.append((index, t, rgb if keep else None, face_lm, cut, switched, irises))
        if info.K is None:
            seen = [p[3] for p in pending if p[3] is not None]
            if len(seen) < FOCAL_FRAMES:
                continue
            info.K = estimate_intrinsics(model, seen[:: max(1, len(seen) // 8)], *info.image_size, params)
            info.intrinsics_source = "estimated"
        if state["solver"] is None:
            state["solver"] = Solver(model, info.K, params)
        for item in pending:  # the frames held back while K was estimated, then this one
            yield solve(*item)
        pending.clear()
    if pending:  # a short video: estimate from what there is
        seen = [p[3] for p in pending if p[3] is not None]
        if info.K is None:
            if seen:
                info.K = estimate_intrinsics(model, seen, *info.image_size, params)
                info.intrinsics_source = "estimated"
            else:
                w, h = info.image_size
                info.K, info.intrinsics_source = intrinsics(1.2 * max(w, h), w, h), "default (no face seen)"
        state["solver"] = Solver(model, info.K, params)
        for item in pending:
            yield solve(*item)


def track_video(path: Path | str, model: TrackModel, *, start: float | None = None, end: float | None = None,
                K: np.ndarray | None = None, landmarker: FaceLandmarker | None = None, params: Params | None = None,
                info: TrackInfo | None = None, flow: bool = False, focal: float | None = None,
                should_cancel: Callable[[], bool] | None = None, eyes: bool = True,
                brows: bool = True, brows_from_footage: bool = False) -> Iterator[FrameResult]:
    """Stream a video file's frames (from ``start`` to ``end`` seconds) through :func:`track_frames`.

    A video that stops before its reported length raises TrackError after the frames it read were
    yielded (the caller keeps them); an unreadable file raises before anything is yielded."""
    path = Path(path)
    info = info if info is not None else TrackInfo()
    try:
        fps, count = video_info(path)
        frames = iter_video_frames(path)
        first = next(frames)
    except MediaError as e:
        raise TrackError(str(e)) from e
    fps = fps if fps > 0 else 30.0
    i0 = max(0, int(round((start or 0.0) * fps)))
    i1 = int(round(end * fps)) if end is not None else None
    info.frames_expected = (min(count, i1) if i1 else count) - i0 if count else 0

    def selected():
        index = 0
        for rgb in _chain(first, frames):
            if i1 is not None and index >= i1:
                return
            if index >= i0:
                yield rgb
            index += 1

    yield from track_frames(selected(), model, fps, K=K, landmarker=landmarker, params=params, first_index=i0,
                            info=info, flow=flow, should_cancel=should_cancel, focal=focal, eyes=eyes,
                            brows=brows, brows_from_footage=brows_from_footage)
    if info.frames_expected and info.frames_read < info.frames_expected - 1:
        info.stopped_early = (f"{path}: the video stopped at frame {i0 + info.frames_read} of {i0 + info.frames_expected} "
                              "(truncated or damaged); the frames before it were kept")
        raise TrackError(info.stopped_early)


def _chain(first, rest):
    yield first
    yield from rest


def resolve_frames(results: list[FrameResult], model: TrackModel, K: np.ndarray,
                   params: Params | None = None) -> list[FrameResult]:
    """The same frames solved again with another model from their detected landmarks (no detector
    run): retargeting re-reads the footage with the performer's own fitted shape. The solver
    restarts where the original track did (no face, a cut)."""
    solver = Solver(model, K, params)
    out, last = [], None
    from .brows import brow_units

    brows = [k for ks in brow_units(list(model.expression_names)).values() for k in ks]
    with bounded_blas(1):
        for r in results:
            if not np.isfinite(r.landmarks).all():
                solver.reset()
                out.append(_nan_result(r.index, r.time, last, len(model.expression_names), r.event or "no face"))
                continue
            if r.event == "cut":
                solver.reset()
            sol = solver.solve(r.landmarks.astype(np.float64))
            w = sol.w.astype(np.float32)
            w[brows] = r.weights[brows]  # read from the image (track/brows.py), not the landmarks: as first read
            res = FrameResult(r.index, r.time, True, sol.residual > FLAG_NME or sol.occluded > OCCLUDED_FRACTION,
                              sol.R, sol.t, w, sol.residual, r.landmarks, r.event, r.solve_ms,
                              r.gaze)  # the gaze as first read (head axes: the performer's eyes turn S's)
            out.append(res)
            last = res
    return out
