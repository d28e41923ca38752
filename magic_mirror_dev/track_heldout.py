"""Held-out synthetic clips for tuning the tracker (never the bench's subject or clip).

``bench track`` measures on synthetic subject 0 performing ``strong_performance``. Whatever the
tracker's constants are tuned on must be other data, so here other synthetic subjects (seeds 1, 2,
...: same identity spread, sigma 0.5 MakeHuman slider) perform a strong performance of their own:
the same kind of events (every unit up to 0.6-1, alone or with its mirror), in another order,
with other amplitudes and with browOuterUp also on its own, under another head motion. Each is
enrolled from its own 5 neutral views, as the bench's subject is. Renders and the detected
landmarks (with the iris lids, as the tracker sees them) are cached in models/cache.

    .venv/bin/python -m magic_mirror_dev.track_heldout 1 2      # render + enroll + detect (slow)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from magic_mirror_addon.performance import (MAX_ROLL, STRONG_EVENTS, STRONG_PITCH, STRONG_YAW, Performance,
                                            _bump, _names)

HELDOUT_SIGMA = 1.667  # as bench track's subject (x identity_sigma)
EXTRA_EVENTS = ((("browOuterUpLeft", "browOuterUpRight"), 0.5, 0.03, 1.0), (("browDownLeft",), 0.5, 0.03, 0.8),
                (("mouthSmileRight",), 0.5, 0.03, 0.8), (("jawOpen",), 0.5, 0.03, 0.8))


def heldout_performance(seed: int, n_frames: int = 120, fps: float = 30.0) -> Performance:
    """A strong performance of its own for held-out clip ``seed``: STRONG_EVENTS plus a few one-sided
    events, shuffled in time, amplitudes 0.6-1, another head motion (yaw +-30, pitch +-10)."""
    rng = np.random.default_rng(1000 + seed)
    names = _names(None)
    events = list(STRONG_EVENTS) + list(EXTRA_EVENTS)
    order = rng.permutation(len(events))
    u = np.linspace(0.0, 1.0, n_frames)
    centres = np.linspace(0.03, 0.97, len(events))
    w = np.zeros((n_frames, len(names)))
    for c, i in zip(centres, order):
        keys, _, half, _ = events[i]
        amp = rng.uniform(0.6, 1.0)
        half = max(half * 0.8, 1.6 / n_frames)
        for k in keys:
            j = names.index(k)
            w[:, j] = np.maximum(w[:, j], amp * _bump(u, c, half))
    ph = rng.uniform(0, 2 * np.pi, 3)
    ypr = np.zeros((n_frames, 3))
    ypr[:, 0] = STRONG_YAW * np.sin(2 * np.pi * 1.3 * u + ph[0])
    ypr[:, 1] = STRONG_PITCH * np.sin(2 * np.pi * 0.9 * u + ph[1])
    ypr[:, 2] = 0.5 * MAX_ROLL * np.sin(2 * np.pi * 0.6 * u + ph[2])
    shift = np.zeros((n_frames, 3))
    shift[:, 0] = 0.01 * np.sin(2 * np.pi * 0.4 * u + ph[0])
    return Performance(np.clip(w, 0, 1).astype(np.float32), ypr, shift, float(fps), list(names))


def neutral_performance(seed: int, n_frames: int = 60, fps: float = 30.0) -> Performance:
    """A still face (all weights 0) under the same kind of head motion: what must stay neutral."""
    p = heldout_performance(seed, n_frames, fps)
    return Performance(np.zeros_like(p.weights), p.yaw_pitch_roll, p.shift, p.fps, p.names)


def heldout_clip(seed: int, log=print, neutral: bool = False) -> dict:
    """Render (cached) held-out subject ``seed`` performing its performance; enroll it from its own
    5 views (cached); detect its landmarks as the tracker does (cached). Returns truth + landmarks
    + the enrolled subject's folder."""
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import TrackInfo, subject_model, track_video

    from . import subjects
    from .performance import cached_performance, load_truth

    head = load_head()
    verts, out = subjects.enrolled_subject(head, seed, HELDOUT_SIGMA, log)
    tex = subjects.astronaut_texture(head, 1024)
    perf = neutral_performance(seed) if neutral else heldout_performance(seed)
    rendered = cached_performance(perf, size=256, samples=4, shape=(verts, head.expression_deltas, tex))
    truth = load_truth(rendered.truth)
    lm_file = rendered.folder / "tracked_landmarks.npz"
    if not lm_file.is_file():
        from magic_mirror_addon.face import FaceLandmarker

        model = subject_model(out)
        res = list(track_video(rendered.video, model, K=truth["K"], landmarker=FaceLandmarker(threads=1),
                               info=TrackInfo()))
        np.savez(lm_file, landmarks=np.stack([r.landmarks for r in res]), events=np.array([r.event for r in res]))
    with np.load(lm_file) as z:
        lms = z["landmarks"]
    return {"truth": truth, "landmarks": lms, "subject": out, "folder": rendered.folder}


def heldout_template_clip(seed: int) -> dict:
    """The template head (the astronaut's face) performing held-out performance ``seed``: the tracker's
    constants without identity or enrollment error, on a clip that is not the bench's."""
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import TrackInfo, template_model, track_video

    from .performance import cached_performance, load_truth

    head = load_head()
    rendered = cached_performance(heldout_performance(seed), size=256, samples=4)
    truth = load_truth(rendered.truth)
    lm_file = rendered.folder / "tracked_landmarks.npz"
    if not lm_file.is_file():
        res = list(track_video(rendered.video, template_model(head), K=truth["K"], landmarker=FaceLandmarker(threads=1),
                               info=TrackInfo()))
        np.savez(lm_file, landmarks=np.stack([r.landmarks for r in res]), events=np.array([r.event for r in res]))
    with np.load(lm_file) as z:
        lms = z["landmarks"]
    return {"truth": truth, "landmarks": lms, "subject": "", "folder": rendered.folder}


def heldout_gaze_clip(seed: int, log=print) -> dict:
    """Held-out subject ``seed`` (its own 5-view enrollment) with its eyeballs turning as bench track's
    gaze render does (``performance.gaze_performance``, 48 frames), under the head yaw reversed: the
    gaze's constants checked on a subject and head motion that are not the bench's. Returns the
    rendered clip (cached), its truth and the enrolled subject's folder."""
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.performance import gaze_performance

    from . import subjects
    from .performance import cached_performance, load_truth

    head = load_head()
    verts, out = subjects.enrolled_subject(head, seed, HELDOUT_SIGMA, log)
    tex = subjects.astronaut_texture(head, 1024)
    perf = gaze_performance(48, 30.0)
    perf.yaw_pitch_roll[:, 0] *= -1
    rendered = cached_performance(perf, size=256, samples=4, shape=(verts, head.expression_deltas, tex))
    return {"truth": load_truth(rendered.truth), "video": rendered.video, "subject": out, "folder": rendered.folder}


if __name__ == "__main__":
    for s in sys.argv[1:]:
        if s.startswith("t"):  # t2: the template performing held-out performance 2
            c = heldout_template_clip(int(s[1:]))
            print(f"held-out template {s}: {c['folder']} {c['landmarks'].shape}", flush=True)
            continue
        neutral = s.endswith("n")
        seed = int(s.rstrip("n"))
        c = heldout_clip(seed, neutral=neutral)
        print(f"held-out {seed}{' neutral' if neutral else ''}: {c['folder']} {c['landmarks'].shape}", flush=True)
