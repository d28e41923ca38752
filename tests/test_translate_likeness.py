"""The caricature is of the person (issue 16): the likeness measures, the paired fit, and the bundled
translator on held-out identities it never saw (X_heldout's stream of the data synthesis)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from magic_mirror_addon.head import load_head
from magic_mirror_addon.translate import load_translator, metrics
from magic_mirror_dev.train.data import head_ops, make_x_identity

ROOT = Path(__file__).resolve().parents[1]
N_PEOPLE = 8


@pytest.fixture(scope="module")
def head():
    return load_head()


@pytest.fixture(scope="module")
def ops():
    return head_ops()


@pytest.fixture(scope="module")
def neutrals():
    """Neutrals of held-out regular identities (the bench's likeness set, first few)."""
    return np.stack([make_x_identity(0, "X_heldout", i, 1)["vertices"][0] for i in range(N_PEOPLE)])


def _like(head, ops, V, C):
    return metrics.likeness(V, C, ops.mean, head.groups["face"], head.groups["scalp"])


def test_likeness_of_the_floors(head, ops, neutrals):
    V = neutrals
    same = _like(head, ops, V, V.copy())
    assert same["likeness_top1"] == 1.0 and abs(same["exaggeration_gain"] - 1) < 1e-9 and same["specific_cos"] == 0
    w = ops.face_w[None, :, None]
    edfm = _like(head, ops, V, V + w * (V - ops.mean))
    assert 1.8 < edfm["exaggeration_gain"] < 2.05 and edfm["specific_cos"] > 0.8 and edfm["likeness_top1"] == 1.0
    # toward the mean plus one change for all: the likeness the old translator lost
    shared = np.random.default_rng(0).normal(0, 0.004, V.shape[1:])[None] * w
    pulled = _like(head, ops, V, ops.mean + 0.2 * (V - ops.mean) + shared)
    assert pulled["exaggeration_gain"] < 0.5 and pulled["specific_cos"] < 0
    # a rigid motion of the whole head changes nothing (the fit on the skull)
    a = np.radians(5)
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    moved = _like(head, ops, V, (V + w * (V - ops.mean)) @ r.T + 0.01)
    assert abs(moved["exaggeration_gain"] - edfm["exaggeration_gain"]) < 0.02


def test_paired_fit_recovers_a_known_exaggeration(head, ops, neutrals):
    from magic_mirror_dev.train.paired import fit_maps, identity_encoder

    rng = np.random.default_rng(1)
    X = np.stack([head.shape(head.sample_identity(rng)) for _ in range(60)]).astype(np.float64)
    w = ops.face_w[None, :, None]
    Y = np.stack([X + 0.5 * w * (X - ops.mean), X + 1.0 * w * (X - ops.mean)], 1)  # levels: k = 1.5, 2
    enc = identity_encoder(head)
    maps = fit_maps(X, Y, enc, ops.mean.reshape(-1), ridge=1e-6, smooth_t=0.0)
    z = (neutrals.reshape(len(neutrals), -1) - ops.mean.reshape(-1)) @ enc.T
    pred = neutrals + (z @ maps[1][:-1] + maps[1][-1]).reshape(neutrals.shape)
    assert 1.8 < _like(head, ops, neutrals, pred)["exaggeration_gain"] < 2.1


def test_bundled_translator_exaggerates_the_person_and_stays_clean(head, ops, neutrals):
    from magic_mirror_dev.bench._likeness import clean

    tr = load_translator()
    f1 = _like(head, ops, neutrals, tr.translate(neutrals, 1.0))
    assert f1["exaggeration_gain"] > 1.2 and f1["specific_cos"] > 0.6 and f1["likeness_top1"] == 1.0
    C2 = tr.translate(neutrals, 2.0)
    f2 = _like(head, ops, neutrals, C2)
    assert f2["exaggeration_gain"] > f1["exaggeration_gain"] + 0.2 and f2["likeness_top1"] == 1.0
    assert sum(clean(ops, v, c) for v, c in zip(neutrals, C2)) >= N_PEOPLE - 1
    d = metrics.region_displacement_mm(neutrals, tr.translate(neutrals, 1.0),
                                       {k: head.groups[k] for k in ("face", "scalp", "neck")})
    assert d["scalp"] < d["face"] and d["neck"] < d["face"]


def test_limiter_cleans_the_worst_bench_faces(head, ops):
    """Held-out identities 47 and 89 of the bench set fold at strength 2 without the fold-aware limiter
    (nostril into upper lip; 6 flipped triangles); with it they are clean, and the limiter is what did it."""
    from magic_mirror_dev.bench._likeness import clean

    tr = load_translator()
    V = np.stack([make_x_identity(0, "X_heldout", i, 1)["vertices"][0] for i in (47, 89)])
    raw = V + tr.displacement(tr.encode_regular(V), 2.0)
    assert not any(clean(ops, v, c) for v, c in zip(V, raw))
    C = tr.translate(V, 2.0)
    assert all(clean(ops, v, c) for v, c in zip(V, C))
    assert np.abs(C - raw).max() > 1e-4
    # faces that already cut through themselves at the nostril (synthetic subjects 5 and 2) stay clean too
    from magic_mirror_dev.subjects import subject_shape

    for seed, s in ((5, 1.0), (2, 2.0)):
        v = subject_shape(head, seed)[1].astype(np.float32)
        assert clean(ops, v, tr.translate(v, s))


def test_crossing_guard_cleans_a_thin_nostril(head, ops):
    """Held-out identity 118 of the bench set: its nostril wing lies within a millimetre of its own inner
    side, and the level maps slide it through at every strength although no watched vertex pair's gap
    closes (``limit_gaps`` leaves it). The crossing guard finds the crossing and halves the displacement
    around it until it is gone: clean, with the rest of the head as it was."""
    from magic_mirror_addon.translate.paired import limit_gaps
    from magic_mirror_dev.bench._likeness import clean

    tr = load_translator()
    v = make_x_identity(0, "X_heldout", 118, 1)["vertices"][0][None].astype(np.float32)
    tr.translate(v, 1.0)  # builds the watched pairs
    pairs, smoother, _ = tr._limiter
    nose_far = np.asarray(head.groups["ears"], bool) | np.asarray(head.groups["scalp"], bool)
    for s in (0.5, 1.0, 2.0):
        gaps = v + limit_gaps(v, tr.displacement(tr.encode_regular(v), s), pairs, smoother=smoother)
        assert not clean(ops, v[0], gaps[0])
        C = tr.translate(v, s)
        assert clean(ops, v[0], C[0])
        moved = np.linalg.norm(C[0] - gaps[0], axis=1)
        assert 1e-4 < moved.max() < 0.006 and moved[nose_far].max() < 1e-6


def test_crossing_guard_leaves_typical_faces_alone(head, ops, neutrals):
    """On faces whose nose does not cross, the guard changes nothing (the same output as the gap limiter)."""
    from magic_mirror_addon.translate.paired import limit_gaps

    tr = load_translator()
    tr.translate(neutrals[:1], 1.0)
    pairs, smoother, _ = tr._limiter
    V = neutrals.astype(np.float32)
    gaps = V + limit_gaps(V, tr.displacement(tr.encode_regular(V), 1.0), pairs, smoother=smoother)
    assert np.array_equal(tr.translate(V, 1.0), gaps.astype(np.float32))


def test_likeness_rows_for_real_people(head, monkeypatch, tmp_path):
    """``bench translate`` reports the likeness of enrolled real people on their own (``*_real``), beside
    the floors. Tests never read the development media: two synthetic subjects stand in for them here."""
    from magic_mirror_dev.bench import _likeness
    from magic_mirror_dev.subjects import subject_shape

    monkeypatch.setattr(_likeness, "CACHE", tmp_path)  # no cached enrollments; held-out neutrals made here
    monkeypatch.setattr(_likeness, "SUBJECT_SEEDS", (1, 2))
    monkeypatch.setattr(_likeness, "STRENGTHS", (1.0,))
    tr = load_translator()
    ops = head_ops()
    fns = {"": lambda V, s: tr.translate(V, s), "_identity": lambda V, s: V.copy(),
           "_edfm": lambda V, s: V + s * ops.face_w[None, :, None] * (V - ops.mean[None])}
    real = {f"r{k}": subject_shape(head, k)[1].astype(np.float32) for k in (3, 4)}
    rows, info = _likeness.run_likeness(head, fns, 4, 4, log=lambda *a: None, real=real)
    got = {r.key: r for r in rows}
    assert info["real"] == ["r3", "r4"] and info["people"] == ["subject1", "subject2"]
    assert got["exaggeration_gain_real_identity_s1"].value == 1.0 and got["clean_pct_real_identity_s1"].value == 100
    assert got["exaggeration_gain_real_s1"].value > 1.2 and got["likeness_top1_real_s1"].value == 1.0
    assert got["clean_pct_real_s1"].value == 100 and "2 real people" in got["clean_pct_real_s1"].reference
    assert "edfm" in got["exaggeration_gain_real_s1"].reference


def test_region_strengths_work_as_the_strength_does(head, ops, neutrals):
    """The Bake panel's region sliders: the nose (or the chin and jaw) at 0.5 -> 2 with the rest at 1.
    Inside the region the head is the caricature of that level, as the global strength makes it (the
    same trained levels, not an extrapolation), so the nose's exaggeration of the person (its gain
    <C - M, V - M> / |V - M|^2) grows with its slider; the forehead stays at level 1; every head is clean."""
    from magic_mirror_addon.translate.regions import region_masks, strength_map
    from magic_mirror_dev.bench._likeness import clean

    tr = load_translator()
    V = neutrals[:4].astype(np.float64)
    masks = region_masks(head)
    at1 = tr.translate(V, 1.0)
    for region in ("nose", "chin_jaw"):
        m = masks[region]
        dv = (V - ops.mean)[:, m].reshape(len(V), -1)
        gains = []
        for s in (0.5, 1.0, 1.5, 2.0):
            C = tr.translate(V, 1.0, {region: s}).astype(np.float64)
            field = strength_map(head, 1.0, {region: s})
            core = np.abs(field - s) < 1e-6
            assert core[m].all()  # every vertex of the region gets its slider's strength
            assert np.abs(C - tr.translate(V, s))[:, core].mean() < 5e-5, (region, s)  # metres
            assert np.abs(C - at1)[:, masks["forehead"] & (np.abs(field - 1) < 1e-2)].max() < 1e-3
            dc = (C - ops.mean)[:, m].reshape(len(V), -1)
            gains.append(float(((dc * dv).sum(1) / (dv * dv).sum(1)).mean()))
            assert all(clean(ops, v, c) for v, c in zip(V, C)), (region, s)
        if region == "nose":
            assert np.all(np.diff(gains) > 0.05) and gains[0] > 1.0, gains


def test_clean_check_catches_a_fold(head, ops, neutrals):
    from magic_mirror_dev.bench._likeness import clean

    v = neutrals[0]
    bad = v.copy()
    nose = np.flatnonzero(head.groups["nose"])
    bad[nose[::2]] += np.random.default_rng(2).normal(0, 0.01, (len(nose[::2]), 3)).astype(np.float32)  # crumpled
    assert clean(ops, v, v) and not clean(ops, v, bad)


def test_paired_training_refuses_the_vae_options(tmp_path):
    r = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "train-translator", "--caricatures", str(tmp_path),
                        "--out", str(tmp_path / "run")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "error:" in r.stderr and "--method vae-cyclegan" in r.stderr
