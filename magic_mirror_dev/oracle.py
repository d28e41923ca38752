"""MediaPipe itself, run as a test oracle in the side venv ``.side-venv-mediapipe/``.

mediapipe==0.10.14 cannot live in the project venv (it pulls jax and a second, non-headless
OpenCV that overwrites ours), so dev tools and the landmarks bench run it in a subprocess of that
venv and exchange arrays through files. Nothing here imports mediapipe. Create the venv with
``tools/make_mediapipe_fixture.py``.
"""

from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from magic_mirror_addon.paths import ROOT_DIR

SIDE_VENV = ROOT_DIR / ".side-venv-mediapipe"
SIDE_PYTHON = SIDE_VENV / "bin" / "python"

# Runs inside the side venv. argv: frames.npy out.json mode(static|video) max_faces passes
# Landmarks in pixels, z = normalized z * image width (our convention). With passes > 0 each pass
# is a fresh FaceMesh warmed up on the first frame, then timed (only pass 0's landmarks are kept:
# without timing that pass has no warm-up, so video mode starts from a detection as usual).
_RUNNER = r"""
import json, sys, time
import numpy as np
from mediapipe.python.solutions import face_mesh

frames = np.load(sys.argv[1])
static = sys.argv[3] == "static"
max_faces = int(sys.argv[4])
passes = int(sys.argv[5])
out = {"frames": [], "ms_passes": []}
for p in range(max(passes, 1)):
    ms = []
    with face_mesh.FaceMesh(static_image_mode=static, max_num_faces=max_faces, refine_landmarks=False,
                            min_detection_confidence=0.5, min_tracking_confidence=0.5) as fm:
        if passes:
            fm.process(frames[0])  # warm-up (graph start, delegate creation)
        for rgb in frames:
            h, w = rgb.shape[:2]
            t = time.perf_counter()
            result = fm.process(rgb)
            ms.append((time.perf_counter() - t) * 1000.0)
            if p == 0:
                faces = [[[q.x * w, q.y * h, q.z * w] for q in f.landmark] for f in result.multi_face_landmarks or []]
                out["frames"].append(faces)
    out["ms_passes"].append(ms)
import mediapipe
out["mediapipe"] = mediapipe.__version__
json.dump(out, open(sys.argv[2], "w"))
"""


def available() -> bool:
    """Whether the side venv exists and imports mediapipe."""
    if not SIDE_PYTHON.exists():
        return False
    probe = subprocess.run([str(SIDE_PYTHON), "-c", "import mediapipe"], capture_output=True)
    return probe.returncode == 0


def run_face_mesh(
    frames: np.ndarray | list[np.ndarray],
    static: bool = True,
    max_faces: int = 1,
    timing_passes: int = 0,
    timeout: float = 600.0,
) -> dict:
    """Run mediapipe.solutions.face_mesh on RGB uint8 frames (all the same size).

    Returns {"frames": [[(468, 3) list per face] per frame], "ms_passes": [[per-frame ms] per
    pass], "mediapipe": version}. With ``timing_passes`` > 0 each pass is warmed up first; the
    landmarks are those of the first pass."""
    if not SIDE_PYTHON.exists():
        raise FileNotFoundError(f"{SIDE_VENV} is missing: run tools/make_mediapipe_fixture.py once")
    with tempfile.TemporaryDirectory() as tmp:
        frames_path, out_path, runner = Path(tmp, "frames.npy"), Path(tmp, "out.json"), Path(tmp, "runner.py")
        np.save(frames_path, np.ascontiguousarray(np.stack(list(frames)), dtype=np.uint8))
        runner.write_text(_RUNNER)
        cmd = [
            str(SIDE_PYTHON),
            str(runner),
            str(frames_path),
            str(out_path),
            "static" if static else "video",
            str(max_faces),
            str(int(timing_passes)),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0:
            raise RuntimeError(f"mediapipe in {SIDE_VENV} failed:\n{proc.stderr[-2000:]}")
        return json.loads(out_path.read_text())
