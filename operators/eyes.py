"""Eyeballs and a mouth interior for a head object (template, enrolled person or caricature):
``add_eyes_and_mouth(head_obj, ...)``. The geometry comes from the engine
(``magic_mirror_addon.head.complete``); this module only writes it into Blender:

- "<head> Eye R" / "<head> Eye L": UV spheres parented to the head at the eyeball centres, a
  procedural sclera / iris / pupil material "<head> Eyes" (the iris colour from the photos), and a
  driver on each eyeball's X rotation from the head's ``eyesLookUp`` / ``eyesLookDown`` shape keys
  (simple expressions: they run without Python auto-execution);
- "<head> Mouth Interior": a dark pouch behind the lips, parented to the head, with one shape key
  per head key driven by the head key's value, so it opens with jawOpen and follows every key.

Nothing existing is replaced: Blender gives the new datablocks unique names (".001").
"""

import bpy
import numpy as np

from ..magic_mirror_addon.head import load_head
from ..magic_mirror_addon.head.complete import mouth_bag, place_eyeballs, srgb_to_linear

DEFAULT_IRIS_RGB = (84, 56, 38)
SCLERA = (0.75, 0.72, 0.70)
PUPIL = (0.004, 0.004, 0.004)
MOUTH = (0.03, 0.008, 0.008)
IRIS_COS, PUPIL_COS = 0.915, 0.99  # iris / pupil edges: cosines of the angle from the gaze axis (-Y)


def _node_material(name: str):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.x; 5.0 materials always have a node tree
        mat.use_nodes = True
    return mat


def eye_material(name: str, iris_rgb=DEFAULT_IRIS_RGB):
    """Sclera, iris and pupil from the angle to the eyeball's -Y axis (object space, unit sphere)."""
    mat = _node_material(name)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = 0.2
    coords = nodes.new("ShaderNodeTexCoord")
    unit = nodes.new("ShaderNodeVectorMath")  # the exact direction on the sphere: a round pupil on flat faces
    unit.operation = "NORMALIZE"
    sep = nodes.new("ShaderNodeSeparateXYZ")
    neg = nodes.new("ShaderNodeMath")
    neg.operation = "MULTIPLY"
    neg.inputs[1].default_value = -1.0
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.label = "Sclera / Iris / Pupil"
    iris = srgb_to_linear(iris_rgb)
    cr = ramp.color_ramp
    cr.interpolation = "LINEAR"
    cr.elements[0].position, cr.elements[0].color = 0.0, (*SCLERA, 1.0)
    cr.elements[1].position, cr.elements[1].color = IRIS_COS - 0.004, (*SCLERA, 1.0)
    for pos, col in ((IRIS_COS, iris), (PUPIL_COS - 0.002, iris), (PUPIL_COS, PUPIL)):
        cr.elements.new(pos).color = (*col, 1.0)
    links.new(coords.outputs["Object"], unit.inputs[0])
    links.new(unit.outputs["Vector"], sep.inputs["Vector"])
    links.new(sep.outputs["Y"], neg.inputs[0])
    links.new(neg.outputs["Value"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    mat.diffuse_color = (*SCLERA, 1.0)
    return mat


def mouth_material(name: str):
    mat = _node_material(name)
    bsdf = mat.node_tree.nodes.get("Principled BSDF") or mat.node_tree.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Base Color"].default_value = (*MOUTH, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    mat.diffuse_color = (*MOUTH, 1.0)
    return mat


def _sphere_mesh(name: str):
    import bmesh

    mesh = bpy.data.meshes.new(name)
    b = bmesh.new()
    bmesh.ops.create_uvsphere(b, u_segments=32, v_segments=16, radius=1.0)
    b.to_mesh(mesh)
    b.free()
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), bool))
    return mesh


def _key_var(driver, name: str, key, key_name: str) -> None:
    var = driver.variables.new()
    var.name = name
    var.type = "SINGLE_PROP"
    var.targets[0].id_type = "KEY"
    var.targets[0].id = key
    var.targets[0].data_path = f'key_blocks["{key_name}"].value'


def _head_shape(head_obj, n_vertices: int):
    """(Basis (V, 3), {key name: (V, 3) offset from the Basis}) of the head object's mesh."""
    mesh = head_obj.data
    co = np.empty(len(mesh.vertices) * 3, np.float32)
    keys = mesh.shape_keys.key_blocks if mesh.shape_keys else []
    if len(mesh.vertices) != n_vertices:
        raise ValueError(f"{head_obj.name} has {len(mesh.vertices)} vertices, the head model {n_vertices}: "
                         "eyes and mouth fit only a Magic Mirror head")
    if keys:
        keys[0].data.foreach_get("co", co)
    else:
        mesh.vertices.foreach_get("co", co)
    basis = co.reshape(-1, 3).copy()
    deltas = {}
    for kb in list(keys)[1:]:
        kb.data.foreach_get("co", co)
        deltas[kb.name] = co.reshape(-1, 3) - basis
    return basis, deltas


