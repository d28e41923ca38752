"""Errors in the Blender layer: each operator catches the engine's one base error and reports its
message (what to do) as an ERROR, never a traceback, and leaves nothing half-built. Broken installs
are made real: the installed extension's own MediaPipe model file is removed or damaged for a test
and put back afterwards. The modal Enroll's ``cancel()`` stops the worker and clears the UI."""

from __future__ import annotations

import importlib
import shutil
import types
from pathlib import Path

import numpy as np
import pytest


def _datablocks(bpy) -> dict[str, int]:
    return {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "materials", "images", "shape_keys")}


@pytest.fixture
def photo_dir(tmp_path):
    from magic_mirror_addon.face import samples
    from magic_mirror_addon.face.draw import write_png

    folder = tmp_path / "photos"
    folder.mkdir()
    write_png(folder / "astronaut.png", samples.astronaut())
    return folder


@pytest.fixture
def extension_model(installed_extension):
    """The installed extension's face landmark model file; restored after the test."""
    root = Path(importlib.import_module(installed_extension).__file__).parent
    path = root / "models" / "cache" / "mediapipe" / "face_landmark.tflite"
    backup = path.with_name(path.name + ".test-backup")
    shutil.copy2(path, backup)
    yield path
    shutil.move(str(backup), str(path))


@pytest.mark.parametrize("damage", ["missing", "corrupt"])
def test_enroll_with_a_broken_model_file_reports_it(magic_mirror, extension_model, photo_dir, tmp_path, damage):
    bpy = magic_mirror
    if damage == "missing":
        extension_model.unlink()
    else:
        data = bytearray(extension_model.read_bytes())
        data[500:532] = b"\0" * 32
        extension_model.write_bytes(bytes(data))
    before = _datablocks(bpy)
    with pytest.raises(RuntimeError, match=f"face_landmark.tflite is {damage}") as info:
        bpy.ops.magic_mirror.enroll(directory=str(photo_dir), files=[{"name": "astronaut.png"}],
                                    output_dir=str(tmp_path / "out"), subject_name="Ann")
    assert "Traceback" not in str(info.value) and "./mm setup" in str(info.value)
    assert _datablocks(bpy) == before
    assert not (tmp_path / "out" / "Ann").exists()


def test_enroll_into_an_unwritable_folder_reports_it(magic_mirror, photo_dir, tmp_path):
    bpy = magic_mirror
    blocker = tmp_path / "not a folder"
    blocker.write_text("x")
    before = _datablocks(bpy)
    with pytest.raises(RuntimeError, match="cannot write the enrollment"):
        bpy.ops.magic_mirror.enroll(directory=str(photo_dir), files=[{"name": "astronaut.png"}],
                                    output_dir=str(blocker), subject_name="Ann")
    assert _datablocks(bpy) == before and blocker.read_text() == "x"


@pytest.mark.parametrize("texture", ["photo_texture.png", "albedo_texture.png"])
def test_enrollment_with_a_missing_or_broken_texture_builds_nothing(magic_mirror, installed_extension, tmp_path,
                                                                    texture):
    """A damaged enrollment folder: the photo texture gone (or the albedo unreadable) -> an ERROR
    naming the file, and no object, mesh, material or image left behind."""
    from magic_mirror_addon.enroll.blendshapes import transfer_expressions
    from magic_mirror_addon.face.draw import write_png
    from magic_mirror_addon.head import load_head

    head = load_head()
    folder = tmp_path / "Ada"
    folder.mkdir()
    z = np.zeros((1, 3), np.float32)
    np.savez_compressed(folder / "enrollment.npz", neutral=head.vertices, expression_deltas=head.expression_deltas,
                        expression_names=np.array(head.expression_names), identity=np.zeros(3, np.float32),
                        camera_K=np.eye(3)[None], camera_R=np.eye(3)[None], camera_t=z,
                        image_sizes=np.array([[64, 64]], np.int32), sh=np.zeros((1, 9, 3), np.float32))
    for name in ("photo_texture.png", "albedo_texture.png"):
        write_png(folder / name, np.full((32, 32, 3), 90, np.uint8))
    if texture == "photo_texture.png":
        (folder / texture).unlink()
        want = "photo_texture.png is missing"
    else:
        (folder / texture).write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)  # a PNG header, no image
        want = "albedo_texture.png cannot be read"
    bpy = magic_mirror
    before = _datablocks(bpy)
    with pytest.raises(RuntimeError, match=want):
        bpy.ops.magic_mirror.enroll(filepath=str(folder / "enrollment.npz"), subject_name="Ada")
    assert _datablocks(bpy) == before
    enroll_ops = importlib.import_module(f"{installed_extension}.operators.enroll")
    engine = importlib.import_module(f"{installed_extension}.magic_mirror_addon")
    e = importlib.import_module(f"{installed_extension}.magic_mirror_addon.enroll").load_enrollment(folder)
    with pytest.raises(importlib.import_module(f"{engine.__name__}.errors").MagicMirrorError, match=want):
        enroll_ops.build_head_object(e, "Ada")
    assert _datablocks(bpy) == before


