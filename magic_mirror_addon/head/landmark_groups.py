"""Named groups of the 468 MediaPipe FaceMesh landmarks.

Index lists from ``mediapipe/python/solutions/face_mesh_connections.py`` in the mediapipe==0.10.14
wheel (Copyright 2021 The MediaPipe Authors, Apache-2.0), as ordered loops. "Left" is the subject's
left (landmark 263, the outer corner of the subject's left eye).
"""

from __future__ import annotations

import numpy as np

FACE_OVAL = (10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377,
             152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109)
LIPS_OUTER = (61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 409, 270, 269, 267, 0, 37, 39, 40, 185)
LIPS_INNER = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 415, 310, 311, 312, 13, 82, 81, 80, 191)
LEFT_EYE = (263, 249, 390, 373, 374, 380, 381, 382, 362, 398, 384, 385, 386, 387, 388, 466)
RIGHT_EYE = (33, 7, 163, 144, 145, 153, 154, 155, 133, 173, 157, 158, 159, 160, 161, 246)
LEFT_EYEBROW = (276, 283, 282, 295, 285, 300, 293, 334, 296, 336)
RIGHT_EYEBROW = (46, 53, 52, 65, 55, 70, 63, 105, 66, 107)
NOSE = (168, 6, 197, 195, 5, 4, 1, 19, 94, 2, 98, 97, 326, 327, 294, 278, 344, 440, 275, 45, 220, 115, 48, 64)

# eyelids: the upper and lower halves of each eye loop (corners excluded)
RIGHT_UPPER_LID = (246, 161, 160, 159, 158, 157, 173)
RIGHT_LOWER_LID = (7, 163, 144, 145, 153, 154, 155)
LEFT_UPPER_LID = (466, 388, 387, 386, 385, 384, 398)
LEFT_LOWER_LID = (249, 390, 373, 374, 380, 381, 382)
UPPER_LIP_OUTER = (185, 40, 39, 37, 0, 267, 269, 270, 409)
LOWER_LIP_OUTER = (146, 91, 181, 84, 17, 314, 405, 321, 375)
UPPER_LIP_INNER = (191, 80, 81, 82, 13, 312, 311, 310, 415)
LOWER_LIP_INNER = (95, 88, 178, 87, 14, 317, 402, 318, 324)

# groups the benchmark reports (every landmark is in "all"; the rest are the contours above)
REPORT_GROUPS = {
    "lips_outer": LIPS_OUTER,
    "lips_inner": LIPS_INNER,
    "eyes": LEFT_EYE + RIGHT_EYE,
    "brows": LEFT_EYEBROW + RIGHT_EYEBROW,
    "nose": NOSE,
    "oval": FACE_OVAL,
}


def inner_mask(n: int = 468) -> np.ndarray:
    """Every landmark except the face oval (the oval slides along the silhouette)."""
    m = np.ones(n, bool)
    m[list(FACE_OVAL)] = False
    return m
