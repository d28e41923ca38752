"""What every translator shares (the paired translator and the VAE-CycleGAN): checked inputs, the
head (for the region masks, loaded once) and the checked strength: a scalar, or the per-vertex
map (V,) of the region strengths (regions.py)."""

from __future__ import annotations

import numpy as np

from .errors import TranslatorError
from .regions import strength_map

MAX_STRENGTH = 2.0


class TranslatorBase:
    n_vertices: int
    _head = None

    @property
    def head(self):
        if self._head is None:
            from ..head import load_head

            self._head = load_head()
        return self._head

    def strength_field(self, strength: float = 1.0, region_strengths: dict[str, float] | None = None):
        for s in [strength] + list((region_strengths or {}).values()):
            if not 0.0 <= float(s) <= MAX_STRENGTH:
                raise TranslatorError(f"strength {s} is outside [0, {MAX_STRENGTH}] (0: the input face, 1: the translator)")
        return strength_map(self.head, strength, region_strengths)

    def _vertices(self, V: np.ndarray) -> np.ndarray:
        """(N, V, 3) float32 from (V, 3) or (N, V, 3) head vertices, or a TranslatorError."""
        V = np.asarray(V, np.float32)
        if V.ndim == 2:
            V = V[None]
        if V.ndim != 3 or V.shape[1:] != (self.n_vertices, 3):
            raise TranslatorError(f"the translator takes head vertices (N, {self.n_vertices}, 3) in the head "
                                  f"template's topology, got {V.shape}")
        return V
