"""The Enroll button (``magic_mirror.enroll``) and ``build_head_object`` in the real, headless bpy,
through the installed extension (fixtures in conftest.py).

Two enrollment folders: one written here in the documented format from the template head (an
identity sampled from the head model, its 46 expressions moved by the engine's deformation
transfer, a known texture), read back with the engine's ``load_enrollment``; and one made end to
end by the operator (``run_enrollment``) on small Blender renders of a synthetic subject (the
renders are the enroll-fit tests' ones, cached in models/cache/enroll_tests/).

Undo: ``bpy.ops.ed.undo`` cannot run headless (its poll needs a window), so undo itself is not
exercised here; the tests check the operator is an undoable, registered operator that creates
everything in one call (one undo step) and never touches existing data.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pytest

SIZE = 384
VIEWS_A = [(0.0, 0.0), (-30.0, 0.0), (30.0, 0.0)]  # same renders as tests/test_enroll_fit_pipeline.py


@pytest.fixture(scope="session")
def head():
    from magic_mirror_addon.head import load_head

    return load_head()


def _known_texture(size: int = 256) -> np.ndarray:
    yy, xx = np.mgrid[0:size, 0:size]
    return np.stack([xx * 255 // size, yy * 255 // size, ((xx // 32 + yy // 32) % 2) * 200 + 30], -1).astype(np.uint8)


@pytest.fixture(scope="session")
def template_enrollment(tmp_path_factory, head) -> Path:
    """An enrollment folder in the documented format (see magic_mirror_addon/enroll/pipeline.py)."""
    from PIL import Image

    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_addon.enroll.blendshapes import transfer_expressions

    folder = tmp_path_factory.mktemp("enrollments") / "Ada"
    folder.mkdir()
    identity = head.sample_identity(np.random.default_rng(3))
    neutral = head.shape(identity=identity)
    deltas = transfer_expressions(head.vertices, head.expression_deltas, neutral, head.triangles)
    cam = orbit_camera(0.0, 0.0, 0.6, neutral.mean(0), 800.0, 512, 512)
    np.savez_compressed(
        folder / "enrollment.npz", neutral=neutral.astype(np.float32), expression_deltas=deltas,
        expression_names=np.array(head.expression_names), identity=identity.astype(np.float32),
        camera_K=cam.K[None], camera_R=cam.R[None], camera_t=cam.t[None],
        image_sizes=np.array([[512, 512]], np.int32), sh=np.zeros((1, 9, 3), np.float32),
    )
    Image.fromarray(_known_texture()).save(folder / "photo_texture.png")
    Image.fromarray(_known_texture()[::-1].copy()).save(folder / "albedo_texture.png")
    (folder / "report.json").write_text('{"views": [], "warnings": []}\n')
    return folder


def _engine(installed_extension):
    enroll_ops = importlib.import_module(f"{installed_extension}.operators.enroll")
    engine = importlib.import_module(f"{installed_extension}.magic_mirror_addon.enroll")
    return enroll_ops, engine


def _shape_key_coords(obj, name):
    key = obj.data.shape_keys.key_blocks[name]
    co = np.zeros(len(key.data) * 3, np.float32)
    key.data.foreach_get("co", co)
    return co.reshape(-1, 3)


def _check_head_object(bpy, obj, enrollment, head, label, active=True):
    assert obj.name.startswith(f"{label} Head") and obj.type == "MESH"
    mesh = obj.data
    # Mesh: the template's hm08 polygons (quads, some triangles), the person's neutral.
    assert len(mesh.vertices) == len(head.vertices)
    assert len(mesh.polygons) == len(head.polygons)
    sizes = np.zeros(len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    assert np.array_equal(sizes, (np.asarray(head.polygons) >= 0).sum(1))
    loops = np.zeros(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    assert np.array_equal(loops, np.asarray(head.polygons)[np.asarray(head.polygons) >= 0])
    co = np.zeros(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    assert np.allclose(co.reshape(-1, 3), enrollment.neutral, atol=1e-6)
    # UVs: the head model's atlas, per loop.
    assert [uv.name for uv in mesh.uv_layers] == ["UVMap"]
    uv = np.zeros(len(mesh.loops) * 2, np.float32)
    mesh.uv_layers["UVMap"].data.foreach_get("uv", uv)
    pu = np.asarray(head.polygon_uv)
    assert np.allclose(uv.reshape(-1, 2), head.uv[pu[pu >= 0]], atol=1e-6)
    # 47 shape keys, named as in the head model, with the enrollment's expressions.
    keys = mesh.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis"] + list(head.expression_names)
    assert np.allclose(_shape_key_coords(obj, "Basis"), enrollment.neutral, atol=1e-6)
    for i in (0, head.expression_names.index("jawOpen"), len(head.expression_names) - 1):
        name = head.expression_names[i]
        expected = enrollment.neutral + enrollment.expression_deltas[i]
        assert np.allclose(_shape_key_coords(obj, name), expected, atol=1e-6), name
    assert all(k.value == 0.0 and k.slider_min == 0.0 and k.slider_max == 1.0 for k in keys[1:])
    # The head model's vertex groups, for masking and weight painting.
    groups = {g.name: g.index for g in obj.vertex_groups}
    assert set(groups) == set(head.groups)
    in_mouth = [v.index for v in mesh.vertices if any(g.group == groups["mouth"] for g in v.groups)]
    assert np.array_equal(np.sort(in_mouth), np.nonzero(head.groups["mouth"])[0])
    # The photo material: Image Texture (packed photo) -> Principled Base Color, on the UV map.
    mat = obj.active_material
    assert mat is not None and mat.name.startswith(f"{label} Photo")
    nodes = mat.node_tree.nodes
    photo_node = nodes["Photo"]
    image = photo_node.image
    assert image.name.startswith(f"{label} Photo") and image.packed_file is not None
    assert tuple(image.size) == (256, 256)
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    (link,) = bsdf.inputs["Base Color"].links
    assert link.from_node == photo_node
    assert photo_node.inputs["Vector"].links[0].from_node.uv_map == "UVMap"
    # Blender stores rows bottom-up: the PNG's top row is the image's last row.
    px = np.zeros(256 * 256 * 4, np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(256, 256, 4)[::-1, :, :3]
    from PIL import Image

    truth = np.asarray(Image.open(enrollment.photo_texture_path).convert("RGB"), np.float32) / 255.0
    assert np.abs(px - truth).max() < 1.5 / 255.0
    # For Track and Bake: the enrollment folder on the object; the object is active and selected.
    assert Path(obj["magic_mirror_enrollment"]) == Path(enrollment.path).resolve()
    if active:
        assert bpy.context.view_layer.objects.active == obj and obj.select_get()
    assert obj.name in bpy.context.scene.objects


def test_build_head_object_from_an_enrollment_folder(magic_mirror, installed_extension, template_enrollment, head):
    bpy = magic_mirror
    enroll_ops, engine = _engine(installed_extension)
    enrollment = engine.load_enrollment(template_enrollment)
    obj = enroll_ops.build_head_object(enrollment, "Ada")
    assert obj.name == "Ada Head"
    _check_head_object(bpy, obj, enrollment, head, "Ada")
    assert obj["magic_mirror_subject"] == "Ada"
    # The expressions moved: jawOpen opens the mouth of this head, downward (-Z).
    jaw = _shape_key_coords(obj, "jawOpen") - _shape_key_coords(obj, "Basis")
    assert jaw[:, 2].min() < -0.01


def test_build_head_object_never_overwrites(magic_mirror, installed_extension, template_enrollment, head):
    bpy = magic_mirror
    enroll_ops, engine = _engine(installed_extension)
    enrollment = engine.load_enrollment(template_enrollment)
    # The user's own "Ada Head" (a cube) and "Ada Photo" image, which must survive untouched.
    bpy.ops.mesh.primitive_cube_add()
    theirs = bpy.context.active_object
    theirs.name = "Ada Head"
    their_image = bpy.data.images.new("Ada Photo", 8, 8)
    first = enroll_ops.build_head_object(enrollment, "Ada")
    second = enroll_ops.build_head_object(enrollment, "Ada")
    assert theirs.name == "Ada Head" and len(theirs.data.vertices) == 8
    assert their_image.name == "Ada Photo" and tuple(their_image.size) == (8, 8)
    names = {first.name, second.name, theirs.name}
    assert len(names) == 3 and all(n.startswith("Ada Head") for n in names)
    assert first.data != second.data and first.active_material != second.active_material
    _check_head_object(bpy, first, enrollment, head, "Ada", active=False)
    _check_head_object(bpy, second, enrollment, head, "Ada")
    assert not first.select_get()
    images = [i.name for i in bpy.data.images if i.name.startswith("Ada Photo")]
    assert len(images) == 3


def test_build_head_object_refuses_an_enrollment_of_another_model(magic_mirror, installed_extension,
                                                                  template_enrollment):
    bpy = magic_mirror
    enroll_ops, engine = _engine(installed_extension)
    enrollment = engine.load_enrollment(template_enrollment)
    enrollment.neutral = enrollment.neutral[:-5]
    with pytest.raises(engine.EnrollmentError, match="another head model"):
        enroll_ops.build_head_object(enrollment, "Ada")
    assert len(bpy.data.objects) == 0 and len(bpy.data.meshes) == 0


def test_enroll_operator_is_registered_undoable_and_replaces_the_placeholder(magic_mirror, installed_extension):
    bpy = magic_mirror
    enroll_ops, _ = _engine(installed_extension)
    cls = getattr(bpy.types, "MAGIC_MIRROR_OT_enroll", None)
    assert cls is enroll_ops.MAGIC_MIRROR_OT_enroll
    assert not getattr(cls, "is_placeholder", False)
    assert {"REGISTER", "UNDO"} <= set(cls.bl_options)
    assert bpy.ops.magic_mirror.enroll.poll()  # the sidebar's Enroll button is enabled
    props = bpy.ops.magic_mirror.enroll.get_rna_type().properties
    assert props["files"].fixed_type.identifier == "OperatorFileListElement"
    assert {"directory", "subject_name", "views", "output_dir"} <= set(props.keys())


def test_enroll_operator_loads_an_existing_enrollment(magic_mirror, template_enrollment, head, installed_extension,
                                                      capfd):
    bpy = magic_mirror
    _, engine = _engine(installed_extension)
    result = bpy.ops.magic_mirror.enroll(directory=str(template_enrollment), files=[{"name": "enrollment.npz"}],
                                         subject_name="Cy")
    assert result == {"FINISHED"}
    obj = bpy.data.objects["Cy Head"]
    _check_head_object(bpy, obj, engine.load_enrollment(template_enrollment), head, "Cy")
    assert "Enrolled" in capfd.readouterr().out


def test_enroll_operator_bad_input_reports_an_error_and_creates_nothing(magic_mirror, tmp_path):
    bpy = magic_mirror
    with pytest.raises(RuntimeError, match="no files chosen"):
        bpy.ops.magic_mirror.enroll()
    notes = tmp_path / "notes.txt"
    notes.write_text("not a photo")
    with pytest.raises(RuntimeError, match="neither a photo nor a video"):
        bpy.ops.magic_mirror.enroll(directory=str(tmp_path), files=[{"name": "notes.txt"}])
    from PIL import Image

    Image.fromarray(np.full((200, 200, 3), 128, np.uint8)).save(tmp_path / "grey.png")
    with pytest.raises(RuntimeError, match="no usable face"):
        bpy.ops.magic_mirror.enroll(directory=str(tmp_path), files=[{"name": "grey.png"}],
                                    output_dir=str(tmp_path / "out"), subject_name="Nobody")
    assert len(bpy.data.objects) == 0 and len(bpy.data.images) == 0
    assert not (tmp_path / "out" / "Nobody").exists() or not any((tmp_path / "out" / "Nobody").iterdir())


@pytest.fixture(scope="session")
def subject_renders(head):
    """3 views of a synthetic subject (Blender renders, cached like the enroll-fit tests')."""
    from magic_mirror_dev.subjects import render_subject
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.paths import CACHE_DIR

    _, paths, _ = render_subject(head, 7, size=SIZE, samples=8, views=VIEWS_A, cache_dir=CACHE_DIR / "enroll_tests",
                                 texture_size=512, landmarker=FaceLandmarker())
    return paths


def test_enroll_operator_end_to_end_on_renders(magic_mirror, subject_renders, head, installed_extension, tmp_path,
                                              capfd):
    bpy = magic_mirror
    _, engine = _engine(installed_extension)
    from PIL import Image

    photos = tmp_path / "photos"
    photos.mkdir()
    for p in subject_renders:
        (photos / p.name).write_bytes(p.read_bytes())
    Image.fromarray(np.full((240, 320, 3), 90, np.uint8)).save(photos / "wall.png")  # no face: skipped
    names = [p.name for p in subject_renders] + ["wall.png"]
    out = tmp_path / "enrollments"
    result = bpy.ops.magic_mirror.enroll(directory=str(photos), files=[{"name": n} for n in names],
                                         subject_name="Bea", output_dir=str(out), texture_size="512")
    assert result == {"FINISHED"}
    reports = capfd.readouterr().out
    assert "wall.png" in reports and "Warning" in reports  # the skipped photo is named
    obj = bpy.data.objects["Bea Head"]
    folder = Path(obj["magic_mirror_enrollment"])
    assert folder == (out / "Bea").resolve() and (folder / "enrollment.npz").is_file()
    enrollment = engine.load_enrollment(folder)
    assert enrollment.report["views_used"] == 3
    _check_head_object_quick(obj, enrollment, head)
    # Seen through the enrollment's own front camera, the textured head in Blender (flat
    # texture shading, no lighting) looks like the front photo: mesh, UVs and texture agree.
    front = np.asarray(Image.open(subject_renders[0]).convert("RGB"), np.float64)
    rendered = _render_flat(bpy, enrollment.cameras[0], tmp_path / "front.png")
    face = _face_pixels(enrollment, head, enrollment.cameras[0])
    assert face.sum() > 2000
    # Compared after a 1.5 px blur (the renders' sampling noise differs between CPUs), against the
    # floor of a flat face of the photo's median colour (44 grey levels here). Measured: 5.5; the
    # same render shifted by 4 px: 11.4.
    import cv2

    def blurred(image):
        return cv2.GaussianBlur(image, (0, 0), 1.5)

    err = np.median(np.abs(blurred(rendered) - blurred(front)).max(axis=2)[face])
    flat_floor = np.median(np.abs(np.median(front[face], axis=0) - front).max(axis=2)[face])
    assert err < 0.22 * flat_floor, (err, flat_floor)
    # Enrolling again under the same name: a new folder and a new object, the first kept.
    result = bpy.ops.magic_mirror.enroll(directory=str(photos), files=[{"name": n} for n in names[:3]],
                                         subject_name="Bea", output_dir=str(out), texture_size="512", refine=False)
    assert result == {"FINISHED"}
    assert (out / "Bea-2" / "enrollment.npz").is_file() and (out / "Bea" / "enrollment.npz").is_file()
    assert {"Bea Head", "Bea Head.001"} <= set(bpy.data.objects.keys())
    assert Path(bpy.data.objects["Bea Head.001"]["magic_mirror_enrollment"]) == (out / "Bea-2").resolve()


def _render_flat(bpy, camera, path: Path) -> np.ndarray:
    """Workbench render (flat texture colour) of the scene through an engine Camera (OpenCV axes)."""
    from mathutils import Matrix
    from PIL import Image

    data = bpy.data.cameras.new("Enrollment View")
    cam_obj = bpy.data.objects.new("Enrollment View", data)
    bpy.context.scene.collection.objects.link(cam_obj)
    world = np.eye(4)
    world[:3, :3] = camera.R.T @ np.diag([1.0, -1.0, -1.0])  # Blender cameras look down -Z, +Y up
    world[:3, 3] = camera.center
    cam_obj.matrix_world = Matrix(world.tolist())
    w, h = camera.width, camera.height
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = 36.0
    data.lens = camera.K[0, 0] * 36.0 / w
    data.shift_x = (camera.K[0, 2] + 0.5 - w / 2.0) / w
    data.shift_y = -(camera.K[1, 2] + 0.5 - h / 2.0) / w
    scene = bpy.context.scene
    scene.camera = cam_obj
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = w, h, 100
    scene.display.shading.light = "FLAT"
    scene.display.shading.color_type = "TEXTURE"
    scene.view_settings.view_transform = "Standard"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return np.asarray(Image.open(path).convert("RGB"), np.float64)


def _face_pixels(enrollment, head, camera) -> np.ndarray:
    """Pixels of the face group (eyes and mouth excluded: their cavities look different in the
    renders), eroded from the silhouette, as a boolean image."""
    import cv2

    tri = head.triangles[head.groups["face"][head.triangles].all(1)
                         & ~(head.groups["eyes"] | head.groups["mouth"])[head.triangles].any(1)]
    px = camera.project(enrollment.neutral.astype(np.float64))
    mask = np.zeros((camera.height, camera.width), np.uint8)
    for t in tri:
        cv2.fillConvexPoly(mask, np.rint(px[t]).astype(np.int32), 1)
    return cv2.erode(mask, np.ones((5, 5), np.uint8)) > 0


def _check_head_object_quick(obj, enrollment, head):
    keys = obj.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis"] + list(head.expression_names)
    assert np.allclose(_shape_key_coords(obj, "Basis"), enrollment.neutral, atol=1e-6)
    image = obj.active_material.node_tree.nodes["Photo"].image
    assert image.packed_file is not None and tuple(image.size) == (512, 512)


def test_enroll_job_runs_in_a_worker_thread_and_cancels(magic_mirror, installed_extension, subject_renders, tmp_path):
    """The UI path: the operator's worker (EnrollJob) in a thread, polled; Esc = cancel()."""
    enroll_ops, engine = _engine(installed_extension)
    out = tmp_path / "Dee"
    job = enroll_ops.EnrollJob(subject_renders, out, refine=False, texture_size=256)
    seen = []
    job.start()
    while not job.done:
        seen.append(job.progress)
        job.join(0.05)
    assert job.error is None, job.error
    assert job.result.path == out and (out / "enrollment.npz").is_file() and job.progress == 1.0
    assert seen == sorted(seen) and len(seen) > 1  # progress only goes up while it runs
    obj = enroll_ops.build_head_object(job.result, "Dee")
    assert len(obj.data.shape_keys.key_blocks) == 47
    # Cancelled (before its first step here): an EnrollmentCancelled, and nothing written.
    cancelled = enroll_ops.EnrollJob(subject_renders, tmp_path / "Eve", refine=False, texture_size=256)
    cancelled.cancel()
    cancelled.start()
    cancelled.join(60)
    assert isinstance(cancelled.error, engine.EnrollmentCancelled)
    assert not (tmp_path / "Eve").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["Dee"]


def test_enrollment_folders_are_never_reused(magic_mirror, installed_extension, tmp_path):
    import os

    enroll_ops, _ = _engine(installed_extension)
    # Unsaved .blend: the extension's own user folder (inside the test's throw-away Blender user dir).
    root = enroll_ops.default_enrollment_root()
    assert root.is_dir() and str(root).startswith(os.environ["BLENDER_USER_RESOURCES"])
    assert enroll_ops.unique_folder(tmp_path, "Ada / Lovelace?") == tmp_path / "Ada _ Lovelace"
    (tmp_path / "Ada").mkdir()
    assert enroll_ops.unique_folder(tmp_path, "Ada") == tmp_path / "Ada"  # empty: usable
    (tmp_path / "Ada" / "enrollment.npz").write_bytes(b"x")
    (tmp_path / "Ada-2").write_text("a file")
    assert enroll_ops.unique_folder(tmp_path, "Ada") == tmp_path / "Ada-3"
    photos, video, existing = enroll_ops.split_inputs([tmp_path / "a.JPG", tmp_path / "b.png", tmp_path / "turn.mp4"])
    assert [p.name for p in photos] == ["a.JPG", "b.png"] and video.name == "turn.mp4" and existing is None
    with pytest.raises(enroll_ops.EnrollInputError, match="one video at a time"):
        enroll_ops.split_inputs([tmp_path / "a.mp4", tmp_path / "b.mov"])
    with pytest.raises(enroll_ops.EnrollInputError, match="not both"):
        enroll_ops.split_inputs([tmp_path / "Ada" / "enrollment.npz", tmp_path / "a.jpg"])


def test_enroll_operator_from_a_video(magic_mirror, subject_renders, installed_extension, tmp_path):
    """A head-turn 'video' (the renders left, front, right, a few frames each): K views are
    picked from it and the head is built."""
    import cv2

    bpy = magic_mirror
    _, engine = _engine(installed_extension)
    frames = [cv2.imread(str(p)) for p in (subject_renders[1], subject_renders[0], subject_renders[2])]
    video = tmp_path / "turn.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (SIZE, SIZE))
    for frame in frames:
        for _ in range(3):
            writer.write(frame)
    writer.release()
    result = bpy.ops.magic_mirror.enroll(directory=str(tmp_path), files=[{"name": "turn.avi"}], views=3,
                                         subject_name="Vid", output_dir=str(tmp_path / "out"),
                                         texture_size="512", refine=False)
    assert result == {"FINISHED"}
    obj = bpy.data.objects["Vid Head"]
    enrollment = engine.load_enrollment(obj["magic_mirror_enrollment"])
    assert enrollment.report["views_used"] == 3 and len(enrollment.cameras) == 3
    assert len(obj.data.shape_keys.key_blocks) == 47
