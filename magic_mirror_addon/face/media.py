"""Reading the user's pictures and footage as RGB uint8 (H, W, 3) arrays.

Images go through OpenCV (``imdecode`` of the file's bytes, so non-ASCII paths work everywhere),
which honours the EXIF orientation and keeps 16-bit depth until we convert it ourselves; Pillow is
the fallback for formats this OpenCV build cannot decode. Videos are streamed frame by frame with
``cv2.VideoCapture`` (FFmpeg backend), never loaded whole. Anything else raises MediaError naming
the file and saying what is expected.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from ..errors import MediaError

EXPECTED = "expected a picture (JPEG, PNG, TIFF, BMP, WebP, ...) or a video (MP4, MOV, AVI, MKV, WebM, ...)"
MediaKind = Literal["image", "video"]

# IMREAD_ANYDEPTH keeps 16-bit / float data for our own conversion; ANYCOLOR keeps grayscale as is.
# Both leave EXIF orientation on (only IMREAD_UNCHANGED / IMREAD_IGNORE_ORIENTATION turn it off).
_IMREAD_FLAGS = cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR


# Probing a non-video with FFmpeg makes libav print decoder noise that reads like a crash; keep it
# quiet unless the user asks for it (the variable is read when OpenCV first loads FFmpeg).
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


_LOG_LEVEL_ERROR = 2  # cv::utils::logging::LOG_LEVEL_ERROR (the Python binding has no constant)


@contextlib.contextmanager
def _quiet_opencv() -> Iterator[None]:
    """Silence OpenCV's own warnings while we probe files: failures become our MediaError."""
    level = cv2.getLogLevel()
    cv2.setLogLevel(_LOG_LEVEL_ERROR)
    try:
        yield
    finally:
        cv2.setLogLevel(level)




def to_rgb8(image: np.ndarray, *, bgr: bool = False) -> np.ndarray:
    """Any decoded array -> RGB uint8 (H, W, 3).

    Grayscale is replicated, alpha is dropped (as MediaPipe does with SRGBA input), 16-bit is
    rounded to 8 bits, float data is taken as [0, 1]. Already-RGB uint8 input is returned as is
    (no copy), so callers may pass frames straight through."""
    if image.dtype == np.uint16:
        image = cv2.convertScaleAbs(image, alpha=255.0 / 65535.0)
    elif image.dtype.kind == "f":
        image = cv2.convertScaleAbs(np.nan_to_num(image.astype(np.float32)), alpha=255.0)
    elif image.dtype != np.uint8:
        raise TypeError(f"unsupported image dtype {image.dtype}")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        return cv2.cvtColor(image.reshape(image.shape[:2]), cv2.COLOR_GRAY2RGB)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise TypeError(f"unsupported image shape {image.shape}")
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if bgr else cv2.COLOR_RGBA2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB) if bgr else image


def _owned_bgr_to_rgb8(image: np.ndarray) -> np.ndarray:
    """to_rgb8 for arrays we decoded ourselves: 8-bit BGR is swapped in place, so a very large
    picture or a long video never holds two full-size copies."""
    if image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB, dst=image)
    return to_rgb8(image, bgr=True)


def _decode_with_opencv(data: np.ndarray) -> np.ndarray | None:
    with _quiet_opencv():
        image = cv2.imdecode(data, _IMREAD_FLAGS)
    return None if image is None or image.size == 0 else _owned_bgr_to_rgb8(image)


def _decode_with_pillow(path: Path) -> np.ndarray | None:
    """Fallback for formats OpenCV lacks (e.g. GIF); honours EXIF orientation too. Pillow is
    optional: without it (a Python that lacks it) only OpenCV's formats are read."""
    try:
        from PIL import Image, ImageOps, UnidentifiedImageError
    except ImportError:
        return None
    try:
        with Image.open(path) as im:
            im = ImageOps.exif_transpose(im)
            if im.mode in ("I;16", "I;16B", "I;16L"):
                return to_rgb8(np.asarray(im, dtype=np.uint16))
            return np.asarray(im.convert("RGB"))
    except Image.DecompressionBombError as exc:  # OpenCV refused it too: over its pixel limit
        raise MediaError(
            f"{path}: the picture is too large to decode safely ({exc}); downscale it, or raise "
            "OpenCV's limit with the environment variable OPENCV_IO_MAX_IMAGE_PIXELS"
        ) from exc
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        return None


