"""A baked scene you can trust, move and render (issue 19), with the real headless Blender.

- ``bake`` run twice on one output replaces the scene whole: no ``.blend1``, no staging folder,
  no ``mm-headless-blender-*`` user folder left in the temp folder, the old cache gone with the
  .blend that played it; Ctrl-C during a bake or an export, or a bake that fails inside Blender,
  leaves the old .blend, its cache and its exports byte-identical (exit 130 / one ``error:`` line).
- ``bake --package DIR``: the folder copied elsewhere, the enrollment deleted, opened with bpy:
  every external path is inside the folder, the textures are packed, the caricature plays the
  engine's exact per-frame result, and one small frame renders to the scene's relative output.
- In the add-on: a re-bake in a saved file keeps the old cache until the .blend is saved.

The inputs are ``bench reliability``'s world (a real enrollment and take, made in a second).
"""

from __future__ import annotations

import importlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from magic_mirror_dev.bench import reliability

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.blender  # the command-line tests run bpy in subprocesses: both Blender versions


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return reliability.make_world(tmp_path_factory.mktemp("reliability"))


def _cli(args, tmp: Path, **kw) -> subprocess.Popen:
    """The real command line in a subprocess whose temp folder is ``tmp`` (to see what it leaves)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(tmp))
    return subprocess.Popen([sys.executable, "-m", "magic_mirror_addon", *map(str, args)], cwd=str(ROOT), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _run(args, tmp: Path) -> tuple[int, str, str]:
    proc = _cli(args, tmp)
    out, err = proc.communicate(timeout=600)
    return proc.returncode, out, err


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def scene(world, tmp_path_factory):
    """A real bake into ``out/scene.blend`` with a glTF, its temp folder and the outputs' folder."""
    tmp = tmp_path_factory.mktemp("tmpdir")
    out = tmp_path_factory.mktemp("scene")
    rc, _, err = _run(["bake", "--subject", world.subject, "--take", world.take, "-o", out / "scene.blend",
                       "--gltf", out / "scene.glb"], tmp)
    assert rc == 0, err
    return out, tmp


def test_bake_again_replaces_the_scene_whole_and_leaves_no_litter(world, scene, tmp_path):
    out, tmp = scene
    first_cache = list((out / "scene_magic_mirror").glob("*.pc2"))
    assert len(first_cache) == 1
    rc, stdout, err = _run(["bake", "--subject", world.subject, "--take", world.take, "-o", out / "scene.blend",
                            "--gltf", out / "scene.glb", "--strength", "1.5"], tmp)
    assert rc == 0 and "Traceback" not in err, err
    caches = list((out / "scene_magic_mirror").glob("*.pc2"))
    assert len(caches) == 1 and caches != first_cache  # the old .blend's cache went with it
    assert sorted(p.name for p in out.iterdir()) == ["scene.blend", "scene.glb", "scene_magic_mirror"]  # no .blend1
    assert not list(tmp.glob("mm-headless-blender-*"))


def test_ctrl_c_during_a_bake_keeps_the_old_scene(world, scene):
    out, tmp = scene
    before = _snapshot(out)
    proc = _cli(["bake", "--subject", world.subject, "--take", world.take, "-o", out / "scene.blend",
                 "--gltf", out / "scene.glb", "--abc", out / "scene.abc"], tmp, start_new_session=True)
    deadline = time.monotonic() + 300
    while not list(out.glob(".scene.mm-tmp-*")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # the bake is under way once its staging folder exists
    assert proc.poll() is None, proc.communicate()[1]
    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the command and its Blender
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert _snapshot(out) == before and not list(out.glob(".*"))
    assert not list(tmp.glob("mm-headless-blender-*"))


def test_ctrl_c_during_an_export_keeps_the_old_exports(scene, tmp_path):
    out, tmp = scene
    for name in ("x.glb", "x.abc", "x.csv"):
        (tmp_path / name).write_bytes(b"old " + name.encode())
    before = _snapshot(tmp_path)
    proc = _cli(["export", out / "scene.blend", "--gltf", tmp_path / "x.glb", "--abc", tmp_path / "x.abc",
                 "--csv", tmp_path / "x.csv"], tmp, start_new_session=True)
    deadline = time.monotonic() + 300
    while not [p for p in tmp_path.iterdir() if ".mm-tmp-" in p.name] and proc.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.02)  # the first export is being written
    assert proc.poll() is None, proc.communicate()[1]
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert _snapshot(tmp_path) == before and not list(tmp_path.glob(".*"))
    assert not list(tmp.glob("mm-headless-blender-*"))


