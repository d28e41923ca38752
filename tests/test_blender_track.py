"""The Track button (``magic_mirror.track``) and "Apply ARKit CSV..." in the real, headless bpy: a
Blender-rendered clip of the template head keyed back onto the template head object, from a Movie
Clip and from a sequencer movie strip."""

from __future__ import annotations

import numpy as np
import pytest

from track_helpers import N_FRAMES
from track_helpers import performance as _performance


@pytest.fixture(scope="module")
def performance():
    return _performance()


def _curves(bpy, id_block):
    """{(data_path, index): fcurve} of the id's assigned Action (layered Actions since 4.4)."""
    ad = id_block.animation_data
    assert ad is not None and ad.action is not None
    action = ad.action
    if hasattr(action, "layers") and len(action.layers):
        fcurves = action.layers[0].strips[0].channelbag(ad.action_slot).fcurves
    else:
        fcurves = action.fcurves
    return {(fc.data_path, fc.array_index): fc for fc in fcurves}


def _template_head(bpy):
    assert bpy.ops.magic_mirror.add_template_head() == {"FINISHED"}
    return bpy.context.active_object


def _check_keys(bpy, head, frames: list[float], label: str):
    curves = _curves(bpy, head)
    for i in range(3):
        fc = curves[("location", i)]
        assert [k.co[0] for k in fc.keyframe_points] == pytest.approx(frames)
    loc = np.array([[curves[("location", i)].evaluate(f) for i in range(3)] for f in frames])
    assert 0.3 < np.median(loc[:, 1]) < 1.0  # in front of the camera (+Y), about 0.6 m
    shape = _curves(bpy, head.data.shape_keys)
    assert len(shape) == 46
    jaw = shape[('key_blocks["jawOpen"].value', 0)]
    values = [k.co[1] for k in jaw.keyframe_points]
    assert len(values) == len(frames) and 0.0 <= min(values) and max(values) <= 1.0
    assert head.animation_data.action.name.startswith(label)
    cam = bpy.context.scene.camera
    assert cam is not None and cam.name.startswith(label) and cam.data.show_background_images
    assert cam.data.background_images[0].clip is not None


def _check_head_sits_on_the_face(bpy, head, rendered, frame_offset: int) -> None:
    """Seen through the added camera, the keyed head's landmarks fall on the detected ones."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from magic_mirror_addon.face import FaceLandmarker, read_image
    from magic_mirror_addon.face.metrics import nme
    from magic_mirror_addon.head import load_head

    model = load_head()
    scene = bpy.context.scene
    cam = scene.camera
    x0, y0, cw, ch = cam["magic_mirror_crop"]   # the camera shows this crop of the footage, zoomed
    lm = FaceLandmarker(threads=1)
    keys = head.data.shape_keys.key_blocks
    for i in (0, 7, 15):
        scene.frame_set(frame_offset + i)
        weights = np.array([keys[n].value for n in model.expression_names], np.float32)
        points = model.landmarks(model.shape(expression=weights))
        M = head.matrix_world
        px = []
        for p in points:
            q = world_to_camera_view(scene, cam, M @ Vector(p.tolist()))
            px.append((x0 + q.x * cw - 0.5, y0 + (1.0 - q.y) * ch - 0.5))
        detected = lm.detect(read_image(rendered.frames[i]))[0].landmarks[:, :2]
        assert nme(np.array(px), detected) < 0.05, i


def _check_head_fills_the_frame(bpy, head, frame: int) -> None:
    """Through the take camera the head (every vertex, posed) fills the frame: its box spans most of
    the frame's height or width, inside it."""
    from bpy_extras.object_utils import world_to_camera_view

    scene = bpy.context.scene
    scene.frame_set(frame)
    ev = head.evaluated_get(bpy.context.evaluated_depsgraph_get())
    q = np.array([world_to_camera_view(scene, scene.camera, head.matrix_world @ v.co)[:2] for v in ev.data.vertices])
    lo, hi = np.percentile(q, 1, axis=0), np.percentile(q, 99, axis=0)
    assert max(hi - lo) > 0.6, (lo, hi)
    assert (lo > -0.05).all() and (hi < 1.05).all(), (lo, hi)


