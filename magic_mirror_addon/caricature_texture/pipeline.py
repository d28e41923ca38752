"""The caricature texture of an enrollment: its views stylized, fused by graph cut and Poisson
integration (fuse.py, texture/fill.py), what no view saw filled from the mirror side and the skin tone.

    views/view_KK.png of the enrollment -> person and eye masks (enroll.views.view_masks)
      -> per-view stylization (stylize.py: a built-in, learned or reference style, or the
         user's own stylized images) -> unwrapped into the UV atlas with the enrollment's cameras
      -> fuse.fuse_views -> caricature_texture.png in the enrollment folder
"""

from __future__ import annotations

import os
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np

from ..errors import Cancelled, MagicMirrorError
from ..threads import bounded
from . import stylize as st
from ..texture.fill import TextureGeometry
from .fuse import METHODS, FusedTexture, fuse_views, view_directions
from ..texture.photo import project_views, unwrap_views

TEXTURE_FILE = "caricature_texture.png"
# Views are unwrapped and fused at most at this size, the result resized to the output size: the
# face of a 1024-pixel photo spans ~350 pixels, ~500 texels of a 1024 texture already.
SAMPLE_SIZE = 1024


class CaricatureTextureError(MagicMirrorError):
    """The caricature texture cannot be made; the message says what to do."""


class CaricatureTextureCancelled(CaricatureTextureError, Cancelled):
    """``should_cancel`` returned True; nothing was written."""


@dataclass
class CaricatureTexture:
    texture: np.ndarray  # (S, S, 3) uint8
    fused: FusedTexture
    stylized: list  # the stylized views (RGB uint8, aligned with the enrollment's views)
    style: str  # the style applied (for a reference: the built-in one it chose)
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def read_rgb(path: Path | str) -> np.ndarray:
    """RGB uint8 image from a file (any OpenCV format, 8/16 bit, grey or alpha)."""
    data = np.fromfile(str(path), np.uint8) if Path(path).is_file() else None
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data is not None and data.size else None
    if img is None:
        raise CaricatureTextureError(f"cannot read the image {path}: give a PNG or JPEG file")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def enrollment_views(enrollment) -> list[np.ndarray]:
    """The enrollment's views (views/view_KK.png) as RGB uint8 images."""
    if not enrollment.view_paths:
        raise CaricatureTextureError(f"{enrollment.path} has no views/ folder (it was made by an older version): "
                                     "enroll the person again to make a caricature texture")
    return [read_rgb(p) for p in enrollment.view_paths]


STYLE_FACE_SIZE = 512  # a built-in or learned style runs on the head's crop scaled to this size


