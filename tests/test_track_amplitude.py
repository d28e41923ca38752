"""The per-unit L1 threshold (solve.UNIT_TAU): units whose landmark signal lies under mu_spa's
threshold get an L1 weight set per frame so that their threshold is tau weight units. On the
template's own landmarks (the tracking model projected from a view between the enrollment's),
a smile comes back at about its weight less tau, more than under mu_spa alone, and a still face stays
still."""

from __future__ import annotations

import numpy as np

from magic_mirror_addon.camera import orbit_camera, pixels
from magic_mirror_addon.head import load_head
from magic_mirror_addon.performance import DISTANCE, LENS_MM, SENSOR_MM, face_pivot
from magic_mirror_addon.track import Solver, template_model
from magic_mirror_addon.track.solve import UNIT_TAU, Params


def _frames(model, weights, yaws, size=256):
    """(K, landmarks per frame) of the model's own landmarks for ``weights`` at each head yaw."""
    head = model.head
    f = LENS_MM / SENSOR_MM * size
    out = []
    for yaw in yaws:
        cam = orbit_camera(yaw, 0.0, DISTANCE, face_pivot(head.vertices, head), f, size, size)
        R, t = np.asarray(cam.R, np.float64), np.asarray(cam.t, np.float64)
        out.append(pixels(model.landmarks(weights, R, t) @ R.T + t, cam.K))
    return np.asarray(cam.K, np.float64), out


def _gain_only(head):
    """The template's tracking model with every unit's geometric motion scaled by its detector gain
    alone (without model.detector_mix's columns)."""
    from magic_mirror_addon.track.model import detector_gain

    model = template_model(head, detector_response=False)
    gain = detector_gain(head)
    model.basis, model.unit_gain = model.basis * gain[None, None, :], gain
    return model


def _solve(model, K, frames, params=None):
    solver = Solver(model, K, params)
    return [solver.solve(u).w for u in frames]


def test_a_smile_crosses_its_threshold_and_a_still_face_stays_still():
    head = load_head()
    model = template_model(head)
    names = list(model.expression_names)
    assert {"mouthSmileLeft", "mouthSmileRight"} <= set(UNIT_TAU)
    smile = names.index("mouthSmileLeft")
    w = np.zeros(len(names))
    w[smile] = 0.6
    K, frames = _frames(model, w, list(np.linspace(-20.0, 20.0, 5)) + list(np.linspace(20.0, -20.0, 5)))
    tau = UNIT_TAU["mouthSmileLeft"]
    with_tau = np.array(_solve(model, K, frames))
    without = np.array(_solve(model, K, frames, Params(unit_tau={})))
    got = with_tau[-5:, smile]  # after the temporal term has settled
    # less than tau is lost, and a little more: the pose takes part of a shrunk unit
    assert np.all(got > 0.6 - 1.5 * tau - 0.03) and np.all(got < 0.6 + 0.05), got
    # measured: 0.31 at tau 0.2 (0.45-0.52 at 0.1), 0.18-0.29 under mu_spa alone
    assert got.mean() > without[-5:, smile].mean() + 0.04, (got, without[-5:, smile])
    others = [k for k in range(len(names)) if k != smile]  # no other unit takes the smile
    rest = with_tau[-5:, others]
    assert rest.max() < 0.1 and rest.mean() < 0.005, names[others[int(np.argmax(rest.max(0)))]]

    K, still = _frames(model, np.zeros(len(names)), np.linspace(-25.0, 25.0, 11))  # a head turn
    assert np.array(_solve(model, K, still)).max() < 0.02


