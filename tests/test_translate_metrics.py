"""The translator's measures (translate/metrics.py) and the 3D-Baseline of ``bench translate`` behave
as their definitions say, on head-model shapes."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.head import load_head
from magic_mirror_addon.translate import metrics


@pytest.fixture(scope="module")
def head():
    return load_head()


@pytest.fixture(scope="module")
def people(head):
    """4 identities x 6 expressions (each expression one of the 46 at 0.7)."""
    rng = np.random.default_rng(0)
    v, pid = [], []
    for p in range(4):
        c = head.sample_identity(rng)
        for e in (0, 5, 19, 24, 29, 43):
            w = np.zeros(46, np.float32)
            w[e] = 0.7
            v.append(head.shape(c, w))
            pid.append(p)
    return np.asarray(v, np.float32), np.asarray(pid)


def test_theta_error_zero_for_identity_and_grows_with_expression(head, people):
    v, _ = people
    assert metrics.theta_error(v, v, head) == pytest.approx(0.0, abs=1e-6)
    w = np.zeros(46, np.float32)
    w[head.expression_names.index("jawOpen")] = 1.0
    opened = v + np.tensordot(w, head.expression_deltas, 1)
    assert metrics.theta_error(v, opened, head) > 1.0


def test_identity_code_ignores_expression_and_ratio_orders_consistency(head, people):
    v, pid = people
    codes = metrics.identity_code(v, head)
    # the expression is explained away: one person's codes agree to far below the spread between people
    assert metrics.identity_ratio(codes, pid) < 0.05
    noisy = codes + np.random.default_rng(1).normal(0, codes.std(), codes.shape)
    assert metrics.identity_ratio(noisy, pid) > 5 * metrics.identity_ratio(codes, pid)
    same = np.repeat(codes[pid == 0][:1], len(codes), 0)
    with pytest.raises(ValueError):
        metrics.identity_ratio(same[:3], pid[:3] * 0)


def test_frechet_distance_zero_for_one_set_and_grows_with_a_shift():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(400, 5))
    assert metrics.frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)
    assert metrics.frechet_distance(a, a + 3.0) == pytest.approx(45.0, rel=1e-6)  # |mu|^2 = 5 * 9


def test_domain_distance_in_mm_squared(head, people):
    v, _ = people
    space = metrics.fit_feature_space(v, dim=8)
    shifted = v + np.array([0.002, 0.0, 0.0], np.float32)  # 2 mm everywhere
    d = metrics.domain_distance(space, v, shifted)
    assert 0.0 < d <= 4.0 + 1e-6  # at most (2 mm)^2: the in-span part of the shift


def test_jitter(head):
    t = np.arange(10, dtype=np.float32)[:, None, None]
    lin = head.vertices[None] + t * np.array([0.001, 0, 0], np.float32)
    assert metrics.jitter(lin) == pytest.approx(0.0, abs=1e-4)
    zig = lin.copy()
    zig[1::2, :, 0] += 0.001  # +-1 mm alternating: second difference 2 mm
    assert metrics.jitter(zig) == pytest.approx(2.0, rel=1e-3)


def test_3d_baseline_moves_landmarks_toward_caricature_and_keeps_the_back(head, people):
    from magic_mirror_dev.bench.translate import LandmarkBaseline
    from magic_mirror_dev.train.data import head_ops, lowpass_edfm

    v, _ = people
    ops = head_ops()
    y = np.stack([lowpass_edfm(ops, x.astype(np.float64), 2.2) for x in v]).astype(np.float32)
    base = LandmarkBaseline(head, v, y, dim=8)
    out = base.translate(v[:3])
    assert out.shape == (3, head.n_vertices, 3)
    back = (ops.face_w == 0) & ~np.isin(np.arange(head.n_vertices), base.hv)  # held, not a landmark handle
    assert np.abs(out[:, back] - v[:3, back]).max() < 1e-3
    lm = lambda a: np.stack([base.m @ x for x in a.astype(np.float64)])  # noqa: E731
    # the translated landmarks are closer to the exaggerated ones than the input's
    assert np.linalg.norm(lm(out) - lm(y[:3])) < np.linalg.norm(lm(v[:3]) - lm(y[:3]))


def test_pca_basis_matches_the_svd():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 300)) @ np.diag(np.linspace(3, 0.1, 300))
    x -= x.mean(0)
    b = metrics.pca_basis(x, 5)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    assert np.allclose(np.abs(b @ vt[:5].T), np.eye(5), atol=1e-6)
