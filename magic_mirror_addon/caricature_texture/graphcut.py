"""Per-texel view labelling by graph cut (paper, "Caricature Texture Map").

Energy over a graph of texels (nodes) and neighbouring pairs (edges):

    E(L) = sum_u DATA_WEIGHT * D(u, I_{L(u)}) + sum_{(u1, u2)} V(u1, u2, I_{L(u1)}, I_{L(u2)})

with the data term ``eq:viewsimilarity`` D(u, I_i) = 2 - ||n_i(u) - d_i|| (n the surface normal, d_i
the direction the camera of view i looks along; 0 when the surface faces the camera, 2 when it
faces away), weighted by 1.2 as in the paper, and the smoothness term ``eq:mathcingcost``
V = ||I_i(u1) - I_j(u1)|| + ||I_i(u2) - I_j(u2)|| (0 when i = j), colours normalised to [0, 1].
V is a metric in the labels (a sum of norms of differences), so alpha-expansion applies
(Boykov, Veksler and Zabih 2001); every expansion move is one s-t minimum cut, solved with the
Boykov-Kolmogorov algorithm of PyMaxflow. With two labels one cut is the global optimum.
"""

from __future__ import annotations

import numpy as np

DATA_WEIGHT = 1.2  # the paper's weight on eq:viewsimilarity
FORBIDDEN = 1e4  # data cost of a label whose view does not see the texel


def view_similarity_cost(normals: np.ndarray, directions: np.ndarray, seen: np.ndarray,
                         weight: float = DATA_WEIGHT) -> np.ndarray:
    """(n, L) data costs ``weight * (2 - ||n(u) - d_i||)`` (eq:viewsimilarity); FORBIDDEN where view
    i does not see texel u. normals (n, 3) unit; directions (L, 3) unit viewing directions of the
    cameras (from the camera into the scene); seen (L, n) bool."""
    n = np.asarray(normals, np.float32)
    d = np.asarray(directions, np.float32)
    dist = np.linalg.norm(n[:, None, :] - d[None, :, :], axis=2)  # (n, L)
    cost = weight * (2.0 - dist)
    return np.where(np.asarray(seen).T, cost, FORBIDDEN).astype(np.float64)


