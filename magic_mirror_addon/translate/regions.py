"""Per-region exaggeration strengths through the head's vertex groups.

Regions: the head groups (face, eyes, mouth, nose, ears, scalp, neck) and two made from them,
``forehead`` (face above the eyes) and ``chin_jaw`` (face below the mouth's centre line, outside mouth
and nose). Each region's mask is diffused a few steps over the mesh so strengths blend without seams,
and kept at 1 on the region itself (``max(mask, diffused)``), so that every vertex of a region gets its
slider's strength (a small region such as the chin would otherwise never reach it: diffused, its
weight peaked at 0.64); per vertex, s_v = s + sum_r w_r(v) (s_r - s) with the weights normalised to
sum to at most 1.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import TranslatorError

REGIONS = ("nose", "chin_jaw", "forehead", "ears", "eyes", "mouth")
SMOOTH_STEPS = 4


def region_masks(head) -> dict[str, np.ndarray]:
    g = head.groups
    z = head.vertices[:, 2]
    face = g["face"]
    out = {k: v.copy() for k, v in g.items()}
    eye_top = z[g["eyes"]].max()
    out["forehead"] = face & ~g["eyes"] & (z > eye_top)
    mouth_mid = np.median(z[g["mouth"]])
    out["chin_jaw"] = face & ~g["mouth"] & ~g["nose"] & (z < mouth_mid)
    return out


def neighbour_average(head) -> sp.csr_matrix:
    """(V, V) row-stochastic: each vertex's mean over itself and its mesh neighbours."""
    from .hierarchy import mesh_adjacency

    a = mesh_adjacency(head.n_vertices, head.triangles) + sp.identity(head.n_vertices)
    d = np.asarray(a.sum(1)).ravel()
    return (sp.diags(1.0 / d) @ a).tocsr()


def region_weights(head, names) -> dict[str, np.ndarray]:
    masks = region_masks(head)
    unknown = [n for n in names if n not in masks]
    if unknown:
        raise TranslatorError(f"unknown region(s) {', '.join(unknown)}: use {', '.join(sorted(masks))}")
    S = neighbour_average(head)
    w = {}
    for n in names:
        m = masks[n].astype(np.float64)
        for _ in range(SMOOTH_STEPS):
            m = S @ m
        w[n] = np.maximum(m, masks[n])
    total = np.maximum(1.0, sum(w.values())) if w else 1.0
    return {n: (v / total).astype(np.float32) for n, v in w.items()}


def strength_map(head, strength: float, region_strengths: dict[str, float] | None) -> np.ndarray | float:
    """Per-vertex strength (V,) or the scalar ``strength`` when no region is given."""
    if not region_strengths:
        return float(strength)
    w = region_weights(head, list(region_strengths))
    s = np.full(head.n_vertices, float(strength), np.float32)
    for n, v in region_strengths.items():
        s += w[n] * (float(v) - float(strength))
    return s

