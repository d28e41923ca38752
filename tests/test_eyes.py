"""The complete head's engine side: eyeball placement, the mouth interior, the iris colour, the
photo bake's view masks, and the lid fit of the enrollment (eye-opening error on a synthetic
subject rendered by Blender; the renders are the enroll tests' own, cached)."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.camera import orbit_camera
from magic_mirror_addon.enroll import eyes
from magic_mirror_addon.head.complete import mouth_bag, mouth_loop, place_eyeballs


@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head

    return load_head()


def _inside(points, vertices, triangles, dirs=((1, 0, 0), (-1, 0, 0), (0, 0, 1))):
    """True where a ray from the point along each direction first meets the head from inside
    (the hit triangle's outward normal points along the ray)."""
    V = vertices.astype(np.float64)
    a, b, c = V[triangles[:, 0]], V[triangles[:, 1]], V[triangles[:, 2]]
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    ok = np.ones(len(points), bool)
    for d in np.asarray(dirs, float):
        pv = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        for i, o in enumerate(points):
            tv = o - a
            u = np.einsum("ij,ij->i", tv, pv) / det
            qv = np.cross(tv, e1)
            v = (qv @ d) / det
            t = np.einsum("ij,ij->i", e2, qv) / det
            hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
            if not hit.any():
                ok[i] = False
                continue
            k = np.flatnonzero(hit)[np.argmin(t[hit])]
            ok[i] &= bool(n[k] @ d > 0)
    return ok


def test_eyeballs_follow_a_similarity_of_the_head(head):
    e0 = place_eyeballs(head, head.vertices)
    assert np.allclose(e0.centers, head.extras["eyeball_centers"], atol=1e-6)
    assert np.allclose(e0.radius, head.extras["eyeball_radius"], atol=1e-7)
    ang = np.radians(20.0)
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    moved = 1.3 * head.vertices.astype(np.float64) @ R.T + [0.1, -0.2, 0.05]
    e1 = place_eyeballs(head, moved)
    assert np.allclose(e1.centers, 1.3 * e0.centers @ R.T + [0.1, -0.2, 0.05], atol=1e-6)
    assert np.allclose(e1.radius, 1.3 * e0.radius, atol=1e-6)
    assert 0.05 < e0.look_up_rad < 0.5 and 0.05 < e0.look_down_rad < 0.5


def test_mouth_interior_stays_inside_the_head_and_opens_with_the_jaw(head):
    bag = mouth_bag(head)
    rim = mouth_loop(head)
    jaw = head.expression_deltas[head.expression_names.index("jawOpen")]
    assert set(bag.deltas) == set(head.expression_names)
    for w in (0.0, 0.5, 1.0):
        v = head.vertices + w * jaw
        b = bag.vertices + w * bag.deltas["jawOpen"]
        assert np.allclose(b[: len(rim)], v[rim], atol=1e-6)        # attached to the lips
        assert _inside(b[len(rim):], v, head.triangles).all(), w     # never through the skin
    opened = bag.vertices + bag.deltas["jawOpen"]
    assert np.ptp(opened[:, 2]) > np.ptp(bag.vertices[:, 2]) + 0.005


def _projected_landmarks(head, cam):
    return cam.project(head.landmarks().astype(np.float64))


def test_iris_color_reads_the_iris_between_sclera_and_pupil(head):
    import cv2

    cam = orbit_camera(0.0, 0.0, 0.35, head.landmarks()[[33, 263]].mean(0), 1400.0, 512, 384)
    lm = _projected_landmarks(head, cam)
    img = np.full((384, 512, 3), (200, 150, 130), np.uint8)      # skin
    for side in range(2):
        poly = eyes.eye_contour(lm, side)
        cv2.fillPoly(img, [np.rint(poly).astype(np.int32)], (235, 235, 230))   # sclera
        c = poly.mean(0)
        r = 0.45 * np.ptp(poly[:, 1])
        cv2.circle(img, tuple(int(x) for x in np.rint(c)), int(round(1.6 * r)), (40, 90, 160), -1)  # iris
        cv2.circle(img, tuple(int(x) for x in np.rint(c)), int(round(0.5 * r)), (5, 5, 5), -1)     # pupil
    rgb = eyes.iris_color([img], lm[None])
    assert rgb is not None and np.abs(np.array(rgb) - (40, 90, 160)).max() <= 12, rgb
    assert eyes.iris_color([img[:20, :20].copy()], (lm[None] * 0.01)) is None  # no eye large enough


def test_view_masks_leave_masked_pixels_unseen(head):
    from magic_mirror_addon.texture.photo import bake_photo_texture

    piv = head.landmarks()[[33, 263]].mean(0)
    cams = [orbit_camera(y, 0.0, 0.6, piv, 600.0, 256, 256) for y in (-20.0, 20.0)]
    red = np.zeros((256, 256, 3), np.uint8)
    red[..., 0] = 220
    blue = np.zeros((256, 256, 3), np.uint8)
    blue[..., 2] = 220
    views = [(red, cams[0]), (blue, cams[1])]
    both = bake_photo_texture(head.vertices, head.triangles, head.uv, head.triangle_uv, views, size=128,
                              balance_exposure=False)
    masked = bake_photo_texture(head.vertices, head.triangles, head.uv, head.triangle_uv, views, size=128,
                                balance_exposure=False, view_masks=[None, np.zeros((256, 256), bool)])
    seen = masked.coverage > 0.3
    assert seen.sum() > 500
    assert (masked.texture[seen][:, 2] < 10).all() and (masked.texture[seen][:, 0] > 200).all()
    assert (both.texture[both.coverage > 0.3][:, 2] > 100).any()     # without the mask blue is there
    with pytest.raises(ValueError, match="mask"):
        bake_photo_texture(head.vertices, head.triangles, head.uv, head.triangle_uv, views, size=64,
                           view_masks=[None, np.zeros((10, 10), bool)])


def test_lid_fit_puts_the_eye_holes_on_the_eyes_of_a_rendered_subject(head, landmarker, tmp_path):
    """Subject 7 of the enroll tests (3 views, 384 px): the mesh's eye openings against the eye
    landmarks detected in each view, px at 1024. Measured: 5.68 before the lid fit, 1.53 after."""
    from magic_mirror_addon.enroll import run_enrollment
    from magic_mirror_addon.mesh.geometry import face_normals
    from magic_mirror_addon.paths import CACHE_DIR
    from magic_mirror_dev.subjects import render_subject

    _, paths, _ = render_subject(head, 7, size=384, samples=8, views=[(0.0, 0.0), (-30.0, 0.0), (30.0, 0.0)],
                                 cache_dir=CACHE_DIR / "enroll_tests", texture_size=512, landmarker=landmarker)
    e = run_enrollment(paths, tmp_path / "s7", head=head, landmarker=landmarker)
    err = e.report["eye_opening_error_px"]
    assert err["after"] < 0.5 * err["before"], err
    # the same figure from what the folder stores (view landmarks, cameras)
    again = eyes.eye_opening_error_px(head, e.neutral, e.cameras, e.view_landmarks)["mean"]
    assert abs(again - err["after"]) < 0.01
    # the lids moved without folding: no face turned over relative to the unfitted mesh's
    cos = np.einsum("ij,ij->i", face_normals(e.neutral, head.triangles), face_normals(e.coarse_neutral, head.triangles))
    assert cos.min() > 0.0, cos.min()
    assert e.iris_rgb is not None and e.eyeball_centers.shape == (2, 3)
