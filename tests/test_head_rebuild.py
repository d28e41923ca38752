"""The rebuild reproduces the committed models/head/head.npz, compared by what it does.

- The deterministic parts (geometry, UVs, mirror, groups, identity, expressions) from the anny
  wheel, to float precision.
- The landmark embedding (a sample of landmarks) and the view correction + shrink, re-solved from
  the detector's landmarks on the rebuild's 63 fit renders (``tests/fixtures/head/fit_landmarks.npz``,
  written by ``tools/rebuild_head.py --write-fit-landmarks``), compared by their effect: the
  corrected landmarks of the re-solved model against the committed model's, projected into every
  fit view, in NME points. The coefficients of the quadratic correction are ill-conditioned (fresh
  Cycles renders on another CPU moved one by 0.38 mm while its effect stayed under 0.01 NME points),
  so they are not compared. The same check rejects deliberately corrupted models.
- Three fresh renders (one neutral, one expression, one sampled identity: each shape path of the
  rebuild's renders) give the fixture's landmarks again: the committed model's NME on them stays
  within a measured margin of its NME on the fixture.

Measured (2-core x86-64, bpy 5.0.1): re-solving the correction from this machine's renders moves
the corrected landmarks by 0.0045 NME points on average over the 63 views (0.010 in the worst
view); corruptions move them by 0.21 (correction x 1.2) to 2.3 (barycentrics rotated) NME points on
average. A different Cycles noise seed (a far larger change of the pixels than another CPU makes)
changes the committed model's NME on the three fresh renders by at most 0.24 NME points.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from magic_mirror_addon.head import embedding as emb
from magic_mirror_addon.head import read_head
from magic_mirror_addon.head import view_correction as vc
from magic_mirror_addon.head.model import HEAD_FILE
from magic_mirror_dev.head_build.anny_source import AnnyDataError, AnnyWheel, wheel_path
from magic_mirror_dev.head_build.build import HALF_KEYS, build_template
from magic_mirror_dev.head_build import renders as rd

ROOT = Path(__file__).resolve().parent.parent
FIT_LANDMARKS = ROOT / "tests" / "fixtures" / "head" / "fit_landmarks.npz"

# Effect of a re-solved landmark correction vs the committed one, NME points over the fit views:
# 10x the measured cross-render difference, half the smallest corruption tried.
EFFECT_MEAN_MAX, EFFECT_WORST_MAX = 0.05, 0.10
# The committed model's NME on a fresh render vs on the fixture's landmarks of the same view:
# twice the largest change a different Cycles noise seed makes.
FRESH_RENDER_NME_MAX = 0.5
FRESH_VIEWS = ("yaw+0 pitch+0", "yaw+15 pitch+0 jawOpen@1", "yaw-10 pitch+0 id103x1")


def _rebuild_tool():
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import rebuild_head
    finally:
        sys.path.remove(str(ROOT / "tools"))
    return rebuild_head


@pytest.fixture(scope="module")
def committed():
    with np.load(HEAD_FILE) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def rebuilt(committed):
    try:
        wheel = AnnyWheel(wheel_path())  # pip download --no-deps into models/cache/anny/ if absent
    except AnnyDataError as exc:
        pytest.skip(f"anny wheel unavailable: {exc}")
    return build_template(wheel, embedding=(committed["landmark_triangles"], committed["landmark_barycentrics"]))


def test_rebuild_reproduces_the_committed_template(committed, rebuilt):
    for key, new in rebuilt.items():
        old = committed[key]
        if new.dtype.kind in "iub" or new.dtype.kind in "US":
            assert np.array_equal(old, new), key
        elif key in HALF_KEYS:
            new16 = new.astype(np.float16).astype(np.float32)
            scale = float(np.abs(old).max())
            assert np.allclose(old.astype(np.float32), new16, atol=2e-3 * scale), key
        else:
            assert np.allclose(old, new, atol=1e-6, rtol=1e-5), key
    missing = set(committed) - set(rebuilt) - {"landmark_triangles", "landmark_barycentrics", "landmark_weights",
                                               "landmark_view_correction", "landmark_shape_shrink"}
    assert not missing


@pytest.fixture(scope="module")
def fit_observations():
    """The fit views of the committed head (cameras and shapes from the rebuild's specs) with the
    detector's landmarks from the fixture, and their weights."""
    rebuild_head = _rebuild_tool()
    head = read_head()
    specs = rebuild_head.fit_specs()
    fx = np.load(FIT_LANDMARKS)
    assert list(fx["labels"]) == [s.label for s in specs], "fixture out of date: tools/rebuild_head.py --write-fit-landmarks"
    obs = [emb.Observation(rd.camera_for(s), rd.shape_for(head, s), fx["landmarks"][i].astype(np.float64), s.label)
           for i, s in enumerate(specs)]
    return head, obs, fx["weights"].astype(np.float64)


def corrected_landmarks(head, model, o) -> np.ndarray:
    """(468, 2) pixels: the model's view-corrected landmarks of observation o's shape in its camera.
    ``model`` = (triangles, barycentrics, view correction C, shrink B)."""
    tri, bary, C, B = model
    lm = emb.embedded_landmarks(o.vertices, head.triangles, tri, bary)
    mean = emb.embedded_landmarks(head.vertices, head.triangles, tri, bary)
    X = vc.shrunk(lm, mean, B) + vc.view_offsets(C, vc.view_direction(o.camera.R, o.camera.t))
    return o.camera.project(X)


def effect(head, model, obs) -> np.ndarray:
    """Per view: mean distance between ``model``'s and the committed model's corrected landmarks,
    in NME points (percent of the detected eye-corner distance)."""
    ref = (head.landmark_triangles, head.landmark_barycentrics, head.landmark_view_correction,
           head.landmark_shape_shrink)
    return np.array([100 * np.linalg.norm(corrected_landmarks(head, model, o) - corrected_landmarks(head, ref, o),
                                          axis=1).mean() / o.scale for o in obs])


def _reproduces(d: np.ndarray) -> bool:
    return d.mean() < EFFECT_MEAN_MAX and d.max() < EFFECT_WORST_MAX


def test_rebuild_reproduces_the_embedding(fit_observations):
    head, obs, weights = fit_observations
    which = np.random.default_rng(0).choice(468, 12, replace=False)
    rims = emb.rim_edges(head.triangles, rd.rim_loops(head))
    tri, bary = emb.solve_embedding(obs, head.triangles, rims, weights, which=which)
    old = head.landmarks()[which]
    new = emb.embedded_landmarks(head.vertices, head.triangles, tri, bary)
    assert np.abs(old - new).max() < 1e-4  # the same surface points, to 0.1 mm


def test_rebuild_reproduces_the_landmark_correction_by_effect(fit_observations):
    head, obs, weights = fit_observations
    C, B = vc.fit_view_correction(obs, head.triangles, head.landmark_triangles, head.landmark_barycentrics, weights,
                                  head.vertices)
    d = effect(head, (head.landmark_triangles, head.landmark_barycentrics, C, B), obs)
    assert _reproduces(d), (d.mean(), d.max())
    # and the committed model still fits the fixture's detections as well as the build reported
    nme = np.mean([100 * emb.nme(corrected_landmarks(head, (head.landmark_triangles, head.landmark_barycentrics,
                                                            head.landmark_view_correction, head.landmark_shape_shrink),
                                                      o), o.landmarks).mean() for o in obs])
    assert nme < 1.45, nme  # build_report.json: 1.363 % over the fit views


@pytest.mark.parametrize("corruption", ["barycentrics rotated", "correction x 1.2", "no shrink",
                                        "0.5 mm noise on the correction"])
def test_a_corrupted_model_fails_the_check(fit_observations, corruption):
    head, obs, _ = fit_observations
    tri, bary = head.landmark_triangles, head.landmark_barycentrics
    C, B = head.landmark_view_correction, head.landmark_shape_shrink
    if corruption == "barycentrics rotated":
        bary = bary[:, [1, 2, 0]]
    elif corruption == "correction x 1.2":
        C = C * 1.2
    elif corruption == "no shrink":
        B = np.zeros_like(B)
    else:
        C = C + np.random.default_rng(0).normal(0.0, 5e-4, C.shape).astype(np.float32)
    assert not _reproduces(effect(head, (tri, bary, C, B), obs))


def test_fresh_renders_give_the_fixture_landmarks(fit_observations, tmp_path, landmarker):
    """Renders three fit views afresh (never from the render cache) and detects their landmarks."""
    head, obs, _ = fit_observations
    rebuild_head = _rebuild_tool()
    specs = [s for s in rebuild_head.fit_specs() if s.label in FRESH_VIEWS]
    assert len(specs) == len(FRESH_VIEWS)
    fresh = rd.detect(rd.render_specs(head, specs, cache_dir=tmp_path, log=lambda *a: None), landmarker)
    by_label = {o.label: o for o in obs}
    model = (head.landmark_triangles, head.landmark_barycentrics, head.landmark_view_correction,
             head.landmark_shape_shrink)
    for r in fresh:
        assert r.landmarks is not None, r.spec.label
        o = by_label[r.spec.label]
        predicted = corrected_landmarks(head, model, o)
        on_fresh = 100 * emb.nme(predicted, r.landmarks[:, :2]).mean()
        on_fixture = 100 * emb.nme(predicted, o.landmarks).mean()
        assert abs(on_fresh - on_fixture) < FRESH_RENDER_NME_MAX, (r.spec.label, on_fresh, on_fixture)
