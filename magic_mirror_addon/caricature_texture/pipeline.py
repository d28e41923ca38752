"""The caricature texture of an enrollment: its views stylized, fused by graph cut and Poisson
integration (fuse.py, texture/fill.py), what no view saw filled from the mirror side and the skin tone.

    views/view_KK.png of the enrollment -> person and eye masks (enroll.views.view_masks)
      -> per-view stylization (stylize.py: a built-in, learned or reference style, or the
         user's own stylized images) -> unwrapped into the UV atlas with the enrollment's cameras
      -> fuse.fuse_views -> caricature_<style>.png in the enrollment folder (one file per run)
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
from ..texture.photo import erode_samples, project_views, unwrap_views

TEXTURE_FILE = "caricature_texture.png"  # the name older versions wrote (still read)
TEXTURE_GLOB = "caricature_*.png"


def style_texture_path(enrollment_dir, style: str) -> Path:
    """Where a new texture of ``style`` goes: ``caricature_<style>.png`` in the enrollment folder,
    or ``caricature_<style>_2.png``... when that exists: one file per style run, none overwritten."""
    folder = Path(enrollment_dir)
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in style) or "style"
    path, k = folder / f"caricature_{safe}.png", 2
    while path.exists():
        path, k = folder / f"caricature_{safe}_{k}.png", k + 1
    return path


def latest_texture(enrollment_dir) -> Path | None:
    """The enrollment's newest caricature texture file (any style, or the older fixed name)."""
    files = [p for p in Path(enrollment_dir).glob(TEXTURE_GLOB) if p.is_file() and not p.name.startswith(".")]
    return max(files, key=lambda p: (p.stat().st_mtime_ns, p.name)) if files else None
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


STYLE_EYE_GROW = 0.05  # x the eye-corner distance: the caricature texture's eye masks reach past the lashes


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
                 landmarks: np.ndarray | None = None, clean: bool = True, **params) -> np.ndarray:
    """The view with its head stylized at STYLE_FACE_SIZE: a style's strokes and lines then have
    the same size relative to the face whatever the photo's resolution and framing (a face a fifth
    of the frame wide otherwise gets ink blots as wide as its eyes). Pixels outside ``box`` never
    reach a head texel and keep the photo. ``clean``: the fleck clean-up (``_clean``) after the style."""
    tidy = (lambda x: _clean(x, style)) if clean else (lambda x: x)
    if box is None:
        return tidy(st.stylize(img, style, strength, landmarks=landmarks, **params))
    x0, y0, x1, y1 = box
    crop = img[y0:y1, x0:x1]
    h, w = crop.shape[:2]
    scale = STYLE_FACE_SIZE / max(h, w)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    up = cv2.resize(crop, size, interpolation=cv2.INTER_CUBIC if scale > 1 else cv2.INTER_AREA)
    lm = None if landmarks is None else (np.asarray(landmarks, np.float64)[:, :2] - (x0, y0)) * (size[0] / w, size[1] / h)
    styled = tidy(st.stylize(up, style, strength, landmarks=lm, **params))
    out = img.copy()
    out[y0:y1, x0:x1] = cv2.resize(styled, (w, h), interpolation=cv2.INTER_AREA if scale > 1 else cv2.INTER_LINEAR)
    return out


def _clean(styled: np.ndarray, style: str) -> np.ndarray:
    """Every style but the photo loses its small dark flecks (``stylize.despeckle``): a drawn or
    painted face has no dots a few pixels wide (an illustrator leaves out pores, stubble and
    sensor noise: the flat-shading step of toon and comic art), and a filter's response to them
    reads as dirt on the skin, not as drawing. The ink lines, the eyes and shadow shapes are far
    larger and stay. ``bench texture`` counts speckles with and without this step."""
    return styled if style == "photo" else st.despeckle(styled)


def stylize_views(images: Sequence[np.ndarray], style: str, strength: float = 1.0, *, reference=None,
                  own_images=None, params: dict | None = None, masks=None, landmarks=None,
                  should_cancel: Callable[[], bool] | None = None, clean: bool = True) -> tuple[list[np.ndarray], str, dict]:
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
        box, lm = None, None
        if landmarks is not None and k < len(landmarks) and landmarks[k] is not None:
            lm = np.asarray(landmarks[k])
            box = head_box(lm, img.shape[1], img.shape[0])
        out.append(stylize_head(img, style, strength, box, lm, clean=clean, **params))
    return out, style, {}


# ------------------------------------------------------------------------- feature ink lines ----

INK_RGB = (34, 24, 22)
# strokes along landmark contours (MediaPipe indices, in drawing order): (ids, width, opacity);
# width in units of the eye-corner distance in the texture
FEATURE_STROKES = (
    ((70, 63, 105, 66, 107), 0.030, 0.85), ((300, 293, 334, 296, 336), 0.030, 0.85),    # brows (upper edges)
    ((46, 53, 52, 65, 55), 0.018, 0.6), ((276, 283, 282, 295, 285), 0.018, 0.6),       # brows (lower edges)
    ((78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308), 0.020, 0.9),                   # mouth line
    ((61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291), 0.011, 0.45),                 # lower lip
    ((61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291), 0.010, 0.4),                    # upper lip
    ((129, 64, 98, 97, 2), 0.016, 0.75), ((358, 294, 327, 326, 2), 0.016, 0.75),       # nostril wings
    ((58, 172, 136, 150, 149, 176, 148, 152, 377, 400, 378, 379, 365, 397, 288), 0.016, 0.6),   # jaw
)
LID_STROKES = ((0.026, 0.9), (0.012, 0.55))  # upper, lower lid margins (from the mesh's eye holes)


