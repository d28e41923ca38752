"""A vectorized numpy triangle rasterizer with a z-buffer (no OpenGL, no Python loop per triangle).

Used twice by the photo bake: in UV space (which triangle covers each texel, and where) and in
each camera (a depth buffer for visibility). Triangles are grouped by the size of their pixel
bounding box (powers of two) and every group is rasterized at once over its B x B box: for the
small triangles of a face mesh this touches at most ~4x the covered pixels.

Pixel convention: pixel (x, y) has its centre at integer coordinates (as camera.py / OpenCV); a
pixel belongs to a triangle when its centre lies inside it (edges inclusive).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_MAX_CANDIDATES = 1 << 20  # candidate pixels per vectorized batch (bounds temporaries to ~60 MB)


@dataclass
class Raster:
    triangle: np.ndarray  # (H, W) int32 triangle index per pixel, -1 where empty
    barycentric: np.ndarray | None  # (H, W, 3) float32 screen-space barycentrics of `triangle`
    depth: np.ndarray | None  # (H, W) float32 nearest depth, inf where empty (when depths given)


def rasterize(corners: np.ndarray, width: int, height: int, depth: np.ndarray | None = None,
              barycentrics: bool = True, perspective: bool = True, ids: bool = True,
              cull_back_faces: bool = False) -> Raster:
    """Rasterize triangles given by their corner pixel positions.

    corners (T, 3, 2) pixel coordinates; depth (T, 3) positive camera depths per corner or None
    (no z-test: where triangles overlap an arbitrary one wins, fine for a UV atlas).
    With ``perspective`` the depth is interpolated as 1/z (exact for planar triangles under a
    pinhole projection); barycentrics are always the screen-space (affine) ones.
    ``ids=False`` (with depth, without barycentrics) only computes the depth buffer (faster).
    ``cull_back_faces``: drop triangles facing away from the camera, for meshes wound
    counter-clockwise seen from outside (Blender's convention) projected by an OpenCV camera
    (y down): their front faces have a negative signed area on screen.
    """
    c = np.asarray(corners, np.float64)
    n_tri = len(c)
    tri_img = np.full(height * width, -1, np.int32)
    bary_img = np.zeros((height * width, 3), np.float32) if barycentrics else None
    zbuf = np.full(height * width, np.inf, np.float64) if depth is not None else None
    if n_tri == 0:
        return _pack(tri_img, bary_img, zbuf, width, height)
    z = None if depth is None else np.asarray(depth, np.float64)

    x0 = np.ceil(c[:, :, 0].min(1)).astype(np.int64).clip(0, width)
    x1 = np.floor(c[:, :, 0].max(1)).astype(np.int64).clip(-1, width - 1)
    y0 = np.ceil(c[:, :, 1].min(1)).astype(np.int64).clip(0, height)
    y1 = np.floor(c[:, :, 1].max(1)).astype(np.int64).clip(-1, height - 1)
    # Signed double area; degenerate (and NaN) triangles are dropped.
    e1 = c[:, 1] - c[:, 0]
    e2 = c[:, 2] - c[:, 0]
    area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    if z is not None:
        valid_z = np.all(z > 0, axis=1) & np.all(np.isfinite(z), axis=1)
    else:
        valid_z = np.ones(n_tri, bool)
    keep = (x1 >= x0) & (y1 >= y0) & (np.abs(area2) > 1e-12) & valid_z
    if cull_back_faces:
        keep &= area2 < 0
    depth_only = z is not None and not barycentrics and not ids
    extent = np.maximum(x1 - x0, y1 - y0) + 1
    bucket = np.zeros(n_tri, np.int64)
    bucket[keep] = np.ceil(np.log2(np.maximum(extent[keep], 1))).astype(np.int64)

    cand_pix, cand_tri, cand_z, cand_b = [], [], [], []
    for b in np.unique(bucket[keep]):
        size = 1 << int(b)
        members = np.flatnonzero(keep & (bucket == b))
        oy, ox = np.divmod(np.arange(size * size), size)
        step = max(1, _MAX_CANDIDATES // (size * size))
        for s in range(0, len(members), step):
            t = members[s:s + step]
            px = x0[t, None] + ox[None, :]
            py = y0[t, None] + oy[None, :]
            inside_box = (px <= x1[t, None]) & (py <= y1[t, None])
            # Barycentrics from edge functions, normalised by the signed area.
            qx = px - c[t, 0, 0, None]
            qy = py - c[t, 0, 1, None]
            inv = 1.0 / area2[t, None]
            l1 = (qx * e2[t, 1, None] - qy * e2[t, 0, None]) * inv
            l2 = (e1[t, 0, None] * qy - e1[t, 1, None] * qx) * inv
            l0 = 1.0 - l1 - l2
            tol = -1e-9
            inside = inside_box & (l0 >= tol) & (l1 >= tol) & (l2 >= tol)
            rows, cols = np.nonzero(inside)
            if rows.size == 0:
                continue
            tt = t[rows]
            pix_rc = py[rows, cols] * width + px[rows, cols]
            bl = np.stack([l0[rows, cols], l1[rows, cols], l2[rows, cols]], axis=1)
            if depth_only:
                zt = z[tt]
                zc = 1.0 / (bl / zt).sum(1) if perspective else (bl * zt).sum(1)
                np.minimum.at(zbuf, pix_rc, zc)
                continue
            cand_pix.append(pix_rc)
            cand_tri.append(tt)
            if barycentrics:
                cand_b.append(bl.astype(np.float32))
            if z is not None:
                zt = z[tt]
                if perspective:
                    cand_z.append(1.0 / (bl / zt).sum(1))
                else:
                    cand_z.append((bl * zt).sum(1))
    if depth_only or not cand_pix:
        return _pack(tri_img, bary_img, zbuf, width, height)
    pix = np.concatenate(cand_pix)
    tri = np.concatenate(cand_tri).astype(np.int32)
    bl = np.concatenate(cand_b) if barycentrics else None
    if z is None:
        tri_img[pix] = tri
        if barycentrics:
            bary_img[pix] = bl
    else:
        zc = np.concatenate(cand_z)
        # z-test: keep, per pixel, the nearest candidate (sort by pixel then depth, take the first).
        order = np.lexsort((zc, pix))
        pix_sorted = pix[order]
        first = np.ones(len(order), bool)
        first[1:] = pix_sorted[1:] != pix_sorted[:-1]
        win = order[first]
        tri_img[pix[win]] = tri[win]
        zbuf[pix[win]] = zc[win]
        if barycentrics:
            bary_img[pix[win]] = bl[win]
    return _pack(tri_img, bary_img, zbuf, width, height)


def _pack(tri_img, bary_img, zbuf, width, height) -> Raster:
    return Raster(
        triangle=tri_img.reshape(height, width),
        barycentric=None if bary_img is None else bary_img.reshape(height, width, 3),
        depth=None if zbuf is None else zbuf.reshape(height, width).astype(np.float32),
    )
