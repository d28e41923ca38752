"""Bad input and broken installs reach the command-line user as one clear line (``error: ...``,
exit code 1), never a traceback: a missing model file, a corrupt one, an unwritable output folder.

The model-file cases run the real CLI from a copy of the engine whose ``models/cache`` lacks (or
holds a damaged) MediaPipe model, as on a machine where ``./mm setup`` never ran or a download broke.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def astronaut_png(tmp_path_factory) -> Path:
    from magic_mirror_addon.face import samples
    from magic_mirror_addon.face.draw import write_png

    path = tmp_path_factory.mktemp("photos") / "astronaut.png"
    write_png(path, samples.astronaut())
    return path


def _engine_copy(tmp: Path, model: str | None) -> Path:
    """A copy of the engine + head model; ``model``: None = no MediaPipe files, "corrupt" = damaged ones."""
    dst = tmp / "engine copy"
    shutil.copytree(ROOT / "magic_mirror_addon", dst / "magic_mirror_addon",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "models" / "head", dst / "models" / "head")
    if model == "corrupt":
        (dst / "models" / "cache" / "mediapipe").mkdir(parents=True)
        for src in (ROOT / "models" / "cache" / "mediapipe").glob("*.tflite"):
            data = bytearray(src.read_bytes())
            data[1000:1016] = b"\0" * 16
            (dst / "models" / "cache" / "mediapipe" / src.name).write_bytes(bytes(data))
    return dst


def _cli(cwd: Path, *args) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(cwd))
    return subprocess.run([sys.executable, "-m", "magic_mirror_addon", *map(str, args)], cwd=str(cwd), env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("model", [None, "corrupt"])
@pytest.mark.parametrize("command", ["enroll", "landmarks"])
def test_missing_or_corrupt_model_file_is_one_clear_error(tmp_path, astronaut_png, model, command):
    engine = _engine_copy(tmp_path, model)
    out = tmp_path / "out"
    args = [astronaut_png, "-o", out] if command == "enroll" else [astronaut_png, "--json", out / "lm.json"]
    proc = _cli(engine, command, *args)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    want = "is missing" if model is None else "is corrupt"
    (line,) = [l for l in proc.stderr.splitlines() if l.startswith("error:")]
    assert want in line and "./mm setup" in line and "face_" in line
    assert not out.exists() or not any(out.iterdir())


def test_unwritable_output_folder_fails_before_any_work(tmp_path, astronaut_png):
    blocker = tmp_path / "a file"
    blocker.write_text("not a folder")
    proc = _cli(ROOT, "enroll", astronaut_png, "-o", blocker / "anna")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "cannot write the enrollment" in proc.stderr and "choose another output folder" in proc.stderr
    assert "detecting" not in proc.stderr  # refused before detecting anything
    assert blocker.read_text() == "not a folder"


def test_unwritable_output_folder_in_the_engine(tmp_path):
    from magic_mirror_addon.enroll import EnrollmentError, run_enrollment
    from magic_mirror_addon.errors import MagicMirrorError

    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(EnrollmentError, match="cannot write") as info:
        run_enrollment([tmp_path / "missing.jpg"], blocker / "sub" / "anna")
    assert isinstance(info.value, MagicMirrorError)


def test_unreadable_photo_is_one_clear_error(tmp_path):
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8\xff" + np.random.default_rng(0).bytes(300))
    proc = _cli(ROOT, "enroll", bad, "-o", tmp_path / "out")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "error: no usable face in any input" in proc.stderr and "broken.jpg" in proc.stderr
    assert not (tmp_path / "out").exists()
