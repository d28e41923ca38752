"""Eyeballs and a mouth interior for a head object (template, enrolled person or caricature):
``add_eyes_and_mouth(head_obj, ...)``. The geometry comes from the engine
(``magic_mirror_addon.head.complete``); this module only writes it into Blender:

- "<head> Eye R" / "<head> Eye L": UV spheres (poles on the gaze axis) parented to the head at the
  eyeball centres, moved back behind the lids where needed (``head.complete.eyeballs_behind_lids``),
  with the material "<head> Eyes": the engine's eyeball image (sclera, iris with the colour from the
  photos, pupil) packed into the .blend, so every renderer shows the iris; and a driver on each eyeball's X rotation from the head's ``eyesLookUp`` / ``eyesLookDown`` shape keys
  plus the head object's ``GAZE_PITCH`` property of that eye, and on its Z rotation from its
  ``GAZE_YAW`` property (radians, keyed by Track from the iris: the eyeballs follow the tracked
  gaze; simple expressions: they run without Python auto-execution);
- "<head> Mouth Interior": a dark pouch behind the lips, parented to the head, with one shape key
  per head key driven by the head key's value, so it opens with jawOpen and follows every key.

Nothing existing is replaced: Blender gives the new datablocks unique names (".001").
"""

import bpy
import numpy as np

from ..magic_mirror_addon.head import load_head
from ..magic_mirror_addon.head.complete import (SCLERA_RGB, eyeball_mesh, eyeball_texture, eyeballs_behind_lids,
                                                 mouth_bag, place_eyeballs, srgb_to_linear)

DEFAULT_IRIS_RGB = (84, 56, 38)
MOUTH = (0.03, 0.008, 0.008)
EYE_IMAGE_NODE = "Eye Texture"
# the head object's custom properties with each eyeball's tracked yaw (+: toward the subject's left)
# and pitch (+: up), radians, keyed by Track (operators/track.py: key_take) from the take's gaze
GAZE_YAW = ("mm_gaze_yaw_R", "mm_gaze_yaw_L")
GAZE_PITCH = ("mm_gaze_pitch_R", "mm_gaze_pitch_L")


def _node_material(name: str):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender 4.x; 5.0 materials always have a node tree
        mat.use_nodes = True
    return mat


def eye_image(name: str, iris_rgb=DEFAULT_IRIS_RGB):
    """The engine's eyeball texture (sclera, iris, pupil; ``head.complete.eyeball_texture``) as a
    new image packed into the .blend (it has no file of its own)."""
    rgb = eyeball_texture(iris_rgb)
    h, w = rgb.shape[:2]
    image = bpy.data.images.new(name, w, h, alpha=False)
    px = np.ones((h, w, 4), np.float32)
    px[..., :3] = rgb[::-1] / 255.0  # Blender's rows run bottom-up; byte images hold sRGB values
    image.pixels.foreach_set(px.ravel())
    image.pack()
    return image


def eye_material(name: str, iris_rgb=DEFAULT_IRIS_RGB):
    """A Principled material whose base colour is the eyeball image through the sphere's UVs: an
    image texture, so Workbench (Texture colour), EEVEE and Cycles all draw the iris and pupil."""
    mat = _node_material(name)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = 0.2
    tex = nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = EYE_IMAGE_NODE
    tex.image = eye_image(name, iris_rgb)
    tex.location = (-400, 300)
    links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    nodes.active = tex  # Workbench's Texture colour draws the active image node
    mat.diffuse_color = (*srgb_to_linear(SCLERA_RGB), 1.0)
    return mat


def mouth_material(name: str):
    mat = _node_material(name)
    bsdf = mat.node_tree.nodes.get("Principled BSDF") or mat.node_tree.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Base Color"].default_value = (*MOUTH, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    mat.diffuse_color = (*MOUTH, 1.0)
    return mat


def _sphere_mesh(name: str):
    """The engine's eyeball sphere (``head.complete.eyeball_mesh``) with its UVs as "UVMap"."""
    m = eyeball_mesh()
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(m.vertices.tolist(), [], m.faces)
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", m.loop_uv.ravel())
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), bool))
    mesh.update()
    return mesh


def _key_var(driver, name: str, key, key_name: str) -> None:
    var = driver.variables.new()
    var.name = name
    var.type = "SINGLE_PROP"
    var.targets[0].id_type = "KEY"
    var.targets[0].id = key
    var.targets[0].data_path = f'key_blocks["{key_name}"].value'


def _object_var(driver, name: str, obj, prop: str) -> None:
    """A driver variable reading the custom property ``prop`` of ``obj`` (made, at 0, if missing)."""
    if prop not in obj:
        obj[prop] = 0.0
    var = driver.variables.new()
    var.name, var.type = name, "SINGLE_PROP"
    var.targets[0].id_type = "OBJECT"
    var.targets[0].id = obj
    var.targets[0].data_path = f'["{prop}"]'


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
    if eyeball_centers is not None:
        eyes.centers = np.asarray(eyeball_centers, np.float64)
    if eyeball_radius is not None:
        eyes.radius = np.asarray(eyeball_radius, np.float64)
    eyes = eyeballs_behind_lids(head, basis, eyes, deltas)   # never in front of a lid, open or blinking
    centers, radius = eyes.centers, eyes.radius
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
            _object_var(drv, "pitch", head_obj, GAZE_PITCH[side])
            # +X rotation turns the -Y gaze downward; the tracked pitch on top of the keys' turn
            drv.expression = f"{eyes.look_down_rad:.5f} * down - {eyes.look_up_rad:.5f} * up - pitch"
        drv = eye.driver_add("rotation_euler", 2).driver
        drv.type = "SCRIPTED"
        _object_var(drv, "yaw", head_obj, GAZE_YAW[side])
        drv.expression = "yaw"  # XYZ Euler: Rz(yaw) Rx(-pitch), the gaze's turn (performance.gaze_rotation)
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