def test_a_bake_failing_inside_blender_keeps_the_old_scene(world, scene):
    """The engine's run_headless (what bake and the demo call) given a truncated take, as if the
    command-line checks had let it through: one message naming the take, the old files as they were."""
    from magic_mirror_addon.headless import BakeCommandError, run_headless

    out, _ = scene
    before = _snapshot(out)
    with pytest.raises(BakeCommandError, match="take") as info:
        run_headless(["bake", str(world.subject), str(world.bad_takes["truncated"]), str(out / "scene.blend"),
                      "--gltf", str(out / "scene.glb")], echo=False, outputs=[out / "scene.blend", out / "scene.glb"])
    assert "Traceback" not in str(info.value) and "\n" not in str(info.value)
    assert _snapshot(out) == before and not list(out.glob(".*"))


@pytest.fixture(scope="module")
def moved_package(world, tmp_path_factory):
    """``bake --package``, the folder copied to another path, the enrollment deleted."""
    from magic_mirror_addon.enroll import load_enrollment

    work = tmp_path_factory.mktemp("package work")
    subject = work / "Ada"
    shutil.copytree(world.subject, subject)
    enrollment = load_enrollment(subject)
    rc, _, err = _run(["bake", "--subject", subject, "--take", world.take, "-o", work / "anna.blend",
                       "--package", work / "pkg"], work)
    assert rc == 0, err
    moved = tmp_path_factory.mktemp("elsewhere") / "a farm's shared storage" / "shot 010"
    shutil.copytree(work / "pkg", moved)
    shutil.rmtree(work)  # the enrollment, the original scene and its caches: all gone
    return moved, enrollment


def test_the_package_opens_anywhere_and_plays_the_exact_result(blender, world, moved_package, tmp_path):
    from magic_mirror_addon.bake import rig
    from magic_mirror_addon.track.take import load_take
    from magic_mirror_addon.translate import load_translator
    from magic_mirror_addon.translate.smoothing import SMOOTH_MU

    bpy = blender
    moved, e = moved_package
    assert sorted(p.name for p in moved.iterdir()) == ["anna.blend", "anna_magic_mirror"]
    bpy.ops.wm.open_mainfile(filepath=str(moved / "anna.blend"), load_ui=False)
    external = [Path(p).resolve() for p in bpy.utils.blend_paths(absolute=True)]
    assert external and all(moved.resolve() in p.parents for p in external), external
    assert all(img.packed_file is not None for img in bpy.data.images if img.source == "FILE")
    (car,) = [o for o in bpy.data.objects if o.get("magic_mirror_bake_source") is not None]
    mod = car.modifiers["Magic Mirror Corrective"]
    assert mod.filepath.startswith("//anna_magic_mirror/")
    take = load_take(world.take)
    expected = np.concatenate([x for _, x in rig.caricature_frames(
        load_translator(), e.neutral, e.expression_deltas, rig.weight_chunks(take.weights), mu=SMOOTH_MU)])
    scene = bpy.context.scene
    motion = []
    for i in range(take.n_frames):
        scene.frame_set(scene.frame_start + i)
        ev = car.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = ev.to_mesh()
        co = np.zeros(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        np.testing.assert_allclose(co.reshape(-1, 3), expected[i], atol=2e-5)
        motion.append(np.abs(co.reshape(-1, 3) - expected[0]).max())
    assert max(motion) > 1e-3  # the caricature moves (the jaw opens) over the take


def test_the_package_renders_a_frame_from_its_new_place(blender, moved_package):
    """What ``blender -b anna.blend -f 3`` does, with the bpy module: open, render frame 3 to the
    scene's own relative output (small and with Workbench, to keep the test fast)."""
    bpy = blender
    moved, _ = moved_package
    bpy.ops.wm.open_mainfile(filepath=str(moved / "anna.blend"), load_ui=False)
    scene = bpy.context.scene
    assert scene.render.filepath.startswith("//render/") and scene.camera is not None
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x = scene.render.resolution_y = 64
    scene.render.resolution_percentage = 100
    scene.frame_start = scene.frame_end = 3  # `-f 3`: an animation render of that one frame
    bpy.ops.render.render(animation=True)
    frame = Path(bpy.path.abspath(scene.render.frame_path(frame=3)))
    assert frame.is_file() and moved.resolve() in frame.resolve().parents


def _tracked_head(bpy, installed_extension, world, tmp_path: Path):
    """A copy of the world's enrollment enrolled as "Ada Head", the world's take keyed on it from
    frame 1 over the scene's range: (the copied enrollment folder, the head, the take)."""
    from magic_mirror_addon.track.take import load_take

    track = importlib.import_module(f"{installed_extension}.operators.track")
    subject = tmp_path / "Ada"
    shutil.copytree(world.subject, subject)
    assert bpy.ops.magic_mirror.enroll(filepath=str(subject / "enrollment.npz"), subject_name="Ada") == {"FINISHED"}
    head = bpy.context.view_layer.objects.active
    take = load_take(world.take)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, take.n_frames
    track.key_take(head, take, bpy.context, name="clip", frame_start=1)
    return subject, head, take


def test_rebake_in_a_saved_file_keeps_the_old_cache_until_saved(magic_mirror, installed_extension, world, tmp_path):
    bpy = magic_mirror
    bake = importlib.import_module(f"{installed_extension}.operators.bake")
    _, head, _ = _tracked_head(bpy, installed_extension, world, tmp_path)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shot.blend"))
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    first = bpy.context.view_layer.objects.active
    first_cache = Path(first[bake.BAKE_CACHE])
    assert first_cache.parent == tmp_path / "shot_magic_mirror"
    assert first.modifiers["Magic Mirror Corrective"].filepath == f"//shot_magic_mirror/{first_cache.name}"
    bpy.ops.wm.save_mainfile()
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    second_cache = Path(bpy.context.view_layer.objects.active[bake.BAKE_CACHE])
    assert first_cache.is_file() and second_cache.is_file()  # the saved shot.blend still plays the first
    bpy.ops.wm.save_mainfile()
    assert not first_cache.exists() and second_cache.is_file()
    # File > Export > Magic Mirror Package: the folder holds the .blend and the cache it plays; the
    # open file is left as it was (its modifier still plays its own cache)
    car = bpy.context.view_layer.objects.active
    before = car.modifiers["Magic Mirror Corrective"].filepath
    assert bpy.ops.magic_mirror.export_package(directory=str(tmp_path / "pkg")) == {"FINISHED"}
    assert sorted(p.name for p in (tmp_path / "pkg").iterdir()) == ["shot.blend", "shot_magic_mirror"]
    assert [p.name for p in (tmp_path / "pkg" / "shot_magic_mirror").iterdir()] == [second_cache.name]
    assert car.modifiers["Magic Mirror Corrective"].filepath == before and bpy.data.filepath.endswith("shot.blend")
    with pytest.raises(RuntimeError, match="not an empty folder"):  # a second package never mixes into the first
        importlib.import_module(f"{installed_extension}.operators.package").write_package(tmp_path / "pkg")


def test_bake_of_a_head_whose_enrollment_broke_reports_it(magic_mirror, installed_extension, world, tmp_path):
    """The enrollment file truncated after Enroll (a copy cut short): the Bake button reports what
    to do, as an ERROR without a traceback, and makes nothing."""
    bpy = magic_mirror
    subject, _, _ = _tracked_head(bpy, installed_extension, world, tmp_path)
    (subject / "enrollment.npz").write_bytes((world.bad_subjects["truncated"] / "enrollment.npz").read_bytes())
    before = {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "materials", "images", "actions")}
    with pytest.raises(RuntimeError, match="cannot be read as an enrollment .*enroll the person again") as info:
        bpy.ops.magic_mirror.bake_caricature()
    assert "Traceback" not in str(info.value)
    assert {k: len(getattr(bpy.data, k)) for k in before} == before
    assert not list(subject.glob("*.pc2"))


