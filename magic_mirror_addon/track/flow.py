"""E_flow (paper, ``eq:optical_flow``): the subject's texture rendered at the previous frame's pose,
compared with the frame by optical flow, gives 2D targets for mesh points.

The paper compares texture gradients with frame gradients at the projected surface points, which
makes the term insensitive to lighting. We linearize it the usual way: render the texture (gray)
at the previous pose and weights with the numpy rasterizer, high-pass and contrast-normalize both
the render and the frame around the face (so only local gradients count, as in the paper), and
track surface sample points from the render into the frame with pyramidal Lucas-Kanade
(forward-backward checked). Where a point lands is a 2D target for that mesh point; the solver
adds these to the landmark residuals with weight mu_flow (solve.Targets).
"""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import pixels
from ..mesh.rig import evaluate_rig
from ..texture.raster import rasterize
from .model import TrackModel
from .solve import Solution, Targets

SAMPLES = 300  # face-region surface points tracked per frame
WINDOW = 13  # Lucas-Kanade window (px)
LEVELS = 2
FB_MAX = 1.0  # forward-backward error (px) above which a track is dropped
HIGHPASS_SIGMA = 3.0  # px at the tracking scale
TRACK_SIZE = 160  # the face is tracked in a crop resampled to about this size
DEPTH_TOL = 0.004  # m: a sample is visible when it is this close to the z-buffer


def _normalized(gray: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """High-passed, locally contrast-normalized uint8 image (gradients only, lighting removed)."""
    g = gray.astype(np.float32)
    hp = g - cv2.GaussianBlur(g, (0, 0), HIGHPASS_SIGMA)
    energy = np.sqrt(cv2.GaussianBlur(hp * hp, (0, 0), 2 * HIGHPASS_SIGMA)) + 2.0
    out = np.clip(128 + 40 * hp / energy, 0, 255)
    if mask is not None:
        out[~mask] = 128
    return out.astype(np.uint8)


class FlowTerm:
    """Per-subject precomputation (face triangles, sample points, the gray texture) and the per-frame
    targets."""

    def __init__(self, model: TrackModel, texture: np.ndarray, samples: int = SAMPLES):
        head = model.head
        none = np.zeros(len(head.vertices), bool)
        face = head.groups["face"] | head.groups.get("eyes", none) | head.groups.get("nose", none) \
            | head.groups.get("mouth", none)
        tri_mask = face[head.triangles].all(1)
        self.model = model
        self.triangles = head.triangles[tri_mask]
        self.triangle_uv = head.triangle_uv[tri_mask]
        self.uv = head.uv.astype(np.float64)
        verts = np.unique(self.triangles)
        rng = np.random.default_rng(0)
        self.samples = np.sort(rng.choice(verts, min(samples, len(verts)), replace=False))
        self.used = verts  # vertices the render needs
        tex = texture if texture.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(texture), cv2.COLOR_RGB2GRAY)
        self.texture = tex.astype(np.float32)
        self.deltas_used = model.deltas[:, self.used].astype(np.float64)
        self.neutral_used = model.neutral[self.used].astype(np.float64)
        self.index = np.full(len(head.vertices), -1, np.int64)
        self.index[self.used] = np.arange(len(self.used))
        self.sample_a = model.neutral[self.samples].astype(np.float64)
        self.sample_b = np.transpose(model.deltas[:, self.samples].astype(np.float64), (1, 2, 0))  # (n, 3, 46)

    def render(self, prev: Solution, K: np.ndarray, box: tuple[int, int, int, int], scale: float):
        """Gray render of the face at ``prev`` in the crop ``box`` (x0, y0, x1, y1) resampled by
        ``scale``; returns (image, mask, z-buffer, projected used vertices in crop px, camera z)."""
        V = evaluate_rig(self.neutral_used, self.deltas_used, prev.w)
        X = V @ prev.R.T + prev.t
        px = pixels(X, K)
        cx = (px - np.array(box[:2], float)) * scale
        w = int(round((box[2] - box[0]) * scale))
        h = int(round((box[3] - box[1]) * scale))
        tri = self.index[self.triangles]
        r = rasterize(cx[tri], w, h, depth=X[tri, 2], cull_back_faces=True)
        mask = r.triangle >= 0
        t = r.triangle[mask]
        b = r.barycentric[mask].astype(np.float64)
        uv = np.einsum("nk,nkc->nc", b, self.uv[self.triangle_uv[t]])
        size = self.texture.shape[0]
        mx = np.full((h, w), -1.0, np.float32)
        my = np.full((h, w), -1.0, np.float32)
        mx[mask] = uv[:, 0] * self.texture.shape[1] - 0.5
        my[mask] = (1.0 - uv[:, 1]) * size - 0.5
        img = cv2.remap(self.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return img, mask, r.depth, cx, X[:, 2]

    def targets(self, rgb: np.ndarray, prev: Solution, K: np.ndarray) -> Targets | None:
        """2D targets for the sample points on this frame, or None when too few could be tracked."""
        lm = prev.projected
        x0, y0 = lm.min(0) - 0.15 * (lm.max(0) - lm.min(0))
        x1, y1 = lm.max(0) + 0.15 * (lm.max(0) - lm.min(0))
        H, W = rgb.shape[:2]
        box = (int(max(x0, 0)), int(max(y0, 0)), int(min(x1, W - 1)) + 1, int(min(y1, H - 1)) + 1)
        if box[2] - box[0] < 16 or box[3] - box[1] < 16:
            return None
        scale = TRACK_SIZE / max(box[2] - box[0], box[3] - box[1])
        img, mask, depth, cx, z = self.render(prev, K, box, scale)
        h, w = img.shape
        crop = rgb[box[1]:box[3], box[0]:box[2]]
        gray = cv2.cvtColor(np.ascontiguousarray(crop), cv2.COLOR_RGB2GRAY)
        gray = cv2.resize(gray, (w, h), interpolation=cv2.INTER_AREA)
        a = _normalized(img, mask)
        f = _normalized(gray)
        idx = self.index[self.samples]
        p = cx[idx]
        ix = np.clip(np.round(p[:, 0]).astype(int), 0, w - 1)
        iy = np.clip(np.round(p[:, 1]).astype(int), 0, h - 1)
        inside = (p[:, 0] >= 2) & (p[:, 0] < w - 2) & (p[:, 1] >= 2) & (p[:, 1] < h - 2)
        visible = inside & mask[iy, ix] & (z[idx] <= depth[iy, ix] + DEPTH_TOL)
        if visible.sum() < 20:
            return None
        pts = p[visible].astype(np.float32).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
        fwd, st1, _ = cv2.calcOpticalFlowPyrLK(a, f, pts, None, winSize=(WINDOW, WINDOW), maxLevel=LEVELS, criteria=crit)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(f, a, fwd, None, winSize=(WINDOW, WINDOW), maxLevel=LEVELS, criteria=crit)
        ok = (st1.ravel() == 1) & (st2.ravel() == 1) & (np.linalg.norm((back - pts).reshape(-1, 2), axis=1) < FB_MAX)
        if ok.sum() < 20:
            return None
        sel = np.flatnonzero(visible)[ok]
        u = fwd.reshape(-1, 2)[ok] / scale + np.array(box[:2], float)
        # each target counts as much as a landmark, the set as much as the 468 landmarks together
        weight = np.full(len(sel), 468.0 / max(len(sel), 1) * 0.5)
        return Targets(self.sample_a[sel], self.sample_b[sel], u.astype(np.float64), weight)
