"""Gaze from the iris: each eyeball's rotation in head axes from the iris model's iris centre.

The eyeball is a sphere fixed in the skull (centre c, radius r: ``head.complete.place_eyeballs`` on
the subject's neutral, as the enrollment and the Blender eyeballs place it). The iris centre the
iris model finds is the centre of the iris disc, which sits IRIS_DEPTH x r in front of the eyeball
centre along the gaze. With the head pose (R, t) of the frame, the ray through the detected iris
centre meets that sphere about R c + t; the unit vector from the centre to the meeting point is the
gaze, turned back into head axes by R^T (yaw about +Z, +: toward the subject's left, +X; pitch +:
up; the rest gaze is -Y, as ``performance.gaze_direction``).

The pose's own error at the eyes is mostly a shift: the ray is taken through the detected iris
centre moved by the eye's corner misfit (detected corners minus the model's projected corners), so
that a head placed a pixel off does not read as a gaze of several degrees.

ARKit's eight eyeLook units are the gaze angles over GAZE_FULL_DEG (``arkit_gaze``); eyesLookUp /
eyesLookDown of the head model are the pitch over the head's own look angles (``look_weights``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..face.iris import EYE_CORNERS

# where the iris model's iris centre sits, as a share of the eyeball radius in front of its centre:
# the rim of an iris cap of angular radius ~24 degrees (the bench's eyeballs; a human iris is about
# 11.7 mm across on a 12 mm eyeball, asin(5.85 / 12) = 29 degrees: 0.87)
IRIS_DEPTH = 0.915
GAZE_REFRESH = 1  # the iris model on every eye crop, every frame (GatedIris's refresh): gaze moves without the lids
GAZE_OPEN = 0.6  # an eye whose lid aperture is under this share of its widest keeps its last gaze (iris hidden)
GAZE_FULL_DEG = 30.0  # an eyeLook unit at 1 (ARKit does not publish it; rigs use 25-45 degrees)
ARKIT_GAZE = ("eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
              "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight")


@dataclass
class EyeGeometry:
    centers: np.ndarray  # (2, 3) head axes: subject's right eye (MediaPipe's eye 0, mesh 33/133), left
    radius: np.ndarray  # (2,)
    look_up_rad: float  # the head's eyesLookUp / eyesLookDown angles at weight 1
    look_down_rad: float


def eye_geometry(model) -> EyeGeometry:
    """The subject's eyeballs as Blender's (operators/eyes.py): placed on its neutral, moved back
    behind the lids of the neutral and the eye keys."""
    from ..head.complete import eyeballs_behind_lids, place_eyeballs

    neutral = np.asarray(model.neutral, np.float64)
    keys = dict(zip(model.expression_names, np.asarray(model.deltas)))
    e = eyeballs_behind_lids(model.head, neutral, place_eyeballs(model.head, neutral), keys)
    return EyeGeometry(np.asarray(e.centers, np.float64), np.asarray(e.radius, np.float64), float(e.look_up_rad),
                       float(e.look_down_rad))


def ray_sphere(ray: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """The nearer point where the ray from the camera centre along ``ray`` meets the sphere; where it
    misses, the sphere's point nearest the ray (the iris at the silhouette)."""
    v = ray / np.linalg.norm(ray)
    b = float(v @ center)
    disc = b * b - (float(center @ center) - radius * radius)
    if disc >= 0.0:
        return (b - np.sqrt(disc)) * v
    closest = b * v
    d = closest - center
    return center + radius * d / max(np.linalg.norm(d), 1e-12)


def gaze_angles(iris_px: np.ndarray, landmarks: np.ndarray, projected: np.ndarray, R: np.ndarray, t: np.ndarray,
                K: np.ndarray, eyes: EyeGeometry, iris_depth: float = IRIS_DEPTH) -> np.ndarray:
    """(2, 2) radians (yaw, pitch) per eye (subject's right, left) in head axes, from the detected
    iris centres ``iris_px`` (2, 2) px, the detected and the model's projected landmarks (468, 2) px
    and the pose (x_cam = R x_head + t)."""
    Kinv = np.linalg.inv(K)
    out = np.zeros((2, 2))
    for k in (0, 1):
        corners = list(EYE_CORNERS[k])
        shift = (landmarks[corners] - projected[corners]).mean(0)  # the pose's misfit at this eye
        u = np.asarray(iris_px[k], np.float64) - shift
        C = R @ eyes.centers[k] + t
        X = ray_sphere(Kinv @ np.array([u[0], u[1], 1.0]), C, iris_depth * float(eyes.radius[k]))
        g = R.T @ (X - C)
        g /= max(np.linalg.norm(g), 1e-12)
        out[k] = np.arctan2(g[0], -g[1]), np.arcsin(np.clip(g[2], -1.0, 1.0))
    return out


