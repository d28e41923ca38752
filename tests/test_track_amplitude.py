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
    whole-face solve alone (the lip refit, MOUTH_TAU, off)."""
    head = load_head()
    model = template_model(head)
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
    # measured: 0.57-0.58 with the refit, 0.17-0.35 without
    assert np.all(refit[:, funnel] > 0.8 - MOUTH_TAU["mouthFunnel"] - 0.1), refit[:, funnel]
    assert refit[:, funnel].mean() > whole[:, funnel].mean() + 0.15
    others = [k for k in range(len(names)) if k != funnel]
    assert refit[:, others].max() < 0.05, names[others[int(np.argmax(refit[:, others].max(0)))]]

    w = np.zeros(len(names))
    w[jaw] = 0.5
    K, frames = _frames(model, w, [0.0] * 6)
    got = np.array(_solve(model, K, frames))[-1]
    # measured: jawOpen 0.32 and funnel 0.13 (the lips of an open jaw look a little like a funnel)
    assert got[jaw] > 0.5 - 2 * MOUTH_TAU["jawOpen"] - 0.05 and got[jaw] > 2 * got[funnel], (got[jaw], got[funnel])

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
