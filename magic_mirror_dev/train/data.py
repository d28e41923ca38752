"""Training data of the caricature translator, synthesized on the head model (paper: "3D Style
Translation", Implementation Details: a regular domain of 180 identities x expressions, a caricature
domain of exaggerated heads, and its augmentation by deformation transfer to 47 expressions).

The paper's sets are not public, so every shape here is made from the head model, seeded:

* regular domain X: identities from the identity prior (``sample_clean_identity``) plus smooth
  free-form detail along the normals, each with a neutral and sparse mixes of the 46 expressions,
  transferred onto the person by deformation transfer (as enrollment builds a person's rig);
* caricature domain Y1: independently drawn identities exaggerated by a random mix of
  (a) scaled deviation from the mean head in identity space, masked to the face,
  (b) low-pass masked EDFM (only the broad deviation of the face is scaled),
  (c) one face-only Poisson solve of per-triangle gradient scales ``s`` = the curvature-driven
      field of Sela, Aflalo & Kimmel 2015 (``s = (|K| / mean|K|)^gamma``) times local feature
      factors (nose, chin, jaw, forehead, ears, eyes, cheeks, lips), each grown or shrunk,
  (d) a cranium stretch, and linear expressions, some strong;
* caricature domain Y2: caricature neutrals of the same recipe with all 46 expressions by
  deformation transfer (``enroll.blendshapes.transfer_expressions``), labelled by identity.

Every accepted shape is free of self-intersections (outside the eyelid and inner-lip seams, where
the rig's own expressions close the holes), has at most ``MAX_FLIPS`` triangles whose normal turned
by more than 90 degrees against the unexaggerated reference, and no triangle shrunk below
``MIN_AREA_RATIO`` of it. A failed draw backs all strengths off to x0.75, then x0.5, then is
redrawn. Every shape's random stream is derived from (seed, domain, index), so the data does not
depend on the number of worker processes.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from magic_mirror_addon.enroll.blendshapes import transfer_expressions
from magic_mirror_addon.head import HeadModel, load_head
from magic_mirror_addon.mesh.geometry import vertex_normals
from magic_mirror_addon.mesh.intersect import IntersectionChecker, min_area_ratio, normal_flips
from magic_mirror_addon.mesh.laplacian import cotangent_laplacian, factorize_spd, gradient_operator

FORMAT_VERSION = 1
Y2_BLOCK = 200  # Y2 identities per partial write
MAX_FLIPS = 5
MIN_AREA_RATIO = 0.05
BACKOFF = (1.0, 0.75, 0.5)
MOUTH_SEAM_M = 0.012  # inner lip roll: lips press together there by design
EYE_SEAM_M = 0.010  # eyelid margins: blinks close the eye holes
LOWPASS_T = 1e-4  # m^2: heat smoothing of about 1 cm for the low-pass EDFM
DETAIL_T = 4e-4  # m^2: about 2 cm bumps for the free-form detail

# local feature regions: (landmarks of the centre, radius m)
FEATURES = {
    "nose": ((4, 1, 6, 195), 0.022),
    "chin": ((152, 175, 199), 0.022),
    "jaw": ((172, 136, 397, 365), 0.028),
    "forehead": ((10, 151, 108, 337), 0.035),
    "eyes": ((159, 145, 33, 133, 386, 374, 263, 362), 0.016),
    "cheeks": ((50, 280, 205, 425), 0.024),
    "lips": ((0, 17, 13, 14, 61, 291), 0.02),
}
# log-uniform factor ranges of each local feature (shrink as well as grow)
FEATURE_RANGES = {
    "nose": (0.7, 2.2), "chin": (0.75, 1.8), "jaw": (0.8, 1.6), "forehead": (0.85, 1.5),
    "ears": (0.8, 1.6), "eyes": (0.75, 1.6), "cheeks": (0.8, 1.6), "lips": (0.8, 1.7),
}
FEATURE_NAMES = tuple(FEATURE_RANGES)


try:  # the project's base error, where it exists
    from magic_mirror_addon.errors import MagicMirrorError as _BaseError
except ImportError:  # pragma: no cover
    _BaseError = RuntimeError


class DataSynthesisError(_BaseError):
    """The data could not be synthesized (the message says what to change)."""


# --------------------------------------------------------------------------------------------
# operators on the mean head, built once per process


@dataclass
class HeadOps:
    head: HeadModel
    mean: np.ndarray  # (V, 3) float64
    lap: sp.csr_matrix  # cotangent Laplacian of the mean head
    mass: np.ndarray  # (V,) lumped vertex areas m^2
    lowpass: object  # factorization of M + t L
    detail: object  # factorization of M + t_detail L
    face_w: np.ndarray  # (V,) 1 on the face, smooth falloff over scalp and neck, 0 near the ears
    feature_w: dict  # name -> (V,) weight in [0, 1]
    grad: sp.csr_matrix  # (3T, V)
    grad_t_area: sp.csr_matrix  # G^T A
    free: np.ndarray  # vertices solved in the face-only Poisson solve
    fixed: np.ndarray
    poisson: object  # factorization of L[free, free]
    lap_free_fixed: sp.csr_matrix
    checker: IntersectionChecker
    ear_w: np.ndarray  # (V,) 1 on the ears, 0 one centimetre away
    check_triangles: np.ndarray  # triangles outside the seams
    brow_z: float
    source_deltas: np.ndarray  # (46, V, 3) float64 expression deltas of the mean head
    expr_moving: np.ndarray  # (46, V) bool


def _boundary_vertices(tri: np.ndarray) -> np.ndarray:
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), 1)
    u, c = np.unique(e, axis=0, return_counts=True)
    return np.unique(u[c == 1])


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _dist_to(points: np.ndarray, v: np.ndarray) -> np.ndarray:
    return cKDTree(points).query(v)[0]


@lru_cache(maxsize=2)
def head_ops(head_path: str | None = None) -> HeadOps:
    head = load_head(head_path)
    v = head.vertices.astype(np.float64)
    tri = head.triangles.astype(np.int64)
    n = len(v)
    lap = cotangent_laplacian(v, tri)
    grad, area = gradient_operator(v, tri)
    mass = np.zeros(n)
    for k in range(3):
        np.add.at(mass, tri[:, k], area / 3)
    m = sp.diags(mass)
    lowpass = factorize_spd(m + LOWPASS_T * lap)
    detail = factorize_spd(m + DETAIL_T * lap)
    g = head.groups
    face_d = _dist_to(v[g["face"]], v)
    ear_d = _dist_to(v[g["ears"]], v)
    face_w = (1 - _smoothstep(face_d / 0.04)) * _smoothstep((ear_d - 0.02) / 0.02)
    lm = head.landmarks(head.vertices).astype(np.float64)
    feature_w = {}
    for name, (idx, radius) in FEATURES.items():
        feature_w[name] = 1 - _smoothstep(_dist_to(lm[list(idx)], v) / radius)
    feature_w["ears"] = np.where(g["ears"], 1.0, 1 - _smoothstep(ear_d / 0.008))
    # face-only Poisson solve: the face, the ears and a band around them; the rest stays put
    free_mask = (face_d < 0.05) | (ear_d < 0.02)
    free, fixed = np.flatnonzero(free_mask), np.flatnonzero(~free_mask)
    lap_c = lap.tocsc()
    poisson = factorize_spd(lap_c[free][:, free])
    lap_ff = lap.tocsr()[free][:, fixed].tocsr()
    weight = sp.diags(np.repeat(area, 3))
    grad_t_area = (grad.T @ weight).tocsr()
    # seams: vertices near the mouth and eye holes (the neck rim is far from everything else)
    bv = _boundary_vertices(tri)
    mouth_b = bv[g["mouth"][bv] | (_dist_to(v[g["mouth"]], v[bv]) < 0.01)]
    eyes_b = bv[g["eyes"][bv] | (_dist_to(v[g["eyes"]], v[bv]) < 0.01)]
    ignore = np.zeros(n, bool)
    if len(mouth_b):
        ignore |= _dist_to(v[mouth_b], v) < MOUTH_SEAM_M
    if len(eyes_b):
        ignore |= _dist_to(v[eyes_b], v) < EYE_SEAM_M
    checker = IntersectionChecker(tri, n, ignore=ignore, coarse=g["scalp"] | g["neck"])
    ear_w = np.where(g["ears"], 1.0, 1 - _smoothstep(ear_d / 0.01))
    check_triangles = tri[~ignore[tri].all(1)]
    brow = lm[[105, 334, 66, 296]]
    deltas = head.expression_deltas.astype(np.float64)
    return HeadOps(head, v, lap, mass, lowpass, detail, face_w, feature_w, grad, grad_t_area, free, fixed,
                   poisson, lap_ff, checker, ear_w, check_triangles, float(brow[:, 2].mean()), deltas,
                   np.abs(deltas).max(2) > 1e-7)


# --------------------------------------------------------------------------------------------
# checks


def _flips(ops: HeadOps, vertices: np.ndarray, reference: np.ndarray) -> int:
    """Flipped triangles outside the seams (the eyelid margins and inner lips fold by design)."""
    return normal_flips(vertices, reference, ops.check_triangles)


def shape_ok(ops: HeadOps, vertices: np.ndarray, reference: np.ndarray, moving: np.ndarray | None = None,
             intersections: bool = True) -> bool:
    """No self-intersection outside the seams (unless ``intersections`` is False), <= MAX_FLIPS
    flipped normals and no collapsed triangle against ``reference`` (the same person and
    expression, unexaggerated)."""
    tri = ops.head.triangles
    if not np.all(np.isfinite(vertices)):
        return False
    if _flips(ops, vertices, reference) > MAX_FLIPS:
        return False
    if min_area_ratio(vertices, reference, tri) < MIN_AREA_RATIO:
        return False
    return not intersections or ops.checker.count(vertices, moving) == 0


# --------------------------------------------------------------------------------------------
# identities


def calm_ears(ops: HeadOps, coef: np.ndarray, beta: float) -> np.ndarray:
    """(V, 3) the identity's shape with the non-rigid part of its ear deviation scaled by 1 - beta:
    each ear keeps its mean displacement (where the head puts it) but bends less."""
    head = ops.head
    d = np.tensordot(np.asarray(coef, np.float64), head.identity_basis.astype(np.float64), 1)
    ears = head.groups["ears"]
    out = d.copy()
    for side in (ops.mean[:, 0] > 0, ops.mean[:, 0] <= 0):
        t = d[ears & side].mean(0)
        w = ops.ear_w * side
        out -= beta * w[:, None] * (d - t)
    return ops.mean + out


def sample_clean_identity(ops: HeadOps, rng: np.random.Generator, scale: float = 1.0,
                          tries: int = 20, ears_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(coefficients (K,), vertices (V, 3)) of an identity from the prior that does not
    self-intersect. The ear sliders of the identity space push the ear into the head or fold it for
    about a third of the 1-sigma draws; such a draw keeps each ear's mean displacement but bends its
    ears less (``calm_ears`` at 0.5, 0.75, 1) before it is redrawn, so the ears stay varied but
    never cut the skull. The returned vertices are the shape to use (not basis @ coefficients).
    ``ears_only``: test only the ears against the rest (for a shape that is checked whole later)."""
    head = ops.head
    moving = ops.ear_w > 0 if ears_only else None
    for _ in range(tries):
        c = head.sample_identity(rng, scale)
        for beta in (0.0, 0.5, 0.75, 1.0):
            v = calm_ears(ops, c, beta) if beta else head.shape(c).astype(np.float64)
            if _flips(ops, v, head.vertices) <= MAX_FLIPS and ops.checker.count(v, moving) == 0:
                return c.astype(np.float32), v
    raise DataSynthesisError("no clean identity in 20 draws: the head model's identity space looks broken; "
                             "rebuild it with `python tools/rebuild_head.py`")


