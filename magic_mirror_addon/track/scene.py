"""A take placed in a 3D scene (no bpy here): the camera at the origin looking along +Y (Blender
axes, Z up), and per frame the head object's location and Euler rotation so that, seen through
that camera with the footage's intrinsics, the head sits on the face.

OpenCV camera axes in world axes: x = +X, y = -Z, z = +Y, so ``x_cam = CAMERA_R X_world``. The
head's head->camera pose (R, t) then gives the head object's world matrix
``[CAMERA_R^T R | CAMERA_R^T t]``; a head looking at the camera has the identity rotation.
"""

from __future__ import annotations

import numpy as np

from .take import Take

CAMERA_R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # world -> OpenCV camera
SENSOR_MM = 36.0


def head_world(take: Take) -> tuple[np.ndarray, np.ndarray]:
    """(location (F, 3), rotation_euler XYZ (F, 3) radians, unwrapped so consecutive frames never
    flip by 2 pi) of the head object for every frame of the take."""
    from scipy.spatial.transform import Rotation

    M = np.einsum("ji,fjk->fik", CAMERA_R, np.asarray(take.rotation, np.float64))
    loc = np.asarray(take.translation, np.float64) @ CAMERA_R  # CAMERA_R^T t
    # Blender's 'XYZ' Euler is R = Rz Ry Rx, i.e. scipy's extrinsic "xyz"
    eul = Rotation.from_matrix(M).as_euler("xyz")
    return loc, np.unwrap(eul, axis=0)


def camera_world_matrix() -> np.ndarray:
    """4x4 world matrix of a Blender camera (looking down its -Z, +Y up) at the origin, as CAMERA_R."""
    M = np.eye(4)
    M[:3, :3] = CAMERA_R.T @ np.diag([1.0, -1.0, -1.0])
    return M


def camera_lens(K: np.ndarray, width: int, height: int) -> dict:
    """Blender camera settings for intrinsics K on a (width, height) image: lens (mm) on a 36 mm
    sensor fitted to the larger side, and the principal point as shift."""
    size = float(max(width, height))
    return {
        "sensor_fit": "HORIZONTAL" if width >= height else "VERTICAL",
        "sensor_width": SENSOR_MM, "sensor_height": SENSOR_MM,
        "lens": float(K[0, 0]) * SENSOR_MM / size,
        "shift_x": -(float(K[0, 2]) + 0.5 - width / 2.0) / size,
        "shift_y": (float(K[1, 2]) + 0.5 - height / 2.0) / size,
    }


def scene_frames(take: Take, frame_start: float, scene_fps: float) -> np.ndarray:
    """(F,) scene frame of each take frame: ``frame_start`` is the scene frame of the video's frame 0,
    the video's frame numbers are scaled to the scene's frame rate."""
    return frame_start + np.asarray(take.frame_index, np.float64) * scene_fps / take.fps
