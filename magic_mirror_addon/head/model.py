"""The head template (``models/head/head.npz``) as a ``HeadModel``; see models/head/README.md."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import HeadModelError
from ..mesh.rig import evaluate_rig
from ..paths import MODELS_DIR, read_arrays
from .embedding import embedded_landmarks
from .identity import sample_identity as _sample_identity
from .view_correction import shrunk, view_direction, view_offsets

HEAD_DIR = MODELS_DIR / "head"
HEAD_FILE = HEAD_DIR / "head.npz"
REBUILD_HINT = "run `python tools/rebuild_head.py` (or `./mm cli rebuild-head`) from the project root"




@dataclass
class HeadModel:
    vertices: np.ndarray  # (V, 3) float32 neutral mean head, metres, Blender axes
    triangles: np.ndarray  # (T, 3) int32, outward winding
    polygons: np.ndarray  # (P, 4) int32, -1 padded (hm08 quads, for Blender)
    uv: np.ndarray  # (U, 2) float32 in [0, 1]
    triangle_uv: np.ndarray  # (T, 3) int32 into uv
    polygon_uv: np.ndarray  # (P, 4) int32 into uv, -1 padded
    mirror: np.ndarray  # (V,) int32: left/right mirror vertex
    groups: dict[str, np.ndarray]  # name -> (V,) bool
    identity_basis: np.ndarray  # (K, V, 3) float32, orthonormal
    identity_sigma: np.ndarray  # (K,) float32 prior std per coefficient
    identity_names: list[str]
    expression_names: list[str]  # 46
    expression_deltas: np.ndarray  # (46, V, 3) float32
    arkit_names: list[str]  # 52
    arkit_deltas: np.ndarray  # (52, V, 3) float32
    expression_to_arkit: np.ndarray  # (46, 52) float32
    landmark_triangles: np.ndarray  # (468,) int32
    landmark_barycentrics: np.ndarray  # (468, 3) float32
    landmark_weights: np.ndarray  # (468,) float32, 1 = stable
    triangle_polygon: np.ndarray = field(default=None)  # (T,) int32: polygon each triangle splits
    base_index: np.ndarray = field(default=None)  # (V,) int32: hm08 base.obj vertex of each vertex
    landmark_view_correction: np.ndarray = field(default=None)  # (6, 468, 3) float32, see view_correction.py
    landmark_shape_shrink: np.ndarray = field(default=None)  # (468, 3) float32, see view_correction.py
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # everything else in the file

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    def shape(self, identity: np.ndarray | None = None, expression: np.ndarray | None = None) -> np.ndarray:
        """(V, 3) float32: vertices + basis^T identity + deltas^T expression (weights may be None)."""
        v = self.vertices.astype(np.float32, copy=True)
        if identity is not None:
            v = evaluate_rig(v, self.identity_basis, identity)
        if expression is not None:
            v = evaluate_rig(v, self.expression_deltas, expression)
        return v

    def landmarks(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """(468, 3) embedded landmark positions on any mesh of this topology (default: the neutral)."""
        v = self.vertices if vertices is None else vertices
        return embedded_landmarks(v, self.triangles, self.landmark_triangles, self.landmark_barycentrics)

    def landmark_view_offsets(self, R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        """(468, 3) view-dependent landmark offsets (head coordinates) for a head->camera pose (R, t)
        (camera.py convention; t None: use the optical axis only). Zeros if the file has no correction."""
        if self.landmark_view_correction is None:
            return np.zeros((len(self.landmark_triangles), 3), np.float32)
        return view_offsets(self.landmark_view_correction, view_direction(R, t)).astype(np.float32)

    def landmarks_for_view(self, vertices: np.ndarray | None, R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        """(468, 3) landmarks where the detector puts them when the head is seen by a camera with
        head->camera pose (R, t): the fixed embedding ``landmarks(vertices)``, its displacement from the
        mean head's shrunk by ``landmark_shape_shrink``, plus the view correction (view_correction.py)."""
        lm = self.landmarks(vertices)
        if vertices is not None and self.landmark_shape_shrink is not None:
            lm = shrunk(lm, self.landmarks(), self.landmark_shape_shrink).astype(np.float32)
        return lm + self.landmark_view_offsets(R, t)

    def sample_identity(self, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
        """(K,) identity coefficients of a plausible face from the prior (scale multiplies sigma)."""
        return _sample_identity(rng, self.identity_sigma, scale)

    def expression_weights_to_arkit(self, weights: np.ndarray) -> np.ndarray:
        """(..., 46) expression weights -> (..., 52) weights in ARKit naming."""
        return np.asarray(weights, np.float32) @ self.expression_to_arkit


CORE_KEYS = (
    "vertices", "triangles", "polygons", "uv", "triangle_uv", "polygon_uv", "mirror", "identity_basis",
    "identity_sigma", "identity_names", "expression_names", "expression_deltas", "arkit_names",
    "arkit_deltas", "expression_to_arkit", "landmark_triangles", "landmark_barycentrics", "landmark_weights",
    "group_names", "groups",
)
NAME_KEYS = ("identity_names", "expression_names", "arkit_names")


def head_from_arrays(data: dict[str, np.ndarray], source: str = "head model") -> HeadModel:
    missing = [k for k in CORE_KEYS if k not in data]
    if missing:
        raise HeadModelError(f"{source} lacks {', '.join(missing)}: {REBUILD_HINT}")
    kw = {}
    for k in CORE_KEYS:
        if k in ("group_names", "groups"):
            continue
        a = data[k]
        if k in NAME_KEYS:
            kw[k] = [str(x) for x in a]
        elif a.dtype == np.float16:
            kw[k] = a.astype(np.float32)
        else:
            kw[k] = a
    kw["groups"] = {str(n): np.asarray(g, bool) for n, g in zip(data["group_names"], data["groups"])}
    special = ("triangle_polygon", "base_index", "landmark_view_correction", "landmark_shape_shrink")
    extras = {k: data[k] for k in data if k not in CORE_KEYS and k not in special}
    corr = data.get("landmark_view_correction")
    if corr is not None:
        corr = np.asarray(corr, np.float32)
        if corr.ndim != 3 or corr.shape[1:] != (len(kw["landmark_triangles"]), 3):
            raise HeadModelError(f"{source}: landmark_view_correction has shape {corr.shape}: {REBUILD_HINT}")
    shrink = data.get("landmark_shape_shrink")
    if shrink is not None:
        shrink = np.asarray(shrink, np.float32)
        if shrink.shape != (len(kw["landmark_triangles"]), 3):
            raise HeadModelError(f"{source}: landmark_shape_shrink has shape {shrink.shape}: {REBUILD_HINT}")
    return HeadModel(**kw, triangle_polygon=data.get("triangle_polygon"), base_index=data.get("base_index"),
                     landmark_view_correction=corr, landmark_shape_shrink=shrink, extras=extras)


def read_head(path: Path | str = HEAD_FILE) -> HeadModel:
    data = read_arrays(path, HeadModelError, "head model", REBUILD_HINT, REBUILD_HINT)
    return head_from_arrays(data, str(path))


@lru_cache(maxsize=4)
def _cached(path: str) -> HeadModel:
    return read_head(path)


def load_head(path: Path | str | None = None) -> HeadModel:
    """The bundled head template (cached; treat its arrays as read-only)."""
    return _cached(str(Path(path) if path else HEAD_FILE))
