"""MakeHuman targets (sparse dm deltas on base.obj) as dense (V, 3) metre deltas on the head."""

from __future__ import annotations

import numpy as np

from .anny_source import AnnyWheel
from .template import HeadCut, mh_to_blender


class TargetReader:
    def __init__(self, wheel: AnnyWheel, cut: HeadCut):
        self.wheel = wheel
        self.cut = cut
        self.remap = -np.ones(int(cut.base_index.max()) + 1 + 20000, np.int64)
        self.remap[cut.base_index] = np.arange(cut.n_vertices)

    def _dense(self, idx: np.ndarray, d: np.ndarray) -> np.ndarray:
        out = np.zeros((self.cut.n_vertices, 3))
        k = self.remap[idx]
        ok = k >= 0
        out[k[ok]] = mh_to_blender(d[ok])
        return out

    def target(self, folder: str, name: str) -> np.ndarray:
        return self._dense(*self.wheel.target(folder, name))

    def faceunit(self, name: str) -> np.ndarray:
        return self._dense(*self.wheel.faceunit(name))