def free_form_detail(ops: HeadOps, vertices: np.ndarray, rng: np.random.Generator, rms: float) -> np.ndarray:
    """(V, 3) smooth random bumps (about 2 cm wide) along the normals, ``rms`` metres on the face."""
    noise = rng.standard_normal(len(vertices))
    smooth = ops.detail.solve(ops.mass * noise)
    w = np.maximum(ops.face_w, 0.3)
    smooth = smooth * w
    r = np.sqrt(np.mean(smooth[ops.face_w > 0.5] ** 2))
    n = vertex_normals(vertices, ops.head.triangles).astype(np.float64)
    return (rms / max(r, 1e-12)) * smooth[:, None] * n


def sparse_expression(rng: np.random.Generator, n_expr: int, strong: bool = False,
                      names: list[str] | None = None) -> np.ndarray:
    """(46,) a sparse mix: 1-4 expressions (a left/right twin now and then) at 0.2-1 (strong: 0.6-1).
    ``names``: the expression names (default: the head model's)."""
    EXPRESSION_NAMES = list(names) if names is not None else load_head().expression_names
    w = np.zeros(n_expr, np.float32)
    k = int(min(1 + rng.poisson(1.0), 4))
    for i in rng.choice(n_expr, k, replace=False):
        w[i] = rng.uniform(0.6, 1.0) if strong else rng.uniform(0.2, 1.0)
        name = EXPRESSION_NAMES[i] if n_expr == len(EXPRESSION_NAMES) else ""
        twin = name.replace("Left", "Right") if "Left" in name else name.replace("Right", "Left")
        if twin != name and twin in EXPRESSION_NAMES and rng.random() < 0.4:
            w[EXPRESSION_NAMES.index(twin)] = w[i] * rng.uniform(0.7, 1.0)
    return w


