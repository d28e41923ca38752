"""The shipped engine imports without Blender or torch, and its errors share one base class.

Each engine module is imported in a fresh interpreter (so nothing an earlier test imported counts)
and must leave ``bpy`` and ``torch`` out of ``sys.modules``: the engine never imports bpy, and torch
only in the training modules (``train*.py``), which are skipped here; everything else, inference
included, loads without them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ENGINE = ROOT / "magic_mirror_addon"


def engine_modules() -> list[str]:
    mods = []
    for path in sorted(ENGINE.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__main__":
            continue  # runs the CLI
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts[-1].startswith("train"):
            continue  # training modules (torch)
        mods.append(".".join(parts))
    return mods


def test_engine_modules_found():
    mods = engine_modules()
    assert "magic_mirror_addon.errors" in mods and "magic_mirror_addon.enroll.pipeline" in mods
    assert not any(m.startswith("magic_mirror_dev") for m in mods)


def test_importing_every_engine_module_leaves_out_bpy_and_torch():
    code = (
        "import importlib, json, sys\n"
        f"mods = {engine_modules()!r}\n"
        "bad = {}\n"
        "for m in mods:\n"
        "    importlib.import_module(m)\n"
        "    hit = [x for x in ('bpy', 'torch', 'magic_mirror_dev') if x in sys.modules]\n"
        "    if hit: bad[m] = hit; break\n"
        "print(json.dumps(bad))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], cwd=str(ROOT), env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {}


def test_every_engine_error_is_a_magic_mirror_error():
    from magic_mirror_addon import errors
    from magic_mirror_addon.enroll import EnrollmentCancelled, EnrollmentError
    from magic_mirror_addon.face import MediaError
    from magic_mirror_addon.head import HeadModelError
    from magic_mirror_addon.paths import ModelFileError

    for cls in (EnrollmentCancelled, EnrollmentError, MediaError, HeadModelError, ModelFileError, errors.Cancelled):
        assert issubclass(cls, errors.MagicMirrorError), cls
    assert issubclass(EnrollmentCancelled, errors.Cancelled)
    # the old bases still hold, so existing `except ValueError` / `except RuntimeError` keep working
    assert issubclass(MediaError, ValueError) and issubclass(ModelFileError, RuntimeError)


def test_bench_stages_come_from_the_development_package():
    from magic_mirror_dev.bench import stages

    assert {"landmarks", "head", "enroll", "enroll_assets"} <= set(stages())


@pytest.mark.parametrize("argv", [["bench", "no_such_stage"]])
def test_bench_unknown_stage_is_a_clear_error(argv):
    out = subprocess.run([sys.executable, "-m", "magic_mirror_addon", *argv], cwd=str(ROOT), capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2
    assert "unknown bench stage" in out.stderr and "enroll" in out.stderr
