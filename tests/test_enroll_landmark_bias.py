"""The detector-offset measurement behind `bench enroll --only landmark_oracle`
(magic_mirror_dev/landmark_bias.py): the per-landmark offsets are recovered from projections of a
known offset field, a head carrying them reproduces them in every view, and on real renders of a
synthetic subject (the real detector) they explain most of the true mesh's landmark error."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.paths import CACHE_DIR
from magic_mirror_dev.landmark_bias import detector_offsets, landmark_nme, with_landmark_offsets
from magic_mirror_dev.subjects import VIEWS_5, bench_cameras

SIZE = 384
VIEWS_A = [(0.0, 0.0), (-30.0, 0.0), (30.0, 0.0)]


@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head
    return load_head()


def _shape(head, seed: int) -> np.ndarray:
    return head.shape(identity=head.sample_identity(np.random.default_rng(seed), 1.5))


def test_offsets_are_recovered_from_projected_landmarks(head):
    """Detections projected from the head's landmarks plus a known field (up to 6 mm) over the
    bench's 5 views: the solved offsets match it to within 10 micrometres in the image-plane axes
    (head X, Z) and in depth (the views span 60 degrees; measured 1e-5 mm: the noise-free
    projection is reproduced)."""
    v = _shape(head, 11)
    cams = bench_cameras(head, 1024, VIEWS_5)
    rng = np.random.default_rng(5)
    true = rng.uniform(-0.006, 0.006, (468, 3)).astype(np.float32)
    dets = [c.project(head.landmarks_for_view(v, c.R, c.t) + true) for c in cams]
    got = detector_offsets(head, v, cams, dets)
    err = np.abs(got - true)
    assert err[:, [0, 2]].max() < 1e-5, err[:, [0, 2]].max()
    assert np.median(err[:, 1]) < 1e-5, np.median(err[:, 1])
    assert landmark_nme(head, v, cams, dets, got).max() < 0.05
    assert landmark_nme(head, v, cams, dets).min() > 2.0    # the field is far from nothing


def test_a_head_with_offsets_carries_them_in_every_view_and_leaves_the_head_alone(head):
    v = _shape(head, 12)
    off = np.random.default_rng(6).normal(0, 0.003, (468, 3)).astype(np.float32)
    before = head.landmark_view_correction.copy()
    h2 = with_landmark_offsets(head, off)
    for c in bench_cameras(head, 512, VIEWS_5):
        d = h2.landmarks_for_view(v, c.R, c.t) - head.landmarks_for_view(v, c.R, c.t)
        np.testing.assert_allclose(d, off, atol=1e-6)
    np.testing.assert_array_equal(head.landmark_view_correction, before)
    with pytest.raises(ValueError, match="offsets of shape"):
        with_landmark_offsets(head, off[:10])


def test_offsets_explain_the_true_mesh_landmark_error_on_renders(head, landmarker):
    """Subject A of the enrollment tests (Blender renders, 3 views at 384 px, the real detector):
    the true mesh at the true cameras fits the detections at several % NME; with its own offsets
    the error falls to less than half (measured 3.9 -> 1.0 % mean, 2.7 / 4.6 / 4.4 -> 1.2 / 1.1 / 0.7 %)."""
    from magic_mirror_addon.enroll.views import load_photo_views
    from magic_mirror_dev.subjects import render_subject

    gt, paths, cams = render_subject(head, 7, size=SIZE, samples=8, views=VIEWS_A,
                                     cache_dir=CACHE_DIR / "enroll_tests", texture_size=512, landmarker=landmarker)
    dets = [v.landmarks[:, :2] for v in load_photo_views(paths, landmarker)]
    assert len(dets) == 3
    off = detector_offsets(head, gt, cams, dets)
    before = landmark_nme(head, gt, cams, dets)
    after = landmark_nme(head, gt, cams, dets, off)
    assert after.mean() < 0.5 * before.mean(), (before, after)
    assert np.all(after < before)


def test_training_subjects_render_in_one_batch_and_are_cached(head, landmarker, tmp_path):
    """Two subjects of the bench's recipe (training seeds, never the bench's 0-5), 2 views each at
    256 px, rendered by one Blender process: the detector finds every face, the subjects' own
    offsets explain most of their landmark error, and a second call reads the cache."""
    from magic_mirror_dev.landmark_bias import render_training_subjects

    kw = dict(size=256, samples=4, views=[(0.0, 0.0), (30.0, 0.0)], texture_size=512, landmarker=landmarker,
              cache_dir=tmp_path)
    subs = render_training_subjects(head, [120, 121], **kw)
    assert [s.seed for s in subs] == [120, 121]
    pngs = sorted(tmp_path.glob("*.png"))
    assert len(pngs) == 4
    stamps = [p.stat().st_mtime_ns for p in pngs]
    for s in subs:
        assert all(d is not None and d.shape == (468, 2) for d in s.landmarks)
        off = detector_offsets(head, s.vertices, s.cameras, s.landmarks)
        before = landmark_nme(head, s.vertices, s.cameras, s.landmarks)
        after = landmark_nme(head, s.vertices, s.cameras, s.landmarks, off)
        assert after.mean() < 0.5 * before.mean(), (before, after)
    again = render_training_subjects(head, [121], **kw)
    assert [p.stat().st_mtime_ns for p in sorted(tmp_path.glob("*.png"))] == stamps
    np.testing.assert_array_equal(again[0].landmarks[0], subs[1].landmarks[0])
