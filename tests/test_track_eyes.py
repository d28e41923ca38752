"""Blinks from the iris model's lids, and a still face that stays still: the template head rendered
by Blender (cached by content under models/cache/performances), tracked through the real landmark
and iris models."""

from __future__ import annotations

import numpy as np
import pytest

from track_helpers import event_clip

N, FPS, SIZE, SAMPLES = 14, 30.0, 256, 2
BLINK = slice(5, 9)


@pytest.fixture(scope="module")
def blink_clip():
    """Frames 0-4 and 9-13 neutral, 5-8 both eyes closing fully and opening; the head turning
    from -20 to +20 degrees of yaw throughout."""
    return event_clip(N, FPS, SIZE, SAMPLES, [(BLINK, ("eyeBlinkLeft", "eyeBlinkRight"))], yaw_deg=20.0)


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


def test_gaze_angles_invert_a_known_eyeball_turn():
    """A gaze projected through a pose and camera (the iris centre IRIS_DEPTH x r in front of the
    eyeball centre) comes back from its pixel (track/eyes.py: gaze_angles)."""
    from magic_mirror_addon.camera import intrinsics, pixels
    from magic_mirror_addon.performance import gaze_direction, head_rotation
    from magic_mirror_addon.track.eyes import IRIS_DEPTH, EyeGeometry, gaze_angles, gaze_error_deg

    K = intrinsics(600.0, 480, 480)
    eyes = EyeGeometry(np.array([[-0.031, -0.08, 0.02], [0.031, -0.08, 0.02]]), np.array([0.012, 0.012]), 0.17, 0.22)
    flip = np.diag([1.0, -1.0, -1.0]) @ np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # head (Blender) -> camera
    for yaw_head, truth in ((0.0, (20.0, -8.0)), (25.0, (-15.0, 10.0)), (-30.0, (5.0, 0.0))):
        R = flip @ head_rotation(yaw_head, 5.0, 0.0)
        t = np.array([0.0, 0.0, 0.6]) - R @ eyes.centers.mean(0)
        d = gaze_direction(np.array([truth[0], truth[0] - 3]), np.array([truth[1], truth[1]]))
        iris = pixels((eyes.centers + IRIS_DEPTH * eyes.radius[:, None] * d) @ R.T + t, K)
        got = gaze_angles(iris, R, t, K, eyes)
        want = np.radians([[truth[0], truth[1]], [truth[0] - 3, truth[1]]])
        assert gaze_error_deg(got[None], want[None]).max() < 0.01, (got, want)


def test_arkit_gaze_units_follow_the_eyes():
    """Looking to the subject's left: the left eye looks out, the right eye in; up and down for both."""
    from magic_mirror_addon.track.eyes import arkit_gaze

    g = np.radians([[[15.0, 9.0], [15.0, 9.0]], [[-30.0, -6.0], [-30.0, -6.0]]])
    a = arkit_gaze(g, full_deg=30.0)
    assert a["eyeLookOutLeft"][0] == pytest.approx(0.5) and a["eyeLookInRight"][0] == pytest.approx(0.5)
    assert a["eyeLookInLeft"][0] == 0 and a["eyeLookOutRight"][0] == 0
    assert a["eyeLookUpLeft"][0] == pytest.approx(0.3) and a["eyeLookDownRight"][0] == 0
    assert a["eyeLookInLeft"][1] == pytest.approx(1.0) and a["eyeLookOutRight"][1] == pytest.approx(1.0)
    assert a["eyeLookDownLeft"][1] == pytest.approx(0.2)


def test_a_take_keeps_its_gaze(tmp_path):
    from magic_mirror_addon.track.take import Take, fill_invalid, load_take, save_take

    n = 4
    gaze = np.radians(np.array([[[10, 2], [8, 2]], [[0, 0], [0, 0]], [[-20, -4], [-22, -4]], [[5, 1], [5, 1]]],
                               np.float32))
    valid = np.array([True, False, True, True])
    take = Take(fps=30.0, time=np.arange(n) / 30.0, rotation=np.tile(np.eye(3), (n, 1, 1)),
                translation=np.zeros((n, 3)), weights=np.zeros((n, 46), np.float32), valid=valid,
                flagged=~valid, residual=np.zeros(n), landmarks=np.zeros((n, 468, 2), np.float32), K=np.eye(3),
                image_size=np.array([64, 64]), gaze=gaze.copy())
    fill_invalid(take)  # the frame without a face: between its neighbours
    assert take.gaze[1] == pytest.approx((gaze[0] + gaze[2]) / 2, abs=1e-6)
    back = load_take(save_take(take, tmp_path / "t.npz"))
    assert back.gaze == pytest.approx(take.gaze)
    old = Take(fps=30.0, time=np.arange(n) / 30.0, rotation=take.rotation, translation=take.translation,
               weights=take.weights, valid=valid, flagged=~valid, residual=take.residual, landmarks=take.landmarks,
               K=np.eye(3), image_size=take.image_size)
    assert old.gaze.shape == (n, 2, 2) and not old.gaze.any()  # a take without a gaze looks ahead


