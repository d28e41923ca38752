"""Inference of the raw-vertex-space CycleGAN comparison (magic_mirror_dev/train/train_vertex_cyclegan.py), numpy only;
used by ``bench translate`` as the paper's "CycleGAN in the original shape space"."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .errors import TranslatorError
from ..paths import MODELS_DIR
from .network import elu

# benchmark-only data: not shipped in the extension (tools/build_extension.py skips models/bench_data)
VERTEX_CYCLEGAN_FILE = MODELS_DIR / "bench_data" / "vertex_cyclegan.npz"


class VertexCycleGAN:
    def __init__(self, arrays: dict[str, np.ndarray]):
        self.meta = json.loads(str(arrays["meta"]))
        self.w = [(np.asarray(arrays[f"g__{k}.weight"], np.float32).T.copy(), np.asarray(arrays[f"g__{k}.bias"], np.float32))
                  for k in ("l1", "l2", "l3")]
        self.x_mean, self.y_mean = np.asarray(arrays["x_mean_mm"]), np.asarray(arrays["y_mean_mm"])

    def translate(self, V: np.ndarray) -> np.ndarray:
        """(N, V, 3) or (V, 3) regular head vertices (metres) -> G_v(x) of the same shape."""
        V = np.asarray(V, np.float32)
        single = V.ndim == 2
        Vb = V[None] if single else V
        u = Vb.reshape(len(Vb), -1) * 1000.0 - self.x_mean
        (w1, b1), (w2, b2), (w3, b3) = self.w
        out = ((elu(elu(u @ w1 + b1) @ w2 + b2) @ w3 + b3 + self.y_mean) / 1000.0).reshape(Vb.shape).astype(np.float32)
        return out[0] if single else out


def load_vertex_cyclegan(path: Path | str | None = None) -> VertexCycleGAN:
    path = Path(path or VERTEX_CYCLEGAN_FILE)
    if not path.is_file():
        raise TranslatorError(f"{path} is missing: train it with `python -m magic_mirror_dev.train.train_vertex_cyclegan "
                              "--data DATA_DIR -o models/bench_data/vertex_cyclegan.npz`")
    with np.load(path, allow_pickle=False) as z:
        return VertexCycleGAN({k: z[k] for k in z.files})
