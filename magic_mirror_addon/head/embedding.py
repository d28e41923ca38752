"""The 468 MediaPipe landmarks as fixed points on the head surface (triangle + barycentric).

Solved from detections on renders (``tools/rebuild_head.py``): back-project every detected landmark
onto the rendered mesh (rays through an eye or mouth hole snap to the hole's rim), then choose, per
landmark, the surface point whose projections best reproduce the detections over all fit views and
expressions (a grid search over barycentric coordinates on the triangles near the back-projections).
Pure numpy; the renders are made by Blender in a subprocess.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..face.metrics import eye_corner_distance
from ..face.metrics import landmark_errors as nme  # per-landmark error / detected 33-263 distance


@dataclass
class Observation:
    camera: Camera
    vertices: np.ndarray  # (V, 3) the shape rendered in this view
    landmarks: np.ndarray  # (468, 2) detected pixels
    label: str = ""  # e.g. "neutral yaw+10 pitch+0", "jawOpen@1.0"

    @property
    def scale(self) -> float:
        return eye_corner_distance(self.landmarks)


def points_on(vertices: np.ndarray, triangles: np.ndarray, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Surface points: sum_i bary_i * vertices[triangles[tri, i]] (works for (..., 3) bary)."""
    corners = vertices[triangles[tri]]  # (..., 3, 3)
    return np.einsum("...i,...ij->...j", bary, corners)


def ray_triangle(origin: np.ndarray, dirs: np.ndarray, vertices: np.ndarray, triangles: np.ndarray):
    """First hit of rays from one origin (Moller-Trumbore, vectorised over rays x triangles).
    Returns tri (R,) (-1 = miss), bary (R, 3), distance (R,), front (R,) bool (hit a front face)."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    e1, e2 = b - a, c - a
    p = np.cross(dirs[:, None, :], e2[None])  # (R, T, 3)
    det = np.einsum("tj,rtj->rt", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a  # (T, 3)
    u = np.einsum("tj,rtj->rt", s, p) * inv
    q = np.cross(s, e1)  # (T, 3)
    v = np.einsum("rj,tj->rt", dirs, q) * inv
    dist = np.einsum("tj,tj->t", e2, q)[None] * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (dist > 1e-6)
    dist = np.where(hit, dist, np.inf)
    tri = np.argmin(dist, 1)
    best = dist[np.arange(len(dirs)), tri]
    miss = ~np.isfinite(best)
    uu, vv = u[np.arange(len(dirs)), tri], v[np.arange(len(dirs)), tri]
    bary = np.stack([1 - uu - vv, uu, vv], 1)
    normal = np.cross(e1, e2)[tri]
    front = np.einsum("rj,rj->r", normal, dirs) < 0  # faces point outward (consistent winding)
    tri = np.where(miss, -1, tri)
    return tri, bary, best, front & ~miss


def rim_edges(triangles: np.ndarray, loops: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Boundary edges of the given loops, as (E, 2) vertex pairs and the triangle owning each."""
    owner = {}
    for t, (i, j, k) in enumerate(triangles):
        for a, b in ((i, j), (j, k), (k, i)):
            owner[(a, b)] = t
    edges, tris = [], []
    for loop in loops:
        for a, b in zip(loop, np.roll(loop, -1)):
            key = (a, b) if (a, b) in owner else (b, a)
            edges.append(key)
            tris.append(owner[key])
    return np.array(edges), np.array(tris)


