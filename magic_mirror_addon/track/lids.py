"""Blinks from the image: each side's eyeBlink also read from the upper lid's skin, beside the lids' refit.

The lid refit (solve.Solver._eye_refit) reads a blink from the iris model's 16 lid points; where
those go wrong (the far eye of a turned head, a head pitched down) the image still shows the
upper lid's skin coming down over the eye, by up to 12.6 mm in the rig. The reader is
track/brows.py's on another grid: per side the cells of the subject's neutral that eyeBlink moves
(the upper lid and the skin above it; not those eyeSquint or the look units move by more than
brows.LID_MM, nor the scalp's), posed by the solved (R, t), moved by the other units' solved
weights, sampled in the frame and matched to the same reference (the enrollment's most frontal
view, or the texture) by Gauss-Newton over the unit's rig field U(c): F(c) = a Ref(c - T - U(c) w)
+ b. T, the pose's error there, is the brow patch's on the same side (BrowReader.shift, from cells
no lid unit moves), held: the lid's patch would otherwise take part of the blink as a shift. The
read is taken less the running median of its past reads (the take's own open eye), over GAIN (the
share of a blink it shows: 0.3-0.45 on the held-out clips), less a dead zone DEAD (other units'
small motion of the lid skin), and averaged with the refit's blink (SHARE: the image's weight) where
the refit shows some closing (GATE). A read the coarsest level rates no better than the open eye is
open (OPEN_CHECK). Chosen on held-out clips (magic_mirror_dev/track_heldout.py); the check and the gate
against false blinks on real footage (lp_d18: 9 blinks without them, 2 by eye; docs/method.md section 5).
"""

from __future__ import annotations

import cv2
import numpy as np

from . import brows as B

UNIT = "eyeBlink"
EXCLUDE = ("eyeSquint", "eyesLook")  # the cells these move by more than brows.LID_MM are left out
AREA = 0.3  # the grid spans the cells where the blink moves by more than this share of its largest ...
BELOW, ABOVE = 0.002, 0.004  # m: ... and this much below and above them
TAU = 0.0  # L1 threshold, weight units (the take's rest and the [0, 1] box keep a still eye open)
GAIN = 0.4  # the read over this, less DEAD (rescaled, clipped to [0, 1]), is averaged with the lid refit's blink
DEAD = 0.1  # (the brow raises, the jaw and the smiles move the upper lid's skin: false reads of 0.1-0.2)
SHARE = 0.8  # the image's share in that average
BASELINE_MIN, BASELINE_FRAMES = 15, 300
# a read whose coarsest level (the starts' and the basin's) does not match better than the open eye's is
# open: the finer levels can hold a second minimum the coarse one does not share (lp_d18's left lid read
# 0.73-0.86 on 20 open frames, reached from the 0.5 start or the last frame's read)
OPEN_CHECK = True
# the image counts only where the lid refit shows some closing (its blink above GATE): lp_d18's first
# frames read 0.2-0.4 from the image under a pucker's onset, the lid points open (docs/method.md section 5)
GATE = 0.0


def blink_units(names: list[str]) -> dict[str, int]:
    return {s: names.index(f"{UNIT}{s}") for s in B.SIDES}


