"""Coarse multi-view fit: identity weights + per-view pose + focal length(s) (paper, "Blendshape
Construction", first stage; Garrido et al. 2016 style joint energy).

Energy (all residuals are dimensionless: divided by the noise level they are expected to have)::

    E = sum_j sum_l  w_jl * || (P_j(X_l(alpha)) - x_jl) / (sigma_lm * s_j) ||^2          landmarks
      + lambda_id * || alpha / sigma_id ||^2                                             identity prior
      + sum_g || (log phi_g - log phi_g0) / sigma_logf ||^2                               focal prior
      + photo_weight * sum_j sum_i || (I_j(P_j(v_i)) - rho_i * sum_k gamma_jk phi_k(n_i)) / sigma_c ||^2
                                                                                          eq:rendering

* ``s_j`` is the detected outer-eye-corner distance (landmarks 33-263) of view j in pixels, so a
  residual of 1 is ``sigma_lm`` (2 %) NME in every view whatever its resolution (the NME of docs/method.md).
  The paper's units (dlib pixels of one image size) do not transfer; this normalisation does.
* ``w_jl`` = the head's landmark stability weight x 0.2 on the face oval x a silhouette factor
  (|cos| between the model normal and the view ray: the detector slides oval points along the silhouette) x a Huber IRLS weight.
* Rotations are Rodrigues vectors (world -> OpenCV camera, camera.py), translations metres; the
  focal length is ``f = phi * image diagonal`` (so one phi is shared by photos resized from one
  camera), one phi per focal group (photos whose EXIF 35 mm focal lengths differ get their own).
* The photo term (eq:rendering) samples the (sRGB -> linear, blurred) image at the projected visible
  face vertices and compares it with per-vertex RGB albedo times the view's 2nd-order SH shading.
  Albedo, SH and visibility are re-estimated between Gauss-Newton solves (block coordinate descent,
  as in Garrido 2016); inside a solve they are constants, so the analytic Jacobian is exact.
  ``photo_weight`` (default 2) is the photo term's total weight relative to the landmark term; the
  bench (5 views, 1024 px) measured 1.28 mm with landmarks only, 1.09 with 1, 1.04 with 3: the
  detector's landmarks are biased toward an average face, the photo term is not.
* ``lambda_id`` (default 3) > 1 (the MAP value for independent landmark noise) because the
  detector's errors are correlated across landmarks and views.

Solver: ``scipy.optimize.least_squares`` (Levenberg-Marquardt, MINPACK; the problem is small and
dense: 87 identity + 6 per view + 1 per focal group parameters) with an analytic Jacobian; the pose
is initialised by ``cv2.solvePnP`` (SQPnP, then LM) on the mean head's embedded landmarks.
Unit conversions of the constants: SIGMA_LM 2 % of the eye-corner distance (about 1.8 mm on a face),
SIGMA_COLOUR 0.05 in linear RGB [0, 1], focal priors in log units (0.35 without EXIF, 0.05 with).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..camera import Camera, pixels, projection_jacobian
from ..face.metrics import eye_corner_distance
from ..head import landmark_groups
from ..mesh.geometry import vertex_normals
from ..mesh.rig import evaluate_rig
from ..texture.color import srgb_to_linear
from ..threads import bounded

# The face-oval landmarks: the detector slides them along the silhouette, so they get a low weight.
FACE_OVAL = np.array(landmark_groups.FACE_OVAL)

SIGMA_LM = 0.02        # expected landmark noise: 2 % of the eye-corner distance (the detector on renders)
SIGMA_LOGF = 0.35      # focal prior without EXIF (log units, ~ +-40 %)
SIGMA_LOGF_EXIF = 0.05
SIGMA_COLOUR = 0.05    # photo term noise, linear RGB in [0, 1]
DEFAULT_PHI = 50.0 / 43.27  # 50 mm-equivalent lens: f / image diagonal (35 mm film diagonal 43.27 mm)
OVAL_WEIGHT = 0.2


@dataclass
class ViewObservation:
    """One view as the fit sees it."""
    landmarks: np.ndarray            # (468, 2) detected pixels
    width: int
    height: int
    image: np.ndarray | None = None  # RGB uint8, for the photo term (eq:rendering)
    focal_group: int = 0
    phi0: float = DEFAULT_PHI        # focal prior, f / diagonal
    phi_known: bool = False          # from EXIF

    @property
    def diagonal(self) -> float:
        return float(np.hypot(self.width, self.height))

    @property
    def scale(self) -> float:
        """Detected outer eye-corner distance, px (the NME normaliser)."""
        return eye_corner_distance(self.landmarks)


@dataclass
class CoarseFit:
    identity: np.ndarray             # (K,)
    vertices: np.ndarray             # (V, 3) float32, neutral of the fitted identity
    cameras: list[Camera]
    phi: np.ndarray                  # (G,) focal / diagonal per focal group
    nme: np.ndarray                  # (N,) reprojection NME per view, percent (all 468 landmarks)
    landmark_error_px: np.ndarray    # (N, 468)
    sh: np.ndarray                   # (N, 9, 3) SH lighting per view (linear RGB)
    albedo: np.ndarray | None        # (V, 3) per-vertex linear RGB albedo (face vertices seen), else None
    cost: float = 0.0
    info: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------------- geometry ----

# The head's landmark correction (head.landmarks_for_view: view-dependent offsets and the shrink toward
# the mean face, magic_mirror_addon/head/view_correction.py) in the coarse fit. bench enroll, surface
# error 5 / 3 / 1 views (coarse 5 views): 0.888 / 0.960 / 1.372 mm (1.078) with it, 0.938 / 0.971 /
# 1.382 (1.140) with the fixed embedding; the view offsets alone gave 0.934 / 1.040 / 1.377 (1.146).
VIEW_CORRECTION = True


def visible_vertices(vertices: np.ndarray, normals: np.ndarray, cam: Camera, *, min_cos: float = 0.15,
                     depth_tol: float = 0.004, grid: int = 320, triangles: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(visible (V,) bool, cos between normal and the ray to the camera (V,)).

    Visible = inside the image, facing the camera (cos > ``min_cos``) and within ``depth_tol``
    metres of the z-buffer at its pixel. With ``triangles`` the z-buffer is the rasterized mesh
    (texture/raster.py, at ``grid`` px on the long side); without, vertex depths splatted into the
    grid and min-filtered (dense meshes only).
    """
    pc = cam.to_camera(vertices)
    z = pc[:, 2]
    uv = cam.project(vertices)
    ray = cam.center[None, :] - vertices
    cos = np.einsum("ij,ij->i", normals, ray) / np.maximum(np.linalg.norm(ray, axis=1), 1e-12)
    s = min(1.0, grid / max(cam.width, cam.height))
    inside = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 1] >= -0.5) & (uv[:, 0] < cam.width - 0.5) & (uv[:, 1] < cam.height - 0.5)
    if triangles is not None:
        from ..texture.photo import depth_buffer  # the texture bake's z-buffer
        zbuf = depth_buffer(vertices, triangles, cam, scale=s)
        h, w = zbuf.shape
        ix = np.clip(np.rint((uv[:, 0] + 0.5) * s - 0.5).astype(int), 0, w - 1)
        iy = np.clip(np.rint((uv[:, 1] + 0.5) * s - 0.5).astype(int), 0, h - 1)
        # the nearest of the 3x3 neighbourhood: a vertex on a silhouette edge is not self-occluded
        zbuf = cv2.erode(zbuf.astype(np.float32), np.ones((3, 3), np.uint8))
    else:
        g = int(round(max(cam.width, cam.height) * s))
        ix = np.clip((uv[:, 0] * s).astype(int), 0, g - 1)
        iy = np.clip((uv[:, 1] * s).astype(int), 0, g - 1)
        zbuf = np.full((g, g), np.inf, np.float32)
        sel = inside & (cos > 0)
        np.minimum.at(zbuf, (iy[sel], ix[sel]), z[sel].astype(np.float32))
        zbuf = cv2.erode(zbuf, np.ones((3, 3), np.uint8))
    vis = inside & (cos > min_cos) & (z <= zbuf[iy, ix] + depth_tol)
    return vis, cos


