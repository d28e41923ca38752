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


HEAD_MARGIN = 1.5  # the crop's half size over the landmarks' half extent: hair, ears and chin inside
HEAD_RAISE = 0.12  # x the landmarks' height: the crop's centre above theirs (the skull rises above the brows)


def head_crop(take: Take, margin: float = HEAD_MARGIN) -> tuple[float, float, float, float]:
    """(x0, y0, width, height) px of the footage: a box of the footage's aspect around the face
    over the whole take (the 5-95 % range of the detected landmarks on valid frames), ``margin``
    times their extent about their centre raised by HEAD_RAISE, moved inside the frame and never larger than it. A
    camera cropped to it (``crop_intrinsics``) shows the head filling the frame; the full frame
    when no face was found or it already fills the footage."""
    w, h = float(take.image_size[0]), float(take.image_size[1])
    lm = np.asarray(take.landmarks, np.float64)
    ok = np.asarray(take.valid, bool) & np.isfinite(lm).all(axis=(1, 2)) if lm.ndim == 3 else np.zeros(0, bool)
    if lm.ndim != 3 or not ok.any() or w <= 0 or h <= 0:
        return 0.0, 0.0, w, h
    pts = lm[ok].reshape(-1, 2)
    lo, hi = np.percentile(pts, 5, axis=0), np.percentile(pts, 95, axis=0)
    lo, hi = np.minimum(lo, lm[ok].min(1).mean(0)), np.maximum(hi, lm[ok].max(1).mean(0))
    centre, half = (lo + hi) / 2 - (0.0, HEAD_RAISE * (hi - lo)[1]), margin * (hi - lo) / 2
    scale = min(1.0, max(half[0] / (w / 2), half[1] / (h / 2)))   # the footage's aspect, at most the frame
    cw, ch = w * scale, h * scale
    x0 = float(np.clip(centre[0] - cw / 2, 0.0, w - cw))
    y0 = float(np.clip(centre[1] - ch / 2, 0.0, h - ch))
    return x0, y0, cw, ch


def crop_intrinsics(K: np.ndarray, crop: tuple[float, float, float, float], width: int) -> np.ndarray:
    """The intrinsics of the footage's camera cropped to ``crop`` and shown at the footage's size
    (a zoom by width / crop width about the crop): same centre of projection, so the head keeps
    its keyed place in the world."""
    x0, y0, cw, _ = crop
    z = float(width) / float(cw)
    K2 = np.asarray(K, np.float64).copy()
    K2[0, 0] *= z
    K2[1, 1] *= z
    K2[0, 2] = (K2[0, 2] + 0.5 - x0) * z - 0.5
    K2[1, 2] = (K2[1, 2] + 0.5 - y0) * z - 0.5
    return K2


def background_fit(crop: tuple[float, float, float, float], width: int, height: int) -> tuple[tuple[float, float], float]:
    """(offset, scale) of a camera background image (the whole footage) so that it lines up with a
    camera cropped to ``crop``: Blender draws it filling the camera frame, moves it by offset x
    the frame's larger side (as a camera shift), then scales it about its centre."""
    x0, y0, cw, ch = crop
    big = float(max(cw, ch))
    dx = (width / 2.0 - (x0 + cw / 2.0)) / big
    dy = -(height / 2.0 - (y0 + ch / 2.0)) / big
    return (dx, dy), float(width) / float(cw)