# --------------------------------------------------------------------------------------------
# exaggeration (caricature domain)


def sela_scales(ops: HeadOps, vertices: np.ndarray, gamma: float) -> np.ndarray:
    """(T,) per-triangle gradient scales of Sela, Aflalo & Kimmel 2015: ``(|K| / mean|K|)^gamma``
    with K the Gaussian curvature (angle deficit over vertex area, lightly smoothed), clipped to
    expand only (0.8-3) and blended to 1 off the face."""
    tri = ops.head.triangles
    v = np.asarray(vertices, np.float64)
    n = len(v)
    ang = np.zeros(n)
    for k in range(3):
        a, b, c = v[tri[:, k]], v[tri[:, (k + 1) % 3]], v[tri[:, (k + 2) % 3]]
        u, w = b - a, c - a
        cosang = (u * w).sum(1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-20)
        np.add.at(ang, tri[:, k], np.arccos(np.clip(cosang, -1, 1)))
    kv = (2 * np.pi - ang) / np.maximum(ops.mass, 1e-12)
    kv[_boundary_cache(ops)] = 0.0
    adj = _adjacency_cache(ops)
    for _ in range(2):
        kv = 0.5 * kv + 0.5 * (adj @ kv)
    kf = np.abs(kv[tri]).mean(1)
    fw = ops.face_w[tri].mean(1)
    area = ops.mass[tri].sum(1)  # proportional to the triangle areas
    kbar = float((kf * area * fw).sum() / max((area * fw).sum(), 1e-20))
    s = np.clip((kf / max(kbar, 1e-20)) ** gamma, 0.8, 3.0)
    return s ** fw


