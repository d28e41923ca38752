"""Second-order spherical-harmonics lighting, the paper's ``eq:rendering``:

    I(n_i, rho_i | gamma) = rho_i * sum_{j=1..9} gamma_j * phi_j(n_i)

phi_j are the 9 real SH basis functions of the unit normal (bands 0-2, Ramamoorthi & Hanrahan 2001
"An efficient representation for irradiance environment maps"), gamma the lighting coefficients.
The paper uses a grey-scale albedo; we keep one coefficient vector per colour channel,
``sh (9, 3)``, and RGB albedo, which contains the paper's model (equal columns, grey albedo).
Colours are linear floats in whatever unit the caller uses (0..1 or 0..255); the fit returns
coefficients in the units of observed / albedo.
"""

from __future__ import annotations

import numpy as np

# Normalisation constants of the real SH basis, bands 0..2.
_C0 = 0.5 * np.sqrt(1.0 / np.pi)  # 0.282095
_C1 = np.sqrt(3.0 / (4.0 * np.pi))  # 0.488603
_C2 = 0.5 * np.sqrt(15.0 / np.pi)  # 1.092548
_C20 = 0.25 * np.sqrt(5.0 / np.pi)  # 0.315392
_C22 = 0.25 * np.sqrt(15.0 / np.pi)  # 0.546274

def sh_basis(normals: np.ndarray) -> np.ndarray:
    """(N, 3) normals (normalised here) -> (N, 9) real SH basis, order (l, m) = (0,0), (1,-1),
    (1,0), (1,1), (2,-2), (2,-1), (2,0), (2,1), (2,2). Orthonormal over the unit sphere."""
    n = np.asarray(normals, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    return np.stack([
        np.full_like(x, _C0),
        _C1 * y,
        _C1 * z,
        _C1 * x,
        _C2 * x * y,
        _C2 * y * z,
        _C20 * (3.0 * z * z - 1.0),
        _C2 * x * z,
        _C22 * (x * x - y * y),
    ], axis=-1)


def _albedo_array(albedo, count: int) -> np.ndarray:
    a = np.asarray(albedo, np.float64)
    if a.ndim == 0:
        return np.full((count, 3), float(a))
    if a.ndim == 1 and a.shape[0] == count:
        return np.repeat(a[:, None], 3, axis=1)  # grey albedo per sample (the paper's rho_i)
    if a.shape == (3,):
        return np.broadcast_to(a, (count, 3)).copy()
    if a.shape == (count, 3):
        return a
    raise ValueError(f"albedo must be a scalar, (3,), ({count},) or ({count}, 3); got {a.shape}")


def shade(albedo, normals: np.ndarray, sh: np.ndarray) -> np.ndarray:
    """``eq:rendering``: albedo (N, 3) / (N,) / scalar, normals (N, 3), sh (9, 3) -> (N, 3) colours."""
    basis = sh_basis(normals)
    sh = np.asarray(sh, np.float64)
    if sh.shape == (9,):
        sh = np.repeat(sh[:, None], 3, axis=1)
    if sh.shape != (9, 3):
        raise ValueError(f"sh must be (9, 3) or (9,); got {sh.shape}")
    return _albedo_array(albedo, len(basis)) * (basis @ sh)


def fit_sh_lighting(observed: np.ndarray, albedo, normals: np.ndarray, *, weights: np.ndarray | None = None,
                    ridge: float = 1e-6) -> np.ndarray:
    """Least-squares SH coefficients (9, 3) such that ``shade(albedo, normals, sh) ~ observed``.

    observed (N, 3); albedo (N, 3) / (N,) / (3,) / scalar; normals (N, 3); optional per-sample
    weights (N,) (e.g. 0 for occluded samples). Each channel is an independent linear least-squares
    problem ``min_g sum_i w_i (o_ic - a_ic * phi(n_i) . g)^2 + ridge * trace-scaled |g|^2``; the small
    ridge keeps the solve defined when the normals do not span all directions (one view of a face
    sees about a hemisphere, which leaves some band-2 functions weakly observed).
    """
    o = np.asarray(observed, np.float64)
    if o.ndim != 2 or o.shape[1] != 3:
        raise ValueError(f"observed must be (N, 3); got {o.shape}")
    basis = sh_basis(normals)
    if len(basis) != len(o):
        raise ValueError(f"normals ({len(basis)}) and observed ({len(o)}) differ in length")
    a = _albedo_array(albedo, len(o))
    w = np.ones(len(o)) if weights is None else np.asarray(weights, np.float64).ravel()
    if w.shape != (len(o),):
        raise ValueError(f"weights must be ({len(o)},); got {w.shape}")
    sh = np.zeros((9, 3))
    for c in range(3):
        design = basis * a[:, c:c + 1]
        normal = design.T @ (design * w[:, None])
        lam = ridge * max(np.trace(normal) / 9.0, 1e-30)
        sh[:, c] = np.linalg.solve(normal + lam * np.eye(9), design.T @ (w * o[:, c]))
    return sh
