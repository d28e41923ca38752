"""Bake Caricature end to end in the real, headless bpy through the installed extension: a short
clip rendered here (a synthetic person performing a scripted expression change, headless Blender
in a subprocess), tracked by the engine, keyed on the enrolled head by the Track layer, baked by
``magic_mirror.bake_caricature``, re-baked, exported to glTF and imported back.

Undo cannot run headless (its poll needs a window): the tests check the operator is undoable and
makes everything in one call.
"""

from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
N_FRAMES, FPS, SIZE = 12, 24.0, 256
OPEN_FROM = 6  # jawOpen rises from here on; frames before it are neutral


@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head

    return load_head()


@pytest.fixture(scope="module")
def subject(tmp_path_factory, head) -> Path:
    """An enrollment folder: a sampled identity, the template's expressions moved onto it, the
    astronaut's face in the UV atlas (so the landmark detector finds the rendered face), and a
    caricature texture (a recoloured copy)."""
    from PIL import Image

    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_addon.enroll.blendshapes import transfer_expressions
    from magic_mirror_dev.subjects import astronaut_texture

    folder = tmp_path_factory.mktemp("enrollments") / "Ada"
    folder.mkdir()
    neutral = head.shape(identity=0.5 * head.sample_identity(np.random.default_rng(3))).astype(np.float32)
    deltas = transfer_expressions(head.vertices, head.expression_deltas, neutral, head.triangles)
    cam = orbit_camera(0.0, 0.0, 0.6, neutral.mean(0), 800.0, 512, 512)
    np.savez_compressed(
        folder / "enrollment.npz", neutral=neutral, expression_deltas=deltas,
        expression_names=np.array(head.expression_names), identity=np.zeros(len(head.identity_sigma), np.float32),
        camera_K=cam.K[None], camera_R=cam.R[None], camera_t=cam.t[None],
        image_sizes=np.array([[512, 512]], np.int32), sh=np.zeros((1, 9, 3), np.float32))
    texture = astronaut_texture(head, 512)
    Image.fromarray(texture).save(folder / "photo_texture.png")
    Image.fromarray(texture[:, :, ::-1].copy()).save(folder / "caricature_texture.png")
    (folder / "report.json").write_text('{"views": [], "warnings": []}\n')
    return folder


def _truth_take(subject: Path, head):
    from magic_mirror_addon.enroll import load_enrollment
    from magic_mirror_addon.performance import Performance, camera_poses, face_pivot
    from magic_mirror_addon.track.take import Take

    names = list(head.expression_names)
    w = np.zeros((N_FRAMES, len(names)), np.float32)
    w[OPEN_FROM:, names.index("jawOpen")] = np.linspace(0.4, 0.8, N_FRAMES - OPEN_FROM)
    ypr = np.zeros((N_FRAMES, 3))
    ypr[:, 0] = np.linspace(0, 10, N_FRAMES)  # a slow head turn
    perf = Performance(w, ypr, np.zeros((N_FRAMES, 3)), FPS, names)
    K, R, t = camera_poses(perf, face_pivot(load_enrollment(subject).neutral, head), SIZE)
    n = N_FRAMES
    return Take(fps=FPS, time=np.arange(n) / FPS, rotation=R, translation=t, weights=w, valid=np.ones(n, bool),
                flagged=np.zeros(n, bool), residual=np.zeros(n), landmarks=np.full((n, 468, 2), np.nan, np.float32),
                K=K, image_size=np.array([SIZE, SIZE]), source="truth", frame_index=np.arange(n),
                expression_names=names)