_BOUNDARY: dict[int, np.ndarray] = {}
_ADJ: dict[int, sp.csr_matrix] = {}


def _boundary_cache(ops: HeadOps) -> np.ndarray:
    key = id(ops)
    if key not in _BOUNDARY:
        _BOUNDARY[key] = _boundary_vertices(ops.head.triangles)
    return _BOUNDARY[key]


def _adjacency_cache(ops: HeadOps) -> sp.csr_matrix:
    key = id(ops)
    if key not in _ADJ:
        from magic_mirror_addon.mesh.geometry import vertex_adjacency

        a = vertex_adjacency(ops.head.triangles, ops.head.n_vertices)
        deg = np.asarray(a.sum(1)).ravel()
        _ADJ[key] = (sp.diags(1.0 / np.maximum(deg, 1)) @ a).tocsr()
    return _ADJ[key]


def feature_scales(ops: HeadOps, factors: dict[str, float]) -> np.ndarray:
    """(T,) per-triangle gradient scales ``prod_r s_r^(w_r)`` of the local feature factors."""
    tri = ops.head.triangles
    log_s = np.zeros(len(tri))
    for name, f in factors.items():
        log_s += np.log(f) * ops.feature_w[name][tri].mean(1)
    return np.exp(log_s)


def poisson_scale(ops: HeadOps, vertices: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Gradient-domain exaggeration: ``L x' = G^T A (s G x)`` on the face, ears and a band around
    them, the rest of the head held where it is (one prefactorized solve)."""
    x = np.asarray(vertices, np.float64)
    jac = (ops.grad @ x).reshape(-1, 3, 3) * s[:, None, None]
    rhs = ops.grad_t_area @ jac.reshape(-1, 3)
    out = x.copy()
    out[ops.free] = ops.poisson.solve(rhs[ops.free] - ops.lap_free_fixed @ x[ops.fixed])
    return out


def lowpass_edfm(ops: HeadOps, vertices: np.ndarray, k: float) -> np.ndarray:
    """EDFM on the low frequencies: ``v + (k - 1) w S(v - m)`` with ``S = (M + t L)^-1 M``."""
    d = np.asarray(vertices, np.float64) - ops.mean
    smooth = ops.lowpass.solve(ops.mass[:, None] * d)
    return vertices + (k - 1) * ops.face_w[:, None] * smooth


def cranium_stretch(ops: HeadOps, vertices: np.ndarray, up: float, wide: float) -> np.ndarray:
    """A monotone vertical stretch above the brows (``up``) and a widening of the skull (``wide``)."""
    v = np.asarray(vertices, np.float64).copy()
    z = v[:, 2] - ops.brow_z
    tau = 0.01
    soft = tau * np.logaddexp(0.0, z / tau)  # smooth max(z, 0)
    v[:, 2] += (up - 1.0) * soft
    sig = 1.0 / (1.0 + np.exp(-z / 0.02))
    v[:, 0] *= 1.0 + (wide - 1.0) * sig
    return v


@dataclass
class CaricatureStyle:
    """The random parameters of one caricature (stored with the shape as its labels)."""

    coef_k: float = 1.0  # (a) identity deviation scale on the face
    edfm_k: float = 1.0  # (b) low-pass EDFM factor
    gamma: float = 0.0  # (c) Sela exponent
    features: dict | None = None  # (c) local feature factors
    up: float = 1.0  # (d) cranium stretch
    wide: float = 1.0

    def scaled(self, t: float) -> "CaricatureStyle":
        """The same style with every strength multiplied by t (in log space for the factors)."""
        return CaricatureStyle(1 + t * (self.coef_k - 1), 1 + t * (self.edfm_k - 1), t * self.gamma,
                               {k: float(f ** t) for k, f in (self.features or {}).items()},
                               1 + t * (self.up - 1), 1 + t * (self.wide - 1))

    def vector(self) -> np.ndarray:
        f = self.features or {}
        return np.array([self.coef_k, self.edfm_k, self.gamma, self.up, self.wide]
                        + [f.get(n, 1.0) for n in FEATURE_NAMES], np.float32)


STYLE_FIELDS = ("coef_k", "edfm_k", "gamma", "up", "wide") + tuple(f"feature_{n}" for n in FEATURE_NAMES)


def sample_style(rng: np.random.Generator) -> CaricatureStyle:
    """A random mix: no single rule makes the whole domain (each part is on with its own chance)."""
    st = CaricatureStyle()
    r = rng.random()
    if r < 0.25:
        st.coef_k = rng.uniform(1.3, 2.0)
    elif r < 0.85:
        st.edfm_k = rng.uniform(1.5, 2.5)
    if rng.random() < 0.6:
        st.gamma = rng.uniform(0.0, 0.5)
    if rng.random() < 0.7 or (st.coef_k == 1 and st.edfm_k == 1 and st.gamma == 0):
        names = rng.choice(FEATURE_NAMES, int(rng.integers(1, 4)), replace=False)
        st.features = {str(n): float(np.exp(rng.uniform(*np.log(FEATURE_RANGES[str(n)])))) for n in names}
    if rng.random() < 0.4:
        st.up = rng.uniform(0.9, 1.3)
        st.wide = rng.uniform(0.95, 1.15)
    return st


def exaggerate(ops: HeadOps, coef: np.ndarray, plain: np.ndarray, style: CaricatureStyle) -> np.ndarray:
    """(V, 3) the caricature of identity ``coef`` (plain shape ``plain``) in ``style``."""
    v = np.asarray(plain, np.float64)
    if style.coef_k != 1.0:  # (a) scaled deviation in identity space, masked to the face
        v = v + (style.coef_k - 1) * ops.face_w[:, None] * (v - ops.mean)
    if style.edfm_k != 1.0:  # (b)
        v = lowpass_edfm(ops, v, style.edfm_k)
    s = np.ones(len(ops.head.triangles))
    if style.gamma > 0:
        s *= sela_scales(ops, v, style.gamma)
    if style.features:
        s *= feature_scales(ops, style.features)
    if np.any(s != 1.0):  # (c)
        v = poisson_scale(ops, v, s)
    if style.up != 1.0 or style.wide != 1.0:  # (d)
        v = cranium_stretch(ops, v, style.up, style.wide)
    return v


def caricature_neutral(ops: HeadOps, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, CaricatureStyle]:
    """(coefficients, caricature neutral vertices, style) of one new caricature identity."""
    while True:
        coef, plain = sample_clean_identity(ops, rng, rng.uniform(0.8, 1.2), ears_only=True)
        style = sample_style(rng)
        for t in BACKOFF:
            st = style.scaled(t)
            v = exaggerate(ops, coef, plain, st)
            if shape_ok(ops, v, plain):
                return coef, v, st


# --------------------------------------------------------------------------------------------
# one item of each domain (pure functions of their random stream)


def _rng(seed: int, domain: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), domain, int(index)]))


DOMAINS = {"X": 1, "Y1": 2, "Y2": 3, "X_heldout": 11, "Y1_heldout": 12, "Y2_heldout": 13}


def make_x_identity(seed: int, domain: str, index: int, n_expressions: int, detail_mm: float = 1.0,
                    head_path: str | None = None, check_all: bool | None = None) -> dict:
    """One regular identity: ``n_expressions`` shapes (the first is the neutral), its expression
    rig by deformation transfer of the head model's 46 onto the person.

    Every shape is checked for flips and collapsed triangles; the self-intersection test (the
    costly part) runs on the neutral and on the strong mixes, and on every mix with ``check_all``
    (default: the held-out sets)."""
    if check_all is None:
        check_all = domain.endswith("_heldout")
    ops = head_ops(head_path)
    rng = _rng(seed, DOMAINS[domain], index)
    head = ops.head
    while True:
        coef, plain = sample_clean_identity(ops, rng, rng.uniform(0.8, 1.2))
        neutral = plain + free_form_detail(ops, plain, rng, rng.uniform(0.3, 1.0) * detail_mm * 1e-3)
        if shape_ok(ops, neutral, plain):
            break
    rig = transfer_expressions(ops.mean, ops.source_deltas, neutral, head.triangles).astype(np.float64)
    shapes = [neutral]
    weights = [np.zeros(len(rig), np.float32)]
    while len(shapes) < n_expressions:
        strong = rng.random() < 0.2
        w = sparse_expression(rng, len(rig), strong=strong)
        moving = ops.expr_moving[w > 0].any(0)
        for t in BACKOFF:
            v = neutral + np.tensordot(w * t, rig, 1)
            ref = head.vertices + np.tensordot(w * t, ops.source_deltas, 1)
            if shape_ok(ops, v, ref + (neutral - head.vertices), moving, intersections=check_all or strong):
                shapes.append(v)
                weights.append((w * t).astype(np.float32))
                break
    return {"vertices": np.asarray(shapes, np.float32), "weights": np.asarray(weights, np.float32),
            "coef": coef}


def make_y1_shape(seed: int, domain: str, index: int, head_path: str | None = None) -> dict:
    """One caricature: a new identity in a random style, with a random expression 60 % of the time
    (strong in a quarter of those), added linearly after the exaggeration."""
    ops = head_ops(head_path)
    rng = _rng(seed, DOMAINS[domain], index)
    head = ops.head
    while True:
        coef, plain = sample_clean_identity(ops, rng, rng.uniform(0.8, 1.2), ears_only=True)
        style = sample_style(rng)
        w = np.zeros(len(head.expression_names), np.float32)
        if rng.random() < 0.6:
            w = sparse_expression(rng, len(w), strong=rng.random() < 0.25)
        for t in BACKOFF:
            st = style.scaled(t)
            base = exaggerate(ops, coef, plain, st)
            ref = plain + np.tensordot(w, ops.source_deltas, 1)
            v = base + np.tensordot(w, ops.source_deltas, 1)
            if shape_ok(ops, v, ref):
                return {"vertices": v.astype(np.float32), "weights": w, "coef": coef, "style": st.vector()}


# expressions that press one region against another (cheek into the lower lid, the nose wing into
# the cheek, the upper lip toward the nose): the ones the Y2 self-intersection test runs on
CONTACT_EXPRESSIONS = ("cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeSquintLeft", "eyeSquintRight",
                       "noseSneerLeft", "noseSneerRight", "mouthSmileLeft", "mouthSmileRight", "mouthUpperUpLeft",
                       "mouthUpperUpRight", "jawOpen", "mouthClose", "mouthPucker", "mouthFunnel")


def make_y2_identity(seed: int, domain: str, index: int, head_path: str | None = None,
                     check_all: bool | None = None) -> dict:
    """One caricature identity with its 47 expressions (neutral + the 46 at weight 1) by deformation
    transfer; ``valid`` marks the expressions that passed the checks (the neutral always does).
    Flips and collapsed triangles are checked on all; self-intersection on the neutral and on the
    CONTACT_EXPRESSIONS (every expression with ``check_all``, default: the held-out sets)."""
    if check_all is None:
        check_all = domain.endswith("_heldout")
    ops = head_ops(head_path)
    rng = _rng(seed, DOMAINS[domain], index)
    head = ops.head
    coef, neutral, st = caricature_neutral(ops, rng)
    deltas = transfer_expressions(ops.mean, ops.source_deltas, neutral, head.triangles)
    valid = np.ones(len(deltas) + 1, bool)
    for e in range(len(deltas)):
        v = neutral + deltas[e]
        ref = neutral + ops.source_deltas[e]
        contact = check_all or head.expression_names[e] in CONTACT_EXPRESSIONS
        valid[e + 1] = shape_ok(ops, v, ref, ops.expr_moving[e], intersections=contact)
    return {"neutral": neutral.astype(np.float32), "deltas": deltas.astype(np.float16), "valid": valid,
            "coef": coef, "style": st.vector()}


# --------------------------------------------------------------------------------------------
# whole data sets


@dataclass
class DataSpec:
    seed: int = 0
    x_identities: int = 180
    x_expressions: int = 50
    y1_shapes: int = 6000
    y2_identities: int = 1000
    heldout_x_identities: int = 20
    heldout_y1_shapes: int = 600
    heldout_y2_identities: int = 0


def _run(fn, jobs: list[tuple], workers: int, log, label: str) -> list[dict]:
    t0 = time.time()
    out: list[dict] = []
    step = max(1, len(jobs) // 20)
    if workers <= 1:
        for i, j in enumerate(jobs):
            out.append(fn(*j))
            if (i + 1) % step == 0:
                log(f"{label}: {i + 1}/{len(jobs)} ({time.time() - t0:.0f} s)")
        return out
    import multiprocessing as mp

    with mp.get_context("fork").Pool(workers) as pool:
        for i, r in enumerate(pool.imap(_star, [(fn, j) for j in jobs], chunksize=4)):
            out.append(r)
            if (i + 1) % step == 0:
                log(f"{label}: {i + 1}/{len(jobs)} ({time.time() - t0:.0f} s)")
    return out


def _save(path: Path, **arrays) -> None:
    """np.savez to a temporary name, then renamed: readers never see a half-written file."""
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def _star(a):
    fn, j = a
    return fn(*j)


def synthesize(out_dir: Path | str, spec: DataSpec, workers: int = 1, log=print, head_path: str | None = None,
               only: set[str] | None = None) -> dict:
    """Write X.npz, Y1.npz, Y2.npz (and the held-out sets) into ``out_dir``; returns the manifest.

    ``only``: write just these sets (e.g. {"Y2"}), keeping the other entries of an existing
    manifest; every set is a function of (seed, set name, index), so sets made by separate runs of
    one spec are the same as those of one run."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    head_ops(head_path)  # build the operators once before forking
    head = load_head(head_path)
    times = {}
    manifest = {"format_version": FORMAT_VERSION, "spec": spec.__dict__, "n_vertices": head.n_vertices,
                "expression_names": list(head.expression_names), "style_fields": list(STYLE_FIELDS), "files": {}}
    mpath = out / "manifest.json"
    if only is not None and mpath.is_file():
        old_spec = json.loads(mpath.read_text()).get("spec")
        if old_spec != manifest["spec"]:
            raise DataSynthesisError(f"{mpath} was written for another spec {old_spec}: "
                                     "use an empty folder or the same options")

    def x_set(name: str, n_id: int):
        if n_id <= 0:
            return
        t = time.time()
        res = _run(make_x_identity, [(spec.seed, name, i, spec.x_expressions, 1.0, head_path) for i in range(n_id)],
                   workers, log, name)
        times[name] = time.time() - t
        v = np.concatenate([r["vertices"] for r in res])
        _save(out / f"{name}.npz", vertices=v, weights=np.concatenate([r["weights"] for r in res]),
                 identity=np.repeat(np.arange(n_id), [len(r["vertices"]) for r in res]).astype(np.int32),
                 identity_coef=np.stack([r["coef"] for r in res]))
        manifest["files"][name] = {"shapes": int(len(v)), "identities": n_id}

    def y1_set(name: str, n: int):
        if n <= 0:
            return
        t = time.time()
        res = _run(make_y1_shape, [(spec.seed, name, i, head_path) for i in range(n)], workers, log, name)
        times[name] = time.time() - t
        _save(out / f"{name}.npz", vertices=np.stack([r["vertices"] for r in res]),
                 weights=np.stack([r["weights"] for r in res]), identity=np.arange(n, dtype=np.int32),
                 identity_coef=np.stack([r["coef"] for r in res]), style=np.stack([r["style"] for r in res]))
        manifest["files"][name] = {"shapes": n, "identities": n}

    def y2_set(name: str, n: int):
        if n <= 0:
            return
        t = time.time()
        res: list[dict] = []
        for start in range(0, n, Y2_BLOCK):  # written after every block: a partial file is usable
            jobs = [(spec.seed, name, i, head_path) for i in range(start, min(n, start + Y2_BLOCK))]
            res += _run(make_y2_identity, jobs, workers, log, f"{name} {start}-{start + len(jobs)}")
            valid = np.stack([r["valid"] for r in res])
            _save(out / f"{name}.npz", neutral=np.stack([r["neutral"] for r in res]),
                  deltas=np.stack([r["deltas"] for r in res]), valid=valid,
                  identity=np.arange(len(res), dtype=np.int32),
                  identity_coef=np.stack([r["coef"] for r in res]), style=np.stack([r["style"] for r in res]))
            times[name] = time.time() - t
            manifest["files"][name] = {"shapes": int(valid.sum()), "identities": len(res),
                                       "rejected": int((~valid).sum()), "complete": len(res) == n}
            if len(res) < n:
                write_manifest()
            log(f"{name}: {len(res)}/{n} identities written ({time.time() - t:.0f} s)")

    def write_manifest():
        if only is not None and mpath.is_file():  # merge with what other runs of this spec wrote
            old = json.loads(mpath.read_text())
            files = {**old.get("files", {}), **manifest["files"]}
            secs = {**old.get("seconds", {}), **{k: round(v, 1) for k, v in times.items()}}
        else:
            files, secs = manifest["files"], {k: round(v, 1) for k, v in times.items()}
        manifest["files"], manifest["seconds"], manifest["workers"] = files, secs, workers
        tmp = mpath.with_suffix(".tmp")
        tmp.write_text(json.dumps(manifest, indent=1))
        tmp.replace(mpath)

    for fn, name, n in ((x_set, "X", spec.x_identities), (y1_set, "Y1", spec.y1_shapes),
                        (y2_set, "Y2", spec.y2_identities), (x_set, "X_heldout", spec.heldout_x_identities),
                        (y1_set, "Y1_heldout", spec.heldout_y1_shapes),
                        (y2_set, "Y2_heldout", spec.heldout_y2_identities)):
        if only is not None and name not in only:
            continue
        fn(name, n)
        write_manifest()  # each file is usable as soon as it is written
    return manifest


def load_y2_shapes(path: Path | str, identities: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (N, V, 3) float32, identity (N,), expression index (N,), 0 = neutral) of the valid
    Y2 shapes (of the given identities)."""
    with np.load(path) as z:
        neutral, deltas, valid, ident = z["neutral"], z["deltas"], z["valid"], z["identity"]
    sel = np.arange(len(neutral)) if identities is None else np.asarray(identities)
    vs, ids, ex = [], [], []
    for i in sel:
        full = np.concatenate([neutral[i][None], neutral[i][None] + deltas[i].astype(np.float32)])
        ok = np.flatnonzero(valid[i])
        vs.append(full[ok])
        ids.append(np.full(len(ok), ident[i], np.int32))
        ex.append(ok.astype(np.int32))
    return np.concatenate(vs), np.concatenate(ids), np.concatenate(ex)
