"""The Blender extension: manifest, build, install into the real bpy, the sidebar workflow,
``magic_mirror.detect_face`` and a clean disable. Fixtures: tests/conftest.py."""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import build_extension

from magic_mirror_addon.face import samples

WORKFLOW_IDNAMES = ["magic_mirror.enroll", "magic_mirror.track", "magic_mirror.bake_caricature"]


def op_class(bpy, idname: str):
    """The registered operator class behind ``bpy.ops.<idname>`` (None when not registered)."""
    module, _, name = idname.partition(".")
    return getattr(bpy.types, f"{module.upper()}_OT_{name}", None)


@pytest.fixture(scope="module")
def astronaut_png(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("img") / "astronaut.png"
    cv2.imwrite(str(path), cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR))
    return path


# --- manifest and build ----------------------------------------------------------------------


def test_manifest_passes_blenders_validator():
    out = build_extension.run_blender_ext(
        "validate", "--valid-tags", str(build_extension.blender_valid_tags()), str(ROOT)
    )
    assert "success" in out.lower()
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["id"] == "magic_mirror"
    assert manifest["blender_version_min"] == "4.2.0"
    assert "wheels" not in manifest  # filled in only in the build's staged copy


def test_manifest_validator_rejects_a_bad_manifest(tmp_path):
    # The validator really checks: the same manifest with a non-semver version fails.
    (tmp_path / "__init__.py").write_text("")
    text = (ROOT / "blender_manifest.toml").read_text()
    (tmp_path / "blender_manifest.toml").write_text(re.sub(r"(?m)^version = .*$", 'version = "0.1"', text))
    with pytest.raises(build_extension.BuildError, match="version"):
        build_extension.run_blender_ext("validate", str(tmp_path))


def test_bundled_wheels_are_the_tested_versions():
    pins = build_extension.wheel_pins()
    assert set(pins) == {"opencv-contrib-python-headless", "scipy", "xatlas", "PyMaxflow", "Pillow", "threadpoolctl"}
    for name, version in pins.items():
        assert importlib.metadata.version(name) == version, name


def test_a_platform_without_wheels_is_skipped_with_a_warning(tmp_path, capsys):
    # OpenCV 4.11 has no Windows-on-ARM wheel: that platform is left out, loudly, not shipped broken.
    assert build_extension.collect_wheels(["windows-arm64"], cache=tmp_path) == {}
    assert "WARNING: skipping windows-arm64" in capsys.readouterr().err
    assert not list(tmp_path.rglob("*.whl"))


def test_zip_contents(extension_zip):
    with zipfile.ZipFile(extension_zip) as zf:
        names = zf.namelist()
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
        # the translator's training (torch) is development code (magic_mirror_dev/train/): none ships
        torch = [n for n in names if n.endswith(".py") and re.search(rb"(?m)^\s*(import|from)\s+torch\b", zf.read(n))]
    assert not torch, torch
    assert not [n for n in names if n.startswith("magic_mirror_addon/translate/train")]
    assert "__init__.py" in names and "operators/detect_face.py" in names
    assert "magic_mirror_addon/face/landmarker.py" in names
    for model in ("face_detection_short_range.tflite", "face_landmark.tflite"):
        assert f"models/cache/mediapipe/{model}" in names
    wheels = [n for n in names if n.endswith(".whl")]
    assert len(wheels) == len(build_extension.WHEELS)
    for name, version in build_extension.wheel_pins().items():
        assert any(build_extension._wheel_matches(Path(w).name, name, version) for w in wheels), name
    assert all(w.startswith("wheels/") and ("linux" in w or w.endswith("-none-any.whl")) for w in wheels)
    assert sorted(f"./{w}" for w in wheels) == sorted(manifest["wheels"])
    assert manifest["platforms"] == ["linux-x64"]
    assert "magic_mirror_addon/errors.py" in names and "magic_mirror_addon/bench.py" in names
    forbidden = ("magic_mirror_dev/", "tests/", "tools/", ".venv/", "dist/", "build/", "docs/", ".git", "__pycache__", "models/cache/wheels")
    assert not [n for n in names if n.startswith(forbidden) or "/__pycache__/" in n or n.endswith(".pyc")]


# --- installed in Blender --------------------------------------------------------------------


def test_install_enables_the_addon(magic_mirror, installed_extension):
    bpy = magic_mirror
    assert installed_extension == "bl_ext.user_default.magic_mirror"
    assert installed_extension in bpy.context.preferences.addons
    package = importlib.import_module(installed_extension)
    assert Path(package.__file__).parent.name == "magic_mirror"
    assert "extensions" in Path(package.__file__).parts
    assert np.__version__.startswith("1.26.")  # the bundled wheels must not bring another numpy
    # the installed engine finds the model files the zip carries, inside the extension
    engine_paths = importlib.import_module(f"{installed_extension}.magic_mirror_addon.paths")
    model = engine_paths.mediapipe_model("face_landmark.tflite")
    assert model.is_relative_to(Path(package.__file__).parent)


