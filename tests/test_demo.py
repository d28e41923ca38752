"""``./mm demo`` end to end, as the README promises: landmarks -> enroll -> footage rendered from the
enrolled astronaut -> track -> texture -> bake -> the side-by-side preview (a short take here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
FRAMES = 24
pytestmark = pytest.mark.blender  # runs bpy in subprocesses


def test_demo_runs_end_to_end(tmp_path):
    out = tmp_path / "demo"
    result = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "demo", "--out", str(out),
                             "--frames", str(FRAMES)], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    faces = json.loads((out / "landmarks.json").read_text())["inputs"][0]["frames"][0]["faces"]
    assert len(faces) == 1 and len(faces[0]["landmarks"]) == 468
    report = json.loads((out / "astronaut" / "report.json").read_text())
    assert report["views_used"] == 1
    for step in ("landmarks", "enroll", "footage", "track", "texture", "bake", "eyes"):
        assert f"[demo] {step}:" in result.stdout, step
    # the eyes of every preview face (the detector on each panel): iris and pupil show, as in a photo
    eyes = json.loads((out / "report.json").read_text())["eye_dark_share"]
    for panel in ("input", "head", "caricature"):
        assert eyes[panel]["faces"] >= FRAMES - 1 - eyes["blink_frames_left_out"], (panel, eyes)
        assert eyes[panel]["min"] >= 0.25, (panel, eyes)
    # the footage and the take tracked from it: every frame has the face
    assert len(list((out / "footage").glob("frame_*.png"))) == FRAMES
    take = np.load(out / "take.npz")
    assert take["valid"].all() and len(take["weights"]) >= FRAMES - 1
    # the baked scene and its corrective cache beside it
    blend = out / "demo.blend"
    assert blend.is_file() and blend.stat().st_size > 1_000_000
    assert list((out / "demo_magic_mirror").glob("*.pc2"))
    # the preview: input | tracked head | caricature, every frame, and the MP4 Blender made of them
    frames = sorted((out / "preview").glob("preview_*.png"))
    assert len(frames) >= FRAMES - 1
    still = cv2.imread(str(frames[len(frames) // 2]))
    h, w = still.shape[:2]
    assert w == 3 * h
    for k in range(3):  # each panel: a flat backdrop in the corner, a lit, textured head in the middle
        panel = still[:, k * h:(k + 1) * h].astype(np.float32)
        corner = panel[:h // 10, :h // 10].reshape(-1, 3)
        centre = panel[h // 3:2 * h // 3, h // 3:2 * h // 3].reshape(-1, 3)
        assert corner.std(0).max() < 4, k
        assert np.abs(centre - corner.mean(0)).mean() > 20 and centre.std(0).max() > 15, k
    movie = cv2.VideoCapture(str(out / "preview" / "preview.mp4"))
    n = int(movie.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, first = movie.read()
    movie.release()
    assert ok and first.shape[:2] == (h, w) and n == len(frames)
