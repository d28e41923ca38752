"""``bench texture``: seams, coverage and speed of the caricature texture on a synthetic 5-view
enrollment, against the paper's two baselines.

Subject: magic_mirror_dev.subjects.render_subject (seed 0: a sampled identity textured with the
astronaut, rendered by Blender from 5 views at 1024x1024, cached), enrolled with run_enrollment.
Each method fuses the same cartoon-stylized views into a 2048x2048 texture:

- ours: graph-cut labelling (eq:viewsimilarity x 1.2 + eq:mathcingcost) + Poisson integration;
- best_view: every texel from the view whose data term is best (the paper's "only
  eq:viewsimilarity"), composited without Poisson integration;
- single_view: the frontal view where it sees, the rest filled (the paper's "one caricature");
- best_view_poisson (extra): the best-view labels, integrated like ours.

Seam score: the mean colour jump (RGB Euclidean distance, 0-255) between neighbouring texels
across label boundaries (4-neighbours with different labels, either view or fill) and across UV
chart boundaries (texel pairs neighbouring on the surface), each method over its own boundaries.
Coverage: the share of the face's texels some view sees (after the person masks).
Speckles: small isolated dark blobs per 10k face texels (``speckles``) of every style's texture,
beside the photo texture's (the floor); each style twice: as made (``speckles_<style>``) and with
the fleck clean-up left out (``speckles_raw_<style>``: the style's own strokes before the
area opening that removes what the count counts).
Style distance (``style_distance_<style>``): the mean CIE76 delta-E between each style's texture and
the photo texture over the face (the photo's own is 0, the floor): a style whose strokes were
lost to the photo's features reads as ~0.
The looks on the astronaut (scikit-image's public-domain photo, its head crop at 512 as the texture
pipeline styles it; ``look_*``, each style beside the photo's own figure in the same run): the
style's distance from the photo on the face; the skin's hue blotches (``skin_hue_blotches``); the
learned styles' brows' third hue (``feature_third_hue``); hair stripes (``hair_stripes``: stroke-sized
lightness contrast on the hair above the forehead); mouth dark blobs (``mouth_dark_blobs``);
and, on the same view with its under-eye skin darkened by a quarter (dark circles, as Obama's),
the under-eye dark share (``under_eye_dark_share``).
texture_seconds: make the texture of 5 views into 2048x2048, end to end (masks, stylize,
projection, fusion), first call in the process (cold caches), and a second call (warm).
``--figure PATH`` also writes the docs picture (every style; ours beside best-view and single-view).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from . import Row

SIZE = 2048
STYLE = "cartoon"
FIGURE_STYLES = ["photo", "toon", "cartoon", "oil", "pencil", "watercolour", "comic", "reference"]


def add_arguments(parser) -> None:
    parser.add_argument("--figure", type=Path, default=None, help="write the docs figure (PNG) here")
    parser.add_argument("--subject-dir", type=Path, default=None,
                        help="use this enrollment folder instead of enrolling the synthetic subject")


def seam_score(texture: np.ndarray, labels: np.ndarray, seams: np.ndarray) -> tuple[float, int]:
    """(mean colour jump, number of pairs) over label-boundary 4-neighbours and chart-seam pairs."""
    t = texture.astype(np.float32)
    lab = labels
    jumps = []
    for a, b, la, lb in ((t[:, :-1], t[:, 1:], lab[:, :-1], lab[:, 1:]), (t[:-1], t[1:], lab[:-1], lab[1:])):
        sel = (la >= 0) & (lb >= 0) & (la != lb)
        jumps.append(np.linalg.norm(a[sel] - b[sel], axis=1))
    flat = t.reshape(-1, 3)
    jumps.append(np.linalg.norm(flat[seams[:, 0]] - flat[seams[:, 1]], axis=1))
    j = np.concatenate(jumps)
    return float(j.mean()) if j.size else 0.0, int(j.size)


SPECKLE_SIZE = 1024        # speckles are counted on the texture resized to this
SPECKLE_DARK = 0.75        # a texel is dark below this x the median of its neighbourhood
SPECKLE_MAX_AREA = 40      # texels at SPECKLE_SIZE: a blob up to ~7 texels across (~1.5 mm of face)


def speckle_blobs(texture: np.ndarray, face: np.ndarray) -> tuple[list[tuple[int, int]], int]:
    """(centres at SPECKLE_SIZE of the speckles ``speckles`` counts, face texels counted)."""
    t = cv2.resize(texture, (SPECKLE_SIZE, SPECKLE_SIZE), interpolation=cv2.INTER_AREA)
    f = cv2.resize(face.astype(np.uint8), (SPECKLE_SIZE, SPECKLE_SIZE), interpolation=cv2.INTER_NEAREST)
    f = cv2.erode(f, np.ones((7, 7), np.uint8)) > 0
    grey = cv2.cvtColor(t, cv2.COLOR_RGB2GRAY)
    ref = cv2.medianBlur(grey, 21).astype(np.float32)
    dark = ((grey.astype(np.float32) < SPECKLE_DARK * ref) & f).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    g = grey.astype(np.float32)
    found = []
    for i in range(1, n):
        if not 2 <= stats[i, cv2.CC_STAT_AREA] <= SPECKLE_MAX_AREA:
            continue
        x, y, w, h = stats[i, :4]
        x0, y0 = max(x - 3, 0), max(y - 3, 0)
        comp = (lab[y0:y + h + 3, x0:x + w + 3] == i).astype(np.uint8)
        ring = (cv2.dilate(comp, np.ones((5, 5), np.uint8)) > 0) & (comp == 0)
        # isolated: light all round (a fragment along the edge of an ink line or a shadow is not)
        if np.percentile(g[y0:y + h + 3, x0:x + w + 3][ring], 20) >= 0.85 * float(ref[y + h // 2, x + w // 2]):
            found.append((int(x + w // 2), int(y + h // 2)))
    return found, int(f.sum())


def speckles(texture: np.ndarray, face: np.ndarray) -> float:
    """Small isolated dark blobs per 10k face texels: the texture's grey level at SPECKLE_SIZE,
    texels darker than SPECKLE_DARK x the median of a 21-texel (~5 mm) neighbourhood, their
    8-connected components of 2 to SPECKLE_MAX_AREA texels inside the face (its chart edge left
    out by 3 texels) that are isolated (the 2-texel ring round them is light: its 20th percentile
    at least 0.85x the neighbourhood median). An ink line or a shadow region is one large
    component, a fragment along its edge is not isolated; a fleck of thresholded noise counts."""
    found, n_face = speckle_blobs(texture, face)
    return 1e4 * len(found) / max(n_face, 1)


def _boundaries(labels: np.ndarray) -> np.ndarray:
    b = np.zeros(labels.shape, bool)
    d = (labels[:, 1:] != labels[:, :-1]) & (labels[:, 1:] >= 0) & (labels[:, :-1] >= 0)
    b[:, 1:] |= d
    d = (labels[1:] != labels[:-1]) & (labels[1:] >= 0) & (labels[:-1] >= 0)
    b[1:] |= d
    return b


def _enroll_subject(work: Path) -> Path:
    from magic_mirror_addon.enroll import run_enrollment
    from magic_mirror_addon.head import load_head
    from magic_mirror_dev.subjects import render_subject

    head = load_head()
    print("[bench texture] subject 0: rendering / cache", file=sys.stderr, flush=True)
    _, paths, _ = render_subject(head, 0)
    print("[bench texture] enrolling 5 views", file=sys.stderr, flush=True)
    out = work / "subject0"
    run_enrollment(paths, out, head=head, texture_size=1024)
    return out


def _face_crop(img: np.ndarray, head) -> np.ndarray:
    """The face chart's bounding box of a texture (for the figure)."""
    from magic_mirror_addon.texture.fill import TextureGeometry, face_texels

    s = img.shape[0]
    face = face_texels(TextureGeometry.from_head(head), s)
    rows, cols = np.nonzero(face)
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    return img[r0:r1 + 1, c0:c1 + 1]


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (0, 0), (out.shape[1], 26), (255, 255, 255), -1)
    cv2.putText(out, text, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def run(args) -> list[Row]:
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.texture.atlas import texel_graph
    from magic_mirror_addon.caricature_texture.pipeline import build_caricature_texture
    from magic_mirror_addon.texture.fill import TextureGeometry, face_texels

    head = load_head()
    work = Path(tempfile.mkdtemp(prefix="mm_bench_texture_"))
    try:
        subject = args.subject_dir or _enroll_subject(work)
        print(f"[bench texture] ours, {STYLE}, {SIZE}^2 (cold)", file=sys.stderr, flush=True)
        t = time.perf_counter()
        ours = build_caricature_texture(subject, STYLE, 1.0, size=SIZE, head=head)
        cold = time.perf_counter() - t
        print(f"[bench texture] {cold:.1f} s {ours.timings}", file=sys.stderr, flush=True)
        t = time.perf_counter()
        build_caricature_texture(subject, STYLE, 1.0, size=SIZE, head=head)
        warm = time.perf_counter() - t
        results = {"ours": ours}
        for method in ("best_view", "single_view"):
            for poisson in (False, True):
                print(f"[bench texture] {method}{' + Poisson' if poisson else ''}", file=sys.stderr, flush=True)
                results[method + ("_poisson" if poisson else "")] = build_caricature_texture(
                    subject, STYLE, 1.0, size=SIZE, head=head, method=method, poisson=poisson)
        g = texel_graph(head.triangles, head.uv, head.triangle_uv, SIZE)
        seams_flat = g.texels[g.seams]
        score = {k: seam_score(r.texture, r.fused.labels, seams_flat) for k, r in results.items()}
        geo = TextureGeometry.from_head(head)
        face = face_texels(geo, SIZE)
        coverage = 100.0 * float((ours.fused.seen & face).sum()) / float(face.sum())

        # speckles of every style beside the photo's, on the same fused 2048 texture pipeline
        from magic_mirror_addon.caricature_texture.stylize import available_styles

        speck, raw, made, dist = {}, {}, {}, {}
        face_in = cv2.erode(face.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        for name in sorted(available_styles(), key=lambda n: n != "photo"):   # the photo first
            print(f"[bench texture] speckles: {name}", file=sys.stderr, flush=True)
            made[name] = build_caricature_texture(subject, name, 1.0, size=SIZE, head=head).texture
            speck[name] = speckles(made[name], face)
            if name != "photo":
                raw[name] = speckles(build_caricature_texture(subject, name, 1.0, size=SIZE, head=head,
                                                              clean=False).texture, face)

            if name != "photo":
                dist[name] = float(np.linalg.norm(_cielab(made[name])[face_in] - _cielab(made["photo"])[face_in], axis=1).mean())
        looks = view_looks()

        if args.figure is not None:
            _figure(args.figure, subject, head, results, score)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    so, sb, ss = score["ours"][0], score["best_view"][0], score["single_view"][0]
    return [
        Row("seam_ours", so, "RGB", f"target <= 0.5 x seam_best_view = {0.5 * sb:.2f}; {score['ours'][1]} pairs"),
        Row("seam_best_view", sb, "RGB", f"best view per texel (eq:viewsimilarity only), no Poisson; {score['best_view'][1]} pairs"),
        Row("seam_single_view", ss, "RGB", f"frontal view + fill, no Poisson; {score['single_view'][1]} pairs"),
        Row("seam_best_view_poisson", score["best_view_poisson"][0], "RGB", "best-view labels, Poisson-integrated like ours"),
        Row("seam_single_view_poisson", score["single_view_poisson"][0], "RGB", "frontal view, Poisson-integrated like ours"),
        Row("seam_ratio_ours_vs_best_view", so / sb if sb else None, "", "target <= 0.5"),
        Row("coverage_pct", coverage, "%", "face texels some view sees (5 views, person-masked)"),
        *[Row(f"speckles_{name}", v, "per 10k face texels",
              "floor: the photo texture" if name == "photo" else
              f"target <= 1.0 and <= 1.5 x speckles_photo = {1.5 * speck['photo']:.2f}")
          for name, v in speck.items()],
        *[Row(f"speckles_raw_{name}", v, "per 10k face texels",
              f"without the fleck clean-up; same target (<= {min(1.0, 1.5 * speck['photo']):.2f})")
          for name, v in raw.items()],
        *[Row(f"style_distance_{name}", v, "delta-E", "floor: the photo texture 0 (mean CIE76 over the face)")
          for name, v in dist.items()],
        *looks,
        Row("texture_seconds", cold, "s", f"target <= 10 (5 views -> {SIZE}^2, first call); {ours.timings}"),
        Row("texture_seconds_warm", warm, "s", "second call in the same process"),
    ]


def _figure(path: Path, subject: Path, head, results, score) -> None:
    """Row 1: the frontal view in each style; row 2: the fused face texture of each style;
    row 3: ours / best view / single view (cartoon), label boundaries in cyan."""
    from magic_mirror_addon.caricature_texture.pipeline import build_caricature_texture

    ref = _reference_image()
    tiles_view, tiles_tex = [], []
    h = 300
    for style in FIGURE_STYLES:
        print(f"[bench texture] figure: {style}", file=sys.stderr, flush=True)
        r = build_caricature_texture(subject, style, 1.0, size=1024, head=head,
                                     reference=ref if style == "reference" else None)
        name = style if style != "reference" else f"reference ({r.style})"
        v = r.stylized[0]
        v = v[v.shape[0] // 8: -v.shape[0] // 8, v.shape[1] // 5: -v.shape[1] // 5]  # around the head
        tiles_view.append(_label(cv2.resize(v, (int(h * v.shape[1] / v.shape[0]), h)), name))
        f = _face_crop(r.texture, head)
        tiles_tex.append(_label(cv2.resize(f, (int(h * f.shape[1] / f.shape[0]), h)), name + " texture"))
    if ref is not None:
        rv = cv2.resize(ref, (int(h * ref.shape[1] / ref.shape[0]), h))
        tiles_view.insert(0, _label(rv, "reference image"))
        tiles_tex.insert(0, np.full((h, rv.shape[1], 3), 255, np.uint8))
    row3 = []
    for key, name in (("ours", "ours"), ("best_view", "best view"), ("single_view", "single view")):
        tex, lab, sc = results[key].texture, results[key].fused.labels, score[key][0]
        t = tex.copy()
        b = cv2.dilate(_boundaries(lab).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        t[b] = (0, 255, 255)
        f = _face_crop(t, head)
        row3.append(_label(cv2.resize(f, (2 * h, 2 * h), interpolation=cv2.INTER_AREA), f"{name}: seam {sc:.1f}"))

    def hstack(tiles, width):
        row = np.concatenate(tiles, 1)
        if row.shape[1] < width:
            row = np.concatenate([row, np.full((row.shape[0], width - row.shape[1], 3), 255, np.uint8)], 1)
        return row[:, :width]

    width = max(sum(t.shape[1] for t in r) for r in (tiles_view, tiles_tex, row3))
    img = np.concatenate([hstack(tiles_view, width), hstack(tiles_tex, width), hstack(row3, width)], 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if path.suffix.lower() in (".jpg", ".jpeg"):  # the docs copy: 3/4 size, JPEG
        bgr = cv2.resize(bgr, (bgr.shape[1] * 3 // 4, bgr.shape[0] * 3 // 4), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(path), bgr, [cv2.IMWRITE_JPEG_QUALITY, 88])
    else:
        cv2.imwrite(str(path), bgr, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"[bench texture] wrote {path}", file=sys.stderr)


def _reference_image() -> np.ndarray:
    """A painting-like reference made from the public-domain scikit-image 'coffee' picture
    (oil style, strong colours): the figure's reference style."""
    from skimage import data

    from magic_mirror_addon.caricature_texture.stylize import oil

    img = data.coffee()
    return oil(img, brush=1.5)



# ------------------------------------------------------------------- the looks, on one view ----
# Figures of how a style looks on a view's head crop (at STYLE_FACE_SIZE, as the texture pipeline
# styles it), each beside the photo's own (the floor): measured in the face's regions
# (regions.face_regions of the view's landmarks).

def _cielab(img: np.ndarray) -> np.ndarray:
    """CIE Lab (L 0-100, a, b signed) of an RGB uint8 image."""
    return cv2.cvtColor(img.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)


def _inner(mask: np.ndarray, eye_d: float, frac: float) -> np.ndarray:
    k = 2 * int(frac * eye_d) + 1
    return cv2.erode(mask.astype(np.uint8), np.ones((k, k), np.uint8)) > 0


def style_distance(styled: np.ndarray, photo: np.ndarray, r) -> float:
    """Mean CIE76 colour difference (delta-E) between a stylized view and its photo over the skin
    (the face oval less its features and a 0.05 eye-distance rim; the learned styles keep the
    photo's features on purpose): 0 for the photo itself, so a style that collapsed to the photo
    reads as ~0 however its skin colour is kept."""
    face = _inner(r.skin & ~r.features, r.eye_d, 0.05)
    return float(np.linalg.norm(_cielab(styled)[face] - _cielab(photo)[face], axis=1).mean())


def hair_stripes(img: np.ndarray, r) -> float:
    """Stripe contrast on the hair: the standard deviation (CIE L) of the lightness band-passed at
    the size of a brush stroke (Gaussians of 0.03 and 0.15 eye distances), over the hair next to
    the forehead (above the brows: ``hair_band`` where ``hair_weight`` is 1). Strands and the
    photo's own shading give the photo's figure (the floor); strokes painted across the hair add to it."""
    L = _cielab(img)[..., 0]
    band = cv2.GaussianBlur(L, (0, 0), max(0.5, 0.03 * r.eye_d)) - cv2.GaussianBlur(L, (0, 0), 0.15 * r.eye_d)
    hair = r.hair_band & (r.hair_weight > 0.99)
    return float(band[hair].std()) if hair.sum() > 16 else 0.0


def mouth_dark_blobs(img: np.ndarray, r) -> float:
    """Share of the mouth (the lips and what is between them) in heavy dark blobs: darker than
    0.35x the skin's median CIE L and still dark after an erosion of 0.02 eye distances (a drawn
    line, up to ~0.04 eye distances wide, goes; a blot stays). The photo's mouth gaps are the floor."""
    L = _cielab(img)[..., 0]
    skin = r.skin & ~r.features
    mouth = r.mouth | r.lips
    if mouth.sum() < 16 or skin.sum() < 16:
        return 0.0
    k = 2 * max(1, int(round(0.02 * r.eye_d))) + 1
    dark = cv2.erode((L < 0.35 * np.median(L[skin])).astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    return float(dark[mouth].mean())


def skin_hue_blotches(img: np.ndarray, r) -> float:
    """Colour blotches on the skin: the mean CIE ab distance of the skin's colour (Gaussian-smoothed
    at 0.03 eye distances: patches, not pixel noise) from the skin's median colour, over the skin
    less its features and a 0.05 eye-distance rim. The photo's own (cheeks redder than the
    forehead) is the floor; a palette that lays yellow and blue patches over the skin adds to it,
    a brush texture in the lightness does not."""
    lab = _cielab(img)
    s = max(1.0, 0.03 * r.eye_d)
    ab = np.dstack([cv2.GaussianBlur(lab[..., c], (0, 0), s) for c in (1, 2)])
    skin = _inner(r.skin & ~r.features, r.eye_d, 0.05)
    if skin.sum() < 16:
        return 0.0
    return float(np.linalg.norm(ab[skin] - np.median(ab[skin], 0), axis=1).mean())


def feature_third_hue(styled: np.ndarray, photo: np.ndarray, network: np.ndarray, r) -> float:
    """How far the brows' colour left both the photo's and the style's: the CIE ab distance of the
    styled brows' mean colour from the segment between the photo's brows' mean colour and the
    style network's own (its raw output's) there. 0 when a brow is the photo's hue, the
    palette's, or a mix; a blue-grey sepia brow reads as a third hue."""
    m = r.brows & r.face
    if m.sum() < 16:
        return 0.0
    p, q, x = (_cielab(im)[m][:, 1:].mean(0) for im in (photo, network, styled))
    t = float(np.clip(np.dot(x - p, q - p) / max(float(np.dot(q - p, q - p)), 1e-6), 0.0, 1.0))
    return float(np.linalg.norm(x - (p + t * (q - p))))


UNDER_EYE_DARK = 10.0   # CIE L below the skin's median: a dark patch


def under_eye_dark_share(img: np.ndarray, r) -> float:
    """Share of the skin under the eyes (0.05-0.35 eye distances from the eye contours: past the
    lower lid's line, below the eyes' middle) more than UNDER_EYE_DARK CIE L darker than the
    skin's median: the photo's own dark circles give the floor; a flat style that puts them on
    its shadow tone draws them as one dark patch."""
    L = _cielab(img)[..., 0]
    skin = r.skin & ~r.features
    dist = cv2.distanceTransform((~r.eyes).astype(np.uint8), cv2.DIST_L2, 3)
    ys = np.nonzero(r.eyes)[0]
    below = np.broadcast_to(np.arange(img.shape[0])[:, None] > (np.median(ys) if ys.size else 0), img.shape[:2])
    under = r.skin & (dist > 0.05 * r.eye_d) & (dist <= 0.35 * r.eye_d) & below
    if under.sum() < 16 or skin.sum() < 16:
        return 0.0
    return float((L[under] < np.median(L[skin]) - UNDER_EYE_DARK).mean())


LOOK_DARK_CIRCLES = 0.75   # the under-eye figure's view: the band under the eyes at this x its linear light


def _dark_circles(img: np.ndarray, r) -> np.ndarray:
    """The view with dark circles: the skin 0.05-0.35 eye distances under the eyes (soft-edged)
    at LOOK_DARK_CIRCLES of its linear light (the astronaut has none; Obama's made Cartoon's patch)."""
    dist = cv2.distanceTransform((~r.eyes).astype(np.uint8), cv2.DIST_L2, 3)
    ys = np.nonzero(r.eyes)[0]
    below = np.arange(img.shape[0])[:, None] > np.median(ys)
    band = (r.skin & (dist <= 0.35 * r.eye_d) & below).astype(np.float32)
    band = cv2.GaussianBlur(band, (0, 0), 0.05 * r.eye_d)[..., None]
    lin = (img.astype(np.float32) / 255.0) ** 2.2
    lin = lin * (1.0 - (1.0 - LOOK_DARK_CIRCLES) * band)
    return np.clip(255.0 * lin ** (1 / 2.2) + 0.5, 0, 255).astype(np.uint8)


def astronaut_view(landmarker=None):
    """(the astronaut's head crop at STYLE_FACE_SIZE as the texture pipeline styles it, its 468
    landmarks (468, 2)); scikit-image's public-domain photo."""
    from skimage import data

    from magic_mirror_addon.caricature_texture.pipeline import STYLE_FACE_SIZE, head_box
    from magic_mirror_addon.face import FaceLandmarker

    landmarker = landmarker or FaceLandmarker()
    src = data.astronaut()
    x0, y0, x1, y1 = head_box(landmarker.detect(src, refine=True)[0].landmarks, src.shape[1], src.shape[0])
    img = cv2.resize(src[y0:y1, x0:x1], (STYLE_FACE_SIZE, STYLE_FACE_SIZE), interpolation=cv2.INTER_CUBIC)
    return img, landmarker.detect(img, refine=True)[0].landmarks[:, :2]


def view_looks() -> list[Row]:
    """The look_* rows: every style on the astronaut's view (and on it with dark circles), each
    figure beside the photo's own."""
    from magic_mirror_addon.caricature_texture import stylize as st
    from magic_mirror_addon.caricature_texture.regions import face_regions
    from magic_mirror_addon.face import FaceLandmarker

    print("[bench texture] looks on the astronaut's view", file=sys.stderr, flush=True)
    landmarker = FaceLandmarker()
    img, lm = astronaut_view(landmarker)
    r = face_regions(img.shape, lm)
    circles = _dark_circles(img, r)
    lm_c = landmarker.detect(circles, refine=True)[0].landmarks[:, :2]
    rc = face_regions(circles.shape, lm_c)
    from magic_mirror_addon.caricature_texture.learned import learned_styles, run_style_network

    rows = {"distance": [], "hue": [], "third": [], "hair": [], "mouth": [], "under_eye": []}
    floor = {"distance": 0.0, "hair": hair_stripes(img, r), "mouth": mouth_dark_blobs(img, r),
             "under_eye": under_eye_dark_share(circles, rc), "hue": skin_hue_blotches(img, r)}
    learned = learned_styles()
    for name in st.available_styles():
        if name == "photo":
            continue
        out = st.stylize(img, name, landmarks=lm)
        rows["hue"].append(Row(f"look_skin_hue_blotches_{name}", skin_hue_blotches(out, r), "ab",
                               f"photo {floor['hue']:.2f}: the skin's colour patches (mean CIE ab from its median)"))
        if name in learned:
            raw = run_style_network(img, learned[name][2], lm, features=False)
            rows["third"].append(Row(f"look_brow_third_hue_{name}", feature_third_hue(out, img, raw, r), "ab",
                                     "floor: 0 (the photo's or the network's brow colour, or a mix)"))
        out_c = st.stylize(circles, name, landmarks=lm_c)
        rows["distance"].append(Row(f"look_distance_{name}", style_distance(out, img, r), "delta-E",
                                    "floor: the photo 0; mean CIE76 over the skin of the view"))
        rows["hair"].append(Row(f"look_hair_stripes_{name}", hair_stripes(out, r), "L",
                                f"photo {floor['hair']:.2f}: stroke-sized lightness contrast on the hair"))
        rows["mouth"].append(Row(f"look_mouth_blobs_{name}", mouth_dark_blobs(out, r), "share",
                                 f"photo {floor['mouth']:.3f}: the mouth in dark blobs"))
        rows["under_eye"].append(Row(f"look_under_eye_dark_{name}", under_eye_dark_share(out_c, rc), "share",
                                     f"photo {floor['under_eye']:.3f} (dark circles x{LOOK_DARK_CIRCLES}): under-eye skin "
                                     f"{UNDER_EYE_DARK:.0f} L darker than the skin's median"))
    return [r_ for k in rows for r_ in rows[k]]
