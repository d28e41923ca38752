"""UV atlases for the head-only texture: the hm08 head island rescaled, or an xatlas atlas.

``build.py`` builds both, measures the texel density on the face (texels per millimetre at 1024^2)
and keeps the better one; ``models/head/README.md`` records the figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

MARGIN = 4.0 / 1024  # gutter around and between islands (4 texels at 1024^2)


@dataclass
class Atlas:
    uv: np.ndarray  # (U, 2) float64 in [0, 1]
    polygon_uv: np.ndarray  # (P, 4) int, -1 padded, indices into uv
    name: str


def _islands(polygon_uv: np.ndarray, n_uv: int) -> np.ndarray:
    rows, cols = [], []
    for k in range(4):
        a, b = polygon_uv[:, k], polygon_uv[:, (k + 1) % 4]
        ok = (a >= 0) & (b >= 0)
        rows.append(a[ok]); cols.append(b[ok])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(n_uv, n_uv))
    return connected_components(graph, directed=False)[1]


def hm08_atlas(polygon_uv_hm08: np.ndarray, uv_hm08: np.ndarray) -> Atlas:
    """The head's own hm08 UV islands, uniformly scaled so the largest fills the height of [0, 1],
    the others stacked in the column beside it (no rotation, no distortion)."""
    used = np.unique(polygon_uv_hm08[polygon_uv_hm08 >= 0])
    local = -np.ones(len(uv_hm08), np.int64)
    local[used] = np.arange(len(used))
    puv = np.where(polygon_uv_hm08 >= 0, local[np.maximum(polygon_uv_hm08, 0)], -1)
    uv = uv_hm08[used].astype(np.float64).copy()
    lab = _islands(puv, len(uv))
    ids = sorted(set(lab), key=lambda i: -np.sum(lab == i))
    lo = {i: uv[lab == i].min(0) for i in ids}
    size = {i: uv[lab == i].max(0) - lo[i] for i in ids}
    main = ids[0]
    scale = (1 - 2 * MARGIN) / size[main][1]
    others_w = max([size[i][0] for i in ids[1:]], default=0.0)
    scale = min(scale, (1 - 3 * MARGIN) / (size[main][0] + others_w)) if others_w else scale
    out = np.empty_like(uv)
    out[lab == main] = (uv[lab == main] - lo[main]) * scale + MARGIN
    x0 = MARGIN * 2 + size[main][0] * scale
    y = MARGIN
    for i in ids[1:]:
        out[lab == i] = (uv[lab == i] - lo[i]) * scale + np.array([x0, y])
        y += size[i][1] * scale + MARGIN
    if y > 1:
        raise ValueError("hm08 head islands do not fit beside the main island")
    return Atlas(out, puv, "hm08")


def xatlas_atlas(vertices: np.ndarray, triangles: np.ndarray, resolution: int = 1024) -> tuple[Atlas, np.ndarray]:
    """xatlas chart + pack on the triangles; returns the atlas (as triangles) and vmapping."""
    import xatlas

    atlas = xatlas.Atlas()
    atlas.add_mesh(vertices.astype(np.float32), triangles.astype(np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution = resolution
    pack.padding = 4
    pack.bilinear = True
    atlas.generate(pack_options=pack)
    vmapping, indices, uvs = atlas[0]
    puv = -np.ones((len(indices), 4), np.int64)
    puv[:, :3] = indices
    return Atlas(uvs.astype(np.float64), puv, "xatlas"), vmapping


def triangle_area_2d(p: np.ndarray) -> np.ndarray:
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def triangle_area_3d(p: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def texel_density(vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray,
                  mask: np.ndarray, resolution: int = 1024) -> float:
    """Texels per millimetre (linear) over the triangles in ``mask`` at ``resolution``^2."""
    uv_area = triangle_area_2d(uv[triangle_uv[mask]]).sum() * resolution**2
    mm_area = triangle_area_3d(vertices[triangles[mask]] * 1000.0).sum()
    return float(np.sqrt(uv_area / mm_area))


def uv_coverage(uv: np.ndarray, triangle_uv: np.ndarray) -> float:
    """Fraction of [0, 1]^2 covered by the triangles (their UV areas summed; no overlap assumed)."""
    return float(triangle_area_2d(uv[triangle_uv]).sum())


# ----------------------------------------------------------------------------- face-chart atlas
FACE_EMPHASIS = 1.5  # linear texel-density boost of the face chart over the rest of the head


def mean_value_weights(vertices: np.ndarray, triangles: np.ndarray):
    """Floater's mean-value weights (always positive: a convex-boundary map is a valid embedding)."""
    from scipy.sparse import coo_matrix

    rows, cols, vals = [], [], []
    v = vertices.astype(np.float64)
    for k in range(3):
        i, j, l = triangles[:, k], triangles[:, (k + 1) % 3], triangles[:, (k + 2) % 3]
        a, b = v[j] - v[i], v[l] - v[i]
        la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        ang = np.arccos(np.clip(np.einsum("ij,ij->i", a, b) / (la * lb), -1, 1))
        t = np.tan(ang / 2)
        rows += [i, i]; cols += [j, l]; vals += [t / la, t / lb]
    n = len(vertices)
    return coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()


