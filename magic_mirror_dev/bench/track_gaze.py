"""``bench track --only gaze``: the gaze from the iris (track/eyes.py) on synthetic truth.

The synthetic subject of ``synthetic`` (far from the template, enrolled from its own 5 views) and
the template head, rendered by Blender with their eyeballs turning (``performance.gaze_performance``:
48 frames at 30 fps, gaze yaw +-25 and pitch +9..-11 degrees, the lids following the pitch with
eyesLookUp / eyesLookDown, head yaw +-20; cached under models/cache/performances), tracked with the
true K. The figure: the mean angle between the take's gaze (``eyes.take_gaze``, as the take keys it) and the true gaze of each eye, beside the
floor (gaze always straight ahead, as before the gaze was tracked) in the same run; and the gaze
on the strong performance, whose eyeballs never turn (a still gaze stays still).
"""

from __future__ import annotations

import numpy as np

from . import Row

GAZE_FRAMES = 48
TARGET_GAZE_DEG = 5.0


def _track(model, video, truth):
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.track import track_video

    from magic_mirror_addon.track.eyes import take_gaze

    res = list(track_video(video, model, K=truth["K"], landmarker=FaceLandmarker(threads=1)))
    raw = np.stack([r.gaze for r in res]).astype(np.float64)
    # what the take keys (take.take_from_frames): the frames' gaze through take_gaze (its rest, a 5-frame median)
    return take_gaze(raw, np.array([r.valid for r in res])).astype(np.float64), raw


def _stats(G: np.ndarray, T: np.ndarray) -> dict:
    from magic_mirror_addon.track.eyes import gaze_error_deg

    err = gaze_error_deg(G, T)
    floor = gaze_error_deg(np.zeros_like(T), T)
    moving = T.std(0) > 1e-6
    corr = [float(np.corrcoef(G[:, k, a], T[:, k, a])[0, 1]) if moving[k, a] and G[:, k, a].std() > 1e-9 else 0.0
            for k in range(2) for a in range(2)]
    slope = [float(np.polyfit(T[:, k, a], G[:, k, a], 1)[0]) if moving[k, a] else 0.0 for k in range(2) for a in range(2)]
    return {"err": float(err.mean()), "err_eye": err.mean(0), "floor": float(floor.mean()), "p90": float(np.percentile(err, 90)),
            "corr": corr, "slope": slope}


def section_gaze(args, log) -> list[Row]:
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.performance import gaze_performance, strong_performance
    from magic_mirror_addon.track import template_model

    from .. import subjects
    from ..performance import cached_performance, load_truth
    from .track import SYNTH_FRAMES, _synthetic_subject

    head = load_head()
    perf = gaze_performance(GAZE_FRAMES, 30.0)
    shape, enrolled = _synthetic_subject(head, log)
    tpl_model = template_model(texture=subjects.astronaut_texture(head, 1024))
    rows = []
    for label, model, kw in (("subject", enrolled, {"shape": shape}), ("template", tpl_model, {})):
        rendered = cached_performance(perf, size=256, samples=4, **kw)
        truth = load_truth(rendered.truth)
        G, raw = _track(model, rendered.video, truth)
        s = _stats(G, np.radians(truth["gaze"]))
        s_raw = _stats(raw, np.radians(truth["gaze"]))
        log(f"gaze {label}: {s}")
        ok = "met" if s["err"] <= TARGET_GAZE_DEG else "NOT met"
        rows.append(Row(f"gaze_error_deg_{label}", s["err"], "deg",
                        f"floor (gaze always straight ahead) {s['floor']:.2f} deg; per eye (right, left) "
                        f"{s['err_eye'][0]:.2f} / {s['err_eye'][1]:.2f}, 90th percentile {s['p90']:.2f}; yaw / pitch corr "
                        f"R {s['corr'][0]:.2f} / {s['corr'][1]:.2f}, L {s['corr'][2]:.2f} / {s['corr'][3]:.2f}, slope R "
                        f"{s['slope'][0]:.2f} / {s['slope'][1]:.2f}, L {s['slope'][2]:.2f} / {s['slope'][3]:.2f}; "
                        f"target <= {TARGET_GAZE_DEG} ({ok}); the frames' own gaze before the take's rest and median "
                        f"{s_raw['err']:.2f} deg; "
                        f"{GAZE_FRAMES} frames 256x256, gaze yaw +-25, pitch +9..-11, head yaw +-20"))
    # held-out subject 1 (its own enrollment) under the head yaw reversed: the clip the gaze's constants
    # (eyes.IRIS_DARK / IRIS_PALE) were chosen on, shown so that the bench's subject is not the only one
    from magic_mirror_addon.track import subject_model

    from ..track_heldout import heldout_gaze_clip

    clip = heldout_gaze_clip(1, log)
    G, raw = _track(subject_model(clip["subject"]), clip["video"], clip["truth"])
    s = _stats(G, np.radians(clip["truth"]["gaze"]))
    log(f"gaze held-out subject 1: {s}")
    rows.append(Row("gaze_error_deg_heldout1", s["err"], "deg",
                    f"held-out subject 1 (track_heldout.heldout_gaze_clip, the constants were chosen on it), "
                    f"floor (straight ahead) {s['floor']:.2f} deg; yaw / pitch corr R {s['corr'][0]:.2f} / "
                    f"{s['corr'][1]:.2f}, slope R {s['slope'][0]:.2f} / {s['slope'][1]:.2f}; the frames' own gaze "
                    f"{_stats(raw, np.radians(clip['truth']['gaze']))['err']:.2f} deg"))
    # the strong performance: eyeballs fixed straight ahead, so any gaze is an error (blinks, squints, turns)
    strong = strong_performance(SYNTH_FRAMES, 30.0)
    rendered = cached_performance(strong, size=256, samples=4, shape=shape)
    truth = load_truth(rendered.truth)
    G, raw = _track(enrolled, rendered.video, truth)
    s = _stats(G, np.zeros_like(G))
    rows.append(Row("gaze_error_deg_still", s["err"], "deg",
                    f"the strong performance (eyeballs never turn; blinks, squints, wide eyes, head yaw +-30): "
                    f"floor 0; 90th percentile {s['p90']:.2f}; the frames' own gaze "
                    f"{_stats(raw, np.zeros_like(raw))['err']:.2f} deg"))
    return rows
