"""The per-frame tracking energy (paper, "Face Tracking"), solved causally from the past frames only.

    E_tracking = E_fea + mu_flow E_flow + mu_spa ||w||_1 + mu_sm ||w(k-2) - 2 w(k-1) + w(k)||^2   (tracking)

E_fea (``feature_alignment``): the 468 detected landmarks u_i against the model's landmarks
Pi(R F_i(w) + t), each residual divided by the detected eye-corner distance (so the energy is in
NME units whatever the resolution), weighted per landmark by the head model's landmark stability
and by a Huber weight (occlusions by a hand or a microphone become outliers instead of dragging
the fit). E_flow (``eq:optical_flow``): extra 2D targets for mesh points, from the optical flow
between the subject's texture rendered at the previous pose and the frame (flow.py); they enter
the same least squares with weight mu_flow (the targets together weigh as much as half the
landmarks at mu_flow 1). ||w||_1 (``eq:sparse``) is linear because the weights
are boxed to [0, 1].

Solver, as in the paper: the rigid pose first (Gauss-Newton on the rotation vector and t, with the
previous frame's weights), then the weights with the pose fixed (the reprojection linearized at the
current weights; the bounded L1 + smoothing problem is a 46-variable box QP solved by warm-started
coordinate descent, i.e. the shooting method), alternated ``outer`` times.

Constants in our units. The paper's (mu_spa 10, mu_sm 0.001, mu_flow 1) were set for E_fea in
squared pixels over 68 landmarks; ours is in squared eye-corner distances over 468 landmarks, a
factor (468 / 68) / IOD_px^2 ~ 7e-4 for a ~100 px eye distance: mu_spa 10 -> ~7e-3. MU_SPA and
MU_SM below were chosen on the synthetic performances and real footage; the measurements, and
what was tried and not used, are in docs/tracking_history.md. The L1 threshold of a unit,
mu_spa / (2 |dE_fea/dw_k|^2), keeps the eye and brow units (about 2 for the blinks, 30-600 for
the brows at MU_SPA 8e-2) at 0 in this solve (the smiles' is set in weight units instead, UNIT_TAU); the blinks are then refitted on the lid points alone (``_eye_refit``), and funnel
and jawOpen on the lip points (``_mouth_refit``; docs/method.md section 5 says why and what else was
measured).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import pixels, projection_jacobian
from ..face.metrics import EYE_CORNERS
from .model import TrackModel

# E_spa: 3e-2 until the blinks were fused and E_spa's gain scale floored (below); then, on bench
# track's strong performance, 3e-2 / 5e-2 / 8e-2 / 1e-1: weight MAE 1.23 / 1.06 / 0.98 / 0.95 x
# all-zero (the false jawForward, mouthRight, mouthClose, mouthPress gone at 8e-2), jawOpen
# 0.86/0.82 -> 0.87/0.79, smiles 0.81/0.67, 0.78/0.78 -> 0.77/0.61, 0.92/1.04; mouthPucker and
# mouthFunnel (slopes 0.19 and 0.08 at 3e-2) no longer cross it
MU_SPA = 8e-2
# E_sm's weight: at 0.1 the smiles (whose curvature in E_fea is small) lagged their onsets by 2
# frames (bench track: a smile of 0.63 / 0.90 / 1.00 read 0.13 / 0.42 / 0.72). Chosen on the
# held-out clips (track_heldout.py; the template's held-out performance: weight MAE x all-zero,
# smileLeft corr / slope; the still face's non-eye mean) and real footage (5 lp clips, 120 frames,
# each on its own enrollment: mean jitter of the face vertices, mm / frame^2): 0.1: 0.880, 0.82 /
# 0.87, 0.0017, 0.205; 0.05: 0.870, 0.87 / 1.04, 0.0017, 0.213; 0.03: 0.870, 0.89 / 1.09, 0.0017,
# 0.217; 0.01: 0.870, 0.90 / 1.07, 0.0017, 0.225; reprojection NME unchanged (1.88 % mean of the
# clips' medians)
MU_SM = 0.05
MU_FLOW = 1.0
HUBER = 0.04  # residuals above 4 % of the eye-corner distance are down-weighted (Huber)
OUTLIER = 0.10  # a landmark this far off counts as occluded
OCCLUDED_FRACTION = 0.12  # a frame with more occluded landmarks than this is flagged
FLAG_NME = 0.05  # a frame whose reprojection NME is above this is flagged
RIDGE = 1e-6  # keeps the weight QP strictly convex
EYE_REFIT_UNITS: tuple[str, ...] = ("eyeBlink",)  # refitted on the lids alone (Solver._eye_refit)
EYE_TAU = 0.1  # their L1 threshold there, in weight units
# The two blinks are fused there (an L1 weight on eyeBlinkLeft - eyeBlinkRight with a threshold of
# EYE_FUSE weight units): one eye closing alone needs that much more evidence than both together.
# On bench track's strong performance the lids of one eye read as closing at some head poses (right
# eye: 0.3-0.6 at yaw -25..+9 and pitch -10, with the left open); fused at 0.2 (MU_SPA 8e-2):
# eyeBlinkRight corr 0.57 -> 0.76, MAE 0.111 -> 0.051 (all-zero 0.041), eyeBlinkLeft 0.82 -> 0.81,
# slopes 0.70-0.71 (0.15: corr 0.84 / 0.72, weight MAE 1.00 x all-zero; 0.25: 0.79 / 0.79, slopes
# 0.68 / 0.70, 0.98; 0.4 at MU_SPA 3e-2: 0.74 / 0.79, the one-eyed blinks flattened). On lp_d19 a
# one-eyed close peaks at 0.56 / 0.50 / 0.44 at fuse 0.15 / 0.2 / 0.25
EYE_FUSE = 0.2
# The take's own open lids (Solver._eye_refit): the lid refit's unboxed least-squares blinks of the
# last EYE_REST_FRAMES frames (once EYE_REST_MIN are seen), their EYE_REST_QUANTILE quantile per eye
# (floored at 0: only lids that sit lower than the model's), is this person's open eye as this camera
# sees it, and the blinks are read from there. Chosen on held-out clips (magic_mirror_dev/
# track_heldout.py), NOT on bench track's clip: held-out subject 1 (its own enrollment) performing
# held-out performance 1 and holding a still face (the eye units' mean: bench track's still_face row),
# and the template performing held-out performance 2; eyeBlinkLeft / Right corr / slope. Without the
# rest: subject 0.38 / 0.80, 0.51 / 1.14 (blink MAE 0.37 / 0.29: its lids read as closing 0.3-0.9,
# with the pose); still face 0.085 (its blinks 0.34 mean); template 0.90 / 0.50, 0.69 / 0.35. With it
# (120 frames, median, floored, 5 frames before a rest): subject 0.64 / 0.85, 0.86 / 1.41 (MAE 0.065 /
# 0.071); still face 0.019; template unchanged. Over 30 / 60 frames the still face's blinks were the
# same (0.072-0.073 mean, unfloored); quantile 0.3: 0.17-0.20; 0.6: 0.046; 15 frames before a rest:
# 0.115 (the first frames read the offset). Unfloored, real footage's lids (more open than the
# model's) read as closing: lp_d18 2 extra blinks, its blinks' mean 0.024 -> 0.126; floored none.
# EYE_GAIN, the lids' response to a blink relative to the tracking basis's, stays 1: below 1 the
# template's slopes rose (0.7: 0.85 / 0.63; 0.5 with tau 0.25: 1.08 / 0.81) but the subject's
# right blink overshot (0.85: slope 1.50) and the still face rose (0.5: 0.041); tau 0.15 / 0.2 at gain 1:
# subject 0.67 / 0.81, 0.89 / 1.37 and 0.70 / 0.77, 0.92 / 1.31, template slopes 0.42 / 0.29 and
# 0.35 / 0.24: tau stays 0.1.
EYE_REST_FRAMES = 120
EYE_REST_QUANTILE = 0.5
EYE_REST_MIN = 5
EYE_GAIN = 1.0
# E_spa's per-unit scale (the detector gain, Solver.__init__) floored here: the units the detector
# barely moves (mouthClose 0.39, the frowns 0.36-0.38, brows 0.14-0.37) otherwise get an L1 weight
# so low that they absorb the other units' misfit (mouthClose 0.07 weight MAE with all-zero truth):
# at 0.6, mouthClose 0.072 -> 0.040, weight MAE 1.29 -> 1.23 x all-zero; at 1 the smiles' slopes
# fell back to 0.42-0.52
GAIN_FLOOR = 0.6
# Units whose L1 weight is set per frame to tau x their curvature in E_fea, so that their threshold is
# tau weight units whatever the pose (under mu_spa x gain the smiles' was 0.14-0.21, varying with the
# view). tau chosen on a held-out still face (magic_mirror_dev/track_heldout.py, subject 1, 60
# neutral frames, yaw +-30): smiles' mean / max weight 0.020 / 0.23 under mu_spa, 0.074 / 0.35 at
# tau 0.1, 0.037 / 0.26 at 0.15, 0.013 / 0.16 at 0.2, 0 at 0.3; and on the template performing a
# held-out strong performance (track_heldout.heldout_template_clip(2); smileLeft, smileRight corr /
# slope, weight MAE x all-zero): mu_spa 0.77 / 0.70, 0.57 / 0.19, 0.948; tau 0.1 0.81 / 1.21,
# 0.61 / 0.42, 0.981; 0.15 0.81 / 1.06, 0.61 / 0.30, 0.943; 0.2 0.82 / 0.83, 0.64 / 0.22, 0.931. On bench track's strong performance
# (smileLeft, smileRight corr / slope; weight MAE x all-zero): mu_spa 0.77 / 0.61, 0.92 / 1.04, 0.986;
# tau 0.1 0.87 / 0.80, 0.91 / 1.10, 0.984; 0.15 0.82 / 0.72, 0.94 / 1.04, 0.972; 0.2 0.77 / 0.61,
# 0.95 / 0.91, 0.975; 0.3 slopes 0.33 / 0.34. Not for the other units: jawOpen's threshold is 0.03
# already (tau 0.3 gave it slope 0.01); funnel at 0.1 reached corr 0.75-0.78 at slope 0.22-0.35 (read
# as pucker + jawOpen); pucker at 0.08-0.2 corr 0.21-0.29; the brows and squints carry no landmark
# signal to let through (docs/method.md section 5)
# mouthLeft / mouthRight likewise at 0.2, against a mouthRight the whole-face solve put on still faces
# at 25-30 degrees of yaw (never performed; chosen on the same held-out clips, with the lip refit):
# the still face's mouthRight mean / max 0.021 / 0.25 -> 0.002 / 0.04 (0.1: 0.077 / 0.35; 0.3: 0),
# the held-out performance's weight MAE 0.881 -> 0.880x all-zero (0.1: 0.901). On the tracking
# model's own landmarks a mouthRight of 0.6 alone then reads 0.20-0.28 (0.12-0.20 under mu_spa),
# a mouthLeft 0.03-0.16 (0.10-0.16), smileLeft taking up to 0.22 of it
UNIT_TAU: dict[str, float] = {"mouthSmileLeft": 0.2, "mouthSmileRight": 0.2, "mouthLeft": 0.2, "mouthRight": 0.2}
# Refitted after the whole-face solve on the 40 lip points alone (Solver._mouth_refit), the other
# units held, each with an L1 threshold in weight units: funnel, which the whole face reads as pucker
# + jawOpen and whose threshold there (0.44) it never crosses, and jawOpen beside it (with jawOpen
# held, funnel took the jaw's misfit: corr 0.30 on the held-out clip at funnel 0.2). Chosen on
# held-out clips (magic_mirror_dev/track_heldout.py; the template performing held-out performance 2,
# and subject 1's still face), funnel / jawOpen tau -> funnel corr / slope, jawOpen corr / slope,
# weight MAE x all-zero, the still face's funnel mean / max: none: 0 / 0, 0.91 / 1.00, 0.931;
# 0.2 / 0.03: 0.30 / 0.01, 0.92 / 1.11, 0.950, 0.012 / 0.24; 0.15 / 0.1: 0.84 / 0.35, 0.95 / 1.07,
# 0.890, 0.032 / 0.55; 0.2 / 0.1: 0.94 / 0.24, 0.95 / 1.07, 0.881, 0.026 / 0.50; 0.25 / 0.15:
# 0.93 / 0.25, 0.95 / 0.99, 0.867, 0.021 / 0.45 (the held-out best, but on bench track jawOpen's
# slope 0.60 against 0.72 at 0.2 / 0.1: this choice looked at the bench). Funnel's slope stays 0.2-0.5 whatever the
# thresholds (and with the L1 term dropped on the active units: the relaxed lasso, 0.23-0.40):
# the lip points show part of a funnel as jawOpen. Not pucker: on the lip points alone it read up to
# 1.0 on the still face at every threshold up to 0.3 (0.6 at 0.5) and correlated 0.0-0.3 with the
# truth; its landmark motion (mouth width -0.03 eye-corner distances per unit, MediaPipe's lip
# depth +0.015) is under the still face's pose-driven spread of the same measures (0.011 / 0.004),
# and the lip depth from MediaPipe's z, after the model's own, correlated 0.06 with the pucker
MOUTH_TAU: dict[str, float] = {"mouthFunnel": 0.2, "jawOpen": 0.1}


@dataclass
class Params:
    mu_spa: float = MU_SPA
    mu_sm: float = MU_SM
    mu_flow: float = MU_FLOW
    outer: int = 2  # pose / weights alternations (the paper: 3; warm-started: MAE 0.0400 vs 0.0392, 2/3 of the time)
    pose_iterations: int = 1  # Gauss-Newton steps per alternation (2 measured no better)
    sweeps: int = 12  # projected Newton iterations at most per weight solve
    huber: float = HUBER
    eye_tau: float = EYE_TAU  # > 0: the blinks refitted on the lids (_eye_refit), L1 threshold in weight units
    gain_floor: float = GAIN_FLOOR  # E_spa's per-unit scale is max(detector gain, this)
    eye_fuse: float = EYE_FUSE  # the refit's L1 threshold on eyeBlinkLeft - eyeBlinkRight, weight units
    unit_tau: dict | None = None  # {unit: L1 threshold in weight units} overriding mu_spa for those units (None: UNIT_TAU)
    mouth_tau: dict | None = None  # {unit: L1 threshold} of the lip-point refit (_mouth_refit; None: MOUTH_TAU, {}: off)
    eye_rest_frames: int = EYE_REST_FRAMES  # > 0: the blinks read against the take's own open lids (_eye_refit)
    eye_rest_quantile: float = EYE_REST_QUANTILE  # that rest: this quantile of the past frames' unboxed blinks
    eye_rest_open: bool = True  # only lids that sit lower than the model's are read from their rest
    eye_gain: float = EYE_GAIN  # the lids' response to a blink, relative to the tracking basis's
    eye_rest_min: int = EYE_REST_MIN  # past frames needed before there is a rest (before: the model's own open lids)


@dataclass
class Solution:
    R: np.ndarray  # (3, 3) head -> camera
    t: np.ndarray  # (3,)
    w: np.ndarray  # (46,) float64 in [0, 1]
    residual: float  # landmark reprojection NME (fraction)
    occluded: float  # fraction of landmarks beyond OUTLIER
    projected: np.ndarray  # (468, 2) model landmarks in the image


@dataclass
class Targets:
    """Extra 2D targets (E_flow): mesh points p(w) = a + b w with image targets u and weights."""

    a: np.ndarray  # (n, 3)
    b: np.ndarray  # (n, 3, 46)
    u: np.ndarray  # (n, 2) px
    weight: np.ndarray  # (n,)


def _huber(r: np.ndarray, c: float) -> np.ndarray:
    n = np.linalg.norm(r, axis=1)
    return np.where(n <= c, 1.0, c / np.maximum(n, 1e-12))


def _skew_rows(a: np.ndarray) -> np.ndarray:
    """(n, 3, 3) matrices -[a]x: d(R P)/d(delta) for R <- exp([delta]x) R."""
    S = np.zeros((len(a), 3, 3))
    S[:, 0, 1], S[:, 0, 2] = a[:, 2], -a[:, 1]
    S[:, 1, 0], S[:, 1, 2] = -a[:, 2], a[:, 0]
    S[:, 2, 0], S[:, 2, 1] = a[:, 1], -a[:, 0]
    return S


def initial_pose(points: np.ndarray, u: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pose from scratch (first frame, after a loss): OpenCV's SQPnP on the landmarks."""
    ok, rvec, tvec = cv2.solvePnP(points.astype(np.float64), u.astype(np.float64), K.astype(np.float64), None,
                                  flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(points.astype(np.float64), u.astype(np.float64), K.astype(np.float64), None,
                                      flags=cv2.SOLVEPNP_EPNP)
    R = cv2.Rodrigues(rvec)[0]
    t = tvec.reshape(3)
    if t[2] <= 0:  # the mirror solution behind the camera
        t = -t
    return R, t


class Solver:
    """Solves one frame after another (call ``reset`` at a cut or after a loss)."""

    def __init__(self, model: TrackModel, K: np.ndarray, params: Params | None = None):
        self.model = model
        self.K = np.asarray(K, np.float64)
        self.params = params or Params()
        self.n = len(model.expression_names)
        from ..face.iris import EYE_CONTOUR_INDICES, LIDS

        names = list(model.expression_names)
        self.eye_units = np.array([n.startswith(EYE_REFIT_UNITS) for n in names])
        eye_lm = np.zeros(468, bool)
        eye_lm[np.concatenate([np.array(i[:LIDS]) for i in EYE_CONTOUR_INDICES])] = True
        self.eye_rows = np.repeat(eye_lm, 2)
        # E_spa in the detector's units: with the basis scaled by a unit's detector gain g_k, mu_spa g_k
        # hides the same landmark displacement as mu_spa did on the geometric basis (the threshold in
        # weight units grows by 1/g_k, as the weights do). Measured on bench track's strong performance:
        # smile slopes 0.37 / 0.41 -> 0.65 / 0.66, pucker 0.01 -> 0.37 (mu_spa g_k^2: 0.79 / 0.84 and
        # 0.49, but false mouthFrown / mouthClose of 0.1-0.14 on still frames)
        gain = model.unit_gain if model.unit_gain is not None else np.ones(self.n)
        self.mu_spa = self.params.mu_spa * np.maximum(np.asarray(gain, np.float64), self.params.gain_floor)
        taus = UNIT_TAU if self.params.unit_tau is None else self.params.unit_tau
        self.tau = np.array([taus.get(n, 0.0) for n in names], np.float64)
        self.tau_units = self.tau > 0
        from ..head.landmark_groups import LIPS_INNER, LIPS_OUTER

        mouth = MOUTH_TAU if self.params.mouth_tau is None else self.params.mouth_tau
        self.mouth_units = np.array([n in mouth for n in names])
        self.mouth_tau = np.array([mouth[n] for n in names if n in mouth], np.float64)
        lips = np.zeros(468, bool)
        lips[list(LIPS_OUTER) + list(LIPS_INNER)] = True
        self.mouth_rows = np.repeat(lips, 2)
        self.reset()

    def reset(self) -> None:
        self.prev: Solution | None = None
        self.history: list[np.ndarray] = []  # last two solved weights, newest last
        self.lid_history: list[np.ndarray] = []  # the lid refit's unboxed blinks, newest last (_eye_refit)
        self._lids: np.ndarray | None = None

    def solve(self, u: np.ndarray, targets: Targets | None = None, init: Solution | None = None,
              commit: bool = True) -> Solution:
        """Pose and weights for detected landmarks ``u`` (468, 2) px on this frame, starting from
        ``init`` (default: the previous frame). ``commit=False`` leaves the solver's past as it was
        (a trial solve)."""
        p = self.params
        m = self.model
        u = np.asarray(u[:, :2], np.float64)
        scale = max(float(np.linalg.norm(u[EYE_CORNERS[0]] - u[EYE_CORNERS[1]])), 1.0)
        w = self.history[-1].copy() if self.history else np.zeros(self.n)
        start = init if init is not None else self.prev
        if start is None:
            R, t = initial_pose(m.landmarks(w, np.eye(3)), u, self.K)
        else:
            R, t = start.R.copy(), start.t.copy()
            if init is not None:
                w = init.w.copy()
        b = m.basis
        lw = m.weights.copy()
        if targets is not None and len(targets.u):
            b = np.concatenate([b, targets.b])
            u_all = np.concatenate([u, targets.u])
            lw = np.concatenate([lw, p.mu_flow * targets.weight])
        else:
            u_all = u
        n_lm = len(u)
        robust = np.ones(len(u_all))
        b32 = b.astype(np.float32)
        for _ in range(p.outer):
            a = m.base + m.head.landmark_view_offsets(R, t)  # where the detector puts them from this view
            if targets is not None and len(targets.u):
                a = np.concatenate([a, targets.a])
            P = a + b @ w
            for _ in range(p.pose_iterations):
                R, t, robust = self._pose_step(P, u_all, R, t, lw, scale, robust)
            w = self._weights(P, b32, u_all, R, t, w, lw * robust, scale)
        X = (a[:n_lm] + b[:n_lm] @ w) @ R.T + t
        proj = pixels(X, self.K)
        err = np.linalg.norm(proj - u, axis=1) / scale
        sol = Solution(R, t, w, float(err.mean()), float((err > OUTLIER).mean()), proj)
        if commit:
            self.commit(sol)
        return sol

    def commit(self, sol: Solution) -> None:
        """Make ``sol`` this frame's result (the next frame starts from it and smooths toward it)."""
        self.prev = sol
        self.history = (self.history + [sol.w])[-2:]
        if self._lids is not None:
            self.lid_history = (self.lid_history + [self._lids])[-max(self.params.eye_rest_frames - 1, 1):]
            self._lids = None

    def _pose_step(self, P, u, R, t, lw, scale, robust):
        a = P @ R.T
        X = a + t
        r = (pixels(X, self.K) - u) / scale
        robust = _huber(r, self.params.huber)
        Jp = projection_jacobian(X, self.K) / scale  # (n, 2, 3)
        # d r / d delta for R <- exp([delta]x) R: row v of Jp times -[a]x is cross(a, v)
        J = np.concatenate([np.cross(a[:, None, :], Jp), Jp], axis=2).reshape(-1, 6)  # (2n, 6)
        wt = np.repeat(lw * robust, 2)
        Jw = J * wt[:, None]
        H = Jw.T @ J
        g = Jw.T @ r.reshape(-1)
        H[np.diag_indices(6)] *= 1.0 + 1e-3
        d = -np.linalg.solve(H + 1e-9 * np.eye(6), g)
        R = cv2.Rodrigues(d[:3])[0] @ R
        return R, t + d[3:], robust

    def _weights(self, P, b, u, R, t, w0, lw, scale) -> np.ndarray:
        """The weight step at the current pose; P = the model points at w0, b (n, 3, 46) float32
        (the Jacobian and its normal matrix in single precision: half the time, ample accuracy)."""
        p = self.params
        X = P @ R.T + t
        r0 = ((pixels(X, self.K) - u) / scale).reshape(-1)
        JR = ((projection_jacobian(X, self.K) / scale) @ R).astype(np.float32)  # (n, 2, 3)
        J = np.empty((len(X), 2, self.n), np.float32)
        for i in range(2):  # (n, 2, 46) = JR (n, 2, 3) x b (n, 3, 46), as 3 broadcast products
            J[:, i] = JR[:, i, 0:1] * b[:, 0] + JR[:, i, 1:2] * b[:, 1] + JR[:, i, 2:3] * b[:, 2]
        J = J.reshape(-1, self.n)
        sw = np.repeat(lw, 2).astype(np.float32)
        Jw = J * sw[:, None]
        H = 2.0 * (Jw.T @ J).astype(np.float64)
        c = (r0 - J @ w0).astype(np.float32)
        mu = self.mu_spa
        if self.tau_units.any():  # these units' L1 weight set so that their threshold is tau weight units
            mu = mu.copy()
            mu[self.tau_units] = self.tau[self.tau_units] * np.diag(H)[self.tau_units]
        g = 2.0 * (Jw.T @ c).astype(np.float64) + mu
        if len(self.history) == 2 and p.mu_sm > 0:  # E_sm: w(k) near 2 w(k-1) - w(k-2)
            pred = 2.0 * self.history[-1] - self.history[-2]
            H[np.diag_indices(self.n)] += 2.0 * p.mu_sm
            g -= 2.0 * p.mu_sm * pred
        H[np.diag_indices(self.n)] += RIDGE
        w = box_qp(H, g, w0, p.sweeps)
        if p.eye_tau > 0:
            w = self._eye_refit(J, c, sw, w)
        if self.mouth_units.any():
            w = self._mouth_refit(J, c, sw, w)
        return w

    def _refit_problem(self, J, c, sw, w, row_mask, S, gain: float = 1.0):
        """The QP of units S on the residual rows ``row_mask`` (of the landmarks) alone, the other
        units held at w, their response scaled by ``gain``: (H, g without the L1 term)."""
        rows = np.zeros(len(J), bool)
        rows[:len(row_mask)] = row_mask
        Jr = J[rows].astype(np.float64)
        swr = sw[rows].astype(np.float64)
        cr = c[rows].astype(np.float64) + Jr[:, ~S] @ w[~S]
        A = Jr[:, S] * gain
        H = 2.0 * (A * swr[:, None]).T @ A
        return H, 2.0 * (A * swr[:, None]).T @ cr

    def _mouth_refit(self, J, c, sw, w) -> np.ndarray:
        """Funnel and jawOpen again, on the 40 lip points alone, the other units held (as the blinks
        on the lids, _eye_refit): on the whole face funnel's motion is explained as pucker + jawOpen
        and never crosses its threshold. Each unit's L1 weight is set so that its threshold is
        MOUTH_TAU weight units."""
        S = self.mouth_units
        H, g = self._refit_problem(J, c, sw, w, self.mouth_rows, S)
        g = g + self.mouth_tau * np.diag(H)
        H[np.diag_indices(len(H))] += RIDGE
        out = w.copy()
        out[S] = box_qp(H, g, w[S], self.params.sweeps)
        return out

    def _eye_refit(self, J, c, sw, w) -> np.ndarray:
        """The blinks again, on the 16 lid points of each eye alone (from the iris model, face/iris.py),
        the other units held: on the whole face a blink moves 28 of 936 residuals, and the other
        units' small misfits elsewhere (and the halo and brow points, which the detector barely
        moves in a blink) drown it under any L1 weight that keeps a still face still. Here each
        unit's L1 weight is set so that its threshold is ``eye_tau`` weight units (mu_k = eye_tau x
        its curvature). The blinks are read from the take's own open lids (EYE_REST_*: the running
        median of this refit's unboxed blinks, committed frames only) with the lids' response scaled
        by ``eye_gain``."""
        S = self.eye_units
        H, g = self._refit_problem(J, c, sw, w, self.eye_rows, S, self.params.eye_gain)
        H[np.diag_indices(len(H))] += RIDGE
        p = self.params
        if p.eye_rest_frames > 0:
            # the take's own open lids: the unboxed least-squares blinks of the past frames (a blink is
            # short, so their median is this person's open eye as this camera sees it); the
            # blinks are read from there (the minimizer shifted by it)
            z = -np.linalg.solve(H, g)
            self._lids = z  # this frame's, kept by commit()
            if len(self.lid_history) >= p.eye_rest_min:
                rest = np.quantile(np.array(self.lid_history + [z]), p.eye_rest_quantile, axis=0)
                if p.eye_rest_open:
                    rest = np.maximum(rest, 0.0)
                g = g + H @ rest
        g = g + p.eye_tau * np.diag(H)
        out = w.copy()
        if self.params.eye_fuse > 0 and len(H) == 2:
            out[S] = fused_pair_qp(H, g, self.params.eye_fuse * 0.5 * (H[0, 0] + H[1, 1]), w[S], self.params.sweeps)
        else:
            out[S] = box_qp(H, g, w[S], self.params.sweeps)
        return out


def fused_pair_qp(H: np.ndarray, g: np.ndarray, mu: float, w0: np.ndarray, iterations: int = 12) -> np.ndarray:
    """min 1/2 w'Hw + g'w + mu |w_0 - w_1| over 0 <= w <= 1 for two weights (the fused lasso of a
    left/right pair): convex, so its minimum is that of the smooth problem of one side of the line
    w_0 = w_1 when that lands on its side, else on the line."""
    def f(x):
        return 0.5 * x @ H @ x + g @ x + mu * abs(x[0] - x[1])

    one = np.ones(2)
    s = float(np.clip(-(one @ g) / max(one @ H @ one, 1e-12), 0.0, 1.0))
    best = np.array([s, s])
    for sign in (1.0, -1.0):
        x = box_qp(H, g + mu * sign * np.array([1.0, -1.0]), w0, iterations)
        if sign * (x[0] - x[1]) >= 0.0 and f(x) < f(best):
            best = x
    return best


def box_qp(H: np.ndarray, g: np.ndarray, w0: np.ndarray, iterations: int = 12) -> np.ndarray:
    """min 1/2 w'Hw + g'w over 0 <= w <= 1, warm-started at w0: projected Newton steps on the free
    weights (those not held at a bound by their gradient), a few sweeps of coordinate descent
    (the shooting method) to settle, exact for this small strictly convex problem."""
    w = np.clip(w0, 0.0, 1.0).astype(np.float64)
    for _ in range(iterations):
        G = H @ w + g
        free = ~(((w <= 0.0) & (G > 0)) | ((w >= 1.0) & (G < 0)))
        if not free.any():
            break
        d = np.zeros_like(w)
        d[free] = -np.linalg.solve(H[np.ix_(free, free)], G[free])
        new = np.clip(w + d, 0.0, 1.0)
        if 0.5 * new @ H @ new + g @ new > 0.5 * w @ H @ w + g @ w:  # the clipped step went uphill
            new = coordinate_descent(H, g, w, 2)
        if np.max(np.abs(new - w)) < 1e-6:
            w = new
            break
        w = new
    return w


def coordinate_descent(H: np.ndarray, g: np.ndarray, w0: np.ndarray, sweeps: int, tol: float = 1e-4) -> np.ndarray:
    """min 1/2 w'Hw + g'w over 0 <= w <= 1, warm-started at w0 (the shooting method: each weight in
    turn set to its exact clipped minimizer)."""
    w = np.clip(w0, 0.0, 1.0).astype(np.float64)
    Hw = H @ w
    diag = np.diag(H).copy()
    Hcols = [H[:, k] for k in range(len(w))]
    wl = w.tolist()
    for _ in range(sweeps):
        biggest = 0.0
        for k in range(len(wl)):
            new = wl[k] - (Hw[k] + g[k]) / diag[k]
            new = 0.0 if new < 0.0 else (1.0 if new > 1.0 else new)
            d = new - wl[k]
            if d != 0.0:
                Hw += d * Hcols[k]
                wl[k] = new
                biggest = max(biggest, abs(d))
        if biggest < tol:
            break
    return np.array(wl)


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (degrees) of the rotation between two rotation matrices."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
