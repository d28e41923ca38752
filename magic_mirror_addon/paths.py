"""Where the bundled and downloaded model files live.

``models/`` sits beside this package both in the repository and inside the installed Blender
extension, so the same relative lookup works in both places.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .errors import ModelFileError

PACKAGE_DIR = Path(__file__).resolve().parent
ROOT_DIR = PACKAGE_DIR.parent
MODELS_DIR = ROOT_DIR / "models"
CACHE_DIR = MODELS_DIR / "cache"  # git-ignored: files the setup step downloads from registries

SETUP_HINT = "run `./mm setup` (or `python -m magic_mirror_addon.setup_models`) from the project root"

# The MediaPipe files inside the mediapipe==0.10.14 wheel (Apache-2.0), with their md5.
MEDIAPIPE_VERSION = "0.10.14"
MEDIAPIPE_MODELS = {
    "face_detection_short_range.tflite": (
        "mediapipe/modules/face_detection/face_detection_short_range.tflite",
        "c21001d6003fe98ed674c5f6c13ca652",
    ),
    "face_landmark.tflite": (
        "mediapipe/modules/face_landmark/face_landmark.tflite",
        "a2f063148e9ea5ac92e01c4734181a5e",
    ),
    "iris_landmark.tflite": (  # eye contours and iris of the tracker (face/iris.py)
        "mediapipe/modules/iris_landmark/iris_landmark.tflite",
        "cd0a517bcf834005853eeb2254f95fa3",
    ),
    "selfie_segmentation.tflite": (  # the person mask of the textures (texture/segment.py)
        "mediapipe/modules/selfie_segmentation/selfie_segmentation.tflite",
        "16db9d4b2d1b11a174af22cb5040817a",
    ),
}




def read_arrays(path: Path | str, error: type, what: str, missing_fix: str, damaged_fix: str) -> dict:
    """name -> array of a bundled .npz model file; ``error`` (a MagicMirrorError class) naming the
    file and what to do when it is missing or cannot be read."""
    import numpy as np

    path = Path(path)
    if not path.is_file():
        raise error(f"{what} {path} is missing: {missing_fix}")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as exc:  # zip / npy errors: say which file and what to do
        raise error(f"{what} {path} cannot be read ({exc}): {damaged_fix}") from exc


def md5_of(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def mediapipe_model(name: str) -> Path:
    """Path of a verified MediaPipe model file; raises ModelFileError naming the fix."""
    if name not in MEDIAPIPE_MODELS:
        raise KeyError(name)
    path = CACHE_DIR / "mediapipe" / name
    if not path.is_file():
        raise ModelFileError(f"model file {path} is missing: {SETUP_HINT}")
    digest = md5_of(path)
    expected = MEDIAPIPE_MODELS[name][1]
    if digest != expected:
        raise ModelFileError(
            f"model file {path} is corrupt (md5 {digest}, expected {expected}): delete it and {SETUP_HINT}"
        )
    return path
