"""The shared kernels every stage calls: the rig (neutral + w . deltas, mesh/rig.py) and the pinhole
projection of the landmark terms with its Jacobian (camera.py), on the real head model."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.camera import orbit_camera, pixels, projection_jacobian
from magic_mirror_addon.mesh.rig import evaluate_rig


@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head

    return load_head()


def test_rig_is_the_neutral_plus_the_weighted_deltas(head):
    rng = np.random.default_rng(0)
    w = rng.random((3, len(head.expression_names))).astype(np.float32)
    batch = evaluate_rig(head.vertices, head.expression_deltas, w)
    assert batch.shape == (3, *head.vertices.shape) and batch.dtype == np.float32
    for k in range(3):
        direct = head.vertices + np.einsum("e,evc->vc", w[k], head.expression_deltas)
        np.testing.assert_allclose(batch[k], direct, atol=1e-5)
        np.testing.assert_array_equal(evaluate_rig(head.vertices, head.expression_deltas, w[k]), batch[k])
    np.testing.assert_array_equal(evaluate_rig(head.vertices, head.expression_deltas, np.zeros(46)), head.vertices)
    # float64 inputs stay float64; the head model's own shape() is this kernel
    assert evaluate_rig(head.vertices.astype(np.float64), head.expression_deltas, w[0]).dtype == np.float64
    np.testing.assert_allclose(head.shape(expression=w[0]), batch[0], atol=1e-6)


def test_projection_matches_the_camera_and_its_jacobian_the_finite_differences(head):
    cam = orbit_camera(20.0, -10.0, 0.6, head.vertices.mean(0), 900.0, 640, 480)
    X = cam.to_camera(head.landmarks().astype(np.float64))
    np.testing.assert_allclose(pixels(X, cam.K), cam.project(head.landmarks().astype(np.float64)), atol=1e-9)
    J = projection_jacobian(X, cam.K)
    eps = 1e-7
    for a in range(3):
        d = np.zeros(3)
        d[a] = eps
        numeric = (pixels(X + d, cam.K) - pixels(X - d, cam.K)) / (2 * eps)
        np.testing.assert_allclose(J[:, :, a], numeric, rtol=1e-5, atol=1e-3)
