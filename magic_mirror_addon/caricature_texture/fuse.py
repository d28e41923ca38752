"""Fusing the (stylized) views into one texture (paper, "Caricature Texture Map"): one view label
per texel by graph cut, then what no view saw filled and the labelled sources Poisson-integrated
(texture/fill.py).

    views in the UV atlas (texture.photo.unwrap_views)
      -> one view label per seen texel: data term eq:viewsimilarity x 1.2 + smoothness
         eq:mathcingcost, alpha-expansion (graphcut.py), at a working resolution W
      -> texture.fill.complete_texture: mirror and skin fill, Poisson integration, UV gutters
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..texture.atlas import texel_graph
from ..texture.fill import COARSE_SIZE, POISSON_SIZE, SCREEN, TextureGeometry, complete_texture, downsample
from ..texture.photo import UVViews, surface_samples, uv_raster
from .graphcut import alpha_expansion, view_similarity_cost

WORK_SIZE = 512  # graph-cut labelling
METHODS = ("graphcut", "best_view", "single_view")
MIN_QUALITY = 0.05  # cos * feather below which a view's texel counts as unseen (grazing, silhouette)


@dataclass
class FusedTexture:
    texture: np.ndarray  # (S, S, 3) uint8
    labels: np.ndarray  # (S, S) int16: view index; N mirror fill, N + 1 skin; -1 outside the atlas
    seen: np.ndarray  # (S, S) bool: some view saw the texel
    timings: dict = field(default_factory=dict)


def view_directions(cameras) -> np.ndarray:
    """(N, 3) unit directions the cameras look along, in world coordinates (the d_i of
    eq:viewsimilarity: a surface facing camera i has n = -d_i, data cost 0)."""
    return np.stack([np.asarray(c.R, np.float64)[2] for c in cameras]).astype(np.float32)


def label_views(views: UVViews, directions: np.ndarray, geometry: TextureGeometry, method: str = "graphcut",
                work_size: int = WORK_SIZE, single_view: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """View labels at the working size W: ((W, W) int labels, -1 where no view sees the texel,
    (N, W, W, 3) float32 colours, (N, W, W) bool validity of each view at W).

    method "graphcut": the paper's labelling; "best_view": the data term alone (the view most
    facing the surface, eq:viewsimilarity only); "single_view": view ``single_view`` wherever it sees."""
    if method not in METHODS:
        raise ValueError(f"unknown fusion method {method!r}; choose one of {', '.join(METHODS)}")
    n, s = views.images.shape[:2]
    w = min(work_size, s)
    cols = np.zeros((n, w, w, 3), np.float32)
    valid = np.zeros((n, w, w), bool)
    for k in range(n):
        v, wt = downsample(views.images[k].astype(np.float32), (views.quality[k] > MIN_QUALITY).astype(np.float32), w)
        cols[k], valid[k] = v, wt >= 0.999
    g = texel_graph(geometry.triangles, geometry.uv, geometry.triangle_uv, w)
    raster = uv_raster(geometry.uv, geometry.triangle_uv, w)
    _, normals = surface_samples(raster, geometry.vertices, geometry.triangles)
    vn = valid.reshape(n, -1)[:, g.texels]
    if method == "single_view":
        vn = vn[[single_view]]
    anyv = vn.any(0)
    data = view_similarity_cost(normals, directions if method != "single_view" else directions[[single_view]], vn)
    lab_nodes = -np.ones(g.n, np.int64)
    if method == "graphcut":
        ids = np.flatnonzero(anyv)
        local = -np.ones(g.n, np.int64)
        local[ids] = np.arange(len(ids))
        e = np.concatenate([g.edges, g.seams]) if len(g.seams) else g.edges
        e = e[anyv[e[:, 0]] & anyv[e[:, 1]]]
        colors = cols.reshape(n, -1, 3)[:, g.texels][:, ids] / 255.0
        lab_nodes[ids] = alpha_expansion(data[ids], local[e], colors)
    elif method == "best_view":
        lab_nodes[anyv] = np.argmin(data[anyv], axis=1)
    else:
        lab_nodes[anyv] = single_view
    lab = -np.ones(w * w, np.int64)
    lab[g.texels] = lab_nodes
    return lab.reshape(w, w), cols, valid


def upsample_labels(lab_w: np.ndarray, views: UVViews, only: int | None = None) -> np.ndarray:
    """(S, S) labels at the views' size: nearest W label where that view sees the S texel, else
    the view that sees it best (``only``: that view or none)."""
    s = views.images.shape[1]
    lab = cv2.resize(lab_w.astype(np.int32), (s, s), interpolation=cv2.INTER_NEAREST).astype(np.int64)
    seen = views.quality > MIN_QUALITY
    if only is not None:
        return np.where(seen[only], only, -1)
    best = np.argmax(views.quality, axis=0)
    any_seen = seen.any(0)
    ok = (lab >= 0) & np.take_along_axis(seen, np.maximum(lab, 0)[None], 0)[0]
    return np.where(ok, lab, np.where(any_seen, best, -1))


def fuse_views(views: UVViews, directions: np.ndarray, geometry: TextureGeometry, *, method: str = "graphcut",
               poisson: bool = True, work_size: int = WORK_SIZE, single_view: int = 0,
               screen: float = SCREEN, poisson_size: int = POISSON_SIZE,
               coarse_size: int | None = COARSE_SIZE) -> FusedTexture:
    """One texture from the views (module docstring). views: photo.unwrap_views of the (stylized)
    views at the output size S; directions: view_directions(cameras)."""
    timings: dict = {}
    t0 = time.perf_counter()
    lab_w, _, _ = label_views(views, directions, geometry, method, work_size, single_view)
    timings["labels_s"] = round(time.perf_counter() - t0, 3)
    lab_s = upsample_labels(lab_w, views, only=single_view if method == "single_view" else None)
    sources = views.images  # uint8; complete_texture converts what it reads
    valid = views.quality > MIN_QUALITY
    texture, lab = complete_texture(sources, valid, lab_s, geometry, poisson=poisson, screen=screen,
                                    poisson_size=poisson_size, coarse_size=coarse_size, timings=timings)
    return FusedTexture(texture, lab, lab_s >= 0, timings)
