"""Per-view 2D stylizers (the paper's "2D Caricature Generation" step, pluggable).

The paper styles every view with CariStyGAN, which changes the appearance but not the geometry;
the fusion only needs that property: a stylized view must stay pixel-aligned with its photo, so
that the cameras fitted to the photos still map it onto the mesh. Every stylizer here is a
filter that moves no pixel:

- built-in styles made with OpenCV (contrib): ``cartoon`` (edge-preserving smoothing, colour
  quantization, ink lines), ``oil`` (xphoto.oilPainting), ``pencil`` (graphite tone relative to
  the face's median, hatching, lines), ``watercolour`` (stylization: edge-preserving flattening
  plus a paper grain); ``photo`` leaves the view as it is;
- ``reference_style``: the look of one picture the user gives: the built-in style whose image
  statistics are closest to it, then Lab colour statistics transfer (Reinhard et al. 2001);
- ``check_own_images``: views the user stylized with any 2D tool, checked for size and alignment;
- learned styles (``learned.py``): feed-forward painting networks run through cv2.dnn.

``strength`` in [0, 1] blends the stylized view with the photo (0: the photo).
Sizes of the filters scale with the image (parameters are given for a 512-pixel image).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import cv2
import numpy as np

from ..errors import MagicMirrorError
from .regions import face_regions, flat_hair


class StyleError(MagicMirrorError):
    """A style cannot be applied (unknown name, bad parameter, own images that do not fit)."""


def _scale(img: np.ndarray) -> float:
    return max(img.shape[:2]) / 512.0


def _odd(x: float) -> int:
    k = max(1, int(round(x)))
    return k if k % 2 else k + 1


SKIN_SHADOW = 0.3  # Cartoon: the skin's lightness steps go no darker than this quantile's
SKIN_LIGHT = 0.8   # ... and no lighter than this one's
SKIN_UNDER_EYE = 0.5  # ... and under the eyes no darker than this one's


def cartoon(img: np.ndarray, smoothing: float = 1.0, levels: int = 6, line_width: float = 1.5,
            line_strength: float = 1.0, landmarks: np.ndarray | None = None) -> np.ndarray:
    """Flat colours and ink lines: repeated bilateral filtering, the lightness quantized into
    ``levels`` steps (the chroma kept smooth, so skin does not posterize into coloured patches),
    the step map cleaned of blobs under ~0.1 % of the image, and ink where a difference of
    Gaussians of the smoothed lightness finds dark ridges in long connected strokes (``line_width``
    pixels at 512; ``line_strength`` 0 turns them off). No adaptive threshold: that drew every
    pore as a fleck. With the view's ``landmarks`` (``face_regions``) the ink stays on thin
    bands along the features' contours (``FaceRegions.lines``; the ridges beside the nose and the
    nose-to-mouth folds are shading, and inked they read as scars), thinned on the mouth and the
    nostrils; the skin's steps (round the features too) stay between its SKIN_SHADOW and
    SKIN_LIGHT quantiles (deeper steps drew the shadow beside the nose as dark streaks and Obama's
    under-eye skin as one dark patch, lighter ones pale blotches), under the eyes no darker than
    its SKIN_UNDER_EYE (median) step (its ordinary shading read as dark circles), and the hair is one flat tone
    (``flat_hair``: quantized, it striped the scalp)."""
    s = _scale(img)
    small = cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA) if s > 1.5 else img
    f = small.copy()
    for _ in range(max(1, int(round(3 * smoothing)))):
        f = cv2.bilateralFilter(f, d=_odd(5 * _scale(small)), sigmaColor=40 * smoothing, sigmaSpace=6 * _scale(small))
    if f.shape != img.shape:
        f = cv2.resize(f, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR)
    lab = cv2.cvtColor(f, cv2.COLOR_RGB2LAB).astype(np.float32)
    levels = int(np.clip(levels, 2, 64))
    L = cv2.GaussianBlur(lab[..., 0], (0, 0), 3.0 * s)
    # the steps span the picture's own range with its brightest tenth capped: a specular highlight
    # is not a tone of its own (it made pale blotches on the cheeks and forehead)
    lo, hi = (float(v) for v in np.percentile(L, [2, 90]))
    step = max(hi - lo, 1.0) / levels
    q = np.clip(np.floor((L - lo) / step), 0, levels - 1).astype(np.uint8)
    regions = face_regions(img.shape, landmarks) if landmarks is not None else None
    if regions is not None and (regions.skin & ~regions.features).sum() > 16:
        # the skin's darkest steps are shadow beside the nose and under the eyes: drawn as tones of
        # their own they read as dark streaks; the skin's shadow is its SKIN_SHADOW-quantile step
        skin = regions.skin & ~regions.features
        base = np.uint8(np.clip(np.floor((np.quantile(L[skin], SKIN_SHADOW) - lo) / step), 0, levels - 1))
        # the floor holds on the skin round the features too (the lids' and the mouth's
        # surroundings): there the dark steps drew the under-eye skin as one dark patch
        q = np.where(regions.skin, np.maximum(q, base), q).astype(np.uint8)
        # under the eyes the floor is the skin's median step: its ordinary shading, one step
        # below the median there, read as dark circles on faces without them
        under = _under_eyes(regions)
        if under.any():
            mid = np.uint8(np.clip(np.floor((np.quantile(L[skin], SKIN_UNDER_EYE) - lo) / step), 0, levels - 1))
            q = np.where(under, np.maximum(q, mid), q).astype(np.uint8)
        # and its lightest steps are highlights: pale blotches on the forehead, nose and cheeks
        top = np.uint8(np.clip(np.floor((np.quantile(L[skin], SKIN_LIGHT) - lo) / step), base, levels - 1))
        q = np.where(regions.skin, np.minimum(q, top), q).astype(np.uint8)
    q = _merge_small_tones(cv2.medianBlur(q, _odd(5 * s)), levels, int(400 * s * s))
    lab[..., 0] = lo + q.astype(np.float32) * step + step / 2
    for c in (1, 2):
        lab[..., c] = cv2.GaussianBlur(lab[..., c], (0, 0), 3 * s)
    if regions is not None:
        lab = flat_hair(lab, cv2.cvtColor(f, cv2.COLOR_RGB2LAB).astype(np.float32), regions)
    out = cv2.cvtColor(np.clip(lab, 0, 255).astype(np.uint8), cv2.COLOR_LAB2RGB).astype(np.float32)
    out = cv2.GaussianBlur(out, (0, 0), 0.6 * s)
    if line_strength > 0:
        g = cv2.cvtColor(f, cv2.COLOR_RGB2GRAY).astype(np.float32)
        dog = cv2.GaussianBlur(g, (0, 0), 1.0 * s * line_width) - cv2.GaussianBlur(g, (0, 0), 2.5 * s * line_width)
        ridge = (dog < -4.0).astype(np.uint8)
        n, lab_c, stats, _ = cv2.connectedComponentsWithStats(ridge, connectivity=8)
        long_ = np.zeros(n, bool)
        extent = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT])
        long_[1:] = extent[1:] >= 14 * s   # strokes, not dots
        ink = long_[lab_c]
        if regions is not None:
            # on the mouth the ridges are the teeth's gaps and the lips' shadow, wider than a line:
            # thinned there and on the nostrils by an erosion of 0.015 eye distances (they drew the
            # mouth and the nostrils as black blobs)
            k = 2 * max(1, int(round(0.015 * regions.eye_d))) + 1
            thin = cv2.erode(ink.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))) > 0
            mouth = cv2.dilate((regions.mouth | regions.lips).astype(np.uint8), np.ones((k, k), np.uint8)) > 0
            mouth |= _nostrils(img.shape, landmarks, regions.eye_d)   # the nostrils' dark holes too
            ink = np.where(mouth, thin, ink) & regions.lines
        ink = cv2.GaussianBlur(ink.astype(np.float32), (0, 0), 0.7 * s)
        ink = np.clip(ink * 1.6, 0, 1) * float(np.clip(line_strength, 0, 1))
        out = out * (1.0 - 0.85 * ink[..., None])
    return np.clip(out, 0, 255).astype(np.uint8)


def _under_eyes(r) -> np.ndarray:
    """The skin under the eyes: within 0.35 eye distances of the eye contours, below the eyes'
    middle (bench texture's under-eye figure's band)."""
    dist = cv2.distanceTransform((~r.eyes).astype(np.uint8), cv2.DIST_L2, 3)
    ys = np.nonzero(r.eyes)[0]
    if ys.size == 0:
        return np.zeros(r.eyes.shape, bool)
    below = np.arange(r.eyes.shape[0])[:, None] > np.median(ys)
    return r.skin & (dist <= 0.35 * r.eye_d) & below


def _nostrils(shape, landmarks: np.ndarray, eye_d: float) -> np.ndarray:
    from .regions import NOSTRILS, _poly_mask

    return _poly_mask(shape, np.asarray(landmarks, np.float64)[:, :2], NOSTRILS, 0.04 * eye_d)


def _merge_small_tones(q: np.ndarray, levels: int, min_area: int) -> np.ndarray:
    """A step map without islands: every 8-connected region of one step smaller than
    ``min_area`` pixels takes the step of the nearest pixel outside all such islands (a
    flat-colour drawing has no dots of tone; they were the specks and blotches of the
    thresholded lightness)."""
    small = np.zeros(q.shape, bool)
    for t in range(levels):
        n, lab, stats, _ = cv2.connectedComponentsWithStats((q == t).astype(np.uint8), connectivity=8)
        tiny = np.zeros(n, bool)
        tiny[1:] = stats[1:, cv2.CC_STAT_AREA] < min_area
        small |= tiny[lab]
    if not small.any() or small.all():
        return q
    # labels: the nearest kept pixel of each pixel (numbered in raster order from 1)
    _, near = cv2.distanceTransformWithLabels(small.astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL)
    out = q.copy()
    out[small] = q[~small][near[small] - 1]
    return out


def oil(img: np.ndarray, brush: float = 1.0, dynamics: int = 1) -> np.ndarray:
    """Oil paint (cv2.xphoto.oilPainting, a neighbourhood's most frequent intensity), at half
    resolution for large images (its cost grows with the brush area)."""
    s = _scale(img)
    work = cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA) if s > 1.5 else img
    size = max(2, int(round(4 * brush * _scale(work))))
    out = cv2.xphoto.oilPainting(cv2.cvtColor(work, cv2.COLOR_RGB2BGR), size, max(1, int(dynamics)),
                                 cv2.COLOR_BGR2Lab)
    out = cv2.cvtColor(out, cv2.COLOR_BGR2RGB)
    if out.shape != img.shape:
        out = cv2.resize(out, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_CUBIC)
    return out


PENCIL_PAPER = 246.0   # the paper's grey level (a little off white)
PENCIL_SKIN = 224.0    # the face's median lightness is drawn as this light graphite
PENCIL_DARKEST = 70.0  # the deepest graphite tone (the lines go darker)


def pencil(img: np.ndarray, detail: float = 1.0, shade: float = 1.0, color: bool = False,
           landmarks: np.ndarray | None = None) -> np.ndarray:
    """Graphite on paper: tone from the photo's lightness *relative to the face's own median*
    (z = log2 of linear luminance over the skin's median: stops, since shading multiplies the
    skin's colour; the median is drawn as PENCIL_SKIN, lighter toward the paper, darker down to
    PENCIL_DARKEST), a diagonal hatching whose depth follows the tone, and dark lines where a difference of
    Gaussians of z finds long ridges. cv2.pencilSketch (a dodge blend) drew dark skin as a pale
    mask with dark patches and skin shading as blotches; z makes dark and light skin the same
    light paper with the same shading. With the view's ``landmarks`` (``face_regions``) the
    lines stay on the features (eyes, brows, lips, nostrils, jaw), as Cartoon's ink does.
    ``detail`` scales the line width down (finer) or up, ``shade`` the tone's depth (0: lines
    only), ``color`` keeps some of the photo's chroma (coloured pencil)."""
    s = _scale(img)
    detail = float(np.clip(detail, 0.25, 4.0))
    f = img
    for _ in range(2):   # pores and noise out, edges kept
        f = cv2.bilateralFilter(f, d=_odd(5 * s), sigmaColor=30, sigmaSpace=4 * s)
    lab = cv2.cvtColor(f, cv2.COLOR_RGB2LAB).astype(np.float32)
    L = cv2.GaussianBlur(lab[..., 0], (0, 0), 1.0 * s)
    regions = face_regions(img.shape, landmarks) if landmarks is not None else None
    ref = regions.skin & ~regions.features if regions is not None else None
    if ref is None or ref.sum() <= 16:
        ref = np.ones(L.shape, bool)
    # shading multiplies the skin's colour: its tone is a ratio of linear luminance to the face's
    # median, in stops (the same shadow on dark and on light skin is the same number of stops)
    Y = np.power(np.maximum(L, 1.0) / 255.0, 3.0)   # CIE L* ~ Y^(1/3)
    z = np.log2(Y / max(float(np.median(Y[ref])), 1e-6))
    k = float(np.clip(shade, 0.0, 2.0))
    tone = np.where(z < 0, PENCIL_SKIN + 40.0 * k * z, PENCIL_SKIN + 14.0 * k * z)
    tone = np.clip(tone, PENCIL_DARKEST, PENCIL_PAPER)
    # hatching: diagonal strokes, ~6 px apart at 512, wavering a little, deeper where the tone is
    h, w = L.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    rng = np.random.default_rng(11)
    waver = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 8 * s)
    waver /= max(float(waver.std()), 1e-6)
    hatch = 0.5 + 0.5 * np.sin(2 * np.pi * (xx + yy) / (6.0 * s * 1.4142) + 1.5 * waver)
    dark = (PENCIL_PAPER - tone) * (0.8 + 0.4 * hatch)
    out = PENCIL_PAPER - dark
    # lines: dark ridges of z (relative, so dark skin gets them as light skin does), long strokes only
    dog = cv2.GaussianBlur(z, (0, 0), 1.0 * s * detail) - cv2.GaussianBlur(z, (0, 0), 2.5 * s * detail)
    ridge = (dog < -0.08).astype(np.uint8)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(ridge, connectivity=8)
    long_ = np.zeros(n, bool)
    long_[1:] = np.maximum(stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT]) >= 14 * s
    ink = long_[comp]
    if regions is not None:
        ink &= regions.features
    ink = np.clip(cv2.GaussianBlur(ink.astype(np.float32), (0, 0), 0.7 * s) * 1.6, 0, 1)
    strength = np.clip(-dog / 0.4, 0.5, 1.0)   # deeper ridges, darker lines
    out = out * (1.0 - 0.75 * ink * strength)
    out = np.clip(out, 0, 255)
    if not color:
        g = out.astype(np.uint8)
        return cv2.cvtColor(g, cv2.COLOR_GRAY2RGB)
    col = np.empty_like(lab)
    col[..., 0] = out * (100.0 / 255.0)
    col[..., 1:] = (cv2.GaussianBlur(lab[..., 1:], (0, 0), 3 * s) - 128.0) * 0.6
    rgb = cv2.cvtColor(col, cv2.COLOR_Lab2RGB)
    return np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)


