"""Brows from the image: each side's brow units read from the frame's texture, not the landmarks.

MediaPipe's brow landmarks barely move when a brow does (a full browOuterUp moves them 0.15-0.75 px
at 256 px against 0.2-0.4 px of detector noise, docs/method.md section 5), but the brow's hair
band in the image moves with it. Per side the reader keeps a frontal grid of points ON the
subject's neutral surface (an orthographic rasterization of the neutral seen from the front,
CELL mm cells, from the glabella to the temple and from the eye corners to the forehead). Per
frame the grid, posed by the tracked (R, t) and moved by the other units' solved weights, is
projected into the frame and sampled: a frontalized patch of the brow in head millimetres,
whatever the head's pose. The same grid sampled in the enrollment's most frontal neutral view
(``enrollment_views``), or in the subject's texture (its UVs) for a model without one, is the
neutral reference.

On the frontal grid a brow unit k moves the surface by its own field U_k(c) (the rig's deltas,
frontal x and z, per unit weight), and the tracked pose's error moves the whole patch by about a
translation T (on bench renders the tracked pose put the brow 1-3 px off where the true pose
does: the detector's brow landmarks are that far off, and the pose follows them). So the frame
patch F and the reference Ref satisfy F(c) = a Ref(c - T - sum_k w_k U_k(c)) + b (gain and
offset: shading, exposure), solved per side for T and (browDown, browInnerUp, browOuterUp) by
Gauss-Newton on the high-passed gray values (Lucas-Kanade with a deformation basis), coarse to
fine, the weights boxed to [0, 1] with an L1 weight that makes their threshold TAU weight units
(as the lids' refit, solve.Solver._eye_refit). The cells the lids move are left out (a blink the
solve misreads would move them), so T is pinned by the parts no brow unit moves. Each weight is
then read less the running median of its past reads (the take's own rest), and T's deviation from
its running median (the pose's error around the eye) moves the eyeballs for the gaze
(``eye_offsets``, track/eyes.py). docs/method.md section 5 has the measurements.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import pixels
from ..mesh.geometry import vertex_normals
from ..texture.raster import rasterize

CELL = 0.0013  # m: grid cell on the neutral's frontal projection
MARGIN = 0.006  # m: the reference reaches this far beyond the grid (the largest displacement read)
MOVED = 0.3  # a vertex belongs to a unit's area where its motion is above this share of the unit's largest
LID_MM = 3.0  # grid cells a lid unit (blink, squint, wide, look) moves by more than this are not used
VIEW_BLUR = 1.0  # px: Gaussian sigma on a reference view (the enrollment's, or a frame of the footage)
FACING = 0.25  # cosine between the surface normal and the view ray below which a grid point is not used
TAU = 0.15  # L1 threshold, weight units
LEVELS = tuple(s / (CELL * 1000) for s in (3.6, 1.8, 0.9))  # Gaussian blur (cells; mm in the tuple), coarse to fine
ITERATIONS = (2, 1, 1)  # Gauss-Newton steps per level
HIGHPASS = 4.8 / (CELL * 1000)  # cells (4.8 mm): Gaussian sigma removed from both patches (shading)
T_MAX = 7.2 / (CELL * 1000)  # cells (7.2 mm): the largest patch translation (pose error) searched
MIN_VISIBLE = 0.5  # a side with less of its grid facing the camera is not read (held)
# the translation's prior: its curvature as a share of its data curvature, about the running median
# of the side's past translations (the take's own offset between the reference and the frames)
T_PRIOR = 0.5
T_FRAMES = 300
Z_BELOW, Z_ABOVE = 0.004, 0.001  # m: the grid from below the eye corners to just above the raises' areas
START_STEPS = (0.5, 1.0)  # the single-unit starts tried (weight units)
EDGE = 0.006  # m: grid cells nearer than this to a vertex outside the face (hairline, scalp) are not used
# the take's own rest: each brow weight less the running median of its past reads (over BASELINE_FRAMES,
# once BASELINE_MIN are seen): a constant offset between the reference and the footage (lit or
# posed otherwise) is not a raise held through the take; brows rest most of a take
BASELINE_MIN, BASELINE_FRAMES = 15, 300
EVERY = 2  # each side is read every EVERY frames, the sides taking turns (held in between) ...
# ... unless its last read had a brow weight above ACTIVE: then every frame (a brow moving; on held-out
# subject 1 browInnerUpRight's slope 0.37 -> 0.51, browOuterUpLeft's corr 0.54 -> 0.65, docs/method.md 5)
ACTIVE = 0.05
SIDES = ("Left", "Right")  # the subject's left (+X) and right
LID_UNITS = ("eyeBlink", "eyeSquint", "eyeWide", "eyesLook")


def enrollment_views(model) -> list:
    """The enrollment's most frontal neutral view as [(gray float32, K, R, t)] (the brows' reference:
    the person's own look, lit as photographed; the texture blends several views, and the mean of
    all views' frontalized patches was blurred by their pose errors), or [] for a model without an
    enrollment folder (the template: its texture is the reference)."""
    from pathlib import Path

    folder = Path(model.source) if model.source else None
    if folder is None or not (folder / "enrollment.npz").is_file():
        return []
    from ..enroll import load_enrollment
    from ..errors import MagicMirrorError
    from ..face import read_image

    try:
        e = load_enrollment(folder)
        if not e.view_paths or len(e.view_paths) != len(e.cameras):
            return []
        k = int(np.argmax([abs(float(np.asarray(c.R)[2, 1])) for c in e.cameras]))  # optical axis along the head's Y
        gray = cv2.cvtColor(read_image(e.view_paths[k]), cv2.COLOR_RGB2GRAY).astype(np.float32)
    except (OSError, ValueError, MagicMirrorError):
        return []
    cam = e.cameras[k]
    return [(cv2.GaussianBlur(gray, (0, 0), VIEW_BLUR), np.asarray(cam.K, np.float64), np.asarray(cam.R, np.float64),
             np.asarray(cam.t, np.float64))]


def reference_gray(texture: np.ndarray | None) -> np.ndarray:
    """The texture as the readers' float32 grey reference; no texture: a flat grey, the reference
    wherever no enrollment view sees the patch."""
    if texture is None:
        return np.full((8, 8), 128.0, np.float32)
    gray = texture if texture.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(texture), cv2.COLOR_RGB2GRAY)
    return gray.astype(np.float32)


def brow_units(names: list[str]) -> dict[str, list[int]]:
    """{side: [browDown, browInnerUp, browOuterUp] indices} (the units this reader measures)."""
    return {s: [names.index(f"browDown{s}"), names.index(f"browInnerUp{s}"), names.index(f"browOuterUp{s}")]
            for s in SIDES}


def _highpass(img: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """The patch minus its local mean (normalized convolution over the valid cells)."""
    m = mask.astype(np.float32)
    v = np.where(mask, img, 0.0).astype(np.float32)
    num = cv2.GaussianBlur(v, (0, 0), sigma)
    den = cv2.GaussianBlur(m, (0, 0), sigma) + 1e-6
    return np.where(mask, img - num / den, 0.0).astype(np.float32)


def _box_solve(H: np.ndarray, q: np.ndarray, p0: np.ndarray) -> np.ndarray:
    """argmin 1/2 p'Hp - q'p with p[2:] (the weights) in [0, 1] and |p[:2]| <= T_MAX: the free
    solve, then the variables out of their box held at the bound and the rest solved again
    (active set; exact once no free variable leaves its box, at most 4 rounds here)."""
    n = len(q)
    lo = np.array([-T_MAX, -T_MAX] + [0.0] * (n - 2))
    hi = np.array([T_MAX, T_MAX] + [1.0] * (n - 2))
    H = H + 1e-9 * np.trace(H) * np.eye(n)
    p = np.linalg.solve(H, q)
    if ((p >= lo) & (p <= hi)).all():  # the usual case: nothing at a bound
        return p
    fixed = (p < lo) | (p > hi)  # held at the bound they crossed, the rest solved again
    p = np.clip(p, lo, hi)
    for _ in range(4):
        free = ~fixed
        fi, xi = np.flatnonzero(free), np.flatnonzero(fixed)
        if not len(fi):
            break
        rhs = q[fi] - H[fi][:, xi] @ p[xi]
        p[fi] = np.linalg.solve(H[fi][:, fi], rhs)
        out = free & ((p < lo) | (p > hi))
        if not out.any():
            break
        p = np.clip(p, lo, hi)
        fixed |= out
    # a held weight whose gradient pulls it back inside is released once
    g = H @ p - q
    release = fixed & (((p <= lo) & (g < 0)) | ((p >= hi) & (g > 0)))
    if release.any():
        fi, xi = np.flatnonzero(~fixed | release), np.flatnonzero(fixed & ~release)
        p[fi] = np.linalg.solve(H[fi][:, fi], q[fi] - H[fi][:, xi] @ p[xi])
    return np.clip(p, lo, hi)


def _blur(img: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    m = mask.astype(np.float32)
    num = cv2.GaussianBlur(np.where(mask, img, 0.0).astype(np.float32), (0, 0), sigma)
    den = cv2.GaussianBlur(m, (0, 0), sigma) + 1e-6
    return (num / den).astype(np.float32)


class _Side:
    """One side's grid: cells on the neutral surface, their rig motion, the reference pyramid."""

    def __init__(self, model, gray_tex, units, x_range, z_range, views=(), exclude=LID_UNITS):
        head = model.head
        V = model.neutral.astype(np.float64)
        D = model.deltas.astype(np.float64)
        names = list(model.expression_names)
        face = head.groups["face"] | head.groups.get("eyes", np.zeros(len(V), bool))
        keep = face[head.triangles].all(1)
        tri, tri_uv = head.triangles[keep], head.triangle_uv[keep]
        m = int(np.ceil(MARGIN / CELL))
        x0, x1 = x_range[0] - MARGIN, x_range[1] + MARGIN
        z0, z1 = z_range[0] - MARGIN, z_range[1] + MARGIN
        W, H = int(np.ceil((x1 - x0) / CELL)), int(np.ceil((z1 - z0) / CELL))
        corners = np.stack([(V[tri, 0] - x0) / CELL - 0.5, (z1 - V[tri, 2]) / CELL - 0.5], -1)
        depth = V[tri, 1] - V[:, 1].min() + 0.1  # the face looks toward -Y: the front is the smallest y
        r = rasterize(corners, W, H, depth=depth, perspective=False)
        ok = r.triangle >= 0
        t_img, bary = r.triangle, r.barycentric.astype(np.float64)
        # the reference on the extended grid: the texture at the cells' UVs
        uv = np.zeros((H, W, 2))
        uv[ok] = np.einsum("nk,nkc->nc", bary[ok], head.uv[tri_uv[t_img[ok]]])
        mx = (uv[..., 0] * gray_tex.shape[1] - 0.5).astype(np.float32)
        my = ((1.0 - uv[..., 1]) * gray_tex.shape[0] - 0.5).astype(np.float32)
        ref = cv2.remap(gray_tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ref = _highpass(ref, ok, HIGHPASS)
        if views:  # the enrollment's own neutral views, frontalized on the same grid
            ref = self._view_reference(V, tri, t_img, bary, ok, views, ref)
        self.levels = []
        for s in LEVELS:
            b = _blur(ref, ok, s)
            gy, gx = np.gradient(b)
            self.levels.append(np.ascontiguousarray(np.stack([b, gx, gy], -1).astype(np.float32)))  # one remap reads all three
        # the core grid (the cells read in the frame): inside the margin, on the surface, not on the lids
        core = np.zeros((H, W), bool)
        core[m:H - m, m:W - m] = True
        core &= ok
        lid = [k for k, n in enumerate(names) if n.startswith(exclude)]  # (track/lids.py: not the blink's own)
        cells = np.flatnonzero(core.ravel())
        tc = t_img.ravel()[cells]
        bc = bary.reshape(-1, 3)[cells]
        lid_motion = np.einsum("nk,enkc->enc", bc, D[lid][:, tri[tc]])
        use = np.linalg.norm(lid_motion, axis=2).max(0) * 1000.0 < LID_MM
        # away from the face's edge (hairline, scalp, ears: their look is not the texture's)
        from scipy.spatial import cKDTree

        inner = head.groups["face"] | head.groups.get("eyes", np.zeros(len(V), bool)) | head.groups.get("nose", np.zeros(len(V), bool))
        if (~inner).any():
            P = np.einsum("nk,nkc->nc", bc, V[tri[tc]])
            use &= cKDTree(V[~inner]).query(P)[0] > EDGE
        cells, tc, bc = cells[use], tc[use], bc[use]
        self.shape = (H, W)
        self.rows, self.cols = (cells // W).astype(np.float32), (cells % W).astype(np.float32)
        self.a = np.einsum("nk,nkc->nc", bc, V[tri[tc]])
        others = np.ones(len(names), bool)
        others[units] = False
        self.others = np.flatnonzero(others)
        self.b = np.ascontiguousarray(np.einsum("nk,enkc->nce", bc, D[self.others][:, tri[tc]]))  # (n, 3, k)
        nrm = vertex_normals(V, head.triangles)
        nrm = np.einsum("nk,nkc->nc", bc, nrm[tri[tc]])
        self.normals = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        # each brow unit's field on the grid, in cells per unit weight: (col, row) = (x, -z) / CELL
        mot = np.einsum("nk,enkc->nec", bc, D[units][:, tri[tc]])  # (n, 3 units, 3)
        self.U = np.stack([mot[:, :, 0], -mot[:, :, 2]], -1) / CELL  # (n, 3, 2)
        self.Ux, self.Uy = np.ascontiguousarray(self.U[:, :, 0]), np.ascontiguousarray(self.U[:, :, 1])
        self.units = list(units)


    @staticmethod
    def _view_reference(V, tri, t_img, bary, ok, views, fallback):
        """The mean of the views' high-passed frontalized patches (each cell over the views that
        face it), the texture's where no view does."""
        H, W = ok.shape
        cells = np.flatnonzero(ok.ravel())
        bc = bary.reshape(-1, 3)[cells]
        vt = tri[t_img.ravel()[cells]]
        P = np.einsum("nk,nkc->nc", bc, V[vt])
        e1, e2 = V[vt[:, 1]] - V[vt[:, 0]], V[vt[:, 2]] - V[vt[:, 0]]
        nrm = np.cross(e1, e2)
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        acc = np.zeros((H, W), np.float32)
        cnt = np.zeros((H, W), np.float32)
        for gray, K, R, t in views:
            X = P @ R.T + t
            ray = -X / np.linalg.norm(X, axis=1, keepdims=True)
            vis = ((nrm @ R.T) * ray).sum(1) > FACING
            p = pixels(X, K).astype(np.float32)
            mx = np.full((H, W), -1.0, np.float32)
            my = np.full((H, W), -1.0, np.float32)
            mx.ravel()[cells], my.ravel()[cells] = p[:, 0], p[:, 1]
            mask = np.zeros((H, W), bool)
            mask.ravel()[cells] = vis
            patch = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            hp = _highpass(patch, mask, HIGHPASS)
            acc += np.where(mask, hp, 0.0)
            cnt += mask
        return np.where(cnt > 0, acc / np.maximum(cnt, 1), fallback).astype(np.float32)


def sample_patch(gray, side: _Side, R, t, K, w):
    """The side's grid sampled in the frame at the posed (R, t, w) surface, high-passed -> (patch,
    mask of the seen cells, seen points); shared by the brow, blink and pucker readers."""
    X = (side.a + side.b @ w[side.others]) @ R.T + t
    ray = -X / np.linalg.norm(X, axis=1, keepdims=True)
    vis = ((side.normals @ R.T) * ray).sum(1) > FACING
    p = pixels(X, K).astype(np.float32)
    H, W = side.shape
    mx = np.full((H, W), -1.0, np.float32)
    my = np.full((H, W), -1.0, np.float32)
    r, c = side.rows.astype(int), side.cols.astype(int)
    mx[r, c], my[r, c] = p[:, 0], p[:, 1]
    mask = np.zeros((H, W), bool)
    mask[r, c] = vis
    patch = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return _highpass(patch, mask, HIGHPASS), mask, vis


class BrowReader:
    """Per frame: the six brow weights from the image (``read``), given the frame's solved pose and
    weights. ``reset`` at a cut."""

    def __init__(self, model, texture: np.ndarray | None, views=()):
        """``views``: the enrollment's neutral views as (gray float32, K, R, t) (the reference then is
        theirs, the texture's only where none sees the brow); ``texture`` None: the views alone."""
        names = list(model.expression_names)
        self.units = brow_units(names)
        self.brow_index = np.array([k for ks in self.units.values() for k in ks])
        self.n = len(names)
        gray = reference_gray(texture)
        V = model.neutral.astype(np.float64)
        D = model.deltas.astype(np.float64)
        lm = model.head.landmarks(model.neutral).astype(np.float64)
        self.sides: dict[str, _Side] = {}
        for side, ks in self.units.items():
            area = np.zeros(len(V), bool)
            for k in ks[1:]:  # the raises' areas (browDown's reaches up the forehead)
                mm = np.linalg.norm(D[k], axis=1)
                area |= mm > MOVED * mm.max()
            sign = 1.0 if side == "Left" else -1.0
            corners = lm[[362, 263]] if side == "Left" else lm[[133, 33]]
            xs = sign * V[area, 0]
            x_range = sorted((sign * 0.004, sign * (xs.max() + 0.004)))
            z_range = (float(corners[:, 2].min()) - Z_BELOW, float(V[area, 2].max()) + Z_ABOVE)
            self.sides[side] = _Side(model, gray, ks, x_range, z_range, views)
        self.reset()

    def reset(self) -> None:
        self.last = np.zeros(self.n)
        self.frame = 0
        self.shift = {s: np.zeros(2) for s in self.sides}
        self.shifts: dict[str, list[np.ndarray]] = {s: [] for s in self.sides}
        self.reads: list[np.ndarray] = []  # the brow weights as read, for the take's rest (BASELINE_*)

    def solve_side(self, gray, side: _Side, R, t, K, w, key: str) -> np.ndarray | None:
        """(3,) the side's (browDown, browInnerUp, browOuterUp), or None when it is not seen."""
        f_img, mask, vis = sample_patch(gray, side, R, t, K, w)
        if vis.mean() < MIN_VISIBLE:
            return None
        r, c = side.rows[vis], side.cols[vis]
        Ux, Uy = side.Ux[vis], side.Uy[vis]
        T = self.shift[key].copy()
        past = self.shifts[key]
        T0 = np.median(np.array(past), 0) if past else np.zeros(2)
        wb = self.last[side.units].copy()
        # the start: the last frame's, or one unit alone at a third, two thirds or all of its range,
        # whichever the coarsest level matches best (Gauss-Newton's basin is about that level's blur)
        ri, ci = r.astype(int), c.astype(int)
        f0 = _blur(f_img, mask, LEVELS[0])[ri, ci].astype(np.float64)
        f0 -= f0.mean()
        m = len(side.units)
        starts = np.concatenate([wb[None], np.concatenate([np.eye(m) * v for v in START_STEPS])])
        costs = self._mismatch(side.levels[0], f0, r, c, Ux, Uy, T0, starts)
        best = int(np.argmin(costs))
        wb = starts[best].copy()
        if best > 0:
            T = T0.copy()
        for sigma, level, steps in zip(LEVELS, side.levels, ITERATIONS):
            f = _blur(f_img, mask, sigma)[ri, ci].astype(np.float64)
            f -= f.mean()
            for _ in range(steps):
                mx = (c - T[0] - Ux @ wb).astype(np.float32)[None]  # the displaced cells (col, row)
                my = (r - T[1] - Uy @ wb).astype(np.float32)[None]
                s3 = cv2.remap(level, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0].astype(np.float64)
                rs, ex, ey = s3[:, 0], s3[:, 1], s3[:, 2]
                mu = rs.mean()
                rs0 = rs - mu
                a = float(f @ rs0) / max(float(rs0 @ rs0), 1e-9)  # photometric gain (the offset: the means)
                a = max(a, 1e-3)
                res = f - a * rs0
                # d model / d displacement = -a grad Ref; displacement = T + U w
                ex *= -a
                ey *= -a
                J = np.concatenate([ex[:, None], ey[:, None], ex[:, None] * Ux + ey[:, None] * Uy], 1)  # (n, 5)
                Hm = J.T @ J
                p0 = np.concatenate([T, wb])
                # + L1 on the weights (threshold TAU weight units) and the translation's prior about T0
                Hp = Hm.copy()
                prior = T_PRIOR * np.diag(Hm)[:2]
                Hp[[0, 1], [0, 1]] += prior
                q = J.T @ res + Hm @ p0
                q[:2] += prior * T0
                q[2:] -= TAU * np.diag(Hm)[2:]
                p = _box_solve(Hp, q, p0)
                T, wb = p[:2], p[2:]
        self.shift[key] = T
        past.append(T.copy())
        del past[:-T_FRAMES]
        return wb

    @staticmethod
    def _mismatch(level, f, r, c, Ux, Uy, T, W) -> np.ndarray:
        """(len(W),) 1 - NCC of the frame's cells and the reference displaced by T + U w, for each
        row w of W (one remap for all)."""
        mx = (c[None] - T[0] - W @ Ux.T).astype(np.float32)
        my = (r[None] - T[1] - W @ Uy.T).astype(np.float32)
        rs = cv2.remap(level, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[..., 0].astype(np.float64)
        rs -= rs.mean(1, keepdims=True)
        return 1.0 - (rs @ f) / (np.sqrt(float(f @ f) * (rs * rs).sum(1)) + 1e-12)

    @classmethod
    def from_frame(cls, model, rgb: np.ndarray, R, t, K) -> "BrowReader":
        """A reader whose reference is a frame of the footage itself at its solved pose (a model
        without a texture, e.g. the performer of ``track --retarget``): the brows are read relative
        to that frame, which should hold them at rest. Blurred as ``enrollment_views`` blurs the
        enrollment's view (unblurred, the test clip's right inner raise read 0.15-0.18 instead of 0.38)."""
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
        return cls(model, None, [(cv2.GaussianBlur(gray, (0, 0), VIEW_BLUR), np.asarray(K, np.float64),
                                  np.asarray(R, np.float64), np.asarray(t, np.float64))])

    def eye_offsets(self) -> np.ndarray:
        """(2, 3) head metres per eye (the subject's right, then left, as track/eyes.py): the brow
        side's last patch translation less its running median (the take's own offset between the
        reference and the frames), i.e. how far this frame's pose is off around that eye."""
        out = np.zeros((2, 3))
        for k, key in enumerate(("Right", "Left")):
            past = self.shifts.get(key)
            if not past:
                continue
            d = past[-1] - np.median(np.array(past), 0)  # (col, row) cells
            out[k] = d[0] * CELL, 0.0, -d[1] * CELL
        return out

    def read(self, rgb: np.ndarray, R, t, K, w) -> np.ndarray:
        """(46,) ``w`` with the six brow units replaced by what the image shows."""
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
        w = np.asarray(w, np.float64)
        out = w.copy()
        self.frame += 1
        for j, (key, side) in enumerate(self.sides.items()):
            v = None
            if self.frame == 1 or (self.frame + j) % EVERY == 0 or self.last[side.units].max() > ACTIVE:
                v = self.solve_side(gray, side, R, t, K, w, key)
            out[side.units] = self.last[side.units] if v is None else v
        self.last = out.copy()
        ks = self.brow_index
        self.reads.append(out[ks].copy())
        del self.reads[:-BASELINE_FRAMES]
        if len(self.reads) >= BASELINE_MIN:
            out[ks] = np.clip(out[ks] - np.median(np.array(self.reads), 0), 0.0, 1.0)
        return out