def head_box(landmarks: np.ndarray, width: int, height: int, margin: float = 1.3) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1): a square around the face landmarks, ``margin`` times their extent from
    the centre, so that it holds the hair and the ears; clipped to the image."""
    lm = np.asarray(landmarks, np.float64)[:, :2]
    lo, hi = lm.min(0), lm.max(0)
    centre, half = (lo + hi) / 2, margin * float((hi - lo).max())
    x0, y0 = np.floor(np.maximum(centre - half, 0)).astype(int)
    x1, y1 = np.ceil(np.minimum(centre + half, (width, height))).astype(int)
    return int(x0), int(y0), int(x1), int(y1)


def stylize_head(img: np.ndarray, style: str, strength: float, box: tuple[int, int, int, int] | None,
                 **params) -> np.ndarray:
    """The view with its head stylized at STYLE_FACE_SIZE: a style's strokes and lines then have
    the same size relative to the face whatever the photo's resolution and framing (a face a fifth
    of the frame wide otherwise gets ink blots as wide as its eyes). Pixels outside ``box`` never
    reach a head texel and keep the photo."""
    if box is None:
        return st.stylize(img, style, strength, **params)
    x0, y0, x1, y1 = box
    crop = img[y0:y1, x0:x1]
    h, w = crop.shape[:2]
    scale = STYLE_FACE_SIZE / max(h, w)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    up = cv2.resize(crop, size, interpolation=cv2.INTER_CUBIC if scale > 1 else cv2.INTER_AREA)
    styled = st.stylize(up, style, strength, **params)
    out = img.copy()
    out[y0:y1, x0:x1] = cv2.resize(styled, (w, h), interpolation=cv2.INTER_AREA if scale > 1 else cv2.INTER_LINEAR)
    return out


def stylize_views(images: Sequence[np.ndarray], style: str, strength: float = 1.0, *, reference=None,
                  own_images=None, params: dict | None = None, masks=None, landmarks=None,
                  should_cancel: Callable[[], bool] | None = None) -> tuple[list[np.ndarray], str, dict]:
    """(stylized views, style applied, info). ``style``: a name of ``stylize.style_names()``;
    "reference" needs ``reference`` (path or RGB array), "images" needs ``own_images`` (paths or
    arrays, one per view). ``landmarks`` (one (468, 2) array per view, or None) frame each view's
    head for the built-in and learned styles (``stylize_head``)."""
    params = params or {}
    if style == st.OWN or own_images is not None:
        if own_images is None:
            raise CaricatureTextureError("style 'images' needs your stylized images, one per view (--images)")
        names = [str(p) if isinstance(p, (str, Path)) else f"image {k + 1}" for k, p in enumerate(own_images)]
        imgs = [read_rgb(p) if isinstance(p, (str, Path)) else np.asarray(p) for p in own_images]
        out = st.check_own_images(images, imgs, names)
        return [st.blend(v, o, strength) for v, o in zip(images, out)], st.OWN, {}
    if style == st.REFERENCE or reference is not None:
        if reference is None:
            raise CaricatureTextureError("style 'reference' needs a reference image (--reference)")
        ref = read_rgb(reference) if isinstance(reference, (str, Path)) else np.asarray(reference)
        out, info = st.reference_style(images, ref, strength, masks=masks)
        return out, info["style"], info
    out = []
    for k, img in enumerate(images):
        if should_cancel is not None and should_cancel():
            raise CaricatureTextureCancelled("caricature texture cancelled; nothing was written")
        box = None
        if landmarks is not None and k < len(landmarks) and landmarks[k] is not None:
            box = head_box(landmarks[k], img.shape[1], img.shape[0])
        out.append(stylize_head(img, style, strength, box, **params))
    return out, style, {}


def write_png_atomic(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB image as PNG through a hidden temporary sibling renamed into place (never half a file)."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise CaricatureTextureError(f"could not encode {path}")
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        buf.tofile(str(tmp))
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise CaricatureTextureError(f"cannot write {path} ({e}): choose a folder you can write to") from e


@bounded
def build_caricature_texture(enrollment_dir, style: str = "cartoon", strength: float = 1.0, reference=None,
                             images=None, size: int = 2048, *, params: dict | None = None, method: str = "graphcut",
                             poisson: bool = True, person_masks: bool = True, head=None, enrollment=None,
                             on_progress: Callable[[float, str], None] | None = None,
                             should_cancel: Callable[[], bool] | None = None) -> CaricatureTexture:
    """Stylize the enrollment's views and fuse them into one (size, size) texture (nothing written)."""
    from ..enroll import load_enrollment
    from ..enroll.views import view_masks
    from ..head import load_head

    if size not in (256, 512, 1024, 2048, 4096):
        raise CaricatureTextureError(f"texture size {size}: choose 512, 1024, 2048 or 4096")
    if method not in METHODS:
        raise CaricatureTextureError(f"unknown fusion method {method!r}; choose one of {', '.join(METHODS)}")
    names = st.style_names()
    if style not in names:
        raise CaricatureTextureError(f"unknown style {style!r}; choose one of {', '.join(names)}")

    def progress(f, msg):
        if on_progress is not None:
            on_progress(float(f), msg)

    def check():
        if should_cancel is not None and should_cancel():
            raise CaricatureTextureCancelled("caricature texture cancelled; nothing was written")

    timings: dict = {}
    t0 = time.perf_counter()
    enrollment = enrollment or load_enrollment(enrollment_dir)
    head = head or load_head()
    views = enrollment_views(enrollment)
    for k, (v, c) in enumerate(zip(views, enrollment.cameras)):
        if (v.shape[1], v.shape[0]) != (c.width, c.height):
            raise CaricatureTextureError(f"{enrollment.view_paths[k]} is {v.shape[1]}x{v.shape[0]}, its camera "
                                         f"{c.width}x{c.height}: the enrollment folder is damaged, enroll again")
    progress(0.05, "finding the person in each view")
    masks = view_masks(views, getattr(enrollment, "view_landmarks", None), person=person_masks)
    timings["masks_s"] = round(time.perf_counter() - t0, 3)
    check()
    t = time.perf_counter()
    progress(0.15, f"stylizing {len(views)} views ({style})")
    stylized, applied, info = stylize_views(views, style, strength, reference=reference, own_images=images,
                                            params=params, masks=masks, should_cancel=should_cancel,
                                            landmarks=getattr(enrollment, "view_landmarks", None))
    timings["stylize_s"] = round(time.perf_counter() - t, 3)
    check()
    t = time.perf_counter()
    progress(0.4, "projecting the views into the UV atlas")
    sample = min(size, SAMPLE_SIZE)
    proj = project_views(enrollment.neutral, head.triangles, head.uv, head.triangle_uv, enrollment.cameras, sample,
                         view_masks=masks)
    # exposure gains from the photos (a style may change colours on purpose; the photos tell the
    # cameras' exposure apart)
    gains = unwrap_views(proj, views).gains
    uvv = unwrap_views(proj, stylized, gains=gains)
    timings["project_s"] = round(time.perf_counter() - t, 3)
    check()
    t = time.perf_counter()
    progress(0.6, "fusing the views (graph cut, Poisson)")
    geometry = TextureGeometry.from_head(head, enrollment.neutral)
    fused = fuse_views(uvv, view_directions(enrollment.cameras), geometry, method=method, poisson=poisson)
    if size > sample:  # the views hold no finer detail than their sampling: resize the result
        fused = FusedTexture(cv2.resize(fused.texture, (size, size), interpolation=cv2.INTER_LINEAR),
                             cv2.resize(fused.labels, (size, size), interpolation=cv2.INTER_NEAREST),
                             cv2.resize(fused.seen.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST) > 0,
                             fused.timings)
    timings["fuse_s"] = round(time.perf_counter() - t, 3)
    timings.update({f"fuse_{k}": v for k, v in fused.timings.items()})
    timings["total_s"] = round(time.perf_counter() - t0, 3)
    progress(0.95, "done fusing")
    return CaricatureTexture(fused.texture, fused, stylized, applied, info, timings)


def make_caricature_texture(enrollment_dir, style: str = "cartoon", strength: float = 1.0, reference=None,
                            images=None, size: int = 2048, *, output: Path | str | None = None, **kwargs) -> np.ndarray:
    """The caricature texture of an enrollment folder: (size, size, 3) RGB uint8, also written to
    ``caricature_texture.png`` in the folder (or to ``output``), atomically."""
    result = build_caricature_texture(enrollment_dir, style, strength, reference, images, size, **kwargs)
    path = Path(output) if output is not None else Path(enrollment_dir) / TEXTURE_FILE
    write_png_atomic(path, result.texture)
    return result.texture
