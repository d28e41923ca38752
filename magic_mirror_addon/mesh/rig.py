"""Evaluating a linear rig: a neutral shape plus weighted deltas (blendshapes, an identity basis).

    x(w) = neutral + sum_i w_i d_i        (paper, "Face Tracking": the expression blendshapes B)

Every stage that turns weights into a mesh or into landmarks calls ``evaluate_rig``: the head
model's identity and expressions, the coarse fit's landmark basis, the tracker's model and flow
render, the bake's regular frames and its caricature rig (what Blender's relative shape keys give).
"""

from __future__ import annotations

import numpy as np


def evaluate_rig(neutral: np.ndarray, deltas: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """neutral (P, 3) + weights . deltas (K, P, 3): weights (K,) -> (P, 3), or a batch (N, K) ->
    (N, P, 3). Computed in the inputs' common precision (float32 arrays give float32)."""
    neutral = np.asarray(neutral)
    deltas = np.asarray(deltas)
    dtype = np.result_type(neutral.dtype, deltas.dtype, np.float32)
    w = np.asarray(weights, dtype)
    k = len(deltas)
    flat = w.reshape(-1, k) @ deltas.reshape(k, -1).astype(dtype, copy=False)
    out = flat.reshape(-1, *neutral.shape)
    out += neutral.astype(dtype, copy=False)
    return out[0] if w.ndim == 1 else out
