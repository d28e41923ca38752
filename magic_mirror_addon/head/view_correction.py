"""A view-dependent correction of the embedded landmarks (docs/method.md, "Head model").

The fixed embedding (one surface point per landmark) cannot follow the detector: its landmarks slide
over the surface as the view changes (the face oval with the silhouette, the nose and brows in depth).
The correction is a small 3D offset per landmark, in head coordinates, that is a quadratic function
of the viewing direction in head coordinates:

    X_l(view) = X_l(embedding) + sum_k phi_k(d) C_kl,   phi(d) = (1, u, v, u^2, v^2, u v),
    u = d_x / 0.3, v = d_z / 0.3

where d is the unit vector from the head's origin to the camera centre in head coordinates (orbit
yaw/pitch: d = (sin yaw cos pitch, -cos yaw cos pitch, sin pitch)). C (6, 468, 3) is fitted by
linearised least squares on the fit renders of ``tools/rebuild_head.py`` (reprojection error
normalised by the detected 33-263 distance, iteratively reweighted towards the mean distance that NME
averages, a small ridge on all coefficients and a strong one on the depth component (head Y): without
it the fit trades depth for view-linear terms and moves points by ~10 cm, which would not transfer to
other camera distances). The view features are clamped to 10 degrees beyond the fit range (|yaw| <= 30,
|pitch| <= 20 degrees) so a steep view does not extrapolate the quadratic.
The detector also reproduces only part of a face's deviation from the mean face (it "pulls its points
toward an average face"; jawOpen is under-opened): a per-landmark shrink B (468, 3),
fitted jointly, scales the landmark's displacement from the mean head's, in the image-plane axes
(head X and Z; B_y = 0):

    X_l = X_l(embedding) - B_l * (X_l(embedding) - X_l(mean head)) + sum_k phi_k(d) C_kl

Pure numpy; the correction is constant for a given view (and linear in the shape), so a solver that recomputes it between
iterations keeps its analytic Jacobian.
"""

from __future__ import annotations

import numpy as np

from ..camera import projection_jacobian
from ..face.metrics import eye_corner_distance
from .embedding import Observation, embedded_landmarks

FEATURE_NAMES = ("1", "u", "v", "u^2", "v^2", "u*v")
FEATURE_SCALE = 0.3  # u, v = view direction's x, z components / 0.3 (about +-1 at yaw +-17, pitch +-17)
MAX_YAW_DEG, MAX_PITCH_DEG = 30.0, 20.0  # features are clamped here (fit views: |yaw| <= 20, |pitch| <= 10)
RIDGE = 1e-4  # on all coefficients, in units of (offset / 90 mm)^2 per unit of view weight
DEPTH_RIDGE = 0.1  # extra ridge on the head-Y (depth) component; chosen by leave-one-pose-out CV on the fit renders
SHRINK_RIDGE = 1e-4  # on B (dimensionless); chosen by leave-one-expression/identity-out CV on the fit renders
SHRINK_AXES = (0, 2)  # head X and Z: the image plane of near-frontal views
IRLS_ITERATIONS = 2
IRLS_FLOOR = 0.003  # NME fraction below which a residual is not up-weighted further
_SCALE_M = 0.09  # offsets are regularised relative to an eye-corner distance of ~90 mm


