"""The person's 46 expression blendshapes by deformation transfer (paper: "Blendshape Construction",
last paragraph: "we construct the other 46 blendshape meshes b_1..b_46 for the user by applying
deformation transfer [Sumner and Popovic 2004] ... to b_0").

Source and target share the template topology, so Sumner & Popovic's correspondence step is the
identity and only the transfer itself is needed:

1. Source deformation gradients (Sumner & Popovic 2004, Sec. 3). For each triangle (v1, v2, v3)
   of the source neutral add a fourth vertex along the normal,
   ``v4 = v1 + (v2 - v1) x (v3 - v1) / sqrt(|(v2 - v1) x (v3 - v1)|)``, build
   ``V = [v2 - v1, v3 - v1, v4 - v1]`` and the same ``Ṽ`` on the expression; the affine map is
   ``S = Ṽ V^-1`` (their eqs. 1-4).
2. Target vertices whose deformation gradients match (Sumner & Popovic 2004, Sec. 4:
   ``min sum_j |S_j - T_j|_F^2``). We use the equivalent gradient-domain (Poisson) form of Botsch,
   Sumner, Pauly & Gross 2006 ("Deformation transfer for detail-preserving surface editing"): the
   target triangle's Jacobian ``T_j = X' G_j`` (G_j: gradients of the hat functions on the target
   neutral) should equal ``S_j P_j`` (S_j applied to the target triangle's tangent plane, P_j its
   projector). Area-weighted least squares gives normal equations ``K X' = G^T D (S P)`` with
   ``K = G^T D G`` the target's cotangent Laplacian, the same matrix for all 46 expressions (three
   back-substitutions each). Unknowns are the deltas ``X' - X``; the right-hand side is then built
   from ``(S - I) P`` and is exactly zero on triangles the expression leaves alone. With
   ``localized=False`` there is one factorization of K for all expressions; by default each
   expression's support (the vertices its source moves) gets the factorization of K restricted
   to it, shared by expressions with the same support (46 small factorizations cost about what
   one of the whole head does: ~0.1-0.3 s on the 3,260-vertex head).
3. Boundary conditions. Vertices the source expression does not move are held at delta 0
   (eliminated from that expression's system: ``localized``), so an expression never moves what
   its source leaves alone. The null space of K (a translation per connected component) and, with
   ``delta_prior``, the low frequencies of the solution are pulled toward the source delta scaled
   by the component's size ratio: ``+ mu |X' - X - s d|^2``. Pure deformation transfer
   (``delta_prior=0``, a 1e-6 pull kept only to fix the null space) loses part of motions that
   are mostly a translation of a region joined to the rest by a thin band (the upper lip in
   mouthShrugUpper keeps 55-85% of its travel on sampled identities); the default mu = 0.01
   (relative to K's mean diagonal) keeps 80-95% and leaves the shape-dependent part of the
   transfer to the gradients. None of these terms changes the result when the source deformation
   is exactly reproducible on the target (target = source, or a uniformly scaled copy): the
   transfer is then exact.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..mesh.geometry import connected_components, triangle_areas
from ..mesh.laplacian import factorize_spd, gradient_operator
from ..threads import bounded


def _frames(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(..., T, 3, 3) Sumner's ``V = [v2 - v1, v3 - v1, v4 - v1]`` (columns), for (..., V, 3) vertices."""
    p = vertices[..., triangles, :]  # (..., T, 3, 3): corner, xyz
    e1 = p[..., 1, :] - p[..., 0, :]
    e2 = p[..., 2, :] - p[..., 0, :]
    c = np.cross(e1, e2)
    e3 = c / np.sqrt(np.maximum(np.linalg.norm(c, axis=-1, keepdims=True), 1e-30))
    return np.stack([e1, e2, e3], axis=-1)


