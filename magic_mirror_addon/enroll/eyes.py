"""The person's eyes in the enrollment: lid contours fitted to the eye landmarks, the iris colour,
and the eye-opening error that measures both.

Why a lid fit: the detector reads hm08's narrow eye opening as a rounder eye, so the landmark
embedding puts the lower-lid landmarks 4-6 mm below hm08's lower lid margin (and the corners
1-4 mm outside its eye hole); a fit to a real face places those landmarks on the person's lower lid
and leaves the mesh's eye hole 4-6 mm above it, with the photo's iris baked onto the skin below.

:func:`fit_lids` slides the eye-hole rim onto the landmark contour of every view and carries the
lids along with a Laplacian deformation (Botsch & Sorkine 2008, ``mesh.laplacian``):

1. each rim loop is split at its corners into an upper and a lower arc, each landmark eye contour
   likewise (outer corner 33 / 263 to inner corner 133 / 362); in each view a rim vertex is paired
   with the point of the landmark arc at the same fraction of arc length (sliding correspondence);
2. each rim vertex gets the 3D point that best reprojects onto its paired pixels in all views
   (least squares, each view weighted by cos^2 of the eye's view angle) while keeping its
   distance from the eyeball centre (the lid margin slides over the eyeball); twice (the pairing
   is redone from the moved rim);
3. the rim vertices are handles at their targets, the vertices more than LID_RINGS edges from a
   rim stay put, the lids between follow the cotangent Laplacian of the unfitted mesh.

:func:`eye_opening_error_px`: symmetric mean distance between the projected rim loop and the
detected eye contour (both as closed polylines), px at 1024 on the long side, per view and eye.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera
from ..head.complete import LID_RINGS  # the deformation reaches this far from the hole (fewer folds the lower lid: its first rings lie within 2 mm)

RIGHT_LOWER = (33, 7, 163, 144, 145, 153, 154, 155, 133)   # outer corner -> inner corner
RIGHT_UPPER = (33, 246, 161, 160, 159, 158, 157, 173, 133)
LEFT_LOWER = (263, 249, 390, 373, 374, 380, 381, 382, 362)
LEFT_UPPER = (263, 466, 388, 387, 386, 385, 384, 398, 362)
EYE_ARCS = ((RIGHT_UPPER, RIGHT_LOWER), (LEFT_UPPER, LEFT_LOWER))  # side 0 = subject's right (-X)
HANDLE_WEIGHT = 1e3    # nearly hard handles (mesh.laplacian units)
MIN_VIEW_COS = 0.5     # an eye seen more than 60 degrees from its front does not count
ITERATIONS = 2
ERROR_SIZE = 1024.0    # eye-opening error in px at this long side
SIGMA_PX = 2.0         # px at 1024: reprojection noise of a lid point
SIGMA_SLIDE = 0.5      # radians: prior on how far a lid margin point slides over the eyeball
SIGMA_RADIUS = 0.0008  # m: prior on how far it moves off its distance from the eyeball centre


@dataclass
class RimArcs:
    loop: np.ndarray   # (n,) vertex ids of the lid margin, in loop order
    upper: np.ndarray  # vertex ids outer corner -> inner corner along the upper lid
    lower: np.ndarray  # the same along the lower lid (corners shared)
    hole: np.ndarray   # the eye hole's boundary loop (one edge inside the margin)


def rim_arcs(head) -> list[RimArcs]:
    """The two eyes' lid margins split at their corners (the vertices farthest from / nearest to
    the midline). The margin is the loop one edge outside the eye hole: hm08's lids curl ~3 mm
    back into the socket to the hole's boundary, so the loop one edge out is the lid's front edge,
    the eye opening a camera sees (and it lies on the eyeball, 15-16 mm from its centre)."""
    from ..head.complete import ring_distance, eye_loops
    from ..mesh.geometry import boundary_loops

    out = []
    for hole in eye_loops(head):
        d = ring_distance(head, hole, 1)
        strip = np.array([q for q in head.polygons if (d[q[q >= 0]] <= 1).all()])
        lp = [b for b in boundary_loops(strip) if (d[b] == 1).all()]
        if len(lp) != 1:
            raise ValueError("cannot find the lid margin around an eye hole of the head")
        lp = lp[0]
        x = np.abs(head.vertices[lp, 0])
        outer, inner = int(np.argmax(x)), int(np.argmin(x))
        n = len(lp)
        fwd = [lp[(outer + k) % n] for k in range((inner - outer) % n + 1)]
        bwd = [lp[(outer - k) % n] for k in range((outer - inner) % n + 1)]
        z = lambda arc: head.vertices[arc, 2].mean()
        up, low = (fwd, bwd) if z(fwd) > z(bwd) else (bwd, fwd)
        out.append(RimArcs(np.asarray(lp), np.asarray(up), np.asarray(low), np.asarray(hole)))
    return out


def _arc_param(p: np.ndarray) -> np.ndarray:
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    return s / max(s[-1], 1e-12)


def _resample(poly: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Points of the polyline ``poly`` at arc-length fractions ``t``."""
    s = _arc_param(poly)
    return np.stack([np.interp(t, s, poly[:, 0]), np.interp(t, s, poly[:, 1])], 1)


