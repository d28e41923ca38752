"""Mesh hierarchy for the translator's mesh VAEs: coarser vertex sets, their graphs, spiral
neighbourhoods and the down / up sampling matrices between levels (CoMA-style, 3260 -> 815 -> 204 -> 51 -> 13).

Each coarser level keeps a farthest-point subset of the finer level's vertices; every finer vertex
belongs to the Voronoi cell (graph distance) of its nearest kept vertex. Down-sampling averages a cell,
up-sampling interpolates a finer vertex from the three nearest kept vertices among its cell and the
cells next to it (inverse-distance weights). Two kept vertices are neighbours where their cells touch.
A spiral (SpiralNet++) of a vertex lists the vertex, then its graph rings, each ring ordered by angle
about the vertex normal starting from the direction of +Z: one fixed ordering per vertex, shared by
every mesh of the topology.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

SPIRAL_LENGTH = 9
FACTORS = (4, 4, 4, 4)


@dataclass
class Hierarchy:
    positions: list[np.ndarray]  # per level (V_l, 3) float32 template positions
    spirals: list[np.ndarray]  # per level (V_l, L) int32
    down: list[sp.csr_matrix]  # level l -> l+1: (V_{l+1}, V_l)
    up: list[sp.csr_matrix]  # level l+1 -> l: (V_l, V_{l+1})

    @property
    def sizes(self) -> list[int]:
        return [len(p) for p in self.positions]

    def to_arrays(self, prefix: str = "h_") -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {f"{prefix}levels": np.array(len(self.positions), np.int32)}
        for i, (p, s) in enumerate(zip(self.positions, self.spirals)):
            out[f"{prefix}pos{i}"] = p.astype(np.float32)
            out[f"{prefix}spiral{i}"] = s.astype(np.int32)
        for name, mats in (("down", self.down), ("up", self.up)):
            for i, m in enumerate(mats):
                m = m.tocsr()
                out[f"{prefix}{name}{i}_data"] = m.data.astype(np.float32)
                out[f"{prefix}{name}{i}_indices"] = m.indices.astype(np.int32)
                out[f"{prefix}{name}{i}_indptr"] = m.indptr.astype(np.int32)
                out[f"{prefix}{name}{i}_shape"] = np.array(m.shape, np.int32)
        return out

    @staticmethod
    def from_arrays(a: dict[str, np.ndarray], prefix: str = "h_") -> "Hierarchy":
        n = int(a[f"{prefix}levels"])

        def mat(name: str, i: int) -> sp.csr_matrix:
            return sp.csr_matrix((a[f"{prefix}{name}{i}_data"], a[f"{prefix}{name}{i}_indices"],
                                  a[f"{prefix}{name}{i}_indptr"]), shape=tuple(a[f"{prefix}{name}{i}_shape"]))

        return Hierarchy([a[f"{prefix}pos{i}"] for i in range(n)], [a[f"{prefix}spiral{i}"] for i in range(n)],
                         [mat("down", i) for i in range(n - 1)], [mat("up", i) for i in range(n - 1)])


def mesh_adjacency(n: int, triangles: np.ndarray) -> sp.csr_matrix:
    t = np.asarray(triangles)
    i = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    j = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
    a = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(np.float64)
    a.setdiag(0)
    a.eliminate_zeros()
    return a.tocsr()


def _weighted(adj: sp.csr_matrix, pos: np.ndarray) -> sp.csr_matrix:
    c = adj.tocoo()
    w = np.linalg.norm(pos[c.row] - pos[c.col], axis=1) + 1e-9
    return sp.csr_matrix((w, (c.row, c.col)), shape=adj.shape)


def farthest_points(pos: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """k vertex indices by Euclidean farthest-point sampling (deterministic from ``start``)."""
    chosen = [start]
    d = np.linalg.norm(pos - pos[start], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(pos - pos[i], axis=1))
    return np.array(sorted(chosen), np.int64)


def _normals(pos: np.ndarray, adj: sp.csr_matrix) -> np.ndarray:
    centre = pos.mean(0)
    out = np.zeros_like(pos)
    for i in range(len(pos)):
        nb = adj.indices[adj.indptr[i]:adj.indptr[i + 1]]
        q = pos[np.concatenate([[i], nb])] - pos[i]
        _, _, vt = np.linalg.svd(q - q.mean(0), full_matrices=False)
        n = vt[-1]
        out[i] = n if np.dot(n, pos[i] - centre) >= 0 else -n
    return out


def spirals(pos: np.ndarray, adj: sp.csr_matrix, length: int = SPIRAL_LENGTH) -> np.ndarray:
    """(V, length) spiral neighbourhoods: the vertex, then its BFS rings ordered by angle."""
    normals = _normals(pos, adj)
    hops = dijkstra(adj, unweighted=True, limit=4)
    out = np.zeros((len(pos), length), np.int64)
    for i in range(len(pos)):
        n = normals[i]
        ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([0.0, -1.0, 0.0])
        a = ref - n * np.dot(ref, n)
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        seq = [i]
        for r in range(1, 5):
            ring = np.nonzero(hops[i] == r)[0]
            d = pos[ring] - pos[i]
            ang = np.mod(np.arctan2(d @ b, d @ a), 2 * np.pi)
            seq.extend(ring[np.argsort(ang, kind="stable")].tolist())
            if len(seq) >= length:
                break
        seq = (seq + [i] * length)[:length]
        out[i] = seq
    return out.astype(np.int32)


def build_hierarchy(vertices: np.ndarray, triangles: np.ndarray, factors: tuple[int, ...] = FACTORS,
                    length: int = SPIRAL_LENGTH) -> Hierarchy:
    pos = np.asarray(vertices, np.float64)
    adj = mesh_adjacency(len(pos), triangles)
    positions, spiral_list, downs, ups = [pos.astype(np.float32)], [spirals(pos, adj, length)], [], []
    for f in factors:
        n = len(pos)
        keep = farthest_points(pos, int(np.ceil(n / f)))
        w = _weighted(adj, pos)
        _, _, src = dijkstra(w, indices=keep, min_only=True, return_predecessors=True)
        label = np.searchsorted(keep, src)  # cell (index into keep) of every finer vertex
        m = len(keep)
        cnt = np.bincount(label, minlength=m).astype(np.float64)
        down = sp.csr_matrix((1.0 / cnt[label], (label, np.arange(n))), shape=(m, n))
        c = adj.tocoo()
        cross = label[c.row] != label[c.col]
        cadj = sp.coo_matrix((np.ones(cross.sum()), (label[c.row][cross], label[c.col][cross])), shape=(m, m))
        cadj = ((cadj + cadj.T) > 0).astype(np.float64).tocsr()
        cpos = pos[keep]
        rows, cols, vals = [], [], []
        for v in range(n):
            cand = np.concatenate([[label[v]], cadj.indices[cadj.indptr[label[v]]:cadj.indptr[label[v] + 1]]])
            d = np.linalg.norm(cpos[cand] - pos[v], axis=1)
            o = np.argsort(d)[:3]
            if d[o[0]] < 1e-9:
                rows.append(v), cols.append(cand[o[0]]), vals.append(1.0)
                continue
            wt = 1.0 / d[o]
            wt /= wt.sum()
            rows.extend([v] * len(o)), cols.extend(cand[o].tolist()), vals.extend(wt.tolist())
        up = sp.csr_matrix((vals, (rows, cols)), shape=(n, m))
        downs.append(down.astype(np.float32))
        ups.append(up.astype(np.float32))
        pos, adj = cpos, cadj
        positions.append(pos.astype(np.float32))
        spiral_list.append(spirals(pos, adj, length))
    return Hierarchy(positions, spiral_list, downs, ups)