def test_unit_tau_sets_how_much_evidence_a_unit_needs():
    """A unit alone on the landmarks: with a small tau it comes back nearly whole, and the larger its
    tau the less of it comes back (the pose takes part of a shrunk unit, so not exactly w - tau); the
    whole-face solve alone (the lip refit, MOUTH_TAU, off), each unit's geometric motion scaled by
    its gain (with the detector's funnel, model.detector_mix, part jaw opening, a jaw held by a tau
    of 0.1 is read as that funnel under mu_spa's cheaper threshold instead)."""
    head = load_head()
    model = _gain_only(head)
    names = list(model.expression_names)
    jaw = names.index("jawOpen")
    w = np.zeros(len(names))
    w[jaw] = 0.5
    K, frames = _frames(model, w, [0.0] * 6)
    got = [np.array(_solve(model, K, frames, Params(unit_tau={"jawOpen": tau}, mu_sm=0.0, mouth_tau={})))[-1, jaw]
           for tau in (0.02, 0.1, 0.25)]
    assert abs(got[0] - 0.5) < 0.05 and got[0] > got[1] > got[2] > 0.0, got


def test_the_lip_refit_reads_a_funnel_and_leaves_a_jaw_a_jaw():
    """solve.MOUTH_TAU: funnel and jawOpen refitted on the lip points alone. A funnel the whole-face
    solve reads at under its threshold (0.44 weight units) comes back at about its weight less its
    tau; a jaw opening alone stays mostly jaw; a still face stays still."""
    from magic_mirror_addon.track.solve import MOUTH_TAU

    head = load_head()
    model = template_model(head)
    names = list(model.expression_names)
    funnel, jaw = names.index("mouthFunnel"), names.index("jawOpen")
    assert set(MOUTH_TAU) == {"mouthFunnel", "jawOpen"}
    w = np.zeros(len(names))
    w[funnel] = 0.8
    K, frames = _frames(model, w, list(np.linspace(-20.0, 20.0, 5)) + list(np.linspace(20.0, -20.0, 5)))
    refit = np.array(_solve(model, K, frames))[-5:]
    whole = np.array(_solve(model, K, frames, Params(mouth_tau={})))[-5:]
    # measured: 0.50-0.54 with the refit (0.57-0.58 before the funnel's column was the detector's
    # motion, model.detector_mix), 0.17-0.35 without
    assert np.all(refit[:, funnel] > 0.8 - MOUTH_TAU["mouthFunnel"] - 0.15), refit[:, funnel]
    assert refit[:, funnel].mean() > whole[:, funnel].mean() + 0.15
    others = [k for k in range(len(names)) if k != funnel]
    assert refit[:, others].max() < 0.05, names[others[int(np.argmax(refit[:, others].max(0)))]]

    w = np.zeros(len(names))
    w[jaw] = 0.5
    K, frames = _frames(model, w, [0.0] * 6)
    got = np.array(_solve(model, K, frames))[-1]
    # measured: jawOpen 0.25 and funnel 0.19 (the lips of an open jaw look a little like a funnel, and
    # the detector's funnel, model.detector_mix, is part jaw opening; 0.32 / 0.13 before it)
    assert got[jaw] > 0.5 - 2 * MOUTH_TAU["jawOpen"] - 0.1 and got[jaw] > got[funnel], (got[jaw], got[funnel])

    K, still = _frames(model, np.zeros(len(names)), np.linspace(-25.0, 25.0, 11))
    assert np.array(_solve(model, K, still)).max() < 0.02


def test_mouth_left_and_right_need_evidence_but_still_come_through():
    """UNIT_TAU holds mouthLeft / mouthRight (never performed, they took still faces' misfit at 25-30
    degrees of yaw): one performed alone on the template's own landmarks still reads (measured
    0.20-0.28 for a 0.6 mouthRight at tau 0.2) and no other unit takes it whole."""
    head = load_head()
    model = template_model(head)
    names = list(model.expression_names)
    assert UNIT_TAU.get("mouthRight", 0) > 0 and UNIT_TAU.get("mouthLeft", 0) > 0
    k = names.index("mouthRight")
    w = np.zeros(len(names))
    w[k] = 0.6
    K, frames = _frames(model, w, list(np.linspace(-20.0, 20.0, 5)) + list(np.linspace(20.0, -20.0, 5)))
    got = np.array(_solve(model, K, frames))[-5:]
    assert np.all(got[:, k] > 0.6 - 2 * UNIT_TAU["mouthRight"] - 0.05), got[:, k]
    others = [j for j in range(len(names)) if j != k]
    assert got[:, others].max() < 0.1


