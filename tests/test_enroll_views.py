"""Enrollment view choice and warnings (issue 20): video views spread over the head turn with no
near-duplicates, frames of one followed person never rejected as another, a partly decodable video
named, every-photo-one-side and narrow-turn warnings, poorly fitting views, and the refinement
fallback rule. Renders: the project's own synthetic subject (magic_mirror_dev/subjects.py),
cached in models/cache/enroll_tests/."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.paths import CACHE_DIR

SIZE = 320
TURN_YAWS = [-40.0, -30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0, 40.0]


@pytest.fixture(scope="session")
def head():
    from magic_mirror_addon.head import load_head
    return load_head()


@pytest.fixture(scope="session")
def turn_frames(head, landmarker):
    """Subject 7 rendered at 9 yaws from -40 to +40 degrees (a head turn), RGB arrays."""
    from magic_mirror_addon.face import read_image
    from magic_mirror_dev.subjects import render_subject

    _, paths, _ = render_subject(head, 7, size=SIZE, samples=8, views=[(y, 0.0) for y in TURN_YAWS],
                                 cache_dir=CACHE_DIR / "enroll_tests", texture_size=512, landmarker=landmarker)
    return [read_image(p) for p in paths]


def _write_video(path, frames, repeat=2, fps=10):
    import cv2

    h, w = frames[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    for f in frames:
        for _ in range(repeat):
            out.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    out.release()
    return path


def test_spread_over_yaw_covers_the_range_without_near_duplicates():
    from magic_mirror_addon.enroll.views import VIEW_MIN_SEPARATION_DEG, spread_over_yaw

    rng = np.random.default_rng(0)
    # a turn that dwells at the front (many frontal frames) and passes the sides quickly
    yaw = np.concatenate([rng.normal(0, 2, 200), np.linspace(-38, 38, 40)])
    sharp = rng.uniform(0.8, 1.0, len(yaw))
    picks = spread_over_yaw(yaw, sharp, 5)
    y = np.sort(yaw[picks])
    assert len(picks) == 5
    assert y[0] < -30 and y[-1] > 30 and np.min(np.abs(y)) < 5, y
    assert np.min(np.diff(y)) >= VIEW_MIN_SEPARATION_DEG
    # a 5-degree turn has room for 2 distinct views, not 5 near-copies
    narrow = spread_over_yaw(np.linspace(0, 5, 50), np.ones(50), 5)
    assert len(narrow) == 2


def test_video_views_spread_over_the_turn_and_keep_the_person(tmp_path, head, landmarker, turn_frames):
    from magic_mirror_addon.enroll import run_enrollment
    from magic_mirror_addon.enroll.fit import camera_yaw_pitch
    from magic_mirror_addon.enroll.views import choose_video_views

    video = _write_video(tmp_path / "turn.avi", turn_frames)
    notes: list[str] = []
    views = choose_video_views(video, head, landmarker, 5, notes=notes)
    frames = sorted(v.frame for v in views)
    assert len(views) == 5 and not notes, (frames, notes)
    shown = sorted(TURN_YAWS[f // 2] for f in frames)
    assert shown[0] <= -30 and shown[-1] >= 30 and min(abs(y) for y in shown) <= 10, shown
    assert len(set(shown)) == 5, shown   # no two views of the same render
    e = run_enrollment([], tmp_path / "s", video=video, views=5, head=head, landmarker=landmarker,
                       texture_size=128, refine=False)
    assert e.report["views_used"] == 5, e.report["views"]
    assert not any("different person" in (v.get("reason") or "") for v in e.report["views"])
    yaws = sorted(camera_yaw_pitch(c)[0] for c in e.cameras)
    assert yaws[-1] - yaws[0] > 50, yaws


def test_a_partly_decodable_video_is_named(tmp_path, head, landmarker, turn_frames):
    from magic_mirror_addon.enroll.views import choose_video_views
    from magic_mirror_addon.face.media import video_info

    video = _write_video(tmp_path / "whole.avi", turn_frames, repeat=3)
    data = video.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) * 2 // 5])      # the header still counts every frame
    _, n = video_info(cut)
    assert n == 3 * len(turn_frames)
    notes: list[str] = []
    views = choose_video_views(cut, head, landmarker, 3, notes=notes)
    assert views and any("could be decoded" in w and f"of the {n} frames" in w for w in notes), notes
    # and the whole file gives no such note
    notes = []
    choose_video_views(video, head, landmarker, 3, notes=notes)
    assert not any("could be decoded" in w for w in notes), notes


def test_narrow_turn_gives_fewer_views_and_says_why(tmp_path, head, landmarker, turn_frames):
    from magic_mirror_addon.enroll.views import choose_video_views

    video = _write_video(tmp_path / "front.avi", [turn_frames[4]] * 6)
    notes: list[str] = []
    views = choose_video_views(video, head, landmarker, 5, notes=notes)
    assert len(views) == 1
    assert any("1 of the 5 views asked for" in w and "degrees of yaw" in w for w in notes), notes


def test_one_side_and_narrow_view_warnings():
    from magic_mirror_addon.enroll.pipeline import view_coverage_warnings

    left = view_coverage_warnings([29.0, 48.0, 62.0])       # camera on the subject's left
    assert len(left) == 1 and "left side" in left[0] and "their right side" in left[0]
    right = view_coverage_warnings([-25.0, -40.0])
    assert any("right side" in w and "their left side" in w for w in right)
    assert view_coverage_warnings([-30.0, 0.0, 30.0]) == []
    narrow = view_coverage_warnings([-5.0, 3.0, 9.0])
    assert len(narrow) == 1 and "only 14 degrees" in narrow[0]


def test_poor_fit_and_refinement_fallback_rules():
    from magic_mirror_addon.enroll.pipeline import poor_fit_warnings, refinement_accepted

    w = poor_fit_warnings(np.array([1.1, 1.3, 4.2, 1.2]), ["a", "b", "c", "d"])
    assert len(w) == 1 and w[0].startswith("c:") and "expression" in w[0]
    assert poor_fit_warnings(np.array([1.1, 1.3, 1.2]), ["a", "b", "c"]) == []
    ok, worse = refinement_accepted([2.0, 3.0], [1.9, 3.05])     # within 2 %
    assert ok and worse == []
    ok, worse = refinement_accepted([2.1, 3.4, 3.0], [3.8, 8.6, 5.3])   # the one-sided set of the issue
    assert not ok and worse == [0, 1, 2]
    ok, worse = refinement_accepted([2.0, 2.0], [1.5, 2.1])       # one view 5 % worse: refused
    assert not ok and worse == [1]


def test_one_sided_photos_warn_and_the_refinement_never_fits_worse(tmp_path, head, landmarker, turn_frames):
    """Three photos of one side (yaw +20, +30, +40): the report says which side to add, and the
    shape kept fits every view's landmarks at most 2 % worse than the coarse fit."""
    from magic_mirror_addon.enroll import run_enrollment
    from magic_mirror_addon.face.draw import write_png

    photos = []
    for k in (6, 7, 8):
        photos.append(tmp_path / f"side_{k}.png")
        write_png(photos[-1], turn_frames[k])
    e = run_enrollment(photos, tmp_path / "side", head=head, landmarker=landmarker, texture_size=128)
    assert any("every photo shows the person's left side" in w and "their right side" in w
               for w in e.report["warnings"]), e.report["warnings"]
    ref = e.report["refinement"]
    coarse, refined = np.array(ref["coarse_nme_percent"]), np.array(ref["refined_nme_percent"])
    if ref["fallback"]:
        assert not e.report["refined"] and any("coarse fit" in w for w in e.report["warnings"])
        # the kept shape is the coarse one (the lid fit alone moves the lids and around them)
        still = head.groups["face"] & ~head.groups["eyes"]
        assert np.linalg.norm(e.neutral[still] - e.coarse_neutral[still], axis=1).mean() < 5e-5
    else:
        assert np.all(refined <= 1.02 * coarse), (refined, coarse)
        assert 0.0 < ref["refinement_scale"] <= 1.0
        assert (ref["refinement_scale"] < 1.0) == any("refinement was applied at" in w for w in e.report["warnings"])
