"""Measures of a caricature translator (plain numpy; the training report and ``bench translate``
share them): expression preservation (the paper's Theta of ``L_ang``), identity consistency,
domain distance (a Frechet distance in a feature space fitted on the caricature domain) and jitter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg


def theta_error(inputs: np.ndarray, outputs: np.ndarray, head=None) -> float:
    """Mean absolute difference in degrees between Theta (fig:landmarks (b), ``L_ang``) of each
    input shape and of its caricature; (N, V, 3) both."""
    from .theta import theta  # the definition training's L_ang uses

    a = theta(np.asarray(inputs, np.float32), head)
    b = theta(np.asarray(outputs, np.float32), head)
    return float(np.degrees(np.abs(a - b)).mean())


def identity_ratio(codes: np.ndarray, person: np.ndarray) -> float:
    """Identity consistency: the spread of one person's codes (RMS distance of a person's frames
    from that person's mean, averaged over people) divided by the spread between people (RMS
    distance of the people's means from their mean). 0 = every frame of a person has one code."""
    z = np.asarray(codes, np.float64).reshape(len(codes), -1)
    p = np.asarray(person)
    ids = np.unique(p)
    if len(ids) < 2:
        raise ValueError("identity_ratio needs frames of at least two people")
    means = np.stack([z[p == i].mean(0) for i in ids])
    within = np.mean([np.sqrt(((z[p == i] - means[k]) ** 2).sum(1).mean()) for k, i in enumerate(ids)])
    between = np.sqrt(((means - means.mean(0)) ** 2).sum(1).mean())
    return float(within / max(between, 1e-30))


def identity_code(vertices: np.ndarray, head=None) -> np.ndarray:
    """(N, K) a model-independent identity code of any head shapes: the identity coefficients of a
    joint least-squares fit ``V ~ mean + basis^T c + deltas^T w`` (expression w explained away), in
    metres along the orthonormal identity basis."""
    if head is None:
        from ..head import load_head

        head = load_head()
    b = head.identity_basis.reshape(len(head.identity_basis), -1).astype(np.float64)
    d = head.expression_deltas.reshape(len(head.expression_deltas), -1).astype(np.float64)
    a = np.concatenate([b, d]).T  # (3V, K + 46)
    r = (np.asarray(vertices, np.float64) - head.vertices.astype(np.float64)).reshape(len(vertices), -1)
    sol, *_ = np.linalg.lstsq(a, r.T, rcond=None)
    return sol[: len(b)].T


@dataclass
class FeatureSpace:
    """A PCA of one domain's shapes: ``features(V)`` are the coefficients of ``(V - mean)``, in mm
    per vertex (RMS), so a Frechet distance in it reads in mm^2."""

    mean: np.ndarray  # (V*3,)
    basis: np.ndarray  # (D, V*3) orthonormal rows

    def project(self, x: np.ndarray) -> np.ndarray:
        """Coefficients of any (N, D) rows of the space's dimension (no unit scaling)."""
        return (np.asarray(x, np.float64).reshape(len(x), -1) - self.mean) @ self.basis.T

    def features(self, vertices: np.ndarray) -> np.ndarray:
        x = np.asarray(vertices, np.float64).reshape(len(vertices), -1) - self.mean
        return (x @ self.basis.T) * 1000.0 / np.sqrt(self.mean.size / 3)


def fit_feature_space(vertices: np.ndarray, dim: int = 32) -> FeatureSpace:
    """PCA feature space of (N, V, 3) shapes (fitted on the caricature domain for domain_distance)."""
    x = np.asarray(vertices, np.float64).reshape(len(vertices), -1)
    mean = x.mean(0)
    return FeatureSpace(mean, pca_basis(x - mean, dim))


def pca_basis(centred: np.ndarray, k: int) -> np.ndarray:
    """(k, D) leading principal directions of (N, D) centred rows, through the N x N Gram matrix
    (N << D here: thousands of shapes of 9,780 coordinates)."""
    g = centred @ centred.T
    w, u = np.linalg.eigh(g)
    order = np.argsort(w)[::-1][:k]
    w, u = w[order], u[:, order]
    b = (u.T @ centred) / np.sqrt(np.maximum(w, 1e-30))[:, None]
    return b


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Frechet distance between Gaussians fitted to feature sets a (N, D) and b (M, D):
    ``|mu_a - mu_b|^2 + tr(S_a + S_b - 2 (S_a S_b)^(1/2))`` (as in FID)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    mu = a.mean(0) - b.mean(0)
    sa, sb = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    root = scipy.linalg.sqrtm(sa @ sb)
    root = np.real(root)
    return float(mu @ mu + np.trace(sa + sb - 2 * root))


