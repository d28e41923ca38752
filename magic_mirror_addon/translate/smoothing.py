"""Temporal smoothing of caricature latent codes (the paper's "Temporal Smoothing").

Per frame k the smoothed code x* minimises
    mu ||z_{k-2} - 2 z_{k-1} + x*||^2 + ||x* - g_k||^2
whose closed form is x* = (g_k + mu (2 z_{k-1} - z_{k-2})) / (1 + mu).
With ``recursive=True`` (default) z_{k-1}, z_{k-2} are the codes already output for the previous frames
(the decoded sequence is what must be smooth); the recursion is a stable second-order filter (poles of
modulus sqrt(mu / (1 + mu)) < 1) that passes constant and linearly moving codes unchanged. With
``recursive=False`` they are the raw translations G(E_X(x)) as the equation is written.
"""

from __future__ import annotations

import numpy as np

# The paper's mu_smo = 0.001 is for its own latent scale, where it barely changes anything; in our
# unit-variance latent space mu = 1 halves frame-to-frame noise (measured by `bench translate`).
SMOOTH_MU = 1.0


def smooth_step(g: np.ndarray, prev1: np.ndarray | None, prev2: np.ndarray | None, mu: float) -> np.ndarray:
    """One frame of the closed form (the first two frames pass through)."""
    if prev1 is None or prev2 is None or mu <= 0:
        return np.asarray(g, np.float32)
    return ((g + mu * (2.0 * prev1 - prev2)) / (1.0 + mu)).astype(np.float32)


def smooth_latents(Z: np.ndarray, mu: float = SMOOTH_MU, recursive: bool = True) -> np.ndarray:
    """(F, D) per-frame latent codes -> (F, D) smoothed codes."""
    Z = np.asarray(Z, np.float32)
    out = np.empty_like(Z)
    for k in range(len(Z)):
        src = out if recursive else Z
        p1 = src[k - 1] if k >= 2 else None
        p2 = src[k - 2] if k >= 2 else None
        out[k] = smooth_step(Z[k], p1, p2, mu)
    return out


class LatentSmoother:
    """Streaming form of ``smooth_latents`` (one code at a time)."""

    def __init__(self, mu: float = SMOOTH_MU, recursive: bool = True):
        self.mu, self.recursive = mu, recursive
        self.hist: list[np.ndarray] = []

    def __call__(self, g: np.ndarray) -> np.ndarray:
        g = np.asarray(g, np.float32)
        p1 = self.hist[-1] if len(self.hist) >= 2 else None
        p2 = self.hist[-2] if len(self.hist) >= 2 else None
        z = smooth_step(g, p1, p2, self.mu)
        self.hist = (self.hist + [z if self.recursive else g])[-2:]
        return z
