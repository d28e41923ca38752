"""Pinhole cameras, shared by every stage.

Convention (fixed project-wide): world points are in metres in Blender axes (Z up, the face looks
toward -Y). A camera is (K, R, t) with OpenCV camera axes (x right, y down, z forward):
``x_cam = R @ X + t`` and ``pixel = (K @ x_cam)[:2] / z``. Pixel (0, 0) is the centre of the
top-left pixel, as in OpenCV and in the landmark front-end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Camera:
    K: np.ndarray  # (3, 3) intrinsics in pixels
    R: np.ndarray  # (3, 3) world -> camera rotation
    t: np.ndarray  # (3,) world -> camera translation, metres
    width: int
    height: int

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        return points @ self.R.T + self.t

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 2) pixels."""
        return project(points, self.K, self.R, self.t)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates."""
        return -self.R.T @ self.t


def project(points: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 3) world points -> (N, 2) pixels through the camera (K, R, t)."""
    uv = points @ (K @ R).T + K @ t  # K (R X + t), one product over the points
    return uv[:, :2] / uv[:, 2:3]


def pixels(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points -> (N, 2) pixels: the pinhole Pi(X) = (fx x / z + cx, fy y / z + cy)
    (square, unskewed pixels, as every camera here has). The landmark terms of enrollment and
    tracking project through this and differentiate it with ``projection_jacobian``."""
    z = X[:, 2:3]
    return np.concatenate([K[0, 0] * X[:, :1] / z + K[0, 2], K[1, 1] * X[:, 1:2] / z + K[1, 2]], 1)


def projection_jacobian(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2, 3) d pixels(X, K) / d X, at camera-frame points X."""
    x, y, z = X[:, 0], X[:, 1], X[:, 2]
    J = np.zeros((len(X), 2, 3))
    J[:, 0, 0] = K[0, 0] / z
    J[:, 0, 2] = -K[0, 0] * x / (z * z)
    J[:, 1, 1] = K[1, 1] / z
    J[:, 1, 2] = -K[1, 1] * y / (z * z)
    return J


def intrinsics(focal_px: float, width: int, height: int) -> np.ndarray:
    """K with square pixels and the principal point at the image centre."""
    return np.array(
        [[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
    )


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a camera at ``eye`` looking at ``target`` with world ``up`` pointing up in the image."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image y points down
    R = np.stack([x, y, z])
    return R, -R @ eye


def orbit_camera(yaw_deg: float, pitch_deg: float, distance: float, pivot: np.ndarray, focal_px: float,
                 width: int, height: int) -> Camera:
    """Camera on a sphere around ``pivot`` facing the head: yaw 0, pitch 0 is straight in front
    (on -Y); positive yaw moves the camera to the subject's left (+X), positive pitch above."""
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    direction = np.array([np.sin(yaw) * np.cos(pitch), -np.cos(yaw) * np.cos(pitch), np.sin(pitch)])
    eye = np.asarray(pivot, float) + distance * direction
    R, t = look_at(eye, pivot)
    return Camera(intrinsics(focal_px, width, height), R, t, width, height)
