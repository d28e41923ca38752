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

            self._limiter = (gap_pairs(self.head), neighbour_average(self.head).astype(np.float32))
        pairs, smoother = self._limiter
        return limit_gaps(V, D, pairs, smoother=smoother)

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
