"""Landmark NME (docs/method.md, "Metrics"), the one definition every bench and test uses."""

from __future__ import annotations

import numpy as np

EYE_CORNERS = (33, 263)  # MediaPipe's outer eye corners: the NME normaliser


def eye_corner_distance(landmarks: np.ndarray) -> float:
    """2D distance between landmarks 33 and 263, in the landmarks' units (the NME normaliser)."""
    a, b = EYE_CORNERS
    return float(np.linalg.norm(landmarks[a, :2] - landmarks[b, :2]))


def landmark_errors(pred: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-landmark 2D distance / the reference's 33-263 distance, as a fraction."""
    return np.linalg.norm(pred[:, :2] - reference[:, :2], axis=1) / eye_corner_distance(reference)


def nme(pred: np.ndarray, reference: np.ndarray) -> float:
    """Mean 2D distance between two landmark sets / the reference's 33-263 distance (a fraction)."""
    return float(landmark_errors(pred, reference).mean())
