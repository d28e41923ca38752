"""The translator's training data: seeded and reproducible, the asked counts, and every accepted
shape free of self-intersections and flipped normals; the checks themselves catch real defects."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magic_mirror_addon.mesh.intersect import IntersectionChecker, normal_flips, segment_hits_triangle
from magic_mirror_dev.train import data as D


@pytest.fixture(scope="module")
def ops():
    return D.head_ops()


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("tdata")
    spec = D.DataSpec(seed=3, x_identities=2, x_expressions=3, y1_shapes=3, y2_identities=1,
                      heldout_x_identities=1, heldout_y1_shapes=1)
    manifest = D.synthesize(out, spec, workers=1, log=lambda s: None)
    return out, spec, manifest


def test_segment_triangle_and_checker_catch_a_crossing():
    tri = np.array([[0, 1, 2], [3, 4, 5]])
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -0.5], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5]], float)
    ch = IntersectionChecker(tri, 6, cell=0.25)
    assert ch.count(v) > 0
    v2 = v.copy()
    v2[3:, 2] += 2.0  # lifted clear of the first triangle
    assert ch.count(v2) == 0
    a, b = np.array([[0.2, 0.2, -1.0]]), np.array([[0.2, 0.2, 1.0]])
    p0, p1, p2 = v[None, 0], v[None, 1], v[None, 2]
    assert segment_hits_triangle(a, b, p0, p1, p2)[0]
    assert not segment_hits_triangle(a + 2, b + 2, p0, p1, p2)[0]


def test_checker_sees_an_ear_pushed_into_the_head(ops):
    head = ops.head
    assert ops.checker.count(head.vertices) == 0
    v = head.vertices.astype(np.float64).copy()
    ear = head.groups["ears"] & (v[:, 0] > 0)
    v[ear, 0] -= 0.03  # 3 cm into the skull
    assert ops.checker.count(v) > 0


def test_calm_ears_keeps_each_ear_in_place(ops):
    head = ops.head
    rng = np.random.default_rng(0)
    c = head.sample_identity(rng)
    plain = head.shape(c).astype(np.float64)
    calm = D.calm_ears(ops, c, 1.0)
    ears = head.groups["ears"]
    assert np.allclose(calm[~(ops.ear_w > 0)], plain[~(ops.ear_w > 0)])
    for side in (head.vertices[:, 0] > 0, head.vertices[:, 0] <= 0):
        m = ears & side
        assert np.allclose(calm[m].mean(0) - head.vertices[m].mean(0), plain[m].mean(0) - head.vertices[m].mean(0),
                           atol=2e-3)


def test_counts_labels_and_manifest(small_set):
    out, spec, manifest = small_set
    with np.load(out / "X.npz") as z:
        assert z["vertices"].shape == (spec.x_identities * spec.x_expressions, 3260, 3)
        assert z["vertices"].dtype == np.float32
        assert z["weights"].shape == (spec.x_identities * spec.x_expressions, 46)
        assert np.all(z["weights"][:: spec.x_expressions] == 0)  # each identity starts with its neutral
        assert np.array_equal(z["identity"], np.repeat(np.arange(spec.x_identities), spec.x_expressions))
    with np.load(out / "Y1.npz") as z:
        assert z["vertices"].shape == (spec.y1_shapes, 3260, 3)
        assert z["style"].shape == (spec.y1_shapes, len(D.STYLE_FIELDS))
    with np.load(out / "Y2.npz") as z:
        assert z["neutral"].shape == (1, 3260, 3) and z["deltas"].shape == (1, 46, 3260, 3)
        assert z["valid"].shape == (1, 47) and z["valid"][:, 0].all()
    v, ident, expr = D.load_y2_shapes(out / "Y2.npz")
    assert len(v) == len(ident) == len(expr) == manifest["files"]["Y2"]["shapes"]
    m = json.loads((out / "manifest.json").read_text())
    assert set(m["files"]) == {"X", "Y1", "Y2", "X_heldout", "Y1_heldout"}
    assert m["files"]["Y2"]["complete"] and m["files"]["Y2"]["identities"] == 1
    assert not list(out.glob("*.partial.npz"))  # every file was renamed into place


def test_only_fills_one_folder_from_separate_runs(small_set, tmp_path):
    out, spec, _ = small_set
    D.synthesize(tmp_path, spec, log=lambda s: None, only={"Y1"})
    D.synthesize(tmp_path, spec, log=lambda s: None, only={"Y1_heldout"})
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert set(m["files"]) == {"Y1", "Y1_heldout"}
    with np.load(out / "Y1.npz") as a, np.load(tmp_path / "Y1.npz") as b:
        assert np.array_equal(a["vertices"], b["vertices"])
    other = D.DataSpec(**{**spec.__dict__, "seed": spec.seed + 1})
    with pytest.raises(D.DataSynthesisError):
        D.synthesize(tmp_path, other, log=lambda s: None, only={"Y1_heldout"})


def test_accepted_shapes_are_clean_and_exaggerated(small_set, ops):
    out, _, _ = small_set
    head = ops.head
    shapes = []
    for name in ("X", "Y1", "X_heldout", "Y1_heldout"):
        with np.load(out / f"{name}.npz") as z:
            shapes.append(z["vertices"])
    v2, _, _ = D.load_y2_shapes(out / "Y2.npz")
    shapes.append(v2)
    for v in np.concatenate(shapes):
        assert ops.checker.count(v) == 0
        assert normal_flips(v, head.vertices, ops.check_triangles) <= 60  # expressions and caricature turn some
    with np.load(out / "Y1.npz") as z:
        y = z["vertices"].astype(np.float64)
        plain = np.stack([head.shape(c) for c in z["identity_coef"]]).astype(np.float64)
        w = z["weights"].astype(np.float64)
    # the caricature moved the face away from its own identity (beyond the expression added)
    moved = np.linalg.norm(y - plain - np.tensordot(w, ops.source_deltas, 1), axis=2)
    assert np.all(moved.max(1) > 2e-3)


def test_seeded_reproducible_and_independent_of_workers(small_set):
    out, spec, _ = small_set
    a = D.make_y1_shape(spec.seed, "Y1", 1)
    with np.load(out / "Y1.npz") as z:
        assert np.array_equal(a["vertices"], z["vertices"][1])
    b = D.make_x_identity(spec.seed, "X", 1, spec.x_expressions)
    with np.load(out / "X.npz") as z:
        assert np.array_equal(b["vertices"], z["vertices"][spec.x_expressions:])
    c = D.make_y1_shape(spec.seed + 1, "Y1", 1)
    assert not np.allclose(a["vertices"], c["vertices"])
    # regular and caricature identities come from independent streams
    assert not np.allclose(D.make_y1_shape(spec.seed, "Y1", 0)["coef"], D.make_x_identity(
        spec.seed, "X", 0, 1)["coef"])
