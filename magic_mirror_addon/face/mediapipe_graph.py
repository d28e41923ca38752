"""MediaPipe FaceMesh pre/post-processing, re-implemented in numpy + OpenCV.

Each function mirrors one calculator of MediaPipe's ``face_landmark_front_cpu`` graph
(mediapipe 0.10.14), so that running the same two ``.tflite`` files through ``cv2.dnn`` gives the
same landmarks as ``mediapipe.solutions.face_mesh`` (measured by ``bench landmarks``: NME 0.001%
with OpenCV 4.11). Keep the arithmetic as it is: small changes (another interpolation, rounding or
crop order) move the landmarks by more than the tolerance the tests hold us to.

Coordinates are image pixels (x right, y down). Landmarks are (468, 3) with z in the same pixel
scale as x (MediaPipe's normalized z times the image width; negative = toward the camera).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

DETECTOR_SIZE = 128  # face_detection_short_range.tflite input (square)
LANDMARK_SIZE = 192  # face_landmark.tflite input (square)
ROI_SCALE = 1.5  # RectTransformationCalculator scale_x / scale_y in both ROI subgraphs
NMS_IOU = 0.3  # NonMaxSuppressionCalculator min_suppression_threshold (weighted)
RIGHT_EYE_OUTER, LEFT_EYE_OUTER = 33, 263  # landmarks giving the tracking ROI's rotation


class Roi(NamedTuple):
    """A rotated square region of the image: centre, side (px) and rotation (radians)."""

    cx: float
    cy: float
    side: float
    rotation: float


@dataclass(frozen=True)
class Detection:
    """One detector output after weighted NMS, in image pixels."""

    score: float
    box: np.ndarray  # (4,) x0, y0, x1, y1
    keypoints: np.ndarray  # (6, 2): right eye, left eye, nose tip, mouth, right ear, left ear


# ---------------------------------------------------------------------------------- detector --
def ssd_anchors(input_size: int = DETECTOR_SIZE, strides: tuple[int, ...] = (8, 16, 16, 16)) -> np.ndarray:
    """SsdAnchorsCalculator of face_detection_short_range: fixed anchor size, 2 anchors per
    location and layer, consecutive layers of equal stride share one grid. Returns (896, 2)
    anchor centres in [0, 1] (width = height = 1)."""
    anchors: list[tuple[float, float]] = []
    i = 0
    while i < len(strides):
        stride, per_cell = strides[i], 0
        while i < len(strides) and strides[i] == stride:
            per_cell += 2
            i += 1
        cells = int(math.ceil(input_size / stride))
        for y in range(cells):
            for x in range(cells):
                anchors.extend([((x + 0.5) / cells, (y + 0.5) / cells)] * per_cell)
    return np.array(anchors, np.float32)


ANCHORS = ssd_anchors()


class Letterbox(NamedTuple):
    """Where the detector's square input sits in the image: side S and top-left offset (px)."""

    side: float
    ox: float
    oy: float


def letterbox(rgb: np.ndarray, size: int = DETECTOR_SIZE) -> tuple[np.ndarray, Letterbox]:
    """ImageToTensorCalculator (keep_aspect_ratio, BORDER_ZERO, range [-1, 1]).

    The padded square is mapped with warpPerspective, as MediaPipe does, rather than resized and
    padded: the sampling positions (and so the detector's output) then match MediaPipe's. Only
    the size x size output is touched, so very large images cost no more than small ones.
    Returns an NCHW float32 tensor and the letterbox geometry."""
    h, w = rgb.shape[:2]
    s = float(max(h, w))
    x0, y0 = (w - s) / 2, (h - s) / 2
    src = np.float32([[x0, y0 + s], [x0, y0], [x0 + s, y0], [x0 + s, y0 + s]])
    dst = np.float32([[0, size], [0, 0], [size, 0], [size, size]])
    m = cv2.getPerspectiveTransform(src, dst)
    img = cv2.warpPerspective(rgb, m, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    tensor = img.astype(np.float32).transpose(2, 0, 1)[None] * np.float32(2.0 / 255.0) - np.float32(1.0)
    return np.ascontiguousarray(tensor), Letterbox(s, x0, y0)


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one (4,) box against (N, 4) boxes, all x0, y0, x1, y1."""
    ix0 = np.maximum(box[0], boxes[:, 0])
    iy0 = np.maximum(box[1], boxes[:, 1])
    ix1 = np.minimum(box[2], boxes[:, 2])
    iy1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
    union = (box[2] - box[0]) * (box[3] - box[1]) + (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]) - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def weighted_nms(
    boxes: np.ndarray, keypoints: np.ndarray, scores: np.ndarray, iou: float = NMS_IOU
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """NonMaxSuppressionCalculator, algorithm WEIGHTED: each cluster of overlapping candidates
    becomes one detection whose box and keypoints are the score-weighted mean of the cluster and
    whose score is the best candidate's. Output is ordered by score."""
    order = np.argsort(-scores, kind="stable")
    out = []
    while order.size:
        top = order[0]
        overlaps = _iou(boxes[top], boxes[order])
        cluster = order[overlaps > iou]
        if cluster.size == 0:
            cluster = order[:1]
        w = scores[cluster][:, None]
        total = w.sum()
        out.append(
            (
                float(scores[top]),
                (boxes[cluster] * w).sum(0) / total,
                (keypoints[cluster] * w[:, :, None]).sum(0) / total,
            )
        )
        order = order[overlaps <= iou]
        order = order[order != top]
    return out


def decode_detections(
    regressors: np.ndarray, logits: np.ndarray, frame: Letterbox, min_score: float = 0.5, size: int = DETECTOR_SIZE
) -> list[Detection]:
    """TensorsToDetectionsCalculator (+ weighted NMS), mapped back from the letterbox to pixels.

    Logits are clipped before the sigmoid (score_clipping_thresh 100) so that exp cannot overflow."""
    regressors = regressors.reshape(-1, 16)
    scores = 1.0 / (1.0 + np.exp(-np.clip(logits.reshape(-1).astype(np.float64), -100.0, 100.0)))
    keep = np.nonzero(scores >= min_score)[0]
    if keep.size == 0:
        return []
    r = regressors[keep] / size
    a = ANCHORS[keep]
    cx, cy = r[:, 0] + a[:, 0], r[:, 1] + a[:, 1]
    bw, bh = r[:, 2], r[:, 3]
    boxes = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], 1)
    keypoints = r[:, 4:].reshape(-1, 6, 2) + a[:, None, :]
    offset = np.float32([frame.ox, frame.oy])
    return [
        Detection(score, box * frame.side + np.tile(offset, 2), kps * frame.side + offset)
        for score, box, kps in weighted_nms(boxes, keypoints, scores[keep])
    ]