def look_weights(gaze: np.ndarray, eyes: EyeGeometry) -> tuple[float, float]:
    """(eyesLookUp, eyesLookDown) of the head model for a (2, 2) gaze: the mean pitch over the head's
    own look angles, in [0, 1]."""
    pitch = float(np.mean(gaze[:, 1]))
    up = np.clip(pitch / max(eyes.look_up_rad, 1e-6), 0.0, 1.0) if pitch > 0 else 0.0
    down = np.clip(-pitch / max(eyes.look_down_rad, 1e-6), 0.0, 1.0) if pitch < 0 else 0.0
    return float(up), float(down)


def arkit_gaze(gaze: np.ndarray, full_deg: float = GAZE_FULL_DEG) -> dict[str, np.ndarray]:
    """ARKit's eyeLook{Down,In,Out,Up}{Left,Right} in [0, 1] from gaze (F, 2, 2) radians (eye 0 the
    subject's right, 1 the left; yaw +: toward the subject's left). The left eye looks out toward
    +X, the right eye toward -X; both look in toward the nose."""
    g = np.degrees(np.asarray(gaze, np.float64)) / full_deg
    yaw_r, pitch_r, yaw_l, pitch_l = g[:, 0, 0], g[:, 0, 1], g[:, 1, 0], g[:, 1, 1]

    def pos(x):
        return np.clip(x, 0.0, 1.0).astype(np.float32)

    return {"eyeLookDownLeft": pos(-pitch_l), "eyeLookInLeft": pos(-yaw_l), "eyeLookOutLeft": pos(yaw_l),
            "eyeLookUpLeft": pos(pitch_l), "eyeLookDownRight": pos(-pitch_r), "eyeLookInRight": pos(yaw_r),
            "eyeLookOutRight": pos(-yaw_r), "eyeLookUpRight": pos(pitch_r)}


def gaze_error_deg(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(F, 2) angle in degrees between estimated and true gaze directions (both (F, 2, 2) radians)."""
    from ..performance import gaze_direction

    a = gaze_direction(np.degrees(est[..., 0]), np.degrees(est[..., 1]))
    b = gaze_direction(np.degrees(truth[..., 0]), np.degrees(truth[..., 1]))
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


class GazeTracker:
    """Per frame: the gaze (2, 2) radians from GatedIris's iris centres and the frame's solution; the
    head model's eyesLookUp / eyesLookDown set from it (the whole-face solve cannot see the iris)."""

    def __init__(self, model):
        self.eyes = eye_geometry(model)
        names = list(model.expression_names)
        self.up = names.index("eyesLookUp") if "eyesLookUp" in names else None
        self.down = names.index("eyesLookDown") if "eyesLookDown" in names else None
        self.last = np.zeros((2, 2))

    def __call__(self, iris_centers: np.ndarray, landmarks: np.ndarray, sol, K: np.ndarray,
                 openness: np.ndarray | None = None) -> np.ndarray:
        """(2, 2) radians; an eye that is not open (``openness`` < GAZE_OPEN) keeps its last gaze, and
        one that is shut while the other is open takes the other's (the eyes turn together)."""
        if not np.isfinite(iris_centers).all():
            return self.last.copy()
        g = gaze_angles(iris_centers, landmarks, sol.projected, sol.R, sol.t, K, self.eyes)
        if openness is not None:
            seen = np.asarray(openness) >= GAZE_OPEN
            if seen.sum() == 1:
                g[~seen] = g[seen]
            elif not seen.any():
                g = self.last.copy()
        self.last = g
        return g

    def apply(self, weights: np.ndarray, gaze: np.ndarray) -> np.ndarray:
        """``weights`` with eyesLookUp / eyesLookDown from the gaze's pitch (a copy)."""
        w = np.array(weights, copy=True)
        up, down = look_weights(gaze, self.eyes)
        if self.up is not None:
            w[self.up] = up
        if self.down is not None:
            w[self.down] = down
        return w
