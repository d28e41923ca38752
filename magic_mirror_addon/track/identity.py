"""Whose face is it? The performer's identity fitted from the footage's landmarks.

Two uses: refusing footage of someone other than the enrolled person (``identity_gap``), and
retargeting, where the performer is someone else on purpose and the tracker needs the
performer's own shape to read the expressions (``performer_model``).

With the poses and weights of a few tracked frames held, the landmarks are linear in a change
d alpha of the head model's identity coefficients (the same embedding and shrink as the
expressions, model.py): a ridge-regularized least squares over the frames (E_fea plus the
identity prior of the enrollment's coarse fit, ``|d alpha / sigma|^2``), alternated with re-solving
the frames. The size of the change, ``|d alpha / sigma|`` (RMS over the coefficients, in prior
standard deviations), says how far the footage's face is from the model's: an enrolled person
seen in their own footage needs almost none; another person needs about as much as two random
people differ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..face.metrics import EYE_CORNERS
from .model import TrackModel, make_model
from ..camera import pixels, projection_jacobian
from .solve import Solver

IDENTITY_FRAMES = 16  # frames (spread over the clip) the identity is fitted on
IDENTITY_PRIOR = 2e-3  # weight of |d alpha / sigma|^2 against E_fea summed over the frames (per frame)
IDENTITY_ROUNDS = 3


@dataclass
class IdentityFit:
    delta: np.ndarray  # (K,) identity change that explains the footage
    gap: float  # RMS of delta / sigma
    nme_before: float
    nme_after: float


def identity_landmark_basis(model: TrackModel) -> np.ndarray:
    """(468, 3, K) landmark motion per identity coefficient, shrunk as the model's landmarks."""
    from ..enroll.fit import landmark_basis

    E = np.moveaxis(landmark_basis(model.head)[1], 0, -1)
    s = model.head.landmark_shape_shrink
    if s is not None:
        E = E * (1.0 - s.astype(np.float64))[:, :, None]
    return E


def pick_frames(landmarks: list[np.ndarray], n: int = IDENTITY_FRAMES) -> list[np.ndarray]:
    """Up to n landmark sets spread evenly over the clip (frames without a face skipped)."""
    seen = [u for u in landmarks if u is not None and np.isfinite(u).all()]
    if len(seen) <= n:
        return seen
    return [seen[int(i)] for i in np.linspace(0, len(seen) - 1, n).round()]


def fit_identity(model: TrackModel, K: np.ndarray, landmarks: list[np.ndarray], rounds: int = IDENTITY_ROUNDS,
                 prior: float = IDENTITY_PRIOR) -> IdentityFit:
    """The identity change (head coefficients) that best explains ``landmarks`` (a few frames of
    one face, (468, 2) px each) with ``model``, each frame's pose and weights re-solved per round."""
    E = identity_landmark_basis(model)
    sigma = model.head.identity_sigma.astype(np.float64)
    nK = E.shape[2]
    delta = np.zeros(nK)
    trial = TrackModel(**{**model.__dict__})
    base0 = model.base.copy()
    before = after = float("nan")
    for rnd in range(rounds + 1):
        trial.base = base0 + E @ delta
        H = np.zeros((nK, nK))
        g = np.zeros(nK)
        res = []
        for u in landmarks:
            sol = Solver(trial, K).solve(u)  # each frame on its own (no temporal terms)
            res.append(sol.residual)
            if rnd == rounds:
                continue
            P = trial.landmarks(sol.w, sol.R, sol.t)
            X = P @ sol.R.T + sol.t
            scale = max(float(np.linalg.norm(u[EYE_CORNERS[0]] - u[EYE_CORNERS[1]])), 1.0)
            r = ((pixels(X, K) - u[:, :2]) / scale).reshape(-1)
            J = np.einsum("lij,ljn->lin", (projection_jacobian(X, K) / scale) @ sol.R, E).reshape(-1, nK)
            wt = np.repeat(model.weights, 2)
            H += (J * wt[:, None]).T @ J
            g += (J * wt[:, None]).T @ r
        if rnd == 0:
            before = float(np.mean(res))
        after = float(np.mean(res))
        if rnd == rounds:
            break
        lam = prior * len(landmarks) / sigma ** 2
        # solve for the total delta: (H + lam) d = H delta - g (the prior pulls delta itself to 0)
        delta = np.linalg.solve(H + np.diag(lam), H @ delta - g)
    return IdentityFit(delta, float(np.sqrt(np.mean((delta / sigma) ** 2))), before, after)


def performer_model(head, K: np.ndarray, landmarks: list[np.ndarray], rounds: int = IDENTITY_ROUNDS) -> tuple[TrackModel, IdentityFit]:
    """Retargeting: the tracking model of the performer in the footage (no enrollment): the template
    with the identity fitted from ``landmarks`` (the template's expressions on it)."""
    from .model import template_model

    tpl = template_model(head)
    fit = fit_identity(tpl, K, landmarks, rounds)
    neutral = head.shape(identity=fit.delta)
    return make_model(neutral, head.expression_deltas, head, source="performer (fitted from the footage)"), fit


# |d alpha / sigma| RMS above which the footage's face is not the enrolled person. Measured (bench
# track, 256 px renders): a clip of the enrolled synthetic subject on its own model 0.08, the template's
# clip on the template (no enrollment offsets) 0.16; the subject's clip (slider sigma 0.5 from the
# template) on the template 0.34
OTHER_PERSON_GAP = 0.25
# ... and above this share of the change the same frames ask of the template head: a weakly
# determined enrollment (one photo) leaves its own person's footage a gap of 0.35 (the demo's
# astronaut, 0.58 on the template: 0.60), while someone else asks about as much of the enrolled
# model as of the template or more (lp_d19 / lp_d6 on lp_d18's enrollment 0.38 / 0.51 against 0.37 /
# 0.32 on the template: 1.04 / 1.57; lp_d18 on lp_d6's 1.47; bench track's template clip on the
# synthetic subject 0.31 against 0.19: 1.6); lp_d18 on its own 0.15 (0.37)
OTHER_PERSON_SHARE = 0.8
MIN_FACE_FRAMES = 1