def snap_to_rim(origin: np.ndarray, dirs: np.ndarray, vertices: np.ndarray, triangles: np.ndarray,
                edges: np.ndarray, edge_tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each ray, the point of the rim edges closest to the ray, as (tri, bary)."""
    p0, p1 = vertices[edges[:, 0]], vertices[edges[:, 1]]
    d = p1 - p0  # (E, 3)
    w0 = p0 - origin  # (E, 3)
    a = np.einsum("ej,ej->e", d, d)
    # closest points between the ray (origin + s dirs) and each segment (p0 + t d), unit-length dirs
    b = np.einsum("rj,ej->re", dirs, d)
    dd = np.einsum("rj,ej->re", dirs, w0)
    e = np.einsum("ej,ej->e", d, w0)
    denom = a[None] - b**2
    t = np.where(denom > 1e-12, (b * dd - e[None]) / np.maximum(denom, 1e-12), 0.0)
    t = np.clip(t, 0, 1)
    pts = p0[None] + t[..., None] * d[None]  # (R, E, 3)
    rel = pts - origin
    along = np.einsum("rej,rj->re", rel, dirs)
    dist2 = np.einsum("rej,rej->re", rel, rel) - along**2
    k = np.argmin(dist2, 1)
    tt = t[np.arange(len(dirs)), k]
    tri = edge_tri[k]
    bary = np.zeros((len(dirs), 3))
    for r in range(len(dirs)):
        corners = list(triangles[tri[r]])
        bary[r, corners.index(edges[k[r], 0])] = 1 - tt[r]
        bary[r, corners.index(edges[k[r], 1])] = tt[r]
    return tri, bary


def backproject(obs: Observation, triangles: np.ndarray, rims: tuple[np.ndarray, np.ndarray],
                which: np.ndarray | None = None):
    """Each detected landmark (or those in ``which``) of one view onto the rendered surface: (tri, bary)."""
    cam = obs.camera
    pts = obs.landmarks[:, :2] if which is None else obs.landmarks[which, :2]
    pix = np.concatenate([pts, np.ones((len(pts), 1))], 1)
    dirs_cam = pix @ np.linalg.inv(cam.K).T
    dirs = dirs_cam @ cam.R  # camera -> world: R^T d
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origin = cam.center
    tri, bary, _, front = ray_triangle(origin, dirs, obs.vertices, triangles)
    hole = ~front
    if hole.any():
        t2, b2 = snap_to_rim(origin, dirs[hole], obs.vertices, triangles, *rims)
        tri[hole], bary[hole] = t2, b2
    return tri, bary


def triangle_neighbourhood(triangles: np.ndarray, seeds: np.ndarray, rings: int) -> np.ndarray:
    """Triangles within ``rings`` vertex-sharing steps of the seeds."""
    from scipy.sparse import csr_matrix

    n_v = int(triangles.max()) + 1
    rows = np.repeat(np.arange(len(triangles)), 3)
    vt = csr_matrix((np.ones(len(rows)), (triangles.ravel(), rows)), shape=(n_v, len(triangles)))
    cur = np.zeros(len(triangles), bool)
    cur[seeds] = True
    for _ in range(rings):
        verts = (vt @ cur.astype(float)) > 0
        cur = (vt.T @ verts.astype(float)) > 0
    return np.nonzero(cur)[0]


def bary_grid(n: int) -> np.ndarray:
    """All (i, j, k) / n with i + j + k = n: (n+1)(n+2)/2 barycentric points, edges included."""
    pts = [(i, j, n - i - j) for i in range(n + 1) for j in range(n + 1 - i)]
    return np.array(pts, float) / n


COST_POWER = 1.0  # 1: mean distance over views (what NME averages; robust to outlier views); 2: mean square


def reprojection_cost(points_per_view: list[np.ndarray], obs: list[Observation], landmark: int,
                      view_weights: np.ndarray, power: float | None = None) -> np.ndarray:
    """Weighted mean over views of the normalised 2D error ** power of candidate points (C,), one landmark."""
    power = COST_POWER if power is None else power
    cost = 0.0
    for pts, o, w in zip(points_per_view, obs, view_weights):
        q = o.camera.project(pts)
        d2 = np.sum((q - o.landmarks[landmark, :2]) ** 2, 1) / o.scale**2
        cost = cost + w * (d2 if power == 2.0 else d2 ** (power / 2))
    return cost / np.sum(view_weights)


def solve_embedding(obs: list[Observation], triangles: np.ndarray, rims: tuple[np.ndarray, np.ndarray],
                    view_weights: np.ndarray | None = None, rings: int = 2, grid: int = 8,
                    fine_grid: int = 24, which: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fixed (tri, bary) per landmark minimising the reprojection error over all observations
    (for the landmarks in ``which`` only, in that order, if given)."""
    which = np.arange(obs[0].landmarks.shape[0]) if which is None else np.asarray(which)
    w = np.ones(len(obs)) if view_weights is None else np.asarray(view_weights, float)
    seeds = np.stack([backproject(o, triangles, rims, which)[0] for o in obs], 1)  # (n, N)
    g1, g2 = bary_grid(grid), bary_grid(fine_grid)
    out_tri = np.zeros(len(which), np.int32)
    out_bary = np.zeros((len(which), 3), np.float32)
    for row, lm in enumerate(which):
        best = None
        for stage, (cand_tris, g) in enumerate(((triangle_neighbourhood(triangles, seeds[row], rings), g1), (None, g2))):
            if stage == 1:
                cand_tris = triangle_neighbourhood(triangles, np.array([best[0]]), 1)
            tt = np.repeat(cand_tris, len(g))
            bb = np.tile(g, (len(cand_tris), 1))
            pts = [points_on(o.vertices, triangles, tt, bb) for o in obs]
            c = reprojection_cost(pts, obs, lm, w)
            k = int(np.argmin(c))
            best = (int(tt[k]), bb[k], float(c[k]))
        out_tri[row], out_bary[row] = best[0], best[1]
    return out_tri, out_bary


def embedded_landmarks(vertices: np.ndarray, triangles: np.ndarray, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
    return points_on(np.asarray(vertices), triangles, tri, bary.astype(np.float64)).astype(np.float32)


def stability_weights(per_landmark_error: np.ndarray, reference_quantile: float = 0.2) -> np.ndarray:
    """Inverse-variance weights from held-out per-landmark RMS errors, 1 = as stable as the most
    stable ``reference_quantile`` of the points."""
    ref = np.quantile(per_landmark_error, reference_quantile)
    return np.clip((ref / np.maximum(per_landmark_error, 1e-9)) ** 2, 0.0, 1.0).astype(np.float32)