# --------------------------------------------------------------------------------------- ROI --
def _normalize_angle(a: float) -> float:
    return a - 2 * math.pi * math.floor((a + math.pi) / (2 * math.pi))


def roi_from_points(box: np.ndarray, p0: np.ndarray, p1: np.ndarray, scale: float = ROI_SCALE) -> Roi:
    """DetectionsToRectsCalculator (rotation so that p0 -> p1 is horizontal, target angle 0)
    followed by RectTransformationCalculator (scale, square_long)."""
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    rotation = _normalize_angle(-math.atan2(-(p1[1] - p0[1]), p1[0] - p0[0]))
    side = max(box[2] - box[0], box[3] - box[1]) * scale
    return Roi(float(cx), float(cy), float(side), float(rotation))


def roi_from_detection(det: Detection) -> Roi:
    """face_detection_front_detection_to_roi: rotation from the two eye keypoints."""
    return roi_from_points(det.box, det.keypoints[0], det.keypoints[1])


def landmarks_bbox(landmarks: np.ndarray) -> np.ndarray:
    """Axis-aligned (4,) box x0, y0, x1, y1 of the landmarks' x, y."""
    xy = landmarks[:, :2]
    return np.concatenate([xy.min(0), xy.max(0)]).astype(np.float64)


def roi_from_landmarks(landmarks: np.ndarray) -> Roi:
    """face_landmark_landmarks_to_roi (tracking): box of all landmarks, rotation from the outer
    eye corners 33 -> 263."""
    return roi_from_points(landmarks_bbox(landmarks), landmarks[RIGHT_EYE_OUTER], landmarks[LEFT_EYE_OUTER])


def crop_roi(rgb: np.ndarray, roi: Roi, size: int = LANDMARK_SIZE) -> np.ndarray:
    """ImageToTensorCalculator on a rotated ROI (BORDER_REPLICATE, range [0, 1]) -> NCHW float32.

    warpPerspective samples only the size x size crop from the full-resolution image, so there is
    no need (and, for accuracy, no reason) to downscale large images first."""
    src = cv2.boxPoints(((roi.cx, roi.cy), (roi.side, roi.side), math.degrees(roi.rotation))).astype(np.float32)
    dst = np.float32([[0, size], [0, 0], [size, 0], [size, size]])
    m = cv2.getPerspectiveTransform(src, dst)
    img = cv2.warpPerspective(rgb, m, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(img.astype(np.float32).transpose(2, 0, 1)[None] * np.float32(1.0 / 255.0))


def project_landmarks(raw: np.ndarray, roi: Roi, size: int = LANDMARK_SIZE) -> np.ndarray:
    """LandmarkProjectionCalculator: (1404,) crop-pixel output -> (468, 3) image pixels."""
    p = raw.reshape(-1, 3).astype(np.float64) / size
    x, y = p[:, 0] - 0.5, p[:, 1] - 0.5
    c, s = math.cos(roi.rotation), math.sin(roi.rotation)
    out = np.empty_like(p)
    out[:, 0] = (c * x - s * y) * roi.side + roi.cx
    out[:, 1] = (s * x + c * y) * roi.side + roi.cy
    out[:, 2] = p[:, 2] * roi.side
    return out.astype(np.float32)


def sigmoid(logit: float) -> float:
    """Numerically safe logistic function for one logit."""
    logit = max(-100.0, min(100.0, float(logit)))
    return 1.0 / (1.0 + math.exp(-logit))
