"""Multi-view refinement of the coarse mesh (paper, "Blendshape Construction", second stage).

1. :func:`dense_correspondences` -- eq:correspondence. For every face vertex visible in >= 2 views,
   the view whose ray is closest to the vertex normal is its reference; in each other view j a 2D
   displacement du_i^j of the vertex's projection is found by Gauss-Newton such that a small patch
   around the projection matches the reference patch::

       E_dis(du_i) = sum_j lambda_i^j ( || N(I_j(u_i^j + du_i^j + p)) - N(I_ref(u_i + p)) ||^2
                                       + lambda_reg || du_i^j ||^2 )

   Patches are sampled on the vertex's tangent plane (a 7x7 grid projected into both views, so
   foreshortening between views is modelled), grey levels are normalised per patch (zero mean, unit
   variance: views differ in shading), coarse to fine (blur 2 px then 1 px). Unit conversion: the
   paper's lambda_reg is per squared pixel of its images; ours is LAMBDA_REG per patch sample per
   squared *patch step* (a step is 2.5 / 1.25 px at 1024 px and scales with the image), so the
   prior means the same at any resolution. The field is then regularised to be smooth: displacements
   far from the mean of their mesh neighbours (> MAX_DEV steps) are dropped and the rest averaged
   with their neighbours once.
2. :func:`triangulate` (linear DLT per vertex) and :func:`bundle_adjust` -- eq:bundle: points,
   poses and focal group(s) minimising sum_ij || Pi(R_j v_i + t_j) - (u_i^j + du_i^j) ||^2 / sigma_j^2
   (sigma_j = 0.4 % of view j's eye-corner distance, ~0.8 px at 1024 px: the paper's plain pixel sum
   made resolution-independent), with a weak prior tying each point to its coarse vertex (20 mm:
   only for points seen at grazing angles) and a focal prior (3 %) around the coarse estimate.
   ``scipy.optimize.least_squares`` with a Jacobian sparsity pattern (each residual touches one
   point, one pose, one focal), soft-L1 loss. The similarity gauge left free by eq:bundle is removed
   afterwards (Umeyama of the points onto their coarse vertices, cameras moved with it), and points
   whose offset along the normal disagrees with their mesh neighbours' are dropped (wrong matches).
3. :func:`deform_to_points` -- the coarse mesh is deformed to the points with a Laplacian
   deformation (Botsch & Sorkine 2008; ``mesh.laplacian.LaplacianDeformer``, prefactorized once).
   The paper moves "each vertex close to its nearest point"; our points are per vertex, so each
   handle vertex moves by its point's offset along the normal (point-to-plane: the tangential part
   of a point's offset is sliding along the surface, which would only distort the UVs).
4. :func:`sweep_refine` (SHAPE_FROM_SWEEP) -- with the cameras eq:bundle calibrated, the shape
   comes from a multi-view photo-consistency sweep along each vertex's normal
   (:func:`normal_sweep`: every view that sees the vertex votes on its one offset at once), coarse
   to fine, two rounds, the confident offsets as point-to-plane handles of step 3's deformation.
   Measured on the tuning subject 3 of `bench enroll` (sigma 0.5, 2 mm detail, 5 views; the README
   has the table): the triangulated points gave 2.26 mm, the sweep 1.97.
5. :func:`landmark_deform` -- the same deformation with the coarse fit's landmark term added, so
   that the refined shape keeps the detected landmarks (the refinement guard in pipeline.py
   refuses a shape that fits them worse than the coarse fit); the pipeline gives the landmarks a
   weight only in the views the guard refuses (pipeline.guarded_refinement).
6. :func:`relayout` -- the sweep moves vertices along their normals only, so which point of the
   face each vertex stands for stays the coarse fit's; the identity model is fitted to the refined
   surface (point-to-plane ICP with the identity prior and a light landmark term) and moved onto it
   again, so the vertices are laid out as the identity model lays out that surface. The pipeline
   tries it first (pipeline.guarded_refinement) and keeps it when the guard passes it in full.
The face region refined is the head's ``face`` group less the REFINE_EYE_RINGS rings around the eye
holes (left to the lid fit, enroll/eyes.py); the eye region's 700 dense vertices were left to the
coarse fit before (true offsets on every face vertex but those: 1.09 mm; with them 0.69).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares

from ..camera import Camera, projection_jacobian
from ..mesh.geometry import vertex_normals
from .fit import ViewObservation, make_camera, visible_vertices
from ..threads import bounded

PATCH = 7
LEVELS = ((2.0, 2.5), (1.0, 1.25))  # (blur sigma px, patch step px) at 1024 px, coarse to fine
LAMBDA_REG = 0.001                  # per patch sample per squared step (bench: 0.01 biased matches to the coarse shape)
GN_ITERS = 8
MIN_NCC = 0.8
MAX_DEV = 1.5                       # steps from the neighbours' mean
MAX_DISP = 10.0                     # steps
SIGMA_POINT = 0.02                  # m, point prior in eq:bundle (gauge + grazing points only)
SIGMA_OBS = 0.004                   # of the eye-corner distance, observation noise in eq:bundle
HANDLE_WEIGHT = 10.0                # Laplacian deformation: handle rows vs the (dimensionless) Laplacian rows
OFFSET_SMOOTH_ITERS = 1
REFINE_EXCLUDE = ()                 # head groups left to the coarse fit
SHAPE_FROM_SWEEP = True             # the shape from normal_sweep (eq:bundle then only calibrates the cameras)
SWEEP_RANGES = (((-0.006, 0.006, 25), (-0.001, 0.001, 11)),   # round 1: +-6 mm coarse, +-1 mm fine (m, samples)
                ((-0.0015, 0.0015, 13), (-0.0005, 0.0005, 6)))  # later rounds
SWEEP_ROUNDS = 2
SWEEP_MIN_SCORE = 0.93              # mean NCC a swept offset needs to become a handle (tuning subjects 3-5, after the guard and the lid fit: 0.8 1.412 mm, 0.9 1.394, 0.93 1.386; before the guard on 3, 4: 0.95 worse)
SWEEP_MIN_COS = 0.3                 # views seeing the vertex more obliquely do not vote
LANDMARK_WEIGHT = 1.5               # landmark_deform: w_l against the handles' w_h = HANDLE_WEIGHT (10): (0.7 / 1.8 mm)^2 x 10, the points' vs the landmarks' noise
# the enrollment starts from the points alone (w_l = 0) and gives the views the refinement guard
# refuses a landmark weight, LANDMARK_WEIGHT_START then x LANDMARK_WEIGHT_STEP, for at most LANDMARK_ROUNDS
# solves: the detector's landmarks are biased toward an average face, so the least weight the
# guard allows keeps most of what the photos show
LANDMARK_WEIGHT_START = 0.25
# x sqrt 2 a round (it was doubled): the guard's NME ratio crosses its 2 % by a hair, and a doubling then
# costs the shape (tuning subjects 3-5: 1.414 -> 1.412 mm; subject 3's weights 1, 1 -> 0.71, 1)
LANDMARK_WEIGHT_STEP = 2.0 ** 0.5
LANDMARK_ROUNDS = 9                 # weights up to 0.25 x 2^3.5 = 2.8 (6 doublings reached 4; no tuning subject needed more than 1)
REFINE_EYE_RINGS = 2                # face vertices this many edges or fewer from an eye hole are left to the lid fit
REFINE_ITERATIONS = 2               # with the sweep (tuning subject 3): 1.97 mm after 1 round, 1.78 after 2 (eq:bundle recalibrates the cameras on the better mesh); with triangulated points 1 round was as good as 2-3
SIGMA_LOGF_BA = 0.1                 # focal prior around the coarse fit (bench: the landmark fit underestimates f by ~15 %, eq:bundle recovers most of it)


@dataclass
class Refinement:
    vertices: np.ndarray              # (V, 3) float32 refined neutral
    cameras: list[Camera]
    phi: np.ndarray
    point_ids: np.ndarray             # (M,) vertex ids that got a point
    points: np.ndarray                # (M, 3) bundle-adjusted points
    stats: dict = field(default_factory=dict)


def adjacency(triangles: np.ndarray, n: int) -> sp.csr_matrix:
    i = np.r_[triangles[:, 0], triangles[:, 1], triangles[:, 2]]
    j = np.r_[triangles[:, 1], triangles[:, 2], triangles[:, 0]]
    A = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    return A


def _grey(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0


def _remap(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of a single-channel image at uv (..., 2) -> (...)."""
    shp = uv.shape[:-1]
    flat = uv.reshape(-1, 2).astype(np.float32)
    rows = int(np.ceil(len(flat) / 1024))
    pad = rows * 1024 - len(flat)
    mx = np.r_[flat[:, 0], np.zeros(pad, np.float32)].reshape(rows, 1024)
    my = np.r_[flat[:, 1], np.zeros(pad, np.float32)].reshape(rows, 1024)
    out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.ravel()[: len(flat)].reshape(shp)


