"""Build ``models/track/detector_response.npz``: how MediaPipe's landmarks actually move per unit.

The tracker's landmark basis is geometric: the embedded landmarks move with the mesh. The
detector does not follow the mesh that faithfully: on renders it closes the lids about a third
of the way in a full blink, barely lifts the brows and under-opens the lower lip, so a tracker
fitting the geometric motion sees a third of a blink and reads it as a sixth of one (or, under
the L1 term, none). Here the template head (astronaut texture, the performance camera) is rendered
by Blender neutral and with each of the 46 units at RESPONSE_AMPLITUDES, from RESPONSE_YAWS, and
the real detector runs on every render (a refined static pass, as the tracker's tracking mode). Per
unit, the scale of its geometric landmark motion (projected into each view) that best explains the
detected 2D motion over all views, after removing the small similarity by which two detector
passes differ (``aligned``), is the unit's *detector gain*; the tracker scales any subject's
geometric basis by it (track/model.py). A per-landmark 3D response (least squares per landmark,
a ridge toward the geometric motion) was tried first: on the synthetic bench it tracked worse
(the blink best explained at 0 with the true pose), its per-landmark noise (0.5-1 mm where the unit
moves nothing) being as large as a lid's motion.

    .venv/bin/python -m magic_mirror_dev.track_response     # renders cached in models/cache/performances
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from magic_mirror_addon.paths import MODELS_DIR

RESPONSE_YAWS = (-25.0, 0.0, 25.0)
RESPONSE_PITCHES = (0.0, 0.0, 0.0)
RESPONSE_AMPLITUDES = (1.0,)
# the units measured (the rest keep their geometric motion): the eyes, brows, jaw and the mouth
# shapes a performance is made of; each render costs seconds on the 2 shared cores
RESPONSE_UNITS = ("eyeBlinkLeft", "eyeBlinkRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
                  "browDownLeft", "browDownRight", "browInnerUpLeft", "browInnerUpRight", "browOuterUpLeft",
                  "browOuterUpRight", "jawOpen", "mouthFunnel", "mouthPucker", "mouthSmileLeft", "mouthSmileRight",
                  "mouthFrownLeft", "mouthFrownRight", "mouthClose")
RESPONSE_SIZE = 256
GAIN_RANGE = (0.1, 1.5)
# Units whose detected motion is not a scaled copy of their own geometric motion: on these renders the
# detector's funnel on the 40 lip points is best explained by 0.99 x the geometric funnel with 80 %
# of its motion left over (its lips move as a part pucker, part jaw opening). Its column of the
# tracking basis is the detector's motion instead: a non-negative combination of these units'
# geometric motions (``solve_mix``), fitted on the lip points of all views; it transfers to any
# subject through that subject's own geometric motions. Chosen on held-out clips
# (magic_mirror_dev/track_heldout.py), not bench track's: jawOpen mixed too (0.71 jawOpen + 0.23
# pucker) read held-out subject 2's jaw at slope 0.45 against 0.53, and on the model's own landmarks
# a jaw opening of 0.5 came back as a funnel
MIX_UNITS = {"mouthFunnel": ("jawOpen", "mouthFunnel", "mouthPucker")}
OUT = MODELS_DIR / "track" / "detector_response.npz"


def response_performance(names: list[str]):
    """Frames: per view, the neutral, then every unit at every amplitude (a Performance to render)."""
    from magic_mirror_addon.performance import Performance

    rows, ypr, keys = [], [], []
    for yaw, pitch in zip(RESPONSE_YAWS, RESPONSE_PITCHES):
        rows.append(np.zeros(len(names)))
        ypr.append((yaw, pitch, 0.0))
        keys.append((yaw, -1, 0.0))
        for k in (names.index(u) for u in RESPONSE_UNITS):
            for a in RESPONSE_AMPLITUDES:
                w = np.zeros(len(names))
                w[k] = a
                rows.append(w)
                ypr.append((yaw, pitch, 0.0))
                keys.append((yaw, k, a))
    n = len(rows)
    return Performance(np.array(rows, np.float32), np.array(ypr), np.zeros((n, 3)), 30.0, list(names)), keys


def detect_all(frames: list[Path]) -> np.ndarray:
    """(N, 468, 2) landmarks of the renders (NaN where no face), the lids from the iris model."""
    import cv2

    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.face.iris import IrisLandmarker

    lm = FaceLandmarker(threads=1)
    iris = IrisLandmarker()  # the lids as the tracker sees them
    out = np.full((len(frames), 468, 2), np.nan)
    for i, p in enumerate(frames):
        rgb = np.ascontiguousarray(cv2.imread(str(p))[:, :, ::-1])
        faces = lm.detect(rgb, refine=True)
        if faces:
            out[i] = iris.refine(rgb, faces[0].landmarks)[0][:, :2]
    return out


STILL = 0.1  # landmarks a unit moves less than this fraction of its largest motion anchor the alignment


def aligned(u: np.ndarray, u0: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """``u`` moved by the 2D similarity that best puts the landmarks the unit does not move onto
    ``u0``: two detector passes on renders of the same pose differ by a small shift and scale of
    the whole mesh (the crop is recomputed), about as large as a blink's lid motion; the pose
    absorbs it while tracking, so it is no part of the unit's response."""
    from magic_mirror_addon.mesh.align import umeyama

    g = np.linalg.norm(motion, axis=1)
    still = g < STILL * g.max()
    pad = lambda a: np.concatenate([a.astype(np.float64), np.zeros((len(a), 1))], 1)  # noqa: E731 (2D as z = 0)
    s, R, t = umeyama(pad(u[still]), pad(u0[still]))
    return (s * pad(u) @ R.T + t)[:, :2]


