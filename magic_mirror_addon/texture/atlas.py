"""Texel neighbourhoods of the UV atlas: grid neighbours inside a chart, the texel pairs that are
neighbours on the surface across a UV chart boundary, and the mirror texel of every texel.

Texel convention as in photo.py: texel (row i, column j) of an S x S texture is UV
((j + 0.5) / S, 1 - (i + 0.5) / S).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from .photo import uv_raster


def _key(*arrays, size: int) -> str:
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return f"{h.hexdigest()}-{size}"


@dataclass
class TexelGraph:
    """Covered texels of an atlas at one size as graph nodes, with their neighbour pairs."""
    size: int
    texels: np.ndarray  # (n,) flat texel index (row * S + col) of each node, increasing
    node: np.ndarray  # (S * S,) node of each texel, -1 where no triangle covers it
    edges: np.ndarray  # (E, 2) node pairs: 4-neighbours in the grid, both covered
    seams: np.ndarray  # (P, 2) node pairs neighbouring on the surface across a chart boundary

    @property
    def n(self) -> int:
        return len(self.texels)


def grid_edges(node: np.ndarray, size: int) -> np.ndarray:
    """(E, 2) node pairs of horizontally and vertically adjacent covered texels."""
    grid = node.reshape(size, size)
    pairs = []
    for a, b in ((grid[:, :-1], grid[:, 1:]), (grid[:-1, :], grid[1:, :])):
        ok = (a >= 0) & (b >= 0)
        pairs.append(np.stack([a[ok], b[ok]], 1))
    return np.concatenate(pairs).astype(np.int64)


def chart_seam_pairs(triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray, size: int,
                     node: np.ndarray) -> np.ndarray:
    """(P, 2) node pairs on the two sides of every mesh edge that is cut by the UV atlas (its two
    triangles give it different UV segments): sample points along the edge, step half a texel
    into each triangle, take the covered texel there on both sides."""
    tri = np.asarray(triangles, np.int64)
    tuv = np.asarray(triangle_uv, np.int64)
    uv = np.asarray(uv, np.float64)
    # every directed triangle edge (a, b) with its UV corners and the opposite corner
    t_idx = np.repeat(np.arange(len(tri)), 3)
    k = np.tile(np.arange(3), len(tri))
    a, b = tri[t_idx, k], tri[t_idx, (k + 1) % 3]
    ua, ub, uo = tuv[t_idx, k], tuv[t_idx, (k + 1) % 3], tuv[t_idx, (k + 2) % 3]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * (tri.max() + 1) + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    counts = np.diff(np.r_[first, len(ks)])
    pairs_i = order[first[counts == 2]]
    pairs_j = order[first[counts == 2] + 1]
    # same mesh edge; cut when the UV corners differ (match corners by vertex, not by direction)
    i_a_uv = ua[pairs_i]
    i_b_uv = ub[pairs_i]
    same_dir = a[pairs_j] == a[pairs_i]
    j_a_uv = np.where(same_dir, ua[pairs_j], ub[pairs_j])
    j_b_uv = np.where(same_dir, ub[pairs_j], ua[pairs_j])
    cut = ~((i_a_uv == j_a_uv) & (i_b_uv == j_b_uv))
    if not cut.any():
        return np.zeros((0, 2), np.int64)
    pi, pj = pairs_i[cut], pairs_j[cut]
    A1, B1, O1 = uv[i_a_uv[cut]], uv[i_b_uv[cut]], uv[uo[pi]]
    A2, B2, O2 = uv[j_a_uv[cut]], uv[j_b_uv[cut]], uv[uo[pj]]

    def px(p):  # UV -> texel (col, row) coordinates
        return np.stack([p[..., 0] * size - 0.5, (1.0 - p[..., 1]) * size - 0.5], -1)

    A1, B1, O1, A2, B2, O2 = map(px, (A1, B1, O1, A2, B2, O2))
    length = np.maximum(np.linalg.norm(B1 - A1, axis=1), np.linalg.norm(B2 - A2, axis=1))
    steps = np.maximum(2, np.ceil(length * 1.5).astype(np.int64))
    e_idx = np.repeat(np.arange(len(steps)), steps)
    offs = np.concatenate([(np.arange(s) + 0.5) / s for s in steps])[:, None]
    out = []
    sides = []
    for A, B, O in ((A1, B1, O1), (A2, B2, O2)):
        p = A[e_idx] + offs * (B[e_idx] - A[e_idx])
        inward = O[e_idx] - p
        inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-12)
        q = p + 0.5 * inward
        col = np.clip(np.rint(q[:, 0]), 0, size - 1).astype(np.int64)
        row = np.clip(np.rint(q[:, 1]), 0, size - 1).astype(np.int64)
        sides.append(node[row * size + col])
    out = np.stack(sides, 1)
    out = out[(out[:, 0] >= 0) & (out[:, 1] >= 0) & (out[:, 0] != out[:, 1])]
    out = np.sort(out, axis=1)
    return np.unique(out, axis=0) if len(out) else out.reshape(0, 2)


_GRAPHS: dict[str, TexelGraph] = {}


def texel_graph(triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray, size: int) -> TexelGraph:
    """The atlas's texel graph at ``size`` (cached)."""
    key = _key(triangles, uv, triangle_uv, size=size)
    hit = _GRAPHS.get(key)
    if hit is not None:
        return hit
    raster = uv_raster(uv, triangle_uv, size)
    node = -np.ones(size * size, np.int64)
    node[raster.texels] = np.arange(len(raster.texels))
    g = TexelGraph(size, raster.texels, node, grid_edges(node, size),
                   chart_seam_pairs(triangles, uv, triangle_uv, size, node))
    if len(_GRAPHS) > 6:
        _GRAPHS.pop(next(iter(_GRAPHS)))
    _GRAPHS[key] = g
    return g


