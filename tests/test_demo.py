"""``./mm demo`` end to end (landmarks -> enroll -> Blender), as the README promises."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.blender  # the demo builds the head with the Enroll operator in this Python's bpy

ROOT = Path(__file__).resolve().parent.parent


def test_demo_runs_end_to_end(tmp_path):
    out = tmp_path / "demo"
    result = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "demo", "--out", str(out)],
                            cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    faces = json.loads((out / "landmarks.json").read_text())["inputs"][0]["frames"][0]["faces"]
    assert len(faces) == 1 and len(faces[0]["landmarks"]) == 468
    report = json.loads((out / "astronaut" / "report.json").read_text())
    assert report["views_used"] == 1
    assert any("one view" in w for w in report["warnings"])
    assert "'Astronaut Head', 3260 vertices, 47 shape keys" in result.stdout
    blend = out / "astronaut.blend"
    assert blend.is_file() and blend.stat().st_size > 100_000
    preview = cv2.imread(str(out / "astronaut_preview.png"))
    assert preview is not None and preview.shape[:2] == (512, 512)
    # the head fills the middle of the frame, lit and textured (not the flat grey background)
    centre = preview[192:320, 192:320].astype(np.float32)
    assert centre.mean() > preview[:32, :32].mean() + 40 and centre.std() > 10
