"""MediaPipe's iris model: refined eye contours (71 points per eye) and the iris (5 points).

The face mesh model barely closes its lids in a blink (on renders about a quarter to a third of
the way, less for the far eye of a turned head); ``iris_landmark.tflite`` (same mediapipe wheel)
looks at each eye in a 64 x 64 crop and follows the lids much further. As MediaPipe's
``iris_landmark_left_and_right_from_face_landmarks`` graph: the ROI of an eye is the box of its two
corners (33/133, 362/263), rotated so that they are level, 2.3 x its long side; the model knows
left eyes only, so the other crop is flipped; its first 71 outputs replace mesh points
``EYE_CONTOUR_INDICES`` (``UpdateFaceLandmarksCalculator``: refine_landmarks=True in MediaPipe).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..paths import mediapipe_model
from . import mediapipe_graph as mg

IRIS_SIZE = 64
IRIS_ROI_SCALE = 2.3
EYE_CORNERS = ((33, 133), (362, 263))  # MediaPipe's "left" eye (the image's left: the subject's right), then the other
# mesh indices of the 71 eye-contour outputs (the first 16: the lids), per eye, as MediaPipe's
# update_face_landmarks_calculator
EYE_CONTOUR_INDICES = (
    (33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173, 130, 25, 110, 24, 23, 22, 26, 112,
     243, 247, 30, 29, 27, 28, 56, 190, 226, 31, 228, 229, 230, 231, 232, 233, 244, 113, 225, 224, 223, 222, 221, 189,
     35, 124, 46, 53, 52, 65, 143, 111, 117, 118, 119, 120, 121, 128, 245, 156, 70, 63, 105, 66, 107, 55, 193),
    (263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398, 359, 255, 339, 254, 253, 252, 256,
     341, 463, 467, 260, 259, 257, 258, 286, 414, 446, 261, 448, 449, 450, 451, 452, 453, 464, 342, 445, 444, 443, 442,
     441, 413, 265, 353, 276, 283, 282, 295, 372, 340, 346, 347, 348, 349, 350, 357, 465, 383, 300, 293, 334, 296, 336,
     285, 417),
)
LIDS = 16  # the first 16 contour points are the eye's own outline (lower lid with the corners, upper lid)
CORNERS = (0, 8)  # contour points that are the eye corners: kept from the mesh (its pose and scale anchors;
# at 30 degrees of yaw the iris model puts them 2-6 px off the mesh's, which the embedding was fitted to)
LID_POINTS = [k for k in range(LIDS) if k not in CORNERS]  # the contour points that replace the mesh's lids


class IrisLandmarker:
    """Refines a face's 468 landmarks with the iris model (``refine``) and gives the irises."""

    def __init__(self, path: Path | None = None):
        self.net = cv2.dnn.readNetFromTFLite(str(path or mediapipe_model("iris_landmark.tflite")))
        self.net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
        self.net.setPreferableTarget(cv2.dnn.DNN_TARGET_CPU)
        self.outputs = self.net.getUnconnectedOutLayersNames()

    def eye(self, rgb: np.ndarray, landmarks: np.ndarray, which: int) -> tuple[np.ndarray, np.ndarray]:
        """((71, 3) contour, (5, 3) iris) image px of eye ``which`` (0: mesh 33/133, 1: mesh 362/263)."""
        a, b = (landmarks[i, :2].astype(np.float64) for i in EYE_CORNERS[which])
        box = np.array([min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1])])
        roi = mg.roi_from_points(box, a, b, IRIS_ROI_SCALE)
        crop = mg.crop_roi(rgb, roi, IRIS_SIZE)
        flip = which == 1
        if flip:
            crop = np.ascontiguousarray(crop[:, :, :, ::-1])
        self.net.setInput(crop)
        outs = sorted(self.net.forward(self.outputs), key=lambda o: -o.size)  # contours (213) before iris (15)
        pts = [o.reshape(-1, 3).astype(np.float64) for o in outs]
        if flip:
            for p in pts:
                p[:, 0] = IRIS_SIZE - p[:, 0]
        contour, iris = (mg.project_landmarks(p.reshape(-1), roi, IRIS_SIZE) for p in pts)
        return contour, iris

    def refine(self, rgb: np.ndarray, landmarks: np.ndarray, lids_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(468, 3) landmarks with the eyes' contour points from the iris model (``lids_only``: the
        14 lid points per eye, the corners kept; else all 71 but the corners, brows included), and
        the (2, 5, 3) irises."""
        out = np.array(landmarks, np.float32, copy=True)
        irises = []
        for which in (0, 1):
            contour, iris = self.eye(rgb, landmarks, which)
            keep = LID_POINTS if lids_only else [k for k in range(len(EYE_CONTOUR_INDICES[which])) if k not in CORNERS]
            idx = np.array([EYE_CONTOUR_INDICES[which][k] for k in keep])
            out[idx, :2] = contour[keep, :2]
            irises.append(iris)
        return out, np.stack(irises)


# GatedIris: the iris model runs again on an eye when a lid of the face mesh has moved by more than
# IRIS_GATE (eye-corner distances, any of the 14 lid points, in the eye's own frame) since its last
# run, when its last lids were not open (aperture below IRIS_OPEN of the largest it has seen: in a
# blink the mesh's lids barely move between a half and a full close), and every IRIS_REFRESH frames;
# in between, the iris model's last lids ride on the mesh's.
IRIS_GATE = 0.012
IRIS_OPEN = 0.8
IRIS_REFRESH = 15


IRIS_DISC = 0.6  # the share of the iris model's iris radius whose pixels judge the iris's darkness
OPENING_OUTLINE = (0, 1, 2, 3, 4, 5, 6, 7, 8, 15, 14, 13, 12, 11, 10, 9)  # the 16 lid points around the opening


def iris_darkness(rgb: np.ndarray, contour: np.ndarray, iris: np.ndarray) -> float:
    """How dark the iris model's iris disc is against the eye's white: the mean of the disc's pixels
    (IRIS_DISC of its radius about its centre) over the 95th percentile of the eye opening's (inside
    the 16 lid points), both on each pixel's least RGB channel (the sclera is white, an iris of any
    colour is low in one channel). About 0.4-0.5 where the iris shows; 0.7-1 where the model puts
    its iris on white sclera, as on a synthetic subject whose iris hides under the nasal lid corner
    (docs/method.md section 5); nan for an opening too small to judge."""
    lids = np.asarray(contour[:LIDS, :2], np.float64)
    c = np.asarray(iris[0, :2], np.float64)
    rad = float(np.linalg.norm(np.asarray(iris[1:5, :2], np.float64) - c, axis=1).mean())
    h, w = rgb.shape[:2]
    x0, y0 = np.floor(np.minimum(lids.min(0), c - rad)).astype(int) - 1
    x1, y1 = np.ceil(np.maximum(lids.max(0), c + rad)).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 - x0 < 3 or y1 - y0 < 3 or rad <= 0:
        return float("nan")
    patch = rgb[y0:y1, x0:x1].min(axis=2).astype(np.float64)
    opening = np.zeros(patch.shape, np.uint8)
    cv2.fillPoly(opening, [np.round(lids[list(OPENING_OUTLINE)] - (x0, y0)).astype(np.int32)], 1)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    disc = (xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= (IRIS_DISC * rad) ** 2
    if opening.sum() < 4 or disc.sum() < 1:
        return float("nan")
    white = float(np.percentile(patch[opening > 0], 95))
    return float(patch[disc].mean() / max(white, 1.0))


def _eye_frame(landmarks: np.ndarray, which: int) -> tuple[complex, complex]:
    """The eye's own frame: origin the first corner, unit the corner-to-corner vector (as complex)."""
    a, b = (complex(*landmarks[i, :2]) for i in EYE_CORNERS[which])
    return a, (b - a) if b != a else 1.0