@pytest.fixture(scope="module")
def takes(tmp_path_factory, subject, head) -> dict:
    """{"truth": the scripted take, "tracked": the take tracked from the clip rendered from it}."""
    from PIL import Image

    from magic_mirror_addon.track import subject_model, take_from_frames, track_frames
    from magic_mirror_addon.track.take import save_take

    folder = tmp_path_factory.mktemp("clip")
    truth = _truth_take(subject, head)
    truth_path = save_take(truth, folder / "truth.npz")
    frames_dir = folder / "frames"
    proc = subprocess.run([sys.executable, str(ROOT / "operators" / "headless.py"), "render-take", str(subject),
                           str(truth_path), str(frames_dir)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    frames = [np.asarray(Image.open(p).convert("RGB")) for p in sorted(frames_dir.glob("frame_*.png"))]
    assert len(frames) == N_FRAMES
    results = list(track_frames(frames, subject_model(subject), FPS, K=truth.K))
    tracked = take_from_frames(results, FPS, truth.K, (SIZE, SIZE), source="clip", expression_names=head.expression_names)
    assert tracked.valid.all(), "the detector lost the rendered face"
    return {"truth": truth, "tracked": save_take(tracked, folder / "take.npz"), "truth_path": truth_path}


def _ops(installed_extension):
    return (importlib.import_module(f"{installed_extension}.operators.track"),
            importlib.import_module(f"{installed_extension}.operators.bake"),
            importlib.import_module(f"{installed_extension}.operators.animation"))


def _tracked_head(bpy, installed_extension, subject: Path, take):
    from magic_mirror_addon.track.take import load_take

    track, _, _ = _ops(installed_extension)
    assert bpy.ops.magic_mirror.enroll(filepath=str(subject / "enrollment.npz"), subject_name="Ada") == {"FINISHED"}
    head = bpy.context.view_layer.objects.active
    take = load_take(take) if isinstance(take, Path) else take
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, take.n_frames
    track.key_take(head, take, bpy.context, name="clip", frame_start=1)
    track.add_take_camera(take, bpy.context, name="clip", frame_start=1)
    return head


def _local_mesh(bpy, obj, frame: int) -> np.ndarray:
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    co = np.zeros(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return co.reshape(-1, 3)


def _shape_key_mix(obj, weights: np.ndarray) -> np.ndarray:
    keys = obj.data.shape_keys.key_blocks
    get = lambda k: np.array([v.co[:] for v in k.data], np.float32)  # noqa: E731
    basis = get(keys[0])
    return basis + sum(w * (get(keys[i + 1]) - basis) for i, w in enumerate(weights) if w)


def test_bake_makes_the_caricature_from_a_tracked_clip(magic_mirror, installed_extension, subject, takes, head):
    bpy = magic_mirror
    _, bake, animation = _ops(installed_extension)
    tracked = _tracked_head(bpy, installed_extension, subject, takes["tracked"])
    assert "UNDO" in bpy.types.MAGIC_MIRROR_OT_bake_caricature.bl_options
    assert not getattr(bpy.types.MAGIC_MIRROR_OT_bake_caricature, "is_placeholder", False)
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    car = bpy.context.view_layer.objects.active
    assert car.name == "Ada Caricature" and car[bake.BAKE_SOURCE] == tracked
    # the rig: the head's topology, 47 shape keys named as the head's, the caricature's own Basis
    assert len(car.data.vertices) == len(head.vertices)
    assert [k.name for k in car.data.shape_keys.key_blocks] == ["Basis"] + list(head.expression_names)
    basis = np.array([v.co[:] for v in car.data.shape_keys.key_blocks[0].data])
    person = np.array([v.co[:] for v in tracked.data.shape_keys.key_blocks[0].data])
    assert np.linalg.norm(basis - person, axis=1).mean() > 1e-3  # translated, not the person's face
    # keyframes: every shape key and the transform on each of the take's frames, as on the head
    key_curves = animation.fcurves(car.data.shape_keys)
    assert len(key_curves) == 46 and all(len(fc.keyframe_points) == N_FRAMES for fc in key_curves)
    frames, values = animation.read_keys(car.data.shape_keys, animation.shape_key_path("jawOpen"))
    _, head_values = animation.read_keys(tracked.data.shape_keys, animation.shape_key_path("jawOpen"))
    np.testing.assert_allclose(values, head_values, atol=1e-6)
    assert values[-1] > values[0] + 0.2  # the tracker saw the jaw open
    assert {fc.data_path for fc in animation.fcurves(car)} >= {"location", "rotation_euler"}
    # the tracked gaze: keyed on the caricature as on the head, so its eyeballs turn as the head's
    _, head_yaw = animation.read_keys(tracked, '["mm_gaze_yaw_L"]')
    _, car_yaw = animation.read_keys(car, '["mm_gaze_yaw_L"]')
    assert len(car_yaw) == N_FRAMES and np.abs(car_yaw - head_yaw).max() < 1e-6
    for f in (1, N_FRAMES):
        bpy.context.scene.frame_set(f)
        np.testing.assert_allclose(np.array(car.matrix_world), np.array(tracked.matrix_world), atol=1e-5)
    # the corrective: a Mesh Cache of the exact frames; factor 1 = the exact result, 0 = the rig
    from magic_mirror_addon.bake.pc2 import read_pc2

    mod = car.modifiers[bake.CORRECTIVE]
    assert mod.type == "MESH_CACHE" and mod.cache_format == "PC2" and mod.factor == 1.0
    cache, _, _ = read_pc2(bpy.path.abspath(mod.filepath))
    assert cache.shape == (N_FRAMES, len(head.vertices), 3)
    np.testing.assert_allclose(_local_mesh(bpy, car, N_FRAMES), cache[-1], atol=1e-6)
    mod.factor = 0.0
    rig_only = _local_mesh(bpy, car, N_FRAMES)
    np.testing.assert_allclose(rig_only, _shape_key_mix(car, [k.value for k in car.data.shape_keys.key_blocks[1:]]),
                               atol=1e-5)
    # the bake's figure: the rig alone (factor 0) against the exact frames, mean over frames in mm
    dist = [np.linalg.norm(_local_mesh(bpy, car, f + 1) - cache[f], axis=1).mean() * 1000 for f in range(N_FRAMES)]
    assert car[bake.BAKE_STATS] == pytest.approx(np.mean(dist), rel=1e-3, abs=1e-4)
    # the caricature texture material, packed
    mat = car.active_material
    assert mat.name == "Ada Caricature" and mat.node_tree.nodes["Caricature"].image.packed_file is not None
    # a scene that renders at once: the source head hidden (kept), a light and world of the add-on's
    assert tracked.name in bpy.data.objects and tracked.hide_get() and tracked.hide_render
    assert all(c.hide_render for c in tracked.children_recursive) and not car.hide_render and not car.hide_get()
    lights = [o for o in bpy.context.scene.objects if o.get(bake.STAGE_TAG) == "light"]
    assert len(lights) == 1 and lights[0].data.type == "AREA"
    bpy.context.scene.frame_set(1)
    centre = np.array(car.matrix_world.translation)
    aim = np.array(lights[0].matrix_world.to_3x3() @ __import__("mathutils").Vector((0, 0, -1)))
    to_face = centre - np.array(lights[0].matrix_world.translation)
    assert 0.5 < np.linalg.norm(to_face) < 2.0 and aim @ to_face / np.linalg.norm(to_face) > 0.95   # aimed at the face
    assert bpy.context.scene.world.name == bake.STAGE_WORLD


def _camera_box(bpy, obj, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of ``obj``'s posed vertices seen through the scene camera (0-1 frame units; 1-99 %)."""
    from bpy_extras.object_utils import world_to_camera_view

    scene = bpy.context.scene
    scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    q = np.array([world_to_camera_view(scene, scene.camera, obj.matrix_world @ v.co)[:2] for v in ev.data.vertices])
    return np.percentile(q, 1, axis=0), np.percentile(q, 99, axis=0)


def test_the_take_camera_frames_the_head_in_wide_footage(magic_mirror, installed_extension, subject, takes, head):
    """Footage where the face is a fifth of the frame (the tracked clip padded to 5x its size):
    the take camera crops to the head, so the head and, after Bake, the caricature fill the frame,
    while the head's landmarks, seen through it and mapped back through the crop, still fall on
    the detected ones (the crop is a zoom: nothing moves in the world)."""
    from dataclasses import replace

    from mathutils import Vector

    from bpy_extras.object_utils import world_to_camera_view
    from magic_mirror_addon.face.metrics import nme
    from magic_mirror_addon.track.take import load_take

    bpy = magic_mirror
    take = load_take(takes["tracked"])
    pad = 2 * SIZE
    K = take.K.copy()
    K[:2, 2] += pad
    wide = replace(take, K=K, image_size=np.array([5 * SIZE, 5 * SIZE]), landmarks=take.landmarks + pad)
    tracked = _tracked_head(bpy, installed_extension, subject, wide)
    scene, cam = bpy.context.scene, bpy.context.scene.camera
    x0, y0, cw, ch = cam["magic_mirror_crop"]
    assert cw < 0.5 * 5 * SIZE and (scene.render.resolution_x, scene.render.resolution_y) == (5 * SIZE, 5 * SIZE)
    for f in (1, N_FRAMES):
        lo, hi = _camera_box(bpy, tracked, f)
        assert max(hi - lo) > 0.6 and (lo > -0.05).all() and (hi < 1.05).all(), (f, lo, hi)
        ev = tracked.evaluated_get(bpy.context.evaluated_depsgraph_get())   # the posed person's mesh
        co = np.array([v.co[:] for v in ev.data.vertices])
        lm = np.einsum("lk,lkc->lc", head.landmark_barycentrics, co[head.triangles[head.landmark_triangles]])
        q = [world_to_camera_view(scene, cam, tracked.matrix_world @ Vector(p.tolist())) for p in lm]
        px = np.array([(x0 + v.x * cw - 0.5, y0 + (1.0 - v.y) * ch - 0.5) for v in q])
        assert nme(px, wide.landmarks[f - 1]) < 0.08, f
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    car = bpy.context.view_layer.objects.active
    lo, hi = _camera_box(bpy, car, N_FRAMES)
    assert max(hi - lo) > 0.6 and (lo > -0.05).all() and (hi < 1.05).all(), (lo, hi)


def test_bake_in_a_scene_without_camera_adds_one_that_frames_the_caricature(magic_mirror, installed_extension,
                                                                              subject, takes):
    """A take keyed without its camera (as from a Live Link CSV): Bake adds "Magic Mirror Camera",
    in front of the caricature, which it fills, and aims its key light from there."""
    from magic_mirror_addon.track.take import load_take

    bpy = magic_mirror
    track, bake, _ = _ops(installed_extension)
    assert bpy.ops.magic_mirror.enroll(filepath=str(subject / "enrollment.npz"), subject_name="Ada") == {"FINISHED"}
    head_obj = bpy.context.view_layer.objects.active
    take = load_take(takes["tracked"])
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, take.n_frames
    track.key_take(head_obj, take, bpy.context, name="csv", frame_start=1)
    assert bpy.context.scene.camera is None
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    car = bpy.context.view_layer.objects.active
    cam = bpy.context.scene.camera
    assert cam is not None and cam.name == bake.STAGE_CAMERA
    lo, hi = _camera_box(bpy, car, 1)
    assert 0.6 < max(hi - lo) and (lo > -0.05).all() and (hi < 1.05).all(), (lo, hi)


def test_bake_in_the_startup_scene_hides_its_cube_and_light(magic_mirror, installed_extension, subject, takes, capfd):
    """Blender's startup scene: its 2 m cube holds the take camera (at the origin) and the face, its
    1000 W point light would outshine the key light. Bake hides both (kept in the file) and says
    so; a mesh of the user's own round the face is only named, never hidden."""
    bpy = magic_mirror
    bpy.ops.wm.read_homefile(use_factory_startup=True)
    if installed_extension not in bpy.context.preferences.addons:
        bpy.ops.preferences.addon_enable(module=installed_extension)
    _, bake, _ = _ops(installed_extension)
    assert {"Cube", "Light"} <= set(bpy.data.objects.keys())
    room = bpy.data.meshes.new("Room")
    room.from_pydata([(x, y, z) for x in (-4, 4) for y in (-4, 4) for z in (-3, 3)], [], [])
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Room", room))
    tracked = _tracked_head(bpy, installed_extension, subject, takes["tracked"])
    capfd.readouterr()
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    out = capfd.readouterr().out
    car = bpy.context.view_layer.objects.active
    cube, light, user_room = (bpy.data.objects[n] for n in ("Cube", "Light", "Room"))
    assert cube.hide_render and cube.hide_get() and light.hide_render and light.hide_get()   # hidden, kept
    assert not user_room.hide_render and not user_room.hide_get()
    assert "'Cube'" in out and "'Light'" in out and "'Room'" in out, out
    assert not car.hide_render and tracked.hide_render
    stage_lights = [o for o in bpy.context.scene.objects if o.get(bake.STAGE_TAG) == "light"]
    assert [o.hide_render for o in stage_lights] == [False]
    rendered = [o for o in bpy.context.scene.objects if o.type == "LIGHT" and not o.hide_render]
    assert rendered == stage_lights   # the caricature is lit by the add-on's key light alone


def test_caricature_changes_where_the_expression_changed_and_nowhere_else(magic_mirror, installed_extension,
                                                                           subject, takes, head):
    from magic_mirror_addon.bake import rig
    from magic_mirror_addon.enroll import load_enrollment
    from magic_mirror_addon.translate import load_translator

    bpy = magic_mirror
    _tracked_head(bpy, installed_extension, subject, takes["truth"])
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    car = bpy.context.view_layer.objects.active
    first, neutral_again, opened = (_local_mesh(bpy, car, f) for f in (1, OPEN_FROM, N_FRAMES))
    # the same expression (and a different pose) gives the same caricature
    assert np.abs(neutral_again - first).max() < 1e-5
    # the caricature moved exactly as the translator moves it, and nowhere else
    e = load_enrollment(subject)
    expected = np.concatenate([x for _, x in rig.caricature_frames(load_translator(), e.neutral, e.expression_deltas,
                                                                   rig.weight_chunks(takes["truth"].weights),
                                                                   mu=bpy.context.scene.magic_mirror_bake.smoothing)])
    np.testing.assert_allclose(opened - first, expected[-1] - expected[0], atol=2e-5)
    moved = np.linalg.norm(opened - first, axis=1)
    jaw_region = np.abs(head.expression_deltas[head.expression_names.index("jawOpen")]).max(1) > 1e-3
    far = (head.groups["scalp"] | head.groups["ears"]) & ~jaw_region
    assert moved[jaw_region].max() > 5e-3  # the jaw opened by millimetres
    # where the jaw is: the scalp and ears stay almost still (the translator's L_dexp)
    assert moved[far].mean() < 0.1 * moved[jaw_region].mean()


def test_rebake_replaces_only_the_earlier_bake(magic_mirror, installed_extension, subject, takes, tmp_path):
    bpy = magic_mirror
    _, bake, animation = _ops(installed_extension)
    # the user's own things, made before the first bake
    mine = bpy.data.objects.new("Ada Caricature", bpy.data.meshes.new("my mesh"))
    bpy.context.scene.collection.objects.link(mine)
    mine.location = (1.0, 2.0, 3.0)
    mine_mat = bpy.data.materials.new("my material")
    mine.data.materials.append(mine_mat)
    head = _tracked_head(bpy, installed_extension, subject, takes["truth_path"])
    head_actions = sorted(a.name for a in bpy.data.actions)
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    first = bpy.context.view_layer.objects.active
    first_name, first_cache = first.name, Path(first[bake.BAKE_CACHE])
    assert first_name != "Ada Caricature" and first_cache.is_file()
    first_basis = np.array([v.co[:] for v in first.data.shape_keys.key_blocks[0].data])
    # the user edits other objects between bakes
    mine.location = (4.0, 5.0, 6.0)
    mine_mat.diffuse_color = (0.1, 0.2, 0.3, 1.0)
    bpy.context.view_layer.objects.active = head
    bpy.context.scene.magic_mirror_bake.strength = 0.5
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    second = bpy.context.view_layer.objects.active
    bakes = [o for o in bpy.data.objects if o.get(bake.BAKE_SOURCE) is not None]
    assert bakes == [second] and second.name == first_name  # the old bake is gone, its name reused
    assert not first_cache.exists() and Path(second[bake.BAKE_CACHE]).is_file()
    assert second["magic_mirror_strength"] == pytest.approx(0.5)
    second_basis = np.array([v.co[:] for v in second.data.shape_keys.key_blocks[0].data])
    assert np.abs(second_basis - first_basis).max() > 1e-4
    # the user's objects, materials and the head's own animation are as the user left them
    assert bpy.data.objects["Ada Caricature"] == mine and tuple(mine.location) == (4.0, 5.0, 6.0)
    assert mine.data.materials[0] == mine_mat and tuple(mine_mat.diffuse_color)[:3] == pytest.approx((0.1, 0.2, 0.3))
    assert [a.name for a in bpy.data.actions if a.get(bake.BAKE_ID) is None] == head_actions
    assert len(animation.fcurves(head.data.shape_keys)) == 46


def test_bake_without_caricature_texture_uses_the_photo_and_warns(magic_mirror, installed_extension, subject,
                                                                  takes, tmp_path, capfd):
    bpy = magic_mirror
    plain = tmp_path / "Ada"
    shutil.copytree(subject, plain)
    (plain / "caricature_texture.png").unlink()
    head = _tracked_head(bpy, installed_extension, plain, takes["truth"])
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    car = bpy.context.view_layer.objects.active
    assert car.active_material == head.active_material  # the photo material, shared, not changed
    assert "no caricature texture" in capfd.readouterr().out


def test_bake_needs_a_tracked_head(magic_mirror, installed_extension, subject):
    bpy = magic_mirror
    assert bpy.ops.magic_mirror.enroll(filepath=str(subject / "enrollment.npz"), subject_name="Ada") == {"FINISHED"}
    with pytest.raises(RuntimeError, match="Track"):
        bpy.ops.magic_mirror.bake_caricature()
    assert not [o for o in bpy.data.objects if "Caricature" in o.name]


def _all_fcurves(action) -> list:
    if getattr(action, "layers", None):
        return [fc for layer in action.layers for strip in layer.strips for bag in strip.channelbags
                for fc in bag.fcurves]
    return list(action.fcurves)


def test_gltf_export_reimports_with_its_animation(magic_mirror, installed_extension, subject, takes, tmp_path, head):
    bpy = magic_mirror
    _tracked_head(bpy, installed_extension, subject, takes["truth"])
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    path = tmp_path / "ada.glb"
    assert bpy.ops.magic_mirror.export_caricature_gltf(filepath=str(path)) == {"FINISHED"}
    abc = tmp_path / "ada.abc"
    assert bpy.ops.magic_mirror.export_caricature_alembic(filepath=str(abc)) == {"FINISHED"}
    assert abc.stat().st_size > 100_000
    csv = tmp_path / "ada.csv"
    assert bpy.ops.magic_mirror.export_arkit_csv(filepath=str(csv)) == {"FINISHED"}
    from magic_mirror_addon.track import read_arkit_csv

    back = read_arkit_csv(csv, head.expression_to_arkit, head.arkit_names, fps=FPS,
                          expression_names=head.expression_names)
    jaw = head.expression_names.index("jawOpen")
    assert back.n_frames == N_FRAMES
    np.testing.assert_allclose(back.weights[:, jaw], takes["truth"].weights[:, jaw], atol=0.02)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(path))
    car = bpy.data.objects["Ada Caricature"]
    assert len(car.data.vertices) >= len(head.vertices)  # glTF splits vertices along UV seams
    assert [k.name for k in car.data.shape_keys.key_blocks][1:] == list(head.expression_names)
    assert {"Ada Caricature Eye R", "Ada Caricature Eye L", "Ada Caricature Mouth Interior"} <= {
        o.name for o in car.children}
    curves = [fc for a in bpy.data.actions for fc in _all_fcurves(a)]
    jaw = [fc for fc in curves if fc.data_path == 'key_blocks["jawOpen"].value']
    assert jaw and jaw[0].evaluate(N_FRAMES) == pytest.approx(0.8, abs=1e-3) and jaw[0].evaluate(1) == pytest.approx(0, abs=1e-3)
    assert any(fc.data_path == "rotation_quaternion" for fc in curves)  # the head turn
