"""Vertex groups of the head (face, eyes, mouth, nose, ears, scalp, neck), derived from the data.

A region is the set of vertices its own MakeHuman targets move (eyes, mouth, nose, ears folders), the
neck is where the default rig's neck bones outweigh the head bone, the face is what the expression
units or the face-local identity targets move, and the scalp is the rest of the head.
"""

from __future__ import annotations

import numpy as np

from .targets import TargetReader

GROUP_NAMES = ("face", "eyes", "mouth", "nose", "ears", "scalp", "neck")
REGION_FOLDERS = {"eyes": "eyes", "mouth": "mouth", "nose": "nose", "ears": "ears"}
FACE_FOLDERS = ("eyes", "nose", "mouth", "chin", "cheek", "eyebrows")
TOUCH_FRACTION = 0.3  # a target "moves" a vertex where it displaces it by >= 30 % of its maximum
FACEUNIT_MIN_M = 1e-3  # an expression unit "moves" a vertex by >= 1 mm
NECK_BONES = ("neck01", "neck02", "neck03")
HEAD_BONES = ("head", "jaw")


def touched(deltas: list[np.ndarray], fraction: float = TOUCH_FRACTION) -> np.ndarray:
    out = np.zeros(len(deltas[0]), bool)
    for d in deltas:
        a = np.linalg.norm(d, axis=1)
        if a.max() > 0:
            out |= a >= fraction * a.max()
    return out


def build_groups(reader: TargetReader, faceunit_deltas: np.ndarray) -> dict[str, np.ndarray]:
    wheel, n = reader.wheel, reader.cut.n_vertices
    groups: dict[str, np.ndarray] = {}
    for name, folder in REGION_FOLDERS.items():
        groups[name] = touched([reader.target(folder, t) for t in wheel.target_names(folder)])
    weights = wheel.bone_weights(list(NECK_BONES + HEAD_BONES))
    local = reader.remap

    def summed(bones: tuple[str, ...]) -> np.ndarray:
        acc = np.zeros(n)
        for b in bones:
            for i, x in weights[b].items():
                if i < len(local) and local[i] >= 0:
                    acc[local[i]] += x
        return acc

    groups["neck"] = summed(NECK_BONES) > summed(HEAD_BONES)
    moved = np.linalg.norm(faceunit_deltas, axis=2).max(0) >= FACEUNIT_MIN_M
    face_local = touched([reader.target(f, t) for f in FACE_FOLDERS for t in wheel.target_names(f)])
    face = (moved | face_local | groups["eyes"] | groups["nose"] | groups["mouth"]) & ~groups["ears"] & ~groups["neck"]
    groups["face"] = face
    groups["ears"] &= ~groups["neck"]
    groups["scalp"] = ~(face | groups["ears"] | groups["neck"])
    return {k: groups[k] for k in GROUP_NAMES}
