"""Landmark NME (BRIEF section 5), the one definition every bench and test uses."""

from __future__ import annotations

import numpy as np

EYE_CORNERS = (33, 263)  # MediaPipe's outer eye corners: the NME normaliser


def landmark_errors(pred: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-landmark 2D distance / the reference's 33-263 distance, as a fraction."""
    a, b = EYE_CORNERS
    scale = np.linalg.norm(reference[a, :2] - reference[b, :2])
    return np.linalg.norm(pred[:, :2] - reference[:, :2], axis=1) / scale


def nme(pred: np.ndarray, reference: np.ndarray) -> float:
    """Mean 2D distance between two landmark sets / the reference's 33-263 distance (a fraction)."""
    return float(landmark_errors(pred, reference).mean())
