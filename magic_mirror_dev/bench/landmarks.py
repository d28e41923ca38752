"""``bench landmarks``: ms per frame of the face front-end at 640 x 480.

Frames: a synthetic clip of the public-domain astronaut swaying and zooming in a 640 x 480 frame
(``face.samples``), so the figures need no external media. Static mode = detector + one landmark
pass per frame; tracking mode = ``FaceTracker.update`` (landmark pass in the previous frame's
ROI, with its periodic re-detections included). Each figure is the median over all frames of the
clip (best of 3 passes: the 2 cores are shared), with 1 and with 2 OpenCV threads.

References printed beside ours, measured in the same run: the targets, and where the side venv
``.side-venv-mediapipe/`` exists, MediaPipe's own ``solutions.face_mesh`` on the same frames
(its own default threading, run in a subprocess of that venv) and the landmark agreement with it.
If ``../shared/media/lp_d0.mp4`` (development footage, never committed) is present, the same is
timed on it, and the output says that shared media was read.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from magic_mirror_addon.face import FaceLandmarker, FaceTracker, iter_video_frames, samples
from .. import oracle
from magic_mirror_addon.face.mediapipe_graph import roi_from_landmarks
from magic_mirror_addon.face.metrics import nme
from magic_mirror_addon.paths import ROOT_DIR
from . import Row

DEFAULT_FRAMES = 100
MIN_FRAMES = 50
TARGET_STATIC_MS, TARGET_TRACKING_MS = 6.0, 3.5
SHARED_CLIP = ROOT_DIR.parent / "shared" / "media" / "lp_d0.mp4"


PASSES = 3  # the machine is shared: the best of a few passes is the least disturbed one


def best_median(passes: list[list[float]]) -> float:
    """The lowest per-pass median: other processes on the 2 shared cores only ever add time."""
    return min(statistics.median(p) for p in passes)


def time_per_frame(
    frames: list[np.ndarray], step: Callable[[np.ndarray], object], reset: Callable[[], object] | None = None
) -> float:
    """Wall-clock ms of ``step(frame)``: median over the frames, best of PASSES passes, each pass
    after a few warm-up calls (and ``reset()``, so that a tracker starts each pass afresh)."""
    passes = []
    for _ in range(PASSES):
        for rgb in frames[:3]:
            step(rgb)
        if reset is not None:
            reset()
        times = []
        for rgb in frames:
            t0 = time.perf_counter()
            step(rgb)
            times.append((time.perf_counter() - t0) * 1000.0)
        passes.append(times)
    return best_median(passes)


def time_modes(frames: list[np.ndarray], threads: int) -> dict[str, float]:
    """Static, tracking, detector-only and landmark-pass-only medians with ``threads`` threads."""
    landmarker = FaceLandmarker(threads=threads)
    tracker = FaceTracker(landmarker)
    static = time_per_frame(frames, landmarker.detect)
    tracking = time_per_frame(frames, tracker.update, reset=tracker.reset)
    detector = time_per_frame(frames, landmarker.detections)
    landmark_pass = float("nan")
    faces = landmarker.detect(frames[0])
    if faces:
        roi = roi_from_landmarks(faces[0].landmarks)
        landmark_pass = time_per_frame(frames, lambda rgb: landmarker.landmarks_in(rgb, roi))
    return {"static": static, "tracking": tracking, "detector": detector, "landmark_pass": landmark_pass}



def mediapipe_reference(frames: list[np.ndarray]) -> dict[str, float] | None:
    """MediaPipe's own speed (static and video mode) and our static-mode agreement with it."""
    if not oracle.available():
        return None
    static = oracle.run_face_mesh(frames, static=True, max_faces=1, timing_passes=PASSES)
    video = oracle.run_face_mesh(frames, static=False, max_faces=1, timing_passes=PASSES)
    landmarker = FaceLandmarker()
    errors = []
    for rgb, reference in zip(frames, static["frames"]):
        ours = landmarker.detect(rgb)
        if ours and reference:
            errors.append(nme(ours[0].landmarks, np.array(reference[0])))
    return {
        "static": best_median(static["ms_passes"]),
        "video": best_median(video["ms_passes"]),
        "nme_mean": float(np.mean(errors)) if errors else float("nan"),
        "nme_max": float(np.max(errors)) if errors else float("nan"),
        "compared": len(errors),
    }


