"""What a head needs besides its skin to look complete: two eyeballs behind the eye holes and a
dark mouth interior (a "mouth bag") behind the mouth hole. Pure geometry on the template's
topology, for any head of it (template, enrolled person, caricature); the Blender layer
(operators/eyes.py) only writes these arrays into objects.

Eyeballs: hm08's eyeballs (``eyeball_centers``, ``eyeball_radius`` of the head file) carried onto
another shape by the similarity (Umeyama) that maps a band of the template around each eye onto
the shape's, just outside the lids (the lids are refitted per person, enroll/eyes.py, and must
not drag the eyeball with them; the band also carries a caricature's eye size).

Gaze: the eyeballs turn about their centre's X axis with the ``eyesLookUp`` / ``eyesLookDown``
keys; the angle at weight 1 is how far the template's lid margin turns about the eyeball centre
under that key (the lids ride on the eyeball), measured from the expression deltas.

Mouth bag: rings behind the mouth hole's rim, shrinking into a closed pouch ~35 mm deep; each bag
vertex follows the expression deltas of its rim vertex, fading with depth, so that the bag stays
attached to the lips for every key (jawOpen opens it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import HeadModel

LID_RINGS = 14  # the lids: the vertices this many edges or fewer from an eye hole (the enrollment refits them)
EYE_BAND_RINGS = 5  # the eyeball placement fits the band of this many rings just outside the lids
# mouth bag rings: (depth behind the rim's centroid m, width factor, half height m, delta fraction)
BAG_RINGS = ((0.006, 0.95, 0.007, 0.85), (0.016, 0.85, 0.013, 0.6), (0.026, 0.7, 0.014, 0.4),
             (0.034, 0.45, 0.010, 0.25))
BAG_CAP_DEPTH = 0.037
BAG_CAP_FRACTION = 0.2


@dataclass
class Eyeballs:
    centers: np.ndarray   # (2, 3) float64: subject's right (-X), left (+X), head coordinates
    radius: np.ndarray    # (2,) float64
    look_up_rad: float    # rotation about +X (negative: looks up) at eyesLookUp = 1, as a positive angle
    look_down_rad: float  # at eyesLookDown = 1


@dataclass
class MouthBag:
    vertices: np.ndarray  # (B, 3) float32, for the head's neutral (Basis)
    faces: list[list[int]]  # quads (ring to ring) and the triangles of the cap
    deltas: dict[str, np.ndarray]  # key name -> (B, 3) float32 offsets following the head's key


def hole_loops(head: HeadModel) -> list[np.ndarray]:
    """The eye and mouth holes of the head (boundary loops, in order; not the neck opening)."""
    from ..mesh.geometry import boundary_loops

    return [lp for lp in boundary_loops(head.polygons) if len(lp) < 40]


def mouth_loop(head: HeadModel) -> np.ndarray:
    """The mouth hole's boundary loop."""
    mouth = [lp for lp in hole_loops(head) if abs(head.vertices[lp, 0].mean()) < 0.01 and head.vertices[lp, 1].min() < -0.05]
    if len(mouth) != 1:
        raise ValueError("cannot find the mouth hole of the head")
    return mouth[0]


def eye_loops(head: HeadModel) -> list[np.ndarray]:
    """The two eye holes' boundary loops: [subject's right (-X), left (+X)]."""
    loops = [lp for lp in hole_loops(head) if abs(head.vertices[lp, 0].mean()) > 0.01]
    return sorted(loops, key=lambda lp: head.vertices[lp, 0].mean())


def _loops(head: HeadModel):
    return eye_loops(head), mouth_loop(head)


def ring_distance(head: HeadModel, seeds: np.ndarray, max_rings: int) -> np.ndarray:
    """(V,) edge hops from ``seeds`` (max_rings + 1 beyond ``max_rings``)."""
    from scipy.sparse import coo_matrix

    tri = head.triangles
    n = head.n_vertices
    i = np.r_[tri[:, 0], tri[:, 1], tri[:, 2]]
    j = np.r_[tri[:, 1], tri[:, 2], tri[:, 0]]
    A = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    dist = np.full(n, max_rings + 1)
    front = np.zeros(n, bool)
    front[seeds] = True
    dist[front] = 0
    reached = front.copy()
    for k in range(1, max_rings + 1):
        front = (A @ front.astype(np.float64) > 0) & ~reached
        dist[front] = k
        reached |= front
    return dist


def eye_region(head: HeadModel, side: int) -> np.ndarray:
    """Vertex ids the eyeball placement fits for one eye (side 0 = subject's right, -X): the band of
    EYE_BAND_RINGS rings around the eye just outside the lids (socket rim, brow, cheek, nose side),
    which the lid fit leaves in place."""
    loops, _ = _loops(head)
    d = ring_distance(head, loops[side], LID_RINGS + EYE_BAND_RINGS)
    return np.flatnonzero((d > LID_RINGS) & (d <= LID_RINGS + EYE_BAND_RINGS))


