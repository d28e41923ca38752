"""Brows from the image (track/brows.py): the template head with the astronaut's face rendered by
Blender raising and lowering its brows (cached by content under models/cache/performances), tracked
through the real landmark and iris models; the brows are read from the frame against the texture."""

from __future__ import annotations

import numpy as np
import pytest

from track_helpers import event_clip

N, FPS, SIZE, SAMPLES = 16, 30.0, 256, 2
RAISE = slice(5, 9)  # both brows raised (inner and outer), 0.6 / 1 / 1 / 0.6
DOWN = slice(11, 15)  # both brows lowered


@pytest.fixture(scope="module")
def brow_clip():
    """Frames 0-4, 9-10 and 15 neutral; the head turning from -15 to +15 degrees of yaw throughout."""
    return event_clip(N, FPS, SIZE, SAMPLES, [
        (RAISE, ("browInnerUpLeft", "browInnerUpRight", "browOuterUpLeft", "browOuterUpRight")),
        (DOWN, ("browDownLeft", "browDownRight"))], yaw_deg=15.0)


@pytest.fixture(scope="module")
def tracked(brow_clip):
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import template_model, track_video
    from magic_mirror_dev.subjects import astronaut_texture

    rendered, truth = brow_clip
    head = load_head()
    out = {}
    for brows in (True, False):
        model = template_model(head, texture=astronaut_texture(head, 1024))
        res = track_video(rendered.video, model, K=truth["K"], landmarker=FaceLandmarker(threads=1), brows=brows)
        out[brows] = np.stack([r.weights for r in res])
    return out


def _units(*names):
    from magic_mirror_addon.head import load_head

    all_names = list(load_head().expression_names)
    return [all_names.index(n) for n in names]


def test_a_rendered_brow_raise_and_frown_are_read_with_their_sign(tracked):
    W = tracked[True]
    raises = _units("browInnerUpLeft", "browInnerUpRight", "browOuterUpLeft", "browOuterUpRight")
    downs = _units("browDownLeft", "browDownRight")
    full_raise, full_down = np.r_[6:8], np.r_[12:14]
    assert W[full_raise][:, raises].mean() > 0.5  # a full raise read as a raise ...
    assert W[full_raise][:, downs].max() < 0.15  # ... not as a frown
    assert W[full_down][:, downs].mean() > 0.5
    assert W[full_down][:, raises].max() < 0.15
    # the landmarks alone do not see them (the reason for the image term)
    assert tracked[False][:, raises + downs].max() < 0.1


def test_a_still_face_keeps_its_brows_still(tracked):
    W = tracked[True]
    brows = _units("browInnerUpLeft", "browInnerUpRight", "browOuterUpLeft", "browOuterUpRight", "browDownLeft",
                   "browDownRight")
    still = np.r_[0:4]  # before the first raise, the head turning
    assert W[still][:, brows].max() < 0.15


def test_the_brow_reader_follows_the_rig_on_its_own_texture():
    """No detector: the template's texture rendered by the numpy rasterizer at a known pose with the
    brows raised is read back at about the true weight, the neutral at 0."""
    import cv2

    from magic_mirror_addon.camera import intrinsics
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import template_model
    from magic_mirror_addon.track.brows import BrowReader, brow_units
    from magic_mirror_addon.track.flow import FlowTerm
    from magic_mirror_addon.track.solve import Solution
    from magic_mirror_dev.subjects import astronaut_texture

    head = load_head()
    tex = astronaut_texture(head, 1024)
    model = template_model(head, texture=tex)
    names = list(model.expression_names)
    K = intrinsics(700.0, 320, 320)
    # head -Y toward the camera, +Z up the image; turned 11 degrees
    R = cv2.Rodrigues(np.array([0.0, 0.2, 0.0]))[0] @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    t = np.array([0.0, -0.01, 0.45]) - R @ model.neutral.mean(0)
    flow = FlowTerm(model, tex)

    def frame(w):
        img, mask, _, _, _ = flow.render(Solution(R, t, w, 0.0, 0.0, np.zeros((468, 2))), K, (0, 0, 320, 320), 1.0)
        g = np.where(mask, img, 90.0).astype(np.uint8)
        return np.repeat(g[..., None], 3, 2)

    units = brow_units(names)
    raise_w = np.zeros(len(names))
    for s in units.values():
        raise_w[s[1:]] = 0.8
    reader = BrowReader(model, tex)
    still = reader.read(frame(np.zeros(len(names))), R, t, K, np.zeros(len(names)))
    reader.reset()
    up = reader.read(frame(raise_w), R, t, K, np.zeros(len(names)))
    ks = [k for s in units.values() for k in s]
    assert np.abs(still[ks]).max() < 0.1
    raises = [k for s in units.values() for k in s[1:]]
    assert 0.5 < up[raises].mean() < 1.0
    assert up[[s[0] for s in units.values()]].max() < 0.1


