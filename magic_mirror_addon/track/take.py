"""A take: what tracking recovers from footage, one row per video frame (``TAKE.npz``).

Head pose in the camera: ``x_cam = R x_head + t`` (OpenCV camera: x right, y down, z forward; head
coordinates in metres, Blender axes). ``weights`` are the 46 expression weights in head-model
order, in [0, 1]. ``valid`` is False where no face of the person was seen (pose and weights then
hold the interpolation between the neighbouring valid frames, or the last valid values at the
ends); ``flagged`` marks frames to check (occlusion, a large residual, no face). ``gaze`` (F, 2, 2)
radians: each eyeball's yaw (+: toward the subject's left) and pitch (+: up) in head axes, the
subject's right eye first (track/eyes.py; zeros in takes without it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import TrackError

TAKE_VERSION = 1


@dataclass
class Take:
    fps: float
    time: np.ndarray  # (F,) seconds from the start of the video
    rotation: np.ndarray  # (F, 3, 3)
    translation: np.ndarray  # (F, 3) metres
    weights: np.ndarray  # (F, 46) float32 in [0, 1]
    valid: np.ndarray  # (F,) bool
    flagged: np.ndarray  # (F,) bool
    residual: np.ndarray  # (F,) reprojection NME (fraction of the eye-corner distance); nan when not valid
    landmarks: np.ndarray  # (F, 468, 2) float32 px (the detector's; nan when not valid)
    K: np.ndarray  # (3, 3)
    image_size: np.ndarray  # (2,) int (w, h)
    source: str = ""
    frame_index: np.ndarray = field(default=None)  # (F,) int: frame number in the source video
    expression_names: list[str] = field(default_factory=list)
    gaze: np.ndarray = field(default=None)  # (F, 2, 2) radians per eye (yaw, pitch); zeros when not tracked

    def __post_init__(self):
        if self.frame_index is None:
            self.frame_index = np.arange(len(self.time))
        if self.gaze is None:
            self.gaze = np.zeros((len(self.time), 2, 2), np.float32)

    @property
    def n_frames(self) -> int:
        return len(self.time)


def save_take(take: Take, path: Path | str) -> Path:
    """Write ``take`` as an npz (atomically: a partial file never replaces a good one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part.npz")
    np.savez_compressed(
        tmp, version=np.int32(TAKE_VERSION), fps=np.float64(take.fps), time=np.asarray(take.time, np.float64),
        rotation=np.asarray(take.rotation, np.float64), translation=np.asarray(take.translation, np.float64),
        weights=np.asarray(take.weights, np.float32), valid=np.asarray(take.valid, bool),
        flagged=np.asarray(take.flagged, bool), residual=np.asarray(take.residual, np.float64),
        landmarks=np.asarray(take.landmarks, np.float32), K=np.asarray(take.K, np.float64),
        image_size=np.asarray(take.image_size, np.int32), source=np.array(str(take.source)),
        frame_index=np.asarray(take.frame_index, np.int64), expression_names=np.array(list(take.expression_names)),
        gaze=np.asarray(take.gaze, np.float32))
    tmp.replace(path)
    return path


def load_take(path: Path | str) -> Take:
    """Read a take written by :func:`save_take`."""
    from ..checks import ArgumentError, load_npz

    path = Path(path)
    try:
        d = load_npz(path, ("fps", "time", "rotation", "translation", "weights", "valid", "K", "image_size"),
                     "a take", "write it with `track VIDEO -o TAKE.npz`")
    except ArgumentError as e:
        raise TrackError(str(e)) from e
    n = len(d["time"])
    w = d["weights"]
    if w.ndim != 2 or len(w) != n or d["rotation"].shape != (n, 3, 3) or d["translation"].shape != (n, 3) or n == 0:
        raise TrackError(f"{path} is a damaged take (weights {w.shape}, rotation {d['rotation'].shape} for {n} "
                         "frames): track the video again")
    if not (np.isfinite(w).all() and np.isfinite(d["rotation"]).all() and np.isfinite(d["translation"]).all()
            and np.isfinite(float(d["fps"])) and float(d["fps"]) > 0):
        raise TrackError(f"{path} is a damaged take (non-finite weights, poses or frame rate): track the video again")
    n = len(d["time"])
    return Take(
        fps=float(d["fps"]), time=d["time"], rotation=d["rotation"], translation=d["translation"],
        weights=d["weights"].astype(np.float32), valid=d["valid"].astype(bool),
        flagged=d.get("flagged", np.zeros(n, bool)).astype(bool), residual=d.get("residual", np.full(n, np.nan)),
        landmarks=d.get("landmarks", np.full((n, 468, 2), np.nan, np.float32)), K=d["K"],
        image_size=d["image_size"], source=str(d.get("source", "")), frame_index=d.get("frame_index", np.arange(n)),
        expression_names=[str(x) for x in d.get("expression_names", [])], gaze=_gaze(d.get("gaze"), n))


def _gaze(g, n: int) -> np.ndarray:
    """A stored gaze (F, 2, 2), or zeros for a take written without one (or a damaged one)."""
    if g is None or np.shape(g) != (n, 2, 2) or not np.isfinite(g).all():
        return np.zeros((n, 2, 2), np.float32)
    return np.asarray(g, np.float32)


def take_from_frames(frames: list, fps: float, K: np.ndarray, image_size, source: str = "",
                     expression_names: list[str] | None = None) -> Take:
    """Stack per-frame results (``FrameResult``) into a Take; invalid frames are filled in
    (interpolated between valid neighbours, held at the ends)."""
    n = len(frames)
    if n == 0:
        raise TrackError(f"{source or 'the video'}: no frame was tracked")
    R = np.stack([f.rotation for f in frames]).astype(np.float64)
    t = np.stack([f.translation for f in frames]).astype(np.float64)
    w = np.stack([f.weights for f in frames]).astype(np.float32)
    valid = np.array([f.valid for f in frames], bool)
    take = Take(fps=float(fps), time=np.array([f.time for f in frames], np.float64), rotation=R, translation=t,
                weights=w, valid=valid, flagged=np.array([f.flagged for f in frames], bool),
                residual=np.array([f.residual for f in frames], np.float64),
                landmarks=np.stack([f.landmarks for f in frames]).astype(np.float32), K=np.asarray(K, np.float64),
                image_size=np.asarray(image_size, np.int32), source=str(source),
                frame_index=np.array([f.index for f in frames], np.int64),
                expression_names=list(expression_names or []),
                gaze=np.stack([getattr(f, "gaze", np.zeros((2, 2))) for f in frames]).astype(np.float32))
    fill_invalid(take)
    from .eyes import take_gaze

    take.gaze = take_gaze(take.gaze, take.valid)
    return take


def fill_invalid(take: Take) -> None:
    """Invalid frames get the pose and weights interpolated between the nearest valid frames
    (held at the ends); rotations are interpolated along the geodesic (slerp)."""
    from scipy.spatial.transform import Rotation, Slerp

    good = np.flatnonzero(take.valid)
    bad = np.flatnonzero(~take.valid)
    if len(good) == 0 or len(bad) == 0:
        return
    x = take.frame_index.astype(np.float64)
    xq = np.clip(x[bad], x[good[0]], x[good[-1]])
    for k in range(take.weights.shape[1]):
        take.weights[bad, k] = np.interp(xq, x[good], take.weights[good, k])
    for k in range(3):
        take.translation[bad, k] = np.interp(xq, x[good], take.translation[good, k])
    g = take.gaze.reshape(len(x), -1)
    for k in range(g.shape[1]):
        g[bad, k] = np.interp(xq, x[good], g[good, k])
    take.gaze = g.reshape(-1, 2, 2)
    if len(good) == 1:
        take.rotation[bad] = take.rotation[good[0]]
    else:
        take.rotation[bad] = Slerp(x[good], Rotation.from_matrix(take.rotation[good]))(xq).as_matrix()
