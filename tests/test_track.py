"""Track: a clip rendered by Blender with known weights and pose is tracked back; frames without a
face, a cut and a second face; the take file and the Live Link Face CSV round trip."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from magic_mirror_addon.head import load_head
from magic_mirror_addon.track import (Take, load_take, read_arkit_csv, save_take, take_from_frames, template_model,
                                      track_frames, track_video, TrackInfo, TrackError)
from magic_mirror_addon.track.solve import rotation_angle_deg

from track_helpers import performance as _performance


@pytest.fixture(scope="module")
def performance():
    return _performance()


@pytest.fixture(scope="module")
def model():
    return template_model()


@pytest.fixture(scope="module")
def frames(performance):
    rendered, _ = performance
    return [cv2.imread(str(p))[:, :, ::-1].copy() for p in rendered.frames]


def test_synthetic_clip_is_tracked_back(performance, model, landmarker):
    rendered, truth = performance
    info = TrackInfo()
    results = list(track_video(rendered.video, model, K=truth["K"], landmarker=landmarker, info=info))
    assert len(results) == len(truth["weights"]) and all(r.valid for r in results)
    pose = [rotation_angle_deg(r.rotation, R) for r, R in zip(results, truth["rotation"])]
    assert np.mean(pose) < 6.0 and np.max(pose) < 10.0  # measured 4.0 deg mean on 48 frames at 256 px
    moved = np.linalg.norm([r.translation - t for r, t in zip(results, truth["translation"])], axis=1)
    assert np.mean(moved) < 0.03
    W = np.stack([r.weights for r in results])
    gt = truth["weights"]
    assert W.min() >= 0.0 and W.max() <= 1.0
    names = model.expression_names
    jaw = names.index("jawOpen")
    # the jaw opening is recovered where it happens and not elsewhere
    assert W[gt[:, jaw] > 0.4, jaw].mean() > 0.2
    assert W[gt[:, jaw] < 0.05, jaw].mean() < 0.1
    assert np.median([r.residual for r in results]) < 0.03


def test_frames_without_a_face_and_a_cut(frames, performance, model, landmarker):
    from skimage import data

    _, truth = performance
    clip = list(frames)
    clip[5] = np.full_like(clip[5], 128)  # no face, same grey as the background: no cut
    coffee = cv2.resize(data.coffee(), clip[0].shape[1::-1])
    clip[9] = coffee  # a cut to a picture without a face, and back
    info = TrackInfo()
    results = list(track_frames(clip, model, 24.0, K=truth["K"], landmarker=landmarker, info=info))
    assert len(results) == len(clip)
    assert [i for i, r in enumerate(results) if not r.valid] == [5, 9]
    assert results[5].flagged and results[5].event == "no face" and np.isnan(results[5].residual)
    assert info.cuts >= 2  # into the picture and back
    take = take_from_frames(results, 24.0, truth["K"], (192, 192), expression_names=model.expression_names)
    # the hole is filled between its neighbours
    mid = 0.5 * (take.translation[4] + take.translation[6])
    assert np.linalg.norm(take.translation[5] - mid) < 1e-9
    assert np.allclose(take.weights[5], 0.5 * (take.weights[4] + take.weights[6]), atol=1e-6)
    assert rotation_angle_deg(take.rotation[9], truth["rotation"][9]) < 10.0


def test_the_enrolled_face_is_followed_when_a_larger_stranger_is_there(frames, performance, model, landmarker):
    """Two faces: the rendered head (the subject) and a larger real photo of someone else; the
    identity residual picks the subject from the first frame on."""
    from skimage import data

    _, truth = performance
    h = frames[0].shape[0]
    H = int(1.6 * h)
    stranger = cv2.resize(np.ascontiguousarray(data.astronaut()[60:230, 160:330]), (H, H))
    canvas = []
    for f in frames[:6]:
        pad = np.full((H, h, 3), 137, np.uint8)  # the render's grey background
        pad[(H - h) // 2:(H - h) // 2 + h] = f
        canvas.append(np.concatenate([stranger, pad], axis=1))
    faces = landmarker.detect(canvas[0])
    assert len(faces) == 2 and faces[0].center[0] < H  # the stranger is the larger face
    K = truth["K"].copy()
    K[0, 2] += H  # the subject's frame sits right of the stranger, centred vertically
    K[1, 2] += (H - h) // 2
    results = list(track_frames(canvas, model, 24.0, K=K, landmarker=landmarker))
    for r in results:
        assert r.valid and np.nanmean(r.landmarks[:, 0]) > H


def test_take_and_arkit_csv_round_trip(tmp_path):
    head = load_head()
    rng = np.random.default_rng(0)
    n = 30
    from magic_mirror_addon.track.arkit_csv import rotation_from_angles, write_arkit_csv

    angles = rng.uniform(-0.5, 0.5, (n, 3))
    R = np.stack([rotation_from_angles(*a) for a in angles])
    w = np.clip(rng.uniform(-0.5, 1.0, (n, 46)), 0, 1).astype(np.float32)
    take = Take(fps=30.0, time=np.arange(n) / 30.0, rotation=R, translation=np.tile([0, 0, 0.6], (n, 1)), weights=w,
                valid=np.ones(n, bool), flagged=np.zeros(n, bool), residual=np.zeros(n),
                landmarks=np.zeros((n, 468, 2), np.float32), K=np.eye(3), image_size=np.array([640, 480]),
                source="synthetic", expression_names=head.expression_names)
    back = load_take(save_take(take, tmp_path / "take.npz"))
    assert np.array_equal(back.weights, take.weights) and np.allclose(back.rotation, take.rotation)
    assert back.expression_names == head.expression_names
    path = write_arkit_csv(take, tmp_path / "take.csv", head.expression_to_arkit, head.arkit_names)
    header = path.read_text().splitlines()[0].split(",")
    assert header[:3] == ["Timecode", "BlendShapeCount", "EyeBlinkLeft"] and header[-1] == "RightEyeRoll"
    assert len(header) == 2 + 52 + 9
    read = read_arkit_csv(path, head.expression_to_arkit, head.arkit_names, expression_names=head.expression_names)
    assert read.fps == 30.0 and read.n_frames == n  # the frame field rolls over at 30
    assert np.allclose(read.time, take.time, atol=1e-3)
    M = head.expression_to_arkit
    # exact in the ARKit space (6 decimals in the file); the 46 weights wherever ARKit tells them apart
    assert np.abs(read.weights @ M - np.clip(w @ M, 0, 1)).max() < 1e-4
    for a, b in zip(read.rotation, R):
        assert rotation_angle_deg(a, b) < 1e-3


def test_unreadable_and_truncated_videos(tmp_path, frames, model, landmarker, performance):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(TrackError, match="bad.mp4"):
        next(track_video(bad, model, landmarker=landmarker))
    _, truth = performance
    avi = tmp_path / "clip.avi"  # MJPG in AVI: the header keeps the full length, the frames are cut off
    writer = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"MJPG"), 24.0, frames[0].shape[1::-1])
    for f in frames:
        writer.write(np.ascontiguousarray(f[:, :, ::-1]))
    writer.release()
    data = avi.read_bytes()
    cut = tmp_path / "truncated.avi"
    cut.write_bytes(data[: len(data) // 2])
    got = []
    with pytest.raises(TrackError, match="stopped at frame"):
        for r in track_video(cut, model, K=truth["K"], landmarker=landmarker):
            got.append(r)
    assert 0 < len(got) < len(frames)  # what was read is kept


def test_optical_flow_term_tracks_the_clip(performance, landmarker):
    """E_flow with the subject's texture (here the astronaut's face in the template's UV atlas):
    the take stays valid and its pose is no worse than from the landmarks alone."""
    from magic_mirror_dev.subjects import astronaut_texture

    rendered, truth = performance
    with pytest.raises(TrackError, match="texture"):
        next(track_video(rendered.video, template_model(), K=truth["K"], landmarker=landmarker, flow=True))
    model = template_model(texture=astronaut_texture(load_head(), 512))
    errors = {}
    for flow in (False, True):
        res = list(track_video(rendered.video, model, K=truth["K"], landmarker=landmarker, flow=flow))
        assert len(res) == len(truth["weights"]) and all(r.valid for r in res)
        errors[flow] = np.mean([rotation_angle_deg(r.rotation, R) for r, R in zip(res, truth["rotation"])])
    assert errors[True] < errors[False] + 0.5


def test_track_cli_writes_take_report_and_csv_and_reads_the_csv_back(tmp_path, performance):
    from magic_mirror_addon.cli import main

    rendered, truth = performance
    take_path, csv_path = tmp_path / "out" / "take.npz", tmp_path / "out" / "take.csv"
    assert main(["track", str(rendered.video), "-o", str(take_path), "--csv", str(csv_path), "--end", "0.5"]) == 0
    take = load_take(take_path)
    assert take.n_frames == 12 and take.valid.all()  # 0.5 s at 24 fps
    assert take.weights.shape == (12, 46) and take.landmarks.shape == (12, 468, 2)
    import json

    report = json.loads((take_path.parent / "report.json").read_text())
    assert report["frames"] == 12 and report["lost_frames"] == [] and report["intrinsics"] == "estimated"
    assert len(report["reprojection_nme_pct"]) == 12 and report["reprojection_nme_pct_median"] < 3.0
    back = tmp_path / "back.npz"
    assert main(["track", "--csv", str(csv_path), "--fps", "24", "-o", str(back)]) == 0
    again = load_take(back)
    head = load_head()
    M = head.expression_to_arkit
    face = [k for k, n in enumerate(head.arkit_names) if not n.lower().startswith("eyelook")]  # those: the gaze's
    assert again.n_frames == 12
    assert np.abs(again.weights @ M - np.clip(take.weights @ M, 0, 1))[:, face].max() < 1e-4
    assert np.abs(again.gaze - take.gaze).max() < 1e-5 and np.abs(take.gaze).max() > 0


def test_a_hidden_mouth_is_flagged(frames, performance, landmarker):
    """A dark disc over the lips on some frames: those frames are flagged as occluded (the subject's
    texture no longer matches there), the clear ones are not."""
    from magic_mirror_dev.subjects import astronaut_texture

    _, truth = performance
    model = template_model(texture=astronaut_texture(load_head(), 512))
    clean = list(track_frames(frames[:8], model, 24.0, K=truth["K"], landmarker=landmarker))
    assert not any(r.event.startswith("occluded") for r in clean)
    hidden = [f.copy() for f in frames[:8]]
    for i in (3, 4, 5, 6):
        x, y = clean[i].landmarks[[13, 14]].mean(0)  # between the lips
        cv2.circle(hidden[i], (int(x), int(y)), 16, (20, 20, 20), -1)
    res = list(track_frames(hidden, model, 24.0, K=truth["K"], landmarker=landmarker))
    flagged = [i for i, r in enumerate(res) if r.event.startswith("occluded")]
    assert set(flagged) <= {3, 4, 5, 6} and len(flagged) >= 3, [(r.index, r.event) for r in res]
    assert all(res[i].flagged and res[i].valid for i in flagged)


def test_the_fused_blink_pair_is_solved_exactly():
    """solve.fused_pair_qp (the lid refit's two blinks with an L1 term on their difference) against
    a fine grid over the box, on random problems: one eye alone, both together, and in between."""
    from magic_mirror_addon.track.solve import fused_pair_qp

    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(np.linspace(0, 1, 401), np.linspace(0, 1, 401)), -1).reshape(-1, 2)
    for _ in range(20):
        A = rng.normal(size=(2, 2))
        H = A @ A.T + 0.1 * np.eye(2)
        g, mu = rng.normal(size=2), float(rng.uniform(0.0, 1.0))

        def f(x):
            x = np.atleast_2d(x)
            return 0.5 * np.einsum("ni,ij,nj->n", x, H, x) + x @ g + mu * np.abs(x[:, 0] - x[:, 1])

        w = fused_pair_qp(H, g, mu, np.zeros(2))
        assert np.all((w >= 0) & (w <= 1))
        assert f(w)[0] <= f(grid).min() + 1e-6
