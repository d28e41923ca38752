"""sRGB <-> linear RGB (IEC 61966-2-1), the one conversion every stage uses.

Photos and textures are sRGB-encoded uint8; lighting (eq:rendering's SH shading), albedo division
and Blender's colour sockets work in linear RGB.
"""

from __future__ import annotations

import numpy as np


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """sRGB values in [0, 1] -> linear RGB in [0, 1] (same shape, float64 unless float32 given)."""
    x = np.asarray(x)
    x = x if x.dtype.kind == "f" else x.astype(np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Linear RGB in [0, 1] -> sRGB values in [0, 1] (clipped to the range first)."""
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
