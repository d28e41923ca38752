"""Cotangent Laplacian, per-triangle gradient operator and Laplacian surface editing.

The refinement stage of the paper ("Blendshape Construction", after ``eq:bundle``) deforms the
coarse mesh onto the bundle-adjusted point cloud "using a Laplacian deformation algorithm"
(Botsch & Sorkine 2008, "On linear variational surface deformation methods"). ``LaplacianDeformer``
is that linear method: keep the differential coordinates ``L x0`` while pulling handle vertices to
target positions, prefactorized once so that every new set of targets costs one back-substitution.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..threads import bounded
from .geometry import connected_components


def cotangent_laplacian(vertices: np.ndarray, triangles: np.ndarray) -> sp.csr_matrix:
    """(V, V) symmetric positive semi-definite cotangent Laplacian ("stiffness" matrix).

    ``L[i, j] = -(cot a_ij + cot b_ij) / 2`` for an edge (i, j) with opposite angles a, b and
    ``L[i, i] = -sum_j L[i, j]``; equal to ``G.T @ diag(area) @ G`` with ``G`` from
    :func:`gradient_operator` (the Dirichlet energy of piecewise-linear functions). Not divided by
    vertex areas, so it is dimensionless and the same for a mesh and a scaled copy of it.
    Degenerate triangles contribute nothing.
    """
    v = np.asarray(vertices, np.float64)
    tri = np.asarray(triangles, np.int64)
    n = len(v)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = tri[:, (k + 1) % 3], tri[:, (k + 2) % 3], tri[:, k]  # edge (i, j) opposite o
        a, b = v[i] - v[o], v[j] - v[o]
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        ok = cross > 1e-20 * np.maximum((a * a).sum(1) * (b * b).sum(1), 1e-300) ** 0.5
        cot = np.where(ok, (a * b).sum(1) / np.where(ok, cross, 1.0), 0.0)
        w = -0.5 * cot
        rows += [i, j]
        cols += [j, i]
        vals += [w, w]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    off = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    diag = -np.asarray(off.sum(axis=1)).ravel()
    return (off + sp.diags(diag)).tocsr()


def gradient_operator(vertices: np.ndarray, triangles: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """``(G (3T, V), areas (T,))``: ``(G @ f)[3t:3t+3]`` is the 3D gradient on triangle t of the
    piecewise-linear function with vertex values f.

    The hat function of corner i has gradient ``n x e_i / (2 A)`` with ``e_i`` the opposite edge
    (counter-clockwise) and n the unit normal. For a vector field (V, 3) ``G @ X`` stacks the
    Jacobians: ``(G @ X).reshape(T, 3, 3)[t].T`` is the 3x3 Jacobian of X on triangle t
    (rows: output coordinate, columns: spatial direction); for X = vertices it is the projector
    onto the triangle's plane. Degenerate triangles get zero rows and zero area.
    """
    v = np.asarray(vertices, np.float64)
    tri = np.asarray(triangles, np.int64)
    t_count = len(tri)
    p0, p1, p2 = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    cross = np.cross(p1 - p0, p2 - p0)
    double_area = np.linalg.norm(cross, axis=1)
    ok = double_area > 1e-20
    normal = cross / np.where(ok, double_area, 1.0)[:, None]
    scale = np.where(ok, 1.0 / np.where(ok, double_area, 1.0), 0.0)[:, None]  # 1 / (2A)
    grads = [np.cross(normal, p2 - p1) * scale, np.cross(normal, p0 - p2) * scale, np.cross(normal, p1 - p0) * scale]
    rows = (3 * np.arange(t_count)[:, None] + np.arange(3)[None, :])  # (T, 3): x, y, z rows
    r, c, d = [], [], []
    for k in range(3):
        r.append(rows.ravel())
        c.append(np.repeat(tri[:, k], 3))
        d.append(grads[k].ravel())
    g = sp.coo_matrix((np.concatenate(d), (np.concatenate(r), np.concatenate(c))), shape=(3 * t_count, len(v)))
    return g.tocsr(), np.where(ok, 0.5 * double_area, 0.0)


def factorize_spd(a: sp.spmatrix):
    """Sparse LU of a symmetric positive definite matrix, ``.solve(b)`` for (n,) or (n, k) b.

    No CHOLMOD in our environment; SuperLU in symmetric mode (minimum-degree ordering of A + A^T,
    diagonal pivots only, which an SPD matrix allows) is the fastest scipy option: on the
    3,260-vertex head's L^T L 18 ms against 240 ms for the default partial pivoting."""
    return spla.splu(sp.csc_matrix(a), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options=dict(SymmetricMode=True))


