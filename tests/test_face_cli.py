"""``python -m magic_mirror_addon landmarks``: the JSON schema, overlays, bad inputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from magic_mirror_addon.cli import main
from magic_mirror_addon.face import samples

ROOT = Path(__file__).resolve().parents[1]


def write_inputs(folder: Path) -> tuple[Path, Path]:
    photo = samples.astronaut()
    image = folder / "astronaut.jpg"
    cv2.imwrite(str(image), cv2.cvtColor(photo, cv2.COLOR_RGB2BGR))
    video = folder / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (640, 480))
    frames = [samples.clip_frame(photo, i / 59) for i in range(6)]
    frames[3] = np.zeros_like(frames[3])  # a frame without a face
    for rgb in frames:
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    return image, video


def check_face(face: dict) -> None:
    assert set(face) == {"bbox", "score", "presence", "landmarks"}
    assert len(face["bbox"]) == 4 and face["bbox"][0] < face["bbox"][2] and face["bbox"][1] < face["bbox"][3]
    assert 0.5 <= face["score"] <= 1 and 0.5 <= face["presence"] <= 1
    landmarks = np.array(face["landmarks"])
    assert landmarks.shape == (468, 3)
    assert np.allclose(face["bbox"], [*landmarks[:, :2].min(0), *landmarks[:, :2].max(0)], atol=2e-3)


def test_landmarks_on_image_and_video(tmp_path):
    image, video = write_inputs(tmp_path)
    out, overlay = tmp_path / "out" / "landmarks.json", tmp_path / "overlay"
    assert main(["landmarks", str(image), str(video), "--json", str(out), "--overlay", str(overlay)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc) == {"inputs"}
    pic, clip = doc["inputs"]
    assert set(pic) == {"path", "frames"} and pic["path"] == str(image)
    assert [f["index"] for f in pic["frames"]] == [0] and len(pic["frames"][0]["faces"]) == 1
    check_face(pic["frames"][0]["faces"][0])
    assert clip["path"] == str(video)
    assert [f["index"] for f in clip["frames"]] == list(range(6))
    assert [len(f["faces"]) for f in clip["frames"]] == [1, 1, 1, 0, 1, 1]
    for frame in clip["frames"]:
        for face in frame["faces"]:
            check_face(face)
    assert (overlay / "astronaut_landmarks.png").is_file()
    assert sorted(p.name for p in (overlay / "clip_landmarks").iterdir()) == [f"frame_{i:06d}.png" for i in range(6)]
    drawn = cv2.imread(str(overlay / "astronaut_landmarks.png"))
    assert drawn.shape == (512, 512, 3) and not (drawn == cv2.imread(str(image))).all()


def test_bad_inputs_are_named_and_the_rest_still_processed(tmp_path):
    image, _ = write_inputs(tmp_path)
    text = tmp_path / "readme.txt"
    text.write_text("not a picture")
    corrupt = tmp_path / "broken.jpg"
    corrupt.write_bytes(b"\xff\xd8\xff\xe0" + bytes(500))
    out = tmp_path / "landmarks.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "magic_mirror_addon",
            "landmarks",
            str(text),
            str(corrupt),
            str(image),
            "--json",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    assert str(text) in proc.stderr and str(corrupt) in proc.stderr and "expected a picture" in proc.stderr
    assert "Traceback" not in proc.stderr
    inputs = json.loads(out.read_text())["inputs"]
    assert [i["path"] for i in inputs] == [str(text), str(corrupt), str(image)]
    assert inputs[0]["frames"] == [] and str(text) in inputs[0]["error"]
    assert inputs[1]["frames"] == [] and "error" in inputs[1]
    assert len(inputs[2]["frames"][0]["faces"]) == 1 and "error" not in inputs[2]