def disc_parametrization(vertices: np.ndarray, triangles: np.ndarray, outer: np.ndarray,
                         holes: list[np.ndarray]) -> np.ndarray:
    """Map a disc with holes to the unit disc: the outer loop on the circle by arc length, holes
    filled by a virtual centre vertex each, interior by mean-value weights (Floater 2003)."""
    from scipy.sparse import identity
    from scipy.sparse.linalg import spsolve

    v = list(vertices.astype(np.float64))
    tris = [triangles]
    for loop in holes:
        c = len(v)
        v.append(vertices[loop].mean(0))
        fan = np.stack([np.roll(loop, -1), loop, np.full(len(loop), c)], 1)  # winding of the hole side
        tris.append(fan)
    v = np.array(v)
    t = np.concatenate(tris)
    W = mean_value_weights(v, t)
    n = len(v)
    seg = np.linalg.norm(v[np.roll(outer, -1)] - v[outer], axis=1)
    ang = 2 * np.pi * np.concatenate([[0], np.cumsum(seg)[:-1]]) / seg.sum()
    fixed = np.zeros(n, bool)
    fixed[outer] = True
    uv = np.zeros((n, 2))
    uv[outer] = np.stack([np.cos(ang), np.sin(ang)], 1)
    deg = np.asarray(W.sum(1)).ravel()
    from scipy.sparse import diags

    L = diags(deg) - W
    free = ~fixed
    A = L[free][:, free]
    rhs = -L[free][:, fixed] @ uv[fixed]
    uv[free] = np.stack([spsolve(A.tocsc(), rhs[:, k]) for k in range(2)], 1)
    return uv[: len(vertices)]


def upright(disc: np.ndarray, vertices: np.ndarray, holes: list[np.ndarray]) -> np.ndarray:
    """Rotate (and if needed mirror) the face disc so it reads like a photo: eyes above the mouth,
    the subject's right eye (-X) on the left."""
    if len(holes) != 3:
        raise ValueError(f"the face region should have 3 holes (eyes, mouth), found {len(holes)}")
    mouth = min(holes, key=lambda lp: abs(vertices[lp, 0].mean()))
    eyes = sorted((lp for lp in holes if lp is not mouth), key=lambda lp: vertices[lp, 0].mean())
    up = np.mean([disc[lp].mean(0) for lp in eyes], 0) - disc[mouth].mean(0)
    a = np.arctan2(up[0], up[1])  # rotate ``up`` onto +v
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    out = disc @ R.T
    if out[eyes[0]].mean(0)[0] > out[eyes[1]].mean(0)[0]:
        out[:, 0] *= -1
    return out


