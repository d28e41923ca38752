"""Enrollment: photos or a video of one person -> their head (neutral + 46 expressions), cameras,
SH lighting, photo and albedo textures (paper section "Blendshape Construction").

    from magic_mirror_addon.enroll import run_enrollment, load_enrollment
    e = run_enrollment([Path("left.jpg"), Path("front.jpg"), Path("right.jpg")], Path("subjects/me"))
"""

from .pipeline import Enrollment, EnrollmentCancelled, EnrollmentError, load_enrollment, run_enrollment

__all__ = ["Enrollment", "EnrollmentCancelled", "EnrollmentError", "load_enrollment", "run_enrollment"]
