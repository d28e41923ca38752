"""mouthPucker from the image of the lips (track/mouth.py): the landmarks do not show a pucker, the
lips' skin does. A pucker rendered by Blender on the template head (its texture the reference),
seen through the real landmark model and tracked with the reader switched on, reads as a pucker;
with it off, it does not; the frames around it stay still."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.head import load_head


@pytest.fixture(scope="module")
def pucker_clip():
    from track_helpers import event_clip

    events = [(slice(4, 8), ("mouthPucker",)), (slice(11, 15), ("mouthPucker",))]
    return event_clip(18, 30.0, 256, 2, events, yaw_deg=20.0)


def _track(rendered, truth, on: bool, monkeypatch):
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.track import TrackInfo, pipeline, template_model, track_video
    from magic_mirror_dev import subjects

    head = load_head()
    monkeypatch.setattr(pipeline, "PUCKER_FROM_IMAGE", on)
    model = template_model(head, texture=subjects.astronaut_texture(head, 1024))
    info = TrackInfo()
    res = list(track_video(rendered.video, model, K=truth["K"], landmarker=FaceLandmarker(threads=1), info=info))
    assert len(res) == 18 and all(r.valid for r in res)
    return np.array([r.weights for r in res]), info


def test_the_pucker_is_read_from_the_image_of_the_lips(pucker_clip, monkeypatch):
    rendered, truth = pucker_clip
    names = list(load_head().expression_names)
    k = names.index("mouthPucker")
    on, info = _track(rendered, truth, True, monkeypatch)
    off, _ = _track(rendered, truth, False, monkeypatch)
    assert len(info.pucker_ms) == 18
    event, peak, rest = np.r_[4:8, 11:15], np.r_[5:7, 12:14], [0, 1, 2, 9, 16, 17]
    assert off[event, k].max() < 0.1  # the landmarks alone: no pucker
    assert on[peak, k].mean() > 0.4 and on[event, k].mean() > off[event, k].mean() + 0.25, on[:, k]
    assert on[rest, k].max() < 0.1, on[:, k]
    others = [j for j in range(len(names)) if j != k]
    assert np.abs(on[:, others] - off[:, others]).max() < 1e-6  # the other units as the solve read them