GAZE_N = 6


@pytest.fixture(scope="module")
def gaze_clip():
    """The template head looking ahead, far to its left, far to its right and down (head still)."""
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.performance import Performance
    from magic_mirror_dev.performance import cached_performance, load_truth

    names = list(load_head().expression_names)
    gaze = np.zeros((GAZE_N, 2, 2))
    gaze[:, :, 0] = np.array([0.0, 0.0, 25.0, 25.0, -25.0, -25.0])[:, None]
    ypr = np.zeros((GAZE_N, 3))
    ypr[:, 0] = np.linspace(-10.0, 10.0, GAZE_N)
    perf = Performance(np.zeros((GAZE_N, len(names)), np.float32), ypr, np.zeros((GAZE_N, 3)), FPS, names, gaze)
    rendered = cached_performance(perf, size=SIZE, samples=SAMPLES)
    return rendered, load_truth(rendered.truth)


def test_the_tracked_gaze_follows_the_rendered_eyeballs(gaze_clip):
    """Blender's eyeballs turned by 25 degrees to either side, read back through the real landmark and
    iris models: the tracked yaw has the right side and most of the size; looking ahead stays near 0."""
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.track import template_model, track_video

    rendered, truth = gaze_clip
    res = list(track_video(rendered.video, template_model(), K=truth["K"], landmarker=FaceLandmarker(threads=1)))
    yaw = np.degrees(np.stack([r.gaze for r in res])[:, :, 0])  # (F, 2)
    assert np.abs(yaw[:2]).max() < 8.0, yaw
    assert yaw[2:4].mean() > 12.0 and yaw[4:6].mean() < -12.0, yaw