def _remap_xy(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a single-channel image at float32 pixel coordinates x, y (same shape)."""
    shp = x.shape
    n = x.size
    rows = int(np.ceil(n / 1024))
    mx = np.zeros(rows * 1024, np.float32)
    my = np.zeros(rows * 1024, np.float32)
    mx[:n], my[:n] = x.ravel(), y.ravel()
    out = cv2.remap(img, mx.reshape(rows, 1024), my.reshape(rows, 1024), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.ravel()[:n].reshape(shp)


def _normalise(s: np.ndarray):
    m = s.mean(-1, keepdims=True)
    sd = np.sqrt(((s - m) ** 2).mean(-1, keepdims=True)) + 1e-4
    return (s - m) / sd, m, sd


def _tangent_frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    up = np.tile([0.0, 0.0, 1.0], (len(n), 1))
    bad = np.abs(n[:, 2]) > 0.9
    up[bad] = [1.0, 0.0, 0.0]
    t1 = np.cross(up, n)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(n, t1)


def dense_correspondences(vertices: np.ndarray, normals: np.ndarray, triangles: np.ndarray, cameras: list[Camera],
                          images: list[np.ndarray], ids: np.ndarray, A: sp.csr_matrix) -> dict:
    """eq:correspondence. Returns dict(ids (M,), ref (M,), obs (N, M, 2) pixels or NaN, ncc (N, M))."""
    N, M = len(cameras), len(ids)
    vis = np.zeros((N, M), bool)
    cos = np.zeros((N, M))
    for j, cam in enumerate(cameras):
        v, c = visible_vertices(vertices, normals, cam, triangles=triangles)
        vis[j], cos[j] = v[ids], c[ids]
    score = np.where(vis, cos, -np.inf)
    ref = np.argmax(score, 0)
    keep = vis.sum(0) >= 2
    obs = np.full((N, M, 2), np.nan)
    ncc_out = np.zeros((N, M))
    P = vertices[ids].astype(np.float64)
    t1, t2 = _tangent_frame(normals[ids].astype(np.float64))
    g = (np.arange(PATCH) - (PATCH - 1) / 2.0)
    ga, gb = [a.ravel() for a in np.meshgrid(g, g)]
    # patch centres (projections of the vertex) in every view
    centres = np.stack([cam.project(P) for cam in cameras])                    # (N, M, 2)
    for m_ref in range(N):
        obs[m_ref, (ref == m_ref) & keep] = centres[m_ref, (ref == m_ref) & keep]
    pairs_i, pairs_j = np.nonzero((vis & keep[None]).T & (np.arange(N)[None, :] != ref[:, None]))
    if len(pairs_i) == 0:
        return {"ids": ids, "ref": ref, "obs": obs, "ncc": ncc_out, "n_pairs": 0, "n_matched": 0}
    greys = [_grey(im) for im in images]
    delta = np.zeros((len(pairs_i), 2))
    res_scale = np.array([max(c.width, c.height) / 1024.0 for c in cameras])
    ok = np.ones(len(pairs_i), bool)
    ncc = np.zeros(len(pairs_i))
    for blur, step in LEVELS:
        ims = [cv2.GaussianBlur(gr, (0, 0), blur * res_scale[j]) for j, gr in enumerate(greys)]
        gxs = [cv2.Sobel(im, cv2.CV_32F, 1, 0, ksize=3) / 8.0 for im in ims]
        gys = [cv2.Sobel(im, cv2.CV_32F, 0, 1, ksize=3) / 8.0 for im in ims]
        # patch in 3D: step px in the reference view
        z_ref = np.stack([cam.to_camera(P)[:, 2] for cam in cameras])[ref, np.arange(M)]
        f_ref = np.array([cam.K[0, 0] for cam in cameras])[ref]
        h = step * res_scale[ref] * z_ref / f_ref
        X = P[:, None] + h[:, None, None] * (ga[None, :, None] * t1[:, None] + gb[None, :, None] * t2[:, None])
        ref_s = np.zeros((M, PATCH * PATCH))
        for r in range(N):
            sel = np.flatnonzero((ref == r) & keep)
            if len(sel):
                uv = cameras[r].project(X[sel].reshape(-1, 3)).reshape(len(sel), -1, 2)
                ref_s[sel] = _remap(ims[r], uv)
        ref_n, _, ref_sd = _normalise(ref_s)
        q = np.zeros((len(pairs_i), PATCH * PATCH, 2))
        for j in range(N):
            sel = np.flatnonzero(pairs_j == j)
            if len(sel):
                q[sel] = cameras[j].project(X[pairs_i[sel]].reshape(-1, 3)).reshape(len(sel), -1, 2)
        stp = step * res_scale[pairs_j]
        lam = LAMBDA_REG * PATCH * PATCH / stp ** 2
        for _ in range(GN_ITERS):
            s = np.zeros(q.shape[:2])
            gx = np.zeros_like(s)
            gy = np.zeros_like(s)
            for j in range(N):
                sel = np.flatnonzero(pairs_j == j)
                if len(sel):
                    uv = q[sel] + delta[sel, None]
                    s[sel], gx[sel], gy[sel] = _remap(ims[j], uv), _remap(gxs[j], uv), _remap(gys[j], uv)
            sn, _, sd = _normalise(s)
            Jx = (gx - gx.mean(1, keepdims=True)) / sd
            Jy = (gy - gy.mean(1, keepdims=True)) / sd
            r = sn - ref_n[pairs_i]
            ncc = 1.0 - 0.5 * (r ** 2).mean(1)
            Hxx = (Jx * Jx).sum(1) + lam
            Hxy = (Jx * Jy).sum(1)
            Hyy = (Jy * Jy).sum(1) + lam
            bx = (Jx * r).sum(1) + lam * delta[:, 0]
            by = (Jy * r).sum(1) + lam * delta[:, 1]
            det = Hxx * Hyy - Hxy ** 2
            dx = -(Hyy * bx - Hxy * by) / det
            dy = -(-Hxy * bx + Hxx * by) / det
            d = np.stack([dx, dy], 1)
            nrm = np.linalg.norm(d, axis=1, keepdims=True)
            d *= np.minimum(1.0, stp[:, None] / np.maximum(nrm, 1e-12))   # trust region: one step
            delta += d
        ok = (ncc > MIN_NCC) & (np.linalg.norm(delta, axis=1) < MAX_DISP * stp) & \
             (ref_sd[pairs_i, 0] > 0.004)
    # smoothness: compare each displacement with the mean of its mesh neighbours' displacements
    # into the same view from the same reference view, drop outliers, average the rest once
    stp = LEVELS[-1][1] * res_scale[pairs_j]
    sub = A[ids][:, ids]
    ref_i = ref[pairs_i]
    for j in range(N):
        for r in range(N):
            grp = (pairs_j == j) & (ref_i == r)
            sel = np.flatnonzero(grp & ok)
            if len(sel) < 4:
                ok[grp] = False
                continue
            field_ = np.zeros((M, 2))
            wts = np.zeros(M)
            field_[pairs_i[sel]] = delta[sel]
            wts[pairs_i[sel]] = 1.0
            nb_sum, nb_w = sub @ field_, sub @ wts
            has = nb_w[pairs_i[sel]] > 0
            mean_nb = np.where(has[:, None], nb_sum[pairs_i[sel]] / np.maximum(nb_w[pairs_i[sel]], 1e-9)[:, None],
                               delta[sel])
            bad = np.linalg.norm(delta[sel] - mean_nb, axis=1) > MAX_DEV * stp[sel]
            ok[sel[bad]] = False
            good = sel[~bad]
            field_[:] = 0
            wts[:] = 0
            field_[pairs_i[good]] = delta[good]
            wts[pairs_i[good]] = 1.0
            nb_sum, nb_w = sub @ field_ + field_, sub @ wts + wts
            delta[good] = nb_sum[pairs_i[good]] / nb_w[pairs_i[good], None]
    obs[pairs_j[ok], pairs_i[ok]] = q[ok, (PATCH * PATCH) // 2] + delta[ok]
    ncc_out[pairs_j, pairs_i] = ncc
    # a vertex needs its reference and >= 1 matched view
    n_obs = (~np.isnan(obs[:, :, 0])).sum(0)
    obs[:, n_obs < 2] = np.nan
    return {"ids": ids, "ref": ref, "obs": obs, "ncc": ncc_out, "n_pairs": int(len(pairs_i)),
            "n_matched": int(ok.sum())}


def triangulate(cameras: list[Camera], obs: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation in normalised image coordinates; obs (N, M, 2) with NaN = unseen."""
    N, M = obs.shape[:2]
    A = np.zeros((M, 2 * N, 4))
    for j, cam in enumerate(cameras):
        seen = ~np.isnan(obs[j, :, 0])
        xh = np.c_[obs[j], np.ones(M)] @ np.linalg.inv(cam.K).T
        Pm = np.c_[cam.R, cam.t]
        rows = np.zeros((M, 2, 4))
        rows[:, 0] = xh[:, 0:1] * Pm[2] - Pm[0]
        rows[:, 1] = xh[:, 1:2] * Pm[2] - Pm[1]
        rows[~seen] = 0
        A[:, 2 * j: 2 * j + 2] = np.nan_to_num(rows)
    _, _, Vt = np.linalg.svd(A)
    X = Vt[:, -1]
    return X[:, :3] / X[:, 3:4]


def bundle_adjust(points: np.ndarray, prior: np.ndarray, obs: np.ndarray, cameras: list[Camera],
                  views: list[ViewObservation], phi: np.ndarray, *, max_nfev: int = 30):
    """eq:bundle over points (M,3), per-view poses and focal groups. Returns (points, cameras, phi,
    per-observation residual px (N, M) NaN where unseen)."""
    N, M = obs.shape[:2]
    G = len(phi)
    seen = ~np.isnan(obs[:, :, 0])
    jj, ii = np.nonzero(seen)
    n_obs = len(jj)
    sig = np.array([SIGMA_OBS * v.scale for v in views])[jj]
    target = obs[jj, ii]
    poses0 = np.array([np.r_[cv2.Rodrigues(c.R)[0].ravel(), c.t] for c in cameras])
    logphi0 = np.log(phi)
    x0 = np.r_[points.ravel(), poses0.ravel(), logphi0]
    o_pose, o_f = 3 * M, 3 * M + 6 * N
    groups = np.array([v.focal_group for v in views])
    cx = np.array([(v.width - 1) / 2.0 for v in views])
    cy = np.array([(v.height - 1) / 2.0 for v in views])
    diag = np.array([v.diagonal for v in views])

    def fun(x):
        X = x[:o_pose].reshape(M, 3)
        poses = x[o_pose:o_f].reshape(N, 6)
        lf = x[o_f:]
        res = np.empty(2 * n_obs + 3 * M + G)
        u = np.empty((n_obs, 2))
        for j in range(N):
            s = jj == j
            R = cv2.Rodrigues(poses[j, :3])[0]
            Xc = X[ii[s]] @ R.T + poses[j, 3:]
            f = np.exp(lf[groups[j]]) * diag[j]
            u[s, 0] = f * Xc[:, 0] / Xc[:, 2] + cx[j]
            u[s, 1] = f * Xc[:, 1] / Xc[:, 2] + cy[j]
        res[: 2 * n_obs] = ((u - target) / sig[:, None]).ravel()
        res[2 * n_obs: 2 * n_obs + 3 * M] = ((X - prior) / SIGMA_POINT).ravel()
        res[2 * n_obs + 3 * M:] = (lf - logphi0) / SIGMA_LOGF_BA
        return res

    # sparsity: observation rows -> its point (3), its pose (6), its focal group (1)
    rows, cols = [], []
    r_obs = np.repeat(np.arange(n_obs), 2) * 2 + np.tile([0, 1], n_obs)
    o = np.repeat(np.arange(n_obs), 2)
    for k in range(3):
        rows.append(r_obs)
        cols.append(3 * ii[o] + k)
    for k in range(6):
        rows.append(r_obs)
        cols.append(o_pose + 6 * jj[o] + k)
    rows.append(r_obs)
    cols.append(o_f + groups[jj[o]])
    rows.append(2 * n_obs + np.arange(3 * M))
    cols.append(np.arange(3 * M))
    rows.append(2 * n_obs + 3 * M + np.arange(G))
    cols.append(o_f + np.arange(G))
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    S = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * n_obs + 3 * M + G, len(x0))).tocsr()
    r = least_squares(fun, x0, jac_sparsity=S, method="trf", loss="soft_l1", f_scale=2.0, x_scale="jac",
                      max_nfev=max_nfev, tr_solver="lsmr", ftol=1e-6, xtol=1e-8)
    x = r.x
    X = x[:o_pose].reshape(M, 3)
    poses = x[o_pose:o_f].reshape(N, 6)
    phi_new = np.exp(x[o_f:])
    cams = [make_camera(poses[j, :3], poses[j, 3:], phi_new[groups[j]] * views[j].diagonal, views[j])
            for j in range(N)]
    err = np.full((N, M), np.nan)
    for j in range(N):
        s = jj == j
        err[j, ii[s]] = np.linalg.norm(cams[j].project(X[ii[s]]) - target[s], axis=1)
    return X, cams, phi_new, err


