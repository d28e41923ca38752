"""Poisson integration of a labelled composite (Perez et al. 2003, as the paper's last step of
"Caricature Texture Map"): one sparse linear solve in the gradient domain.

Unknown colours f over the texel graph minimise

    sum_{(p, q) in edges and seams} (f_p - f_q - g_pq)^2 + screen * sum_p (f_p - a_p)^2

where g_pq is the gradient of the source chosen at p and q (the mean of both sources' gradients
across a label boundary, so the jump between two views is not part of the guidance), the seam
pairs are texels that are neighbours on the surface across a UV chart boundary (their target is
the sources' own difference between the two, so the charts meet without a seam), and a_p is the
composite (a weak screening term: it fixes the free constant of a pure Poisson problem and keeps
the correction local to about 1 / sqrt(screen) texels). The normal equations (B^T B + screen I) f
= B^T g + screen a are sparse symmetric positive definite; one factorization serves the three
colour channels.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu


def guidance(sources: np.ndarray, valid: np.ndarray, labels: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E, C) target differences f_p - f_q: the gradient of the labelled source, averaged over the
    two labels across a boundary (each where its source is valid at both texels)."""
    p, q = edges[:, 0], edges[:, 1]
    lp, lq = labels[p], labels[q]
    gp = sources[lp, p] - sources[lp, q]
    gq = sources[lq, p] - sources[lq, q]
    vp = (valid[lp, p] & valid[lp, q]).astype(np.float32)[:, None]
    vq = (valid[lq, p] & valid[lq, q]).astype(np.float32)[:, None]
    den = vp + vq
    return np.where(den > 0, (vp * gp + vq * gq) / np.maximum(den, 1.0), 0.0).astype(np.float64)


def solve_screened_poisson(n: int, edges: np.ndarray, targets: np.ndarray, anchor: np.ndarray,
                           screen: float, edge_weights: np.ndarray | None = None) -> np.ndarray:
    """(n, C) minimiser of sum_e w_e (f_p - f_q - t_e)^2 + screen sum_p (f_p - anchor_p)^2."""
    e = len(edges)
    w = np.ones(e) if edge_weights is None else np.asarray(edge_weights, np.float64)
    rows = np.repeat(np.arange(e), 2)
    cols = edges.reshape(-1)
    vals = np.tile([1.0, -1.0], e)
    B = sp.csr_matrix((vals, (rows, cols)), shape=(e, n))
    W = sp.diags(w)
    A = (B.T @ W @ B + screen * sp.identity(n, format="csr")).tocsc()
    rhs = B.T @ (w[:, None] * targets) + screen * np.asarray(anchor, np.float64)
    lu = splu(A, permc_spec="MMD_AT_PLUS_A")
    return np.stack([lu.solve(np.ascontiguousarray(rhs[:, c])) for c in range(rhs.shape[1])], 1)


def poisson_integrate(sources: np.ndarray, valid: np.ndarray, labels: np.ndarray, edges: np.ndarray,
                      seams: np.ndarray | None = None, screen: float = 1e-3) -> np.ndarray:
    """(n, C) float64 colours integrating the labelled sources' gradients (module docstring).

    sources (K, n, C) colours of each source at every node; valid (K, n) bool where a source has a
    colour; labels (n,) the source of every node (valid there); edges (E, 2) grid neighbours;
    seams (P, 2) surface neighbours across chart boundaries."""
    sources = np.asarray(sources, np.float64)
    valid = np.asarray(valid, bool)
    labels = np.asarray(labels, np.int64)
    n = sources.shape[1]
    if not valid[labels, np.arange(n)].all():
        raise ValueError("every node's label must be a source that is valid there")
    anchor = sources[labels, np.arange(n)]
    all_edges = np.concatenate([edges, seams]) if seams is not None and len(seams) else edges
    return solve_screened_poisson(n, all_edges, guidance(sources, valid, labels, all_edges), anchor, screen)
