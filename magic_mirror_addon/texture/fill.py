"""What no view saw, filled, and labelled per-view sources blended into one texture (paper,
"Caricature Texture Map"; used by the photo texture of the enrollment and by the caricature
texture's fusion, caricature_texture/fuse.py).

    per-view sources in the UV atlas and one source label per seen texel
      -> the texels no view saw: the mirror texel's colour (head.mirror) where that one was
         seen, else a skin tone (the median of the seen face)
      -> Poisson integration (poisson.py) of the labelled sources (views, mirror, skin) at W,
         with the chart-boundary seams tied, giving a correction c = f - composite
         (solved two-grid: the LU solution at W / 2 starts conjugate gradients at W)
      -> at the full size S: composite + c upsampled per label (c is smooth inside a label
         region and jumps only at its boundary), the UV gutters filled by push-pull.

Solving the Poisson problem at 512 (defaults), then adding the correction, keeps every texel's
own detail at S while the seams are removed at the scale the correction lives on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .atlas import mirror_texel_coords, texel_graph
from .photo import push_pull_fill, uv_raster
from .poisson import guidance

# Poisson integration, one direct sparse solve. Measured on the bench subject (cartoon, 1024 texture):
# seam score 57 for the best view without Poisson; ours 44 with the solve at 256, 25 at 512.
POISSON_SIZE = 512
# Above COARSE_SIZE the solve starts from the solution at half the size (two-grid, _poisson_level):
# conjugate gradients from there to a relative residual of CG_TOL replaces the LU factorization.
COARSE_SIZE = 256
CG_TOL = 1e-3
SCREEN = 1e-3  # at 512: a seam's correction spreads over ~1 / sqrt(SCREEN) = 32 texels (1/16 of the atlas)


@dataclass
class TextureGeometry:
    """The mesh and atlas the textures live on; ``symmetric_vertices`` (the template head) and
    ``mirror`` (its left/right vertex involution) give the mirror texels; None: no mirror fill."""
    vertices: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray
    triangle_uv: np.ndarray
    mirror: np.ndarray | None = None
    symmetric_vertices: np.ndarray | None = None
    face: np.ndarray | None = None  # (V,) bool face vertices: where the skin tone is measured

    @classmethod
    def from_head(cls, head, vertices: np.ndarray | None = None) -> "TextureGeometry":
        return cls(np.asarray(head.vertices if vertices is None else vertices, np.float32), head.triangles,
                   head.uv, head.triangle_uv, head.mirror, head.vertices, head.groups.get("face"))


def downsample(values: np.ndarray, weight: np.ndarray, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Weighted area downsampling of (S, S, C) values to (w, w, C); returns (values, weight)."""
    wt = cv2.resize(weight.astype(np.float32), (w, w), interpolation=cv2.INTER_AREA)
    num = cv2.resize((values * weight[..., None]).astype(np.float32), (w, w), interpolation=cv2.INTER_AREA)
    num = num.reshape(w, w, -1)
    return num / np.maximum(wt, 1e-12)[..., None], wt


def face_texels(geometry: TextureGeometry, size: int) -> np.ndarray:
    """(S, S) bool texels on triangles with all three vertices in the face group."""
    raster = uv_raster(geometry.uv, geometry.triangle_uv, size)
    out = np.zeros(size * size, bool)
    if geometry.face is None:
        out[raster.texels] = True
    else:
        out[raster.texels] = np.asarray(geometry.face)[np.asarray(geometry.triangles)[raster.triangle]].all(1)
    return out.reshape(size, size)


def skin_tone(composite: np.ndarray, seen: np.ndarray, face: np.ndarray) -> np.ndarray:
    """(3,) the median colour of the seen face texels (of any seen texel if none)."""
    sel = seen & face
    if sel.sum() < 50:
        sel = seen
    if not sel.any():
        return np.array([180.0, 140.0, 120.0], np.float32)
    return np.median(composite[sel], axis=0).astype(np.float32)


