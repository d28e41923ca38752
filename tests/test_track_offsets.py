"""The enrollment's landmark offsets: where the detector put a person's landmarks on the enrollment
views beyond what the fitted neutral explains. A detector that sees this face with a consistent bias
must not make the tracker read expressions into a neutral face."""

from __future__ import annotations

import numpy as np

from magic_mirror_addon.camera import Camera, orbit_camera
from magic_mirror_addon.head import load_head
from magic_mirror_addon.performance import DISTANCE, LENS_MM, SENSOR_MM, face_pivot
from magic_mirror_addon.track import Solver
from magic_mirror_addon.track.model import enrollment_landmark_offset, make_model
from magic_mirror_addon.camera import pixels


def _views(head, size=512):
    """The enrollment's five views of the template's face, as the performance camera frames it."""
    pivot = face_pivot(head.vertices, head)
    f = LENS_MM / SENSOR_MM * size
    return [orbit_camera(yaw, pitch, DISTANCE, pivot, f, size, size) for yaw, pitch in ((0, 0), (-30, 0), (30, 0), (-15, 10), (15, -8))]


def _turned(cam, yaw_deg):
    """(R, t) of ``cam`` with the head turned by ``yaw_deg`` about its vertical axis (a view between
    the enrollment's)."""
    a = np.radians(yaw_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(cam.R) @ Rz, np.asarray(cam.t)


def _detect(model, cam, bias):
    """What a detector with a fixed per-landmark bias (head frame) sees of the neutral from ``cam``."""
    P = model.landmarks(np.zeros(len(model.expression_names)), cam.R, cam.t) + bias
    return pixels(P @ np.asarray(cam.R).T + cam.t, cam.K)


def test_offsets_recover_a_consistent_detector_bias_and_keep_a_neutral_face_neutral():
    head = load_head()
    plain = make_model(head.vertices, head.expression_deltas, head)
    # a bias shaped like an expression (as on the synthetic subject: a constant mouthPressLeft of 0.13)
    press = head.expression_names.index("mouthPressLeft")
    bias = 0.7 * plain.basis[:, :, press]
    lips = np.flatnonzero(np.linalg.norm(bias, axis=1) > 1e-4)
    cams = _views(head)
    seen = np.stack([_detect(plain, c, bias) for c in cams])
    off = enrollment_landmark_offset(plain, cams, seen)
    # recovered where it is (the ridge keeps it a little short), nothing invented elsewhere
    assert np.linalg.norm(off[lips] - bias[lips], axis=1).mean() < 0.35 * np.linalg.norm(bias[lips], axis=1).mean()
    others = np.setdiff1d(np.arange(468), lips)
    assert np.abs(off[others]).max() < 1e-4
    with_off = make_model(head.vertices, head.expression_deltas, head, cams, view_landmarks=seen)
    assert np.allclose(with_off.base, plain.base + off) and with_off.landmark_offset is not None
    # a new view of the same neutral face, the same detector: the plain model reads expressions into it
    new = _views(head)[0]
    new = Camera(new.K, *_turned(new, 20.0), new.width, new.height)
    u = _detect(plain, new, bias)
    w_plain = Solver(plain, new.K).solve(u).w
    w_off = Solver(with_off, new.K).solve(u).w
    assert np.abs(w_plain).sum() > 0.1  # the bias is read as a mouth expression (part smile, part press)
    assert np.abs(w_off).sum() < 0.25 * np.abs(w_plain).sum()
