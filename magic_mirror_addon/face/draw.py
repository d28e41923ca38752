"""Overlay pictures: the 468 landmarks and the face box drawn on a copy of the image."""

from __future__ import annotations

import cv2
import numpy as np

from .landmarker import Face

# Colours (RGB): the followed / largest face in green, others in yellow; box in white.
FIRST_COLOUR = (40, 230, 90)
OTHER_COLOUR = (250, 210, 40)
BOX_COLOUR = (255, 255, 255)


def draw_faces(rgb: np.ndarray, faces: list[Face]) -> np.ndarray:
    """A copy of ``rgb`` with each face's landmarks as dots and its box with "score/presence".

    Dot size and line width follow the image size so that overlays of large photos stay legible."""
    out = np.ascontiguousarray(rgb).copy()
    h, w = out.shape[:2]
    unit = max(1, round(max(h, w) / 640))
    for i, face in enumerate(faces):
        colour = FIRST_COLOUR if i == 0 else OTHER_COLOUR
        for x, y in np.round(face.landmarks[:, :2]).astype(int):
            cv2.circle(out, (int(x), int(y)), unit, colour, -1, cv2.LINE_AA)
        x0, y0, x1, y1 = (int(round(v)) for v in face.bbox)
        cv2.rectangle(out, (x0, y0), (x1, y1), BOX_COLOUR, unit, cv2.LINE_AA)
        label = f"{face.score:.2f}/{face.presence:.2f}"
        cv2.putText(
            out,
            label,
            (x0, max(y0 - 4 * unit, 10 * unit)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4 * unit,
            BOX_COLOUR,
            unit,
            cv2.LINE_AA,
        )
    return out


def write_png(path, rgb: np.ndarray) -> None:
    """Write an RGB image as PNG through OpenCV (Blender's Python has no Pillow); imencode + tofile,
    so non-ASCII paths work on every OS."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode {path}")
    buf.tofile(str(path))
