"""The head template (models/head/head.npz): contract, topology, UVs, mirror, groups, identity and
expressions. Engine only (no bpy, no renders)."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.head import HeadModelError, load_head, read_head
from magic_mirror_dev.head_build import expressions as ex
from magic_mirror_addon.head import landmark_groups as lg
from magic_mirror_dev.head_build.template import boundary_loops


@pytest.fixture(scope="module")
def head():
    return load_head()


def test_contract_fields_shapes_and_dtypes(head):
    V = head.n_vertices
    assert 3000 < V < 3500
    assert head.vertices.shape == (V, 3) and head.vertices.dtype == np.float32
    assert head.triangles.dtype == np.int32 and head.triangles.shape[1] == 3
    assert head.polygons.shape[1] == 4 and head.polygons.dtype == np.int32
    assert len(head.triangles) == sum(2 if p[3] >= 0 else 1 for p in head.polygons)
    assert head.uv.dtype == np.float32 and head.triangle_uv.shape == head.triangles.shape
    assert head.polygon_uv.shape == head.polygons.shape
    assert np.array_equal(head.polygon_uv < 0, head.polygons < 0)
    assert set(head.groups) == {"face", "eyes", "mouth", "nose", "ears", "scalp", "neck"}
    K = len(head.identity_sigma)
    assert head.identity_basis.shape == (K, V, 3) and head.identity_basis.dtype == np.float32
    assert len(head.identity_names) == K and 20 <= K <= 200
    assert len(head.expression_names) == 46 and head.expression_deltas.shape == (46, V, 3)
    assert len(head.arkit_names) == 52 and head.arkit_deltas.shape == (52, V, 3)
    assert head.expression_to_arkit.shape == (46, 52)
    assert head.landmark_triangles.shape == (468,) and head.landmark_barycentrics.shape == (468, 3)
    assert head.landmark_weights.shape == (468,)
    assert 0 < head.landmark_weights.min() and head.landmark_weights.max() == pytest.approx(1.0)


def test_metres_blender_axes_face_toward_minus_y(head):
    v = head.vertices
    size = v.max(0) - v.min(0)
    assert 0.15 < size[0] < 0.22 and 0.18 < size[2] < 0.30  # head width and height in metres
    nose_tip, back = head.landmarks()[1], v[np.argmax(v[:, 1])]
    assert nose_tip[1] < back[1] - 0.15  # the nose points to -Y
    assert head.landmarks()[10][2] > head.landmarks()[152][2]  # forehead above chin: Z up
    assert head.landmarks()[263][0] > 0 > head.landmarks()[33][0]  # subject's left eye at +X


def test_manifold_edges_consistent_outward_winding_and_four_openings(head):
    t = head.triangles
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed), "an edge is used twice in the same direction"
    und, count = np.unique(np.sort(directed, 1), axis=0, return_counts=True)
    assert count.max() == 2, "non-manifold edge"
    loops = boundary_loops(head.polygons)
    assert len(loops) == 4  # two eye holes, the mouth, the neck opening
    # outward: the triangle normals point away from the head's centre on the whole
    v = head.vertices.astype(np.float64)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    out = np.einsum("ij,ij->i", n, v[t].mean(1) - v.mean(0))
    assert np.mean(out > 0) > 0.9


def test_uvs_in_unit_square_and_no_overlap_on_the_face(head):
    assert head.uv.min() >= 0.0 and head.uv.max() <= 1.0
    face = head.groups["face"][head.triangles].all(1)
    uv = head.uv[head.triangle_uv[face]].astype(np.float64)
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    signed = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    assert np.all(signed != 0) and (np.all(signed > 0) or np.all(signed < 0)), "flipped UV triangle on the face"
    # rasterise: no pixel centre lies strictly inside two face triangles
    res = 1024
    hits = np.zeros((res, res), np.int32)
    for tri in uv * res - 0.5:
        lo = np.floor(tri.min(0)).astype(int)
        hi = np.ceil(tri.max(0)).astype(int)
        xs, ys = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        p = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
        a, b, c = tri
        d = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        w0 = ((b[1] - c[1]) * (p[:, 0] - c[0]) + (c[0] - b[0]) * (p[:, 1] - c[1])) / d
        w1 = ((c[1] - a[1]) * (p[:, 0] - c[0]) + (a[0] - c[0]) * (p[:, 1] - c[1])) / d
        inside = (w0 > 1e-9) & (w1 > 1e-9) & (1 - w0 - w1 > 1e-9)
        q = p[inside].astype(int)
        ok = (q[:, 0] >= 0) & (q[:, 0] < res) & (q[:, 1] >= 0) & (q[:, 1] < res)
        np.add.at(hits, (q[ok, 1], q[ok, 0]), 1)
    assert hits.max() == 1, f"{np.sum(hits > 1)} texels covered twice on the face"
    assert hits.sum() > 0.05 * res * res  # the face gets a real share of the atlas


def test_mirror_is_an_involution_mapping_the_neutral_onto_its_mirror_image(head):
    m = head.mirror
    assert np.array_equal(m[m], np.arange(head.n_vertices))
    flipped = head.vertices[m] * np.array([-1, 1, 1], np.float32)
    assert np.abs(flipped - head.vertices).max() < 1e-5
    for name, g in head.groups.items():
        assert np.array_equal(g, g[m]), f"group {name} is not left/right symmetric"


def test_left_right_expressions_are_mirror_images_and_on_their_side(head):
    flip = np.array([-1, 1, 1], np.float32)
    x = head.vertices[:, 0]
    for i, name in enumerate(head.expression_names):
        if not name.endswith("Left") or name in ("mouthLeft", "jawLeft"):
            continue
        right = head.expression_names.index(name[: -len("Left")] + "Right")
        d_left, d_right = head.expression_deltas[i], head.expression_deltas[right]
        peak = np.abs(d_left).max()
        # the Face Units are hand-made: their two sides agree to a few percent of the motion
        assert np.abs(d_left[head.mirror] * flip - d_right).max() < 0.1 * peak, name
        energy = np.linalg.norm(d_left, axis=1) ** 2
        assert energy[x > 0].sum() > 0.7 * energy.sum(), f"{name} does not move the subject's left (+X)"
        assert energy[x > 0].sum() > 3 * energy[x < 0].sum(), name


def _moved(delta: np.ndarray, where: np.ndarray) -> float:
    return float(np.linalg.norm(delta[where], axis=1).max(initial=0.0))


def test_each_expression_moves_only_its_region(head):
    v, lm = head.vertices, head.landmarks()
    eye_centres = lm[[33, 133, 263, 362]].reshape(2, 2, 3).mean(1)
    near_eyes = np.min(np.linalg.norm(v[:, None] - eye_centres[None], axis=2), 1) < 0.012
    chin_mouth = v[:, 2] < lm[2][2] - 0.005  # below the base of the nose (landmark 2)
    forehead = v[:, 2] > lm[[105, 334]][:, 2].mean() + 0.02  # well above the brows
    for name, delta in zip(head.expression_names, head.expression_deltas):
        peak = float(np.linalg.norm(delta, axis=1).max())
        assert peak > 2e-3, f"{name} barely moves anything ({peak * 1000:.2f} mm)"
        if name.startswith(("eye", "brow")):
            assert _moved(delta, chin_mouth) < 5e-4, f"{name} moves the mouth/chin"
        if name.startswith(("mouth", "jaw")):
            assert _moved(delta, near_eyes) < 1e-3, f"{name} moves the eyelids"
            assert _moved(delta, forehead) < 5e-4, f"{name} moves the forehead"
    blink = head.expression_deltas[head.expression_names.index("eyeBlinkLeft")]
    assert _moved(blink, near_eyes) > 8e-3  # the lid really closes (~12 mm travel)
    jaw = head.expression_deltas[head.expression_names.index("jawOpen")]
    assert _moved(jaw, chin_mouth) > 0.02 and _moved(jaw, near_eyes) < 1e-3


def test_expression_to_arkit_reproduces_the_deltas(head):
    """Every expression is the documented combination of ARKit units (splits sum to their unit)."""
    m = head.expression_to_arkit
    assert np.allclose(m, ex.expression_to_arkit())
    A = head.arkit_deltas.reshape(52, -1)
    for i, name in enumerate(head.expression_names):
        if name in ex.SPLITS:
            continue
        assert np.allclose(head.expression_deltas[i].ravel(), m[i] @ A, atol=3e-5), name
    left, right = (head.expression_names.index(n) for n in ex.SPLITS)
    unit = head.arkit_names.index("browInnerUp")
    assert np.allclose(head.expression_deltas[left] + head.expression_deltas[right], head.arkit_deltas[unit], atol=3e-5)
    assert "tongueOut" in head.arkit_names and m[:, head.arkit_names.index("tongueOut")].sum() == 0
    both = np.zeros(46, np.float32)
    both[[left, right]] = 1.0
    assert head.expression_weights_to_arkit(both)[unit] == pytest.approx(1.0)
    assert all(n.isidentifier() and len(n) < 32 for n in head.expression_names)  # clean shape-key names


def test_identity_basis_is_orthonormal_and_samples_are_plausible(head):
    B = head.identity_basis.reshape(len(head.identity_sigma), -1).astype(np.float64)
    assert np.allclose(B @ B.T, np.eye(len(B)), atol=2e-3)
    assert np.all(np.diff(head.identity_sigma) <= 0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        c = head.sample_identity(rng)
        v = head.shape(identity=c)
        d = np.linalg.norm(v - head.vertices, axis=1)
        assert 0.5e-3 < d.mean() < 0.012 and d.max() < 0.06  # mm-scale variation, nothing grotesque
        assert d[head.groups["face"]].max() < 0.03
        size = v.max(0) - v.min(0)
        assert 0.14 < size[0] < 0.24
    assert np.allclose(head.shape(identity=np.zeros(len(head.identity_sigma))), head.vertices)


def test_shape_is_linear_in_identity_and_expression(head):
    rng = np.random.default_rng(1)
    c = head.sample_identity(rng)
    w = rng.uniform(0, 1, 46).astype(np.float32)
    both = head.shape(c, w)
    assert np.allclose(both - head.vertices, (head.shape(c) - head.vertices) + (head.shape(None, w) - head.vertices), atol=1e-5)


def test_semantic_landmarks_sit_on_their_features(head):
    """Lip contours on the mouth, eye contours on the eye region, for every expression (the embedding is
    barycentric, so a point on a feature's triangles moves with the feature)."""
    tri_in = lambda g: head.groups[g][head.triangles[head.landmark_triangles]].all(1)  # noqa: E731
    on_mouth, on_eyes, on_face = tri_in("mouth"), tri_in("eyes"), tri_in("face")
    assert on_mouth[list(lg.LIPS_OUTER + lg.LIPS_INNER)].all()
    assert on_eyes[list(lg.LEFT_EYE + lg.RIGHT_EYE)].all()
    inner = [i for i in range(468) if i not in lg.FACE_OVAL]
    assert on_face[inner].mean() > 0.97
    # lid points hug the eye openings and inner-lip points the mouth opening, in every expression
    loops = [lp for lp in boundary_loops(head.polygons) if len(lp) < 40]
    mouth = [lp for lp in loops if abs(head.vertices[lp, 0].mean()) < 0.01][0]
    eyes = np.concatenate([lp for lp in loops if abs(head.vertices[lp, 0].mean()) >= 0.01])

    def rim_distance(pts, rim):
        return np.min(np.linalg.norm(pts[:, None] - rim[None], axis=2), 1)

    for name, delta in [("neutral", 0)] + list(zip(head.expression_names, head.expression_deltas)):
        v = head.vertices + delta
        pts = head.landmarks(v)
        d_lid = rim_distance(pts[list(lg.LEFT_EYE + lg.RIGHT_EYE)], v[eyes])
        d_lip = rim_distance(pts[list(lg.LIPS_INNER)], v[mouth])
        # (the detector reads hm08's narrow eye opening as a wider eye: its lower-lid points sit up to
        # ~6 mm below the lid margin on renders, and the embedding follows the detector)
        assert np.median(d_lid) < 5e-3 and d_lid.max() < 8e-3, f"{name}: lid landmarks left the lids"
        assert np.median(d_lip) < 4e-3 and d_lip.max() < 9e-3, f"{name}: inner-lip landmarks left the lips"
        upper = pts[list(lg.RIGHT_UPPER_LID + lg.LEFT_UPPER_LID)]
        assert np.median(rim_distance(upper, v[eyes])) < 2.5e-3, f"{name}: upper-lid points off the lid margin"
    # the two lips stay ordered when the jaw opens: upper inner lip above the lower one
    v = head.shape(expression=np.eye(46, dtype=np.float32)[head.expression_names.index("jawOpen")])
    pts = head.landmarks(v)
    assert pts[13][2] - pts[14][2] > 0.01


def test_missing_file_says_how_to_rebuild(tmp_path):
    with pytest.raises(HeadModelError, match="rebuild_head"):
        read_head(tmp_path / "nope.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, vertices=np.zeros((3, 3)))
    with pytest.raises(HeadModelError, match="lacks"):
        read_head(bad)


def test_view_correction_is_small_smooth_and_follows_the_camera(head):
    """The view-dependent landmark correction (view_correction.py): present, a few mm at most over the
    modelled views, clamped beyond them, and a function of where the camera is relative to the head."""
    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_addon.head.view_correction import FEATURE_NAMES, view_direction

    C = head.landmark_view_correction
    assert C is not None and C.shape == (len(FEATURE_NAMES), 468, 3) and C.dtype == np.float32
    mags, fit_range = [], []
    for yaw in range(-30, 31, 5):
        for pitch in range(-20, 21, 5):
            cam = orbit_camera(yaw, pitch, 0.6, np.zeros(3), 700.0, 512, 512)
            d = view_direction(cam.R, cam.t)
            assert np.allclose(d, cam.center / np.linalg.norm(cam.center))
            off = head.landmark_view_offsets(cam.R, cam.t)
            assert off.shape == (468, 3) and np.isfinite(off).all()
            mags.append(np.linalg.norm(off, axis=1))
            fit_range.append(abs(yaw) <= 20 and abs(pitch) <= 10)
    mags = np.array(mags) * 1000  # mm
    inside = mags[np.array(fit_range)]
    assert inside.mean() < 3.0 and inside.max() < 12.0, (inside.mean(), inside.max())  # the fit views' range
    assert mags.mean(1).max() < 6.0 and mags.max() < 25.0, (mags.mean(1).max(), mags.max())  # up to the clamp
    # the depth (head Y) part is what the ridge keeps small: no point moves 10 cm to fake parallax
    assert np.abs(C[:, :, 1]).max() < 0.01
    # clamped beyond the modelled range; the same view at another distance gives the same offsets
    far = orbit_camera(80, 0, 0.6, np.zeros(3), 700.0, 512, 512)
    edge = orbit_camera(30, 0, 0.6, np.zeros(3), 700.0, 512, 512)
    assert np.allclose(head.landmark_view_offsets(far.R, far.t), head.landmark_view_offsets(edge.R, edge.t), atol=1e-7)
    near = orbit_camera(10, 5, 0.3, np.zeros(3), 700.0, 512, 512)
    mid = orbit_camera(10, 5, 0.6, np.zeros(3), 700.0, 512, 512)
    assert np.allclose(head.landmark_view_offsets(near.R, near.t), head.landmark_view_offsets(mid.R, mid.t), atol=1e-7)
    # left and right views differ (it is not a constant), and landmarks_for_view = landmarks + offsets
    left, right = (orbit_camera(y, 0, 0.6, np.zeros(3), 700.0, 512, 512) for y in (-20, 20))
    assert np.abs(head.landmark_view_offsets(left.R, left.t) - head.landmark_view_offsets(right.R, right.t)).max() > 1e-3
    assert np.allclose(head.landmarks_for_view(None, left.R, left.t),
                       head.landmarks() + head.landmark_view_offsets(left.R, left.t), atol=1e-7)


def test_shape_shrink_pulls_landmarks_part_way_toward_the_mean_face(head):
    """landmark_shape_shrink: the detector reproduces only part of a face's deviation from the mean
    (docs/method.md); the fitted shrink is in the image-plane axes, mostly between 0 and 1, and
    landmarks_for_view applies it linearly in the shape."""
    from magic_mirror_addon.camera import orbit_camera

    B = head.landmark_shape_shrink
    assert B is not None and B.shape == (468, 3) and B.dtype == np.float32
    assert np.all(B[:, 1] == 0)
    assert 0.1 < B[:, [0, 2]].mean() < 0.8 and np.abs(B).max() < 2.0
    assert np.mean((B[:, [0, 2]] > -0.3) & (B[:, [0, 2]] < 1.2)) > 0.95
    cam = orbit_camera(10, 5, 0.6, np.zeros(3), 700.0, 512, 512)
    rng = np.random.default_rng(3)
    v = head.shape(identity=head.sample_identity(rng))
    mean = head.landmarks()
    got = head.landmarks_for_view(v, cam.R, cam.t) - head.landmark_view_offsets(cam.R, cam.t)
    assert np.allclose(got, mean + (1 - B) * (head.landmarks(v) - mean), atol=1e-6)


def test_a_file_without_view_correction_gives_the_fixed_embedding(tmp_path):
    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_dev.head_build.build import save_npz
    from magic_mirror_addon.head.model import HEAD_FILE

    with np.load(HEAD_FILE) as z:
        data = {k: z[k] for k in z.files if k not in ("landmark_view_correction", "landmark_shape_shrink")}
    save_npz(tmp_path / "old.npz", data, half=())
    old = read_head(tmp_path / "old.npz")
    assert old.landmark_view_correction is None and old.landmark_shape_shrink is None
    cam = orbit_camera(20, 10, 0.6, np.zeros(3), 700.0, 512, 512)
    v = old.shape(identity=old.sample_identity(np.random.default_rng(1)))
    assert np.array_equal(old.landmarks_for_view(v, cam.R, cam.t), old.landmarks(v))
    data["landmark_view_correction"] = np.zeros((6, 400, 3), np.float32)
    save_npz(tmp_path / "bad.npz", data, half=())
    with pytest.raises(HeadModelError, match="landmark_view_correction.*rebuild"):
        read_head(tmp_path / "bad.npz")


def test_coarse_fit_with_the_view_correction_reaches_landmarks_placed_by_it(head):
    """enroll.fit_coarse(view_correction=True) recomputes the offsets from the current pose between its
    outer iterations: on landmarks placed by head.landmarks_for_view it converges to them (a fixed
    point), which the fixed embedding cannot."""
    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_addon.enroll.fit import ViewObservation, fit_coarse

    zero = np.zeros(len(head.identity_sigma))
    size, f = (800, 1000), 1100.0
    obs = []
    for yaw, pitch in ((15, -8), (-20, 5)):
        cam = orbit_camera(yaw, pitch, 0.6, np.zeros(3), f, *size)
        u = cam.project(head.landmarks_for_view(head.vertices, cam.R, cam.t))
        obs.append(ViewObservation(u, size[0], size[1], None, 0, f / np.hypot(*size) * 1.1))
    with_c = fit_coarse(head, obs, photo_weight=0.0, fixed_identity=zero, view_correction=True)
    without = fit_coarse(head, obs, photo_weight=0.0, fixed_identity=zero, view_correction=False)
    assert with_c.nme.max() < 0.05, with_c.nme
    assert without.nme.min() > 0.3, without.nme
