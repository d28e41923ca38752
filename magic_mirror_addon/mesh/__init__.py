"""Triangle-mesh helpers shared by every stage (numpy + scipy.sparse).

``geometry``: normals, areas, edges, adjacency, connected components.
``align``: similarity alignment of point sets (Umeyama).
``rig``: a neutral plus weighted deltas (blendshapes, identity bases), the one rig kernel.
``laplacian``: cotangent Laplacian / gradient operator and Laplacian surface editing.
"""

from .geometry import (
    connected_components,
    edges,
    face_normals,
    triangle_areas,
    vertex_adjacency,
    vertex_normals,
)
from .laplacian import LaplacianDeformer, cotangent_laplacian, factorize_spd, gradient_operator

__all__ = [
    "LaplacianDeformer",
    "connected_components",
    "cotangent_laplacian",
    "edges",
    "face_normals",
    "factorize_spd",
    "gradient_operator",
    "triangle_areas",
    "vertex_adjacency",
    "vertex_normals",
]
