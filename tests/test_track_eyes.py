"""Blinks from the iris model's lids, and a still face that stays still: the template head rendered
by Blender (cached by content under models/cache/performances), tracked through the real landmark
and iris models."""

from __future__ import annotations

import numpy as np
import pytest

N, FPS, SIZE, SAMPLES = 14, 30.0, 256, 2
BLINK = slice(5, 9)


@pytest.fixture(scope="module")
def blink_clip():
    """Frames 0-4 and 9-13 neutral, 5-8 both eyes closing fully and opening; the head turning
    from -20 to +20 degrees of yaw throughout."""
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.performance import Performance
    from magic_mirror_dev.performance import cached_performance, load_truth

    head = load_head()
    names = list(head.expression_names)
    w = np.zeros((N, len(names)), np.float32)
    for k in ("eyeBlinkLeft", "eyeBlinkRight"):
        w[BLINK, names.index(k)] = [0.6, 1.0, 1.0, 0.6]
    ypr = np.zeros((N, 3))
    ypr[:, 0] = np.linspace(-20.0, 20.0, N)
    perf = Performance(w, ypr, np.zeros((N, 3)), FPS, names)
    rendered = cached_performance(perf, size=SIZE, samples=SAMPLES)
    return rendered, load_truth(rendered.truth)


@pytest.fixture(scope="module")
def tracked(blink_clip):
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.track import template_model, track_video

    rendered, truth = blink_clip
    return {eyes: np.stack([r.weights for r in track_video(rendered.video, template_model(), K=truth["K"],
                                                           landmarker=FaceLandmarker(threads=1), eyes=eyes)])
            for eyes in (True, False)}


def test_the_iris_model_closes_the_lids_the_mesh_model_barely_closes(blink_clip):
    from magic_mirror_addon.face import FaceLandmarker, read_image
    from magic_mirror_addon.face.iris import IrisLandmarker

    rendered, _ = blink_clip
    lm, iris = FaceLandmarker(threads=1), IrisLandmarker()

    def apertures(i):
        rgb = read_image(rendered.frames[i])
        mesh = lm.detect(rgb, refine=True)[0].landmarks
        refined, irises = iris.refine(rgb, mesh)
        assert irises.shape == (2, 5, 3)
        iod = np.linalg.norm(mesh[33, :2] - mesh[263, :2])
        return [np.linalg.norm(p[159, :2] - p[145, :2]) / iod for p in (mesh, refined)]

    (mesh_open, iris_open), (mesh_shut, iris_shut) = apertures(3), apertures(6)
    assert iris_shut < 0.5 * iris_open  # measured 0.04 vs 0.13 on renders
    assert mesh_shut > iris_shut  # the mesh model's own lids stay further apart


def test_the_gated_iris_model_gives_the_same_lids_and_skips_still_eyes(blink_clip):
    """GatedIris runs the iris model when the mesh's lids move (the blink) and carries its lids
    otherwise: the lid apertures match those of running it on every frame, and a repeated frame
    does not run it again."""
    from magic_mirror_addon.face import FaceLandmarker, FaceTracker, read_image
    from magic_mirror_addon.face.iris import GatedIris, IrisLandmarker

    rendered, _ = blink_clip
    iris = IrisLandmarker()
    gated, tracker = GatedIris(iris), FaceTracker(FaceLandmarker(threads=1))
    for i in range(N):
        rgb = read_image(rendered.frames[i])
        mesh = tracker.update(rgb).landmarks
        full, carried = iris.refine(rgb, mesh)[0], gated.refine(rgb, mesh)
        iod = np.linalg.norm(mesh[33, :2] - mesh[263, :2])
        for up, lo in ((159, 145), (386, 374)):
            gap = [np.linalg.norm(p[up, :2] - p[lo, :2]) / iod for p in (full, carried)]
            assert abs(gap[0] - gap[1]) < 0.015, (i, gap)
    runs = gated.runs
    gated.refine(rgb, mesh)  # the same frame again: the lids have not moved
    assert gated.runs == runs
    assert runs < 2 * N + 1


def test_blinks_are_tracked_and_a_still_face_stays_still(tracked, blink_clip):
    from magic_mirror_addon.head import load_head

    _, truth = blink_clip
    names = list(load_head().expression_names)
    blinks = [names.index("eyeBlinkLeft"), names.index("eyeBlinkRight")]
    W = tracked[True]
    still = np.r_[0:4, 11:N]  # a frame away from the blink on either side
    assert W[6:8][:, blinks].mean() > 0.5
    assert W[still][:, blinks].max() < 0.15
    assert np.abs(W[still]).mean() < 0.02  # every unit, the still frames
    assert W[6:8][:, blinks].mean() > tracked[False][6:8][:, blinks].mean() + 0.2  # the iris model's lids matter


def test_the_detector_gain_file_says_the_detector_under_responds():
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track.model import detector_gain

    head = load_head()
    g = detector_gain(head)
    names = list(head.expression_names)
    assert g.shape == (46,) and np.all((g >= 0.1) & (g <= 1.5))
    assert g[names.index("jawOpen")] < 0.9 and g[names.index("browInnerUpLeft")] < 0.6