def domain_distance(space: FeatureSpace, a: np.ndarray, b: np.ndarray) -> float:
    """Frechet distance (mm^2) between two sets of shapes (N, V, 3) in ``space``."""
    return frechet_distance(space.features(a), space.features(b))


def jitter(sequence: np.ndarray) -> float:
    """Mean norm of the per-vertex second difference over time of (F, V, 3) vertices, in mm per
    frame squared."""
    v = np.asarray(sequence, np.float64)
    if len(v) < 3:
        raise ValueError("jitter needs at least 3 frames")
    d2 = v[2:] - 2 * v[1:-1] + v[:-2]
    return float(np.linalg.norm(d2, axis=-1).mean() * 1000.0)


# ---- likeness: is the caricature of the person? (issue 16)


def rigid_align(src: np.ndarray, dst: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(N, V, 3) ``src`` moved by the rotation + translation that best maps its ``idx`` vertices onto
    ``dst``'s (Kabsch, per shape): a caricature compared on its face after a rigid fit on the skull."""
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    out = np.empty_like(src)
    for i in range(len(src)):
        a, b = src[i][idx], dst[i][idx]
        ca, cb = a.mean(0), b.mean(0)
        u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
        d = np.sign(np.linalg.det(u @ vt))
        r = u @ np.diag([1.0, 1.0, d]) @ vt
        out[i] = (src[i] - ca) @ r + cb
    return out


def likeness(inputs: np.ndarray, outputs: np.ndarray, mean: np.ndarray, face: np.ndarray,
             skull: np.ndarray, subset: np.ndarray | None = None) -> dict[str, float]:
    """Likeness of caricatures C of regular faces V (N, V, 3) against the mean head M (V, 3), on the
    ``face`` vertices after a rigid fit of C onto V on the ``skull`` vertices:

    * exaggeration_gain: mean over people of <C - M, V - M> / |V - M|^2 (1: the input, < 1: toward
      the mean, 2: the deviation doubled);
    * specific_cos: each person's change C - V minus the change common to all (the mean change),
      cosine with the person's deviation V - M, averaged;
    * likeness_top1: with the common change removed, the share of caricatures whose most similar
      input (cosine of the deviations from M) is their own, among all N.

    ``subset``: average the figures over these people only (the common change, and the inputs
    retrieved among, stay all N)."""
    V = np.asarray(inputs, np.float64)
    C = rigid_align(outputs, V, np.flatnonzero(skull))
    m = np.asarray(mean, np.float64)
    dv = (V - m)[:, face].reshape(len(V), -1)
    dc = (C - m)[:, face].reshape(len(V), -1)
    gain = (dc * dv).sum(1) / np.maximum((dv * dv).sum(1), 1e-30)
    change = dc - dv
    spec = change - change.mean(0)
    ns = np.linalg.norm(spec, axis=1)
    cos = (spec * dv).sum(1) / np.maximum(ns * np.linalg.norm(dv, axis=1), 1e-30)
    cos = np.where(ns > 1e-9, cos, 0.0)  # no person-specific change at all (the identity map): 0
    q = dc - change.mean(0)
    qn = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-30)
    vn = dv / np.maximum(np.linalg.norm(dv, axis=1, keepdims=True), 1e-30)
    hit = np.argmax(qn @ vn.T, 1) == np.arange(len(V))
    sel = np.arange(len(V)) if subset is None else np.asarray(subset)
    return {"likeness_top1": float(hit[sel].mean()), "exaggeration_gain": float(gain[sel].mean()),
            "specific_cos": float(cos[sel].mean())}


def region_displacement_mm(inputs: np.ndarray, outputs: np.ndarray, masks: dict[str, np.ndarray]) -> dict[str, float]:
    """Mean per-vertex displacement |C - V| (mm) over each region's vertices."""
    d = np.linalg.norm(np.asarray(outputs, np.float64) - np.asarray(inputs, np.float64), axis=2) * 1000.0
    return {name: float(d[:, m].mean()) for name, m in masks.items()}