def test_bundled_wheels_import_on_their_own(installed_extension, bpy_module):
    """The installed wheels work with only numpy beside them, as in Blender's own Python."""
    site = Path(bpy_module.utils.user_resource("EXTENSIONS")) / ".local/lib/python3.11/site-packages"
    assert (site / "cv2").is_dir(), f"bundled wheels not installed in {site}"
    numpy_only = Path(os.environ["BLENDER_USER_RESOURCES"]) / "numpy-only"
    numpy_only.mkdir(exist_ok=True)
    if not (numpy_only / "numpy").exists():
        (numpy_only / "numpy").symlink_to(Path(np.__file__).parent)
    code = (
        "import sys; sys.path[:0] = sys.argv[1:]\n"
        "import cv2, scipy.sparse, scipy.optimize, xatlas, maxflow, numpy, PIL.Image\n"
        "assert cv2.__file__.startswith(sys.argv[1]), cv2.__file__\n"
        "assert scipy.__file__.startswith(sys.argv[1]), scipy.__file__\n"
        "assert PIL.__file__.startswith(sys.argv[1]), PIL.__file__\n"
        "print(cv2.__version__, scipy.__version__, numpy.__version__, hasattr(cv2, 'dnn'))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-I", "-S", "-c", code, str(site), str(numpy_only)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    pins = build_extension.wheel_pins()
    assert proc.stdout.split() == [
        ".".join(pins["opencv-contrib-python-headless"].split(".")[:3]),
        pins["scipy"],
        np.__version__,
        "True",
    ]


def test_sidebar_tab_holds_the_workflow(magic_mirror, installed_extension):
    bpy = magic_mirror
    # live classes only: re-enabling the add-on reloads its modules, and the old classes linger in
    # __subclasses__() until they are garbage-collected
    panels = [c for c in bpy.types.Panel.__subclasses__() if getattr(c, "bl_category", None) == "Magic Mirror"
              and getattr(sys.modules.get(c.__module__), c.__name__, None) is c]
    assert {p.bl_idname for p in panels} >= {"MAGIC_MIRROR_PT_workflow", "MAGIC_MIRROR_PT_face_check"}
    for panel in panels:
        assert (panel.bl_space_type, panel.bl_region_type) == ("VIEW_3D", "UI")
        assert getattr(bpy.types, panel.bl_idname) is panel  # registered
    panels_module = importlib.import_module(f"{installed_extension}.operators.panels")
    assert [s.idname for s in panels_module.WORKFLOW] == WORKFLOW_IDNAMES
    # every icon the panels draw exists in this Blender (draw() itself needs a window)
    icons = bpy.types.UILayout.bl_rna.functions["operator"].parameters["icon"].enum_items.keys()
    assert panels_module.ICONS <= set(icons)


@pytest.mark.parametrize("idname", WORKFLOW_IDNAMES)
def test_every_workflow_step_is_a_real_operator_with_a_tooltip(magic_mirror, idname):
    """All steps have landed: none is the greyed-out placeholder any more (a regression would show the
    button disabled with "lands in a later release")."""
    bpy = magic_mirror
    cls = op_class(bpy, idname)
    assert cls is not None and cls.bl_idname == idname
    assert cls.bl_description  # the tooltip's first line
    assert not getattr(cls, "is_placeholder", False)
    assert hasattr(bpy.ops.magic_mirror, idname.partition(".")[2])


def test_a_landed_step_replaces_its_placeholder(magic_mirror, installed_extension):
    panels = importlib.import_module(f"{installed_extension}.operators.panels")
    made = panels.placeholder_operators(exclude={"magic_mirror.enroll", "magic_mirror.detect_face"})
    assert [c.bl_idname for c in made] == ["magic_mirror.track", "magic_mirror.bake_caricature"]
    assert all(c.is_placeholder for c in made)
    assert panels.placeholder_operators(exclude=set(WORKFLOW_IDNAMES)) == []


def test_all_operator_idnames_start_with_magic_mirror(magic_mirror, installed_extension):
    bpy = magic_mirror
    ours = [c for c in bpy.types.Operator.__subclasses__() if c.__module__.startswith(installed_extension)]
    assert len(ours) >= 4
    assert all(c.bl_idname.startswith("magic_mirror.") for c in ours), [c.bl_idname for c in ours]
    assert all(c.bl_label for c in ours)


def test_detect_face_reports_the_astronaut(magic_mirror, astronaut_png, capfd):
    bpy = magic_mirror
    assert bpy.ops.magic_mirror.detect_face(filepath=str(astronaut_png)) == {"FINISHED"}
    assert re.search(
        r"Info: Found 1 face in astronaut\.png \(512 x 512 px\), detection score 0\.\d\d", capfd.readouterr().out
    )
    check = bpy.context.scene.magic_mirror.face_check
    assert check.filepath == str(astronaut_png) and tuple(check.image_size) == (512, 512) and not check.error
    assert len(check.faces) == 1
    face = check.faces[0]
    assert face.score > 0.5 and face.presence > 0.5 and face.landmark_count == 468
    x0, y0, x1, y1 = face.bbox
    assert 150 < x0 < x1 < 300 and 40 < y0 < y1 < 200  # her face, top centre of the photo

    # the overlay: one image empty, upright, showing the photo with the landmarks drawn in green
    overlay = bpy.data.objects["Face Check"]
    assert overlay.type == "EMPTY" and overlay.empty_display_type == "IMAGE"
    assert bpy.context.scene in overlay.users_scene
    image = overlay.data
    assert tuple(image.size) == (512, 512) and image.packed_file is not None
    pixels = np.empty(512 * 512 * 4, np.float32)
    image.pixels.foreach_get(pixels)
    shown = np.round(pixels.reshape(512, 512, 4)[::-1, :, :3] * 255).astype(int)
    photo = skimage.data.astronaut().astype(int)
    changed = np.abs(shown - photo).sum(-1) > 30
    ys, xs = np.nonzero(changed)
    assert changed.sum() > 400  # 468 dots and a box
    assert np.median(xs) == pytest.approx((x0 + x1) / 2, abs=30) and np.median(ys) == pytest.approx(
        (y0 + y1) / 2, abs=30
    )

    # a second check reuses the same object and image
    bpy.ops.magic_mirror.detect_face(filepath=str(astronaut_png))
    assert [o.name for o in bpy.data.objects] == ["Face Check"] and len(bpy.data.images) == 1
    bpy.ops.magic_mirror.detect_face(filepath=str(astronaut_png), show_overlay=False)


def test_detect_face_two_faces_and_none(magic_mirror, tmp_path, capfd):
    bpy = magic_mirror
    two = tmp_path / "two.jpg"
    cv2.imwrite(str(two), cv2.cvtColor(samples.two_faces(samples.astronaut()), cv2.COLOR_RGB2BGR))
    bpy.ops.magic_mirror.detect_face(filepath=str(two))
    assert "Found 2 faces (largest first)" in capfd.readouterr().out
    faces = bpy.context.scene.magic_mirror.face_check.faces
    assert len(faces) == 2
    widths = [f.bbox[2] - f.bbox[0] for f in faces]
    assert widths[0] > widths[1]
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((240, 320, 3), 128, np.uint8))
    assert bpy.ops.magic_mirror.detect_face(filepath=str(blank)) == {"FINISHED"}
    assert "Warning: No face found in blank.png" in capfd.readouterr().out
    assert len(bpy.context.scene.magic_mirror.face_check.faces) == 0


