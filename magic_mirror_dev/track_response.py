"""Build ``models/track/detector_response.npz``: how MediaPipe's landmarks actually move per unit.

The tracker's landmark basis is geometric: the embedded landmarks move with the mesh. The
detector does not follow the mesh that faithfully: on renders it closes the lids about a third
of the way in a full blink, barely lifts the brows and under-opens the lower lip, so a tracker
fitting the geometric motion sees a third of a blink and reads it as a sixth of one (or, under
the L1 term, none). Here the template head (astronaut texture, the performance camera) is rendered
by Blender neutral and with each of the 46 units at RESPONSE_AMPLITUDES, from RESPONSE_YAWS, and
the real detector runs on every render (a refined static pass, as the tracker's tracking mode). Per
landmark and unit, the 3D head-frame motion whose projections best explain the detected 2D motion
over all views and amplitudes (least squares, a ridge toward the geometric motion) is the
*detected* response; the file stores it minus the geometric one (the correction the tracker adds
to any subject's geometric basis, track/model.py).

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
RESPONSE_RIDGE = 0.05  # relative to the views' mean curvature: a landmark the views do not pin stays geometric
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
    """(N, 468, 2) landmarks of the renders (NaN where no face)."""
    import cv2

    from magic_mirror_addon.face import FaceLandmarker

    lm = FaceLandmarker(threads=1)
    out = np.full((len(frames), 468, 2), np.nan)
    for i, p in enumerate(frames):
        rgb = cv2.imread(str(p))[:, :, ::-1]
        faces = lm.detect(np.ascontiguousarray(rgb), refine=True)
        if faces:
            out[i] = faces[0].landmarks[:, :2]
    return out


def solve_response(model, truth: dict, keys: list, detected: np.ndarray, ridge: float = RESPONSE_RIDGE) -> np.ndarray:
    """(468, 3, 46) detected head-frame landmark motion per unit weight (see the module docstring)."""
    from magic_mirror_addon.face.metrics import EYE_CORNERS
    from magic_mirror_addon.track.solve import _project, _projection_jacobian

    K = np.asarray(truth["K"], np.float64)
    n_units = model.basis.shape[2]
    A = np.zeros((n_units, 468, 3, 3))
    b = np.zeros((n_units, 468, 3))
    neutral_of = {yaw: i for i, (yaw, k, a) in enumerate(keys) if k < 0}
    for i, (yaw, k, a) in enumerate(keys):
        if k < 0:
            continue
        j = neutral_of[yaw]
        if np.isnan(detected[i]).any() or np.isnan(detected[j]).any():
            continue
        R, t = truth["rotation"][j].astype(np.float64), truth["translation"][j].astype(np.float64)
        X = model.landmarks(np.zeros(n_units), R, t) @ R.T + t
        J = a * (_projection_jacobian(X, K) @ R)  # (468, 2, 3): px per head metre of the unit's motion
        u0 = detected[j]
        s2 = max(float(np.sum((u0[EYE_CORNERS[0]] - u0[EYE_CORNERS[1]]) ** 2)), 1.0)
        d = detected[i] - u0
        A[k] += np.einsum("lij,lik->ljk", J, J) / s2
        b[k] += np.einsum("lij,li->lj", J, d) / s2
    lam = ridge * float(np.trace(A, axis1=2, axis2=3)[A.any((2, 3))].mean()) / 3.0
    geo = np.moveaxis(model.basis, 2, 0)  # (46, 468, 3)
    rhs = b + lam * geo
    sol = np.linalg.solve(A + lam * np.eye(3), rhs[..., None])[..., 0]
    measured = A.any((1, 2, 3))
    sol[~measured] = geo[~measured]  # units not rendered keep their geometric motion
    return np.moveaxis(sol, 0, 2)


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
    geometric = model.basis.copy()
    response = solve_response(model, truth, keys, detected)
    correction = (response - geometric).astype(np.float32)
    gain = np.linalg.norm(response, axis=(0, 1)) / np.maximum(np.linalg.norm(geometric, axis=(0, 1)), 1e-12)
    for name, g in zip(head.expression_names, gain):
        log(f"  {name:22s} detected / geometric landmark motion {g:.2f}")
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, correction=correction, expression_names=np.array(head.expression_names),
                        yaws=np.array(RESPONSE_YAWS), amplitudes=np.array(RESPONSE_AMPLITUDES),
                        size=np.int32(RESPONSE_SIZE), ridge=np.float64(RESPONSE_RIDGE),
                        missed=np.int32(np.isnan(detected[:, 0, 0]).sum()))
    log(f"wrote {out} ({int(np.isnan(detected[:, 0, 0]).sum())} renders without a face)")
    return out


if __name__ == "__main__":
    build(log=lambda m: print(m, file=sys.stderr, flush=True))
