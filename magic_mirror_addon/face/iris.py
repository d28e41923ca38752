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
            keep = [k for k in range(LIDS if lids_only else len(EYE_CONTOUR_INDICES[which])) if k not in CORNERS]
            idx = np.array([EYE_CONTOUR_INDICES[which][k] for k in keep])
            out[idx, :2] = contour[keep, :2]
            irises.append(iris)
        return out, np.stack(irises)
