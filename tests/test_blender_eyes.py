"""Eyeballs and the mouth interior (operators/eyes.py) on the template head and on an enrolled
head, in the real headless bpy through the installed extension: they exist, are parented to the
head with their materials, the eyeballs turn with eyesLookUp / eyesLookDown (drivers) and the mouth
interior opens with jawOpen."""

from __future__ import annotations

import importlib
import tempfile
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="session")
def head():
    from magic_mirror_addon.head import load_head

    return load_head()


def _children(obj):
    kids = {c.name[len(obj.name) + 1:]: c for c in obj.children}
    assert set(kids) == {"Eye R", "Eye L", "Mouth Interior"}, list(kids)
    return kids


def _gaze(bpy, eye):
    """World direction of the eyeball's -Y axis (its gaze) after drivers are evaluated."""
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    m = np.array(eye.evaluated_get(dg).matrix_world)
    g = m[:3, :3] @ np.array([0.0, -1.0, 0.0])
    return g / np.linalg.norm(g)


def _evaluated_co(bpy, obj):
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    me = obj.evaluated_get(dg).to_mesh()
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    obj.evaluated_get(dg).to_mesh_clear()
    return co.reshape(-1, 3)


def _check_complete_head(bpy, obj, head, centers, iris_srgb=None):
    from magic_mirror_addon.head.complete import mouth_loop

    kids = _children(obj)
    for tag, side in (("Eye R", 0), ("Eye L", 1)):
        eye = kids[tag]
        assert eye.parent == obj and eye.type == "MESH"
        # at the given centre, or straight behind it (moved back behind the lids)
        d = np.array(eye.location) - centers[side]
        assert np.abs(d[[0, 2]]).max() < 1e-5 and -1e-5 < d[1] < 0.004, d
        mat = eye.data.materials[0]
        node = mat.node_tree.nodes["Eye Texture"]
        assert mat.node_tree.nodes.active == node and node.image.packed_file is not None  # in the .blend
        w, h = node.image.size
        px = np.empty(w * h * 4, np.float32)
        node.image.pixels.foreach_get(px)
        px = px.reshape(h, w, 4)[::-1, :, :3]   # top row: the gaze pole
        from magic_mirror_addon.head.complete import IRIS_DEG, PUPIL_DEG

        ang = (np.arange(h) + 0.5) / h * 180.0
        iris = np.median(px[(ang > PUPIL_DEG) & (ang < IRIS_DEG)].reshape(-1, 3), 0) * 255
        assert px[0].mean() < 0.1 and px[ang > IRIS_DEG + 3].reshape(-1, 3).mean(0).min() > 0.6  # pupil, sclera
        if iris_srgb is not None:   # the iris band's median is the measured colour
            assert np.abs(iris - np.array(iris_srgb)).max() < 12, iris
    mouth = kids["Mouth Interior"]
    assert mouth.parent == obj and mouth.data.materials[0].name.endswith("Mouth")
    assert max(mouth.data.materials[0].diffuse_color[:3]) < 0.1

    keys = obj.data.shape_keys.key_blocks
    rest = _gaze(bpy, kids["Eye R"])
    assert rest[1] < -0.99  # looks toward -Y
    keys["eyesLookDown"].value = 1.0
    down = _gaze(bpy, kids["Eye R"])
    keys["eyesLookDown"].value = 0.0
    keys["eyesLookUp"].value = 1.0
    up = _gaze(bpy, kids["Eye L"])
    keys["eyesLookUp"].value = 0.0
    # the template's lids turn 12.7 / 10.0 degrees about the eyeball centre under these keys
    assert down[2] < -np.sin(np.radians(8)) and up[2] > np.sin(np.radians(6)), (down, up)
    assert abs(_gaze(bpy, kids["Eye L"])[2]) < 1e-4

    rim = mouth_loop(head)
    closed = _evaluated_co(bpy, mouth)
    keys["jawOpen"].value = 1.0
    opened = _evaluated_co(bpy, mouth)
    head_open = _evaluated_co(bpy, obj)
    keys["jawOpen"].value = 0.0
    # the pouch's rim stays on the lips' rim and the pouch opens with the jaw
    assert np.allclose(opened[: len(rim)], head_open[rim], atol=1e-5)
    assert np.ptp(opened[:, 2]) > np.ptp(closed[:, 2]) + 0.005


def test_template_head_has_eyes_and_mouth(magic_mirror, head):
    bpy = magic_mirror
    assert bpy.ops.magic_mirror.add_template_head() == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    assert obj.name == "Magic Mirror Template Head"  # the head stays the active object
    _check_complete_head(bpy, obj, head, head.extras["eyeball_centers"])


