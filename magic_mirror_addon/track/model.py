"""The subject as tracking sees it: its 468 landmarks as a linear function of the 46 weights.

The fixed landmark embedding (barycentric on the mesh) is linear in the vertices, and so is the
head model's shrink toward the mean face, so ``landmarks_for_view(neutral + deltas^T w, R, t)`` is
exactly ``A(R, t) + B w`` with B (468, 3, 46) precomputed once per subject and A = the neutral's
shrunk landmarks + the view offsets of the current pose. This is what makes the per-frame solve
cheap: no mesh is evaluated while tracking.

An enrolled subject's A also carries the landmark offsets of its enrollment (``enrollment_landmark_offset``):
where the detector put this person's landmarks on the enrollment photos, beyond what the fitted
neutral explains. Without them the tracker read that misfit as expression on every frame (on the
synthetic bench a constant mouthPressLeft of 0.13 and mouthPucker of 0.10 at rest) and the
reprojection NME on real footage was 1.77 % instead of 1.11 %.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..camera import pixels, projection_jacobian
from ..head import HeadModel, load_head
from ..mesh.rig import evaluate_rig
from ..paths import MODELS_DIR
from .errors import TrackError


@dataclass
class TrackModel:
    head: HeadModel
    neutral: np.ndarray  # (V, 3) float32 subject neutral
    deltas: np.ndarray  # (46, V, 3) float32
    base: np.ndarray  # (468, 3) shrunk neutral landmarks (without the view offsets)
    basis: np.ndarray  # (468, 3, 46) landmark motion per unit weight (shrunk)
    weights: np.ndarray  # (468,) per-landmark weight in E_fea (head.landmark_weights)
    expression_names: list[str]
    cameras: list  # the enrollment's cameras (K, size) or []
    source: str = "template"
    texture: np.ndarray | None = None  # (H, W, 3) uint8 subject texture in the head's UV atlas (for E_flow)
    landmark_offset: np.ndarray | None = None  # (468, 3) the enrollment's landmark offsets, already in base
    unit_gain: np.ndarray | None = None  # (46,) the detector gain the basis was scaled by (detector_gain), or None
    # (E_spa's per-unit scale; mouthFunnel's column is the detector's motion: detector_mix)

    def landmarks(self, w: np.ndarray, R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        """(468, 3) head-coordinate landmarks for weights ``w`` seen from pose (R, t)."""
        return self.base + self.head.landmark_view_offsets(R, t) + self.basis @ np.asarray(w, np.float64)

    def vertices(self, w: np.ndarray) -> np.ndarray:
        """(V, 3) float32 mesh for weights ``w``."""
        return evaluate_rig(self.neutral, self.deltas, w)


def geometric_basis(head: HeadModel, deltas: np.ndarray) -> np.ndarray:
    """(468, 3, 46) motion of the embedded landmarks per unit weight (the fixed embedding)."""
    tri = head.triangles[head.landmark_triangles]  # (468, 3) vertex ids
    bary = head.landmark_barycentrics.astype(np.float64)
    return np.einsum("lk,elkc->lce", bary, np.asarray(deltas)[:, tri].astype(np.float64))


def _landmark_basis(head: HeadModel, neutral: np.ndarray, deltas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shrunk neutral landmarks and the (468, 3, 46) basis (linear in the embedding and the shrink)."""
    mean = head.landmarks().astype(np.float64)
    base = head.landmarks(neutral).astype(np.float64)
    basis = geometric_basis(head, deltas)
    s = head.landmark_shape_shrink
    if s is not None:
        s = s.astype(np.float64)
        base = base - s * (base - mean)
        basis = basis * (1.0 - s)[:, :, None]
    return base, basis


RESPONSE_FILE = MODELS_DIR / "track" / "detector_response.npz"
_gain_cache: dict = {}


def detector_gain(head: HeadModel) -> np.ndarray:
    """(46,) per unit, how much of its geometric landmark motion the detector (mesh + iris lids)
    actually shows, measured on Blender renders of the template through the real models
    (magic_mirror_dev/track_response.py; models/track/README.md): jawOpen 0.68, the blinks 0.75-0.8,
    the smiles 0.5-0.64, the brows 0.14-0.37. The tracking basis is the geometric one times this, so
    that a weight of 1 is a full unit as the detector sees it. Ones when the file is missing or was
    built for other expressions."""
    key = (str(RESPONSE_FILE), tuple(head.expression_names))
    if key not in _gain_cache:
        g = np.ones(len(head.expression_names))
        if RESPONSE_FILE.is_file():
            with np.load(RESPONSE_FILE) as z:
                if list(z["expression_names"]) == list(head.expression_names):
                    g = z["gain"].astype(np.float64)
        _gain_cache[key] = g
    return _gain_cache[key]


def detector_mix(head: HeadModel) -> np.ndarray | None:
    """(46, 46) or None: the units whose detected landmark motion is not a scaled copy of their own
    geometric motion (mouthFunnel: on the lips the detector's funnel is a part pucker, part jaw
    opening), as combinations of geometric unit motions (column k: unit k as the detector shows it;
    magic_mirror_dev/track_response.py: solve_mix). The other columns are the identity."""
    key = ("mix", str(RESPONSE_FILE), tuple(head.expression_names))
    if key not in _gain_cache:
        m = None
        if RESPONSE_FILE.is_file():
            with np.load(RESPONSE_FILE) as z:
                if "mix" in z and list(z["expression_names"]) == list(head.expression_names):
                    m = z["mix"].astype(np.float64)
        _gain_cache[key] = m
    return _gain_cache[key]