def _lid_index(which: int) -> np.ndarray:
    return np.array([EYE_CONTOUR_INDICES[which][k] for k in LID_POINTS])


class GatedIris:
    """``IrisLandmarker.refine``'s lids at a fraction of its cost on video: per eye, the iris model runs
    only while the eye is not open, when the face mesh's own lids moved since its last run (a blink
    or a squint starting), or every ``refresh`` frames; otherwise the last run's lid shape (its
    offset from the mesh's lids in the eye's corner frame) is carried onto the mesh's current lids.
    ``reset`` at a cut or a loss."""

    def __init__(self, iris: IrisLandmarker | None = None, gate: float = IRIS_GATE, open_share: float = IRIS_OPEN,
                 refresh: int = IRIS_REFRESH, gaze_every: int = 0):
        self.iris = iris or IrisLandmarker()
        self.gate, self.open_share, self.refresh = gate, open_share, refresh
        # > 0: each eye also runs every ``gaze_every`` frames, the eyes taking turns (the iris moves
        # with the gaze while the lids stay still: track/eyes.py reads the iris centres)
        self.gaze_every = gaze_every
        self.frame = 0
        self.runs = 0  # eyes the model ran on
        # (2, 2) px: each eye's iris centre on the last frame (from its last run, carried in the eye's
        # corner frame like the lids); nan before the first run
        self.iris_centers = np.full((2, 2), np.nan)
        self.fresh = [False, False]  # whether the model ran on each eye on the last frame
        self.reset()

    def reset(self) -> None:
        # per eye: (mesh lids at the last run, iris - mesh lids, frames since, iris aperture), eye frame
        self.state: list[tuple | None] = [None, None]
        self.open = [0.0, 0.0]  # the largest iris aperture seen per eye
        self.iris_frame: list[complex | None] = [None, None]  # iris centre in the eye's corner frame
        self.darkness = np.full(2, np.nan)  # iris_darkness at each eye's last run (track/eyes.py weighs the eyes by it)

    def openness(self) -> np.ndarray:
        """(2,) each eye's last iris-model lid aperture over the largest seen (1: open, ~0.3: shut)."""
        return np.array([st[3] / max(o, 1e-9) if st is not None else 0.0 for st, o in zip(self.state, self.open)])

    def refine(self, rgb: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
        """(468, 3) landmarks with the lids from the iris model (run or carried), as ``refine(lids_only=True)``."""
        out = np.array(landmarks, np.float32, copy=True)
        self.frame += 1
        for which in (0, 1):
            due = self.gaze_every > 0 and (self.frame + which) % self.gaze_every == 0
            idx = _lid_index(which)
            a, d = _eye_frame(landmarks, which)
            mesh = (landmarks[idx, 0] + 1j * landmarks[idx, 1] - a) / d
            st = self.state[which]
            if (st is None or due or st[2] + 1 >= self.refresh or st[3] < self.open_share * self.open[which]
                    or np.max(np.abs(mesh - st[0])) > self.gate):
                contour, iris = self.iris.eye(rgb, landmarks, which)
                self.iris_frame[which] = (complex(iris[0, 0], iris[0, 1]) - a) / d
                self.darkness[which] = iris_darkness(rgb, contour, iris)
                self.fresh[which] = True
                lids = (contour[LID_POINTS, 0] + 1j * contour[LID_POINTS, 1] - a) / d
                aperture = float(lids.imag.max() - lids.imag.min())
                self.open[which] = max(self.open[which], aperture)
                self.state[which] = (mesh, lids - mesh, 0, aperture)
                self.runs += 1
            else:
                self.state[which] = (st[0], st[1], st[2] + 1, st[3])
                self.fresh[which] = False
            c = a + d * self.iris_frame[which]
            self.iris_centers[which] = c.real, c.imag
            p = a + d * (mesh + self.state[which][1])
            out[idx, 0], out[idx, 1] = p.real, p.imag
        return out
