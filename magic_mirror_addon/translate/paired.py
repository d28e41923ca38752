"""Inference of the paired latent translator (numpy; ``kind = "paired"`` in translator.npz).

The paper's translator is ``C = D_Y(G(E_X(x))) + (x - D_X(E_X(x)))``. Here every piece is linear
and was fitted on pairs (magic_mirror_dev/train/paired.py): every synthesized caricature has the
regular face it was made from, so G is learned with a supervised L_pair instead of a cycle.

* E_X: the identity code z of the head's identity space, fitted jointly with the 46 expressions
  (the expression is explained away, so one person's frames share one code);
* G_s and D_Y, one matrix per trained exaggeration level s (0.5, 1, 1.5, 2): the caricature's
  displacement ``W_s [z, 1]`` (per-vertex metres), a ridge fit of (caricature of level s - input);
* the detail the code does not hold (free-form shape, the expression) is the input itself: the
  output is ``x + W_s [z, 1]``;
* a fold-aware limiter (``limit_gaps``): where the input is thin (nostril wing against the cheek or
  the upper lip), the displacement may not close a nearby vertex pair's gap below half the input's;
  the vertices that would are attenuated smoothly. Most faces are untouched.

Strength ``s`` picks the caricature of exaggeration level s, interpolated between the two nearest
trained levels (level 0 is the input): strength 2 is the level-2 caricature the data was made at,
not an extrapolation of strength 1. Region strengths do the same per vertex.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Iterable, Iterator

import numpy as np

from .errors import TranslatorError
from .base import TranslatorBase
from .smoothing import SMOOTH_MU, LatentSmoother

KIND = "paired"
GAP_RADIUS_M = 0.012  # vertex pairs this close on the template head are watched for closing gaps
GAP_KEEP = 0.5  # the caricature may close a watched pair's gap to this fraction of the input's, no more
SEAM_M = 0.012  # pairs with both ends this close to the mouth or eye holes may close (lips and lids touch)
LIMIT_ITERS = 6
LIMIT_SPREAD = 6  # rings over which an attenuation fades out
GUARD_GROUPS = ("nose", "mouth")  # the crossing guard watches these groups (nostrils, sill, lips, chin crease)
GUARD_REGION_M = 0.006  # and this much around them
GUARD_RADIUS_M = 0.003  # an edge and a triangle this close on the template (centres) are a watched pair,
GUARD_REACH = 1.0  # or closer than this many times the sum of their sizes (half the edge, the triangle's radius)
GUARD_STRETCH = 1.0  # the prefilter bound over the template's (half edge + triangle radius)
GUARD_OWN_M = 0.01  # pairs this close to a crossing the input already has are not guarded
GUARD_ITERS = 10  # halvings of the displacement around a crossing at most (1/1024: the input's own shape)


def gap_pairs(head, radius: float = GAP_RADIUS_M, seam: float = SEAM_M) -> np.ndarray:
    """(P, 2) vertex pairs of the face within ``radius`` on the template (edges and the pairs across thin
    gaps: nostril wing and cheek, nostril and upper lip), less those across the mouth and eye holes."""
    from scipy.spatial import cKDTree

    v, tri = np.asarray(head.vertices, np.float64), np.asarray(head.triangles)
    face = np.asarray(head.groups["face"], bool) | np.asarray(head.groups["nose"], bool)
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), 1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    rim = np.unique(uniq[count == 1])
    rim = rim[(np.asarray(head.groups["mouth"], bool) | np.asarray(head.groups["eyes"], bool))[rim]]
    near_hole = cKDTree(v[rim]).query(v)[0] < seam if len(rim) else np.zeros(len(v), bool)
    idx = np.flatnonzero(face)
    pairs = idx[cKDTree(v[idx]).query_pairs(radius, output_type="ndarray")]
    return pairs[~(near_hole[pairs[:, 0]] & near_hole[pairs[:, 1]])].astype(np.int32)


def limit_gaps(V: np.ndarray, D: np.ndarray, pairs: np.ndarray, keep: float = GAP_KEEP,
               iters: int = LIMIT_ITERS, smoother=None, spread: int = LIMIT_SPREAD) -> np.ndarray:
    """Fold-aware limiter: (N, V, 3) inputs and displacements -> displacements that never close a watched pair's
    gap e = x_j - x_i below ``keep`` of the input's along e (``e . (e + dD) >= keep |e|^2``), so the output does
    not fold or cut through itself where the input is thin. Each vertex's displacement is scaled by the smallest
    factor its pairs ask for; a few passes since a pair's ends scale differently."""
    i, j = pairs[:, 0], pairs[:, 1]
    out = D.copy()
    for n in range(len(V)):
        e = V[n, j] - V[n, i]
        ee = (e * e).sum(1)
        d = out[n]
        for _ in range(iters):
            closing = -(e * (d[j] - d[i])).sum(1)
            over = closing > (1.0 - keep) * ee
            if not over.any():
                break
            lam = np.ones(len(d), np.float32)
            f = ((1.0 - keep) * ee[over] / closing[over]).astype(np.float32)
            np.minimum.at(lam, i[over], f)
            np.minimum.at(lam, j[over], f)
            if smoother is not None and spread:  # a smooth attenuation (a hard one would crease the mesh)
                a = 1.0 - lam
                for _ in range(spread):
                    a = np.maximum(a, smoother @ a)
                lam = (1.0 - a).astype(np.float32)
            d = d * lam[:, None]
        out[n] = d
    return out


