"""mouthPucker from the image: the lips' skin read against the subject's own look, as the brows are.

MediaPipe's lip landmarks do not show a pucker (refitted on them it read up to 1.0 on a still face
and correlated 0.0-0.3 with the truth, docs/method.md section 5), but the image of the lips does:
a pucker draws the lips' skin in toward the middle (3 mm frontal on the template) and forward. The
reader is track/brows.py's on one more grid: the cells of the subject's neutral that mouthPucker
moves (more than AREA of its largest motion), posed by the solved (R, t), moved by the other units'
solved weights, sampled in the frame and matched to the same reference (the enrollment's most
frontal view, or the texture) by Gauss-Newton over the unit's frontal rig field U(c):
F(c) = a Ref(c - T - U(c) w) + b, T the pose's error over the mouth (free, with brows.py's prior
about its running median, or held at the brow patches' mean: SHIFT). The read is taken less the
running median of its past reads (the take's own rest), over GAIN (the share of a pucker it shows),
less a dead zone DEAD, and replaces the solve's pucker. Chosen on held-out clips only
(magic_mirror_dev/track_heldout.py; docs/method.md section 5). Off by default
(pipeline.PUCKER_FROM_IMAGE): on bench track's subject and held-out subject 1 it read false puckers
at a turned head (the enrolled lips' misfit), raising the weight MAE.
"""

from __future__ import annotations

import cv2
import numpy as np

from . import brows as B

UNITS = ("mouthPucker",)  # read from the image (the first is the output)
AREA = 0.5  # the grid spans the cells where the pucker moves by more than this share of its largest
PAD = 0.002  # m: ... and this much beyond them
SHIFT = "free"  # "free": T solved with the weights (brows.py's prior); "held": the brow patches' mean
TAU = 0.15  # L1 threshold, weight units (as brows.TAU; at 0 the still face read a mean 0.10)
GAIN = 0.6  # the read over this (the share of a pucker it shows: slopes 0.4-0.8 at GAIN 1), ...
DEAD = 0.2  # ... less this dead zone (the still face's remaining reads), rescaled and clipped to [0, 1]
BASELINE_MIN, BASELINE_FRAMES = 15, 300
HOLD = 1e6  # the held translation's prior (a share of its data curvature)
# the pucker read on each half of the mouth apart (two fields, one T), the smaller kept: a pucker draws
# both halves in; a turned head's misfit of the enrolled lips reads as one half's (subject 1's still face:
# 0.20 -> 0.10 mean, the template's held-out corr 0.73 -> 0.87)
SPLIT = True