def _link_like(obj, head_obj, context) -> None:
    cols = list(head_obj.users_collection) or [context.scene.collection]
    for col in cols:
        col.objects.link(obj)
    obj.parent = head_obj
    obj.matrix_parent_inverse.identity()


def add_eyes_and_mouth(head_obj, context=None, *, iris_rgb=None, eyeball_centers=None, eyeball_radius=None,
                       head=None) -> dict:
    """Add the eyeballs and the mouth interior to ``head_obj`` (a mesh of the head model's topology;
    its Basis and shape keys are read from the object). ``iris_rgb``: sRGB 0-255 (default brown);
    ``eyeball_centers`` (2, 3) / ``eyeball_radius`` (2,) in the head object's local coordinates
    (default: placed on its Basis, ``head.complete.place_eyeballs``). Returns
    {"eye_right", "eye_left", "mouth"} objects, all parented to ``head_obj``."""
    context = context or bpy.context
    head = head or load_head()
    basis, deltas = _head_shape(head_obj, head.n_vertices)
    eyes = place_eyeballs(head, basis)
    centers = eyes.centers if eyeball_centers is None else np.asarray(eyeball_centers, np.float64)
    radius = eyes.radius if eyeball_radius is None else np.asarray(eyeball_radius, np.float64)
    label = head_obj.name
    key = head_obj.data.shape_keys
    key_names = set(deltas)

    bag = mouth_bag(head, basis, deltas)   # all the engine work first: nothing is created if it fails
    created = []
    try:
        return _build(head_obj, context, label, key, key_names, eyes, centers, radius, iris_rgb, bag, created)
    except BaseException:
        for block in reversed(created):   # newest first: each object goes before its mesh
            coll = bpy.data.objects if isinstance(block, bpy.types.Object) else (
                bpy.data.meshes if isinstance(block, bpy.types.Mesh) else bpy.data.materials)
            coll.remove(block)
        raise


def _build(head_obj, context, label, key, key_names, eyes, centers, radius, iris_rgb, bag, created) -> dict:
    out = {}
    sphere = _sphere_mesh(f"{label} Eyeball")
    created.append(sphere)
    created.append(eye_material(f"{label} Eyes", DEFAULT_IRIS_RGB if iris_rgb is None else iris_rgb))
    sphere.materials.append(created[-1])
    for side, tag in ((0, "R"), (1, "L")):
        eye = bpy.data.objects.new(f"{label} Eye {tag}", sphere)
        created.append(eye)
        _link_like(eye, head_obj, context)
        eye.location = tuple(float(x) for x in centers[side])
        eye.scale = (float(radius[side]),) * 3
        eye.rotation_mode = "XYZ"
        if key is not None and {"eyesLookUp", "eyesLookDown"} <= key_names:
            drv = eye.driver_add("rotation_euler", 0).driver
            drv.type = "SCRIPTED"
            _key_var(drv, "up", key, "eyesLookUp")
            _key_var(drv, "down", key, "eyesLookDown")
            # +X rotation turns the -Y gaze downward
            drv.expression = f"{eyes.look_down_rad:.5f} * down - {eyes.look_up_rad:.5f} * up"
        out["eye_right" if side == 0 else "eye_left"] = eye

    mesh = bpy.data.meshes.new(f"{label} Mouth Interior")
    created.append(mesh)
    mesh.from_pydata(bag.vertices.astype(np.float64).tolist(), [], bag.faces)
    mesh.update()
    created.append(mouth_material(f"{label} Mouth"))
    mesh.materials.append(created[-1])
    mouth = bpy.data.objects.new(f"{label} Mouth Interior", mesh)
    created.append(mouth)
    _link_like(mouth, head_obj, context)
    if key is not None and bag.deltas:
        mouth.shape_key_add(name="Basis", from_mix=False)
        for name, d in bag.deltas.items():
            kb = mouth.shape_key_add(name=name, from_mix=False)
            kb.data.foreach_set("co", (bag.vertices + d).astype(np.float32).ravel())
            kb.value = 0.0
            drv = kb.driver_add("value").driver
            drv.type = "SCRIPTED"
            _key_var(drv, "v", key, name)
            drv.expression = "v"
    out["mouth"] = mouth
    return out
