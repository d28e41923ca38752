"""The rebuild reproduces the committed models/head/head.npz: the deterministic parts (geometry, UVs,
mirror, groups, identity, expressions) from the anny wheel, and the landmark embedding (a sample of
landmarks) and its view correction from the rebuild's fit renders (rendered once into the render
cache on a clean checkout)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from magic_mirror_addon.head import embedding as emb
from magic_mirror_addon.head import read_head
from magic_mirror_dev.head_build.anny_source import AnnyDataError, AnnyWheel, wheel_path
from magic_mirror_dev.head_build.build import HALF_KEYS, build_template
from magic_mirror_addon.head.model import HEAD_FILE
from magic_mirror_dev.head_build.renders import render_specs, rim_loops

ROOT = Path(__file__).resolve().parent.parent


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
    """The rebuild's fit renders (from the render cache) with the detector's landmarks, and their weights."""
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import rebuild_head
    finally:
        sys.path.remove(str(ROOT / "tools"))
    head = read_head()
    specs = rebuild_head.fit_specs()
    # On a clean checkout this renders the rebuild's fit views (Cycles, fixed seed and threads: the
    # same pixels as the committed build's) into models/cache/head_renders; later runs reuse them.
    rendered = render_specs(head, specs, log=lambda *a: None)
    from magic_mirror_dev.head_build.renders import detect

    obs, weights = [], []
    for r in detect(rendered):
        assert r.landmarks is not None, r.spec.label
        obs.append(r.observation())
        weights.append(rebuild_head.view_weight(r.spec))
    return head, obs, np.array(weights)


def test_rebuild_reproduces_the_embedding_from_cached_renders(fit_observations):
    head, obs, weights = fit_observations
    which = np.random.default_rng(0).choice(468, 12, replace=False)
    rims = emb.rim_edges(head.triangles, rim_loops(head))
    tri, bary = emb.solve_embedding(obs, head.triangles, rims, weights, which=which)
    old = head.landmarks()[which]
    new = emb.embedded_landmarks(head.vertices, head.triangles, tri, bary)
    assert np.abs(old - new).max() < 1e-4  # same points (to 0.1 mm)


def test_rebuild_reproduces_the_view_correction_from_cached_renders(fit_observations):
    from magic_mirror_addon.head.view_correction import fit_view_correction, shrunk

    head, obs, weights = fit_observations
    C, B = fit_view_correction(obs, head.triangles, head.landmark_triangles, head.landmark_barycentrics, weights,
                               head.vertices)
    assert head.landmark_view_correction is not None and head.landmark_shape_shrink is not None
    # Fresh Cycles renders differ from the committed build's by at most 1/255 in a few pixels (a few
    # in 10^5), which moves the refitted correction by up to ~0.06 mm: the same fit, to 0.1 mm
    assert np.abs(C - head.landmark_view_correction).max() < 1e-4  # metres
    # the shrink is a fraction of each landmark's deviation from the mean face: compare what it does,
    # on the fitted shapes, in metres
    mean = head.landmarks()
    worst = max(np.abs(shrunk(head.landmarks(o.vertices), mean, B)
                       - shrunk(head.landmarks(o.vertices), mean, head.landmark_shape_shrink)).max() for o in obs)
    assert worst < 1e-4, worst

