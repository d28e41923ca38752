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


def test_eye_dark_share_sees_the_iris(head):
    """The demo's eye figure: inside the eye contours, the share darker than 0.55x the face median:
    high with a dark iris and pupil, 0 for a white eyeball (the old Workbench eyes)."""
    import cv2

    from magic_mirror_addon.head.landmark_groups import FACE_OVAL

    cam = orbit_camera(0.0, 0.0, 0.35, head.landmarks()[[33, 263]].mean(0), 1400.0, 512, 384)
    lm = _projected_landmarks(head, cam)

    def face(iris):
        img = np.full((384, 512, 3), 40, np.uint8)
        cv2.fillPoly(img, [np.rint(lm[list(FACE_OVAL)]).astype(np.int32)], (200, 150, 130))
        for side in range(2):
            poly = eyes.eye_contour(lm, side)
            cv2.fillPoly(img, [np.rint(poly).astype(np.int32)], (235, 235, 230))
            if iris is not None:
                c = poly.mean(0)
                cv2.circle(img, tuple(int(x) for x in np.rint(c)), int(round(0.7 * np.ptp(poly[:, 1]))), iris, -1)
        return img

    assert eyes.eye_dark_share(face(None), lm) == 0.0
    dark = eyes.eye_dark_share(face((60, 40, 30)), lm)
    assert 0.25 < dark < 0.9, dark
    assert eyes.eye_dark_share(face((150, 120, 100)), lm) < 0.05   # a light iris is not dark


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
    landmarks detected in each view, px at 1024. Measured: 5.68 before the lid fit, 1.53 after it in
    full. With several views the lid fit is held to the refinement guard (a share of it, said in a
    warning; it depends on the render: 0-1.0 on fresh renders, 0 on one whose pixels differed from
    another's in 0.003 % of them by one grey level): the error must fall in proportion to the share
    applied (5.49 -> 2.95 px at 0.5, 5.71 -> 4.64 at 0.2, 4.68 -> 4.68 at 0). The lid fit itself, in full
    on the coarse fit, must bring the openings onto the landmarks whatever the guard decides."""
    from magic_mirror_addon.enroll import run_enrollment
    from magic_mirror_addon.mesh.geometry import face_normals
    from magic_mirror_addon.paths import CACHE_DIR
    from magic_mirror_dev.subjects import render_subject

    _, paths, cams = render_subject(head, 7, size=384, samples=8, views=[(0.0, 0.0), (-30.0, 0.0), (30.0, 0.0)],
                                 cache_dir=CACHE_DIR / "enroll_tests", texture_size=512, landmarker=landmarker)
    e = run_enrollment(paths, tmp_path / "s7", head=head, landmarker=landmarker)
    err = e.report["eye_opening_error_px"]
    share = err["lid_fit_share"]
    assert 0.0 <= share <= 1.0, err
    assert err["after"] <= (1.0 - 0.45 * share) * err["before"] + 1e-6, err
    coarse = eyes.eye_opening_error_px(head, e.coarse_neutral, e.cameras, e.view_landmarks)["mean"]
    full = eyes.eye_opening_error_px(head, eyes.fit_lids(head, e.coarse_neutral, e.cameras, e.view_landmarks),
                                     e.cameras, e.view_landmarks)["mean"]
    print(f"coarse {coarse:.2f} px, full lid fit on it {full:.2f} px, pipeline {err}")
    assert full < 0.5 * coarse, (coarse, full)
    # the same figure from what the folder stores (view landmarks, cameras)
    again = eyes.eye_opening_error_px(head, e.neutral, e.cameras, e.view_landmarks)["mean"]
    assert abs(again - err["after"]) < 0.01
    # the lids moved without folding: no face turned over relative to the unfitted mesh's
    cos = np.einsum("ij,ij->i", face_normals(e.neutral, head.triangles), face_normals(e.coarse_neutral, head.triangles))
    assert cos.min() > 0.0, cos.min()
    assert e.iris_rgb is not None and e.eyeball_centers.shape == (2, 3)
    # the measured iris against the rendered one: the render's iris texels seen inside the detected
    # eye contours (the eyeballs' iris band projected with the true cameras)
    truth = _rendered_iris(head, paths, cams, e.view_landmarks)
    de = _delta_e(e.iris_rgb, truth)
    floor = _delta_e(eyes.DEFAULT_IRIS_RGB, truth)
    print(f"iris delta-E {de:.1f} (floor: the default brown {floor:.1f}); measured {tuple(e.iris_rgb)}, rendered {truth}")
    assert de <= 10.0 and de < floor, (de, floor, tuple(e.iris_rgb), truth)


def _delta_e(a, b) -> float:
    """CIE76 colour difference of two sRGB 0-255 colours."""
    from skimage.color import rgb2lab

    la, lb = (rgb2lab(np.asarray(c, np.float64).reshape(1, 1, 3) / 255.0)[0, 0] for c in (a, b))
    return float(np.linalg.norm(la - lb))


def _rendered_iris(head, paths, cams, landmarks):
    """sRGB median of the rendered iris: points of the render's eyeballs (tools/blender_render.py:
    iris between cos 0.915 and 0.99 of the gaze axis) that face the camera and land inside the eye
    contour shrunk by a fifth of its height."""
    import cv2
    from PIL import Image

    from magic_mirror_dev.head_build.renders import eyeball_centers
    from magic_mirror_dev.subjects import subject_shape

    _, verts = subject_shape(head, 7)
    centers = eyeball_centers(head, verts)
    radius = head.extras["eyeball_radius"]
    g = np.random.default_rng(0).normal(size=(20000, 3))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    iris = g[(-g[:, 1] > 0.925) & (-g[:, 1] < 0.985)]
    pix = []
    for path, cam, lm in zip(paths, cams, landmarks):
        img = np.asarray(Image.open(path).convert("RGB"))
        for side in range(2):
            pts = centers[side] + radius[side] * iris
            facing = np.einsum("ij,ij->i", iris, cam.center - pts) > 0
            uv = cam.project(pts[facing])
            poly = eyes.eye_contour(lm, side)
            m = np.zeros(img.shape[:2], np.uint8)
            cv2.fillPoly(m, [np.rint(poly).astype(np.int32)], 1)
            r = max(1, int(round(0.2 * np.ptp(poly[:, 1]))))
            m = cv2.erode(m, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
            ij = np.rint(uv).astype(int)
            ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < img.shape[1]) & (ij[:, 1] < img.shape[0])
            ij = ij[ok]
            ij = ij[m[ij[:, 1], ij[:, 0]] > 0]
            pix.append(img[ij[:, 1], ij[:, 0]])
    pix = np.concatenate(pix)
    assert len(pix) > 50
    return tuple(int(x) for x in np.median(pix, 0))


def test_eyeball_mesh_and_texture():
    """The eyeball's rings are circles about the gaze axis (-Y) and its v coordinate is the angle
    from it, so the texture's rows are pupil, iris, sclera; faces wind outward."""
    from magic_mirror_addon.head.complete import IRIS_DEG, PUPIL_DEG, eyeball_mesh, eyeball_texture

    m = eyeball_mesh()
    assert np.allclose(np.linalg.norm(m.vertices, axis=1), 1.0)
    k = 0
    for f in m.faces:
        p = m.vertices[f]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        assert n @ p.mean(0) > 0                                        # outward
        ang = np.degrees(np.arccos(np.clip(-p[:, 1], -1, 1)))
        assert np.allclose(1.0 - ang / 180.0, m.loop_uv[k:k + len(f), 1], atol=1e-5)
        k += len(f)
    assert k == len(m.loop_uv)
    tex = eyeball_texture((40, 90, 160))
    rows = (np.arange(tex.shape[0]) + 0.5) / tex.shape[0] * 180
    assert tex[rows < PUPIL_DEG - 1].max() < 20                          # pupil
    band = tex[(rows > PUPIL_DEG) & (rows < IRIS_DEG)].reshape(-1, 3)
    assert np.abs(np.median(band, 0) - (40, 90, 160)).max() <= 3          # the measured iris
    assert band.std(0).max() > 5                                         # fibres, not one flat colour
    assert tex[(rows > IRIS_DEG + 2) & (rows < 60)].min() > 200          # white sclera