def eye_view_weight(cam: Camera, center: np.ndarray) -> float:
    """cos^2 of the angle between the eye's front (-Y) and the ray to the camera; 0 past 60 degrees."""
    ray = cam.center - center
    c = float(-ray[1] / max(np.linalg.norm(ray), 1e-12))
    return c * c if c >= MIN_VIEW_COS else 0.0


def rim_targets(vertices: np.ndarray, arcs: list[RimArcs], centers: np.ndarray, cameras: list[Camera],
                landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ids, targets (n, 3)): where the rim vertices go so that each view's projected rim lies on
    its detected eye contour (steps 1-2 of the module docstring, one pass).

    Per rim vertex, least squares over its 3D point: the views' reprojection residuals (px at
    1024, weighted by the eye's view weight) plus the distance from the eyeball centre kept at the
    vertex's own (the views cannot triangulate its depth): the lid margin slides over the eyeball (two tangent coordinates per vertex, with
    a weak prior SIGMA_SLIDE on how far it slides)."""
    from scipy.optimize import least_squares

    ids, pix, wts, cen, rad = [], [], [], [], []
    for side, a in enumerate(arcs):
        c = np.asarray(centers[side], np.float64)
        ws = np.array([eye_view_weight(cam, c) for cam in cameras])
        if ws.sum() <= 0:
            continue
        for rim, lms in zip((a.upper, a.lower), EYE_ARCS[side]):
            p3 = vertices[rim].astype(np.float64)
            px = np.zeros((len(cameras), len(rim), 2))
            for j, (cam, lm) in enumerate(zip(cameras, landmarks)):
                if ws[j] > 0:
                    px[j] = _resample(np.asarray(lm, np.float64)[list(lms)], _arc_param(cam.project(p3)))
            ids.append(rim)
            pix.append(px)
            wts.append(np.repeat(ws[:, None], len(rim), 1))
            cen.append(np.repeat(c[None], len(rim), 0))
            rad.append(np.linalg.norm(p3 - c, axis=1))
    if not ids:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    ids = np.concatenate(ids)
    pix, wts = np.concatenate(pix, 1), np.concatenate(wts, 1)   # (N, n, 2), (N, n)
    cen, rad = np.concatenate(cen), np.concatenate(rad)
    # corners belong to both arcs: one point, both arcs' observations
    uniq, first, inv = np.unique(ids, return_index=True, return_inverse=True)
    c_u, r_u = cen[first], rad[first]
    d0 = (np.asarray(vertices, np.float64)[uniq] - c_u) / r_u[:, None]
    # gnomonic coordinates (a, b) on the sphere about each vertex's start: X = c + r (d0 + a e1 + b e2) / |.|
    helper = np.where(np.abs(d0[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(helper, d0)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d0, e1)
    scale = np.array([ERROR_SIZE / max(c.width, c.height) for c in cameras])
    sw = np.sqrt(wts) * scale[:, None] / SIGMA_PX

    def points(x):
        abr = x.reshape(-1, 3)
        d = d0 + abr[:, :1] * e1 + abr[:, 1:2] * e2
        return c_u + (r_u + abr[:, 2])[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True)

    def fun(x):
        X = points(x)[inv]
        r = [(sw[j][:, None] * (cam.project(X) - pix[j])).ravel() for j, cam in enumerate(cameras)]
        abr = x.reshape(-1, 3)
        r.append((abr[:, :2] / SIGMA_SLIDE).ravel())
        r.append(abr[:, 2] / SIGMA_RADIUS)
        return np.concatenate(r)

    import scipy.sparse as sp
    n, m = len(uniq), len(inv)
    rows = [j * 2 * m + np.arange(2 * m) for j in range(len(cameras)) for _ in range(3)]
    cols = [3 * np.repeat(inv, 2) + k for _ in range(len(cameras)) for k in range(3)]
    o = len(cameras) * 2 * m
    rows += [o + np.arange(2 * n), o + 2 * n + np.arange(n)]
    cols += [3 * np.repeat(np.arange(n), 2) + np.tile([0, 1], n), 3 * np.arange(n) + 2]
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    S = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(o + 3 * n, 3 * n))
    res = least_squares(fun, np.zeros(3 * n), jac_sparsity=S, method="trf", max_nfev=30)
    return uniq, points(res.x)


def fit_lids(head, vertices: np.ndarray, cameras: list[Camera], landmarks: np.ndarray,
             centers: np.ndarray | None = None, iterations: int = ITERATIONS) -> np.ndarray:
    """(V, 3) float32: ``vertices`` with the eye holes fitted to the detected eye contours of every
    view (``landmarks`` (N, 468, 2) px, ``cameras`` the fitted head->camera poses). ``centers``:
    the eyeball centres (default: ``head.complete.place_eyeballs`` on ``vertices``)."""
    import scipy.sparse as sp

    from ..head.complete import ring_distance, place_eyeballs
    from ..mesh.laplacian import LaplacianDeformer
    from .refine import adjacency

    v0 = np.asarray(vertices, np.float64)
    landmarks = np.asarray(landmarks, np.float64)
    if len(landmarks) != len(cameras):
        raise ValueError(f"one landmark set per camera: {len(landmarks)} vs {len(cameras)}")
    if centers is None:
        centers = place_eyeballs(head, v0).centers
    arcs = rim_arcs(head)
    rims = np.concatenate([a.hole for a in arcs])
    dist = ring_distance(head, rims, LID_RINGS)
    fixed = np.flatnonzero(dist > LID_RINGS)
    # each hole vertex moves with the margin vertices next to it (the lid's thickness moves as one)
    A = adjacency(head.triangles, len(v0))
    margins = np.concatenate([a.loop for a in arcs])
    M = A[rims][:, margins]
    M = sp.diags(1.0 / np.maximum(np.asarray(M.sum(1)).ravel(), 1.0)) @ M
    v = v0.copy()
    deformer = None
    for _ in range(iterations):
        ids, tgt = rim_targets(v, arcs, centers, cameras, landmarks)
        if len(ids) == 0 or not np.array_equal(ids, np.sort(margins)):
            return np.asarray(v, np.float32)
        moved = tgt[np.searchsorted(ids, margins)]
        hole_tgt = v0[rims] + M @ (moved - v0[margins])
        if deformer is None:
            deformer = LaplacianDeformer(v0, head.triangles, np.r_[margins, rims, fixed], handle_weight=HANDLE_WEIGHT)
        v = deformer.solve(np.r_[moved, hole_tgt, v0[fixed]])
    return np.asarray(v, np.float32)


# --------------------------------------------------------------------------------- measuring ----

def _polyline_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point to the closed polyline ``poly``."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("pkc,kc->pk", points[:, None] - a[None], ab) / np.maximum((ab ** 2).sum(1), 1e-12), 0, 1)
    q = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - q, axis=2).min(1)


def contour_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean distance between two closed 2D contours (point lists in loop order)."""
    return 0.5 * (float(_polyline_distance(a, b).mean()) + float(_polyline_distance(b, a).mean()))


