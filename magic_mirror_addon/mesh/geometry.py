"""Per-triangle / per-vertex geometry and connectivity of triangle meshes (numpy + scipy.sparse).

Meshes are ``vertices (V, 3)`` and ``triangles (T, 3)`` int indices, counter-clockwise seen from
outside (Blender's convention), so the face normals point outward.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _cc


def _cross(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, np.float64)
    tri = np.asarray(triangles)
    return np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])


def triangle_areas(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(T,) triangle areas."""
    return 0.5 * np.linalg.norm(_cross(vertices, triangles), axis=1)


def face_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(T, 3) unit face normals (zero for degenerate triangles)."""
    n = _cross(vertices, triangles)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.maximum(length, 1e-30)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(V, 3) unit vertex normals, area-weighted average of the incident face normals."""
    tri = np.asarray(triangles)
    n = _cross(vertices, triangles)  # length = 2 * area: area weighting for free
    out = np.zeros((len(vertices), 3))
    for k in range(3):
        np.add.at(out, tri[:, k], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    dtype = np.float32 if np.asarray(vertices).dtype == np.float32 else np.float64
    return (out / np.maximum(length, 1e-30)).astype(dtype)


def edges(triangles: np.ndarray) -> np.ndarray:
    """(E, 2) unique undirected edges, each sorted (i < j)."""
    tri = np.asarray(triangles)
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def vertex_adjacency(triangles: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, V) symmetric 0/1 adjacency matrix of the mesh edges."""
    e = edges(triangles)
    ones = np.ones(len(e), np.float64)
    a = sp.coo_matrix((ones, (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    return (a + a.T).tocsr()


def connected_components(triangles: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """(count, labels (V,)) of the edge-connected components; isolated vertices get their own label."""
    n, labels = _cc(vertex_adjacency(triangles, n_vertices), directed=False)
    return int(n), labels.astype(np.int32)


def boundary_loops(polygons: np.ndarray) -> list[np.ndarray]:
    """Vertex index loops of the open boundaries (eye holes, mouth hole, neck), each in order.
    Cached by the polygons' contents: enrollment asks for the same head's holes a few dozen times
    (about 45 ms each); callers get their own copies."""
    polygons = np.ascontiguousarray(polygons)
    key = (polygons.shape, polygons.dtype.str, polygons.tobytes())
    loops = _BOUNDARY_LOOPS.get(key)
    if loops is None:
        loops = _boundary_loops(polygons)
        if len(_BOUNDARY_LOOPS) > 8:
            _BOUNDARY_LOOPS.clear()
        _BOUNDARY_LOOPS[key] = loops
    return [lp.copy() for lp in loops]


_BOUNDARY_LOOPS: dict[tuple, list[np.ndarray]] = {}


def _boundary_loops(polygons: np.ndarray) -> list[np.ndarray]:
    edges = []
    for q in polygons:
        q = q[q >= 0]
        edges += [(q[k], q[(k + 1) % len(q)]) for k in range(len(q))]
    count: dict[tuple[int, int], int] = {}
    for a, b in edges:
        key = (min(a, b), max(a, b))
        count[key] = count.get(key, 0) + 1
    nxt = {a: b for a, b in edges if count[(min(a, b), max(a, b))] == 1}
    loops, seen = [], set()
    for start in sorted(nxt):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        loops.append(np.array(loop))
    return loops