def deformation_gradients(rest: np.ndarray, deformed: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(..., T, 3, 3) per-triangle affine maps ``S = Ṽ V^-1`` (Sumner & Popovic 2004, eq. 4)."""
    v_inv = _safe_inv(_frames(np.asarray(rest, np.float64), triangles))
    return _frames(np.asarray(deformed, np.float64), triangles) @ v_inv


def _safe_inv(m: np.ndarray) -> np.ndarray:
    det = np.linalg.det(m)
    ok = np.abs(det) > 1e-30
    out = np.zeros_like(m)
    out[ok] = np.linalg.inv(m[ok])
    return out


@bounded
def transfer_expressions(source_neutral: np.ndarray, source_deltas: np.ndarray, target_neutral: np.ndarray,
                         triangles: np.ndarray, *, localized: bool = True, delta_prior: float = 0.01,
                         static_tolerance: float = 1e-7, chunk: int = 8) -> np.ndarray:
    """Deformation transfer of ``source_neutral + source_deltas[e]`` onto ``target_neutral``.

    source_neutral, target_neutral (V, 3); source_deltas (E, V, 3); triangles (T, 3), the shared
    topology. Returns (E, V, 3) float32 deltas from ``target_neutral``.

    ``localized`` (default): each expression moves only the vertices its source moves (delta above
    ``static_tolerance`` metres); the others are held at exactly 0, as in the source. Every
    expression then solves on its own support (one factorization of K restricted to it, shared by
    expressions with the same support). ``localized=False``: one factorization for all
    expressions, on every vertex that any expression moves; the least-squares residual of a
    non-integrable gradient field then spreads over the whole moving region (on the hm08 head with
    a sampled identity, 5-20% of an expression's largest delta appears where its source is still).
    Both reproduce the source deltas exactly on the source neutral or a scaled copy of it.
    ``delta_prior``: weight mu of the pull toward the (size-scaled) source delta, relative to the
    mean diagonal of K; 0 is pure Sumner & Popovic (module docstring, step 3).
    """
    src = np.asarray(source_neutral, np.float64)
    dst = np.asarray(target_neutral, np.float64)
    deltas = np.asarray(source_deltas)
    tri = np.asarray(triangles, np.int64)
    n = len(src)
    if src.shape != (n, 3) or dst.shape != (n, 3):
        raise ValueError(f"source and target neutrals must both be (V, 3) of one topology; "
                         f"got {src.shape} and {dst.shape}")
    if deltas.ndim != 3 or deltas.shape[1:] != (n, 3):
        raise ValueError(f"source_deltas must be (E, {n}, 3); got {deltas.shape}")
    if tri.ndim != 2 or tri.shape[1] != 3 or tri.min() < 0 or tri.max() >= n:
        raise ValueError("triangles must be (T, 3) indices into the vertices")
    n_expr = len(deltas)
    out = np.zeros((n_expr, n, 3), np.float32)
    if n_expr == 0:
        return out

    # Target operators: gradients, areas, tangent projectors, cotangent Laplacian K = G^T D G.
    grad, area = gradient_operator(dst, tri)
    n_t = len(tri)
    weight = np.repeat(area, 3)
    k_mat = (grad.T @ sp.diags(weight) @ grad).tocsr()
    grad_t = grad.T.tocsr()
    tangent = (grad @ dst).reshape(n_t, 3, 3).transpose(0, 2, 1)  # = I - n n^T per triangle
    rest_frames = _frames(src, tri)
    v_inv = _safe_inv(rest_frames)  # (T, 3, 3)

    # Pull toward the source delta scaled by the component's size ratio (module docstring, step 3):
    # mu = delta_prior, at least 1e-6 so that parts with no fixed vertex have a defined translation.
    n_comp, labels = connected_components(tri, n)
    comp_of_tri = labels[tri[:, 0]]
    sa = np.bincount(comp_of_tri, triangle_areas(src, tri), minlength=n_comp)
    da = np.bincount(comp_of_tri, area, minlength=n_comp)
    ratio = np.where(sa > 0, np.sqrt(da / np.where(sa > 0, sa, 1.0)), 1.0)[labels]
    eps = max(1e-6, float(delta_prior)) * max(float(k_mat.diagonal().mean()), 1e-12)

    moving = np.abs(deltas).max(axis=2) > static_tolerance  # (E, V)
    if not localized:
        moving[:] = moving.any(axis=0)
    factors: dict[bytes, tuple[np.ndarray, object]] = {}

    def factor(mask: np.ndarray):
        key = np.packbits(mask).tobytes()
        if key not in factors:
            free = np.flatnonzero(mask)
            k_ff = k_mat[free][:, free] + sp.diags(np.full(free.size, eps))
            factors[key] = (free, factorize_spd(k_ff))
        return factors[key]

    for start in range(0, n_expr, chunk):
        d = deltas[start:start + chunk].astype(np.float64)  # (C, V, 3)
        # (S - I) = (Ṽ - V) V^-1: frames of the deformed minus frames of the rest, exactly zero
        # where the expression leaves a triangle (and its normal) alone.
        dv = _frames(src + d, tri) - rest_frames[None]
        field = dv @ v_inv[None] @ tangent[None]  # (C, T, 3, 3): desired Jacobian change, rows = xyz out
        # rhs[:, r] = G^T D f_r with f_r[3t + k] = field[t, r, k]
        f = field.transpose(0, 1, 3, 2).reshape(len(d), 3 * n_t, 3) * weight[None, :, None]
        for c in range(len(d)):
            e = start + c
            if not moving[e].any():
                continue
            free, lu = factor(moving[e])
            rhs = grad_t[free] @ f[c] + eps * ratio[free, None] * d[c, free]
            out[e, free] = lu.solve(rhs)
    return out
