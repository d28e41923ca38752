"""The expression descriptor Theta of the paper's feature alignment loss (``L_ang``, fig:landmarks (b)):
every interior angle of three landmark polygons (the two eye loops and the outer lip loop).

Angles are in radians, ``atan2(|a x b|, a . b)`` between the edges to the previous and the next landmark
of a loop (stable near 0 and pi, unlike arccos). Landmarks are the head's 468 embedded landmarks, taken
as a fixed sparse combination of vertices so the same matrix serves numpy and torch.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..head.landmark_groups import LEFT_EYE, LIPS_OUTER, RIGHT_EYE

THETA_LOOPS = (RIGHT_EYE, LEFT_EYE, LIPS_OUTER)


def landmark_matrix(head) -> sp.csr_matrix:
    """(468, V) sparse barycentric matrix: ``M @ vertices`` = ``head.landmarks(vertices)``."""
    tri = head.triangles[head.landmark_triangles]  # (468, 3)
    rows = np.repeat(np.arange(len(tri)), 3)
    return sp.csr_matrix((head.landmark_barycentrics.reshape(-1).astype(np.float64), (rows, tri.reshape(-1))),
                         shape=(len(tri), head.n_vertices))


def loop_indices() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(prev, centre, next) landmark indices of every angle of Theta (52 angles)."""
    p, c, n = [], [], []
    for loop in THETA_LOOPS:
        k = len(loop)
        for i in range(k):
            p.append(loop[i - 1]), c.append(loop[i]), n.append(loop[(i + 1) % k])
    return np.array(p), np.array(c), np.array(n)


def theta_from_landmarks(lm: np.ndarray) -> np.ndarray:
    """(..., 468, 3) landmarks -> (..., 52) angles (radians)."""
    p, c, n = loop_indices()
    a = lm[..., p, :] - lm[..., c, :]
    b = lm[..., n, :] - lm[..., c, :]
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)).astype(np.float32)


def theta(vertices: np.ndarray, head=None) -> np.ndarray:
    """(..., V, 3) head vertices -> (..., 52) Theta angles (radians)."""
    if head is None:
        from ..head import load_head

        head = load_head()
    v = np.asarray(vertices, np.float32)
    m = landmark_matrix(head)
    flat = v.reshape(-1, v.shape[-2], 3)
    lm = np.stack([m @ x for x in flat]).reshape(v.shape[:-2] + (m.shape[0], 3))
    return theta_from_landmarks(lm)