@dataclass(frozen=True)
class WatchedPairs:
    """The crossing guard's (edge, triangle) pairs: unique edges (E, 2) and triangles (T, 3), each pair's
    indices into them (P,), and the squared distance (P,) between the edge's midpoint and the triangle's
    centroid below which the pair can cross (m^2)."""
    edges: np.ndarray
    triangles: np.ndarray
    edge_of: np.ndarray
    triangle_of: np.ndarray
    bound2: np.ndarray


def crossing_candidates(head, region: float = GUARD_REGION_M, radius: float = GUARD_RADIUS_M,
                        seam: float = SEAM_M, groups: tuple[str, ...] = GUARD_GROUPS) -> "WatchedPairs":
    """The edges and triangles of the nose and mouth areas that lie within ``radius`` of each other
    on the template (or within ``GUARD_REACH`` times their sizes, where the mesh is coarser) and share no vertex: the pairs that can cut through each other where the nostril wing is thin
    (wing into its own inner side, into the sill or the upper lip). Pairs all within ``seam`` of the mouth
    or eye holes are left out, as in ``gap_pairs``."""
    from scipy.spatial import cKDTree

    from ..mesh.geometry import edges as mesh_edges

    v, tri = np.asarray(head.vertices, np.float64), np.asarray(head.triangles, np.int64)
    watched = np.logical_or.reduce([np.asarray(head.groups[g], bool) for g in groups])
    near = cKDTree(v[watched]).query(v)[0] < region
    e = mesh_edges(tri).astype(np.int64)
    e, t = e[near[e].all(1)], tri[near[tri].all(1)]
    mid, centre = v[e].mean(1), v[t].mean(1)
    reach = 0.5 * np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)  # half the edge, the triangle's radius
    rt = np.linalg.norm(v[t] - centre[:, None], axis=2).max(1)
    lists = cKDTree(centre).query_ball_point(mid, np.maximum(radius, GUARD_REACH * (reach + rt.max())))
    ei = np.repeat(np.arange(len(e)), [len(x) for x in lists])
    ti = np.concatenate([np.asarray(x, np.int64) for x in lists])
    close = np.linalg.norm(mid[ei] - centre[ti], axis=1) < np.maximum(radius, GUARD_REACH * (reach[ei] + rt[ti]))
    ei, ti = ei[close], ti[close]
    te = t[ti]
    adjacent = (te == e[ei, 0:1]).any(1) | (te == e[ei, 1:2]).any(1)
    ei, ti = ei[~adjacent], ti[~adjacent]
    ed = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), 1)  # hole rims, as gap_pairs
    uniq, count = np.unique(ed, axis=0, return_counts=True)
    rim = np.unique(uniq[count == 1])
    rim = rim[(np.asarray(head.groups["mouth"], bool) | np.asarray(head.groups["eyes"], bool))[rim]]
    if len(rim):
        near_hole = cKDTree(v[rim]).query(v)[0] < seam
        seam_pair = near_hole[e[ei]].all(1) & near_hole[t[ti]].all(1)
        ei, ti = ei[~seam_pair], ti[~seam_pair]
    # a segment that crosses a triangle has its midpoint within (half edge + triangle radius) of the centroid
    bound = GUARD_STRETCH * (reach[ei] + rt[ti])
    used_e, ei = np.unique(ei, return_inverse=True)
    used_t, ti = np.unique(ti, return_inverse=True)
    return WatchedPairs(e[used_e].astype(np.int32), t[used_t].astype(np.int32), ei.ravel().astype(np.int32),
                        ti.ravel().astype(np.int32), (bound.astype(np.float64) ** 2))


