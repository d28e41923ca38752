"""Occlusion check: does the frame look like the subject where the solved face says it should?

The landmark model fills in plausible landmarks under a hand or a microphone, so the landmark
residual rarely shows an occlusion. The subject's texture does: for the visible vertices of the
mouth, eyes and nose at the solved pose, the frame's gray values are compared with the texture's
at those vertices' UVs by normalized cross-correlation (insensitive to exposure and contrast). On
renders of the template with the astronaut's face, the mouth region correlates 0.43-0.78 when
clear and 0.02-0.25 under a dark disc over the lips; on real footage (lp clips, each enrolled from
its own frames, 5th percentile of the mouth 0.26-0.54) no frame falls below OCCLUDED_NCC, in the
Hamilton performer's close-up (microphone and hands in front of the face) 10 % of the frames do.
A region below OCCLUDED_NCC marks the frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import pixels
from ..mesh.geometry import vertex_normals
from .model import TrackModel
from .solve import Solution

REGIONS = ("mouth", "eyes", "nose")
OCCLUDED_NCC = 0.2
MIN_VISIBLE = 30  # a region with fewer visible vertices is not judged
FACING = 0.3  # cosine between the vertex normal and the view ray below which a vertex is not used


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    return float((a * b).sum() / (np.sqrt((a * a).sum() * (b * b).sum()) + 1e-9))


class AppearanceCheck:
    def __init__(self, model: TrackModel, texture: np.ndarray):
        head = model.head
        gray = texture if texture.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(texture), cv2.COLOR_RGB2GRAY)
        gray = gray.astype(np.float32)
        vuv = np.zeros((len(head.vertices), 2), np.float64)
        vuv[head.triangles.ravel()] = head.uv[head.triangle_uv.ravel()]  # one UV per vertex (no seams on the face)
        h, w = gray.shape
        mx = (vuv[:, 0] * w - 0.5).astype(np.float32)[None]
        my = ((1.0 - vuv[:, 1]) * h - 0.5).astype(np.float32)[None]
        values = cv2.remap(gray, mx, my, cv2.INTER_LINEAR)[0].astype(np.float64)
        normals = vertex_normals(model.neutral.astype(np.float64), head.triangles)
        self.regions = []
        for name in REGIONS:
            ids = np.flatnonzero(head.groups.get(name, np.zeros(len(head.vertices), bool)))
            if len(ids) >= MIN_VISIBLE:
                self.regions.append((name, ids, model.neutral[ids].astype(np.float64),
                                     np.transpose(model.deltas[:, ids], (1, 2, 0)).astype(np.float64),
                                     normals[ids], values[ids]))

    def scores(self, rgb: np.ndarray, sol: Solution, K: np.ndarray) -> dict[str, float]:
        """{region: NCC} for the regions with enough visible vertices."""
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
        H, W = gray.shape
        out = {}
        for name, ids, a, b, n, tex in self.regions:
            X = (a + b @ sol.w) @ sol.R.T + sol.t
            ray = -X / np.linalg.norm(X, axis=1, keepdims=True)
            vis = ((n @ sol.R.T) * ray).sum(1) > FACING
            x, y = pixels(X, K).T
            vis &= (x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)
            if vis.sum() < MIN_VISIBLE:
                continue
            frame = cv2.remap(gray, x[vis].astype(np.float32)[None], y[vis].astype(np.float32)[None], cv2.INTER_LINEAR)[0]
            out[name] = _ncc(frame.astype(np.float64), tex[vis])
        return out

    def occluded(self, rgb: np.ndarray, sol: Solution, K: np.ndarray) -> list[str]:
        """The regions that do not look like the subject on this frame."""
        return [k for k, v in self.scores(rgb, sol, K).items() if v < OCCLUDED_NCC]