class BlinkReader:
    """Per frame: the two eyeBlink weights with the image's read (``read``), given the frame's solved
    pose and weights and the brow reader's patch translations (``BrowReader.shift``). ``reset`` at a cut."""

    def __init__(self, model, texture: np.ndarray | None, views=()):
        names = list(model.expression_names)
        self.units = blink_units(names)
        gray = B.reference_gray(texture)
        V = model.neutral.astype(np.float64)
        D = model.deltas.astype(np.float64)
        self.sides: dict[str, B._Side] = {}
        for side, k in self.units.items():
            mm = np.linalg.norm(D[k], axis=1)
            area = mm > AREA * mm.max()
            sign = 1.0 if side == "Left" else -1.0
            xs = sign * V[area, 0]
            x_range = sorted((sign * xs.min(), sign * xs.max()))
            z_range = (float(V[area, 2].min()) - BELOW, float(V[area, 2].max()) + ABOVE)
            self.sides[side] = B._Side(model, gray, [k], x_range, z_range, views, exclude=EXCLUDE)
        self.reset()

    def reset(self) -> None:
        self.last = {s: 0.0 for s in self.sides}
        self.reads: list[np.ndarray] = []

    def solve_side(self, gray, side: B._Side, R, t, K, w, T: np.ndarray) -> float | None:
        """The side's blink as the image shows it (unboxed rest not yet taken off), or None unseen."""
        f_img, mask, vis = B.sample_patch(gray, side, R, t, K, w)
        if vis.mean() < B.MIN_VISIBLE:
            return None
        r, c = side.rows[vis], side.cols[vis]
        Ux, Uy = side.Ux[vis][:, 0], side.Uy[vis][:, 0]
        ri, ci = r.astype(int), c.astype(int)
        f0 = B._blur(f_img, mask, B.LEVELS[0])[ri, ci].astype(np.float64)
        f0 -= f0.mean()
        starts = np.array([[self.last[k]] for k in (self._key(side),)] + [[0.0], [0.5], [1.0]])
        costs = B.BrowReader._mismatch(side.levels[0], f0, r, c, Ux[:, None], Uy[:, None], T, starts)
        x = float(starts[int(np.argmin(costs)), 0])
        for sigma, level, steps in zip(B.LEVELS, side.levels, B.ITERATIONS):
            f = B._blur(f_img, mask, sigma)[ri, ci].astype(np.float64)
            f -= f.mean()
            for _ in range(steps):
                mx = (c - T[0] - Ux * x).astype(np.float32)[None]
                my = (r - T[1] - Uy * x).astype(np.float32)[None]
                s3 = cv2.remap(level, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0].astype(np.float64)
                rs0 = s3[:, 0] - s3[:, 0].mean()
                a = max(float(f @ rs0) / max(float(rs0 @ rs0), 1e-9), 1e-3)  # photometric gain
                res = f - a * rs0
                j = -a * (s3[:, 1] * Ux + s3[:, 2] * Uy)  # d model / d w
                h = float(j @ j)
                if h <= 1e-12:
                    break
                # Gauss-Newton on the one weight, boxed: min 1/2 h (x - x0)^2 - (j.res)(x - x0) + TAU h x
                x = float(np.clip(x + (float(j @ res) - TAU * h) / h, 0.0, 1.0))
        if OPEN_CHECK and x > 0.0:  # the coarsest level must prefer the read to the open eye (OPEN_CHECK)
            c0, cx = B.BrowReader._mismatch(side.levels[0], f0, r, c, Ux[:, None], Uy[:, None], T, np.array([[0.0], [x]]))
            if cx >= c0:
                x = 0.0
        return x

    def _key(self, side: B._Side) -> str:
        return next(k for k, s in self.sides.items() if s is side)

    def read(self, rgb: np.ndarray, R, t, K, w, shifts: dict[str, np.ndarray]) -> np.ndarray:
        """(46,) ``w`` with the two blinks the mean of the refit's and the image's (SHARE) where the
        refit's is above GATE, the refit's alone elsewhere."""
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
        w = np.asarray(w, np.float64)
        for key, side in self.sides.items():
            v = self.solve_side(gray, side, R, t, K, w, np.asarray(shifts.get(key, np.zeros(2)), np.float64))
            self.last[key] = self.last[key] if v is None else v
        keys = list(self.sides)
        vals = np.array([self.last[s] for s in keys])
        self.reads.append(vals.copy())
        del self.reads[:-BASELINE_FRAMES]
        if len(self.reads) >= BASELINE_MIN:
            vals = vals - np.median(np.array(self.reads), 0)
        img = np.clip((vals / GAIN - DEAD) / (1.0 - DEAD), 0.0, 1.0)
        out = w.copy()
        ks = [self.units[s] for s in keys]
        out[ks] = np.where(w[ks] > GATE, (1.0 - SHARE) * w[ks] + SHARE * img, w[ks])
        return out