def mirror_source(composite: np.ndarray, seen: np.ndarray, geometry: TextureGeometry,
                  max_size: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """(S, S, 3) colours of every texel's mirror texel and (S, S) how much of it was seen (0..1);
    computed at min(S, max_size) and upsampled (it only fills what no view saw)."""
    full = composite.shape[0]
    if full > max_size:
        c, w = mirror_source(*downsample(composite, seen.astype(np.float32), max_size), geometry, max_size)
        up = lambda a: cv2.resize(a, (full, full), interpolation=cv2.INTER_LINEAR)
        return up(c), up(w)
    size = full
    colors = np.zeros_like(composite, np.float32)
    weight = np.zeros((size, size), np.float32)
    if geometry.mirror is None:
        return colors, weight
    sym = geometry.symmetric_vertices if geometry.symmetric_vertices is not None else geometry.vertices
    coords = mirror_texel_coords(sym, geometry.triangles, geometry.uv, geometry.triangle_uv, geometry.mirror, size)
    raster = uv_raster(geometry.uv, geometry.triangle_uv, size)
    ok = np.isfinite(coords[:, 0])
    texels = raster.texels[ok]
    n = int(ok.sum())
    side = int(np.ceil(np.sqrt(max(n, 1))))
    pad = side * side - n
    mx = np.concatenate([coords[ok, 0], np.full(pad, -10, np.float32)]).reshape(side, side)
    my = np.concatenate([coords[ok, 1], np.full(pad, -10, np.float32)]).reshape(side, side)
    seen = np.asarray(seen, np.float32)
    c = cv2.remap(composite.astype(np.float32) * seen[..., None], mx, my, cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    w = cv2.remap(seen, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    c = c.reshape(-1, 3)[:n]
    w = w.reshape(-1)[:n]
    colors.reshape(-1, 3)[texels] = c / np.maximum(w, 1e-6)[:, None]
    weight.reshape(-1)[texels] = w
    return colors, weight


def _correction(n: int, edges: np.ndarray, seams: np.ndarray, sources: np.ndarray, valid: np.ndarray,
                labels: np.ndarray, screen: float, x0: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) c = f - composite of the screened Poisson problem of poisson.py, solved for c:
    (B^T B + screen I) c = B^T (g - B a): from the start x0 by conjugate gradients, else one sparse
    LU factorization for the three channels."""
    a = sources[labels, np.arange(n)]
    e = np.concatenate([edges, seams]) if len(seams) else edges
    t = guidance(sources, valid, labels, e)  # across a chart seam: the sources' own difference there
    m = len(e)
    B = sp.csr_matrix((np.tile([1.0, -1.0], m), (np.repeat(np.arange(m), 2), e.reshape(-1))), shape=(m, n))
    A = (B.T @ B + screen * sp.identity(n, format="csr")).tocsr()
    r = B.T @ (t - B @ a)
    if x0 is not None:
        return _pcg(A, r, x0)
    lu = splu(A.tocsc())
    return np.stack([lu.solve(np.ascontiguousarray(r[:, ch])) for ch in range(r.shape[1])], 1)


def _upsample_per_label(c_img: np.ndarray, lab_w: np.ndarray, lab_s: np.ndarray, covered_w: np.ndarray) -> np.ndarray:
    """(S, S, 3) the correction at S: inside each label region, normalised bilinear upsampling of
    that label's own correction (so its jump at the region's boundary stays sharp)."""
    s = lab_s.shape[0]
    out = np.zeros((s, s, 3), np.float32)
    done = np.zeros((s, s), bool)
    for label in np.unique(lab_s[lab_s >= 0]):
        m = (lab_w == label).astype(np.float32)
        if not m.any():
            continue
        num = cv2.resize(c_img * m[..., None], (s, s), interpolation=cv2.INTER_LINEAR)
        den = cv2.resize(m, (s, s), interpolation=cv2.INTER_LINEAR)
        sel = (lab_s == label) & (den > 1e-3)
        out[sel] = num[sel] / den[sel][:, None]
        done |= sel
    rest = (lab_s >= 0) & ~done
    if rest.any():
        m = covered_w.astype(np.float32)
        num = cv2.resize(c_img * m[..., None], (s, s), interpolation=cv2.INTER_LINEAR)
        den = cv2.resize(m, (s, s), interpolation=cv2.INTER_LINEAR)
        out[rest] = num[rest] / np.maximum(den[rest], 1e-3)[:, None]
    return out


def _pcg(A: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, tol: float = CG_TOL, maxiter: int = 2000) -> np.ndarray:
    """Jacobi-preconditioned conjugate gradients on the columns of b at once (A symmetric positive
    definite), from x0, until every column's residual is below tol x its right-hand side's norm.
    In float32: the colours need no more, and the iterations are memory bound."""
    A = A.astype(np.float32)
    d = (1.0 / A.diagonal())[:, None].astype(np.float32)
    x = np.array(x0, np.float32)
    r = np.asarray(b, np.float32) - A @ x
    nb2 = np.maximum(np.einsum("ij,ij->j", b, b), 1e-24) * tol * tol
    z = r * d
    p = z.copy()
    rz = np.einsum("ij,ij->j", r, z)
    for _ in range(maxiter):
        if (np.einsum("ij,ij->j", r, r) < nb2).all():
            break
        ap = A @ p
        alpha = rz / np.maximum(np.einsum("ij,ij->j", p, ap), 1e-30)
        x += p * alpha
        r -= ap * alpha
        np.multiply(r, d, out=z)
        rz_new = np.einsum("ij,ij->j", r, z)
        p *= rz_new / np.maximum(rz, 1e-30)
        p += z
        rz = rz_new
    return x.astype(np.float64)


def _poisson_level(all_src: list, all_valid: list, lab: np.ndarray, geometry: TextureGeometry, w: int, k_src: int,
                   screen: float, coarse_size: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The correction of the screened Poisson problem solved on the atlas's texel graph at w:
    ((w, w, 3) correction, (w, w) labels, (w, w) covered). Above ``coarse_size`` the problem is
    first solved at w / 2 (recursively); that correction, upsampled per label, starts conjugate
    gradients at w, which then only has to fix what the coarse grid cannot hold (the texel-sharp
    part at seams and label boundaries). At or below ``coarse_size`` (or None): one sparse LU."""
    SKIN = k_src + 1
    g = texel_graph(geometry.triangles, geometry.uv, geometry.triangle_uv, w)
    kk = len(all_src)
    src_w = np.zeros((kk, w * w, 3), np.float32)
    val_w = np.zeros((kk, w * w), bool)
    for k in range(kk):
        v, wt = downsample(np.asarray(all_src[k], np.float32), all_valid[k].astype(np.float32), w)
        src_w[k] = v.reshape(-1, 3)
        val_w[k] = wt.reshape(-1) >= 0.999
    # labels at W: the S label at each W texel's centre
    lw = cv2.resize(lab.astype(np.int32), (w, w), interpolation=cv2.INTER_NEAREST).reshape(-1).astype(np.int64)
    nodes = g.texels
    ln = lw[nodes]
    ok = (ln >= 0) & val_w[np.maximum(ln, 0), nodes]
    # a node whose label's source is not valid at W (thin regions): the first valid view, else skin
    if not ok.all():
        bad = np.flatnonzero(~ok)
        vv = val_w[:k_src, nodes[bad]]
        ln[bad] = np.where(vv.any(0), np.argmax(vv, 0), SKIN)
    sources_n = src_w[:, nodes].astype(np.float64)
    valid_n = val_w[:, nodes]
    lab_img = -np.ones(w * w, np.int64)
    lab_img[nodes] = ln
    cov_w = np.zeros(w * w, bool)
    cov_w[nodes] = True
    lab_img, cov_w = lab_img.reshape(w, w), cov_w.reshape(w, w)
    x0 = None
    if coarse_size is not None and w > coarse_size and w % 2 == 0:
        cc, cl, ccov = _poisson_level(all_src, all_valid, lab, geometry, w // 2, k_src, screen, coarse_size)
        x0 = _upsample_per_label(cc, cl, lab_img, ccov).reshape(-1, 3)[nodes]
    c = _correction(g.n, g.edges, g.seams, sources_n, valid_n, ln, screen * (POISSON_SIZE / w) ** 2, x0)
    c_img = np.zeros((w * w, 3), np.float32)
    c_img[nodes] = c
    return c_img.reshape(w, w, 3), lab_img, cov_w


def complete_texture(sources: np.ndarray, valid: np.ndarray, labels: np.ndarray, geometry: TextureGeometry, *,
                     poisson_size: int = POISSON_SIZE, poisson: bool = True, screen: float = SCREEN,
                     coarse_size: int | None = COARSE_SIZE, timings: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The labelled composite, its unseen texels filled (mirror, then skin) and Poisson-integrated.

    sources (K, S, S, 3) float32 per-source colours; valid (K, S, S) bool; labels (S, S) int, the
    source of each seen texel (-1: seen by none). Returns ((S, S, 3) uint8 texture, (S, S) int16 labels
    with K = mirror fill, K + 1 = skin, -1 outside the atlas)."""
    timings = {} if timings is None else timings
    t0 = time.perf_counter()
    k_src, s = sources.shape[0], sources.shape[1]
    raster = uv_raster(geometry.uv, geometry.triangle_uv, s)
    covered = np.zeros(s * s, bool)
    covered[raster.texels] = True
    covered = covered.reshape(s, s)
    seen = labels >= 0
    composite = np.zeros((s, s, 3), np.float32)
    flat_lab = np.where(seen, labels, 0)
    rows, cols = np.nonzero(seen)
    composite[rows, cols] = np.asarray(sources)[flat_lab[rows, cols], rows, cols]
    face = face_texels(geometry, s)
    skin = skin_tone(composite, seen, face)
    mirror_c, mirror_w = mirror_source(composite, seen, geometry)
    MIRROR, SKIN = k_src, k_src + 1
    lab = np.where(seen, labels, np.where(mirror_w >= 0.5, MIRROR, SKIN)).astype(np.int16)
    lab[~covered] = -1
    all_src = list(sources) + [mirror_c, np.broadcast_to(skin, (s, s, 3))]
    all_valid = list(valid) + [mirror_w >= 0.5, covered]
    fill = lab >= MIRROR
    composite[fill] = np.where((lab[fill] == MIRROR)[:, None], mirror_c[fill], skin[None])
    timings["fill_s"] = round(time.perf_counter() - t0, 3)

    out = composite
    if poisson:
        t0 = time.perf_counter()
        w = min(poisson_size, s)
        c_img, lab_img, cov_w = _poisson_level(all_src, all_valid, lab, geometry, w, k_src, screen, coarse_size)
        c_full = _upsample_per_label(c_img, lab_img, lab.astype(np.int64), cov_w)
        out = composite + c_full
        timings["poisson_s"] = round(time.perf_counter() - t0, 3)
    t0 = time.perf_counter()
    out = fill_gutter(out, covered)
    timings["gutter_s"] = round(time.perf_counter() - t0, 3)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8), lab


def fill_gutter(texture: np.ndarray, covered: np.ndarray, max_size: int = 1024) -> np.ndarray:
    """The texels between the UV charts (no triangle) filled by push-pull from the charts, so that
    filtering and mip-maps do not bleed black into the chart edges; computed at most at
    ``max_size`` (the gutter only needs a plausible colour)."""
    s = texture.shape[0]
    cov = covered.astype(np.float32)
    if s > max_size:
        small, w = downsample(texture, cov, max_size)
        filled = cv2.resize(push_pull_fill(small, np.minimum(w * 4.0, 1.0)), (s, s), interpolation=cv2.INTER_LINEAR)
    else:
        filled = push_pull_fill(np.where(covered[..., None], texture, 0.0), cov)
    return np.where(covered[..., None], texture, filled)


def fill_unseen(texture: np.ndarray, seen: np.ndarray, geometry: TextureGeometry) -> np.ndarray:
    """A texture whose unseen texels are filled from the mirror texel where that one was seen,
    else from the skin tone of the seen face, blended in the gradient domain (complete_texture).
    Used on the enrollment's photo texture."""
    src = np.asarray(texture, np.float32)[None]
    seen = np.asarray(seen, bool)
    out, _ = complete_texture(src, seen[None], np.where(seen, 0, -1), geometry)
    return out