def test_track_from_a_movie_clip_keys_shape_keys_and_transform(magic_mirror, performance):
    bpy = magic_mirror
    rendered, truth = performance
    head = _template_head(bpy)
    clip = bpy.data.movieclips.load(str(rendered.video))
    clip.frame_start = 5
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 24, 1.0
    assert bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name) == {"FINISHED"}
    _check_keys(bpy, head, [5.0 + i for i in range(N_FRAMES)], "performance")  # the file's stem, any source
    # the template head has no enrollment camera: the focal length is estimated from the footage
    lens_truth = truth["K"][0, 0] * 36.0 / 192
    assert 0.5 * lens_truth < bpy.context.scene.camera.data.lens < 2.0 * lens_truth
    assert (bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y) == (192, 192)
    _check_head_sits_on_the_face(bpy, head, rendered, frame_offset=5)
    _check_head_fills_the_frame(bpy, head, 5)
    first = head.animation_data.action
    # tracking again makes a new Action and keeps the first one
    assert bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name) == {"FINISHED"}
    assert head.animation_data.action != first and first.name in bpy.data.actions and first.use_fake_user


def test_track_from_the_active_sequencer_strip(magic_mirror, performance):
    bpy = magic_mirror
    rendered, _ = performance
    head = _template_head(bpy)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    ed = scene.sequence_editor_create()
    strips = ed.strips if hasattr(ed, "strips") else ed.sequences
    strip = strips.new_movie("performance", str(rendered.video), channel=1, frame_start=20)
    strip.frame_offset_start = 3  # the first 3 frames trimmed away
    strip.frame_final_duration = 8
    ed.active_strip = strip
    assert bpy.ops.magic_mirror.track(source="STRIP") == {"FINISHED"}
    _check_keys(bpy, head, [20.0 + 3 + i for i in range(8)], "performance")


def _shown_frame(bpy, tmp_path, frame: int, video_frames: list) -> int:
    """The video frame the sequencer shows at scene ``frame`` (its render matched to the decoded frames)."""
    from magic_mirror_addon.face import read_image

    scene = bpy.context.scene
    scene.frame_set(frame)
    scene.render.use_sequencer = True
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(tmp_path / f"shown_{frame}.png")
    bpy.ops.render.render(write_still=True)
    img = read_image(scene.render.filepath).astype(np.float32)
    return int(np.argmin([np.abs(img - v.astype(np.float32)).mean() for v in video_frames]))


def test_keys_land_on_the_frames_the_strip_shows(magic_mirror, performance, tmp_path):
    """30 fps footage in a 24 fps scene: the scene takes the footage's rate, and at every keyed frame
    the sequencer shows the video frame that frame's key was tracked from."""
    bpy = magic_mirror
    from magic_mirror_addon.face import iter_video_frames
    from magic_mirror_addon.performance import write_mp4

    rendered, _ = performance
    video = write_mp4(tmp_path / "clip30.mp4", rendered.frames, 30.0)
    frames = list(iter_video_frames(video))
    head = _template_head(bpy)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    ed = scene.sequence_editor_create()
    strips = ed.strips if hasattr(ed, "strips") else ed.sequences
    strip = strips.new_movie("clip30.mp4", str(video), channel=1, frame_start=10)
    strip.frame_offset_start = 2
    strip.frame_final_duration = 9
    ed.active_strip = strip
    assert bpy.ops.magic_mirror.track(source="STRIP") == {"FINISHED"}
    assert scene.render.fps / scene.render.fps_base == pytest.approx(30.0)
    assert head.animation_data.action.name.startswith("clip30")  # the file's stem, not the strip's name
    keyed = [k.co[0] for k in _curves(bpy, head)[("location", 0)].keyframe_points]
    assert keyed == pytest.approx([12.0 + i for i in range(9)])
    for j in (0, 4, 8):  # tracked video frames 2, 6, 10
        assert _shown_frame(bpy, tmp_path, int(keyed[j]), frames) == 2 + j


def test_a_movie_clip_source_needs_a_name(magic_mirror, performance):
    bpy = magic_mirror
    rendered, _ = performance
    _template_head(bpy)
    bpy.data.movieclips.load(str(rendered.video))
    with pytest.raises(RuntimeError, match="name the Movie Clip"):
        bpy.ops.magic_mirror.track(source="CLIP", clip_name="")


def test_apply_arkit_csv(magic_mirror, tmp_path):
    bpy = magic_mirror
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import Take, write_arkit_csv
    from magic_mirror_addon.track.arkit_csv import rotation_from_angles

    head_model = load_head()
    n = 12
    w = np.zeros((n, 46), np.float32)
    jaw = head_model.expression_names.index("jawOpen")
    w[:, jaw] = np.linspace(0, 1, n)
    R = np.stack([rotation_from_angles(0.3 * np.sin(i / 3), 0.0, 0.0) for i in range(n)])
    take = Take(fps=30.0, time=np.arange(n) / 30.0, rotation=R, translation=np.tile([0, 0, 0.6], (n, 1)), weights=w,
                valid=np.ones(n, bool), flagged=np.zeros(n, bool), residual=np.zeros(n),
                landmarks=np.zeros((n, 468, 2), np.float32), K=np.eye(3), image_size=np.array([0, 0]))
    path = write_arkit_csv(take, tmp_path / "iphone.csv", head_model.expression_to_arkit, head_model.arkit_names)
    head = _template_head(bpy)
    bpy.context.scene.frame_current = 1
    assert bpy.ops.magic_mirror.apply_arkit_csv(filepath=str(path), fps=30.0) == {"FINISHED"}
    shape = _curves(bpy, head.data.shape_keys)
    values = [k.co[1] for k in shape[('key_blocks["jawOpen"].value', 0)].keyframe_points]
    assert values == pytest.approx(np.linspace(0, 1, n), abs=1e-4)