def face_chart_atlas(vertices: np.ndarray, triangles: np.ndarray, polygons: np.ndarray,
                     polygon_uv_hm08: np.ndarray, uv_hm08: np.ndarray, face_vertices: np.ndarray,
                     resolution: int = 1024, emphasis: float = FACE_EMPHASIS) -> Atlas:
    """The whole face (inside the oval) as one seamless chart (mean-value disc map), the rest of the
    head as its hm08 islands; packed by xatlas with the face chart ``emphasis`` times denser."""
    import xatlas

    from .template import boundary_loops, triangulate

    P = len(polygons)
    face_poly = face_vertices[np.where(polygons >= 0, polygons, polygons[:, :1])].all(1)
    # face chart: the face polygons as their own little mesh
    fp = polygons[face_poly]
    fv = np.unique(fp[fp >= 0])
    local = -np.ones(len(vertices), np.int64)
    local[fv] = np.arange(len(fv))
    fpl = np.where(fp >= 0, local[np.maximum(fp, 0)], -1)
    loops = boundary_loops(fpl)
    lengths = [np.linalg.norm(vertices[fv][np.roll(lp, -1)] - vertices[fv][lp], axis=1).sum() for lp in loops]
    outer = loops[int(np.argmax(lengths))]
    holes = [lp for k, lp in enumerate(loops) if k != int(np.argmax(lengths))]
    ftri, _ = triangulate(fpl)
    disc = upright(disc_parametrization(vertices[fv], ftri, outer, holes), vertices[fv], holes)

    # per-corner UV ids: face corners -> disc uv (ids 0..len(fv)-1), other corners -> hm08 vt ids
    used_hm = np.unique(polygon_uv_hm08[~face_poly][polygon_uv_hm08[~face_poly] >= 0])
    hm_local = -np.ones(len(uv_hm08), np.int64)
    hm_local[used_hm] = len(fv) + np.arange(len(used_hm))
    puv = -np.ones((P, 4), np.int64)
    puv[face_poly] = fpl
    rest = polygon_uv_hm08[~face_poly]
    puv[~face_poly] = np.where(rest >= 0, hm_local[np.maximum(rest, 0)], -1)
    uv_in = np.concatenate([disc, uv_hm08[used_hm]])
    # the 3D position of each UV id (for xatlas's texel density), face positions scaled up
    pos = np.zeros((len(uv_in), 3))
    for p in range(P):
        for k in range(4):
            if polygons[p, k] >= 0:
                pos[puv[p, k]] = vertices[polygons[p, k]]
    centre = vertices[fv].mean(0)
    pos[: len(fv)] = centre + (pos[: len(fv)] - centre) * emphasis
    tri_uv, _ = triangulate(puv)
    atlas = xatlas.Atlas()
    atlas.add_mesh(pos.astype(np.float32), tri_uv.astype(np.uint32), uvs=uv_in.astype(np.float32))
    chart = xatlas.ChartOptions()
    chart.use_input_mesh_uvs = True
    pack = xatlas.PackOptions()
    pack.resolution = resolution
    pack.padding = 4
    pack.bilinear = True
    pack.rotate_charts = False
    pack.rotate_charts_to_axis = False
    atlas.generate(chart_options=chart, pack_options=pack)
    vmapping, indices, uvs = atlas[0]
    # back to per-polygon corners: xatlas may split uv ids, so map through its triangles
    new_tri_uv = indices.astype(np.int64)
    out_puv = -np.ones((P, 4), np.int64)
    _, owner = triangulate(polygons)
    first = {}
    for t, p in enumerate(owner):
        first.setdefault(p, []).append(t)
    for p, ts in first.items():
        if len(ts) == 1:
            out_puv[p, :3] = new_tri_uv[ts[0]]
        else:  # (a, b, c) + (a, c, d)
            out_puv[p] = [new_tri_uv[ts[0], 0], new_tri_uv[ts[0], 1], new_tri_uv[ts[0], 2], new_tri_uv[ts[1], 2]]
    return Atlas(uvs.astype(np.float64), out_puv, "face-chart")
