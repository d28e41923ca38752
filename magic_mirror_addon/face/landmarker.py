"""Static-image face detection + 468 landmarks: MediaPipe FaceMesh's two models through cv2.dnn.

``FaceLandmarker.detect`` is MediaPipe's static_image_mode: run the short-range face detector on
the whole image, then one landmark pass per detected face on a rotated crop around it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..paths import mediapipe_model
from . import mediapipe_graph as mg
from .media import to_rgb8


@dataclass(eq=False)  # array fields: == would be ambiguous, so faces compare by identity
class Face:
    """One face in one image, in image pixels.

    ``score`` is the detector's confidence (in tracking mode: that of the detection the track was
    started from); ``presence`` is the landmark model's face-presence probability on this image."""

    bbox: np.ndarray  # (4,) float x0, y0, x1, y1: box of the landmarks' x, y
    score: float
    presence: float
    landmarks: np.ndarray  # (468, 3) float32 px; z in the same scale as x, negative = toward camera

    @property
    def area(self) -> float:
        return float(max(self.bbox[2] - self.bbox[0], 0.0) * max(self.bbox[3] - self.bbox[1], 0.0))

    @property
    def center(self) -> np.ndarray:
        return np.array([(self.bbox[0] + self.bbox[2]) / 2, (self.bbox[1] + self.bbox[3]) / 2])

    def to_json(self, decimals: int = 3) -> dict:
        """The CLI's face record: {"bbox", "score", "presence", "landmarks"}."""
        return {
            "bbox": [round(float(v), decimals) for v in self.bbox],
            "score": round(float(self.score), 5),
            "presence": round(float(self.presence), 5),
            "landmarks": np.round(self.landmarks.astype(np.float64), decimals).tolist(),
        }


class _TfliteNet:
    """One .tflite model in cv2.dnn. Outputs are returned largest first because OpenCV 4.x and
    5.x list them in different orders."""

    def __init__(self, path: Path):
        self.net = cv2.dnn.readNetFromTFLite(str(path))
        self.net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
        self.net.setPreferableTarget(cv2.dnn.DNN_TARGET_CPU)
        self.outputs = self.net.getUnconnectedOutLayersNames()

    def __call__(self, nchw: np.ndarray) -> list[np.ndarray]:
        self.net.setInput(nchw)
        return sorted(self.net.forward(self.outputs), key=lambda o: -o.size)


class FaceLandmarker:
    """Face detector + 468-point landmark model (MediaPipe FaceMesh, static-image mode).

    Not thread-safe (cv2.dnn nets keep state): use one instance per thread. ``threads`` sets
    OpenCV's worker count for the whole process (cv2.setNumThreads is global)."""

    def __init__(
        self,
        threads: int | None = None,
        min_detection: float = 0.5,
        min_presence: float = 0.5,
        detector_path: Path | None = None,
        landmark_path: Path | None = None,
    ):
        if threads is not None:
            cv2.setNumThreads(int(threads))
        self.min_detection = min_detection  # face_mesh min_detection_confidence default
        self.min_presence = min_presence  # face_landmark_cpu ThresholdingCalculator default
        self._detector = _TfliteNet(detector_path or mediapipe_model("face_detection_short_range.tflite"))
        self._landmarks = _TfliteNet(landmark_path or mediapipe_model("face_landmark.tflite"))

    def detections(self, rgb: np.ndarray) -> list[mg.Detection]:
        """Raw face detections (box + 6 keypoints), best score first."""
        tensor, frame = mg.letterbox(rgb)
        regressors, logits = self._detector(tensor)
        return mg.decode_detections(regressors, logits, frame, self.min_detection)

    def landmarks_in(self, rgb: np.ndarray, roi: mg.Roi) -> tuple[np.ndarray, float]:
        """One landmark-model pass on a rotated square ROI: ((468, 3) px, presence probability)."""
        raw, flag = self._landmarks(mg.crop_roi(rgb, roi))
        return mg.project_landmarks(raw.reshape(-1), roi), mg.sigmoid(flag.reshape(-1)[0])

    def face_in(self, rgb: np.ndarray, roi: mg.Roi, score: float, refine: bool = False) -> Face | None:
        """Landmarks in ``roi``; None when the presence score is below ``min_presence``.

        ``refine`` adds a second pass on the ROI re-computed from the first pass's landmarks (as
        the tracking mode would on the next frame): steadier crops for stills used in fitting."""
        landmarks, presence = self.landmarks_in(rgb, roi)
        if refine and presence >= self.min_presence:
            landmarks, presence = self.landmarks_in(rgb, mg.roi_from_landmarks(landmarks))
        if presence < self.min_presence:
            return None
        return Face(mg.landmarks_bbox(landmarks), float(score), float(presence), landmarks)

    def detect(self, rgb: np.ndarray, refine: bool = False) -> list[Face]:
        """All faces in an image (static mode), largest first. ``rgb``: RGB uint8 (H, W, 3);
        grayscale, RGBA, 16-bit and float arrays are converted."""
        rgb = to_rgb8(rgb)
        faces = [self.face_in(rgb, mg.roi_from_detection(d), d.score, refine) for d in self.detections(rgb)]
        return sorted((f for f in faces if f is not None), key=lambda f: -f.area)