def _vertex_uv(head) -> np.ndarray:
    """(V, 2) one UV per vertex (the first face corner using it)."""
    uv = np.zeros((head.n_vertices, 2))
    tri, tuv = head.triangles.ravel(), head.triangle_uv.ravel()
    first = np.unique(tri, return_index=True)[1]
    uv[tri[first]] = head.uv[tuv[first]]
    return uv


def _stroke(alpha: np.ndarray, pts: np.ndarray, width: float, opacity: float) -> None:
    """A tapered brush stroke along ``pts`` (texel coordinates) into ``alpha`` (max-composited):
    discs along the polyline resampled every quarter width, full width in the middle, thinning to
    30 % at both ends."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] <= 0:
        return
    n = max(2, int(s[-1] / max(width / 4, 0.5)) + 1)
    t = np.linspace(0, s[-1], n)
    p = np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], 1)
    taper = 0.3 + 0.7 * np.clip(np.sin(np.pi * t / s[-1]), 0.0, 1.0) ** 0.6
    layer = np.zeros_like(alpha)
    for (x, y), k in zip(p, taper):
        cv2.circle(layer, (int(round(x * 16)), int(round(y * 16))), max(1, int(round(8 * width * k))), 1.0, -1,
                   cv2.LINE_AA, shift=4)
    np.maximum(alpha, opacity * layer, out=alpha)


def feature_lines(texture: np.ndarray, head, smooth: bool = True) -> np.ndarray:
    """Ink lines drawn on the fused texture along the features, in the UV atlas, so every view
    agrees on them: the lid margins from the mesh's eye holes (enroll.eyes.rim_arcs), the brows,
    mouth, lips, nostril wings and jaw from the landmarks embedded on the mesh (the template's
    landmark barycentrics). Widths scale with the eye-corner distance in the texture."""
    from ..enroll.eyes import rim_arcs

    size = texture.shape[0]
    tri_uv = head.triangle_uv[head.landmark_triangles]
    lm_uv = np.einsum("lk,lkc->lc", head.landmark_barycentrics, head.uv[tri_uv])
    px = lambda uv: np.stack([uv[:, 0] * size - 0.5, (1 - uv[:, 1]) * size - 0.5], 1)
    lm = px(lm_uv)
    unit = float(np.linalg.norm(lm[33] - lm[263]))
    alpha = np.zeros(texture.shape[:2], np.float32)
    for ids, width, opacity in FEATURE_STROKES:
        _stroke(alpha, lm[list(ids)], width * unit, opacity)
    vuv = px(_vertex_uv(head))
    for arcs in rim_arcs(head):
        for arc, (width, opacity) in zip((arcs.upper, arcs.lower), LID_STROKES):
            _stroke(alpha, vuv[arc], width * unit, opacity)
    a = alpha[..., None]
    out = texture.astype(np.float32) * (1 - a) + np.asarray(INK_RGB, np.float32) * a
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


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
                             should_cancel: Callable[[], bool] | None = None, clean: bool = True) -> CaricatureTexture:
    """Stylize the enrollment's views and fuse them into one (size, size) texture (nothing written).
    ``clean`` False leaves out the fleck clean-up (``_clean`` on the views, ``stylize.despeckle`` on
    the fused texture): ``bench texture`` measures the styles both ways."""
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
    # grown past the lashes: a lash pixel on the lid's texels is a dark fleck in every style
    masks = view_masks(views, getattr(enrollment, "view_landmarks", None), person=person_masks, eye_grow=STYLE_EYE_GROW)
    timings["masks_s"] = round(time.perf_counter() - t0, 3)
    check()
    t = time.perf_counter()
    progress(0.15, f"stylizing {len(views)} views ({style})")
    stylized, applied, info = stylize_views(views, style, strength, reference=reference, own_images=images,
                                            params=params, masks=masks, should_cancel=should_cancel,
                                            landmarks=getattr(enrollment, "view_landmarks", None), clean=clean)
    timings["stylize_s"] = round(time.perf_counter() - t, 3)
    check()
    t = time.perf_counter()
    progress(0.4, "projecting the views into the UV atlas")
    sample = min(size, SAMPLE_SIZE)
    proj = project_views(enrollment.neutral, head.triangles, head.uv, head.triangle_uv, enrollment.cameras, sample,
                         view_masks=masks)
    proj = erode_samples(proj, max(1, sample // 512))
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
    if clean and applied != "photo":   # the flecks the fusion's resampling makes of a style's fine strokes go too
        fused = FusedTexture(st.despeckle(fused.texture), fused.labels, fused.seen, fused.timings)
    style_def = st.available_styles().get(applied)
    if style_def is not None and style_def.face_aware:   # lines at the output size: crisp at any size
        fused = FusedTexture(feature_lines(fused.texture, head), fused.labels, fused.seen, fused.timings)
    timings["fuse_s"] = round(time.perf_counter() - t, 3)
    timings.update({f"fuse_{k}": v for k, v in fused.timings.items()})
    timings["total_s"] = round(time.perf_counter() - t0, 3)
    progress(0.95, "done fusing")
    return CaricatureTexture(fused.texture, fused, stylized, applied, info, timings)


def make_caricature_texture(enrollment_dir, style: str = "cartoon", strength: float = 1.0, reference=None,
                            images=None, size: int = 2048, *, output: Path | str | None = None, **kwargs) -> np.ndarray:
    """The caricature texture of an enrollment folder: (size, size, 3) RGB uint8, also written to
    a new ``caricature_<style>.png`` in the folder (``style_texture_path``; or to ``output``),
    atomically."""
    result = build_caricature_texture(enrollment_dir, style, strength, reference, images, size, **kwargs)
    path = Path(output) if output is not None else style_texture_path(enrollment_dir, style)
    write_png_atomic(path, result.texture)
    return result.texture
