"""The engine's numeric work runs with bounded BLAS/OpenMP/OpenCV thread pools (threads.py), and
the limits are restored afterwards. Only thread counts are checked here; the speed on a busy
machine is measured by ``bench enroll --only busy``."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from magic_mirror_addon import threads


def _blas_threads() -> set[int]:
    return {n for name, n in threads.current_limits().items() if "blas" in name.lower()}


def test_bounded_threads_limits_and_restores():
    import scipy.linalg  # noqa: F401  (its BLAS loaded before the "before" snapshot)

    before = threads.current_limits()
    cv_before = cv2.getNumThreads()
    with threads.bounded_threads(1):
        assert _blas_threads() == {1}
        assert cv2.getNumThreads() == 1
        with threads.bounded_threads(1):  # nesting is harmless
            assert _blas_threads() == {1}
        assert _blas_threads() == {1}
    assert threads.current_limits() == before
    assert cv2.getNumThreads() == cv_before


def test_environment_override(monkeypatch):
    monkeypatch.setenv("MM_THREADS", "2")
    assert threads.engine_threads() == 2
    monkeypatch.setenv("MM_THREADS", "zero")
    assert threads.engine_threads() == threads.DEFAULT_THREADS


def test_enrollment_runs_inside_the_bound(tmp_path, landmarker):
    from magic_mirror_addon.enroll import EnrollmentError, run_enrollment
    from magic_mirror_addon.face.draw import write_png

    blank = tmp_path / "blank.png"
    write_png(blank, np.full((64, 64, 3), 128, np.uint8))
    seen = []
    with pytest.raises(EnrollmentError, match="no usable face"):
        run_enrollment([blank], tmp_path / "out", landmarker=landmarker,
                       on_progress=lambda f, m: seen.append((_blas_threads(), cv2.getNumThreads())))
    assert seen and all(b == {1} and c == 1 for b, c in seen)
    assert not (tmp_path / "out").exists()


def test_the_stages_solvers_are_bounded():
    from magic_mirror_addon.enroll import blendshapes, fit, pipeline, refine
    from magic_mirror_addon.mesh.laplacian import LaplacianDeformer
    from magic_mirror_addon.texture import photo

    for fn in (fit.fit_coarse, fit.estimate_albedo_sh, refine.refine, blendshapes.transfer_expressions,
               pipeline.run_enrollment, pipeline.identity_check, LaplacianDeformer.__init__, LaplacianDeformer.solve,
               photo.bake_photo_texture, photo.project_views_to_uv):
        assert getattr(fn, "__wrapped__", None) is not None, fn.__qualname__


def test_a_bounded_generator_is_bounded_while_it_computes_each_item():
    import scipy.linalg  # noqa: F401

    @threads.bounded
    def items(n):
        for _ in range(n):
            yield _blas_threads(), cv2.getNumThreads()
        return "done"

    outside = threads.current_limits()
    got = []
    for item in items(3):
        got.append(item)
        assert threads.current_limits() == outside  # the caller runs unbounded between items
    assert got == [({1}, 1)] * 3


def test_tracking_is_bounded():
    """Tracking bounds BLAS around each frame's solve (bounded_blas) but leaves OpenCV's pool alone,
    which the landmark model of every frame uses (and rebuilding it per frame costs)."""
    import inspect

    import cv2

    from magic_mirror_addon.track import pipeline

    assert pipeline.estimate_intrinsics.__wrapped__
    assert "bounded_blas(1)" in inspect.getsource(pipeline.track_frames)
    before = cv2.getNumThreads()
    with threads.bounded_blas(1):
        assert _blas_threads() == {1}
        assert cv2.getNumThreads() == before