def deform_to_points(vertices: np.ndarray, triangles: np.ndarray, ids: np.ndarray, points: np.ndarray,
                     A: sp.csr_matrix, *, handle_weight: float | None = None, smooth_iters: int | None = None
                     ) -> np.ndarray:
    """Laplacian deformation of the coarse mesh so that vertex ids[k] reaches points[k].

    A point is where the vertex's reference ray meets the true surface, so its offset has a
    tangential part that is only sliding along the surface; the handle moves the vertex by the
    normal part (point-to-plane: the vertex goes to the nearest point of the point's tangent
    plane), which fixes the shape without distorting the parameterisation (UVs, landmarks). The
    offsets are averaged over mesh neighbours (among handles) ``smooth_iters`` times."""
    from ..mesh.laplacian import LaplacianDeformer

    handle_weight = HANDLE_WEIGHT if handle_weight is None else handle_weight
    smooth_iters = OFFSET_SMOOTH_ITERS if smooth_iters is None else smooth_iters
    V = len(vertices)
    off = np.zeros((V, 3))
    w = np.zeros(V)
    n = vertex_normals(np.asarray(vertices, np.float64), triangles)[ids]
    off[ids] = np.einsum("ij,ij->i", points - vertices[ids], n)[:, None] * n
    w[ids] = 1.0
    for _ in range(smooth_iters):
        s = A @ (off * w[:, None]) + off * w[:, None]
        n = A @ w + w
        new = s / np.maximum(n, 1e-9)[:, None]
        off[ids] = new[ids]
    deformer = LaplacianDeformer(vertices.astype(np.float64), triangles, ids, handle_weight=handle_weight)
    return np.asarray(deformer.solve(vertices[ids] + off[ids]), np.float32)