def _normals(v: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    return np.cross(v[triangles[:, 1]] - v[triangles[:, 0]], v[triangles[:, 2]] - v[triangles[:, 0]])


def _near_own_crossings(x: np.ndarray, edges: np.ndarray, triangles: np.ndarray, own: float) -> np.ndarray:
    """(P,) bool: the watched pairs with a vertex within ``own`` of a crossing the input ``x`` itself has."""
    from scipy.spatial import cKDTree

    from ..mesh.intersect import segment_hits_triangle

    hit = segment_hits_triangle(x[edges[:, 0]], x[edges[:, 1]], x[triangles[:, 0]], x[triangles[:, 1]], x[triangles[:, 2]])
    if not hit.any():
        return np.zeros(len(edges), bool)
    at = np.unique(np.concatenate([edges[hit].ravel(), triangles[hit].ravel()]))
    near = cKDTree(x[at]).query(x, distance_upper_bound=own)[0] < own
    return near[edges].any(1) | near[triangles].any(1)


def guard_crossings(V: np.ndarray, D: np.ndarray, watched: "WatchedPairs", smoother=None,
                    spread: int = LIMIT_SPREAD, iters: int = GUARD_ITERS, own: float = GUARD_OWN_M) -> np.ndarray:
    """Crossing guard: (N, V, 3) inputs and displacements -> displacements under which no watched edge
    (``crossing_candidates``) passes through its triangle unless it already does in the input. Where one
    would, the displacement of the pair's five vertices is halved (the attenuation faded over ``spread``
    rings, as in ``limit_gaps``) and the output tested again: at the limit the area is the input's own
    shape, which does not cross there. It catches the slides ``limit_gaps`` cannot see: a nostril wing
    lying within a millimetre of its own inner side, where no vertex pair's gap closes but a
    sub-millimetre tangential slide of the wing cuts through. Where the input already cuts through itself
    (an enrolled nostril), the pairs within ``own`` of its crossings are left alone: a crossing there is the
    input's own, moved, and halving around it would only crease the mesh. Once the guard has acted, a
    watched triangle flipped against the input's counts as a crossing too (the halving itself must not
    fold the fine triangles of the nostril)."""
    from ..mesh.intersect import segment_hits_triangle

    w = watched
    edges, triangles = w.edges[w.edge_of], w.triangles[w.triangle_of]  # (P, 2), (P, 3)
    a0, a1 = edges[:, 0], edges[:, 1]
    p0, p1, p2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    out = D.copy()
    for n in range(len(V)):
        x = V[n].astype(np.float64)
        d = out[n]
        skip = None  # the pairs near the input's own crossings, found when first needed
        normals = None  # the input's watched triangle normals, once the guard has acted
        for _ in range(iters):
            c = x + d
            gap = c[w.edges].mean(1)[w.edge_of] - c[w.triangles].mean(1)[w.triangle_of]
            hit = np.flatnonzero((gap * gap).sum(1) < w.bound2)  # only pairs this close can cross
            hit = hit[segment_hits_triangle(c[a0[hit]], c[a1[hit]], c[p0[hit]], c[p1[hit]], c[p2[hit]])]
            if len(hit) and skip is None:
                skip = _near_own_crossings(x, edges, triangles, own)
            hit = hit[~skip[hit]] if len(hit) else hit
            at = [edges[hit].ravel(), triangles[hit].ravel()]
            if normals is not None:  # what the halving moved must not flip: a flipped triangle counts too
                flipped = (normals * _normals(c, w.triangles)).sum(1) < 0
                at.append(w.triangles[flipped].ravel())
            at = np.concatenate(at)
            if not len(at):
                break
            if normals is None:
                normals = _normals(x, w.triangles)
            a = np.zeros(len(d), np.float32)
            a[at] = 0.5
            if smoother is not None and spread:
                for _ in range(spread):
                    a = np.maximum(a, smoother @ a)
            d = d * (1.0 - a)[:, None]
        out[n] = d
    return out


class PairedTranslator(TranslatorBase):
    """``translate(V, strength, region_strengths)``, ``translate_sequence``; codes via ``encode_regular``."""

    def __init__(self, arrays: dict[str, np.ndarray], source: str = "translator"):
        try:
            self.meta = json.loads(str(arrays["meta"]))
            self.mean = np.asarray(arrays["mean"], np.float32).reshape(-1)  # (3V,) metres
            self.encoder = np.ascontiguousarray(np.asarray(arrays["encoder"], np.float32).T)  # (3V, K)
            self.levels = np.asarray(arrays["levels"], np.float64)  # (L,) trained strengths, increasing
            self.maps = np.asarray(arrays["maps"], np.float32)  # (L, K + 1, 3V)
        except (KeyError, ValueError) as exc:
            raise TranslatorError(f"{source} is not a paired translator file ({exc}): rebuild it with "
                                  "`python -m magic_mirror_addon train-translator`") from exc
        if self.levels[0] <= 0 or np.any(np.diff(self.levels) <= 0) or len(self.maps) != len(self.levels):
            raise TranslatorError(f"{source}: levels {self.levels} must be positive and increasing, one map each")
        self.source = source
        self.n_vertices = int(self.meta["n_vertices"])
        self.latent_x = self.latent_y = int(self.encoder.shape[1])
        self._head = None
        self._limiter = None

    def _limit(self, V: np.ndarray, D: np.ndarray) -> np.ndarray:
        """The fold-aware limiter (``limit_gaps``) on the template's watched pairs, built once."""
        if self._limiter is None:
            from .regions import neighbour_average

            self._limiter = (gap_pairs(self.head), neighbour_average(self.head).astype(np.float32),
                             crossing_candidates(self.head))
        pairs, smoother, watched = self._limiter
        D = limit_gaps(V, D, pairs, smoother=smoother)
        return guard_crossings(V, D, watched, smoother=smoother)

    # ---- the three stages

    def encode_regular(self, V: np.ndarray) -> np.ndarray:
        """(N, V, 3) regular vertices (metres) -> (N, K) identity codes E_X(x)."""
        V = self._vertices(V)
        return (V.reshape(len(V), -1) - self.mean) @ self.encoder

    def latent_to_caricature(self, z: np.ndarray) -> np.ndarray:
        """The caricature code of level 1 is the regular code itself (G acts in ``displacement``)."""
        return np.atleast_2d(np.asarray(z, np.float32))

    def _level_displacement(self, z: np.ndarray, level: int) -> np.ndarray:
        m = self.maps[level]
        return (z @ m[:-1] + m[-1]).reshape(len(z), -1, 3)

    def displacement(self, z: np.ndarray, s) -> np.ndarray:
        """(N, V, 3) metres: G_s(z), the caricature displacement of level s (scalar or per vertex (V,)):
        piecewise linear in s between the trained levels (level 0 = the input), the last level
        held beyond it."""
        z = np.atleast_2d(np.asarray(z, np.float32))
        s = np.broadcast_to(np.asarray(s, np.float64).reshape(-1), (self.n_vertices,))
        grid = np.concatenate([[0.0], self.levels])
        out = np.zeros((len(z), self.n_vertices, 3), np.float32)
        for i in range(1, len(grid)):  # hat function of level i over the per-vertex strengths
            lo, mid = grid[i - 1], grid[i]
            hi = grid[i + 1] if i + 1 < len(grid) else np.inf
            w = np.where(s <= mid, (s - lo) / (mid - lo), (hi - s) / (hi - mid) if np.isfinite(hi) else 1.0)
            w = np.clip(w, 0.0, 1.0).astype(np.float32)
            if w.any():
                out += w[None, :, None] * self._level_displacement(z, i - 1)
        return out

    def caricature(self, V: np.ndarray) -> np.ndarray:
        """(N, V, 3) -> (N, V, 3): the level-1 caricature x + G_1(E_X(x))."""
        V = self._vertices(V)
        return V + self.displacement(self.encode_regular(V), 1.0)

    # ---- strength
    def strengths(self, strength: float = 1.0, region_strengths: dict[str, float] | None = None):
        """The scalar strength or, with region strengths, the per-vertex map (V,) (regions.py)."""
        return self.strength_field(strength, region_strengths)

    def translate(self, V: np.ndarray, strength: float = 1.0, region_strengths: dict[str, float] | None = None) -> np.ndarray:
        """(N, V, 3) or (V, 3) regular vertices -> the caricature of level ``strength`` (per region)."""
        single = np.asarray(V).ndim == 2
        Vb = self._vertices(V)
        s = self.strengths(strength, region_strengths)
        if np.isscalar(s) and s == 0:
            out = Vb.copy()
        else:
            out = (Vb + self._limit(Vb, self.displacement(self.encode_regular(Vb), s))).astype(np.float32)
        return out[0] if single else out

    def translate_sequence(self, frames: Iterable[np.ndarray], mu: float = SMOOTH_MU, strength: float = 1.0,
                           region_strengths: dict[str, float] | None = None) -> Iterator[np.ndarray]:
        """Stream frames (each (V, 3) or (n, V, 3)), smoothing the codes over time (smoothing.py)."""
        s = self.strengths(strength, region_strengths)
        smoother = LatentSmoother(mu)
        for chunk in frames:
            single = np.asarray(chunk).ndim == 2
            V = self._vertices(chunk)
            z = np.stack([smoother(c) for c in self.encode_regular(V)])
            out = V if (np.isscalar(s) and s == 0) else (V + self._limit(V, self.displacement(z, s))).astype(np.float32)
            yield out[0] if single else out