def gaze_angles(head: HeadModel) -> tuple[float, float]:
    """(look up, look down) radians: the largest turn of the lid-margin vertices about the eyeball
    centre's X axis under eyesLookUp / eyesLookDown (both eyes; the template's own key)."""
    loops, _ = _loops(head)
    centers = head.extras["eyeball_centers"].astype(np.float64)
    out = []
    for name in ("eyesLookUp", "eyesLookDown"):
        d = head.expression_deltas[head.expression_names.index(name)].astype(np.float64)
        best = 0.0
        for k, lp in enumerate(loops):
            a = head.vertices[lp].astype(np.float64) - centers[k]
            b = a + d[lp]
            ang = np.arctan2(b[:, 2], -b[:, 1]) - np.arctan2(a[:, 2], -a[:, 1])
            sign = 1.0 if name == "eyesLookUp" else -1.0
            best = max(best, float(np.max(sign * ang)))
        out.append(best)
    return out[0], out[1]


def place_eyeballs(head: HeadModel, vertices: np.ndarray | None = None) -> Eyeballs:
    """hm08's eyeballs carried onto ``vertices`` (template topology; None: the template itself) by
    the similarity that maps each eye's region of the template onto the shape's."""
    from ..mesh.align import umeyama

    if "eyeball_centers" not in head.extras or "eyeball_radius" not in head.extras:
        from .model import REBUILD_HINT, HeadModelError
        raise HeadModelError(f"the head model has no eyeballs (eyeball_centers): {REBUILD_HINT}")
    base_c = head.extras["eyeball_centers"].astype(np.float64)
    base_r = head.extras["eyeball_radius"].astype(np.float64)
    up, down = gaze_angles(head)
    if vertices is None:
        return Eyeballs(base_c.copy(), base_r.copy(), up, down)
    v = np.asarray(vertices, np.float64)
    if v.shape != head.vertices.shape:
        raise ValueError(f"vertices must have the template's shape {head.vertices.shape}; got {v.shape}")
    centers, radius = np.zeros((2, 3)), np.zeros(2)
    for side in range(2):
        ids = eye_region(head, side)
        s, R, t = umeyama(head.vertices[ids].astype(np.float64), v[ids])
        centers[side] = s * R @ base_c[side] + t
        radius[side] = s * base_r[side]
    return Eyeballs(centers, radius, up, down)


def mouth_bag(head: HeadModel, vertices: np.ndarray | None = None,
              key_deltas: dict[str, np.ndarray] | None = None) -> MouthBag:
    """The mouth interior for a shape (default the template neutral) whose keys are ``key_deltas``
    (name -> (V, 3) offsets from ``vertices``; default the template's 46 expressions)."""
    _, rim = _loops(head)
    v = np.asarray(head.vertices if vertices is None else vertices, np.float64)
    if key_deltas is None:
        key_deltas = {n: head.expression_deltas[i] for i, n in enumerate(head.expression_names)}
    p = v[rim]
    c = p.mean(0)
    half_w = max(float(np.abs(p[:, 0] - c[0]).max()), 1e-4)
    x = (p[:, 0] - c[0]) / half_w                            # -1 .. 1 across the mouth
    up = np.where(p[:, 2] >= c[2], 1.0, -1.0)
    n = len(rim)
    verts = [p]
    for depth, wf, hh, _ in BAG_RINGS:
        ring = np.empty_like(p)
        ring[:, 0] = c[0] + (p[:, 0] - c[0]) * wf
        ring[:, 1] = np.maximum(c[1] + depth, p[:, 1] + 0.5 * depth)  # behind its own rim vertex too
        ring[:, 2] = c[2] + up * hh * np.sqrt(np.clip(1.0 - x ** 2, 0.0, 1.0))
        verts.append(ring)
    cap = (c + np.array([0.0, BAG_CAP_DEPTH, 0.0]))[None]  # +Y: into the head
    bag = np.concatenate(verts + [cap]).astype(np.float32)
    faces: list[list[int]] = []
    for r in range(len(BAG_RINGS)):
        a0, b0 = r * n, (r + 1) * n
        for i in range(n):
            j = (i + 1) % n
            faces.append([a0 + i, b0 + i, b0 + j, a0 + j])
    last, ci = len(BAG_RINGS) * n, len(bag) - 1
    for i in range(n):
        faces.append([last + i, ci, last + (i + 1) % n])
    fractions = np.r_[np.ones(n), np.repeat([r[3] for r in BAG_RINGS], n)]
    deltas = {}
    for name, d in key_deltas.items():
        d = np.asarray(d, np.float64)[rim]
        bd = np.concatenate([np.tile(d, (len(BAG_RINGS) + 1, 1)) * fractions[:, None],
                             BAG_CAP_FRACTION * d.mean(0)[None]])
        deltas[name] = bd.astype(np.float32)
    return MouthBag(bag, faces, deltas)





def srgb_to_linear(rgb) -> tuple[float, float, float]:
    """sRGB 0-255 -> linear 0-1 (Blender's colour sockets are linear)."""
    from ..texture.color import srgb_to_linear as to_linear

    return tuple(float(x) for x in to_linear(np.asarray(rgb, np.float64) / 255.0))

__all__ = ["Eyeballs", "MouthBag", "hole_loops", "mouth_loop", "eye_loops", "place_eyeballs", "gaze_angles", "mouth_bag", "eye_region", "srgb_to_linear"]