def _back_to_coarse_frame(X: np.ndarray, prior: np.ndarray, cams: list[Camera]):
    """Remove the similarity gauge drift of eq:bundle: map the points onto the coarse frame with
    the similarity (Umeyama) that best aligns them to their coarse vertices, and the cameras with it
    (x_cam = R_j X + t_j = (R_j R^T X' + s t_j - R_j R^T t) / s: same pixels)."""
    from ..mesh.align import umeyama

    s, R, t = umeyama(X, prior)
    Xn = s * X @ R.T + t
    out = []
    for c in cams:
        Rj = c.R @ R.T
        out.append(Camera(c.K, Rj, s * c.t - Rj @ t, c.width, c.height))
    return Xn, out


def offset_inliers(vertices: np.ndarray, triangles: np.ndarray, ids: np.ndarray, X: np.ndarray, keep: np.ndarray,
                   A: sp.csr_matrix, *, iterations: int = 3, min_tol: float = 0.0005) -> np.ndarray:
    """Spatial outlier test of the points: their offsets along the coarse normals form a smooth
    field, so a point whose offset differs from the mean of its mesh neighbours' (2 rings) by more
    than max(3 x the median deviation, ``min_tol`` m) is a wrong match (repeated texture)."""
    n = vertex_normals(np.asarray(vertices, np.float64), triangles)[ids]
    h = np.einsum("ij,ij->i", X - vertices[ids], n)
    sub = A[ids][:, ids]
    sub = ((sub + sub @ sub) > 0).astype(np.float64)
    sub.setdiag(0)
    ok = keep.copy()
    for _ in range(iterations):
        w = ok.astype(np.float64)
        cnt = sub @ w
        mean_nb = (sub @ (w * h)) / np.maximum(cnt, 1e-9)
        dev = np.abs(h - mean_nb)
        tol = max(3.0 * np.median(dev[ok & (cnt > 0)]) if (ok & (cnt > 0)).any() else 0.0, min_tol)
        ok = keep & (cnt > 0) & (dev < tol)
    return ok