def test_a_bake_made_before_the_first_save_moves_with_the_file(magic_mirror, installed_extension, world, tmp_path):
    """Baked in an unsaved file (the cache goes to the enrollment folder), then saved, saved again
    elsewhere, moved, the enrollment deleted: the cache went with each save, by a relative path."""
    from magic_mirror_addon.bake.pc2 import read_pc2

    bpy = magic_mirror
    subject, _, take = _tracked_head(bpy, installed_extension, world, tmp_path)
    assert bpy.ops.magic_mirror.bake_caricature() == {"FINISHED"}
    car = bpy.context.view_layer.objects.active
    mod = car.modifiers["Magic Mirror Corrective"]
    name = Path(mod.filepath).name
    assert Path(mod.filepath).parent == subject  # no saved file yet: beside the enrollment
    (tmp_path / "shots").mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shots" / "a.blend"))
    assert mod.filepath == f"//a_magic_mirror/{name}" and (tmp_path / "shots" / "a_magic_mirror" / name).is_file()
    (tmp_path / "other").mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "other" / "b.blend"))
    assert mod.filepath == f"//b_magic_mirror/{name}" and (tmp_path / "other" / "b_magic_mirror" / name).is_file()
    exact, _, _ = read_pc2(tmp_path / "other" / "b_magic_mirror" / name)
    bpy.ops.wm.read_homefile(use_empty=True)
    shutil.move(str(tmp_path / "other"), str(tmp_path / "moved"))
    shutil.rmtree(subject)
    shutil.rmtree(tmp_path / "shots")
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "moved" / "b.blend"), load_ui=False)
    car = next(o for o in bpy.data.objects if o.get("magic_mirror_bake_source") is not None)
    bpy.context.scene.frame_set(take.n_frames)
    ev = car.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    co = np.zeros(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    np.testing.assert_allclose(co.reshape(-1, 3), exact[-1], atol=1e-6)