class PuckerReader:
    """Per frame: ``w`` with mouthPucker from the image (``read``), given the frame's solved pose and
    weights and the brow reader's patch translations. ``reset`` at a cut."""

    def __init__(self, model, texture: np.ndarray | None, views=()):
        names = list(model.expression_names)
        self.units = [names.index(u) for u in UNITS]
        gray = B.reference_gray(texture)
        V = model.neutral.astype(np.float64)
        D = model.deltas.astype(np.float64)
        mm = np.linalg.norm(D[self.units[0]], axis=1)
        area = mm > AREA * mm.max()
        x_range = (float(V[area, 0].min()) - PAD, float(V[area, 0].max()) + PAD)
        z_range = (float(V[area, 2].min()) - PAD, float(V[area, 2].max()) + PAD)
        self.side = B._Side(model, gray, self.units, x_range, z_range, views, exclude=("eyeBlink",))
        side = self.side
        if SPLIT and len(self.units) == 1:  # two fields: the subject's left half's motion, the right's
            left = (side.a[:, 0] > 0)[:, None]
            side.Ux = np.ascontiguousarray(np.concatenate([side.Ux * left, side.Ux * ~left], 1))
            side.Uy = np.ascontiguousarray(np.concatenate([side.Uy * left, side.Uy * ~left], 1))
        self.m = side.Ux.shape[1]
        self.reset()

    def reset(self) -> None:
        self.last = np.zeros(self.m)
        self.shift = np.zeros(2)
        self.shifts: list[np.ndarray] = []
        self.reads: list[float] = []
        self.raw: list[float] = []  # the reads as made (for measuring)

    def solve(self, gray, R, t, K, w, T_held: np.ndarray | None) -> np.ndarray | None:
        """(len(UNITS),) the weights as the image shows them (the take's rest not yet taken off)."""
        side = self.side
        f_img, mask, vis = B.sample_patch(gray, side, R, t, K, w)
        if vis.mean() < B.MIN_VISIBLE:
            return None
        r, c = side.rows[vis], side.cols[vis]
        Ux, Uy = side.Ux[vis], side.Uy[vis]
        ri, ci = r.astype(int), c.astype(int)
        T0 = np.median(np.array(self.shifts), 0) if self.shifts else np.zeros(2)
        held = T_held is not None
        if held:
            T0 = np.asarray(T_held, np.float64)
        T = T0.copy() if held else self.shift.copy()
        m = self.m
        f0 = B._blur(f_img, mask, B.LEVELS[0])[ri, ci].astype(np.float64)
        f0 -= f0.mean()
        starts = np.concatenate([self.last[None], np.concatenate([np.eye(m) * v for v in (0.0, 0.5, 1.0)])])
        costs = B.BrowReader._mismatch(side.levels[0], f0, r, c, Ux, Uy, T0, starts)
        best = int(np.argmin(costs))
        wb = starts[best].copy()
        if best > 0:
            T = T0.copy()
        for sigma, level, steps in zip(B.LEVELS, side.levels, B.ITERATIONS):
            f = B._blur(f_img, mask, sigma)[ri, ci].astype(np.float64)
            f -= f.mean()
            for _ in range(steps):
                mx = (c - T[0] - Ux @ wb).astype(np.float32)[None]
                my = (r - T[1] - Uy @ wb).astype(np.float32)[None]
                s3 = cv2.remap(level, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0].astype(np.float64)
                rs0 = s3[:, 0] - s3[:, 0].mean()
                a = max(float(f @ rs0) / max(float(rs0 @ rs0), 1e-9), 1e-3)  # photometric gain
                res = f - a * rs0
                ex, ey = -a * s3[:, 1], -a * s3[:, 2]
                J = np.concatenate([ex[:, None], ey[:, None], ex[:, None] * Ux + ey[:, None] * Uy], 1)
                Hm = J.T @ J
                p0 = np.concatenate([T, wb])
                Hp = Hm.copy()
                prior = (HOLD if held else B.T_PRIOR) * np.diag(Hm)[:2]
                Hp[[0, 1], [0, 1]] += prior
                q = J.T @ res + Hm @ p0
                q[:2] += prior * T0
                q[2:] -= TAU * np.diag(Hm)[2:]
                p = B._box_solve(Hp, q, p0)
                T, wb = p[:2], p[2:]
        if not held:
            self.shift = T
            self.shifts.append(T.copy())
            del self.shifts[:-B.T_FRAMES]
        return wb

    def read(self, rgb: np.ndarray, R, t, K, w, shifts: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """(46,) ``w`` with mouthPucker the image's read, less the take's rest, over GAIN."""
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
        w = np.asarray(w, np.float64)
        T_held = None
        if SHIFT == "held" and shifts:
            T_held = np.mean([np.asarray(v, np.float64) for v in shifts.values()], 0)
        v = self.solve(gray, R, t, K, w, T_held)
        if v is not None:
            self.last = v
        x = float(self.last.min()) if SPLIT else float(self.last[0])
        self.raw.append(x)
        self.reads.append(x)
        del self.reads[:-BASELINE_FRAMES]
        if len(self.reads) >= BASELINE_MIN:
            x -= float(np.median(self.reads))
        out = w.copy()
        out[self.units[0]] = np.clip((x / GAIN - DEAD) / (1.0 - DEAD), 0.0, 1.0)
        return out
