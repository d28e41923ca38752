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
