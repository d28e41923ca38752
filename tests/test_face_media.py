"""Reading pictures and videos: EXIF orientation, grayscale / RGBA / 16-bit, bad files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from magic_mirror_addon.face import FaceLandmarker, MediaError, iter_video_frames, media_kind, read_image, samples
from magic_mirror_addon.face.metrics import nme

from media_helpers import write_video

EXIF_ORIENTATION = 0x0112
# EXIF orientation -> np.rot90 turns applied to the upright picture to get the stored pixels
# (the viewer undoes them): 3 = 180 degrees, 6 = displayed rotated 90 CW, 8 = displayed 90 CCW.
STORED_TURNS = {3: 2, 6: 1, 8: 3}


@pytest.fixture(scope="module")
def upright() -> np.ndarray:
    """A non-square crop (512 high, 400 wide) so that a wrong rotation changes the shape."""
    return np.ascontiguousarray(samples.astronaut()[:, 50:450])


def write_exif_jpeg(path: Path, upright: np.ndarray, orientation: int) -> Path:
    stored = np.ascontiguousarray(np.rot90(upright, STORED_TURNS[orientation]))
    exif = Image.Exif()
    exif[EXIF_ORIENTATION] = orientation
    Image.fromarray(stored).save(path, quality=95, exif=exif)
    return path



@pytest.mark.parametrize("orientation", [3, 6, 8])
def test_exif_orientation_is_honoured(tmp_path, upright, orientation):
    path = write_exif_jpeg(tmp_path / f"rotated_{orientation}.jpg", upright, orientation)
    with Image.open(path) as im:
        assert im.getexif()[EXIF_ORIENTATION] == orientation
        assert im.size == ((400, 512) if orientation == 3 else (512, 400))  # stored (w, h): sideways for 6, 8
    rgb = read_image(path)
    assert rgb.shape == upright.shape and rgb.dtype == np.uint8
    assert np.abs(rgb.astype(int) - upright).mean() < 4  # JPEG loss only


def test_exif_rotated_landmarks_follow_the_rotated_geometry(tmp_path, upright):
    """Landmarks of the EXIF-rotated JPEG sit on the upright face (where a viewer shows it),
    not on the stored sideways pixels."""
    landmarker = FaceLandmarker()
    (reference,) = landmarker.detect(upright)
    path = write_exif_jpeg(tmp_path / "portrait.jpg", upright, 6)
    faces = landmarker.detect(read_image(path))
    assert len(faces) == 1
    assert nme(faces[0].landmarks, reference.landmarks) < 0.01  # JPEG loss only


def test_grayscale_rgba_and_16_bit_files(tmp_path):
    photo = samples.astronaut()
    gray = cv2.cvtColor(photo, cv2.COLOR_RGB2GRAY)
    cv2.imwrite(str(tmp_path / "gray.png"), gray)
    rgba = np.dstack([photo, np.full(photo.shape[:2], 200, np.uint8)])
    Image.fromarray(rgba, "RGBA").save(tmp_path / "rgba.png")
    deep = photo.astype(np.uint16) * 257  # 8-bit value v -> 16-bit v * 257 (exact round trip)
    cv2.imwrite(str(tmp_path / "deep.png"), cv2.cvtColor(deep, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "deep.tif"), cv2.cvtColor(deep, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "gray16.png"), gray.astype(np.uint16) * 257)

    g = read_image(tmp_path / "gray.png")
    assert g.shape == (512, 512, 3) and g.dtype == np.uint8
    assert (g[..., 0] == gray).all() and (g[..., 1] == gray).all() and (g[..., 2] == gray).all()
    assert (read_image(tmp_path / "rgba.png") == photo).all()  # alpha dropped, as MediaPipe does
    assert (read_image(tmp_path / "deep.png") == photo).all()
    assert (read_image(tmp_path / "deep.tif") == photo).all()
    assert (read_image(tmp_path / "gray16.png")[..., 1] == gray).all()
    landmarker = FaceLandmarker()
    for name in ["gray.png", "rgba.png", "deep.tif"]:
        assert len(landmarker.detect(read_image(tmp_path / name))) == 1, name


def test_corrupt_text_empty_and_missing_files_name_the_file(tmp_path):
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), samples.astronaut())
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(good.read_bytes()[:40] + bytes(range(256)) * 8)  # valid signature, garbage body
    text = tmp_path / "notes.txt"
    text.write_text("shopping list: eggs, milk\n")
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    for path in [corrupt, text, empty, tmp_path / "missing.jpg", tmp_path]:
        with pytest.raises(MediaError) as err:
            read_image(path)
        assert str(path) in str(err.value)
        assert "expected a picture" in str(err.value)
        if path is not corrupt:  # a valid PNG signature is an image by kind; decoding it fails
            with pytest.raises(MediaError, match="expected"):
                media_kind(path)
    with pytest.raises(MediaError, match="notes.txt"):
        list(iter_video_frames(text))



def test_video_is_streamed_in_order(tmp_path):
    frames = [np.full((96, 128, 3), 20 * i, np.uint8) for i in range(12)]
    path = write_video(tmp_path / "grey ramp.mp4", frames)
    assert media_kind(path) == "video"
    stream = iter_video_frames(path)
    assert iter(stream) is stream  # a generator: nothing is decoded before it is asked for
    means = [float(rgb.mean()) for rgb in stream]
    assert len(means) == 12
    assert (np.diff(means) > 10).all()  # in order (mp4v's limited YUV range shifts levels a little)
    assert np.allclose(means, [20 * i for i in range(12)], atol=12)
    with pytest.raises(MediaError, match="iter_video_frames"):
        read_image(path)
    assert media_kind(tmp_path.parent / tmp_path.name / "grey ramp.mp4") == "video"