def view_direction(R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    """Unit vector from the head's origin to the camera centre, in head coordinates, for a
    head->camera pose (R, t) (camera.py: x_cam = R X + t). Without t: the reversed optical axis."""
    R = np.asarray(R, float)
    c = -R[2] if t is None else -R.T @ np.asarray(t, float)
    n = np.linalg.norm(c)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError("view_direction: the camera centre coincides with the head's origin")
    return c / n


def view_features(d: np.ndarray) -> np.ndarray:
    """(6,) phi(d) of the module docstring, with the view clamped to the modelled range."""
    d = np.asarray(d, float)
    yaw = np.clip(np.arctan2(d[0], -d[1]), -np.radians(MAX_YAW_DEG), np.radians(MAX_YAW_DEG))
    pitch = np.clip(np.arcsin(np.clip(d[2], -1.0, 1.0)), -np.radians(MAX_PITCH_DEG), np.radians(MAX_PITCH_DEG))
    u = np.sin(yaw) * np.cos(pitch) / FEATURE_SCALE
    v = np.sin(pitch) / FEATURE_SCALE
    return np.array([1.0, u, v, u * u, v * v, u * v])


def view_offsets(coefficients: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(468, 3) offsets in head coordinates for the view direction d; coefficients (6, 468, 3)."""
    return np.tensordot(view_features(d), np.asarray(coefficients, float), axes=1)


def shrunk(landmarks: np.ndarray, mean_landmarks: np.ndarray, shrink: np.ndarray | None) -> np.ndarray:
    """landmarks - shrink * (landmarks - mean_landmarks) (the detector's pull toward the mean face)."""
    if shrink is None:
        return landmarks
    return landmarks - shrink * (landmarks - mean_landmarks)


def fit_view_correction(obs: list[Observation], triangles: np.ndarray, tri: np.ndarray, bary: np.ndarray,
                        view_weights: np.ndarray | None = None, mean_vertices: np.ndarray | None = None,
                        ridge: float = RIDGE, depth_ridge: float = DEPTH_RIDGE, shrink_ridge: float = SHRINK_RIDGE,
                        irls: int = IRLS_ITERATIONS) -> tuple[np.ndarray, np.ndarray | None]:
    """(C (6, 468, 3), B (468, 3) or None) float32: the view correction for the embedding (tri, bary)
    and, given the mean head's vertices, the shrink toward the mean face, fitted jointly on the
    observations (renders with the detector's landmarks), see the module docstring."""
    n_f = len(FEATURE_NAMES)
    n_b = len(SHRINK_AXES) if mean_vertices is not None else 0
    n_c = 3 * n_f + n_b
    w0 = np.ones(len(obs)) if view_weights is None else np.asarray(view_weights, float)
    mean_lm = None if mean_vertices is None else embedded_landmarks(mean_vertices, triangles, tri, bary).astype(np.float64)
    prep = []
    for o in obs:
        P = embedded_landmarks(o.vertices, triangles, tri, bary).astype(np.float64)
        s = eye_corner_distance(o.landmarks)
        phi = view_features(view_direction(o.camera.R, o.camera.t))
        J = projection_jacobian(o.camera.to_camera(P), o.camera.K) @ o.camera.R  # d pixel / d head point
        M = np.einsum("lij,k->likj", J, phi).reshape(len(P), 2, 3 * n_f)  # (L, 2, 3F): col = 3k + axis
        disp = None
        if n_b:
            disp = P - mean_lm
            M = np.concatenate([M, np.stack([-J[:, :, a] * disp[:, a, None] for a in SHRINK_AXES], 2)], 2)
        r = (o.landmarks[:, :2] - o.camera.project(P)) / s
        prep.append((P, s, phi, M / s, r, disp))
    n_l = prep[0][0].shape[0]
    reg = np.zeros(n_c)
    reg[: 3 * n_f] = (ridge + np.tile([0.0, 1.0, 0.0], n_f) * depth_ridge) / _SCALE_M**2
    reg[3 * n_f:] = shrink_ridge
    reg = np.diag(reg)[None] * w0.sum()
    lw = np.ones((len(obs), n_l))
    for it in range(irls + 1):
        N = np.zeros((n_l, n_c, n_c))
        b = np.zeros((n_l, n_c))
        for j, (_, _, _, M, r, _) in enumerate(prep):
            w = w0[j] * lw[j]
            N += w[:, None, None] * np.einsum("lia,lib->lab", M, M)
            b += w[:, None] * np.einsum("lia,li->la", M, r)
        x = np.linalg.solve(N + reg, b[..., None])[..., 0]
        C = x[:, : 3 * n_f].reshape(n_l, n_f, 3).transpose(1, 0, 2)
        B = None
        if n_b:
            B = np.zeros((n_l, 3))
            B[:, list(SHRINK_AXES)] = x[:, 3 * n_f:]
        if it < irls:  # reweight towards the mean distance (what NME averages)
            for j, (o, (P, s, phi, _, _, disp)) in enumerate(zip(obs, prep)):
                X = P + np.tensordot(phi, C, axes=1) - (0.0 if B is None else B * disp)
                e = np.linalg.norm(o.camera.project(X) - o.landmarks[:, :2], axis=1) / s
                lw[j] = 1.0 / np.maximum(e, IRLS_FLOOR)
    return C.astype(np.float32), None if B is None else B.astype(np.float32)
