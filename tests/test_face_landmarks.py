"""Static-mode landmarks: agreement with MediaPipe itself, no face, several faces, large images."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from skimage import data

from magic_mirror_addon.face import Face, samples
from magic_mirror_addon.face.metrics import nme

FIXTURE = Path(__file__).parent / "fixtures" / "face" / "astronaut_mediapipe.json"
SCENES = Path(__file__).parent / "fixtures" / "face" / "scenes_mediapipe.json"  # tools/make_mediapipe_fixture.py



@pytest.fixture(scope="module")
def astronaut() -> np.ndarray:
    return data.astronaut()


@pytest.fixture(scope="module")
def astronaut_face(landmarker, astronaut) -> Face:
    faces = landmarker.detect(astronaut)
    assert len(faces) == 1
    return faces[0]


def test_astronaut_matches_mediapipe_fixture(astronaut, astronaut_face):
    fixture = json.loads(FIXTURE.read_text())
    reference = np.array(fixture["faces"][0], np.float64)
    assert len(fixture["faces"]) == 1
    assert reference.shape == (468, 3)
    face = astronaut_face
    assert face.landmarks.shape == (468, 3) and face.landmarks.dtype == np.float32
    assert nme(face.landmarks, reference) <= 0.0005  # 0.05 %
    # z shares x's pixel scale (normalized z * width): same convention as the fixture
    assert np.abs(face.landmarks[:, 2] - reference[:, 2]).max() < 0.05
    assert 0.5 <= face.score <= 1.0 and face.presence >= 0.5
    x0, y0, x1, y1 = face.bbox
    assert x0 == pytest.approx(face.landmarks[:, 0].min()) and y1 == pytest.approx(face.landmarks[:, 1].max())
    # the astronaut's face is in the upper middle of the 512 x 512 photo
    assert 150 < x0 < x1 < 300 and 50 < y0 < y1 < 200


def test_refine_pass_stays_on_the_face(landmarker, astronaut, astronaut_face):
    refined = landmarker.detect(astronaut, refine=True)
    assert len(refined) == 1
    assert nme(refined[0].landmarks, astronaut_face.landmarks) < 0.02


@pytest.mark.parametrize("name", ["coffee", "rocket", "noise"])
def test_picture_without_face(landmarker, name):
    if name == "noise":
        image = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    else:
        image = getattr(data, name)()
    assert landmarker.detect(image) == []


@pytest.fixture(scope="module")
def scenes_fixture() -> dict:
    return json.loads(SCENES.read_text())


def assert_match_mediapipe(faces: list[Face], reference: list, tolerance: float = 0.0005) -> None:
    """Same faces as MediaPipe (it orders by detector score, we by size), each within NME."""
    assert len(faces) == len(reference)
    for face in faces:
        assert min(nme(face.landmarks, np.array(r)) for r in reference) <= tolerance


def test_two_faces_all_returned_largest_first(landmarker, astronaut, scenes_fixture):
    """The head pasted twice, the second copy at 0.7 x: both found, the large one first, both
    matching MediaPipe; mirrored (the small one on the left), still the large one first."""
    canvas = samples.two_faces(astronaut)
    faces = landmarker.detect(canvas)
    assert len(faces) == 2
    big, little = faces
    assert big.area > 1.5 * little.area
    assert big.center[0] < 300 < little.center[0]
    assert_match_mediapipe(faces, scenes_fixture["static"]["two_faces"]["faces"])

    mirrored = np.ascontiguousarray(canvas[:, ::-1])
    faces = landmarker.detect(mirrored)
    assert len(faces) == 2 and faces[0].area > 1.5 * faces[1].area
    assert faces[0].center[0] > faces[1].center[0]


def test_very_large_image(landmarker, astronaut, astronaut_face, scenes_fixture):
    """A 4096 x 3072 picture: the detector letterboxes it, the landmark crop samples it at full
    resolution; MediaPipe's own result is matched, and the face is where the photo put it."""
    canvas = samples.large_picture(astronaut)
    assert canvas.shape == (3072, 4096, 3)
    faces = landmarker.detect(canvas)
    assert_match_mediapipe(faces, scenes_fixture["static"]["large_picture"]["faces"])
    expected = astronaut_face.landmarks[:, :2] * 5 + np.float32([600 + 2, 2])  # x5 resize shifts by 2 px
    assert nme(faces[0].landmarks, expected) < 0.08  # model variance between two crops of one face


def test_face_rotated_in_plane(landmarker, astronaut, astronaut_face, scenes_fixture):
    """A face lying on its side: the crop is rotated by the eye keypoints."""
    rotated = np.ascontiguousarray(np.rot90(astronaut, 1))  # counter-clockwise: (x, y) -> (y, 511 - x)
    faces = landmarker.detect(rotated)
    assert_match_mediapipe(faces, scenes_fixture["static"]["rotated_90"]["faces"])
    lm = astronaut_face.landmarks
    assert nme(faces[0].landmarks, np.c_[lm[:, 1], 511 - lm[:, 0]]) < 0.08


def test_input_array_conversions(landmarker, astronaut, astronaut_face):
    """detect() takes grayscale, RGBA and 16-bit arrays as well as RGB uint8."""
    rgba = np.dstack([astronaut, np.full(astronaut.shape[:2], 255, np.uint8)])
    (face,) = landmarker.detect(rgba)
    assert nme(face.landmarks, astronaut_face.landmarks) < 1e-6
    (face,) = landmarker.detect(astronaut.astype(np.uint16) * 257)
    assert nme(face.landmarks, astronaut_face.landmarks) < 1e-6
    gray = cv2.cvtColor(astronaut, cv2.COLOR_RGB2GRAY)
    faces = landmarker.detect(gray)
    assert len(faces) == 1 and nme(faces[0].landmarks, astronaut_face.landmarks) < 0.02