def test_add_template_head_reports_a_broken_head_model(magic_mirror, installed_extension):
    head_model = importlib.import_module(f"{installed_extension}.magic_mirror_addon.head.model")
    path = Path(head_model.HEAD_FILE)
    backup = path.with_name("head.npz.test-backup")
    shutil.copy2(path, backup)
    head_model._cached.cache_clear()
    try:
        path.write_bytes(b"not an npz")
        bpy = magic_mirror
        before = _datablocks(bpy)
        with pytest.raises(RuntimeError, match="head model .* cannot be read"):
            bpy.ops.magic_mirror.add_template_head()
        assert _datablocks(bpy) == before
    finally:
        shutil.move(str(backup), str(path))
        head_model._cached.cache_clear()


def test_modal_enroll_cancel_stops_the_worker_and_clears_the_ui(magic_mirror, installed_extension, photo_dir,
                                                                tmp_path):
    """``cancel()`` is what Blender calls when it ends a running modal operator (file closed,
    window gone). Headless Blender cannot run a modal operator, so the operator's own cancel() runs
    on a stand-in instance holding what execute() sets (a running EnrollJob); the worker, the
    window manager and the workspace are Blender's and the engine's own."""
    bpy = magic_mirror
    enroll_ops = importlib.import_module(f"{installed_extension}.operators.enroll")
    op_class = enroll_ops.MAGIC_MIRROR_OT_enroll
    job = enroll_ops.EnrollJob([photo_dir / "astronaut.png"], tmp_path / "Zed", texture_size=256)
    wm = bpy.context.window_manager
    wm.progress_begin(0, 100)
    workspace = bpy.context.workspace
    if workspace is not None:
        workspace.status_text_set("Magic Mirror: detecting faces (0%), Esc to cancel")
    op = types.SimpleNamespace(_job=job, _timer=None)
    op._end_ui = lambda context: op_class._end_ui(op, context)
    job.start()
    op_class.cancel(op, bpy.context)
    assert job.done, "cancel() must wait for the worker to stop"
    assert job.error is not None and type(job.error).__name__ == "EnrollmentCancelled"
    assert not (tmp_path / "Zed").exists() and not list(tmp_path.glob(".Zed*"))
    assert op._timer is None


@pytest.mark.parametrize("module, op_name", [("enroll", "MAGIC_MIRROR_OT_enroll"),
                                             ("caricature_texture", "MAGIC_MIRROR_OT_caricature_texture"),
                                             ("bake", "MAGIC_MIRROR_OT_bake_caricature")])
def test_modal_loop_esc_cancels_and_a_finished_job_is_finished_once(magic_mirror, installed_extension, module,
                                                                    op_name):
    """The modal loop all three long operators share (operators/jobs.py), driven with Blender's own
    window manager and stand-in events (headless Blender delivers none): other events pass through,
    Esc asks the worker to stop, a timer tick updates the progress and, once the worker has ended,
    clears the UI and hands over to the operator's _finish exactly once."""
    bpy = magic_mirror
    ops = importlib.import_module(f"{installed_extension}.operators.{module}")
    jobs = importlib.import_module(f"{installed_extension}.operators.jobs")
    op_class = getattr(ops, op_name)
    assert issubclass(op_class, jobs.ModalJobMixin)
    gate = __import__("threading").Event()

    class Waiting(jobs.BackgroundJob):
        def work(self):
            gate.wait(10)
            return "made" if not self.cancelled() else None

    finished = []
    job = Waiting().start()
    op = types.SimpleNamespace(_job=job, _timer=None, _finish=lambda context: finished.append(job.result) or {"FINISHED"})
    op._end_ui = lambda context: op_class._end_ui(op, context)
    bpy.context.window_manager.progress_begin(0, 100)
    event = lambda t, v="NOTHING": types.SimpleNamespace(type=t, value=v)  # noqa: E731
    assert op_class.modal(op, bpy.context, event("MOUSEMOVE")) == {"PASS_THROUGH"}
    job.progress, job.message = 0.4, "working"
    assert op_class.modal(op, bpy.context, event("TIMER")) == {"RUNNING_MODAL"}  # still running
    assert op_class.modal(op, bpy.context, event("ESC", "PRESS")) == {"RUNNING_MODAL"}
    assert job.cancelled()
    gate.set()
    job.join(10)
    assert op_class.modal(op, bpy.context, event("TIMER")) == {"FINISHED"}
    assert finished == [None] and op._progress_ended
