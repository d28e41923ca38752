"""The landmark embedding against the real detector on a render made here, at a view and an
expression the fit never used (Cycles through tools/blender_render.py, small and few samples)."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.head import load_head
from magic_mirror_addon.head.embedding import nme
from magic_mirror_addon.head.landmark_groups import inner_mask
from magic_mirror_dev.head_build.renders import RenderSpec, detect, render_specs

# fit views: yaw {-20,-10,0,10,20} x pitch {-10,0,10}; expressions at yaw {-15,0,15}
UNSEEN = [
    RenderSpec(12, -7, size=320, samples=8),
    RenderSpec(-8, 4, (("mouthSmileLeft", 0.6), ("mouthSmileRight", 0.6), ("jawOpen", 0.25)), size=320, samples=8),
]


@pytest.fixture(scope="module")
def detections(tmp_path_factory):
    head = load_head()
    out = tmp_path_factory.mktemp("head_renders")
    return head, detect(render_specs(head, UNSEEN, cache_dir=out, log=lambda *a: None))


def test_renders_are_found_by_the_detector(detections):
    _, rendered = detections
    for r in rendered:
        assert r.landmarks is not None, f"no face found on {r.spec.label}"


@pytest.mark.parametrize("k", range(len(UNSEEN)))
def test_embedded_landmarks_agree_with_the_detector_on_an_unseen_render(detections, k):
    head, rendered = detections
    r = rendered[k]
    pred = r.camera.project(head.landmarks(r.vertices))
    e = nme(pred, r.landmarks)
    assert 100 * e.mean() <= 3.0, f"{r.spec.label}: NME {100 * e.mean():.2f} %"
    assert 100 * e[inner_mask()].mean() <= 2.5
    # a wrong embedding (e.g. landmarks shuffled) is far off: the check can fail
    shuffled = pred[np.random.default_rng(0).permutation(468)]
    assert 100 * nme(shuffled, r.landmarks).mean() > 20


def test_view_correction_brings_unseen_renders_closer_to_the_detector(detections):
    """head.landmarks_for_view (the embedding plus its view-dependent correction, fitted on the
    rebuild's fit renders only) agrees better with the detector than the fixed embedding at views and
    expressions the fit never saw."""
    head, rendered = detections
    fixed, corrected = [], []
    for r in rendered:
        fixed.append(100 * nme(r.camera.project(head.landmarks(r.vertices)), r.landmarks).mean())
        view = head.landmarks_for_view(r.vertices, r.camera.R, r.camera.t)
        corrected.append(100 * nme(r.camera.project(view), r.landmarks).mean())
    assert np.mean(corrected) < np.mean(fixed) - 0.1, (fixed, corrected)
    assert max(c - f for c, f in zip(corrected, fixed)) < 0.1, (fixed, corrected)
    # the correction is view-specific: applying the mirrored view's correction does not help as much
    r = rendered[0]
    R_m = orbit_mirror(r)
    wrong = head.landmarks(r.vertices) + head.landmark_view_offsets(*R_m)
    assert 100 * nme(r.camera.project(wrong), r.landmarks).mean() > corrected[0] + 0.05


def orbit_mirror(r):
    """(R, t) of the camera at the mirrored yaw of a render's camera."""
    from magic_mirror_dev.head_build.renders import camera_for

    c = camera_for(RenderSpec(-r.spec.yaw, r.spec.pitch, r.spec.expression, size=r.spec.size, samples=r.spec.samples))
    return c.R, c.t


def test_stable_landmarks_are_the_accurate_ones(detections):
    head, rendered = detections
    e = np.mean([nme(r.camera.project(head.landmarks(r.vertices)), r.landmarks) for r in rendered], 0)
    stable = head.landmark_weights >= np.quantile(head.landmark_weights, 0.75)
    unstable = head.landmark_weights <= np.quantile(head.landmark_weights, 0.25)
    assert e[stable].mean() < e[unstable].mean()


def test_render_tool_honours_the_camera(tmp_path):
    """tools/blender_render.py puts the head where camera.project says, principal point included:
    shifting cx by 30 px (cy by 20 px) shifts the detected face by 30 px right (20 px down)."""
    import sys

    from magic_mirror_addon.camera import Camera
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_dev.head_build.renders import ROOT_DIR

    sys.path.insert(0, str(ROOT_DIR / "tools"))
    try:
        import blender_render
    finally:
        sys.path.remove(str(ROOT_DIR / "tools"))
    head = load_head()
    base = RenderSpec(0, 0, size=256)
    from magic_mirror_dev.head_build.renders import camera_for

    c0 = camera_for(base)
    K1, K2 = c0.K.copy(), c0.K.copy()
    K1[0, 2] += 30.0
    K2[1, 2] += 20.0
    cams = [c0, Camera(K1, c0.R, c0.t, c0.width, c0.height), Camera(K2, c0.R, c0.t, c0.width, c0.height)]
    images = blender_render.render_views(head.vertices, head.triangles, cams, tmp_path, samples=4, threads=2)
    lm = FaceLandmarker(threads=1)
    det = [lm.detect(im, refine=True)[0].landmarks for im in images]
    shift = np.median(det[1][:, :2] - det[0][:, :2], 0)
    assert abs(shift[0] - 30.0) < 2.0 and abs(shift[1]) < 2.0, shift
    shift = np.median(det[2][:, :2] - det[0][:, :2], 0)
    assert abs(shift[0]) < 2.0 and abs(shift[1] - 20.0) < 2.0, shift
    proj = c0.project(head.landmarks())
    assert np.median(np.linalg.norm(proj - det[0][:, :2], axis=1)) < 4.0  # px at 256: the same frame