def normal_sweep(vertices: np.ndarray, normals: np.ndarray, triangles: np.ndarray, cameras: list[Camera],
                 images: list[np.ndarray], ids: np.ndarray, offsets: np.ndarray, blur: float, step_px: float,
                 greys: list[np.ndarray] | None = None, visibility: tuple | None = None,
                 blurred: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Multi-view photo consistency along the normals (a plane sweep, Collins 1996, per vertex):
    for each vertex the offset h in ``offsets`` (m) along its normal whose tangent-plane patch
    (PATCH x PATCH, ``step_px`` px apart in the reference view at 1024 px) has the highest
    cos-weighted mean NCC between the reference view (the one facing it most) and every other
    view that sees it; sub-step by a parabola through the best three.
    E_photo(h_i) = - sum_j c_ij NCC(I_j(P_j(X_i(h) + patch)), I_ref(P_ref(X_i(h) + patch))).
    Unlike eq:correspondence + triangulation, the unknown is the one number the Laplacian
    deformation uses (the offset along the normal) and every view votes on it at once.
    ``visibility``: (vis (N, M), cos (N, M)) from :func:`sweep_visibility`, else computed here.
    ``blurred``: the grey images already blurred by ``blur`` (:func:`blurred_greys`), else blurred here.
    Returns (h (M,), best score (M,), ok (M,): seen by >= 2 views, textured, peak inside the range)."""
    P = vertices[ids].astype(np.float64)
    n = normals[ids].astype(np.float64)
    N, M, S, Q = len(cameras), len(ids), len(offsets), PATCH * PATCH
    vis, cos = visibility if visibility is not None else sweep_visibility(vertices, normals, triangles, cameras, ids)
    ref = np.argmax(np.where(vis, cos, -np.inf), 0)
    t1, t2 = _tangent_frame(n)
    g = np.arange(PATCH) - (PATCH - 1) / 2.0
    ga, gb = [a.ravel() for a in np.meshgrid(g, g)]
    res = np.array([max(c.width, c.height) / 1024.0 for c in cameras])
    if blurred is None:
        greys = greys if greys is not None else [_grey(im) for im in images]
        blurred = blurred_greys(greys, cameras, blur)
    ims = blurred
    z_ref = np.stack([c.to_camera(P)[:, 2] for c in cameras])[ref, np.arange(M)]
    f_ref = np.array([c.K[0, 0] for c in cameras])[ref]
    hstep = step_px * res[ref] * z_ref / f_ref
    off32 = np.asarray(offsets, np.float32)[None, :, None, None]
    g32 = np.stack([ga, gb], 1).astype(np.float32)                      # (Q, 2)

    def patches(j: int, sel: np.ndarray):
        # X(h, q) = P + h n + hstep (ga_q t1 + gb_q t2) is affine in (h, ga, gb), so its homogeneous
        # projection K (R X + t) is one base point plus three per-vertex directions: summed in float32
        # over (vertex, offset, patch sample) instead of projecting the (M, S, Q, 3) points
        KR = cameras[j].K @ cameras[j].R
        base = (P[sel] @ KR.T + cameras[j].K @ cameras[j].t).astype(np.float32)         # (m, 3)
        along = (n[sel] @ KR.T).astype(np.float32)
        across = np.stack([(hstep[sel, None] * t1[sel]) @ KR.T, (hstep[sel, None] * t2[sel]) @ KR.T], 1)
        patch = np.einsum("qk,mkc->mqc", g32, across.astype(np.float32))                 # (m, Q, 3)
        hom = base[:, None, None] + off32 * along[:, None, None] + patch[:, None]        # (m, S, Q, 3)
        smp = _remap_xy(ims[j], hom[..., 0] / hom[..., 2], hom[..., 1] / hom[..., 2])
        zn, _, sd = _normalise(smp)
        return zn, sd[..., 0]

    ref_z = np.zeros((M, S, Q), np.float32)
    ref_sd = np.zeros((M, S), np.float32)
    for r in range(N):
        sel = np.flatnonzero(ref == r)
        if len(sel):
            ref_z[sel], ref_sd[sel] = patches(r, sel)
    score = np.zeros((M, S))
    wsum = np.zeros(M)
    for j in range(N):
        sel = np.flatnonzero(vis[j] & (ref != j))
        if len(sel):
            zj, _ = patches(j, sel)
            score[sel] += cos[j, sel, None] * (zj * ref_z[sel]).mean(-1)
            wsum[sel] += cos[j, sel]
    score /= np.maximum(wsum, 1e-9)[:, None]
    k = np.argmax(score, 1)
    kk = np.clip(k, 1, S - 2)
    r_ = np.arange(M)
    a, b, c = score[r_, kk - 1], score[r_, kk], score[r_, kk + 1]
    den = a - 2 * b + c
    frac = np.where(den < -1e-9, 0.5 * (a - c) / np.where(den < -1e-9, den, -1.0), 0.0)
    h = offsets[kk] + np.clip(frac, -1.0, 1.0) * (offsets[1] - offsets[0])
    ok = (wsum > 0) & (k > 0) & (k < S - 1) & (ref_sd.min(1) > 0.004)
    return h, score[r_, k], ok


def blurred_greys(greys: list[np.ndarray], cameras: list[Camera], blur: float) -> list[np.ndarray]:
    """The grey images blurred by ``blur`` px at 1024 px (scaled with each view's resolution)."""
    return [cv2.GaussianBlur(g, (0, 0), blur * max(c.width, c.height) / 1024.0) for g, c in zip(greys, cameras)]


def sweep_visibility(vertices: np.ndarray, normals: np.ndarray, triangles: np.ndarray, cameras: list[Camera],
                     ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vis (N, M), cos (N, M)): which views see the vertices ``ids`` well enough to vote in the sweep."""
    vis = np.zeros((len(cameras), len(ids)), bool)
    cos = np.zeros((len(cameras), len(ids)))
    for j, cam in enumerate(cameras):
        v, c = visible_vertices(vertices, normals, cam, triangles=triangles)
        vis[j], cos[j] = v[ids] & (c[ids] > SWEEP_MIN_COS), c[ids]
    return vis, cos


def sweep_refine(vertices: np.ndarray, triangles: np.ndarray, cameras: list[Camera], images: list[np.ndarray],
                 ids: np.ndarray, A: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, dict]:
    """The shape from :func:`normal_sweep`: a wide coarse sweep (blurred), a narrow fine one around
    its result, the confident offsets (NCC > SWEEP_MIN_SCORE) as handles of the Laplacian
    deformation; SWEEP_ROUNDS rounds, each from the previous mesh. The fine sweep's visibility is
    that of the coarse sweep's (unsmoothed) surface: an offset that jumped off its neighbours is
    hidden there and drops out (subject 3: 1.97 mm this way, 2.16 with the round's visibility).
    Returns (vertices, handle ids, stats)."""
    v = np.asarray(vertices, np.float64)
    greys = [_grey(im) for im in images]
    blurred = {blur: blurred_greys(greys, cameras, blur) for blur, _ in LEVELS}  # once for every round
    handles = np.zeros(0, int)
    stats = {}
    for rnd in range(SWEEP_ROUNDS):
        nrm = vertex_normals(v, triangles)
        h = np.zeros(len(ids))
        ok = np.ones(len(ids), bool)
        for (lo, hi, count), (blur, step) in zip(SWEEP_RANGES[min(rnd, 1)], LEVELS):
            vv = v.copy()
            vv[ids] += h[:, None] * nrm[ids]
            dh, score, good = normal_sweep(vv, nrm, triangles, cameras, images, ids, np.linspace(lo, hi, count),
                                           blur, step, greys, blurred=blurred[blur])
            h += dh
            ok &= good
        ok &= score > SWEEP_MIN_SCORE
        handles = ids[ok]
        stats[f"sweep_points_round{rnd + 1}"] = int(ok.sum())
        if ok.sum() < 20:
            break
        v = deform_to_points(v, triangles, handles, v[handles] + h[ok, None] * nrm[handles], A).astype(np.float64)
    return v.astype(np.float32), handles, stats


def landmark_deform(head, vertices: np.ndarray, cameras: list[Camera], views: list[ViewObservation],
                    handle_ids: np.ndarray, points: np.ndarray, *, landmark_weight=None,
                    handle_weight: float | None = None, iterations: int = 2) -> np.ndarray:
    """Laplacian deformation of ``vertices`` to the refined points (point-to-plane handles) that
    also keeps the embedded landmarks on their detections in every view (Botsch & Sorkine 2008
    with the coarse fit's landmark term added, linearised, relinearised ``iterations`` times)::

        E(d) = sum_c ||L d_c||^2 + w_h sum_i (n_i . (x_i + d_i - p_i))^2
             + w_l sum_j sum_l omega_l || (z_jl / f_j) (u_jl + A_jl R_j S_l sum_k b_lk d_lk - x_jl) ||^2

    ``landmark_weight``: w_l, one for all views or one per view (N,).
    d the (V, 3) displacement, L the cotangent Laplacian of ``vertices``, S_l = diag(1 - shrink_l)
    the head's landmark shrink (head.landmarks_for_view), A_jl the projection Jacobian, residuals
    turned into metres at the landmark's depth (z / f). Why: the detector's landmarks are the
    evidence the coarse fit matched; a photo-consistent shape that moves the embedded landmarks
    off them is refused by the refinement guard (REFINE_TOLERANCE), so the shape change the points
    ask for is solved together with the landmarks instead of scaled down afterwards."""
    from ..mesh.laplacian import cotangent_laplacian, factorize_spd
    from .fit import base_landmark_weights

    w_h = HANDLE_WEIGHT if handle_weight is None else handle_weight
    w_l = np.broadcast_to(np.asarray(LANDMARK_WEIGHT if landmark_weight is None else landmark_weight, np.float64),
                          (len(cameras),))
    x0 = np.asarray(vertices, np.float64)
    V = len(x0)
    L = cotangent_laplacian(x0, head.triangles)
    ltl = sp.kron((L.T @ L).tocsr(), sp.identity(3), format="csr")
    n = vertex_normals(x0, head.triangles)[handle_ids]
    # point-to-plane handles: w_h (n . d_i - h_i)^2
    rows = (3 * handle_ids[:, None] + np.arange(3)[None]).ravel()
    Hh = sp.coo_matrix((np.sqrt(w_h) * n.ravel(), (np.repeat(np.arange(len(handle_ids)), 3), rows)),
                       shape=(len(handle_ids), 3 * V)).tocsr()
    h = np.einsum("ij,ij->i", np.asarray(points, np.float64) - x0[handle_ids], n) * np.sqrt(w_h)
    tri = head.triangles[head.landmark_triangles]                       # (468, 3)
    bc = head.landmark_barycentrics.astype(np.float64)
    shrink = head.landmark_shape_shrink.astype(np.float64) if head.landmark_shape_shrink is not None \
        else np.zeros((len(tri), 3))
    omega = base_landmark_weights(head)
    omega = omega / omega.max()
    d = np.zeros(V * 3)
    for _ in range(iterations):
        x = x0 + d.reshape(V, 3)
        G_rows, r_all = [], []
        for cam, obs, wj in zip(cameras, views, w_l):
            lm = head.landmarks_for_view(x.astype(np.float32), cam.R, cam.t).astype(np.float64)
            Xc = cam.to_camera(lm)
            A = projection_jacobian(Xc, cam.K) @ cam.R                  # (468, 2, 3) d u / d landmark
            A = A * (1.0 - shrink)[:, None, :]                          # the shrink toward the mean face
            m_per_px = Xc[:, 2] / cam.K[0, 0]
            sw = np.sqrt(wj * omega) * m_per_px                        # (468,)
            r = (obs.landmarks - cam.project(lm)) * sw[:, None]         # (468, 2) metres
            # row (l, a) touches vertices tri[l, k] coordinate c with A[l, a, c] * bc[l, k]
            li, ai, ki, ci = np.meshgrid(np.arange(len(tri)), np.arange(2), np.arange(3), np.arange(3), indexing="ij")
            vals = (A[li, ai, ci] * bc[li, ki] * sw[li]).ravel()
            G_rows.append(sp.coo_matrix((vals, ((2 * li + ai).ravel(), (3 * tri[li, ki] + ci).ravel())),
                                        shape=(2 * len(tri), 3 * V)).tocsr())
            r_all.append(r.ravel())
        G = sp.vstack(G_rows).tocsr()
        r = np.concatenate(r_all)
        # normal equations in the total displacement: the landmark rows are linear about the current d
        M = ltl + Hh.T @ Hh + G.T @ G
        eps = 1e-9 * float(M.diagonal().mean())
        rhs = Hh.T @ h + G.T @ (r + G @ d)
        d = factorize_spd(M + eps * sp.identity(3 * V)).solve(rhs)
    return (x0 + d.reshape(V, 3)).astype(np.float32)


def eye_band(head, rings: int) -> np.ndarray:
    """(V,) bool: the vertices ``rings`` or fewer edges from an eye hole (none for ``rings`` < 0)."""
    if rings < 0:
        return np.zeros(head.n_vertices, bool)
    from ..head.complete import eye_loops, ring_distance

    return ring_distance(head, np.concatenate(eye_loops(head)), rings) <= rings


@bounded
def refine(head, vertices: np.ndarray, cameras: list[Camera], views: list[ViewObservation],
           images: list[np.ndarray], phi: np.ndarray, iterations: int = REFINE_ITERATIONS) -> Refinement:
    """``iterations`` rounds of :func:`refine_once`, each starting from the previous mesh and
    cameras (the patches and the reference rays get closer to the true surface each round)."""
    out = None
    stats = []
    for _ in range(iterations):
        out = refine_once(head, vertices, cameras, views, images, phi)
        stats.append(out.stats)
        if out.stats.get("points", 0) == 0:
            break
        vertices, cameras, phi = out.vertices, out.cameras, out.phi
    out.stats = dict(stats[-1], iterations=len(stats), points_per_iteration=[s.get("points", 0) for s in stats])
    return out


RELAYOUT_LAMBDA = 3.0     # identity prior against point-to-plane residuals of RELAYOUT_NOISE (tuning subjects 3, 4, no landmark term: 1, 3, 10, 30 gave 1.20, 1.19, 1.18, 1.22 mm mean)
RELAYOUT_NOISE = 0.001    # m, the refined surface's expected error
RELAYOUT_ITERATIONS = 8


@bounded
def relayout(head, vertices: np.ndarray, identity0: np.ndarray, cameras: list[Camera] | None = None,
             views: list[ViewObservation] | None = None, *, landmark_weight: float = 0.0,
             lam: float = RELAYOUT_LAMBDA, iterations: int = RELAYOUT_ITERATIONS) -> np.ndarray:
    """The refined face surface with its vertices laid out again by the identity model.

    The sweep and the deformation move vertices along their normals only, so where each vertex
    sits *on* the surface (which point of the face it stands for) stays where the coarse fit put it
    from the landmarks and the photo term. Here the identity weights and a similarity are fitted
    to the refined face surface (point-to-plane ICP, Chen & Medioni 1992, with the coarse fit's
    Gaussian identity prior and, with ``landmark_weight`` > 0, its landmark term)::

        E(alpha, s, R, t) = sum_i ( n_i . (s R X_i(alpha) + t - q_i) / RELAYOUT_NOISE )^2
                          + w_l sum_j sum_l omega_l || (P_j(s R L_jl(alpha) + t) - x_jl) / (sigma_lm s_j) ||^2
                          + lam || alpha / sigma_id ||^2

    (X_i the identity shape's face vertices, q_i / n_i the nearest point of the refined surface and
    its normal, L_jl the landmarks as the detector sees them, head.landmarks_for_view; Gauss-Newton
    in alpha, Umeyama for the similarity, alternated), and the fitted shape is moved onto the
    refined surface again (point-to-plane handles on every face vertex, :func:`deform_to_points`):
    the refined shape with the identity model's layout of it. Tuning subjects 3 and 4 of `bench
    enroll`, before the guard and the lid fit: 1.75 -> 1.34 and 1.06 -> 1.03 mm without the landmark
    term; with w_l = 0.3 1.47 and 1.03 (the landmarks' NME rises less). Returns (V, 3) float32."""
    from scipy.spatial import cKDTree

    from ..mesh.align import umeyama
    from ..mesh.geometry import face_normals
    from .fit import SIGMA_LM, base_landmark_weights

    face = head.groups["face"]
    ids = np.flatnonzero(face)
    target = np.asarray(vertices, np.float64)
    tris = head.triangles[face[head.triangles].all(1)]
    b = np.array([[i, j, 4 - i - j] for i in range(5) for j in range(5 - i)], float) / 4.0
    pts = np.einsum("sk,tkc->tsc", b, target[tris]).reshape(-1, 3)      # dense samples of the surface
    nrm = np.repeat(face_normals(target, tris), len(b), 0)
    tree = cKDTree(pts)
    basis = head.identity_basis.astype(np.float64)                     # (K, V, 3)
    sig2 = head.identity_sigma.astype(np.float64) ** 2
    mean = head.vertices.astype(np.float64)
    use_lm = landmark_weight > 0 and cameras is not None and views is not None
    if use_lm:
        tri = head.triangles[head.landmark_triangles]
        lm_basis = np.einsum("lk,nlkc->nlc", head.landmark_barycentrics.astype(np.float64), basis[:, tri])
        if head.landmark_shape_shrink is not None:
            lm_basis = lm_basis * (1.0 - head.landmark_shape_shrink.astype(np.float64))[None]
        omega = base_landmark_weights(head)
        omega = np.sqrt(landmark_weight * omega / omega.max())
    alpha = np.asarray(identity0, np.float64).copy()
    shape = mean + np.einsum("k,kvc->vc", alpha, basis)
    s, R, t = umeyama(shape[ids], target[ids])
    for _ in range(iterations):
        v = s * shape[ids] @ R.T + t
        _, nn = tree.query(v)
        rs = [np.einsum("ij,ij->i", v - pts[nn], nrm[nn]) / RELAYOUT_NOISE]
        Js = [np.einsum("ic,kic->ik", nrm[nn] @ (s * R), basis[:, ids]) / RELAYOUT_NOISE]
        if use_lm:
            placed = (s * shape @ R.T + t).astype(np.float32)
            for cam, o in zip(cameras, views):
                lm = head.landmarks_for_view(placed, cam.R, cam.t).astype(np.float64)
                sc = omega / (SIGMA_LM * o.scale)
                rs.append(((cam.project(lm) - o.landmarks) * sc[:, None]).ravel())
                A = projection_jacobian(cam.to_camera(lm), cam.K) @ cam.R @ (s * R)   # (468, 2, 3)
                Js.append((np.einsum("lac,klc->lak", A, lm_basis) * sc[:, None, None]).reshape(-1, len(alpha)))
        r, J = np.concatenate(rs), np.vstack(Js)
        alpha -= np.linalg.solve(J.T @ J + lam * np.diag(1.0 / sig2), J.T @ r + lam * alpha / sig2)
        shape = mean + np.einsum("k,kvc->vc", alpha, basis)
        _, nn = tree.query(s * shape[ids] @ R.T + t)
        s, R, t = umeyama(shape[ids], pts[nn])
    laid = s * shape @ R.T + t
    _, nn = tree.query(laid[ids])
    return deform_to_points(laid.astype(np.float32), head.triangles, ids, pts[nn], adjacency(head.triangles, len(laid)),
                            smooth_iters=0)


def refine_once(head, vertices: np.ndarray, cameras: list[Camera], views: list[ViewObservation],
                images: list[np.ndarray], phi: np.ndarray) -> Refinement:
    """eq:correspondence -> triangulation -> eq:bundle -> Laplacian deformation."""
    V = len(vertices)
    A = adjacency(head.triangles, V)
    normals = vertex_normals(vertices.astype(np.float64), head.triangles)
    region = head.groups["face"].copy()
    for g in REFINE_EXCLUDE:
        if g in head.groups:
            region &= ~head.groups[g]
    region &= ~eye_band(head, REFINE_EYE_RINGS)
    ids = np.flatnonzero(region)
    corr = dense_correspondences(vertices.astype(np.float64), normals, head.triangles, cameras, images, ids, A)
    obs = corr["obs"]
    has = (~np.isnan(obs[:, :, 0])).sum(0) >= 2
    stats = {"candidates": int(len(ids)), "pairs": corr["n_pairs"], "matched_pairs": corr["n_matched"]}
    if has.sum() < 20:
        stats["points"] = 0
        return Refinement(vertices.astype(np.float32), cameras, phi, np.zeros(0, int), np.zeros((0, 3)), stats)
    ids_p, obs_p = ids[has], obs[:, has]
    X0 = triangulate(cameras, obs_p)
    prior = vertices[ids_p].astype(np.float64)
    # a linear triangulation far off the coarse surface is a bad match: start those at the prior
    far = np.linalg.norm(X0 - prior, axis=1) > 0.01
    X0[far] = prior[far]
    X, cams, phi_new, err = bundle_adjust(X0, prior, obs_p, cameras, views, phi)
    X, cams = _back_to_coarse_frame(X, prior, cams)
    # drop observations with large residuals; keep points still seen twice
    thr = np.array([3.0 * SIGMA_OBS * v.scale for v in views])[:, None]
    good = ~np.isnan(err) & (err < thr)
    keep = (good.sum(0) >= 2) & (np.linalg.norm(X - prior, axis=1) < 0.008)
    keep &= offset_inliers(vertices, head.triangles, ids_p, X, keep, A)
    stats.update(points=int(keep.sum()), ba_rms_px=float(np.sqrt(np.nanmean(err ** 2))),
                 mean_offset_mm=float(1000 * np.linalg.norm(X[keep] - prior[keep], axis=1).mean()) if keep.any() else 0.0)
    if SHAPE_FROM_SWEEP:
        refined, handles, sweep_stats = sweep_refine(vertices, head.triangles, cams, images, ids, A)
        stats.update(sweep_stats)
        if len(handles) >= 20:
            return Refinement(refined, cams, phi_new, handles, refined[handles].astype(np.float64), stats)
    refined = deform_to_points(vertices, head.triangles, ids_p[keep], X[keep], A)
    return Refinement(refined, cams, phi_new, ids_p[keep], X[keep], stats)


UNFOLD_MIN_COS = 0.2  # a triangle whose normal turned by more than ~78 degrees from the coarse fit's is a fold
UNFOLD_STEPS = 8


def unfold(vertices: np.ndarray, coarse_vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, int]:
    """The refined shape with its folds taken back toward the coarse fit: where a triangle's normal
    turned past UNFOLD_MIN_COS against the coarse fit's (the sweep or the deformation pulled a vertex
    through its neighbours, mostly at grazing views under the chin), the offset of its vertices and
    their neighbours is halved, up to UNFOLD_STEPS times, until none is left; elsewhere nothing moves.
    Returns (vertices, triangles that were folded)."""
    from ..mesh.geometry import face_normals, vertex_adjacency

    out = np.asarray(vertices, np.float64).copy()
    base = np.asarray(coarse_vertices, np.float64)
    n0 = face_normals(base, triangles)
    A = vertex_adjacency(triangles, len(base))
    folded = 0
    for step in range(UNFOLD_STEPS):
        bad = _turned_over(out, n0, triangles)
        if step == 0:
            folded = int(bad.sum())
        if not bad.any():
            break
        near = np.zeros(len(base), bool)
        near[triangles[bad].ravel()] = True
        near |= (A @ near.astype(np.float64)) > 0
        out[near] = base[near] + 0.5 * (out[near] - base[near])
    return out.astype(np.float32), folded


def folded_triangles(vertices: np.ndarray, base_vertices: np.ndarray, triangles: np.ndarray) -> int:
    """How many triangles' normals turned past UNFOLD_MIN_COS against ``base_vertices``' (folds)."""
    from ..mesh.geometry import face_normals

    return int(_turned_over(vertices, face_normals(np.asarray(base_vertices, np.float64), triangles), triangles).sum())


def _turned_over(vertices: np.ndarray, base_normals: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(T,) bool: the triangles whose normal turned past UNFOLD_MIN_COS against ``base_normals``."""
    from ..mesh.geometry import face_normals

    return np.einsum("ij,ij->i", face_normals(np.asarray(vertices, np.float64), triangles), base_normals) < UNFOLD_MIN_COS