def landmark_basis(head) -> tuple[np.ndarray, np.ndarray]:
    """Embedded landmarks of the mean head (468, 3) and their identity basis (K, 468, 3)."""
    tri = head.triangles[head.landmark_triangles]          # (468, 3) vertex ids
    bc = head.landmark_barycentrics.astype(np.float64)
    mean = np.einsum("lk,lkc->lc", bc, head.vertices[tri].astype(np.float64))
    basis = np.einsum("lk,nlkc->nlc", bc, head.identity_basis[:, tri].astype(np.float64))
    return mean, basis


def identity_shape(head, identity: np.ndarray) -> np.ndarray:
    return evaluate_rig(head.vertices.astype(np.float64), head.identity_basis, identity).astype(np.float32)


def focal_px(phi: float, obs: ViewObservation) -> float:
    return float(phi) * obs.diagonal


def make_camera(rvec: np.ndarray, t: np.ndarray, f: float, obs: ViewObservation) -> Camera:
    K = np.array([[f, 0, (obs.width - 1) / 2.0], [0, f, (obs.height - 1) / 2.0], [0, 0, 1.0]])
    return Camera(K, cv2.Rodrigues(np.asarray(rvec, float))[0], np.asarray(t, float), obs.width, obs.height)


def camera_yaw_pitch(cam: Camera) -> tuple[float, float]:
    """Viewing direction of the camera relative to the head (degrees; orbit_camera's convention)."""
    d = cam.center / max(np.linalg.norm(cam.center), 1e-12)
    return float(np.degrees(np.arctan2(d[0], -d[1]))), float(np.degrees(np.arcsin(np.clip(d[2], -1, 1))))


