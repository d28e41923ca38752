"""Blender-ready plain data for a head of the template's topology (the operators only write it
into bpy). No bpy here: arrays in the order Blender's mesh API wants them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import HeadModel

OBJECT_NAME = "Magic Mirror Template Head"
BASIS_NAME = "Basis"


@dataclass
class MeshData:
    vertices: np.ndarray  # (V, 3) float32: the Basis (neutral)
    loop_vertices: np.ndarray  # (L,) int32: hm08 polygons' corners, polygons in order (-1 padding removed)
    loop_starts: np.ndarray  # (P,) int32: first loop of each polygon
    loop_uv: np.ndarray  # (L, 2) float32: one UV per polygon corner
    shape_keys: list[tuple[str, np.ndarray]]  # (name, (V, 3) absolute positions), Basis first
    groups: dict[str, np.ndarray]  # name -> vertex indices (int)


def head_mesh_data(head: HeadModel, neutral: np.ndarray | None = None,
                   expression_deltas: np.ndarray | None = None,
                   expression_names: list[str] | None = None) -> MeshData:
    """The template head, or a person's head (``neutral`` + deltas) on the same topology."""
    neutral = np.asarray(head.vertices if neutral is None else neutral, np.float32)
    deltas = head.expression_deltas if expression_deltas is None else np.asarray(expression_deltas, np.float32)
    names = list(head.expression_names if expression_names is None else expression_names)
    polygons = np.asarray(head.polygons)
    valid = polygons >= 0
    counts = valid.sum(1)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32)
    keys = [(BASIS_NAME, neutral)] + [(n, neutral + d) for n, d in zip(names, deltas)]
    groups = {n: np.nonzero(m)[0] for n, m in head.groups.items()}
    loop_uv = head.uv[np.asarray(head.polygon_uv)[valid]].astype(np.float32)
    return MeshData(neutral, polygons[valid].astype(np.int32), starts, loop_uv, keys, groups)


def template_mesh_data(head: HeadModel) -> MeshData:
    return head_mesh_data(head)