def solve_gain(model, truth: dict, keys: list, detected: np.ndarray) -> np.ndarray:
    """(46,) per unit: the least-squares scale of its geometric landmark motion, projected into each
    view, that best explains the detected (aligned) motion, over the views; 1 for units not rendered."""
    from magic_mirror_addon.camera import projection_jacobian

    K = np.asarray(truth["K"], np.float64)
    n_units = model.basis.shape[2]
    num, den = np.zeros(n_units), np.zeros(n_units)
    neutral_of = {yaw: i for i, (yaw, k, a) in enumerate(keys) if k < 0}
    for i, (yaw, k, a) in enumerate(keys):
        j = neutral_of[yaw]
        if k < 0 or np.isnan(detected[i]).any() or np.isnan(detected[j]).any():
            continue
        R, t = truth["rotation"][j].astype(np.float64), truth["translation"][j].astype(np.float64)
        X = model.landmarks(np.zeros(n_units), R, t) @ R.T + t
        geo = a * np.einsum("lij,lj->li", projection_jacobian(X, K) @ R, model.basis[:, :, k])  # px
        d = aligned(detected[i], detected[j], model.basis[:, :, k]) - detected[j]
        lw = model.weights[:, None]
        num[k] += float((lw * d * geo).sum())
        den[k] += float((lw * geo * geo).sum())
    return np.where(den > 0, num / np.maximum(den, 1e-12), 1.0)


def solve_mix(model, truth: dict, keys: list, detected: np.ndarray, log=print) -> np.ndarray:
    """(46, 46) geometric unit motions -> the detector's: the identity except the columns of
    MIX_UNITS, each the non-negative least-squares combination of its candidates' geometric landmark
    motions (projected into each view) that best explains the unit's detected (aligned) motion on
    the lip points over all views, each point weighted as in E_fea."""
    from scipy.optimize import nnls

    from magic_mirror_addon.camera import projection_jacobian
    from magic_mirror_addon.head.landmark_groups import LIPS_INNER, LIPS_OUTER

    names = list(model.expression_names)
    K = np.asarray(truth["K"], np.float64)
    lips = np.array(sorted(set(LIPS_OUTER) | set(LIPS_INNER)))
    sw = np.sqrt(model.weights[lips])[:, None]
    neutral_of = {yaw: i for i, (yaw, k, a) in enumerate(keys) if k < 0}
    mix = np.eye(len(names))
    for unit, candidates in MIX_UNITS.items():
        k, ci = names.index(unit), [names.index(c) for c in candidates]
        A, b = [], []
        for i, (yaw, kk, a) in enumerate(keys):
            j = neutral_of[yaw]
            if kk != k or np.isnan(detected[i]).any() or np.isnan(detected[j]).any():
                continue
            R, t = truth["rotation"][j].astype(np.float64), truth["translation"][j].astype(np.float64)
            X = model.landmarks(np.zeros(len(names)), R, t) @ R.T + t
            geo = a * np.einsum("lij,ljk->lik", (projection_jacobian(X, K) @ R)[lips], model.basis[lips][:, :, ci])
            d = aligned(detected[i], detected[j], model.basis[:, :, k]) - detected[j]
            A.append((geo * sw[:, :, None]).reshape(-1, len(ci)))
            b.append((d[lips] * sw).reshape(-1))
        A, b = np.concatenate(A), np.concatenate(b)
        x = nnls(A, b)[0]
        own = A[:, ci.index(k)]
        left = np.linalg.norm(b - own * (own @ b) / (own @ own)) / np.linalg.norm(b)
        log(f"  {unit:22s} = " + " + ".join(f"{v:.2f} {c}" for c, v in zip(candidates, x)) +
            f" (motion left over {np.linalg.norm(b - A @ x) / np.linalg.norm(b):.2f}; its own motion alone {left:.2f})")
        mix[:, k] = 0.0
        mix[ci, k] = x
    return mix


def build(out: Path = OUT, log=print) -> Path:
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track.model import template_model

    from .performance import cached_performance, load_truth

    head = load_head()
    perf, keys = response_performance(list(head.expression_names))
    log(f"rendering {len(keys)} frames of the template (cached)")
    rendered = cached_performance(perf, size=RESPONSE_SIZE, samples=4)
    truth = load_truth(rendered.truth)
    log("detecting")
    detected = detect_all(rendered.frames)
    model = template_model(head, detector_response=False)
    gain = np.clip(solve_gain(model, truth, keys, detected), GAIN_RANGE[0], GAIN_RANGE[1])
    for name, g in zip(head.expression_names, gain):
        if name in RESPONSE_UNITS:
            log(f"  {name:22s} detected / geometric landmark motion {g:.2f}")
    mix = solve_mix(model, truth, keys, detected, log)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, gain=gain.astype(np.float32), mix=mix.astype(np.float32),
                        mix_units=np.array(list(MIX_UNITS)), expression_names=np.array(head.expression_names),
                        units=np.array(RESPONSE_UNITS), yaws=np.array(RESPONSE_YAWS),
                        amplitudes=np.array(RESPONSE_AMPLITUDES), size=np.int32(RESPONSE_SIZE),
                        missed=np.int32(np.isnan(detected[:, 0, 0]).sum()))
    log(f"wrote {out} ({int(np.isnan(detected[:, 0, 0]).sum())} renders without a face)")
    return out


if __name__ == "__main__":
    build(log=lambda m: print(m, file=sys.stderr, flush=True))
