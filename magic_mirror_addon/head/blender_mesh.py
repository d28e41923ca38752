"""Blender-ready plain data for the template head (the operator only writes it into bpy).

No bpy here: lists and arrays in the order Blender's mesh API wants them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import HeadModel

OBJECT_NAME = "Magic Mirror Template Head"
BASIS_NAME = "Basis"


@dataclass
class MeshData:
    vertices: np.ndarray  # (V, 3) float32
    faces: list[list[int]]  # hm08 polygons (quads), -1 padding removed
    loop_uv: np.ndarray  # (L, 2) float32: one UV per face corner, faces in order
    shape_keys: list[tuple[str, np.ndarray]]  # (name, (V, 3) absolute positions), Basis first
    groups: dict[str, np.ndarray]  # name -> vertex indices (int)


def template_mesh_data(head: HeadModel) -> MeshData:
    faces = [[int(i) for i in p if i >= 0] for p in head.polygons]
    corners = np.concatenate([p[p >= 0] for p in head.polygon_uv])
    keys = [(BASIS_NAME, head.vertices)]
    keys += [(n, head.vertices + d) for n, d in zip(head.expression_names, head.expression_deltas)]
    groups = {n: np.nonzero(m)[0] for n, m in head.groups.items()}
    return MeshData(head.vertices.astype(np.float32), faces, head.uv[corners].astype(np.float32), keys, groups)
