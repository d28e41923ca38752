"""Writes a head's plain mesh data (``magic_mirror_addon.head.blender_mesh.MeshData``) into a new
Blender object: hm08 quads, "UVMap", smooth shading, shape keys (all at 0, so the object shows the
Basis), vertex groups. Shared by Add Template Head and Enroll. Blender gives the new datablocks
unique names (".001"...), so nothing existing is ever replaced."""

import bpy
import numpy as np


def new_head_object(data, name: str, context, key_set_name: str | None = None):
    """Create, link, select and activate the object; returns it."""
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(data.vertices))
    mesh.vertices.foreach_set("co", data.vertices.ravel())
    mesh.loops.add(len(data.loop_vertices))
    mesh.loops.foreach_set("vertex_index", data.loop_vertices)
    mesh.polygons.add(len(data.loop_starts))
    mesh.polygons.foreach_set("loop_start", data.loop_starts)
    mesh.uv_layers.new(name="UVMap").data.foreach_set("uv", data.loop_uv.ravel())
    mesh.update(calc_edges=True)
    mesh.validate(clean_customdata=False)
    mesh.polygons.foreach_set("use_smooth", np.ones(len(data.loop_starts), bool))

    obj = bpy.data.objects.new(name, mesh)
    for key_name, co in data.shape_keys:
        key = obj.shape_key_add(name=key_name, from_mix=False)
        key.data.foreach_set("co", np.asarray(co, np.float32).ravel())
        key.value = 0.0  # bpy adds new keys at 1.0: start from the neutral face
    mesh.shape_keys.use_relative = True
    if key_set_name:
        mesh.shape_keys.name = key_set_name
    for group_name, index in data.groups.items():
        obj.vertex_groups.new(name=group_name).add(index.tolist(), 1.0, "REPLACE")

    collection = getattr(context, "collection", None) or context.scene.collection
    collection.objects.link(obj)
    view_layer = getattr(context, "view_layer", None)
    if view_layer is not None:
        for other in view_layer.objects.selected:
            if other is not None:  # an object removed earlier in the same operator call
                other.select_set(False)
        obj.select_set(True)
        view_layer.objects.active = obj
    return obj