def test_detect_face_on_a_non_image_raises_a_clear_error(magic_mirror, tmp_path):
    bpy = magic_mirror
    notes = tmp_path / "notes.txt"
    notes.write_text("not a photo\n" * 20)
    with pytest.raises(RuntimeError, match=r"notes\.txt.*expected a picture"):
        bpy.ops.magic_mirror.detect_face(filepath=str(notes))
    assert "notes.txt" in bpy.context.scene.magic_mirror.face_check.error
    with pytest.raises(RuntimeError, match="No photo chosen"):
        bpy.ops.magic_mirror.detect_face(filepath="")


def test_disable_and_enable_cleanly(magic_mirror, installed_extension, astronaut_png):
    bpy = magic_mirror
    assert bpy.ops.preferences.addon_disable(module=installed_extension) == {"FINISHED"}
    try:
        assert installed_extension not in bpy.context.preferences.addons
        assert not [n for n in dir(bpy.types) if n.startswith("MAGIC_MIRROR_")]
        assert not hasattr(bpy.types.Scene, "magic_mirror")
        with pytest.raises((AttributeError, RuntimeError, KeyError)):
            bpy.ops.magic_mirror.detect_face(filepath=str(astronaut_png))
    finally:
        assert bpy.ops.preferences.addon_enable(module=installed_extension) == {"FINISHED"}
    assert bpy.ops.magic_mirror.detect_face(filepath=str(astronaut_png)) == {"FINISHED"}
    assert len(bpy.context.scene.magic_mirror.face_check.faces) == 1