def shared_clip_rows(path: Path, frames_wanted: int) -> list[Row]:
    """Static and tracking ms on real development footage (1 thread), when it is present."""
    frames = []
    for rgb in iter_video_frames(path):
        frames.append(rgb)
        if len(frames) >= frames_wanted:
            break
    h, w = frames[0].shape[:2]
    print(
        f"[bench] read shared media {path} ({len(frames)} frames, {w}x{h}; development footage, not in the repo)",
        file=sys.stderr,
    )
    times = time_modes(frames, threads=1)
    source = f"shared media {path.name}, {w}x{h}, {len(frames)} frames"
    rows = [
        Row("lp_d0_static_ms_1t", times["static"], "ms", source),
        Row("lp_d0_tracking_ms_1t", times["tracking"], "ms", source),
    ]
    if oracle.available():
        video = oracle.run_face_mesh(frames, static=False, max_faces=1, timing_passes=PASSES)
        rows.append(Row("lp_d0_mediapipe_video_ms", best_median(video["ms_passes"]), "ms", f"mediapipe, {source}"))
    return rows


def run(args: argparse.Namespace) -> list[Row]:
    count = max(int(getattr(args, "frames", None) or DEFAULT_FRAMES), MIN_FRAMES)
    frames = list(samples.synthetic_clip(samples.astronaut(), count))
    print(f"[bench] {count} frames 640x480 (synthetic astronaut clip), OpenCV {cv2.__version__}", file=sys.stderr)
    one, two = time_modes(frames, threads=1), time_modes(frames, threads=2)
    cv2.setNumThreads(-1)  # back to OpenCV's default for whatever runs next in this process
    mp = mediapipe_reference(frames)
    mp_static = f"; mediapipe {mp['static']:.2f} ms (same frames)" if mp else "; mediapipe: no side venv"
    mp_video = f"; mediapipe video mode {mp['video']:.2f} ms" if mp else ""
    rows = [
        Row("static_ms_1t", one["static"], "ms", f"target <= {TARGET_STATIC_MS:g} ms{mp_static}"),
        Row("tracking_ms_1t", one["tracking"], "ms", f"target <= {TARGET_TRACKING_MS:g} ms{mp_video}"),
        Row("static_ms_2t", two["static"], "ms", "2 OpenCV threads"),
        Row("tracking_ms_2t", two["tracking"], "ms", "2 OpenCV threads"),
        Row("detector_ms_1t", one["detector"], "ms", "face_detection_short_range alone"),
        Row("landmark_pass_ms_1t", one["landmark_pass"], "ms", "one face_landmark pass alone"),
        Row("target_static_ms_1t", TARGET_STATIC_MS, "ms", "target"),
        Row("target_tracking_ms_1t", TARGET_TRACKING_MS, "ms", "target"),
        Row("frames", count, "", "640x480 synthetic astronaut clip"),
    ]
    if mp:
        rows += [
            Row("mediapipe_static_ms", mp["static"], "ms", "mediapipe 0.10.14 solutions.face_mesh, same frames"),
            Row("mediapipe_video_ms", mp["video"], "ms", "mediapipe video mode, same frames"),
            Row("static_nme_vs_mediapipe_mean_pct", mp["nme_mean"] * 100, "%", f"over {mp['compared']} frames"),
            Row("static_nme_vs_mediapipe_max_pct", mp["nme_max"] * 100, "%", "test tolerance 0.05 %"),
        ]
    if SHARED_CLIP.is_file():
        rows += shared_clip_rows(SHARED_CLIP, count)
    return rows
