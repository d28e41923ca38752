"""``magic_mirror.add_template_head`` in the installed extension (real bpy, headless)."""

from __future__ import annotations

import numpy as np

from magic_mirror_addon.head import load_head

NAME = "Magic Mirror Template Head"


def test_add_template_head_creates_the_rigged_object(magic_mirror):
    bpy = magic_mirror
    head = load_head()
    assert bpy.ops.magic_mirror.add_template_head() == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    assert obj.name == NAME and obj.type == "MESH"
    mesh = obj.data
    assert len(mesh.vertices) == head.n_vertices
    assert len(mesh.polygons) == len(head.polygons)
    assert all(p.loop_total == 4 for p in mesh.polygons)  # hm08 quads
    assert len(mesh.uv_layers) == 1
    uv = np.empty(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers[0].data.foreach_get("uv", uv)
    assert uv.min() >= 0 and uv.max() <= 1
    keys = mesh.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis"] + head.expression_names
    assert len(keys) == 47
    # every expression starts at 0: the new object shows the neutral head, not all 46 at once
    assert all(k.value == 0.0 for k in keys[1:])
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    shown = np.empty(head.n_vertices * 3, np.float32)
    evaluated.vertices.foreach_get("co", shown)
    assert np.allclose(shown.reshape(-1, 3), head.vertices, atol=1e-6)
    co = np.empty(head.n_vertices * 3, np.float32)
    keys["jawOpen"].data.foreach_get("co", co)
    moved = np.linalg.norm(co.reshape(-1, 3) - head.vertices, axis=1)
    assert moved.max() > 0.02 and np.allclose(co.reshape(-1, 3), head.vertices + head.expression_deltas[head.expression_names.index("jawOpen")], atol=1e-6)
    groups = {g.name: g.index for g in obj.vertex_groups}
    assert set(groups) == {"face", "eyes", "mouth", "nose", "ears", "scalp", "neck"}
    in_ears = [v.index for v in mesh.vertices if any(g.group == groups["ears"] for g in v.groups)]
    assert np.array_equal(np.sort(in_ears), np.nonzero(head.groups["ears"])[0])
    op = bpy.types.MAGIC_MIRROR_OT_add_template_head
    assert "UNDO" in op.bl_options


def test_add_template_head_never_overwrites(magic_mirror):
    bpy = magic_mirror
    bpy.ops.magic_mirror.add_template_head()
    first = bpy.data.objects[NAME]
    first.location = (1.0, 2.0, 3.0)
    bpy.ops.magic_mirror.add_template_head()
    names = sorted(o.name for o in bpy.data.objects if o.parent is None)  # heads; their eyes and mouths are children
    assert names == [NAME, NAME + ".001"]
    assert len(bpy.data.objects[NAME + ".001"].children) == 3 and len(bpy.data.objects[NAME].children) == 3
    assert tuple(bpy.data.objects[NAME].location) == (1.0, 2.0, 3.0)
    assert bpy.data.objects[NAME].data is not bpy.data.objects[NAME + ".001"].data