def test_the_patch_translation_says_where_the_pose_is_off_around_the_eyes():
    """Frames rendered at a known pose, then one read with the pose put 1.5 mm too high (head +Z):
    the brows stay at 0 and the eye offsets (which move the eyeballs for the gaze, track/eyes.py)
    point down by about that much; at the right pose they stay near 0."""
    import cv2

    from magic_mirror_addon.camera import intrinsics
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import template_model
    from magic_mirror_addon.track.brows import BrowReader, brow_units
    from magic_mirror_addon.track.flow import FlowTerm
    from magic_mirror_addon.track.solve import Solution
    from magic_mirror_dev.subjects import astronaut_texture

    head = load_head()
    tex = astronaut_texture(head, 1024)
    model = template_model(head, texture=tex)
    n = len(model.expression_names)
    K = intrinsics(700.0, 320, 320)
    R = cv2.Rodrigues(np.array([0.0, -0.15, 0.0]))[0] @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    t = np.array([0.0, -0.01, 0.45]) - R @ model.neutral.mean(0)
    img, mask, _, _, _ = FlowTerm(model, tex).render(Solution(R, t, np.zeros(n), 0.0, 0.0, np.zeros((468, 2))), K,
                                                      (0, 0, 320, 320), 1.0)
    rgb = np.repeat(np.where(mask, img, 90.0).astype(np.uint8)[..., None], 3, 2)
    reader = BrowReader(model, tex)
    for _ in range(3):
        reader.read(rgb, R, t, K, np.zeros(n))
    assert np.abs(reader.eye_offsets()).max() < 0.0004
    high = t + R @ np.array([0.0, 0.0, 0.0015])
    ks = [k for u in brow_units(list(model.expression_names)).values() for k in u]
    for _ in range(2):  # the sides take turns (brows.EVERY)
        w = reader.read(rgb, R, high, K, np.zeros(n))
        assert w[ks].max() < 0.15
    off = reader.eye_offsets()
    assert (-0.0021 < off[:, 2]).all() and (off[:, 2] < -0.0007).all()
    assert np.abs(off[:, 0]).max() < 0.0006


def test_without_a_texture_the_brows_are_read_against_the_footage_itself(brow_clip):
    """``track --retarget``'s performer has no texture: its first frame (brows at rest) is the reference."""
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.track import template_model, track_video

    rendered, truth = brow_clip
    W = np.stack([r.weights for r in track_video(rendered.video, template_model(), K=truth["K"],
                                                 landmarker=FaceLandmarker(threads=1), brows_from_footage=True)])
    raises = _units("browInnerUpLeft", "browInnerUpRight", "browOuterUpLeft", "browOuterUpRight")
    downs = _units("browDownLeft", "browDownRight")
    assert W[np.r_[6:8]][:, raises].mean() > 0.4
    assert W[np.r_[12:14]][:, downs].mean() > 0.4
    assert W[np.r_[0:4]][:, raises + downs].max() < 0.15


def test_a_raise_held_through_the_take_becomes_its_rest():
    """The take's own rest (brows.BASELINE_MIN): a constant raise is read as a raise at first, then,
    once enough frames are seen, as the take's rest (a constant offset between the reference and
    the footage must not stay a raise through a real take)."""
    import cv2

    from magic_mirror_addon.camera import intrinsics
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import template_model
    from magic_mirror_addon.track.brows import BASELINE_MIN, BrowReader, brow_units
    from magic_mirror_addon.track.flow import FlowTerm
    from magic_mirror_addon.track.solve import Solution
    from magic_mirror_dev.subjects import astronaut_texture

    head = load_head()
    tex = astronaut_texture(head, 1024)
    model = template_model(head, texture=tex)
    names = list(model.expression_names)
    n = len(names)
    K = intrinsics(700.0, 320, 320)
    R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    t = np.array([0.0, -0.01, 0.45]) - R @ model.neutral.mean(0)
    units = brow_units(names)
    w = np.zeros(n)
    for s in units.values():
        w[s[1:]] = 0.7
    img, mask, _, _, _ = FlowTerm(model, tex).render(Solution(R, t, w, 0.0, 0.0, np.zeros((468, 2))), K,
                                                      (0, 0, 320, 320), 1.0)
    rgb = np.repeat(np.where(mask, img, 90.0).astype(np.uint8)[..., None], 3, 2)
    reader = BrowReader(model, tex)
    raises = [k for s in units.values() for k in s[1:]]
    reads = [reader.read(rgb, R, t, K, np.zeros(n))[raises].mean() for _ in range(BASELINE_MIN + 3)]
    assert reads[0] > 0.4
    assert min(reads[:BASELINE_MIN - 1]) > 0.15  # T's median takes part of a held raise over (method.md 5)
    assert max(reads[BASELINE_MIN:]) < 0.1