def matching_cost(colors: np.ndarray, edges: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(E,) eq:mathcingcost for each edge (u1, u2) with labels a at u1 and b at u2:
    ||I_a(u1) - I_b(u1)|| + ||I_a(u2) - I_b(u2)||. colors (L, n, C) in [0, 1]."""
    u1, u2 = edges[:, 0], edges[:, 1]
    d1 = np.linalg.norm(colors[a, u1] - colors[b, u1], axis=1)
    d2 = np.linalg.norm(colors[a, u2] - colors[b, u2], axis=1)
    return (d1 + d2).astype(np.float64)


class _PairCost:
    """eq:mathcingcost from a table of per-texel colour distances ||I_a(u) - I_b(u)|| (L, L, n):
    each evaluation is two lookups instead of four colour differences."""

    def __init__(self, colors: np.ndarray, edges: np.ndarray):
        c = np.asarray(colors, np.float32)
        n_labels, n = c.shape[:2]
        self.n = n
        self.table = np.zeros((n_labels, n_labels, n), np.float32)
        for a in range(n_labels):
            for b in range(a + 1, n_labels):
                self.table[a, b] = self.table[b, a] = np.linalg.norm(c[a] - c[b], axis=1)
        self.flat = self.table.reshape(-1)
        self.u1, self.u2 = edges[:, 0], edges[:, 1]

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        base = (a * self.table.shape[1] + b) * self.n
        return (self.flat[base + self.u1] + self.flat[base + self.u2]).astype(np.float64)


def labelling_energy(labels: np.ndarray, data: np.ndarray, edges: np.ndarray, colors: np.ndarray,
                     pair: "_PairCost | None" = None) -> float:
    """E(L) = sum of data costs + sum of eq:mathcingcost over the edges (0 where labels agree)."""
    labels = np.asarray(labels)
    e = float(data[np.arange(len(labels)), labels].sum())
    if len(edges):
        lp, lq = labels[edges[:, 0]], labels[edges[:, 1]]
        e += float((pair(lp, lq) if pair is not None else matching_cost(colors, edges, lp, lq)).sum())
    return e


def _expand(labels: np.ndarray, alpha: int, data: np.ndarray, edges: np.ndarray, pair: _PairCost) -> np.ndarray:
    """The best labelling within one alpha-expansion of ``labels`` (one minimum cut).

    Binary x_u = 1: u takes alpha; 0: u keeps its label. Per edge with A = V(L1, L2), B = V(L1, alpha),
    C = V(alpha, L2), D = V(alpha, alpha) = 0: E = A + (C - A) x1 + (D - C) x2 + (B + C - A - D)(1 - x1) x2
    (Kolmogorov and Zabih 2004); the last coefficient is >= 0 because V is a metric. Only texels
    that may switch (alpha allowed there, not already alpha) are graph nodes; an edge to a fixed
    texel is a unary term of the free one."""
    import maxflow

    free = (data[:, alpha] < FORBIDDEN) & (labels != alpha)
    ids = np.flatnonzero(free)
    if ids.size == 0:
        return labels
    local = -np.ones(len(labels), np.int64)
    local[ids] = np.arange(ids.size)
    u0 = data[ids, labels[ids]].copy()  # cost of keeping
    u1 = data[ids, alpha].copy()  # cost of switching
    g = maxflow.Graph[float](ids.size, max(len(edges), 1))
    nodes = g.add_nodes(ids.size)
    if len(edges):
        p, q = edges[:, 0], edges[:, 1]
        fp, fq = free[p], free[q]
        touch = fp | fq
        p, q, fp, fq = p[touch], q[touch], fp[touch], fq[touch]
        sub = _PairView(pair, touch)
        lp, lq = labels[p], labels[q]
        al = np.full(len(p), alpha)
        A, B, C = sub(lp, lq), sub(lp, al), sub(al, lq)
        both = fp & fq
        # both free: E = A + (C - A) x_p - C x_q + (B + C - A) (1 - x_p) x_q
        np.add.at(u1, local[p[both]], C[both] - A[both])
        np.add.at(u1, local[q[both]], -C[both])
        w = np.maximum(B[both] + C[both] - A[both], 0.0)  # >= 0 up to rounding (metric)
        keep = w > 0
        g.add_edges(nodes[local[p[both]][keep]], nodes[local[q[both]][keep]], w[keep], np.zeros(int(keep.sum())))
        only_p = fp & ~fq  # q keeps its label: E(x_p) = A (x_p = 0) or C (x_p = 1)
        np.add.at(u0, local[p[only_p]], A[only_p])
        np.add.at(u1, local[p[only_p]], C[only_p])
        only_q = fq & ~fp  # p keeps its label: E(x_q) = A or B
        np.add.at(u0, local[q[only_q]], A[only_q])
        np.add.at(u1, local[q[only_q]], B[only_q])
    m = np.minimum(u0, u1)
    # segment 1 (sink side) = x 1; a node pays its source capacity when it ends up on the sink side
    g.add_grid_tedges(nodes, u1 - m, u0 - m)
    g.maxflow()
    switch = g.get_grid_segments(nodes)
    out = labels.copy()
    out[ids[switch]] = alpha
    return out


class _PairView:
    """_PairCost restricted to a subset of the edges."""

    def __init__(self, pair: _PairCost, mask: np.ndarray):
        self.pair, self.u1, self.u2 = pair, pair.u1[mask], pair.u2[mask]

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        base = (a * self.pair.table.shape[1] + b) * self.pair.n
        return (self.pair.flat[base + self.u1] + self.pair.flat[base + self.u2]).astype(np.float64)


def binary_cut(data: np.ndarray, edges: np.ndarray, colors: np.ndarray) -> np.ndarray:
    """The global minimum of E(L) for two labels: one s-t cut with x_u = L(u) and, per edge, the
    symmetric eq:mathcingcost V(0, 1) = V(1, 0) as the capacity both ways."""
    import maxflow

    n = len(data)
    g = maxflow.Graph[float](n, max(len(edges), 1))
    nodes = g.add_nodes(n)
    if len(edges):
        m = matching_cost(colors, edges, np.zeros(len(edges), np.int64), np.ones(len(edges), np.int64))
        g.add_edges(nodes[edges[:, 0]], nodes[edges[:, 1]], m, m)
    low = np.minimum(data[:, 0], data[:, 1])
    g.add_grid_tedges(nodes, data[:, 1] - low, data[:, 0] - low)
    g.maxflow()
    return g.get_grid_segments(nodes).astype(np.int64)


def alpha_expansion(data: np.ndarray, edges: np.ndarray, colors: np.ndarray, labels: np.ndarray | None = None,
                    max_sweeps: int = 4) -> np.ndarray:
    """Minimise E(L) (module docstring) by alpha-expansion; (n,) int labels.

    data (n, L) costs; edges (E, 2) node pairs; colors (L, n, C) the views' colours at the nodes
    (normalised to [0, 1]). Starts from the per-texel best label (or ``labels``) and sweeps over all
    labels until no expansion lowers the energy. Two labels: one cut (``binary_cut``), the global optimum."""
    data = np.asarray(data, np.float64)
    edges = np.asarray(edges, np.int64).reshape(-1, 2)
    colors = np.asarray(colors, np.float32)
    n, n_labels = data.shape
    cur = np.argmin(data, axis=1) if labels is None else np.asarray(labels, np.int64).copy()
    if n == 0 or n_labels == 1:
        return cur
    if n_labels == 2:
        return binary_cut(data, edges, colors)
    pair = _PairCost(colors, edges)
    energy = labelling_energy(cur, data, edges, colors, pair)
    for _ in range(max_sweeps):
        improved = False
        for alpha in range(n_labels):
            cand = _expand(cur, alpha, data, edges, pair)
            e = labelling_energy(cand, data, edges, colors, pair)
            if e < energy - 1e-9 * max(1.0, abs(energy)):
                cur, energy, improved = cand, e, True
        if not improved:
            break
    return cur
