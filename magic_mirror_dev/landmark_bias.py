"""Where the landmark detector puts the 468 landmarks on a synthetic subject, against where the head
model says they are (``head.landmarks_for_view``): the per-subject offsets, measured with the truth.

Issue 20's accuracy is bounded by the refinement guard (enroll/pipeline.py, REFINE_TOLERANCE): the
refined shape may not fit the detected landmarks worse than the coarse fit, and on non-average faces
the ground-truth mesh itself fits them much worse than the coarse fit (the detector does not put the
landmarks where the fixed embedding and its shrink say). ``detector_offsets`` measures, from the true
mesh and the true cameras, the 3D offset per landmark (head coordinates, one per landmark for all
views) that puts the model's landmarks on the detections; ``with_landmark_offsets`` gives a head whose
landmarks carry those offsets. Enrolling a subject with its own offsets (an oracle: no enrollment can
know them) measures how much a model of the detector's offsets on non-average faces could give
(``bench enroll --only landmark_oracle``). ``render_training_subjects`` renders subjects of the
bench's recipe (seeds the bench does not report) many at a time, for fitting such a model.
Development only: it needs the truth.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magic_mirror_addon.camera import Camera, projection_jacobian
from magic_mirror_addon.face.metrics import eye_corner_distance

OFFSET_RIDGE = 1e-6   # per view, on the offset in units of the eye-corner distance (~90 mm): keeps the
                      # depth component, which near-frontal views barely see, near zero
OFFSET_SCALE_M = 0.09
GN_STEPS = 2          # the projection is re-linearised once (offsets of ~5 mm at 0.6 m: one step is within 0.01 mm)


def landmark_nme(head, vertices: np.ndarray, cameras: list[Camera], landmarks: list[np.ndarray],
                 offsets: np.ndarray | None = None) -> np.ndarray:
    """(N,) NME (%) per view of ``head.landmarks_for_view(vertices)`` (+ ``offsets``) at the given
    cameras against the detected landmarks (N, 468, 2 px)."""
    out = []
    for cam, det in zip(cameras, landmarks):
        det = np.asarray(det, np.float64)[:, :2]
        P = head.landmarks_for_view(vertices, cam.R, cam.t).astype(np.float64)
        if offsets is not None:
            P = P + offsets
        out.append(100.0 * np.linalg.norm(cam.project(P) - det, axis=1).mean() / eye_corner_distance(det))
    return np.array(out)


def detector_offsets(head, vertices: np.ndarray, cameras: list[Camera], landmarks: list[np.ndarray],
                     ridge: float = OFFSET_RIDGE, steps: int = GN_STEPS) -> np.ndarray:
    """(468, 3) float32: per landmark, the head-frame offset d_l minimising

        sum_j || (Pi_j(X_jl + d_l) - x_jl) / s_j ||^2 + ridge N || d_l / 0.09 m ||^2

    over the views j (X_jl = head.landmarks_for_view(vertices) at camera j, x_jl the detection, s_j
    its eye-corner distance): where the detector puts each landmark on this mesh, relative to the
    head model, as one 3D point for all views. Gauss-Newton, ``steps`` linearisations."""
    dets = [np.asarray(d, np.float64)[:, :2] for d in landmarks]
    base = [head.landmarks_for_view(vertices, c.R, c.t).astype(np.float64) for c in cameras]
    n_l = base[0].shape[0]
    d = np.zeros((n_l, 3))
    reg = ridge * len(cameras) / OFFSET_SCALE_M ** 2 * np.eye(3)[None]
    for _ in range(steps):
        N = np.zeros((n_l, 3, 3))
        b = np.zeros((n_l, 3))
        for cam, det, P in zip(cameras, dets, base):
            s = eye_corner_distance(det)
            X = P + d
            J = projection_jacobian(cam.to_camera(X), cam.K) @ cam.R / s      # (L, 2, 3)
            r = (det - cam.project(X)) / s
            N += np.einsum("lia,lib->lab", J, J)
            b += np.einsum("lia,li->la", J, r)
        b -= (reg @ d[..., None])[..., 0]
        d = d + np.linalg.solve(N + reg, b[..., None])[..., 0]
    return d.astype(np.float32)


def with_landmark_offsets(head, offsets: np.ndarray):
    """A copy of ``head`` whose ``landmarks_for_view`` (and so every fit, guard and reported NME of
    the enrollment) adds ``offsets`` (468, 3) in head coordinates, in every view: the constant
    term of its view correction (head/view_correction.py, feature 1) plus the offsets. The input
    head is not changed."""
    n_l = len(head.landmark_triangles)
    offsets = np.asarray(offsets, np.float32)
    if offsets.shape != (n_l, 3):
        raise ValueError(f"with_landmark_offsets: offsets of shape {offsets.shape}, expected ({n_l}, 3)")
    corr = head.landmark_view_correction
    corr = np.zeros((6, n_l, 3), np.float32) if corr is None else np.array(corr, np.float32, copy=True)
    corr[0] += offsets
    return dataclasses.replace(head, landmark_view_correction=corr)


@dataclass
class TrainingSubject:
    seed: int
    identity: np.ndarray              # (K,) identity coefficients of the subject
    vertices: np.ndarray              # (V, 3) true neutral mesh
    cameras: list[Camera]
    landmarks: list[np.ndarray | None]  # per view: the detector's (468, 2) px, None where it found no face


def render_training_subjects(head, seeds, *, size: int = 384, samples: int = 8, views=None, sigma: float | None = None,
                             perturb_rms: float | None = None, texture_size: int = 1024, landmarker=None,
                             cache_dir: Path | None = None) -> list[TrainingSubject]:
    """Synthetic subjects of ``bench enroll``'s recipe (subjects.subject_shape, the astronaut's face,
    eyeballs and mouth cavity; default: the hard subjects' sigma and detail, the bench's 5 views),
    rendered in ONE Blender process for all the seeds with the texture made once (about 5x faster
    than subjects.render_subject per subject), cached under ``cache_dir`` (default
    models/cache/landmark_training/<key>), with the detector's landmarks per view."""
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.face.media import read_image
    from magic_mirror_addon.paths import CACHE_DIR, ROOT_DIR

    from .bench.enroll import HARD_PERTURB_RMS, HARD_SIGMA
    from .head_build import renders as head_renders
    from .subjects import RENDER_VERSION, VIEWS_5, astronaut_texture, bench_cameras, subject_shape

    views = VIEWS_5 if views is None else views
    sigma = HARD_SIGMA if sigma is None else sigma
    perturb_rms = HARD_PERTURB_RMS if perturb_rms is None else perturb_rms
    landmarker = landmarker or FaceLandmarker()
    key = hashlib.sha1(json.dumps([RENDER_VERSION, size, samples, views, sigma, perturb_rms, texture_size]).encode()
                       + np.ascontiguousarray(head.vertices).tobytes()).hexdigest()[:16]
    out = Path(cache_dir) if cache_dir is not None else CACHE_DIR / "landmark_training" / key
    cams = bench_cameras(head, size, views)
    shapes = {int(s): subject_shape(head, int(s), sigma, perturb_rms) for s in seeds}
    name = lambda s, j: f"subject{s}_view{j}.png"
    todo = [s for s in shapes if not all((out / name(s, j)).is_file() for j in range(len(cams)))]
    if todo:
        sys.path.insert(0, str(ROOT_DIR / "tools"))
        from blender_render import render_views

        tex = astronaut_texture(head, texture_size, landmarker)
        verts, all_cams, cav, eyes, names = [], [], [], [], []
        for s in todo:
            v = shapes[s][1]
            c = v[head_renders.mouth_loop(head)].mean(0) + head_renders.MOUTH_CAVITY_OFFSET
            e = head_renders.eyeball_centers(head, v)
            for j, cam in enumerate(cams):
                verts.append(v)
                all_cams.append(cam)
                cav.append(c)
                eyes.append(e)
                names.append(name(s, j))
        render_views(np.stack(verts), head.triangles, all_cams, out, uv=head.uv, triangle_uv=head.triangle_uv,
                     texture=tex, samples=samples, threads=2, names=names, read=False,
                     cavity_centers=np.stack(cav), eyeball_centers=np.stack(eyes),
                     eyeball_radius=head.extras["eyeball_radius"])
    result = []
    for s, (alpha, v) in shapes.items():
        dets = []
        for j in range(len(cams)):
            faces = landmarker.detect(read_image(out / name(s, j)), refine=True)   # as enrollment's views.py
            dets.append(faces[0].landmarks[:, :2].astype(np.float64) if faces else None)
        result.append(TrainingSubject(s, alpha, v, cams, dets))
    return result