def test_performer_someone_else_retargets_onto_the_head(magic_mirror, performance):
    """Performer: Someone Else: the performer's identity is fitted from the footage and its frames are
    solved again with it; the head is keyed all the same (one key per frame, the jaw opening)."""
    bpy = magic_mirror
    rendered, truth = performance
    head = _template_head(bpy)
    clip = bpy.data.movieclips.load(str(rendered.video))
    clip.frame_start = 1
    assert bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name, performer="OTHER") == {"FINISHED"}
    _check_keys(bpy, head, [1.0 + i for i in range(N_FRAMES)], "performance")


def test_someone_elses_footage_is_refused_and_the_take_kept(magic_mirror, performance, tmp_path):
    """A head enrolled as someone else (a minimal enrollment folder: another identity with the
    template's expressions) and the template's clip: Performer "the enrolled person" reports an
    error that counts the frames and names Performer: Someone Else, keys nothing and keeps the
    head's earlier take; Performer "someone else" keys the clip."""
    from track_helpers import enrollment_folder

    from magic_mirror_addon.head import load_head

    bpy = magic_mirror
    rendered, _ = performance
    head = _template_head(bpy)
    clip = bpy.data.movieclips.load(str(rendered.video))
    clip.frame_start = 1
    assert bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name) == {"FINISHED"}
    earlier = head.animation_data.action
    n_actions = len(bpy.data.actions)
    model = load_head()
    rng = np.random.default_rng(5)
    alpha = rng.normal(size=len(model.identity_sigma)) * model.identity_sigma * 2.5
    head["magic_mirror_enrollment"] = str(enrollment_folder(tmp_path / "stranger", model.shape(identity=alpha), model))
    with pytest.raises(RuntimeError, match="Performer: Someone Else") as err:
        bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name)
    assert "frames" in str(err.value)
    assert head.animation_data.action == earlier and len(bpy.data.actions) == n_actions
    assert bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name, performer="OTHER") == {"FINISHED"}
    assert head.animation_data.action != earlier and earlier.name in bpy.data.actions


def test_a_clip_without_a_face_is_an_error_and_keys_nothing(magic_mirror, tmp_path):
    from magic_mirror_addon.performance import write_mp4

    bpy = magic_mirror
    rng = np.random.default_rng(0)
    noise = write_mp4(tmp_path / "noise.mp4", [rng.integers(0, 255, (160, 160, 3), np.uint8) for _ in range(12)], 24.0)
    head = _template_head(bpy)
    clip = bpy.data.movieclips.load(str(noise))
    with pytest.raises(RuntimeError, match="no face"):
        bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name)
    assert head.animation_data is None or head.animation_data.action is None


def test_track_in_the_startup_scene_hides_its_cube_round_the_camera(magic_mirror, installed_extension, performance,
                                                                    capfd):
    """Blender's startup cube (2 m, at the origin) holds the take camera: after Track the camera view
    would show the cube's inside, not the head on the footage. Track hides it (kept in the file) and
    says so; the startup light stays (Bake replaces it with the add-on's own key light)."""
    bpy = magic_mirror
    bpy.ops.wm.read_homefile(use_factory_startup=True)
    if installed_extension not in bpy.context.preferences.addons:
        bpy.ops.preferences.addon_enable(module=installed_extension)
    cube, light = bpy.data.objects["Cube"], bpy.data.objects["Light"]
    assert not cube.hide_render and not cube.hide_get()
    rendered, _ = performance
    head = _template_head(bpy)
    clip = bpy.data.movieclips.load(str(rendered.video))
    capfd.readouterr()
    assert bpy.ops.magic_mirror.track(source="CLIP", clip_name=clip.name) == {"FINISHED"}
    out = capfd.readouterr().out
    assert cube.name in bpy.data.objects and cube.hide_render and cube.hide_get()   # hidden, kept
    assert not light.hide_render and not light.hide_get()
    assert not head.hide_render and not head.hide_get()
    assert "'Cube'" in out, out
    assert bpy.context.scene.camera.name != "Camera"   # the take camera is the scene's
