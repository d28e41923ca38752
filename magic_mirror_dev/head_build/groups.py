"""Vertex groups of the head (face, eyes, mouth, nose, ears, scalp, neck), derived from the data.

* face: inside MediaPipe's face oval (the 36 oval landmarks of the embedding, forehead to chin and
  temple to temple), tested in cylindrical coordinates about the vertical axis through the origin;
  the region the landmark detector sees and the one the surface-error benchmarks measure.
  Before an embedding exists (first build) it falls back to what the expression units move.
* eyes, mouth, nose: the vertices their own MakeHuman target folders move (>= 30 % of a target's
  maximum), within the face.
* ears: the vertices the ``l/r-ear-trans-*`` targets move rigidly (>= 99 % of their maximum).
* neck: where the default rig's neck bones outweigh the head and jaw bones, plus the underside of the
  jaw (below the lower half of the face oval, within its angular range).
* scalp: the rest of the head (cranium, temples and the sides behind the oval).
"""

from __future__ import annotations

import numpy as np

from .targets import TargetReader

GROUP_NAMES = ("face", "eyes", "mouth", "nose", "ears", "scalp", "neck")
REGION_FOLDERS = {"eyes": "eyes", "mouth": "mouth", "nose": "nose"}
EAR_TARGETS = ("l-ear-trans-backward", "l-ear-trans-up", "r-ear-trans-backward", "r-ear-trans-up")
EAR_RIGID_FRACTION = 0.99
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


def inside_oval(vertices: np.ndarray, oval: np.ndarray) -> np.ndarray:
    """Vertices whose cylindrical (angle about +Z, height) lies inside the oval polygon's."""
    from skimage.measure import points_in_poly

    front = -vertices[:, 1] > 0  # the oval spans less than +-90 degrees about the face direction
    return points_in_poly(_cyl(vertices), _cyl(oval)) & front


def _cyl(p: np.ndarray) -> np.ndarray:
    return np.stack([np.arctan2(p[:, 0], -p[:, 1]), p[:, 2]], 1)


def below_oval(vertices: np.ndarray, oval: np.ndarray) -> np.ndarray:
    """Vertices below the lower half of the oval (jaw line), within its angular range."""
    c, q = _cyl(oval), _cyl(vertices)
    lower = c[c[:, 1] < np.median(c[:, 1])]
    lower = lower[np.argsort(lower[:, 0])]
    z = np.interp(q[:, 0], lower[:, 0], lower[:, 1])
    return (q[:, 0] > lower[0, 0]) & (q[:, 0] < lower[-1, 0]) & (q[:, 1] < z) & (-vertices[:, 1] > 0)


def build_groups(reader: TargetReader, faceunit_deltas: np.ndarray, vertices: np.ndarray, mirror: np.ndarray,
                 oval: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """All groups; ``oval`` = (36, 3) embedded face-oval landmarks on ``vertices`` (None: fallback).
    Every group is left/right symmetric (each raw set is united with its mirror image first)."""
    wheel, n = reader.wheel, reader.cut.n_vertices
    groups: dict[str, np.ndarray] = {}
    for name, folder in REGION_FOLDERS.items():
        groups[name] = touched([reader.target(folder, t) for t in wheel.target_names(folder)])
    groups["ears"] = touched([reader.target("ears", t) for t in EAR_TARGETS], EAR_RIGID_FRACTION)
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
    if oval is not None:
        face = inside_oval(vertices, oval)
        face |= face[mirror]
        under = below_oval(vertices, oval)
        groups["neck"] |= (under | under[mirror]) & ~face & ~groups["ears"]
    else:
        face = np.linalg.norm(faceunit_deltas, axis=2).max(0) >= FACEUNIT_MIN_M
    for g in groups:
        groups[g] |= groups[g][mirror]
    face |= face[mirror]
    face &= ~groups["ears"] & ~groups["neck"]
    groups["face"] = face
    for name in REGION_FOLDERS:
        groups[name] &= face
    groups["ears"] &= ~groups["neck"]
    groups["scalp"] = ~(face | groups["ears"] | groups["neck"])
    return {k: groups[k] for k in GROUP_NAMES}
