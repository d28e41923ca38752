"""Video tracking mode: MediaPipe's video mode matched, faces lost and found, the same face kept."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from magic_mirror_addon.face import FaceTracker, iter_video_frames, samples
from magic_mirror_addon.face.metrics import nme

from media_helpers import write_video
from magic_mirror_addon.face.tracker import SCENE_CUT, scene_distance, scene_signature

SCENES = Path(__file__).parent / "fixtures" / "face" / "scenes_mediapipe.json"  # tools/make_mediapipe_fixture.py



@pytest.fixture(scope="module")
def photo() -> np.ndarray:
    return samples.astronaut()


def test_tracking_matches_mediapipe_video_mode(landmarker, photo):
    """With the default settings (no cut, no periodic re-detect within 10 frames) the tracker is
    MediaPipe's video mode: detector on frame 0, then ROI from the previous landmarks."""
    clip = json.loads(SCENES.read_text())["clip"]
    frames = list(samples.synthetic_clip(photo, clip["length"]))[: clip["frames"]]
    tracker = FaceTracker(landmarker)
    for rgb, reference in zip(frames, clip["faces"]):
        face = tracker.update(rgb)
        assert face is not None and len(reference) == 1
        assert nme(face.landmarks, np.array(reference[0])) <= 0.0005
    assert tracker.stats.detections == 1 and tracker.stats.scene_cuts == 0



def face_centre(t: float, size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """Where samples.clip_frame puts the face centre at time t."""
    _, _, dx, dy = samples.clip_pose(t)
    return np.array([size[0] / 2 + dx, size[1] / 2.5 + dy])


def test_tracker_follows_a_video_file_through_gaps_and_cuts(tmp_path, landmarker, photo):
    """A clip the test writes itself: the face moving, a frame with the face hidden (no cut:
    the presence drop must lose it), a black frame and a cut to a picture without a face, then
    the face again. Frames come back in order; the tracker mostly tracks, and finds it again."""
    from skimage import data

    times = [i / 59 for i in range(30)]
    frames = [samples.clip_frame(photo, t) for t in times]
    hidden = frames[12].copy()
    cx, cy = face_centre(times[12]).astype(int)
    hidden[cy - 90 : cy + 90, cx - 70 : cx + 70] = 150  # the face covered, the scene unchanged
    frames[12] = hidden
    frames[18] = np.zeros_like(frames[18])
    coffee = cv2.resize(data.coffee(), (640, 480))
    frames[19:22] = [coffee] * 3
    path = write_video(tmp_path / "session.mp4", frames)

    tracker = FaceTracker(landmarker)
    results = [tracker.update(rgb) for rgb in iter_video_frames(path)]
    assert len(results) == len(frames)
    empty = {12, 18, 19, 20, 21}
    for i, (t, face) in enumerate(zip(times, results)):
        if i in empty:
            assert face is None, i
        else:
            assert face is not None, i
            assert np.linalg.norm(face.landmarks[:, :2].mean(0) - face_centre(t)) < 25, i
    s = tracker.stats
    assert s.frames == 30 and s.lost == len(empty)
    assert s.scene_cuts >= 2  # into black / coffee and back to the face
    assert s.detections <= 12  # most frames were tracked without the detector


def sliding_in(two: np.ndarray, shown: int) -> np.ndarray:
    """The two-face canvas with only the right-most ``shown`` columns of the large head visible
    at the left edge, as if it were walking into the picture."""
    frame = two.copy()
    frame[:, :300] = 128
    if shown:
        frame[:, :shown] = two[:, 300 - shown : 300]
    return frame


def test_tracker_keeps_the_same_face_when_a_larger_one_appears(landmarker, photo):
    """The small face is followed from the start; a larger one walks in and stays. Periodic
    re-detection (every 3 frames here) must pick the face nearest to the followed one."""
    two = samples.two_faces(photo)
    frames = [sliding_in(two, 0)] * 3 + [sliding_in(two, shown) for shown in range(0, 301, 25)] + [two] * 6
    tracker = FaceTracker(landmarker, redetect_every=3)
    for i, rgb in enumerate(frames):
        face = tracker.update(rgb)
        assert face is not None, i
        assert face.center[0] > 330, i  # the small head sits right of x = 300
    assert tracker.stats.scene_cuts == 0
    assert tracker.stats.detections >= 4  # re-detections happened while both faces were there
    assert len(landmarker.detect(frames[-1])) == 2


def test_scene_signature_separates_cuts_from_motion(photo):
    from skimage import data

    a = scene_signature(samples.clip_frame(photo, 0.0))
    moved = scene_signature(samples.clip_frame(photo, 1 / 59))  # the next frame of a 60-frame clip
    cut = scene_signature(cv2.resize(data.coffee(), (640, 480)))
    assert scene_distance(a, moved) < SCENE_CUT / 2
    assert scene_distance(a, cut) > 2 * SCENE_CUT


def test_periodic_check_keeps_the_tracked_landmarks(landmarker, photo):
    """The periodic detection only checks the track: while it sees the same face, the landmarks
    are those of pure tracking (no jump on the check frames)."""
    frames = list(samples.synthetic_clip(photo, 60))[:16]
    checked, free = FaceTracker(landmarker, redetect_every=4), FaceTracker(landmarker, redetect_every=10**9)
    for i, rgb in enumerate(frames):
        a, b = checked.update(rgb), free.update(rgb)
        assert a is not None and b is not None, i
        assert np.array_equal(a.landmarks, b.landmarks), i
    assert checked.stats.detections >= 4 and checked.stats.switches == 0
    assert free.stats.detections == 1
