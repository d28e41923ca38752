"""``bench track``: the tracker and the tracking energy, on real footage and on synthetic truth.

Sections (``--only a,b``; default all):

``parity``   landmarks on video vs MediaPipe's own video mode (``.side-venv-mediapipe``), every frame of
             ``../shared/media/lp_*.mp4`` (development footage, read only): our tracker with its
             periodic safety check, and without any periodic detection as the reference.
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


SECTIONS = {"parity": section_parity}


def run(args) -> list[Row]:
    only = getattr(args, "only", None)
    names = [s for s in (only.split(",") if only else SECTIONS)]
    rows: list[Row] = []
    for name in names:
        rows += SECTIONS[name](args, lambda m: print(f"[bench track] {m}", file=sys.stderr, flush=True))
    return rows
