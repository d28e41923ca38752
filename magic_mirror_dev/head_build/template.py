"""Cut the hm08 head region out of MakeHuman's base mesh and bring it to project conventions.

MakeHuman (x, y, z) in decimetres, Y up, face toward +Z  ->  Blender (x, -z, y) / 10 in metres
(Z up, face toward -Y, +X is the subject's left).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magic_mirror_addon.mesh.geometry import boundary_loops  # noqa: F401  (the head build's users import it from here)

from .anny_source import AnnyWheel, BaseMesh

HEAD_LABEL = "head"  # body_parts_segmentation label of the head (eye and mouth cavities excluded)
# the template's origin: this far behind (+Y) and below (-Z) the midpoint of the two eye holes; it is
# also the pivot the renders orbit
ORIGIN_BEHIND_EYES_M = 0.09
ORIGIN_BELOW_EYES_M = 0.02


def mh_to_blender(points_dm: np.ndarray) -> np.ndarray:
    """(N, 3) MakeHuman positions or deltas (dm, Y up) -> metres, Blender axes."""
    p = np.asarray(points_dm, np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], -1) / 10.0


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through points: (centre, radius)."""
    A = np.c_[2 * points, np.ones(len(points))]
    s = np.linalg.lstsq(A, (points**2).sum(1), rcond=None)[0]
    return s[:3], float(np.sqrt(s[3] + s[:3] @ s[:3]))


@dataclass
class HeadCut:
    base_index: np.ndarray  # (V,) int: hm08 vertex index of each head vertex (sorted)
    vertices: np.ndarray  # (V, 3) float64 metres, Blender axes
    polygons: np.ndarray  # (P, 4) int: head vertex indices, hm08 winding, -1 padded (all quads here)
    polygon_uv_hm08: np.ndarray  # (P, 4) int: indices into the base mesh's vt list
    uv_hm08: np.ndarray  # (N_vt, 2) the base mesh's UVs
    origin: np.ndarray  # (3,) metres: where the template's origin sits in MakeHuman's frame (Blender axes)

    @property
    def n_vertices(self) -> int:
        return len(self.base_index)


def cut_head(mesh: BaseMesh, labels: list[str | None]) -> HeadCut:
    face_ids = [i for i, lab in enumerate(labels) if lab == HEAD_LABEL]
    if not face_ids:
        raise ValueError("no face of base.obj carries the 'head' segmentation label")
    size = max(len(mesh.faces[i]) for i in face_ids)
    polys = -np.ones((len(face_ids), 4), np.int64)
    puv = -np.ones((len(face_ids), 4), np.int64)
    for row, i in enumerate(face_ids):
        f, ft = mesh.faces[i], mesh.face_uv[i]
        polys[row, : len(f)] = f
        puv[row, : len(ft)] = ft
    assert size <= 4
    base_index = np.unique(polys[polys >= 0])
    remap = -np.ones(len(mesh.vertices), np.int64)
    remap[base_index] = np.arange(len(base_index))
    polys = np.where(polys >= 0, remap[np.maximum(polys, 0)], -1)
    vertices = mh_to_blender(mesh.vertices[base_index])
    eyes = [loop for loop in boundary_loops(polys) if len(loop) < 35 and abs(vertices[loop, 0].mean()) > 0.01]
    if len(eyes) != 2:
        raise ValueError(f"expected two eye holes in the head cut, found {len(eyes)}")
    mid = np.mean([vertices[loop].mean(0) for loop in eyes], 0)
    origin = np.array([0.0, mid[1] + ORIGIN_BEHIND_EYES_M, mid[2] - ORIGIN_BELOW_EYES_M])
    return HeadCut(base_index, vertices - origin, polys, puv, mesh.uv, origin)


def eyeballs(mesh: BaseMesh, cut: HeadCut, wheel: AnnyWheel) -> tuple[np.ndarray, np.ndarray]:
    """Centres (2, 3) and radii (2,) of hm08's eyeball helpers in template coordinates:
    row 0 = the subject's right eye (-X), row 1 = the left eye (+X). Used only to render the head."""
    out = []
    for group in ("helper-r-eye", "helper-l-eye"):
        c, r = fit_sphere(mh_to_blender(mesh.vertices[wheel.vertex_range(group)]) - cut.origin)
        out.append((c, r))
    if not out[0][0][0] < 0 < out[1][0][0]:
        raise ValueError("hm08 eye helpers are not on the expected sides")
    return np.array([c for c, _ in out]), np.array([r for _, r in out])


def triangulate(polygons: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quads (P, 4, -1 padded) -> triangles (T, 3) and the polygon each triangle came from.

    A quad (a, b, c, d) splits along its a-c diagonal, as Blender's "beauty"-free fixed split does;
    the winding of the quad is kept.
    """
    tris, owner = [], []
    for p, q in enumerate(polygons):
        if q[3] < 0:
            tris.append(q[:3]); owner.append(p)
        else:
            tris += [q[[0, 1, 2]], q[[0, 2, 3]]]; owner += [p, p]
    return np.asarray(tris, np.int32), np.asarray(owner, np.int32)


def head_mirror(wheel: AnnyWheel, cut: HeadCut) -> np.ndarray:
    """hm08.mirror restricted to the head, as head vertex indices; checked to be an involution."""
    full = wheel.mirror()
    remap = -np.ones(len(full), np.int64)
    remap[cut.base_index] = np.arange(cut.n_vertices)
    mirror = remap[full[cut.base_index]]
    if (mirror < 0).any():
        raise ValueError("hm08.mirror maps some head vertices outside the head region")
    if not np.array_equal(mirror[mirror], np.arange(cut.n_vertices)):
        raise ValueError("hm08.mirror restricted to the head is not an involution")
    return mirror.astype(np.int32)