def response_basis(basis: np.ndarray, gain: np.ndarray, mix: np.ndarray | None) -> np.ndarray:
    """The geometric landmark basis (468, 3, 46) as the detector shows it: each unit's motion scaled
    by its gain, and the mixed units' columns (detector_mix) replaced by their combinations of
    geometric motions (the gain is already in them)."""
    out = basis * gain[None, None, :]
    if mix is not None:
        mixed = np.flatnonzero(np.any(np.abs(mix - np.eye(len(mix))) > 0, axis=0))
        out[:, :, mixed] = basis @ mix[:, mixed]
    return out


OFFSET_RIDGE = 1e-2  # enrollment landmark offsets: ridge relative to the views' mean curvature (a few mm at most)


def enrollment_landmark_offset(model: TrackModel, cameras, view_landmarks: np.ndarray,
                               ridge: float = OFFSET_RIDGE) -> np.ndarray:
    """(468, 3) head-frame offsets that move the model's neutral landmarks (with their view offsets)
    onto the landmarks detected on the enrollment's views: per landmark, the least-squares 3D offset
    whose projections best explain the 2D residuals of all views (each in eye-corner-distance units,
    as E_fea), with a small ridge. Views at different angles pin all three coordinates."""
    from ..face.metrics import EYE_CORNERS

    A = np.zeros((468, 3, 3))
    b = np.zeros((468, 3))
    for cam, u in zip(cameras, np.asarray(view_landmarks, np.float64)):
        K, R, t = (np.asarray(a, np.float64) for a in (cam.K, cam.R, cam.t))
        X = (model.base + model.head.landmark_view_offsets(R, t)) @ R.T + t
        r = u[:, :2] - pixels(X, K)
        scale2 = max(float(np.sum((u[EYE_CORNERS[0], :2] - u[EYE_CORNERS[1], :2]) ** 2)), 1.0)
        J = projection_jacobian(X, K) @ R  # (468, 2, 3) px per head metre
        A += np.einsum("lij,lik->ljk", J, J) / scale2
        b += np.einsum("lij,li->lj", J, r) / scale2
    lam = ridge * float(np.trace(A, axis1=1, axis2=2).mean()) / 3.0
    return np.linalg.solve(A + lam * np.eye(3)[None], b[..., None])[..., 0]


def make_model(neutral: np.ndarray, deltas: np.ndarray, head: HeadModel | None = None, cameras=None,
               source: str = "", texture: np.ndarray | None = None,
               view_landmarks: np.ndarray | None = None, detector_response: bool = True) -> TrackModel:
    """The tracking model of a neutral and its 46 deltas; with the enrollment's ``cameras`` and the
    ``view_landmarks`` detected on them (one (468, 2) array per camera), its landmark offsets too;
    ``detector_response``: the basis scaled by the detector's measured gain per unit (detector_gain),
    mouthFunnel's column the detector's own motion (detector_mix)."""
    head = head or load_head()
    neutral = np.asarray(neutral, np.float32)
    deltas = np.asarray(deltas, np.float32)
    if neutral.shape != head.vertices.shape or deltas.shape != head.expression_deltas.shape:
        raise TrackError(f"{source or 'the subject'} does not have the head model's topology "
                         f"({neutral.shape} / {deltas.shape}): enroll it again with this version")
    base, basis = _landmark_basis(head, neutral, deltas)
    gain = detector_gain(head) if detector_response else None
    if gain is not None:
        basis = response_basis(basis, gain, detector_mix(head))
    lw = head.landmark_weights.astype(np.float64) if head.landmark_weights is not None else np.ones(468)
    model = TrackModel(head, neutral, deltas, base, basis, lw, list(head.expression_names), list(cameras or []), source,
                       texture, unit_gain=gain)
    if view_landmarks is not None and cameras and len(view_landmarks) == len(cameras):
        offset = enrollment_landmark_offset(model, cameras, view_landmarks)
        model.base = base + offset
        model.landmark_offset = offset
    return model


def template_model(head: HeadModel | None = None, texture: np.ndarray | None = None,
                   detector_response: bool = True) -> TrackModel:
    """The template head as the subject (no enrollment; ``texture`` in its UV atlas for E_flow)."""
    head = head or load_head()
    return make_model(head.vertices, head.expression_deltas, head, source="template", texture=texture,
                      detector_response=detector_response)


def subject_model(subject_dir: Path | str, head: HeadModel | None = None) -> TrackModel:
    """The enrolled subject of an enrollment folder (enrollment.npz)."""
    from ..enroll import load_enrollment

    try:
        e = load_enrollment(subject_dir)
    except Exception as exc:  # EnrollmentError or a broken file: one clear message
        raise TrackError(f"{subject_dir}: {exc}") from exc
    texture = None
    for path in (e.albedo_texture_path, e.photo_texture_path):  # the paper's E_flow uses the albedo
        if Path(path).is_file():
            from ..face import read_image

            texture = read_image(path)
            break
    return make_model(e.neutral, e.expression_deltas, head, e.cameras, str(subject_dir), texture,
                      refined_view_landmarks(e.view_landmarks, e.view_paths))


def refined_view_landmarks(view_landmarks, view_paths):
    """The enrollment views' landmarks with the lids from the iris model, as the tracker sees them
    (face/iris.py), so that the enrollment offsets are those of the same detector; as stored when
    the view images are missing (an older enrollment folder)."""
    if view_landmarks is None or not view_paths or len(view_paths) != len(view_landmarks):
        return view_landmarks
    from ..errors import MagicMirrorError
    from ..face import read_image
    from ..face.iris import IrisLandmarker

    try:
        iris = IrisLandmarker()
        return np.stack([iris.refine(read_image(p), u)[0] for p, u in zip(view_paths, view_landmarks)])
    except (OSError, ValueError, MagicMirrorError):  # a missing model file or an unreadable view: the stored ones
        return view_landmarks
