"""Shared pytest fixtures for the Blender tests (the real bpy module, headless; no mocks).

Fixtures (use them by name; engine tests need none of them and never import bpy):

``bpy_module`` (session)
    The imported ``bpy`` module. Blender's user folder (config, extensions) is a throw-away
    directory: BLENDER_USER_RESOURCES is pointed at it when this file is loaded, before anything
    can import bpy, so tests never read or write ~/.config/blender.
``blender`` (function)
    ``bpy`` reset to an empty scene (``wm.read_homefile(use_empty=True)``; enabled add-ons and
    the installed extension stay enabled). Use it for any test that touches Blender data.
``extension_zip`` (session)
    Path of the linux-x64 extension zip, built once per session with tools/build_extension.py
    into a temporary folder (wheels come from the build/wheels/ cache, downloaded the first time).
``installed_extension`` (session)
    Installs that zip with ``bpy.ops.extensions.package_install_files`` into the "user_default"
    repository and enables it (this also installs the bundled wheels); returns the add-on's
    module name, ``"bl_ext.user_default.magic_mirror"``. Import the installed package with
    ``importlib.import_module(installed_extension)`` (its engine is ``<that>.magic_mirror_addon``).
``magic_mirror`` (function)
    ``installed_extension`` + ``blender``: the extension enabled, an empty scene; returns ``bpy``.
    The usual fixture for operator tests: ``def test_x(magic_mirror): magic_mirror.ops.magic_mirror...``

``landmarker`` (session)
    One ``magic_mirror_addon.face.FaceLandmarker`` (the real MediaPipe models through cv2.dnn) for
    the engine tests; it is stateless between calls (trackers keep their own state).

Operators report headless through stdout ("Info: ...", "Warning: ...") and an ERROR report makes
the ``bpy.ops`` call raise RuntimeError; use ``capfd`` to read the reports.
"""

from __future__ import annotations

import atexit
import importlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXTENSION_MODULE = "bl_ext.user_default.magic_mirror"

# Before any test module is collected (and so before any `import bpy`): an isolated user folder.
_BLENDER_USER = tempfile.mkdtemp(prefix="mm-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _BLENDER_USER
atexit.register(shutil.rmtree, _BLENDER_USER, ignore_errors=True)


@pytest.fixture(scope="session")
def bpy_module():
    """The real bpy module, imported with an isolated, temporary Blender user folder."""
    assert os.environ.get("BLENDER_USER_RESOURCES") == _BLENDER_USER
    import bpy

    return bpy


@pytest.fixture
def blender(bpy_module):
    """bpy with an empty scene (add-ons stay enabled)."""
    bpy_module.ops.wm.read_homefile(use_empty=True)
    return bpy_module


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory) -> Path:
    """The linux-x64 extension zip, built once per session (tools/build_extension.py)."""
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        build_extension = importlib.import_module("build_extension")
    finally:
        sys.path.remove(str(ROOT / "tools"))
    out = tmp_path_factory.mktemp("dist")
    (zip_path,) = build_extension.build(
        ["linux-x64"],
        output_dir=out,
        stage_dir=tmp_path_factory.mktemp("stage") / "magic_mirror",
    )
    return zip_path


@pytest.fixture(scope="session")
def installed_extension(bpy_module, extension_zip) -> str:
    """Install + enable the built zip in Blender; returns "bl_ext.user_default.magic_mirror"."""
    bpy = bpy_module
    result = bpy.ops.extensions.package_install_files(
        filepath=str(extension_zip),
        repo="user_default",
        enable_on_install=True,
    )
    assert result == {"FINISHED"}, result
    assert EXTENSION_MODULE in bpy.context.preferences.addons, "installed but not enabled"
    return EXTENSION_MODULE


@pytest.fixture
def magic_mirror(installed_extension, blender):
    """The extension installed and enabled, in an empty scene; returns bpy."""
    if installed_extension not in blender.context.preferences.addons:
        blender.ops.preferences.addon_enable(module=installed_extension)
    return blender


@pytest.fixture(scope="session")
def landmarker():
    """The face front-end with the real MediaPipe models (shared: loading is cheap but not free)."""
    from magic_mirror_addon.face import FaceLandmarker

    return FaceLandmarker()


BLENDER_FIXTURES = {"bpy_module", "blender", "extension_zip", "installed_extension", "magic_mirror"}


def pytest_collection_modifyitems(config, items):
    """Mark every test that uses Blender (one of the fixtures above) ``blender``: ``./mm test`` runs
    those again on the Blender LTS environment (``-m blender``)."""
    for item in items:
        if BLENDER_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.blender)


_session_status: list[int] = []


def pytest_sessionfinish(session, exitstatus):
    _session_status.append(int(exitstatus))


def pytest_unconfigure(config):
    """End the process with pytest's own status once the report is written, on bpy before 5.0.

    bpy 4.2 crashes (SIGSEGV) while the interpreter tears its modules down after the glTF
    importer/exporter has run in the process (tests/test_blender_bake.py's round trip), after every
    test has passed and the summary has been printed; that exit code would hide the real result.
    """
    bpy = sys.modules.get("bpy")
    if bpy is None or not _session_status or tuple(bpy.app.version) >= (5, 0, 0):
        return
    sys.stdout.flush()
    sys.stderr.flush()
    shutil.rmtree(_BLENDER_USER, ignore_errors=True)
    os._exit(_session_status[-1])