def _eye_shapes(head):
    """The template, a sampled person and an exaggerated caricature of them (identity offset x2.5),
    each with its 46 expressions moved onto it by deformation transfer."""
    from magic_mirror_addon.enroll.blendshapes import transfer_expressions

    identity = head.sample_identity(np.random.default_rng(5))
    out = {"template": head.vertices.astype(np.float64)}
    out["person"] = head.shape(identity=identity).astype(np.float64)
    out["caricature"] = head.shape(identity=2.5 * identity).astype(np.float64)
    shapes = {}
    for name, v in out.items():
        d = transfer_expressions(head.vertices, head.expression_deltas, v.astype(np.float32), head.triangles)
        shapes[name] = (v, {n: np.asarray(d[i], np.float64) for i, n in enumerate(head.expression_names)})
    return shapes


def test_eyeballs_never_show_through_the_lids(head):
    """No eyeball vertex in front of the lid skin, for the neutral, every eye key (blinks, squints,
    wide, gaze with the eyeballs turned) at 0.25-1 and blinks with gaze, on the template, a person
    and a caricature; an eyeball placed 2 mm forward is caught and moved back."""
    from magic_mirror_addon.head.complete import Eyeballs, eyeballs_behind_lids, lid_penetration

    weights = (0.25, 0.5, 0.75, 1.0)
    for name, (v, deltas) in _eye_shapes(head).items():
        placed = place_eyeballs(head, v)
        fixed = eyeballs_behind_lids(head, v, placed, deltas)
        depth = lid_penetration(head, v, fixed, deltas, weights)
        assert (depth == 0).all(), (name, depth)
        moved = fixed.centers - placed.centers
        assert np.abs(moved[:, [0, 2]]).max() == 0 and (moved[:, 1] >= 0).all() and moved[:, 1].max() < (0.01 if name == "caricature" else 0.005), (name, moved)
        forward = Eyeballs(fixed.centers - [0.0, 0.002, 0.0], fixed.radius, fixed.look_up_rad, fixed.look_down_rad)
        assert (lid_penetration(head, v, forward, deltas) > 0.0005).all(), name   # the check can fail
        if name == "caricature":   # the caricature's eyes sit in its own sockets, not the person's
            assert np.linalg.norm(fixed.centers - place_eyeballs(head, _eye_shapes_person(head)).centers, axis=1).min() > 0.002


def _eye_shapes_person(head):
    identity = head.sample_identity(np.random.default_rng(5))
    return head.shape(identity=identity).astype(np.float64)