def init_pose(model_pts: np.ndarray, image_pts: np.ndarray, f: float, obs: ViewObservation,
              weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pose (rvec, t) of the mean head from 2D-3D landmark pairs (cv2.solvePnP, SQPnP then LM)."""
    sel = np.ones(len(model_pts), bool) if weights is None else weights >= 0.5 * weights.max()
    K = make_camera(np.zeros(3), np.zeros(3), f, obs).K
    obj = model_pts[sel].astype(np.float64).reshape(-1, 1, 3)
    img = image_pts[sel].astype(np.float64).reshape(-1, 1, 2)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_EPNP)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
    return rvec.ravel(), tvec.ravel()


# ------------------------------------------------------------------------- projection + Jacobian ----

def _project_jac(P: np.ndarray, dP_dalpha: np.ndarray | None, rvec: np.ndarray, t: np.ndarray, f: float,
                 c: np.ndarray):
    """Pixels of model points P (M,3) and the Jacobians w.r.t. alpha (M,2,K), rvec (M,2,3), t (M,2,3),
    log phi (M,2)."""
    R, dR = cv2.Rodrigues(rvec)
    Xc = P @ R.T + t
    K = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
    uv = pixels(Xc, K)
    A = projection_jacobian(Xc, K)  # d uv / d Xc  (M, 2, 3)
    dXc_dr = np.stack([P @ dR[m].reshape(3, 3).T for m in range(3)], axis=2)   # (M, 3, 3)
    J_r = A @ dXc_dr
    J_t = A
    J_f = uv - c  # d uv / d log f
    J_a = None
    if dP_dalpha is not None:
        # dXc/dalpha = R @ B_k  -> (M, 3, K)
        BR = np.einsum("ij,kmj->mik", R, dP_dalpha)
        J_a = A @ BR
    return uv, J_a, J_r, J_t, J_f


def _srgb_to_linear(img: np.ndarray) -> np.ndarray:
    return srgb_to_linear(img.astype(np.float32) / 255.0).astype(np.float32)


@dataclass
class _PhotoImage:
    img: np.ndarray     # (h, w, 3) linear RGB, blurred, at working scale
    gx: np.ndarray
    gy: np.ndarray
    scale: float        # working px per original px


def _photo_image(rgb: np.ndarray, max_side: int = 512, blur_px: float = 1.5) -> _PhotoImage:
    s = min(1.0, max_side / max(rgb.shape[:2]))
    img = rgb if s == 1.0 else cv2.resize(rgb, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    lin = cv2.GaussianBlur(_srgb_to_linear(img), (0, 0), blur_px)
    gx = cv2.Sobel(lin, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(lin, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    return _PhotoImage(lin, gx, gy, s)


def _sample(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples (M, C) at pixel positions uv (M, 2)."""
    mx = uv[:, 0].astype(np.float32).reshape(-1, 1)
    my = uv[:, 1].astype(np.float32).reshape(-1, 1)
    out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(len(uv), -1)


# --------------------------------------------------------------------------------------- solver ----

class _Problem:
    """Residuals and analytic Jacobian of the coarse energy for fixed weights/targets."""

    def __init__(self, head, views: list[ViewObservation], n_groups: int, *, lambda_id: float,
                 fixed_identity: np.ndarray | None, view_correction: bool = False):
        self.head, self.views = head, views
        self.N, self.G = len(views), n_groups
        self.K = 0 if fixed_identity is not None else head.identity_basis.shape[0]
        self.fixed_identity = fixed_identity
        self.lambda_id = lambda_id
        self.sigma_id = np.maximum(head.identity_sigma.astype(np.float64), 1e-9)
        self.lm_mean, self.lm_basis = landmark_basis(head)
        if view_correction and head.landmark_shape_shrink is not None:
            # the detector reproduces only part of the shape's deviation (head.landmarks_for_view): linear
            self.lm_basis = self.lm_basis * (1.0 - head.landmark_shape_shrink.astype(np.float64))[None]
        self.lm_w = np.zeros((self.N, 468))     # sqrt weights set by the outer loop
        # per-view landmark offsets (head.landmark_view_offsets at the view's current pose), set by the
        # outer loop and constant within a solve, so the analytic Jacobian stays exact
        self.lm_offset = np.zeros((self.N, 468, 3))
        self.photo: list[tuple] = [None] * self.N  # (vertex ids, target (M,3), sqrt weight, _PhotoImage)
        self._cache = (None, None, None)

    # parameter layout
    def split(self, x: np.ndarray):
        a = x[: self.K] if self.K else self.fixed_identity
        poses = x[self.K: self.K + 6 * self.N].reshape(self.N, 6)
        logphi = x[self.K + 6 * self.N:]
        return a, poses, logphi

    def evaluate(self, x: np.ndarray):
        if self._cache[0] is not None and np.array_equal(self._cache[0], x):
            return self._cache[1], self._cache[2]
        head, K, N = self.head, self.K, self.N
        a, poses, logphi = self.split(x)
        n_x = len(x)
        res, rows = [], []
        lm_pts = evaluate_rig(self.lm_mean, self.lm_basis, a)
        need_shape = any(p is not None for p in self.photo)
        verts = identity_shape(head, a).astype(np.float64) if need_shape else None
        for j, v in enumerate(self.views):
            rvec, t = poses[j, :3], poses[j, 3:]
            g = v.focal_group
            f = np.exp(logphi[g]) * v.diagonal
            c = np.array([(v.width - 1) / 2.0, (v.height - 1) / 2.0])
            uv, Ja, Jr, Jt, Jf = _project_jac(lm_pts + self.lm_offset[j], self.lm_basis if K else None, rvec, t, f, c)
            w = (self.lm_w[j] / (SIGMA_LM * v.scale))[:, None]
            r = (w * (uv - v.landmarks)).ravel()
            J = np.zeros((len(r), n_x))
            if K:
                J[:, :K] = (w[:, :, None] * Ja).reshape(-1, K)
            J[:, K + 6 * j: K + 6 * j + 3] = (w[:, :, None] * Jr).reshape(-1, 3)
            J[:, K + 6 * j + 3: K + 6 * j + 6] = (w[:, :, None] * Jt).reshape(-1, 3)
            J[:, K + 6 * N + g] = (w * Jf).ravel()
            res.append(r)
            rows.append(J)
            if self.photo[j] is not None:
                ids, target, sw, pim = self.photo[j]
                dP = head.identity_basis[:, ids].astype(np.float64) if K else None
                uvp, Ja, Jr, Jt, Jf = _project_jac(verts[ids], dP, rvec, t, f, c)
                q = uvp * pim.scale
                col = _sample(pim.img, q)
                gx, gy = _sample(pim.gx, q), _sample(pim.gy, q)          # (M, 3) per channel
                G = np.stack([gx, gy], 2) * pim.scale                    # d I / d uv  (M, 3, 2)
                sw3 = sw / SIGMA_COLOUR
                r = (sw3[:, None] * (col - target)).ravel()
                Jp = np.zeros((len(r), n_x))
                scale = sw3[:, None, None]
                if K:
                    Jp[:, :K] = (scale * (G @ Ja)).reshape(-1, K)
                Jp[:, K + 6 * j: K + 6 * j + 3] = (scale * (G @ Jr)).reshape(-1, 3)
                Jp[:, K + 6 * j + 3: K + 6 * j + 6] = (scale * (G @ Jt)).reshape(-1, 3)
                Jp[:, K + 6 * N + g] = (scale[:, :, 0] * (G @ Jf[:, :, None])[:, :, 0]).ravel()
                res.append(r)
                rows.append(Jp)
        if K:
            s = np.sqrt(self.lambda_id) / self.sigma_id
            res.append(s * a)
            Jp = np.zeros((K, n_x))
            Jp[np.arange(K), np.arange(K)] = s
            rows.append(Jp)
        for g in range(self.G):
            members = [v for v in self.views if v.focal_group == g]
            known = any(v.phi_known for v in members)
            sig = SIGMA_LOGF_EXIF if known else SIGMA_LOGF
            phi0 = members[0].phi0 if members else DEFAULT_PHI
            res.append(np.array([(logphi[g] - np.log(phi0)) / sig]))
            Jp = np.zeros((1, n_x))
            Jp[0, K + 6 * N + g] = 1.0 / sig
            rows.append(Jp)
        r, J = np.concatenate(res), np.vstack(rows)
        self._cache = (x.copy(), r, J)
        return r, J

    def fun(self, x):
        return self.evaluate(x)[0]

    def jac(self, x):
        return self.evaluate(x)[1]


def _landmark_errors(prob: _Problem, x: np.ndarray) -> tuple[np.ndarray, list[Camera]]:
    a, poses, logphi = prob.split(x)
    lm = evaluate_rig(prob.lm_mean, prob.lm_basis, a)
    errs, cams = [], []
    for j, v in enumerate(prob.views):
        cam = make_camera(poses[j, :3], poses[j, 3:], np.exp(logphi[v.focal_group]) * v.diagonal, v)
        errs.append(np.linalg.norm(cam.project(lm + prob.lm_offset[j]) - v.landmarks, axis=1))
        cams.append(cam)
    return np.array(errs), cams


def _set_view_offsets(prob: _Problem, cams: list[Camera]) -> None:
    """The head's view-dependent landmark correction at each view's current pose (the head's origin is
    the world origin here, so the camera (R, t) is the head->camera pose)."""
    for j, cam in enumerate(cams):
        prob.lm_offset[j] = prob.head.landmark_view_offsets(cam.R, cam.t)


def base_landmark_weights(head) -> np.ndarray:
    w = np.clip(head.landmark_weights.astype(np.float64), 0.0, None).copy()
    w[FACE_OVAL] *= OVAL_WEIGHT
    return w


@bounded
def fit_coarse(head, views: list[ViewObservation], *, photo_weight: float = 2.0, lambda_id: float = 3.0,
               outer_iterations: int = 4, fixed_identity: np.ndarray | None = None,
               init: CoarseFit | None = None, photo_vertices: np.ndarray | None = None,
               max_nfev: int = 40, view_correction: bool = VIEW_CORRECTION) -> CoarseFit:
    """Fit identity (unless ``fixed_identity``), poses and focal groups to all views.

    Landmark reprojection + identity prior + (``photo_weight`` > 0 and images given) eq:rendering
    photo consistency. ``photo_weight`` is the photo term's total weight relative to the landmark
    term (both normalised by their row counts, so it means the same for any number of vertices).
    ``view_correction``: add the head's view-dependent landmark offsets (head.landmarks_for_view),
    recomputed from the current poses before every outer iteration.
    """
    from ..texture.sh import shade  # eq:rendering's lighting model

    N = len(views)
    G = max(v.focal_group for v in views) + 1
    prob = _Problem(head, views, G, lambda_id=lambda_id, fixed_identity=fixed_identity,
                    view_correction=view_correction)
    K = prob.K
    base_w = base_landmark_weights(head)

    # initial parameters
    if init is not None:
        a0 = init.identity if K else np.zeros(0)
        poses0, logphi0 = [], np.log(np.asarray(init.phi, float))
        for cam in init.cameras:
            poses0.append(np.r_[cv2.Rodrigues(cam.R)[0].ravel(), cam.t])
        poses0 = np.array(poses0)
    else:
        a0 = np.zeros(K)
        logphi0 = np.zeros(G)
        for g in range(G):
            members = [v for v in views if v.focal_group == g]
            logphi0[g] = np.log(members[0].phi0 if members else DEFAULT_PHI)
        shape0 = prob.lm_mean + (np.tensordot(fixed_identity, prob.lm_basis, axes=1) if fixed_identity is not None else 0)
        poses0 = np.array([np.r_[init_pose(shape0, v.landmarks, np.exp(logphi0[v.focal_group]) * v.diagonal,
                                          v, base_w)] for v in views])
    x = np.r_[a0, poses0.ravel(), logphi0]

    use_photo = photo_weight > 0 and all(v.image is not None for v in views)
    pims = [_photo_image(v.image) for v in views] if use_photo else None
    if photo_vertices is None:
        photo_vertices = face_photo_vertices(head)
    sh = np.zeros((N, 9, 3))
    albedo = None
    lm_normals_tri = head.triangles[head.landmark_triangles]
    result = None
    for it in range(outer_iterations):
        a, poses, logphi = prob.split(x)
        errs, cams = _landmark_errors(prob, x)
        if view_correction:
            _set_view_offsets(prob, cams)
            errs, cams = _landmark_errors(prob, x)
        verts = identity_shape(head, a).astype(np.float64)
        normals = vertex_normals(verts, head.triangles)
        lm_n = normals[lm_normals_tri].mean(1)
        lm_n /= np.linalg.norm(lm_n, axis=1, keepdims=True)
        lm_pts = evaluate_rig(prob.lm_mean, prob.lm_basis, a)
        for j, v in enumerate(views):
            # silhouette factor and Huber IRLS weight (k = 2 sigma)
            ray = cams[j].center[None] - lm_pts
            cos = np.einsum("ij,ij->i", lm_n, ray) / np.linalg.norm(ray, axis=1)
            sil = np.clip(np.abs(cos) / 0.4, 0.15, 1.0)
            e = errs[j] / (SIGMA_LM * v.scale)
            hub = np.where(e <= 2.0, 1.0, 2.0 / np.maximum(e, 1e-9)) if it > 0 else np.ones(468)
            prob.lm_w[j] = np.sqrt(base_w * sil * hub)
        if use_photo and it > 0:   # first solve: landmarks only, to get into the photo term's basin
            albedo, sh[:], obs_cols = estimate_albedo_sh(verts, normals, cams, pims, head, photo_vertices,
                                                        return_samples=True)
            n_lm_rows = 2 * 468 * N
            n_ph_rows = 3 * sum(len(o[0]) for o in obs_cols)
            for j, (ids, col, cos) in enumerate(obs_cols):
                target = shade(albedo[ids], normals[ids], sh[j])
                sw = np.sqrt(photo_weight * n_lm_rows / max(n_ph_rows, 1) * np.clip(cos, 0, 1)
                             * float(np.mean(base_w)))
                prob.photo[j] = (ids, target, sw, pims[j])
        prob._cache = (None, None, None)
        result = least_squares(prob.fun, x, jac=prob.jac, method="lm", x_scale="jac", max_nfev=max_nfev,
                               ftol=1e-6, xtol=1e-7, gtol=1e-8)
        x = result.x

    a, poses, logphi = prob.split(x)
    errs, cams = _landmark_errors(prob, x)
    if view_correction:
        _set_view_offsets(prob, cams)
        errs, cams = _landmark_errors(prob, x)
    nme = 100.0 * errs.mean(1) / np.array([v.scale for v in views])
    return CoarseFit(identity=np.asarray(a, float).copy(), vertices=identity_shape(head, a), cameras=cams,
                     phi=np.exp(logphi), nme=nme, landmark_error_px=errs, sh=sh, albedo=albedo,
                     cost=float(result.cost), info={"nfev": int(result.nfev), "photo": bool(use_photo)})


def face_photo_vertices(head, max_count: int = 800) -> np.ndarray:
    """Face-region vertex ids (no eyes) used by the photo term, subsampled to ``max_count``."""
    region = head.groups["face"].copy()
    if "eyes" in head.groups:
        region &= ~head.groups["eyes"]
    ids = np.flatnonzero(region)
    return ids[:: int(np.ceil(len(ids) / max_count))] if len(ids) > max_count else ids


@bounded
def estimate_albedo_sh(vertices: np.ndarray, normals: np.ndarray, cameras: list[Camera], images: list,
                       head, ids: np.ndarray | None = None, *, iterations: int = 2, return_samples: bool = False):
    """eq:rendering inverted: per-vertex linear RGB albedo (V, 3) (zero where no view sees the
    vertex) and SH lighting per view (N, 9, 3), by alternating least squares on the colours sampled
    at the visible face vertices (cos-weighted). ``images``: RGB uint8 or prepared _PhotoImage."""
    from ..texture.sh import fit_sh_lighting, shade

    pims = [im if isinstance(im, _PhotoImage) else _photo_image(im) for im in images]
    ids = face_photo_vertices(head) if ids is None else ids
    samples = []
    for cam, pim in zip(cameras, pims):
        vis, cos = visible_vertices(vertices, normals, cam, triangles=head.triangles)
        sel = ids[vis[ids]]
        col = _sample(pim.img, cam.project(vertices[sel]) * pim.scale)
        samples.append((sel, col, cos[sel]))
    V = len(vertices)
    acc = np.zeros((V, 3))
    wsum = np.zeros((V, 1))
    for sel, col, cos in samples:
        acc[sel] += col * cos[:, None]
        wsum[sel] += cos[:, None]
    albedo = acc / np.maximum(wsum, 1e-9)
    sh = np.zeros((len(cameras), 9, 3))
    for _ in range(iterations):
        for j, (sel, col, cos) in enumerate(samples):
            if len(sel) >= 9:
                sh[j] = fit_sh_lighting(col, albedo[sel], normals[sel], weights=cos)
        acc = np.zeros((V, 3))
        wsum = np.zeros((V, 3))
        for j, (sel, col, cos) in enumerate(samples):
            sv = shade(1.0, normals[sel], sh[j])
            acc[sel] += col * sv * cos[:, None]
            wsum[sel] += sv * sv * cos[:, None]
        albedo = np.where(wsum > 1e-9, acc / np.maximum(wsum, 1e-9), albedo)
    if return_samples:
        return albedo, sh, samples
    return albedo, sh


def reprojection_nme(head, vertices: np.ndarray, cameras: list[Camera], views: list[ViewObservation],
                     view_correction: bool = VIEW_CORRECTION) -> np.ndarray:
    """Per-view NME (%) of the embedded landmarks of ``vertices`` (with the head's view correction at
    each camera's pose if ``view_correction``) against the detected ones."""
    def lm(c):
        return head.landmarks_for_view(vertices, c.R, c.t) if view_correction else head.landmarks(vertices)
    return np.array([100.0 * np.linalg.norm(c.project(lm(c)) - v.landmarks, axis=1).mean() / v.scale
                     for c, v in zip(cameras, views)])


def repose_to_landmarks(head, vertices: np.ndarray, cameras: list[Camera], views: list[ViewObservation],
                        iterations: int = 3) -> list[Camera]:
    """Each camera's pose re-solved on the detected landmarks for a fixed shape (intrinsics kept):
    cv2.solvePnP (iterative LM from the current pose) on the well-detected landmarks, the view
    correction re-evaluated at each new pose. The refinement's bundle adjustment (eq:bundle) poses
    the cameras on photo correspondences only; this puts the landmarks back on the detections."""
    import cv2

    w = base_landmark_weights(head)
    sel = w >= 0.5 * w.max()
    out = []
    for cam, obs in zip(cameras, views):
        R, t = np.asarray(cam.R, np.float64), np.asarray(cam.t, np.float64)
        img = np.asarray(obs.landmarks, np.float64)[sel].reshape(-1, 1, 2)
        for _ in range(iterations):
            pts = head.landmarks_for_view(vertices, R, t).astype(np.float64)[sel].reshape(-1, 1, 3)
            rvec = cv2.Rodrigues(R)[0]
            ok, rvec, tvec = cv2.solvePnP(pts, img, np.asarray(cam.K, np.float64), None, rvec.copy(),
                                          t.reshape(3, 1).copy(), useExtrinsicGuess=True,
                                          flags=cv2.SOLVEPNP_ITERATIVE)
            if not ok or not np.all(np.isfinite(tvec)):
                break
            R, t = cv2.Rodrigues(rvec)[0], tvec.ravel()
        out.append(Camera(np.asarray(cam.K).copy(), R, t, cam.width, cam.height))
    return out