def test_enrolled_head_has_eyes_with_the_photos_iris(magic_mirror, installed_extension, head, tmp_path):
    from PIL import Image

    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_addon.enroll.blendshapes import transfer_expressions
    from magic_mirror_addon.head.complete import place_eyeballs

    bpy = magic_mirror
    folder = tmp_path / "Iris"
    folder.mkdir()
    identity = head.sample_identity(np.random.default_rng(5))
    neutral = head.shape(identity=identity)
    deltas = transfer_expressions(head.vertices, head.expression_deltas, neutral, head.triangles)
    cam = orbit_camera(0.0, 0.0, 0.6, neutral.mean(0), 800.0, 512, 512)
    eyes = place_eyeballs(head, neutral)
    blue = (40, 90, 160)
    np.savez_compressed(
        folder / "enrollment.npz", neutral=neutral.astype(np.float32), expression_deltas=deltas,
        expression_names=np.array(head.expression_names), identity=identity.astype(np.float32),
        camera_K=cam.K[None], camera_R=cam.R[None], camera_t=cam.t[None],
        image_sizes=np.array([[512, 512]], np.int32), sh=np.zeros((1, 9, 3), np.float32),
        eyeball_centers=eyes.centers.astype(np.float32), eyeball_radius=eyes.radius.astype(np.float32),
        iris_rgb=np.array(blue, np.uint8))
    tex = np.full((64, 64, 3), 150, np.uint8)
    Image.fromarray(tex).save(folder / "photo_texture.png")
    Image.fromarray(tex).save(folder / "albedo_texture.png")
    (folder / "report.json").write_text('{"views": [], "warnings": []}\n')

    enroll_ops = importlib.import_module(f"{installed_extension}.operators.enroll")
    engine = importlib.import_module(f"{installed_extension}.magic_mirror_addon.enroll")
    obj = enroll_ops.build_head_object(engine.load_enrollment(folder), "Iris")
    assert obj.name == "Iris Head"
    # the enrolled eyeballs sit where the enrollment put them, not at the template's
    assert np.abs(eyes.centers - head.extras["eyeball_centers"]).max() > 5e-4
    _check_complete_head(bpy, obj, head, eyes.centers, iris_srgb=blue)


def test_a_mesh_that_is_not_a_head_gets_a_clear_error_and_nothing_is_added(magic_mirror, installed_extension):
    bpy = magic_mirror
    eyes_ops = importlib.import_module(f"{installed_extension}.operators.eyes")
    mesh = bpy.data.meshes.new("Cube")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("Cube", mesh)
    bpy.context.scene.collection.objects.link(obj)
    before = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.materials))
    with pytest.raises(ValueError, match="Magic Mirror head"):
        eyes_ops.add_eyes_and_mouth(obj)
    assert (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.materials)) == before


def _render_eye(bpy, eye, engine: str, size: int = 48) -> np.ndarray:
    """(size, size, 3) float sRGB: the eyeball alone, seen from its front, rendered by ``engine``."""
    scene = bpy.context.scene
    cam = bpy.data.objects.new("Eye Camera", bpy.data.cameras.new("Eye Camera"))
    scene.collection.objects.link(cam)
    c = np.array(eye.matrix_world.translation)
    r = float(eye.scale[0])
    cam.location = tuple(c + [0.0, -8 * r, 0.0])
    cam.rotation_euler = (np.pi / 2, 0.0, 0.0)   # looks toward +Y
    cam.data.lens = 50.0 * 8 / 2.6 * 36 / 50 / 1.0   # the eyeball fills about the frame
    scene.camera = cam
    light = bpy.data.objects.new("Eye Light", bpy.data.lights.new("Eye Light", "SUN"))
    scene.collection.objects.link(light)
    light.rotation_euler = (np.pi / 2 - 0.7, 0.0, 0.6)   # from above and aside: no highlight on the pupil
    if scene.world is None:
        scene.world = bpy.data.worlds.new("Eye World")
    shown = {o.name: o.hide_render for o in scene.objects}
    for o in scene.objects:
        o.hide_render = o.type == "MESH" and o != eye
    scene.render.engine = engine
    if engine == "BLENDER_WORKBENCH":
        scene.display.shading.light = "FLAT"
        scene.display.shading.color_type = "TEXTURE"
    if engine == "CYCLES":
        scene.cycles.samples = 4
        scene.cycles.device = "CPU"
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    path = Path(tempfile.mkdtemp()) / f"eye_{engine}.png"
    scene.render.filepath = str(path)
    scene.render.image_settings.file_format = "PNG"
    try:
        bpy.ops.render.render(write_still=True)
    finally:
        for o in scene.objects:
            if o.name in shown:
                o.hide_render = shown[o.name]
        bpy.data.objects.remove(cam)
        bpy.data.objects.remove(light)
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), np.float64) / 255.0


@pytest.mark.parametrize("engine", ["BLENDER_WORKBENCH", "BLENDER_EEVEE", "CYCLES"])
def test_every_renderer_shows_the_iris_and_pupil(magic_mirror, engine):
    """The eyeball seen from the front: a dark pupil in the middle, the iris's colour round it, a
    light sclera outside (the old procedural material drew a flat white ball in Workbench)."""
    bpy = magic_mirror
    assert bpy.ops.magic_mirror.add_template_head() == {"FINISHED"}
    head_obj = bpy.context.view_layer.objects.active
    eye = _children(head_obj)["Eye R"]
    if engine == "BLENDER_EEVEE" and "BLENDER_EEVEE" not in {e.identifier for e in
                                                             bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items}:
        engine = "BLENDER_EEVEE_NEXT"   # Blender 4.2-4.x
    img = _render_eye(bpy, eye, engine)
    n = img.shape[0]
    yy, xx = np.mgrid[:n, :n]
    grey = img.mean(2)
    rr = np.hypot(yy - (n - 1) / 2, xx - (n - 1) / 2) / (n / 2)
    pupil = np.percentile(grey[rr < 0.12], 25)   # beside the cornea's highlight (EEVEE, Cycles)
    iris = img[(rr > 0.2) & (rr < 0.35)].mean(0)
    sclera = np.percentile(grey[(rr > 0.5) & (rr < 0.8)], 75)   # its lit side
    assert pupil < 0.5 * sclera and iris.mean() < 0.8 * sclera, (pupil, iris, sclera)
    assert iris[0] > iris[2], iris   # the template's brown iris, not grey
