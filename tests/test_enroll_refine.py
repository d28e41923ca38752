"""The refinement's shape steps on real inputs: the multi-view normal sweep (refine.normal_sweep) on
Blender renders of a known head with its true cameras (tools/blender_render.py via
magic_mirror_dev/subjects.py, cached in models/cache/enroll_tests/), and the Laplacian deformation
with the landmark term (refine.landmark_deform) on landmarks projected from a known head."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.camera import orbit_camera
from magic_mirror_addon.enroll.fit import ViewObservation, identity_shape, reprojection_nme
from magic_mirror_addon.enroll.refine import adjacency, eye_band, landmark_deform, normal_sweep, sweep_refine
from magic_mirror_addon.mesh.geometry import vertex_normals
from magic_mirror_addon.paths import CACHE_DIR

SIZE = 384
VIEWS_A = [(0.0, 0.0), (-30.0, 0.0), (30.0, 0.0)]


@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head
    return load_head()


@pytest.fixture(scope="module")
def subject(head, landmarker):
    """Subject A of the enrollment tests (3 views at 384 px), its true mesh and cameras."""
    from magic_mirror_addon.face.media import read_image
    from magic_mirror_dev.subjects import render_subject

    gt, paths, cams = render_subject(head, 7, size=SIZE, samples=8, views=VIEWS_A,
                                     cache_dir=CACHE_DIR / "enroll_tests", texture_size=512, landmarker=landmarker)
    images = [read_image(p) for p in paths]
    return gt.astype(np.float64), cams, images


def _face_ids(head):
    return np.flatnonzero(head.groups["face"] & ~eye_band(head, 2))


def test_normal_sweep_finds_a_known_offset_on_renders(head, subject):
    """The true surface moved 2 mm inward along its normals: the sweep puts it back (median over
    the confident vertices), and on the true surface it finds no offset."""
    gt, cams, images = subject
    ids = _face_ids(head)
    nrm = vertex_normals(gt, head.triangles)
    offsets = np.linspace(-0.006, 0.006, 25)
    for shift in (0.0, -0.002):
        v = gt + shift * nrm
        h, score, ok = normal_sweep(v, nrm, head.triangles, cams, images, ids, offsets, blur=2.0, step_px=2.5)
        good = ok & (score > 0.8)
        assert good.sum() > 150, good.sum()
        med = float(np.median(h[good]))
        assert abs(med + shift) < 0.0005, (shift, med)


def test_sweep_refine_brings_a_displaced_face_closer(head, subject):
    """Two rounds of sweep + Laplacian deformation from a face pushed 2 mm out: the mean distance to
    the true face vertices along the normals shrinks by more than half."""
    gt, cams, images = subject
    ids = _face_ids(head)
    nrm = vertex_normals(gt, head.triangles)
    start = (gt + 0.002 * nrm).astype(np.float32)
    A = adjacency(head.triangles, len(gt))
    out, handles, stats = sweep_refine(start, head.triangles, cams, images, ids, A)
    assert len(handles) > 150 and stats["sweep_points_round1"] > 150
    before = np.abs(np.einsum("ij,ij->i", start[ids] - gt[ids], nrm[ids])).mean()
    after = np.abs(np.einsum("ij,ij->i", out[ids] - gt[ids], nrm[ids])).mean()
    assert after < 0.5 * before, (before, after)


def test_landmark_deform_pulls_landmarks_to_detections_and_keeps_handles(head):
    """Landmarks of another identity seen by three cameras: with the landmark term the mean head's
    reprojection drops; with weight 0 and handles on their own planes nothing moves."""
    rng = np.random.default_rng(3)
    other = identity_shape(head, rng.normal(size=len(head.identity_sigma)) * head.identity_sigma)
    v = head.vertices.astype(np.float64)
    lm = head.landmarks(v)
    pivot = lm[[33, 263]].mean(0) + np.array([0.0, 0.09, -0.02])
    cams = [orbit_camera(y, 0.0, 0.6, pivot, 1100.0, 800, 1000) for y in (-25.0, 0.0, 25.0)]
    obs = [ViewObservation(c.project(head.landmarks_for_view(other, c.R, c.t)), 800, 1000) for c in cams]
    handles = np.flatnonzero(head.groups["scalp"])[::5]
    before = reprojection_nme(head, v.astype(np.float32), cams, obs)
    still = landmark_deform(head, v, cams, obs, handles, v[handles], landmark_weight=0.0)
    assert np.abs(still - v).max() < 1e-6
    moved = landmark_deform(head, v, cams, obs, handles, v[handles], landmark_weight=10.0)
    after = reprojection_nme(head, moved, cams, obs)
    assert np.all(after < 0.7 * before), (before, after)
    n = vertex_normals(v, head.triangles)[handles]
    assert 1000 * np.abs(np.einsum("ij,ij->i", moved[handles] - v[handles], n)).mean() < 0.3  # mm, handles held


def test_unfold_takes_a_fold_back_and_leaves_the_rest(head):
    """A vertex pushed through its neighbours (a fold of the kind the sweep made under the chin of a
    3-view subject) comes back until no triangle is turned over; vertices far from it do not move."""
    from magic_mirror_addon.enroll.refine import UNFOLD_MIN_COS, unfold
    from magic_mirror_addon.mesh.geometry import face_normals

    base = head.vertices.astype(np.float64)
    tri = head.triangles
    v = int(tri[len(tri) // 2][0])
    folded = base.copy()
    folded[v] -= 0.02 * vertex_normals(base, tri)[v]  # 2 cm inward: its fan turns over
    cos = lambda x: np.einsum("ij,ij->i", face_normals(x, tri), face_normals(base, tri))  # noqa: E731
    assert (cos(folded) < UNFOLD_MIN_COS).sum() >= 3
    out, n_folded = unfold(folded, base, tri)
    assert n_folded >= 3
    assert cos(out).min() >= UNFOLD_MIN_COS
    far = np.linalg.norm(base - base[v], axis=1) > 0.03
    np.testing.assert_allclose(out[far], base[far], atol=1e-6)
    assert np.linalg.norm(out[v] - base[v]) > 0  # taken back toward the coarse shape, not reset wholesale
    unchanged, none = unfold(base, base, tri)
    assert none == 0 and np.allclose(unchanged, base, atol=1e-6)


def test_relayout_puts_the_vertices_where_the_identity_model_lays_out_the_surface(head):
    """The true surface of a sampled identity, but carrying the mean head's layout (each mean-head
    vertex moved onto it along its normal, as the sweep moves vertices): refine.relayout keeps the
    surface and moves the vertices toward the ones of the true identity (which point of the face
    each stands for), starting from the mean identity."""
    from scipy.spatial import cKDTree

    from magic_mirror_addon.enroll.refine import deform_to_points, relayout

    rng = np.random.default_rng(5)
    alpha = rng.normal(size=len(head.identity_sigma)) * 1.5 * head.identity_sigma
    truth = identity_shape(head, alpha).astype(np.float64)
    face = np.flatnonzero(head.groups["face"])
    tris = head.triangles[head.groups["face"][head.triangles].all(1)]
    b = np.array([[i, j, 6 - i - j] for i in range(7) for j in range(7 - i)], float) / 6.0
    dense = np.einsum("sk,tkc->tsc", b, truth[tris]).reshape(-1, 3)
    mean = head.vertices.astype(np.float64)
    _, nn = cKDTree(dense).query(mean[face])
    wrong_layout = deform_to_points(mean.astype(np.float32), head.triangles, face, dense[nn],
                                    adjacency(head.triangles, head.n_vertices), smooth_iters=0).astype(np.float64)
    out = relayout(head, wrong_layout, np.zeros(len(alpha))).astype(np.float64)

    def vertex_mm(v):
        return 1000 * np.linalg.norm(v[face] - truth[face], axis=1).mean()

    def surface_mm(v):
        return 1000 * cKDTree(dense).query(v[face])[0].mean()

    assert vertex_mm(out) < 0.75 * vertex_mm(wrong_layout), (vertex_mm(out), vertex_mm(wrong_layout))  # 3.3 -> 2.1 mm
    # still on the surface, as closely as the soft handles of the deformation put the input there (0.6 mm)
    assert surface_mm(out) < surface_mm(wrong_layout) + 0.15, (surface_mm(out), surface_mm(wrong_layout))