class LaplacianDeformer:
    """Laplacian surface editing with soft handles, factorized once.

    Minimises ``||L x - L x0||^2 + sum_h w_h ||x_h - p_h||^2 + eps ||x - x0||^2`` over x, with L the
    cotangent Laplacian of the rest mesh ``x0 = vertices`` (Botsch & Sorkine 2008, eq. for
    "Laplacian surface editing" with soft constraints). The tiny ``eps`` term (relative 1e-9) is
    applied only to connected components without any handle, which then stay where they are; the
    rest is solved exactly.
    Written in the displacement ``d = x - x0`` the normal equations are
    ``(L^T L + W + eps I) d = W (p - x0_h)``; the matrix is factorized in the constructor.

    ``handle_weight``: scalar or (H,) per handle; relative to the (dimensionless) Laplacian rows,
    so 1 is "as important as the shape of one vertex's neighbourhood" and 1e3+ is nearly hard.
    Repeated handle indices add up.
    """

    @bounded
    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, handle_indices: np.ndarray,
                 handle_weight: float | np.ndarray = 1.0, laplacian: sp.spmatrix | None = None):
        self.rest = np.asarray(vertices)
        x0 = self.rest.astype(np.float64)
        n = len(x0)
        self.handle_indices = np.asarray(handle_indices, np.int64).ravel()
        if self.handle_indices.size and (self.handle_indices.min() < 0 or self.handle_indices.max() >= n):
            raise ValueError(f"handle indices must be in [0, {n}); "
                             f"got {self.handle_indices.min()}..{self.handle_indices.max()}")
        w = np.broadcast_to(np.asarray(handle_weight, np.float64), self.handle_indices.shape).copy()
        if np.any(w < 0):
            raise ValueError("handle weights must be >= 0")
        self.handle_weights = w
        lap = cotangent_laplacian(x0, triangles) if laplacian is None else sp.csr_matrix(laplacian)
        self.laplacian = lap
        ltl = (lap.T @ lap).tocsr()
        diag_w = np.zeros(n)
        np.add.at(diag_w, self.handle_indices, w)
        _, labels = connected_components(triangles, n)
        anchored = np.zeros(labels.max() + 1, bool)
        anchored[labels[self.handle_indices[w > 0]]] = True
        eps = 1e-9 * max(float(ltl.diagonal().mean()), 1e-12)
        self._lu = factorize_spd(ltl + sp.diags(diag_w + np.where(anchored[labels], 0.0, eps)))
        self._x0 = x0

    @bounded
    def solve(self, handle_positions: np.ndarray) -> np.ndarray:
        """(H, 3) target positions of the handles -> (V, 3) deformed vertices (dtype of the rest mesh)."""
        p = np.asarray(handle_positions, np.float64)
        if p.shape != (len(self.handle_indices), 3):
            raise ValueError(f"expected handle positions of shape ({len(self.handle_indices)}, 3), got {p.shape}")
        rhs = np.zeros_like(self._x0)
        np.add.at(rhs, self.handle_indices, self.handle_weights[:, None] * (p - self._x0[self.handle_indices]))
        d = self._lu.solve(rhs)
        out = self._x0 + d
        return out.astype(self.rest.dtype) if self.rest.dtype.kind == "f" else out
