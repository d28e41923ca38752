"""Video tracking mode: follow one face from frame to frame without running the detector.

As in MediaPipe's video mode, the landmark crop of a frame is the ROI computed from the previous
frame's landmarks, which halves the cost per frame. Unlike MediaPipe we also run the detector
periodically (a check that keeps the track while it sees the same face) and after a scene cut: on real footage the tracker was seen to keep following a
non-face region after a cut while the presence score stayed above threshold.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from . import mediapipe_graph as mg
from .landmarker import Face, FaceLandmarker
from .media import to_rgb8

SIGNATURE_SAMPLES = 80  # pixels sampled along the long side for the scene-cut histogram
HIST_BINS = [8, 8, 8]
# Bhattacharyya distance between consecutive frames above which a frame starts a new shot.
# Measured on the development footage: consecutive frames of one shot 0.01-0.13 (p99), the three
# cuts of the Hamilton clip 0.26-0.30; a cut to an unrelated picture is above 0.5.
SCENE_CUT = 0.2


def scene_signature(rgb: np.ndarray) -> np.ndarray:
    """A coarse colour histogram of the frame (L1-normalized, float32), for cut detection.

    A colour histogram barely changes when the camera pans or the face moves, but changes a lot
    at a cut, so it needs no per-video tuning. It is taken over a strided sample of about 80 x 60
    pixels: ten times cheaper than a proper downscale (0.03 vs 0.3 ms at 640 x 480), and the
    aliasing does not matter to a histogram."""
    step = max(1, max(rgb.shape[:2]) // SIGNATURE_SAMPLES)
    thumb = np.ascontiguousarray(rgb[::step, ::step])
    hist = cv2.calcHist([thumb], [0, 1, 2], None, HIST_BINS, [0, 256, 0, 256, 0, 256])
    return cv2.normalize(hist, None, alpha=1.0, norm_type=cv2.NORM_L1).flatten()


def scene_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Bhattacharyya distance of two signatures: 0 = same colours, 1 = disjoint."""
    return float(cv2.compareHist(a, b, cv2.HISTCMP_BHATTACHARYYA))


@dataclass
class TrackerStats:
    """What the tracker did so far (for benchmarks and diagnostics)."""

    frames: int = 0
    detections: int = 0  # frames on which the detector ran
    scene_cuts: int = 0
    lost: int = 0  # frames returned without a face
    switches: int = 0  # periodic checks that did not find the tracked face


class FaceTracker:
    """Follows one face through a video: ``update(rgb) -> Face | None`` once per frame, in order.

    The detector runs on the first frame, whenever the face is lost (presence below threshold),
    every ``redetect_every`` frames, and after a scene cut. The periodic run is a check only: when
    one of its detections is the tracked face (same place and size), the tracked landmarks are
    kept, so the landmarks do not jump (a fresh crop from a detection moves them by 2-4 % NME
    for a few frames). The track switches only when the check finds no face (this is what ends
    a track stuck on a non-face region) or only other faces; after a loss it takes the face
    nearest to the one it followed, after a cut (or at the start) the largest face."""

    def __init__(
        self,
        landmarker: FaceLandmarker,
        redetect_every: int = 30,
        scene_cut: float = SCENE_CUT,
        refine: bool = False,
        choose: Callable[[list[Face], Face | None], Face] | None = None,
    ):
        self.landmarker = landmarker
        self.choose = choose  # picks among several faces (default: nearest to the last, else largest)
        self.redetect_every = max(int(redetect_every), 1)
        self.scene_cut = scene_cut
        self.refine = refine
        self.stats = TrackerStats()
        self.reset()

    def reset(self) -> None:
        """Forget the followed face (call between unrelated videos)."""
        self._face: Face | None = None
        self._last_seen: Face | None = None  # survives a loss, to re-acquire the same person
        self._signature: np.ndarray | None = None
        self._since_detect = 0
        self._checked: list | None = None

    def update(self, rgb: np.ndarray) -> Face | None:
        """The followed face on this frame, or None when there is no face."""
        rgb = to_rgb8(rgb)
        self.stats.frames += 1
        cut = self._is_scene_cut(rgb)
        if cut:
            self.stats.scene_cuts += 1
            self._face = self._last_seen = None
        face, self._checked = None, None
        if self._face is not None:
            face = self._track(rgb, self._face)
            if face is not None and self._since_detect >= self.redetect_every:
                face = self._check(rgb, face)
        if face is None:
            face = self._redetect(rgb, self._checked)
        else:
            self._since_detect += 1
        self._face = face
        if face is None:
            self.stats.lost += 1
        else:
            self._last_seen = face
        return face

    def _is_scene_cut(self, rgb: np.ndarray) -> bool:
        signature = scene_signature(rgb)
        previous, self._signature = self._signature, signature
        return previous is not None and scene_distance(previous, signature) > self.scene_cut

    def _track(self, rgb: np.ndarray, previous: Face) -> Face | None:
        """One landmark pass in the ROI of the previous frame's landmarks (no detector)."""
        return self.landmarker.face_in(rgb, mg.roi_from_landmarks(previous.landmarks), previous.score, self.refine)

    def _check(self, rgb: np.ndarray, tracked: Face) -> Face | None:
        """The periodic safety check: the tracked face if the detector sees it, else None (the
        caller then re-detects; the detector's boxes alone are enough to decide, no landmarks)."""
        self.stats.detections += 1
        self._since_detect = 0
        detections = self.landmarker.detections(rgb)
        if any(_same_face(d.box, tracked) for d in detections):
            return tracked
        self.stats.switches += 1
        self._checked = detections
        return None

    def _redetect(self, rgb: np.ndarray, detections: list | None = None) -> Face | None:
        """Landmarks on every detection (``detections``: those the check just computed on this
        frame, so the detector does not run twice); the followed or the largest face."""
        if detections is None:
            self.stats.detections += 1
            detections = self.landmarker.detections(rgb)
        self._since_detect = 1
        lm = self.landmarker
        faces = [lm.face_in(rgb, mg.roi_from_detection(d), d.score, self.refine) for d in detections]
        faces = sorted((f for f in faces if f is not None), key=lambda f: -f.area)
        if not faces:
            return None
        if self.choose is not None and len(faces) > 1:
            return self.choose(faces, self._last_seen)
        if self._last_seen is None:
            return faces[0]  # largest
        return min(faces, key=lambda f: _distance(f, self._last_seen))


def _distance(a: Face, b: Face) -> float:
    """Centre distance in units of the reference face's size: picks the same person after a
    loss even when another, larger face is in the frame."""
    size = max(np.sqrt(b.area), 1.0)
    return float(np.linalg.norm(a.center - b.center) / size)


SAME_FACE_SHIFT = 0.5  # detection centre within this many face sizes of the tracked face's centre
SAME_FACE_SCALE = 2.0  # and its size within this factor


def _same_face(box: np.ndarray, face: Face) -> bool:
    """Whether a detector box (x0, y0, x1, y1) is the tracked face. The detector's box is the
    inner face and the landmarks' box a little larger, so only gross disagreement (another
    place, another size) counts as another face."""
    size = max(np.sqrt(face.area), 1.0)
    centre = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
    side = np.sqrt(max(box[2] - box[0], 1.0) * max(box[3] - box[1], 1.0))
    ratio = side / size
    return bool(np.linalg.norm(centre - face.center) < SAME_FACE_SHIFT * size
                and 1.0 / SAME_FACE_SCALE < ratio < SAME_FACE_SCALE)
