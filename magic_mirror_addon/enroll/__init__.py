"""Enrollment: photos or a video of one person -> their head (neutral + 46 expressions), cameras,
SH lighting, photo and albedo textures (paper section "Blendshape Construction").

    from magic_mirror_addon.enroll import run_enrollment, load_enrollment
    e = run_enrollment([Path("left.jpg"), Path("front.jpg"), Path("right.jpg")], Path("subjects/me"))

Modules: views (inputs, bad input, video view choice), fit (coarse fit, eq:rendering), refine
(eq:correspondence, eq:bundle, Laplacian deformation), blendshapes (deformation transfer),
pipeline (run_enrollment / load_enrollment), report, cli. The public names are imported lazily so
that the command line starts without loading scipy / OpenCV.
"""

from __future__ import annotations

__all__ = ["Enrollment", "EnrollmentCancelled", "EnrollmentError", "load_enrollment", "run_enrollment"]


def __getattr__(name: str):
    if name in __all__:
        from . import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