def test_the_arkit_csv_carries_the_gaze(tmp_path):
    """Written: the eye angles and the eyeLook units from the take's gaze; read back: the same gaze."""
    import csv

    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track.arkit_csv import read_arkit_csv, write_arkit_csv
    from magic_mirror_addon.track.take import Take

    head = load_head()
    n = 3
    gaze = np.radians(np.array([[[0, 0], [0, 0]], [[15, 6], [15, 6]], [[-24, -3], [-20, -3]]], np.float32))
    take = Take(fps=30.0, time=np.arange(n) / 30.0, rotation=np.tile(np.diag([1.0, 0, 0]) + np.array(
        [[0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]), (n, 1, 1)), translation=np.tile([0, 0, 0.6], (n, 1)),
        weights=np.zeros((n, 46), np.float32), valid=np.ones(n, bool), flagged=np.zeros(n, bool),
        residual=np.zeros(n), landmarks=np.zeros((n, 468, 2), np.float32), K=np.eye(3),
        image_size=np.array([64, 64]), gaze=gaze)
    path = write_arkit_csv(take, tmp_path / "g.csv", head.expression_to_arkit, head.arkit_names)
    rows = list(csv.DictReader(open(path)))
    assert float(rows[1]["EyeLookOutLeft"]) == pytest.approx(0.5, abs=1e-4)  # 15 of 30 degrees
    assert float(rows[1]["EyeLookInRight"]) == pytest.approx(0.5, abs=1e-4)
    assert float(rows[2]["EyeLookOutRight"]) == pytest.approx(0.8, abs=1e-4)
    assert float(rows[1]["LeftEyeYaw"]) == pytest.approx(np.radians(15), abs=1e-5)
    back = read_arkit_csv(path, head.expression_to_arkit, head.arkit_names, fps=30.0)
    assert back.gaze == pytest.approx(gaze, abs=1e-5)


def test_the_gated_iris_model_reads_each_iris_every_other_frame_for_the_gaze(blink_clip):
    """With gaze_every=2 each eye's iris model also runs every other frame (the eyes taking turns),
    and the iris centres it gives lie inside each eye (between its corners)."""
    from magic_mirror_addon.face import FaceLandmarker, FaceTracker, read_image
    from magic_mirror_addon.face.iris import EYE_CORNERS, GatedIris

    rendered, _ = blink_clip
    gated, tracker = GatedIris(gaze_every=2), FaceTracker(FaceLandmarker(threads=1))
    ran = np.zeros((N, 2), bool)
    for i in range(N):
        mesh = tracker.update(read_image(rendered.frames[i])).landmarks
        gated.refine(read_image(rendered.frames[i]), mesh)
        ran[i] = gated.fresh
        for k in (0, 1):
            a, b = (mesh[j, :2] for j in EYE_CORNERS[k])
            s = np.dot(gated.iris_centers[k] - a, b - a) / np.dot(b - a, b - a)
            assert 0.1 < s < 0.9, (i, k, s)
    assert (ran[:-1] | ran[1:]).all()  # no eye goes two frames without a run


def test_frames_held_back_for_the_focal_length_keep_their_own_gaze(gaze_clip):
    """Without K the first frames wait for the focal length estimate: each still gets the gaze of its
    own iris centres (the clip's first two frames look ahead, the next two far to the subject's left)."""
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.track import template_model, track_video

    rendered, _ = gaze_clip
    res = list(track_video(rendered.video, template_model(), landmarker=FaceLandmarker(threads=1)))
    yaw = np.degrees(np.stack([r.gaze for r in res])[:, 0, 0])
    assert np.abs(yaw[:2]).max() < 10.0 and yaw[2:4].min() > 8.0, yaw


def test_gaze_is_read_only_where_the_eyeballs_are_placed():
    """The template (its own eyeballs) and enrollments from two or more views read a gaze; a
    one-photo enrollment, whose eyeballs' depth is a guess, keeps the eyes looking ahead."""
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track.eyes import gaze_measurable
    from magic_mirror_addon.track.model import make_model, template_model

    head = load_head()
    assert gaze_measurable(template_model(head))
    one = make_model(head.vertices, head.expression_deltas, head, cameras=[object()], source="subject")
    two = make_model(head.vertices, head.expression_deltas, head, cameras=[object(), object()], source="subject")
    assert not gaze_measurable(one) and gaze_measurable(two)


def test_the_iris_darkness_tells_a_shown_iris_from_one_put_on_the_white(gaze_clip):
    """face/iris.py: iris_darkness on Blender's eyeballs turned 25 degrees, through the real landmark and
    iris models: the iris the model finds is dark against the eye's white (measured 0.32-0.43), and the
    same disc mirrored to the other side of the opening, onto the white, is pale (0.96-1.0) -- what
    the iris model gives where an iris hides under a lid corner (docs/method.md section 5)."""
    from magic_mirror_addon.face import FaceLandmarker, read_image
    from magic_mirror_addon.face.iris import EYE_CORNERS, IrisLandmarker, iris_darkness
    from magic_mirror_addon.track.eyes import IRIS_DARK, IRIS_PALE

    rendered, _ = gaze_clip
    lm, iris = FaceLandmarker(threads=1), IrisLandmarker()
    for i in (2, 4):  # far to the subject's left, far to its right
        rgb = read_image(rendered.frames[i])
        mesh = lm.detect(rgb, refine=True)[0].landmarks
        for k in (0, 1):
            contour, found = iris.eye(rgb, mesh, k)
            mid = (mesh[EYE_CORNERS[k][0], :2] + mesh[EYE_CORNERS[k][1], :2]) / 2
            moved = found.copy()
            moved[:, 0] = 2 * mid[0] - found[:, 0]
            shown, white = iris_darkness(rgb, contour, found), iris_darkness(rgb, contour, moved)
            assert shown < IRIS_DARK, (i, k, shown)
            assert white > IRIS_PALE + 0.2, (i, k, white)


def test_the_gaze_follows_the_eye_that_shows_its_iris():
    """GazeTracker weighs the eyes by their iris darkness: with one eye's iris on the white (an iris
    hidden under the lid corner, read 30 degrees the wrong way) the gaze is the other eye's; with
    both irises shown, the mean of the two; with both eyes shut, the last gaze."""
    from types import SimpleNamespace

    from magic_mirror_addon.camera import intrinsics
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.performance import gaze_direction, head_rotation
    from magic_mirror_addon.track import template_model
    from magic_mirror_addon.track.eyes import GAZE_GAIN, IRIS_DEPTH, GazeTracker

    tracker = GazeTracker(template_model(load_head()))
    eyes = tracker.eyes
    K = intrinsics(300.0, 256, 256)
    flip = np.diag([1.0, -1.0, -1.0]) @ np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # head (Blender) -> camera
    R = flip @ head_rotation(10.0, -5.0, 0.0)
    t = np.array([0.0, 0.0, 0.55]) - R @ eyes.centers.mean(0)
    sol = SimpleNamespace(R=R, t=t)

    def pixel(k, yaw, pitch):
        X = R @ (eyes.centers[k] + IRIS_DEPTH * eyes.radius[k] * gaze_direction(yaw, pitch)) + t
        x = K @ X
        return x[:2] / x[2]

    true_yaw, pitch = 12.0, 4.0
    iris = np.stack([pixel(0, true_yaw * GAZE_GAIN[0], pitch * GAZE_GAIN[1]),
                     pixel(1, (true_yaw - 30.0) * GAZE_GAIN[0], pitch * GAZE_GAIN[1])])
    g = np.degrees(tracker(iris, sol, K, np.ones(2), None, np.array([0.35, 0.95])))
    assert g[:, 0] == pytest.approx(true_yaw, abs=0.5) and g[:, 1] == pytest.approx(pitch, abs=0.5), g
    g = np.degrees(tracker(iris, sol, K, np.ones(2), None, np.array([0.35, 0.35])))
    assert g[:, 0] == pytest.approx(true_yaw - 15.0, abs=0.5), g  # both shown: the mean
    last = tracker(iris, sol, K, np.zeros(2), None, np.array([0.35, 0.95]))
    assert np.degrees(last[:, 0]) == pytest.approx(true_yaw - 15.0, abs=0.5)  # both shut: kept


def test_a_take_reads_its_gaze_pitch_against_its_own_rest():
    """eyes.take_gaze: a take of REST_FRAMES or more frames whose pitch sits 6 degrees low reads it
    about its median (the eyeball's 1.5 mm vertical misplacement); a rest beyond REST_MAX_DEG is
    taken only that far (a long look down stays one); a short take keeps its pitch as read."""
    from magic_mirror_addon.track.eyes import REST_FRAMES, REST_MAX_DEG, take_gaze

    n = REST_FRAMES + 20
    u = np.linspace(0.0, 1.0, n)
    g = np.zeros((n, 2, 2))
    g[:, :, 0] = np.radians(20.0 * np.sin(2 * np.pi * 2 * u))[:, None]
    g[:, :, 1] = np.radians(-6.0 + 8.0 * np.sin(2 * np.pi * 1.3 * u))[:, None]
    out = np.degrees(take_gaze(g))
    assert np.median(out[:, :, 1]) == pytest.approx(0.0, abs=0.5)
    assert np.abs(out[:, :, 0] - np.degrees(g[:, :, 0])).max() < 3.0  # the yaw as read (a 5-frame median)
    low = g.copy()
    low[:, :, 1] -= np.radians(20.0)
    want = np.median(np.degrees(low[:, :, 1])) + REST_MAX_DEG  # moved by REST_MAX_DEG only
    assert np.median(np.degrees(take_gaze(low))[:, :, 1]) == pytest.approx(want, abs=0.5)
    short = g[: REST_FRAMES - 5]
    kept = np.median(np.degrees(short[:, :, 1]))
    assert np.median(np.degrees(take_gaze(short))[:, :, 1]) == pytest.approx(kept, abs=0.5)


def test_the_upper_lids_image_shows_the_blink(blink_clip):
    """track/lids.py: the blink read from the image of the upper lid (the template head rendered by
    Blender with its texture, at the true pose): open frames read near 0 (measured 0.01-0.04), the
    fully shut ones a third of the way (0.32-0.33; GAIN takes that share into account), the half-shut
    ones between (0.25-0.28)."""
    import cv2

    from magic_mirror_addon.face import read_image
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import template_model
    from magic_mirror_addon.track.lids import BlinkReader
    from magic_mirror_dev import subjects

    rendered, truth = blink_clip
    head = load_head()
    model = template_model(head, texture=subjects.astronaut_texture(head, 1024))
    reader = BlinkReader(model, model.texture)
    got = np.zeros((N, 2))
    for i in range(N):
        gray = cv2.cvtColor(read_image(rendered.frames[i]), cv2.COLOR_RGB2GRAY).astype(np.float32)
        for j, side in enumerate(reader.sides.values()):
            got[i, j] = reader.solve_side(gray, side, truth["rotation"][i], truth["translation"][i], truth["K"],
                                          np.zeros(len(model.expression_names)), np.zeros(2))
    open_ = np.r_[0:4, 10:N]
    assert got[open_].max() < 0.1, got
    assert got[[6, 7]].min() > 0.2 and got[[6, 7]].min() > 4 * got[open_].max(), got
    assert (got[[5, 8]] < got[[6, 7]].max() + 0.02).all(), got  # half shut: not more than shut


def test_the_tracker_reads_the_blinks_from_the_lids_image_too(blink_clip, monkeypatch):
    """track_frames with a textured model and pipeline.BLINKS_FROM_IMAGE on (the default) averages the lid refit's blink with the upper
    lid's image read (track/lids.py): the shut frames still read shut (measured 0.72-0.87 with it,
    1.0 from the refit alone on this template clip), the open ones open, and the image read is in
    the result (it differs from the refit's alone where the eyes are shut)."""
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import pipeline, template_model, track_video
    from magic_mirror_dev import subjects

    rendered, truth = blink_clip
    head = load_head()
    model = template_model(head, texture=subjects.astronaut_texture(head, 1024))
    names = list(model.expression_names)
    k = [names.index("eyeBlinkLeft"), names.index("eyeBlinkRight")]

    def blinks():
        res = track_video(rendered.video, model, K=truth["K"], landmarker=FaceLandmarker(threads=1))
        return np.stack([r.weights for r in res])[:, k]

    monkeypatch.setattr(pipeline, "BLINKS_FROM_IMAGE", True)
    with_image = blinks()
    monkeypatch.setattr(pipeline, "BLINKS_FROM_IMAGE", False)
    refit_only = blinks()
    open_ = np.r_[0:4, 10:N]
    assert with_image[[6, 7]].min() > 0.55, with_image
    assert with_image[open_].max() < 0.2, with_image
    assert np.abs(with_image[[6, 7]] - refit_only[[6, 7]]).max() > 0.05, (with_image, refit_only)


def test_the_lids_image_reads_open_where_it_shows_no_blink_and_counts_only_with_the_refit(blink_clip, monkeypatch):
    """track/lids.py's two guards against false blinks on real footage (lp_d18: 9 blinks read, 2 by
    eye; docs/method.md section 5). OPEN_CHECK: a read the coarsest level does not match better than
    the open eye is open; on a flat frame (the image shows nothing) the read stayed where the last
    frame's left it, 0.2-0.3 (a blink after GAIN), measured without the check. GATE: the image's read
    counts only where the lid refit shows some closing: a shut frame reads 0.33 from the image, 0 with
    the refit's blink at 0, 0.7 with it at 0.3."""
    import cv2

    from magic_mirror_addon.face import read_image
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import lids, template_model
    from magic_mirror_dev import subjects

    rendered, truth = blink_clip
    head = load_head()
    model = template_model(head, texture=subjects.astronaut_texture(head, 1024))
    reader = lids.BlinkReader(model, model.texture)
    n = len(model.expression_names)
    R, t, K = truth["rotation"][0], truth["translation"][0], truth["K"]
    flat = np.full(read_image(rendered.frames[0]).shape[:2], 128.0, np.float32)

    def flat_reads():
        got = []
        for key, side in reader.sides.items():
            reader.last[key] = 0.8  # the last frame's read: the start Gauss-Newton takes on a flat image
            got.append(reader.solve_side(flat, side, R, t, K, np.zeros(n), np.zeros(2)))
        return np.array(got)

    assert (flat_reads() == 0.0).all()
    monkeypatch.setattr(lids, "OPEN_CHECK", False)
    assert flat_reads().max() > 0.1  # the check is what keeps it open
    monkeypatch.setattr(lids, "OPEN_CHECK", True)

    names = list(model.expression_names)
    k = [names.index("eyeBlinkLeft"), names.index("eyeBlinkRight")]
    zero = {s: np.zeros(2) for s in reader.sides}
    out = {}
    for refit in (0.0, 0.3):
        reader.reset()
        w = np.zeros(n)
        w[k] = refit
        out[refit] = reader.read(read_image(rendered.frames[6]), truth["rotation"][6], truth["translation"][6], K, w,
                                 zero)[k]
        assert reader.reads[-1].min() > 0.2  # the image shows the shut lids either way
    assert (out[0.0] == 0.0).all(), out
    assert out[0.3].min() > 0.5, out
