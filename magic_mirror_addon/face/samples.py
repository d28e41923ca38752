"""Deterministic test scenes built from scikit-image's public-domain astronaut photo.

Shared by the tests, the MediaPipe fixture script (which runs MediaPipe itself on exactly these
arrays) and the landmarks bench, so that all three see the same pixels. Nothing here is used at
run time by the product.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import cv2
import numpy as np


def astronaut() -> np.ndarray:
    """The 512 x 512 RGB astronaut (Eileen Collins, NASA, public domain)."""
    from skimage import data

    return np.ascontiguousarray(data.astronaut())


def paste(canvas: np.ndarray, image: np.ndarray, x: int, y: int) -> None:
    """Copy ``image`` into ``canvas`` with its top-left corner at (x, y), in place."""
    canvas[y : y + image.shape[0], x : x + image.shape[1]] = image


def head_crop(image: np.ndarray) -> np.ndarray:
    """The 300 x 300 head-and-shoulders region of the astronaut (face about 100 px wide)."""
    return np.ascontiguousarray(image[0:300, 75:375])


def two_faces(image: np.ndarray, small_scale: float = 0.7) -> np.ndarray:
    """The head crop at full size on the left and at ``small_scale`` on the right (offset down
    by 60 px) on a grey canvas: two faces of different sizes, both large enough for the
    short-range detector (which needs a face of about 1/8 of the picture's long side)."""
    head = head_crop(image)
    small = cv2.resize(head, None, fx=small_scale, fy=small_scale, interpolation=cv2.INTER_AREA)
    h, w = head.shape[:2]
    canvas = np.full((h, w + small.shape[1], 3), 128, np.uint8)
    paste(canvas, small, w, 60)
    paste(canvas, head, 0, 0)
    return canvas


def large_picture(
    image: np.ndarray, scale: int = 5, size: tuple[int, int] = (4096, 3072), at: tuple[int, int] = (600, 0)
) -> np.ndarray:
    """A very large (default 4096 x 3072) black picture holding the photo upscaled ``scale`` x."""
    big = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    w, h = size
    canvas = np.zeros((h, w, 3), np.uint8)
    x, y = at
    paste(canvas, big[: h - y, : w - x], x, y)
    return canvas


def clip_pose(t: float) -> tuple[float, float, float, float]:
    """(scale, rotation degrees, dx, dy) of the photo at clip time t in [0, 1]: a slow,
    smooth sway and zoom, like a person moving in front of a webcam."""
    return (
        0.95 + 0.25 * math.sin(math.pi * t),
        6.0 * math.sin(2 * math.pi * t),
        60.0 * math.sin(2 * math.pi * t),
        20.0 * math.sin(4 * math.pi * t),
    )


def clip_frame(image: np.ndarray, t: float, size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """One frame of the synthetic clip: the photo scaled / rotated / shifted into a ``size``
    (w, h) frame, the face near the centre; the border is reflected so no black edge moves."""
    scale, degrees, dx, dy = clip_pose(t)
    w, h = size
    face_centre = (225.0, 125.0)  # the astronaut's face in the photo
    m = cv2.getRotationMatrix2D(face_centre, degrees, scale)
    m[:, 2] += np.array([w / 2 + dx - face_centre[0], h / 2.5 + dy - face_centre[1]])
    return cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)


def synthetic_clip(image: np.ndarray, frames: int, size: tuple[int, int] = (640, 480)) -> Iterator[np.ndarray]:
    """``frames`` RGB frames of the photo swaying and zooming (one period over the clip)."""
    for i in range(frames):
        yield clip_frame(image, i / max(frames - 1, 1), size)
