"""Head template: the CC0 MakeHuman hm08 head with an identity space, 46 expressions (ARKit-named
Face Units) and the 468 MediaPipe landmarks embedded on its surface.

    from magic_mirror_addon.head import load_head
    head = load_head()
    v = head.shape(identity=head.sample_identity(rng), expression=weights46)
    lm3d = head.landmarks(v)                       # the fixed embedding
    lm3d = head.landmarks_for_view(v, cam.R, cam.t)  # where the detector puts them in that view (view_correction.py)
"""

from .model import HEAD_FILE, HeadModel, HeadModelError, load_head, read_head

__all__ = ["HEAD_FILE", "HeadModel", "HeadModelError", "load_head", "read_head"]