_MIRRORS: dict[str, np.ndarray] = {}


def mirror_texel_coords(vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray,
                        mirror: np.ndarray, size: int) -> np.ndarray:
    """(M, 2) float32 texel (col, row) coordinates of the mirror image of every covered texel
    (``uv_raster(...).texels`` order); NaN where the mirror point lies on no triangle.

    The texel's point sum_k b_k v_k on its triangle maps to sum_k b_k v_mirror(k) (``mirror``: the
    head's left/right vertex involution, exact on a symmetric ``vertices`` such as the template
    head). That point lies on the mirror triangle when the triangulation is symmetric, else on the
    other half of the mirrored quad: the triangle among the candidates whose barycentrics of the
    point are the least negative is taken, and its UV corners give the coordinates."""
    key = _key(vertices, triangles, uv, triangle_uv, mirror, size=size)
    hit = _MIRRORS.get(key)
    if hit is not None:
        return hit
    v = np.asarray(vertices, np.float64)
    tri = np.asarray(triangles, np.int64)
    tuv = np.asarray(triangle_uv, np.int64)
    uvs = np.asarray(uv, np.float64)
    m = np.asarray(mirror, np.int64)
    # candidate triangles: those sharing >= 2 vertices with the mirrored triangle
    mt = m[tri]
    vert_tris: dict[int, list[int]] = {}
    for t, (a, b, c) in enumerate(tri):
        for x in (a, b, c):
            vert_tris.setdefault(int(x), []).append(t)
    cand = -np.ones((len(tri), 4), np.int64)
    for t in range(len(tri)):
        counts: dict[int, int] = {}
        for x in mt[t]:
            for s in vert_tris.get(int(x), ()):
                counts[s] = counts.get(s, 0) + 1
        best = sorted((c for c in counts.items() if c[1] >= 2), key=lambda c: -c[1])[:4]
        for j, (s, _) in enumerate(best):
            cand[t, j] = s
    # per (triangle, candidate): the 3x3 map from the texel's barycentrics b in its triangle to the
    # barycentrics of its mirror point in the candidate (least squares in the candidate's plane)
    tc = np.arange(len(tri))
    M = np.zeros((len(tri), 4, 3, 3))
    U = np.zeros((len(tri), 4, 3, 2))
    for j in range(4):
        s_j = np.maximum(cand[:, j], 0)
        C = v[tri[s_j]]  # (T, 3, 3) candidate corners
        P = v[mt[tc]]  # (T, 3, 3) mirrored corners of the texel's triangle
        E = np.stack([C[:, 1] - C[:, 0], C[:, 2] - C[:, 0]], 2)  # (T, 3, 2)
        G = np.einsum("tci,tcj->tij", E, E)
        det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] ** 2
        det = np.where(np.abs(det) > 1e-30, det, 1e-30)
        Ginv = np.stack([np.stack([G[:, 1, 1], -G[:, 0, 1]], 1), np.stack([-G[:, 0, 1], G[:, 0, 0]], 1)], 1) / det[:, None, None]
        N = np.einsum("tij,tcj,tkc->tik", Ginv, E, P - C[:, 0:1, :])  # (T, 2, 3): b'_{1,2} = N b
        M[:, j, 0] = 1.0 - N[:, 0] - N[:, 1]
        M[:, j, 1:] = N
        U[:, j] = uvs[tuv[s_j]]
    M[cand < 0] = np.nan
    raster = uv_raster(uv, triangle_uv, size)
    coords = np.full((len(raster.texels), 2), np.nan, np.float32)
    chunk = 1 << 19
    for a in range(0, len(raster.texels), chunk):
        t_of = raster.triangle[a:a + chunk].astype(np.int64)
        b = raster.barycentric[a:a + chunk].astype(np.float64)
        bp = np.einsum("mjik,mk->mji", M[t_of], b)  # (m, 4, 3)
        score = np.nan_to_num(bp.min(2), nan=-np.inf)
        j = np.argmax(score, 1)
        sel = bp[np.arange(len(j)), j]
        found = score[np.arange(len(j)), j] > -0.25
        sel = np.clip(np.nan_to_num(sel), 0.0, None)
        sel /= np.maximum(sel.sum(1, keepdims=True), 1e-12)
        uvp = np.einsum("mk,mkc->mc", sel, U[t_of, j])
        c = np.stack([uvp[:, 0] * size - 0.5, (1.0 - uvp[:, 1]) * size - 0.5], 1).astype(np.float32)
        c[~found] = np.nan
        coords[a:a + chunk] = c
    if len(_MIRRORS) > 4:
        _MIRRORS.pop(next(iter(_MIRRORS)))
    _MIRRORS[key] = coords
    return coords