def test_the_blinks_are_read_against_the_takes_own_open_lids():
    """solve.EYE_REST_*: a person whose open lids sit lower than the model's (here: the model's own
    landmarks with both blinks at 0.4 throughout) reads as half blinking without the take's rest;
    with it, once EYE_REST_MIN frames are seen, the open frames read near 0 and a full close on top
    of them still reads as a blink."""
    head = load_head()
    model = template_model(head)
    names = list(model.expression_names)
    blinks = [names.index("eyeBlinkLeft"), names.index("eyeBlinkRight")]
    yaws = list(np.linspace(-15.0, 15.0, 20)) + list(np.linspace(15.0, -15.0, 20))
    w = np.zeros(len(names))
    w[blinks] = 0.4
    K, frames = _frames(model, w, yaws)
    w[blinks] = 1.0
    _, closed = _frames(model, w, yaws[30:33])
    frames[30:33] = closed
    off = np.array(_solve(model, K, frames, Params(eye_rest_frames=0)))[:, blinks]
    on = np.array(_solve(model, K, frames))[:, blinks]
    rest = np.r_[20:30, 34:40]
    assert off[rest].min() > 0.25  # the lower lids alone read as a blink (0.4 less the threshold)
    assert on[rest].max() < 0.1
    assert on[30:33].min() > 0.4  # the close read from the rest: 1 - 0.4, less the threshold


def test_the_detectors_funnel_is_read_as_a_funnel_not_a_jaw_opening():
    """model.detector_mix: the detector moves a funnel's lip points mostly as a part pucker, part jaw
    opening (magic_mirror_dev/track_response.py), so with the funnel's column only its geometric
    motion scaled, a full funnel rendered by Blender and seen through the real landmark model came
    back as a jaw opening and a fraction of a funnel. With the column the detector's own motion, it
    comes back as a funnel; the neutral frames stay still."""
    from track_helpers import event_clip

    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.track import track_video
    from magic_mirror_addon.track.model import detector_mix

    head = load_head()
    names = list(head.expression_names)
    funnel, jaw = names.index("mouthFunnel"), names.index("jawOpen")
    mix = detector_mix(head)
    assert mix is not None and np.abs(mix[:, funnel] - np.eye(len(names))[funnel]).max() > 0.1
    events = [(slice(4, 8), ("mouthFunnel",)), (slice(11, 15), ("mouthFunnel",))]
    rendered, truth = event_clip(18, 30.0, 256, 2, events, yaw_deg=20.0)
    model = template_model(head)
    lms = [r.landmarks for r in track_video(rendered.video, model, K=truth["K"], landmarker=FaceLandmarker(threads=1))]
    assert len(lms) == 18 and all(np.isfinite(u).all() for u in lms)
    plain = _gain_only(head)  # the funnel as its geometric motion x its gain
    got = np.array(_solve(model, truth["K"], lms))
    before = np.array(_solve(plain, truth["K"], lms))
    event = np.r_[4:8, 11:15]  # the funnel at 0.6 / 1 / 1 / 0.6, twice
    f_now, j_now = got[event, funnel].mean(), got[event, jaw].mean()
    f_then, j_then = before[event, funnel].mean(), before[event, jaw].mean()
    # measured over the two events: funnel / jaw 0.47 / 0.16 with the detector's column (the lasso
    # takes one or the other on a frame: funnel 0.10-0.96), 0.26 / 0.34 with the geometric one
    assert f_now > 0.3 and f_now > f_then + 0.08 and f_now > j_now, (f_now, j_now, f_then, j_then)
    assert j_now < j_then - 0.05, (j_now, j_then)
    rest = [0, 1, 2, 9, 16, 17]
    assert got[rest][:, [funnel, jaw]].max() < 0.1