def _read_bytes(path: Path) -> np.ndarray:
    if not path.exists():
        raise MediaError(f"{path}: no such file; {EXPECTED}")
    if not path.is_file():
        raise MediaError(f"{path}: is not a file; {EXPECTED}")
    try:
        return np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise MediaError(f"{path}: cannot be read ({exc.strerror or exc})") from exc


def _try_image(path: Path) -> np.ndarray | None:
    data = _read_bytes(path)
    if data.size == 0:
        raise MediaError(f"{path}: the file is empty; {EXPECTED}")
    image = _decode_with_opencv(data)
    return image if image is not None else _decode_with_pillow(path)


def _open_video(path: Path) -> cv2.VideoCapture | None:
    """An opened capture positioned at frame 0, or None. FFmpeg only: OpenCV's image-sequence
    backend would otherwise 'open' a single still as a one-frame video."""
    with _quiet_opencv():
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        cap.release()
        return None
    return cap


def _is_video(path: Path) -> bool:
    cap = _open_video(path)
    if cap is None:
        return False
    try:
        ok, _ = cap.read()
        return bool(ok)
    finally:
        cap.release()


def media_kind(path: str | Path) -> MediaKind:
    """'image' or 'video' by content (the file's signature), not by extension; MediaError when it
    is neither. Cheap: decodes at most one video frame."""
    path = Path(path)
    if _read_bytes(path).size == 0:
        raise MediaError(_neither_message(path, 0))
    if cv2.haveImageReader(str(path)) or _pillow_can_open(path):
        return "image"
    if _is_video(path):
        return "video"
    raise MediaError(_neither_message(path, 1))


def _pillow_can_open(path: Path) -> bool:
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:
        return False
    try:
        with Image.open(path):
            return True
    except Image.DecompressionBombError:  # a picture, too large: read_image says so
        return True
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        return False


def _neither_message(path: Path, size: int) -> str:
    if size == 0:
        return f"{path}: the file is empty; {EXPECTED}"
    return (
        f"{path}: not a picture or video that can be decoded (corrupt, truncated or another kind of file); {EXPECTED}"
    )


def read_image(path: str | Path) -> np.ndarray:
    """RGB uint8 (H, W, 3) with EXIF orientation applied; grayscale / RGBA / 16-bit converted.

    Raises MediaError naming the file when it is not a readable picture (a video gets a hint to
    use iter_video_frames instead)."""
    path = Path(path)
    image = _try_image(path)
    if image is not None:
        return image
    if _is_video(path):
        raise MediaError(f"{path}: is a video, not a picture; read it with iter_video_frames()")
    raise MediaError(_neither_message(path, 1))


def video_info(path: str | Path) -> tuple[float, int]:
    """(frames per second, frame count as the container reports it; 0 when unknown)."""
    path = Path(path)
    cap = _open_video(path)
    if cap is None:
        raise MediaError(_neither_message(path, 1))
    try:
        return float(cap.get(cv2.CAP_PROP_FPS) or 0.0), max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0), 0)
    finally:
        cap.release()


def iter_video_frames(path: str | Path) -> Iterator[np.ndarray]:
    """Stream a video's frames as RGB uint8 arrays, in order, one at a time.

    The container's rotation metadata is honoured (OpenCV's CAP_PROP_ORIENTATION_AUTO is on by
    default for FFmpeg). Raises MediaError (before yielding anything) when the file is not a
    video."""
    path = Path(path)
    _read_bytes(path)  # clear message for missing / unreadable files
    cap = _open_video(path)
    if cap is None:
        raise MediaError(_neither_message(path, 1))
    try:
        first = True
        while True:
            ok, frame = cap.read()
            if not ok:
                if first:
                    raise MediaError(f"{path}: no video frame could be decoded; {EXPECTED}")
                return
            first = False
            yield _owned_bgr_to_rgb8(frame)
    finally:
        cap.release()
