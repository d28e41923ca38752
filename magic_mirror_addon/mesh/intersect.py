"""Self-intersection and normal-flip checks for meshes of a fixed topology (numpy + scipy KD-tree).

A mesh self-intersects where one of its edges passes through a triangle that does not share a
vertex with it (every transversal triangle-triangle intersection contains such an edge-triangle
crossing). Candidates are the edge-triangle pairs whose bounding boxes overlap, found through a uniform hash
grid (sort and join, no Python loop); the test is Moller-Trumbore on the segment, vectorised.
"""

from __future__ import annotations

import numpy as np

from .geometry import edges as mesh_edges


class IntersectionChecker:
    """Edge-through-triangle self-intersection test for one topology, built once.

    ``ignore_pairs`` (vertex mask): an edge and a triangle whose vertices are all inside this mask
    are not tested (e.g. the inner lip roll, where lips press together by design)."""

    def __init__(self, triangles: np.ndarray, n_vertices: int, ignore: np.ndarray | None = None,
                 cell: float = 0.006, coarse: np.ndarray | None = None):
        self.triangles = np.asarray(triangles, np.int64)
        self.edges = mesh_edges(self.triangles).astype(np.int64)
        self.n_vertices = n_vertices
        self.ignore = np.zeros(n_vertices, bool) if ignore is None else np.asarray(ignore, bool)
        self._edge_ignored = self.ignore[self.edges].all(1)
        self._tri_ignored = self.ignore[self.triangles].all(1)
        self.cell = cell
        # coarse (V,) bool: a large, smooth region (scalp, neck) whose edges are not tested against
        # its own triangles; it is still tested against every other region
        c = np.zeros(n_vertices, bool) if coarse is None else np.asarray(coarse, bool)
        self._e_coarse = np.flatnonzero(c[self.edges].all(1))
        self._e_fine = np.flatnonzero(~c[self.edges].all(1))
        self._t_coarse = np.flatnonzero(c[self.triangles].all(1))
        self._t_fine = np.flatnonzero(~c[self.triangles].all(1))


    def intersecting(self, vertices: np.ndarray, moving: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(edge indices, triangle indices) of every edge that crosses a non-adjacent triangle.

        ``moving`` (V,) bool: only pairs with at least one moving element are tested, for a shape
        that differs from an already-checked clean one only at those vertices (an expression on a
        checked neutral): two elements that did not move cannot have started to cross."""
        v = np.asarray(vertices, np.float64)
        tri, e = self.triangles, self.edges
        p = v[tri]  # (T, 3, 3)
        a, b = v[e[:, 0]], v[e[:, 1]]
        elo, ehi, tlo, thi = np.minimum(a, b), np.maximum(a, b), p.min(1), p.max(1)
        pe, pt = [], []
        groups = ((self._e_fine, np.arange(len(tri))), (self._e_coarse, self._t_fine))
        if moving is not None:
            mv = np.asarray(moving, bool)
            em, tm = mv[e].any(1), mv[tri].any(1)
            me, mt = np.flatnonzero(em), np.flatnonzero(tm)
            groups = ((me, np.arange(len(tri))), (np.flatnonzero(~em), mt))
        for es, ts in groups:
            if len(es) and len(ts):
                i, j = _candidate_pairs(elo[es], ehi[es], tlo[ts], thi[ts], self.cell)
                pe.append(es[i])
                pt.append(ts[j])
        if not pe:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        ei, ti = np.concatenate(pe), np.concatenate(pt)
        # adjacency: the edge shares a vertex with the triangle
        te = tri[ti]
        adj = (te == e[ei, 0:1]).any(1) | (te == e[ei, 1:2]).any(1)
        skip = adj | (self._edge_ignored[ei] & self._tri_ignored[ti])
        ei, ti = ei[~skip], ti[~skip]
        if ei.size == 0:
            return ei, ti
        hit = segment_hits_triangle(a[ei], b[ei], p[ti, 0], p[ti, 1], p[ti, 2])
        return ei[hit], ti[hit]

    def count(self, vertices: np.ndarray, moving: np.ndarray | None = None) -> int:
        return int(len(self.intersecting(vertices, moving)[0]))

    def intersecting_vertices(self, vertices: np.ndarray) -> np.ndarray:
        """(V,) bool: vertices of every crossing edge and crossed triangle."""
        ei, ti = self.intersecting(vertices)
        out = np.zeros(self.n_vertices, bool)
        out[self.edges[ei].ravel()] = True
        out[self.triangles[ti].ravel()] = True
        return out


def _cells(lo: np.ndarray, hi: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(element, lower-face flags, cell key) for every grid cell of size h that each AABB
    touches; bit k of the flags is set where the cell is the element's first one along axis k."""
    c0 = np.floor(lo / h).astype(np.int64)
    c1 = np.floor(hi / h).astype(np.int64)
    ext = c1 - c0 + 1  # (N, 3)
    n = ext.prod(1)
    elem = np.repeat(np.arange(len(lo)), n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    ex, ey = ext[elem, 0], ext[elem, 1]
    kx, ky, kz = k % ex, (k // ex) % ey, k // (ex * ey)
    flags = (kx == 0).astype(np.uint8) | ((ky == 0).astype(np.uint8) << 1) | ((kz == 0).astype(np.uint8) << 2)
    c = c0[elem] + np.stack([kx, ky, kz], 1)
    return elem, flags, _key(c)


def _key(c: np.ndarray) -> np.ndarray:
    c = c + (1 << 20)
    return c[:, 0] * (1 << 42) + c[:, 1] * (1 << 21) + c[:, 2]


def _ragged_join(ka: np.ndarray, kb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (i, j) with ka[i] == kb[j]."""
    order = np.argsort(kb, kind="stable")
    sb = kb[order]
    lo = np.searchsorted(sb, ka, "left")
    cnt = np.searchsorted(sb, ka, "right") - lo
    i = np.repeat(np.arange(len(ka)), cnt)
    j = order[np.repeat(lo, cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
    return i, j


def _join_pairs(elo, ehi, tlo, thi, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(edge, triangle) pairs whose bounding boxes overlap, through a uniform hash grid. A pair met
    in several cells is kept only in the cell holding the lower corner of the boxes' overlap."""
    if len(elo) == 0 or len(tlo) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ee, ef, ek = _cells(elo, ehi, cell)
    te, tf, tk = _cells(tlo, thi, cell)
    i, j = _ragged_join(ek, tk)
    # the pair's first common cell along an axis is the later of the two elements' first cells:
    # there one of the two is at its own first cell
    first = (ef[i] | tf[j]) == 7
    ei, ti = ee[i[first]], te[j[first]]
    ok = np.all((elo[ei] <= thi[ti]) & (tlo[ti] <= ehi[ei]), axis=1)
    return ei[ok], ti[ok]


def _candidate_pairs(elo, ehi, tlo, thi, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Two grids: small elements against small ones in cells of ``cell``, every pair with a large
    element (box diagonal over 2 cells: scalp, neck) in cells 4x larger, so that a large triangle
    never spreads over hundreds of small cells."""
    es = np.linalg.norm(ehi - elo, axis=1) <= 2 * cell
    ts = np.linalg.norm(thi - tlo, axis=1) <= 2 * cell
    out_e, out_t = [], []
    for em, tm, c in ((es, ts, cell), (es, ~ts, 4 * cell), (~es, np.ones_like(ts), 4 * cell)):
        ie, it = np.flatnonzero(em), np.flatnonzero(tm)
        a, b = _join_pairs(elo[ie], ehi[ie], tlo[it], thi[it], c)
        out_e.append(ie[a])
        out_t.append(it[b])
    return np.concatenate(out_e), np.concatenate(out_t)


def segment_hits_triangle(a, b, p0, p1, p2, eps: float = 1e-12) -> np.ndarray:
    """(N,) bool: segment a-b crosses triangle (p0, p1, p2) in its interior (Moller-Trumbore)."""
    d = b - a
    e1, e2 = p1 - p0, p2 - p0
    h = np.cross(d, e2)
    det = (e1 * h).sum(1)
    ok = np.abs(det) > eps * np.linalg.norm(d, axis=1) * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = a - p0
    u = (s * h).sum(1) * inv
    q = np.cross(s, e1)
    w = (d * q).sum(1) * inv
    t = (e2 * q).sum(1) * inv
    return ok & (u > 0) & (w > 0) & (u + w < 1) & (t > 0) & (t < 1)


def normal_flips(vertices: np.ndarray, reference: np.ndarray, triangles: np.ndarray) -> int:
    """Triangles whose normal turned by more than 90 degrees from the reference mesh's."""
    tri = np.asarray(triangles)

    def cross(v):
        v = np.asarray(v, np.float64)
        return np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])

    return int(((cross(vertices) * cross(reference)).sum(1) < 0).sum())


def min_area_ratio(vertices: np.ndarray, reference: np.ndarray, triangles: np.ndarray) -> float:
    tri = np.asarray(triangles)

    def area(v):
        v = np.asarray(v, np.float64)
        return np.linalg.norm(np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]]), axis=1)

    ref = area(reference)
    return float((area(vertices) / np.maximum(ref, 1e-20)).min())
