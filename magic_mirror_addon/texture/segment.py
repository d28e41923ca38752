"""Person masks: which pixels of a view show the person (MediaPipe selfie segmentation through
cv2.dnn), so that only the person goes into a texture. A fitted silhouette wider than the real
head (ears, neck) would otherwise carry the background's colour into the texels at its edge.

Model: ``selfie_segmentation.tflite`` (256 x 256 RGB in [0, 1], NCHW for OpenCV's TFLite importer;
output (1, 1, 256, 256) person probability) from the mediapipe==0.10.14 wheel (Apache-2.0),
fetched by the setup step with an md5 check (paths.MEDIAPIPE_MODELS).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from ..paths import mediapipe_model

MODEL = "selfie_segmentation.tflite"
INPUT = 256
THRESHOLD = 0.5


@lru_cache(maxsize=1)
def _net():
    return cv2.dnn.readNetFromTFLite(str(mediapipe_model(MODEL)))


def person_probability(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 in [0, 1]: the model's person probability, resized to the image. The image
    is letterboxed to a square first (the model sees the whole picture undistorted)."""
    img = np.asarray(image)
    h, w = img.shape[:2]
    side = max(h, w)
    top, left = (side - h) // 2, (side - w) // 2
    square = cv2.copyMakeBorder(img, top, side - h - top, left, side - w - left, cv2.BORDER_CONSTANT, value=0)
    x = cv2.resize(square, (INPUT, INPUT), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    net = _net()
    net.setInput(np.ascontiguousarray(x.transpose(2, 0, 1)[None]))
    out = np.asarray(net.forward(), np.float32).reshape(INPUT, INPUT)
    prob = cv2.resize(out, (side, side), interpolation=cv2.INTER_LINEAR)[top:top + h, left:left + w]
    return np.clip(prob, 0.0, 1.0)


def person_mask(image: np.ndarray, threshold: float = THRESHOLD, grow: float = 0.01) -> np.ndarray:
    """(H, W) bool: the person, grown by ``grow`` x the image diagonal (the model's edge is soft;
    the texture's own silhouette feather handles the last pixels)."""
    m = person_probability(image) >= threshold
    r = int(round(grow * float(np.hypot(*m.shape))))
    if r > 0:
        m = cv2.dilate(m.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))) > 0
    return m
