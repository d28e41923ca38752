"""Coarse fit and refinement maths on synthetic data (no Blender): landmarks projected from a known
head through known cameras, and the pieces of eq:bundle / eq:correspondence on exact inputs."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.camera import orbit_camera
from magic_mirror_addon.enroll.fit import (ViewObservation, camera_yaw_pitch, fit_coarse, identity_shape,
                                           vertex_normals, visible_vertices)
from magic_mirror_addon.enroll.refine import bundle_adjust, triangulate
from magic_mirror_addon.mesh.align import umeyama


@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head
    return load_head()


def _views(head, identity, poses, noise_px, rng, size=(800, 1000), f=1100.0):
    v = identity_shape(head, identity)
    lm = head.landmarks(v)
    pivot = lm[[33, 263]].mean(0) + np.array([0.0, 0.09, -0.02])
    cams, obs = [], []
    for yaw, pitch in poses:
        cam = orbit_camera(yaw, pitch, 0.6, pivot, f, *size)
        # where the detector puts them: the embedding with the head's landmark correction (what the fit models)
        u = cam.project(head.landmarks_for_view(v, cam.R, cam.t)) + rng.normal(size=(468, 2)) * noise_px
        cams.append(cam)
        obs.append(ViewObservation(u, size[0], size[1], None, 0, f / np.hypot(*size) * 1.1))
    return v, cams, obs


def _rot_err_deg(Ra, Rb):
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_coarse_fit_recovers_identity_pose_and_focal(head):
    rng = np.random.default_rng(3)
    alpha = rng.normal(size=len(head.identity_sigma)) * head.identity_sigma
    gt, cams, obs = _views(head, alpha, [(0, 0), (-30, 5), (30, -5)], 0.4, rng)
    # lambda_id = 1: the MAP weight for i.i.d. landmark noise, which this data has (the default is
    # larger for the detector's correlated errors)
    fit = fit_coarse(head, obs, photo_weight=0.0, lambda_id=1.0)
    face = head.groups["face"]
    err = 1000 * np.linalg.norm(fit.vertices[face] - gt[face], axis=1).mean()
    mean_err = 1000 * np.linalg.norm(head.vertices[face] - gt[face], axis=1).mean()
    # the fit explains the landmarks to the noise level (0.4 px ~ 0.3 % of the eye distance)
    assert fit.nme.max() < 0.6
    # the face is much closer to the truth than the mean head, and in absolute terms
    assert err < 0.5 * mean_err and err < 1.2, (err, mean_err)
    for c, c0 in zip(fit.cameras, cams):
        assert _rot_err_deg(c.R, c0.R) < 0.8
        assert np.linalg.norm(c.center - c0.center) < 0.015       # metres, at 0.6 m
    assert abs(fit.cameras[0].K[0, 0] / 1100.0 - 1) < 0.06      # started 10 % off
    # the identity coefficients that matter are recovered: most of the variance, correlation
    # (orthonormal basis: coefficient error = RMS vertex error over the whole head)
    rel = np.sum((fit.identity - alpha) ** 2) / np.sum(alpha ** 2)
    assert rel < 0.3, rel


def test_coarse_fit_mean_head_is_fixed_point_and_pose_only_fit(head):
    rng = np.random.default_rng(4)
    zero = np.zeros(len(head.identity_sigma))
    _, cams, obs = _views(head, zero, [(10, 0)], 0.0, rng)
    fit = fit_coarse(head, obs, photo_weight=0.0, fixed_identity=zero)
    assert fit.nme[0] < 0.05
    yaw, pitch = camera_yaw_pitch(fit.cameras[0])
    assert abs(yaw - 10) < 0.5 and abs(pitch) < 0.5


def test_bundle_adjustment_recovers_points_from_exact_correspondences(head):
    """eq:bundle: exact projections of perturbed points, cameras and focal started off."""
    rng = np.random.default_rng(5)
    v = head.vertices.astype(np.float64)
    ids = np.flatnonzero(head.groups["face"])[::7]
    pts = v[ids] + rng.normal(size=(len(ids), 3)) * 0.0015
    _, cams, obs = _views(head, np.zeros(len(head.identity_sigma)), [(0, 0), (-25, 0), (25, 5)], 0.0, rng)
    normals = vertex_normals(v, head.triangles)
    o = np.full((3, len(ids), 2), np.nan)
    for j, c in enumerate(cams):
        vis, _ = visible_vertices(v, normals, c, triangles=head.triangles)
        o[j, vis[ids]] = c.project(pts[vis[ids]])
    seen2 = (~np.isnan(o[:, :, 0])).sum(0) >= 2
    ids, pts, o = ids[seen2], pts[seen2], o[:, seen2]
    X0 = triangulate(cams, o)
    assert np.abs(X0 - pts).max() < 1e-6                        # DLT is exact on exact data
    # perturb the cameras' translation by 2 mm and the focal by 3 %: BA pulls them back
    from magic_mirror_addon.camera import Camera
    bad = [Camera(c.K.copy(), c.R, c.t + rng.normal(size=3) * 0.002, c.width, c.height) for c in cams]
    phi = np.array([cams[0].K[0, 0] / obs[0].diagonal * 1.03])
    X, cams2, phi2, err = bundle_adjust(triangulate(bad, o), v[ids], o, bad, obs, phi)
    assert np.nanmean(err) < 0.3                                 # px
    s, R, t = umeyama(X, pts)
    aligned = s * X @ R.T + t
    assert 1000 * np.linalg.norm(aligned - pts, axis=1).mean() < 0.3    # mm, up to the gauge
