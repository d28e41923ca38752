"""Sampling the head's identity space (``shape = neutral + sum_k c_k basis_k``, ``c_k ~ N(0, sigma_k^2)``).

The basis and its standard deviations are built from MakeHuman's head targets at rebuild time
(``magic_mirror_dev/head_build/identity.py``) and shipped in ``models/head/head.npz``.
"""

from __future__ import annotations

import numpy as np


def sample_identity(rng: np.random.Generator, sigma: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Identity coefficients of a plausible face: c_k ~ N(0, (scale * sigma_k)^2)."""
    return (rng.standard_normal(len(sigma)) * sigma * scale).astype(np.float32)