def face_landmarks(results: list) -> list[np.ndarray]:
    """The detected landmarks of the frames that saw a face."""
    return [r.landmarks.astype(np.float64) for r in results if np.isfinite(r.landmarks).all()]


def check_footage(results: list, model: TrackModel, K: np.ndarray, source: str, retarget: bool = False) -> IdentityFit | None:
    """Raise TrackError when the footage cannot make a take for ``model``: no face at all, or (without
    ``retarget``) the face is someone else's: most frames were followed as another person, or
    the identity the footage asks for is far from the enrolled one (``OTHER_PERSON_GAP``). The
    template head (no one enrolled) takes anyone's footage."""
    from .errors import TrackError

    faces = face_landmarks(results)
    if len(faces) < MIN_FACE_FRAMES:
        raise TrackError(f"{source}: no face found in any of its {len(results)} frames: pick footage that shows "
                         "the person's face (at least about an eighth of the picture)")
    if retarget or model.source == "template":  # retargeting, or no one enrolled (the template head)
        return None
    from .model import template_model

    other = sum(r.event == "other person" for r in results)
    frames = pick_frames(faces)
    fit = fit_identity(model, K, frames)
    far = fit.gap > OTHER_PERSON_GAP
    template_gap = fit_identity(template_model(model.head), K, frames).gap if far else float("nan")
    by_shape = far and fit.gap > OTHER_PERSON_SHARE * template_gap
    if other > 0.5 * len(faces) or by_shape:
        # how many frames: those followed as someone else, or all of them when the shape says so
        frames_else = len(faces) if by_shape else other
        shape = (f"the footage's face is {fit.gap:.2f} prior deviations from the enrolled one (the same person: "
                 f"below {OTHER_PERSON_GAP}, or below {OTHER_PERSON_SHARE} x the {template_gap:.2f} it is from the "
                 "template head)" if far else f"its face is {fit.gap:.2f} prior deviations from the enrolled one")
        raise TrackError(
            f"{source}: the face is not the enrolled person's ({model.source}) in {frames_else} of its {len(faces)} "
            f"frames with a face: {shape}, and {other} frames were followed as someone else. To drive this "
            "head with another performer, track with --retarget (in the Track panel: Performer: someone else)")
    return fit


def neutral_frame(results: list) -> int | None:
    """Index into ``results`` of the frame that best shows the performer's neutral look: among the
    valid frames, the least expression (the sum of its weights) plus how far the head is turned from
    the camera (its view direction's x and z in head axes; brows.enrollment_views likewise picks the
    most frontal view), or None without a valid frame."""
    best, score = None, float("inf")
    for i, r in enumerate(results):
        if not r.valid or not np.isfinite(r.landmarks).all():
            continue
        d = -np.asarray(r.rotation, np.float64).T @ np.asarray(r.translation, np.float64)
        d /= max(float(np.linalg.norm(d)), 1e-12)
        s = float(np.sum(r.weights)) + 2.0 * float(np.hypot(d[0], d[2]))
        if s < score:
            best, score = i, s
    return best


def retarget_brows(video, results: list, model: TrackModel, K: np.ndarray) -> list:
    """Retargeting's brows (track/brows.py): the performer has no enrollment and no texture to match
    the frames against, so the footage's own most neutral, most frontal frame (``neutral_frame``,
    posed by the re-solve) is the reference the other frames' six brow units are read against.
    ``video``: the footage the results were tracked from (read twice: to the reference frame, then
    from the first result's frame on). Returns the results with those units replaced (the reader
    restarted after a frame without a face and at a cut)."""
    import dataclasses
    import itertools

    from ..face import iter_video_frames
    from .brows import BrowReader

    if not results:
        return results

    def open_frames():
        return itertools.islice(iter_video_frames(video), results[0].index, None)

    k = neutral_frame(results)
    if k is None:
        return results
    first, ref = results[0].index, results[k]
    reader = None
    for j, rgb in enumerate(open_frames()):
        if first + j == ref.index:
            reader = BrowReader.from_frame(model, rgb, ref.rotation, ref.translation, K)
            break
    if reader is None:
        return results
    at = {r.index: i for i, r in enumerate(results)}
    out, last = list(results), None
    for j, rgb in enumerate(open_frames()):
        i = at.get(first + j)
        if i is None:
            break
        r = results[i]
        if not r.valid or not np.isfinite(r.landmarks).all():
            reader.reset()
            last = None
            continue
        if last is not None and (r.event == "cut" or r.index != last + 1):
            reader.reset()
        out[i] = dataclasses.replace(r, weights=reader.read(rgb, r.rotation, r.translation, K, r.weights).astype(np.float32))
        last = r.index
    return out


def retarget(video, results: list, head, K: np.ndarray) -> tuple[list, IdentityFit]:
    """Retargeting (``track --retarget``, Performer: Someone Else): the performer's model fitted from
    the footage's landmarks (``performer_model``), every frame re-solved with it, and the brows read
    against the footage's own neutral frame (``retarget_brows``). Returns the results and the fit."""
    from .pipeline import resolve_frames

    model, fit = performer_model(head, K, pick_frames(face_landmarks(results)))
    return retarget_brows(video, resolve_frames(results, model, K), model, K), fit