def eye_contour(landmarks: np.ndarray, side: int) -> np.ndarray:
    """(16, 2) detected eye contour as a loop (upper arc outer -> inner, lower arc back)."""
    up, low = EYE_ARCS[side]
    return np.asarray(landmarks, np.float64)[list(up) + list(low[::-1][1:-1])]


def rim_contour(vertices: np.ndarray, arcs: RimArcs, cam: Camera) -> np.ndarray:
    """The projected eye-hole rim as a loop (upper outer -> inner, lower back)."""
    loop = np.r_[arcs.upper, arcs.lower[::-1][1:-1]]
    return cam.project(np.asarray(vertices, np.float64)[loop])


def eye_opening_error_px(head, vertices: np.ndarray, cameras: list[Camera], landmarks: np.ndarray,
                         reference_vertices: np.ndarray | None = None) -> dict:
    """Eye-opening error: per view and eye (seen within 60 degrees of its front) the symmetric mean
    distance between the projected eye-hole rim and the detected eye contour, in px at a long
    side of 1024. With ``reference_vertices`` (a ground-truth mesh of the same topology) the
    reference's projected rim replaces the detected contour. Returns {"mean", "per_view" (N, 2)
    NaN where an eye does not count}."""
    from ..head.complete import place_eyeballs

    arcs = rim_arcs(head)
    centers = place_eyeballs(head, vertices).centers
    out = np.full((len(cameras), 2), np.nan)
    for j, cam in enumerate(cameras):
        scale = ERROR_SIZE / max(cam.width, cam.height)
        for side in range(2):
            if eye_view_weight(cam, centers[side]) <= 0:
                continue
            mine = rim_contour(vertices, arcs[side], cam)
            if reference_vertices is not None:
                ref = rim_contour(reference_vertices, arcs[side], cam)
            else:
                ref = eye_contour(landmarks[j], side)
            out[j, side] = scale * contour_distance(mine, ref)
    return {"mean": float(np.nanmean(out)) if np.isfinite(out).any() else float("nan"), "per_view": out}