def watercolour(img: np.ndarray, flatness: float = 1.0, wash: float = 0.45, grain: float = 0.5) -> np.ndarray:
    """Watercolour: flat washes (two mean-shift passes over the view at half size after a
    bilateral pre-filter; ``flatness`` their spatial reach, ``wash`` their colour range), the
    colours bled (blurred chroma, a little more saturated), a thin darker rim where a wash's
    lightness changes (pigment pooling at its edge), the whole lighter than the photo
    (transparent paint on paper) and a soft paper grain (a fixed seed, so every view of one
    subject gets the same kind of grain). cv2.stylization, the earlier filter, drew the skin's
    shading as dark smudges and kept pores, the teeth's gaps and the nostrils' rims as dark flecks."""
    s = _scale(img)
    h, w = img.shape[:2]
    half = cv2.resize(img, (max(1, w // 2), max(1, h // 2)), interpolation=cv2.INTER_AREA)
    for _ in range(2):
        half = cv2.bilateralFilter(half, d=_odd(5 * s / 2), sigmaColor=30, sigmaSpace=3 * s)
    flat = cv2.pyrMeanShiftFiltering(half, sp=max(2, int(round(8 * s * flatness))), sr=float(90 * wash))
    flat = cv2.pyrMeanShiftFiltering(flat, sp=max(2, int(round(8 * s * flatness))), sr=float(90 * wash))
    flat = cv2.resize(flat, (w, h), interpolation=cv2.INTER_LINEAR)
    lab = cv2.cvtColor(flat, cv2.COLOR_RGB2LAB).astype(np.float32)
    L = lab[..., 0]
    # pigment pools at a wash's edge: a thin darker rim where the wash's lightness changes
    g = cv2.GaussianBlur(L, (0, 0), 1.0 * s)
    edge = np.hypot(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))
    L = L - 0.5 * np.clip(edge, 0, 30)
    L = 255 - 0.8 * (255 - L)   # transparent: lighter than the photo
    lab[..., 0] = L
    lab[..., 1:] = 128 + 1.2 * (cv2.GaussianBlur(lab[..., 1:], (0, 0), 3 * s) - 128)
    out = cv2.cvtColor(np.clip(lab, 0, 255).astype(np.uint8), cv2.COLOR_LAB2RGB).astype(np.float32)
    if grain > 0:
        rng = np.random.default_rng(7)
        noise = cv2.GaussianBlur(rng.normal(0, 1, img.shape[:2]).astype(np.float32), (0, 0), 1.2 * s)
        noise /= max(float(noise.std()), 1e-6)
        out = out * (1.0 + 0.04 * grain * noise[..., None])
    return np.clip(out, 0, 255).astype(np.uint8)


def despeckle(img: np.ndarray, max_area: float = 40.0, dark: float = 0.85) -> np.ndarray:
    """Small isolated dark flecks removed (an area opening of the dark side): pixels darker than
    ``dark`` x their 7-pixel (at 512) median neighbourhood, in 8-connected blobs of at most
    ``max_area`` pixels at 512, replaced by that median. Ink lines and shadow regions are large
    blobs and stay; the flecks a filter makes of skin pores and photo noise go."""
    s = _scale(img)
    k = _odd(7 * s)
    ref = cv2.medianBlur(img, k)
    grey, rgrey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), cv2.cvtColor(ref, cv2.COLOR_RGB2GRAY)
    m = (grey.astype(np.float32) < dark * rgrey.astype(np.float32)).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    small = np.zeros(n, bool)
    small[1:] = stats[1:, cv2.CC_STAT_AREA] <= max_area * s * s
    sel = small[lab]
    sel = cv2.dilate(sel.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0   # their soft rims too
    out = img.copy()
    out[sel] = ref[sel]
    return out


def _clean_labels(labels: np.ndarray, n: int, min_area: int, k: int) -> np.ndarray:
    """A tone map without specks: median-filtered, then every blob under ``min_area`` pixels
    merged into the middle tone."""
    lab = cv2.medianBlur(labels.astype(np.uint8), k)
    for t in range(n):
        if t == 1:
            continue
        cnt, comp, stats, _ = cv2.connectedComponentsWithStats((lab == t).astype(np.uint8), connectivity=8)
        tiny = np.zeros(cnt, bool)
        tiny[1:] = stats[1:, cv2.CC_STAT_AREA] < min_area
        lab[tiny[comp]] = 1
    return lab


def toon(img: np.ndarray, landmarks: np.ndarray | None = None, shadow: float = 0.3, highlight: float = 0.0,
         flatness: float = 1.0) -> np.ndarray:
    """Face-aware flat tones (the ink lines are drawn on the fused texture from the mesh,
    caricature.feature_lines): the photo smoothed (bilateral, then mean shift), cut into regions
    from the 468 landmarks (skin: the face oval less brows, lips and eyes; lips; brows; the rest:
    ears, neck), each region flat tones (shadow, base and, with ``highlight`` > 0, a
    highlight: its darkest ``shadow`` and lightest ``highlight`` fractions of smoothed lightness; by
    default two tones, since a photo's highlights read as pale blotches), cleaned of blobs
    smaller than ~1/400 of the face), each tone one colour (the region's median chroma; the rest
    keeps its smoothed chroma, since hair and clothes differ); the hair and scalp one flat tone
    (``regions.flat_hair``: in tones it striped the scalp)."""
    s = _scale(img)
    f = img.copy()
    for _ in range(max(1, int(round(2 * flatness)))):
        f = cv2.bilateralFilter(f, d=_odd(7 * s), sigmaColor=30, sigmaSpace=7 * s)
    f = cv2.pyrMeanShiftFiltering(f, sp=max(2, int(round(6 * s))), sr=18 * flatness)
    lab = cv2.cvtColor(f, cv2.COLOR_RGB2LAB).astype(np.float32)
    L = cv2.GaussianBlur(lab[..., 0], (0, 0), 3.0 * s)
    h, w = img.shape[:2]
    regions = []
    hair = None
    if landmarks is not None:
        r = face_regions(img.shape, landmarks)
        regions = [(r.skin, True), (r.lips, True), (r.brows, True), (r.mouth | r.eyes, True)]
        rest, hair = ~r.face & ~r.hair, r.hair
        min_area = max(12, int(r.eye_d * r.eye_d / 60))
    else:
        rest = np.ones((h, w), bool)
        min_area = int(120 * s * s)
    regions.append((rest, False))
    out = lab.copy()
    k = _odd(5 * s)
    chroma_s = np.stack([cv2.GaussianBlur(lab[..., c], (0, 0), 6 * s) for c in (1, 2)], -1)
    for mask, flat in regions:
        if mask.sum() < 16:
            continue
        Lm = L[mask]
        lo, hi = np.quantile(Lm, [shadow, 1.0 - highlight]) if highlight > 0 else (np.quantile(Lm, shadow), np.inf)
        tones = np.where(L < lo, 0, np.where(L > hi, 2, 1))
        tones = _clean_labels(np.where(mask, tones, 1), 3, min_area, k)
        ab = np.median(lab[mask][:, 1:], 0) if flat else None
        for t in range(3):
            sel = mask & (tones == t)
            if not sel.any():
                continue
            out[..., 0][sel] = float(np.median(L[sel]))
            if flat:
                out[..., 1][sel], out[..., 2][sel] = ab[0], ab[1]
            else:
                out[..., 1][sel], out[..., 2][sel] = chroma_s[sel][:, 0], chroma_s[sel][:, 1]
    if hair is not None:
        out = flat_hair(out, lab, r)
    rgb = cv2.cvtColor(np.clip(out, 0, 255).astype(np.uint8), cv2.COLOR_LAB2RGB)
    return cv2.GaussianBlur(rgb, (0, 0), 0.7 * s)   # tone edges antialiased


def photo(img: np.ndarray) -> np.ndarray:
    """No stylization: the photo itself."""
    return img.copy()


@dataclass(frozen=True)
class Style:
    name: str
    label: str
    description: str
    apply: Callable[..., np.ndarray]
    params: dict = field(default_factory=dict)  # defaults of the parameters ``apply`` takes
    face_aware: bool = False  # ``apply`` takes the view's 468 landmarks (``landmarks=``), and the
    #                           fused texture gets the feature ink lines (caricature.feature_lines)
    landmarks: bool = False   # ``apply`` takes the view's landmarks (``landmarks=``, may be None)


BUILTIN_STYLES: dict[str, Style] = {
    s.name: s for s in (
        Style("cartoon", "Cartoon", "flat colours and ink lines", cartoon,
              {"smoothing": 1.0, "levels": 6, "line_width": 1.5, "line_strength": 1.0}, landmarks=True),
        Style("oil", "Oil Paint", "oil paint strokes", oil, {"brush": 1.0, "dynamics": 1}),
        Style("pencil", "Pencil Sketch", "graphite tone and lines on paper", pencil,
              {"detail": 1.0, "shade": 1.0, "color": False}, landmarks=True),
        Style("watercolour", "Watercolour", "flat washes on grainy paper", watercolour,
              {"flatness": 1.0, "wash": 0.45, "grain": 0.5}),
        Style("toon", "Toon", "face-aware: flat tones for skin, hair and lips, ink lines along the eyes, brows, "
              "nose, lips and jaw (from the landmarks and the mesh)", toon,
              {"shadow": 0.3, "highlight": 0.0, "flatness": 1.0}, face_aware=True),
        Style("photo", "Photo", "the photos themselves (no stylization)", photo, {}),
    )
}
REFERENCE = "reference"
OWN = "images"


def available_styles() -> dict[str, Style]:
    """Built-in and learned styles by name (learned ones only where their model files exist)."""
    from .learned import learned_styles, run_style_network

    out = dict(BUILTIN_STYLES)
    for name, (label, description, path) in learned_styles().items():
        out[name] = Style(name, label, description,
                          lambda img, landmarks=None, _p=path: run_style_network(img, _p, landmarks), {}, landmarks=True)
    return out


def style_names() -> list[str]:
    return list(available_styles()) + [REFERENCE, OWN]


def blend(photo_img: np.ndarray, styled: np.ndarray, strength: float) -> np.ndarray:
    """(1 - strength) * photo + strength * styled."""
    s = float(np.clip(strength, 0.0, 1.0))
    if s >= 1.0:
        return styled
    if s <= 0.0:
        return photo_img.copy()
    return cv2.addWeighted(photo_img, 1.0 - s, styled, s, 0.0)


def stylize(img: np.ndarray, style: str | Style, strength: float = 1.0, landmarks: np.ndarray | None = None,
            **params) -> np.ndarray:
    """One view in a style; same size and pixel grid as ``img`` (RGB uint8). ``landmarks``
    (468, 2) px of the view's face, used by face-aware styles (without them a face-aware style
    treats the whole view as one region)."""
    img = np.asarray(img)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise StyleError(f"stylize needs an RGB uint8 image (H, W, 3); got {img.dtype} {img.shape}")
    st = style if isinstance(style, Style) else available_styles().get(style)
    if st is None:
        raise StyleError(f"unknown style {style!r}; choose one of {', '.join(style_names())}")
    unknown = set(params) - set(st.params)
    if unknown:
        raise StyleError(f"style {st.name!r} has no parameter {', '.join(sorted(unknown))}; "
                         f"its parameters: {', '.join(st.params) or 'none'}")
    kw = {**st.params, **params}
    if st.face_aware or st.landmarks:
        kw["landmarks"] = landmarks
    out = st.apply(img, **kw)
    return blend(img, out, strength)


# ---------------------------------------------------------------------------- reference style ----

def lab_statistics(images: Sequence[np.ndarray], masks: Sequence[np.ndarray | None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(mean (3,), std (3,)) of the pixels in CIE Lab (OpenCV float Lab), pooled over the images
    (only where the mask is >= 0.5 when given)."""
    vals = []
    masks = masks if masks is not None else [None] * len(images)
    for img, m in zip(images, masks):
        lab = cv2.cvtColor(img.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab).reshape(-1, 3)
        if m is not None:
            sel = np.asarray(m).reshape(-1) >= 0.5
            if sel.sum() > 100:
                lab = lab[sel]
        vals.append(lab[:: max(1, len(lab) // 200_000)])
    v = np.concatenate(vals)
    return v.mean(0), np.maximum(v.std(0), 1e-3)


def transfer_colour(img: np.ndarray, source_stats, target_stats) -> np.ndarray:
    """Reinhard et al. (2001) colour transfer in Lab: (x - mean_s) / std_s * std_t + mean_t."""
    (ms, ss), (mt, st) = source_stats, target_stats
    lab = cv2.cvtColor(img.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)
    lab = (lab - ms) / ss * st + mt
    lab[..., 0] = np.clip(lab[..., 0], 0, 100)
    rgb = cv2.cvtColor(lab.astype(np.float32), cv2.COLOR_Lab2RGB)
    return np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)


def style_descriptor(img: np.ndarray) -> np.ndarray:
    """A few scale-free image statistics that tell the built-in styles apart: edge density,
    mean gradient, colourfulness (Hasler and Suesstrunk 2003), share of flat pixels, darkness
    of the darkest tenth, saturation. Computed at 256 pixels."""
    small = cv2.resize(img, (256, int(round(256 * img.shape[0] / img.shape[1]))), interpolation=cv2.INTER_AREA)
    gray = cv2.cvtColor(small, cv2.COLOR_RGB2GRAY)
    edges = cv2.Canny(gray, 60, 150).mean() / 255.0
    gx, gy = cv2.Sobel(gray, cv2.CV_32F, 1, 0), cv2.Sobel(gray, cv2.CV_32F, 0, 1)
    mag = np.sqrt(gx * gx + gy * gy)
    f = small.astype(np.float32)
    rg, yb = f[..., 0] - f[..., 1], 0.5 * (f[..., 0] + f[..., 1]) - f[..., 2]
    colourful = (np.sqrt(rg.std() ** 2 + yb.std() ** 2) + 0.3 * np.sqrt(rg.mean() ** 2 + yb.mean() ** 2)) / 100.0
    flat = float((mag < 8).mean())
    dark = float(np.percentile(gray, 10)) / 255.0
    sat = cv2.cvtColor(small, cv2.COLOR_RGB2HSV)[..., 1].mean() / 255.0
    return np.array([edges * 4, mag.mean() / 50.0, colourful, flat, dark, sat], np.float64)


def nearest_builtin_style(reference: np.ndarray, probe: np.ndarray) -> tuple[str, dict[str, float]]:
    """The built-in style (photo excluded) whose rendering of ``probe`` (a view), brought to the
    reference's colour statistics, has the image statistics closest to ``reference``; also every
    style's distance."""
    ref = style_descriptor(reference)
    target = lab_statistics([reference])
    dist = {}
    small = cv2.resize(probe, (384, int(round(384 * probe.shape[0] / probe.shape[1]))), interpolation=cv2.INTER_AREA)
    for name, style in BUILTIN_STYLES.items():
        if name == "photo":
            continue
        styled = stylize(small, style)
        styled = transfer_colour(styled, lab_statistics([styled]), target)
        dist[name] = float(np.linalg.norm(style_descriptor(styled) - ref))
    return min(dist, key=dist.get), dist


def reference_style(images: Sequence[np.ndarray], reference: np.ndarray, strength: float = 1.0,
                    masks: Sequence[np.ndarray | None] | None = None) -> tuple[list[np.ndarray], dict]:
    """The views in the look of ``reference`` (a caricature or painting, RGB uint8): the nearest
    built-in style (``nearest_builtin_style``) applied to every view, then the views' pooled Lab
    statistics (inside the person masks) moved to the reference's. The same transfer for all
    views keeps them consistent with each other. Returns (stylized views, info {style, distances})."""
    reference = np.asarray(reference)
    if reference.ndim != 3 or reference.shape[2] != 3 or reference.dtype != np.uint8:
        raise StyleError(f"the reference image must be RGB uint8; got {reference.dtype} {reference.shape}")
    name, dist = nearest_builtin_style(reference, images[0])
    styled = [stylize(img, name) for img in images]
    src = lab_statistics(styled, masks)
    tgt = lab_statistics([reference])
    out = [blend(img, transfer_colour(s_img, src, tgt), strength) for img, s_img in zip(images, styled)]
    return out, {"style": name, "distances": dist}


# ------------------------------------------------------------------------------- own images ----

def _structure(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Where the picture has structure, whatever its colours or polarity (a pencil sketch inverts
    the photo's tones): |Laplacian| of the blurred luminance, blurred, normalised; at 256 pixels."""
    g = cv2.cvtColor(cv2.resize(img, size, interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2GRAY).astype(np.float32)
    g = cv2.GaussianBlur(g, (0, 0), 3.0)
    lap = cv2.GaussianBlur(np.abs(cv2.Laplacian(g, cv2.CV_32F)), (0, 0), 3.0)
    return (lap - lap.mean()) / max(float(lap.std()), 1e-6)


def alignment(view: np.ndarray, image: np.ndarray) -> tuple[float, float, float]:
    """(dx, dy, correlation) of ``image`` against ``view``: the phase-correlation shift (pixels of
    the view) and the normalised correlation of their structure maps (``_structure``), measured at
    256 pixels. A stylized view keeps its photo's structure where it was: measured on the four
    built-in styles, correlation 0.54-0.98 with the own view, < 0 with a mirrored one."""
    h, w = view.shape[:2]
    sc = 256.0 / max(h, w)
    size = (max(8, int(round(w * sc))), max(8, int(round(h * sc))))
    a, b = _structure(view, size), _structure(image, size)
    corr = float((a * b).mean())
    win = cv2.createHanningWindow((a.shape[1], a.shape[0]), cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(a.copy(), b.copy(), win)  # (it may write into its inputs)
    return dx / sc, dy / sc, corr


MAX_SHIFT_FRACTION = 0.02  # of the image diagonal
MIN_EDGE_CORRELATION = 0.35
ORDER_MARGIN = 0.02  # another view matching better by this much: the images are in the wrong order


def check_own_images(views: Sequence[np.ndarray], images: Sequence[np.ndarray], names: Sequence[str] | None = None) -> list[np.ndarray]:
    """The user's stylized views, one per enrollment view in the same order, each the size of its
    view (an image with the same aspect ratio at another resolution is resized), checked to be
    aligned with its view; StyleError names the first image that does not fit and why."""
    names = list(names) if names is not None else [f"image {k + 1}" for k in range(len(images))]
    if len(images) != len(views):
        raise StyleError(f"{len(images)} own images for {len(views)} enrollment views: give one stylized image per "
                         "view, in the order of the enrollment's views/view_00.png, view_01.png, ...")
    out = []
    for k, (view, img, name) in enumerate(zip(views, images, names)):
        img = np.asarray(img)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, 2)
        if img.ndim != 3 or img.shape[2] not in (3, 4):
            raise StyleError(f"{name}: not an RGB image ({img.shape})")
        img = np.ascontiguousarray(img[..., :3])
        if img.dtype != np.uint8:
            raise StyleError(f"{name}: 8-bit images only (got {img.dtype})")
        vh, vw = view.shape[:2]
        if img.shape[:2] != (vh, vw):
            if abs(img.shape[1] / img.shape[0] - vw / vh) > 0.01:
                raise StyleError(f"{name} is {img.shape[1]}x{img.shape[0]} but view {k} is {vw}x{vh}: stylize the "
                                 "view without cropping or padding it (same size, or the same aspect ratio)")
            img = cv2.resize(img, (vw, vh), interpolation=cv2.INTER_AREA if img.shape[0] > vh else cv2.INTER_CUBIC)
        dx, dy, corr = alignment(view, img)
        diag = float(np.hypot(vw, vh))
        if np.hypot(dx, dy) > MAX_SHIFT_FRACTION * diag:
            raise StyleError(f"{name} is shifted by ({dx:+.0f}, {dy:+.0f}) px against view {k}: the stylizer must not "
                             "move, crop or warp the picture (the texture fusion needs it aligned with the photo)")
        if corr < MIN_EDGE_CORRELATION:
            raise StyleError(f"{name} does not line up with view {k} (structure correlation {corr:.2f} < "
                             f"{MIN_EDGE_CORRELATION}): is it made from another view, or in another order? Give the "
                             "images in the order of views/view_00.png, view_01.png, ...")
        others = [(alignment(v, img)[2], j) for j, v in enumerate(views) if j != k and v.shape == view.shape]
        if others and max(others)[0] > corr + ORDER_MARGIN:
            j = max(others)[1]
            raise StyleError(f"{name} looks like view {j}, not view {k} (structure correlation {max(others)[0]:.2f} "
                             f"against {corr:.2f}): give the images in the order of views/view_00.png, view_01.png, ...")
        out.append(img)
    return out
