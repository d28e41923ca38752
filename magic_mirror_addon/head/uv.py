"""UV atlases for the head-only texture: the hm08 head island rescaled, or an xatlas atlas.

``build.py`` builds both, measures the texel density on the face (texels per millimetre at 1024^2)
and keeps the better one; ``models/head/README.md`` records the figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

MARGIN = 4.0 / 1024  # gutter around and between islands (4 texels at 1024^2)


@dataclass
class Atlas:
    uv: np.ndarray  # (U, 2) float64 in [0, 1]
    polygon_uv: np.ndarray  # (P, 4) int, -1 padded, indices into uv
    name: str


def _islands(polygon_uv: np.ndarray, n_uv: int) -> np.ndarray:
    rows, cols = [], []
    for k in range(4):
        a, b = polygon_uv[:, k], polygon_uv[:, (k + 1) % 4]
        ok = (a >= 0) & (b >= 0)
        rows.append(a[ok]); cols.append(b[ok])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(n_uv, n_uv))
    return connected_components(graph, directed=False)[1]


def hm08_atlas(polygon_uv_hm08: np.ndarray, uv_hm08: np.ndarray) -> Atlas:
    """The head's own hm08 UV islands, uniformly scaled so the largest fills the height of [0, 1],
    the others stacked in the column beside it (no rotation, no distortion)."""
    used = np.unique(polygon_uv_hm08[polygon_uv_hm08 >= 0])
    local = -np.ones(len(uv_hm08), np.int64)
    local[used] = np.arange(len(used))
    puv = np.where(polygon_uv_hm08 >= 0, local[np.maximum(polygon_uv_hm08, 0)], -1)
    uv = uv_hm08[used].astype(np.float64).copy()
    lab = _islands(puv, len(uv))
    ids = sorted(set(lab), key=lambda i: -np.sum(lab == i))
    lo = {i: uv[lab == i].min(0) for i in ids}
    size = {i: uv[lab == i].max(0) - lo[i] for i in ids}
    main = ids[0]
    scale = (1 - 2 * MARGIN) / size[main][1]
    others_w = max([size[i][0] for i in ids[1:]], default=0.0)
    scale = min(scale, (1 - 3 * MARGIN) / (size[main][0] + others_w)) if others_w else scale
    out = np.empty_like(uv)
    out[lab == main] = (uv[lab == main] - lo[main]) * scale + MARGIN
    x0 = MARGIN * 2 + size[main][0] * scale
    y = MARGIN
    for i in ids[1:]:
        out[lab == i] = (uv[lab == i] - lo[i]) * scale + np.array([x0, y])
        y += size[i][1] * scale + MARGIN
    if y > 1:
        raise ValueError("hm08 head islands do not fit beside the main island")
    return Atlas(out, puv, "hm08")


def xatlas_atlas(vertices: np.ndarray, triangles: np.ndarray, resolution: int = 1024) -> tuple[Atlas, np.ndarray]:
    """xatlas chart + pack on the triangles; returns the atlas (as triangles) and vmapping."""
    import xatlas

    atlas = xatlas.Atlas()
    atlas.add_mesh(vertices.astype(np.float32), triangles.astype(np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution = resolution
    pack.padding = 4
    pack.bilinear = True
    atlas.generate(pack_options=pack)
    vmapping, indices, uvs = atlas[0]
    puv = -np.ones((len(indices), 4), np.int64)
    puv[:, :3] = indices
    return Atlas(uvs.astype(np.float64), puv, "xatlas"), vmapping


def triangle_area_2d(p: np.ndarray) -> np.ndarray:
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def triangle_area_3d(p: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def texel_density(vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray,
                  mask: np.ndarray, resolution: int = 1024) -> float:
    """Texels per millimetre (linear) over the triangles in ``mask`` at ``resolution``^2."""
    uv_area = triangle_area_2d(uv[triangle_uv[mask]]).sum() * resolution**2
    mm_area = triangle_area_3d(vertices[triangles[mask]] * 1000.0).sum()
    return float(np.sqrt(uv_area / mm_area))


def uv_coverage(uv: np.ndarray, triangle_uv: np.ndarray) -> float:
    """Fraction of [0, 1]^2 covered by the triangles (their UV areas summed; no overlap assumed)."""
    return float(triangle_area_2d(uv[triangle_uv]).sum())