# ---------------------------------------------------------------------------------- the iris ----

DEFAULT_IRIS_RGB = (84, 56, 38)  # sRGB brown, when no photo shows an iris
EYE_MASK_GROW = 0.015  # the photo-texture bake leaves out the eye contours grown by this x the eye-corner distance


def eye_masks(landmarks: np.ndarray, width: int, height: int, grow_px: float = 0.0) -> np.ndarray:
    """(H, W) bool: inside either detected eye contour (grown by ``grow_px``)."""
    m = np.zeros((height, width), np.uint8)
    for side in range(2):
        poly = eye_contour(landmarks, side)
        cv2.fillPoly(m, [np.rint(poly * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    if grow_px > 0:
        r = int(np.ceil(grow_px))
        m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return m.astype(bool)


def iris_color(images: list[np.ndarray], landmarks: np.ndarray) -> tuple[int, int, int] | None:
    """sRGB iris colour from the photos: inside each detected eye contour (shrunk by 15 % of the eye
    height, away from lashes and lid margins), the pixels of the middle lightness band (between the
    30th and 60th percentile of L*: darker than the sclera, lighter than pupil and lashes), median
    over all eyes and views. None when no eye is large enough (< 6 px tall). On the enroll tests'
    rendered subject (384 px, 3 views): (152, 125, 103) against the rendered iris's (153, 122, 99);
    the 15-45 band read (124, 101, 83), mixing in pupil and lid shadow."""
    pix = []
    for img, lm in zip(images, landmarks):
        img = np.asarray(img)
        h, w = img.shape[:2]
        lab = cv2.cvtColor(img, cv2.COLOR_RGB2LAB)
        for side in range(2):
            poly = eye_contour(lm, side)
            height = float(np.ptp(poly[:, 1]))
            if height < 6.0:
                continue
            m = np.zeros((h, w), np.uint8)
            cv2.fillPoly(m, [np.rint(poly * 16).astype(np.int32)], 1, shift=4)
            r = max(1, int(round(0.15 * height)))
            m = cv2.erode(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
            sel = m.astype(bool)
            if sel.sum() < 8:
                continue
            L = lab[..., 0][sel].astype(np.float64)
            lo, hi = np.percentile(L, [30, 60])
            band = (L >= lo) & (L <= hi)
            pix.append(img[sel][band])
    if not pix:
        return None
    rgb = np.median(np.concatenate(pix).astype(np.float64), axis=0)
    return tuple(int(x) for x in np.clip(np.rint(rgb), 0, 255))


EYE_DARK_FACTOR = 0.55  # an eye pixel counts as iris / pupil / lash when darker than this x the face's median


def eye_dark_share(image: np.ndarray, landmarks: np.ndarray, factor: float = EYE_DARK_FACTOR) -> float:
    """Share of the pixels inside both detected eye contours that are darker (grey level) than
    ``factor`` times the median of the face (inside the landmark face oval): how much of the eye
    a viewer sees as iris, pupil and lashes. Photos of people give about 0.6; a white eyeball
    (no iris) 0. NaN when the eyes cover fewer than 8 pixels."""
    from ..head.landmark_groups import FACE_OVAL

    img = np.asarray(image)
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float64)
    h, w = grey.shape
    lm = np.asarray(landmarks, np.float64)[:, :2]
    face = np.zeros((h, w), np.uint8)
    cv2.fillPoly(face, [np.rint(lm[list(FACE_OVAL)] * 16).astype(np.int32)], 1, shift=4)
    eye = eye_masks(lm, w, h)
    face_px = grey[(face > 0) & ~eye]
    if eye.sum() < 8 or face_px.size < 8:
        return float("nan")
    return float((grey[eye] < factor * np.median(face_px)).mean())


__all__ = ["fit_lids", "eye_dark_share",  "rim_arcs", "eye_opening_error_px", "iris_color", "eye_masks", "contour_distance",
           "DEFAULT_IRIS_RGB"]
