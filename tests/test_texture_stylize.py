"""Per-view stylizers (caricature_texture/stylize.py), the person mask (texture/segment.py) and the
caricature texture of a small real enrollment (caricature_texture/pipeline.py, the `texture` CLI), on the
scikit-image astronaut (public domain) and on small renders made with the engine's rasterizer."""

from __future__ import annotations

import numpy as np
import pytest

from magic_mirror_addon.caricature_texture import stylize as st


@pytest.fixture(scope="module")
def photo():
    import cv2
    from skimage import data

    return cv2.resize(data.astronaut(), (384, 384), interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize("name", ["cartoon", "oil", "pencil", "watercolour"])
def test_builtin_styles_keep_the_geometry(photo, name):
    """Every built-in style changes the look but stays aligned with the photo, as the own-images
    check measures it (the phase-correlation estimate is within its 2 % limit: under 1.5 px for
    the colour styles, up to ~7 px of estimation noise on the tone-inverted pencil sketch; the
    structure correlates), so that check accepts it; strength 0 is the photo."""
    out = st.stylize(photo, name)
    assert out.shape == photo.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - photo.astype(int)).mean() > 5
    dx, dy, corr = st.alignment(photo, out)
    limit = 1.5 if name != "pencil" else st.MAX_SHIFT_FRACTION * np.hypot(*photo.shape[:2])
    assert np.hypot(dx, dy) < limit and corr > st.MIN_EDGE_CORRELATION
    np.testing.assert_array_equal(st.stylize(photo, name, strength=0.0), photo)
    half = st.stylize(photo, name, strength=0.5).astype(int)
    assert np.abs(half - (photo.astype(int) + out.astype(int)) / 2).max() <= 1


def test_style_parameters_and_errors(photo):
    import cv2

    def near_three_tones(img):
        """Share of pixels within 10 of the picture's 3 commonest lightness values (15 apart)."""
        L = cv2.cvtColor(img, cv2.COLOR_RGB2LAB)[..., 0].astype(float)
        counts = np.bincount(L.astype(int).ravel(), minlength=256)
        peaks = []
        for v in np.argsort(counts)[::-1]:
            if all(abs(v - p) >= 15 for p in peaks):
                peaks.append(v)
            if len(peaks) == 3:
                break
        return (np.abs(L[..., None] - np.array(peaks, float)).min(-1) < 10).mean()

    # lightness in 3 flat steps over the picture's own range (chroma stays smooth: no posterized
    # colour patches); edges antialiased
    assert near_three_tones(st.stylize(photo, "cartoon", levels=3, line_strength=0.0)) > 0.8
    assert near_three_tones(st.stylize(photo, "cartoon", levels=12, line_strength=0.0)) < 0.7
    with pytest.raises(st.StyleError, match="no parameter"):
        st.stylize(photo, "cartoon", brush=2)
    with pytest.raises(st.StyleError, match="unknown style"):
        st.stylize(photo, "anime")


def test_own_images_are_checked(photo):
    """Own stylized views: the right count, size (or aspect ratio) and alignment, else a clear error."""
    import cv2

    views = [photo, np.ascontiguousarray(photo[:, ::-1])]
    good = [st.stylize(v, "oil") for v in views]
    out = st.check_own_images(views, [good[0], cv2.resize(good[1], (768, 768))])
    assert out[1].shape == photo.shape
    with pytest.raises(st.StyleError, match="one stylized image per"):
        st.check_own_images(views, good[:1])
    with pytest.raises(st.StyleError, match="aspect ratio"):
        st.check_own_images(views, [good[0], good[1][:300]])
    shifted = np.roll(good[1], 30, axis=1)
    with pytest.raises(st.StyleError, match="shifted"):
        st.check_own_images(views, [good[0], shifted])
    with pytest.raises(st.StyleError, match="line up|shifted"):
        st.check_own_images(views, [good[1], good[0]])  # swapped order


def test_reference_style_moves_colours_and_picks_a_style(photo):
    """A bluish pencil drawing as the reference: the views' Lab statistics move to it and the
    nearest built-in style is the pencil."""
    import cv2

    ref = st.pencil(cv2.flip(photo, 1)).astype(np.float32)
    ref = np.clip(ref * np.array([0.8, 0.9, 1.1]), 0, 255).astype(np.uint8)
    out, info = st.reference_style([photo], ref)
    assert info["style"] == "pencil"
    mean_out = st.lab_statistics(out)[0]
    mean_ref = st.lab_statistics([ref])[0]
    mean_in = st.lab_statistics([photo])[0]
    assert np.linalg.norm(mean_out - mean_ref) < 0.5 * np.linalg.norm(mean_in - mean_ref)


def test_person_mask(photo):
    """MediaPipe selfie segmentation through cv2.dnn: the astronaut is a person, a flat grey
    picture is not."""
    from magic_mirror_addon.texture.segment import person_mask

    m = person_mask(photo)
    assert m.shape == photo.shape[:2] and 0.4 < m.mean() < 0.8
    assert m[60:130, 130:210].mean() > 0.95  # her face
    assert person_mask(np.full_like(photo, 128)).mean() < 0.05


# ------------------------------------------------------------------------- caricature texture ----

@pytest.fixture(scope="module")
def enrollment_dir(tmp_path_factory):
    from magic_mirror_addon.head import load_head
    from texture_helpers import make_enrollment

    return make_enrollment(tmp_path_factory.mktemp("enrollments") / "Cara", load_head(), yaws=(0.0, -35.0, 35.0))


def test_texture_cli_fuses_the_enrollment(enrollment_dir, tmp_path):
    """`texture --style photo` on an enrollment rendered from a known texture gives that texture
    back on the face; a style changes it; the file is written where asked."""
    import cv2

    from magic_mirror_addon.cli import main
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.texture.fill import TextureGeometry, face_texels
    from texture_helpers import symmetric_texture

    out = tmp_path / "photo.png"
    assert main(["texture", "--subject", str(enrollment_dir), "--style", "photo", "--size", "512", "-o", str(out)]) == 0
    tex = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    truth, _ = symmetric_texture(load_head(), 512)
    face = face_texels(TextureGeometry.from_head(load_head()), 512)
    err = np.abs(tex.astype(float) - truth.astype(float))[face].mean()
    assert err < 20.0, err
    assert main(["texture", "--subject", str(enrollment_dir), "--style", "cartoon", "--size", "512"]) == 0
    cartoon = cv2.imread(str(enrollment_dir / "caricature_cartoon.png"))
    assert cartoon.shape == (512, 512, 3)
    assert np.abs(cartoon.astype(float) - cv2.imread(str(out)).astype(float))[face].mean() > 5
    # a second run of a style goes to a new file; the first stays as it was
    first = (enrollment_dir / "caricature_cartoon.png").read_bytes()
    assert main(["texture", "--subject", str(enrollment_dir), "--style", "cartoon", "--size", "512",
                 "--param", "levels=3"]) == 0
    assert (enrollment_dir / "caricature_cartoon.png").read_bytes() == first
    assert (enrollment_dir / "caricature_cartoon_2.png").is_file()


def test_texture_errors(enrollment_dir, tmp_path, capsys):
    from magic_mirror_addon.cli import main

    assert main(["texture", "--subject", str(tmp_path), "--style", "cartoon"]) == 1
    assert "enrollment" in capsys.readouterr().err
    view = enrollment_dir / "views" / "view_00.png"
    assert main(["texture", "--subject", str(enrollment_dir), "--images", str(view), "--size", "512"]) == 1
    assert "one stylized image per" in capsys.readouterr().err
    assert main(["texture", "--subject", str(enrollment_dir), "--style", "reference", "--size", "512"]) == 1
    assert "reference image" in capsys.readouterr().err


def test_learned_styles_run_in_cv2_dnn(photo):
    """The bundled learned styles load from models/styles/ and run through cv2.dnn, pixel-aligned."""
    styles = st.available_styles()
    learned = [n for n in styles if n not in st.BUILTIN_STYLES]
    assert {"ink", "comic"} <= set(learned)
    for name in ("ink", "comic"):
        out = st.stylize(photo, name)
        assert out.shape == photo.shape and np.abs(out.astype(int) - photo.astype(int)).mean() > 10
        dx, dy, corr = st.alignment(photo, out)
        assert np.hypot(dx, dy) < 2.0 and corr > st.MIN_EDGE_CORRELATION


def test_a_style_looks_the_same_on_a_small_face_as_on_a_full_frame_one():
    """A view's head is stylized at one size: a face filling 1/16 of a frame gets the strokes of the
    same face filling the frame (measured: 4.2 levels mean difference, against 21.7 when the
    whole small frame is stylized), and pixels outside the head's box keep the photo."""
    import cv2
    from skimage import data

    from magic_mirror_addon.caricature_texture import stylize as st
    from magic_mirror_addon.caricature_texture.pipeline import stylize_head

    face = data.astronaut()[20:276, 110:366]
    full = st.stylize(cv2.resize(face, (512, 512), interpolation=cv2.INTER_CUBIC), "cartoon", 1.0)
    canvas = np.full((512, 512, 3), 128, np.uint8)
    canvas[192:320, 192:320] = cv2.resize(face, (128, 128), interpolation=cv2.INTER_AREA)
    box = (192, 192, 320, 320)

    def head_at_full_size(img):
        return cv2.resize(img[192:320, 192:320], (512, 512), interpolation=cv2.INTER_CUBIC).astype(np.float64)

    expected = cv2.resize(cv2.resize(full, (128, 128), interpolation=cv2.INTER_AREA), (512, 512),
                          interpolation=cv2.INTER_CUBIC).astype(np.float64)
    framed = stylize_head(canvas, "cartoon", 1.0, box)
    whole = st.stylize(canvas, "cartoon", 1.0)
    framed_err = np.abs(head_at_full_size(framed) - expected).mean()
    whole_err = np.abs(head_at_full_size(whole) - expected).mean()
    assert framed_err < 8.0 and framed_err < 0.5 * whole_err
    outside = np.ones(canvas.shape[:2], bool)
    outside[192:320, 192:320] = False
    assert np.array_equal(framed[outside], canvas[outside])


def _face_mask(img, lm):
    import cv2

    from magic_mirror_addon.head.landmark_groups import FACE_OVAL

    m = np.zeros(img.shape[:2], np.uint8)
    cv2.fillPoly(m, [np.rint(lm[list(FACE_OVAL)]).astype(np.int32)], 1)
    return m > 0


@pytest.mark.parametrize("size,face_fraction", [(768, 0.2), (1024, 0.6)])
def test_every_style_is_clean_on_small_and_large_faces(landmarker, size, face_fraction):
    """The astronaut with her face a fifth of the frame, and filling most of it: every style's
    stylized view (the texture pipeline's head crop, stylize_head) has no more small isolated dark
    flecks on the face than 1.0 per 10k face pixels (the bench's speckle count, on the view; one
    fleck is 0.27 on the small face). Measured: at most 0.27 (pencil, small face), photo 0.
    Without the fleck clean-up (``clean=False``) every style is clean by construction (at most
    0.82, oil and cartoon on the small face; pencil 0.27, watercolour 0.00: with cv2.stylization it drew some
    of the small face's pores, 1.36, and needed the clean-up)."""
    import cv2
    from skimage import data

    from magic_mirror_addon.caricature_texture.pipeline import head_box, stylize_head
    from magic_mirror_dev.bench.texture import speckles

    src = data.astronaut()
    lm0 = landmarker.detect(src, refine=True)[0].landmarks[:, :2]
    width0 = float(np.ptp(lm0[:, 0]))
    scale = face_fraction * size / width0
    M = np.float32([[scale, 0, size / 2 - scale * lm0[:, 0].mean()], [0, scale, size / 2 - scale * lm0[:, 1].mean()]])
    img = cv2.warpAffine(src, M, (size, size), flags=cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC,
                         borderMode=cv2.BORDER_REFLECT)
    lm = landmarker.detect(img, refine=True)[0].landmarks[:, :2]
    face = _face_mask(img, lm)
    box = head_box(lm, size, size)
    base = speckles(img, face)
    counts = {name: speckles(stylize_head(img, name, 1.0, box, lm), face) for name in st.available_styles()}
    raw = {name: speckles(stylize_head(img, name, 1.0, box, lm, clean=False), face) for name in st.available_styles()}
    print({"photo view": round(base, 2), **{k: round(v, 2) for k, v in counts.items()}})
    print("without the fleck clean-up", {k: round(v, 2) for k, v in raw.items()})
    # the photo's own view has ~0 flecks here, so 1.5x of it is no figure: the absolute 1.0 holds for
    # every style (the relative target is the bench's, on textures, where the photo has some)
    bad = {k: v for k, v in counts.items() if k != "photo" and v > (min(1.0, 1.5 * base) if base > 0.3 else 1.0)}
    assert not bad, (base, bad)
    by_construction = {k: v for k, v in raw.items() if v > 1.0}
    assert not by_construction, by_construction


def test_toon_is_flat_with_ink_along_the_features(enrollment_dir):
    """The face-aware style: flat tones (few distinct lightness values on the skin) and ink lines on
    the texture where the mesh's mouth, brows and lids are (dark there, not elsewhere)."""
    import cv2

    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.caricature_texture.pipeline import build_caricature_texture
    from magic_mirror_addon.texture.fill import TextureGeometry, face_texels

    head = load_head()
    size = 512
    toon = build_caricature_texture(enrollment_dir, "toon", 1.0, size=size, head=head).texture
    plain = build_caricature_texture(enrollment_dir, "photo", 1.0, size=size, head=head).texture
    tri_uv = head.triangle_uv[head.landmark_triangles]
    uv = np.einsum("lk,lkc->lc", head.landmark_barycentrics, head.uv[tri_uv])
    px = np.stack([uv[:, 0] * size - 0.5, (1 - uv[:, 1]) * size - 0.5], 1)
    grey = lambda t: cv2.cvtColor(t, cv2.COLOR_RGB2GRAY).astype(float)
    ink = np.zeros((size, size), np.uint8)
    for ids in ((78, 82, 13, 312, 308), (70, 63, 105, 66, 107), (300, 293, 334, 296, 336)):
        cv2.polylines(ink, [np.rint(px[list(ids)]).astype(np.int32)], False, 1, 1)
    on = ink > 0
    assert grey(toon)[on].mean() < 0.6 * grey(plain)[on].mean()          # ink on the features
    face = face_texels(TextureGeometry.from_head(head), size)
    away = face & (cv2.dilate(ink, np.ones((25, 25), np.uint8)) == 0)
    assert np.percentile(grey(toon)[away], 5) > 0.5 * np.median(grey(plain)[away])   # no ink elsewhere


@pytest.fixture(scope="module")
def astronaut_view(landmarker):
    """The astronaut's head crop at 512 (as the texture pipeline styles it) and her 468 landmarks."""
    import cv2
    from skimage import data

    from magic_mirror_addon.caricature_texture.pipeline import head_box

    src = data.astronaut()
    x0, y0, x1, y1 = head_box(landmarker.detect(src, refine=True)[0].landmarks, src.shape[1], src.shape[0])
    img = cv2.resize(src[y0:y1, x0:x1], (512, 512), interpolation=cv2.INTER_CUBIC)
    return img, landmarker.detect(img, refine=True)[0].landmarks[:, :2]


def _lab(img):
    import cv2

    return cv2.cvtColor(img, cv2.COLOR_RGB2LAB).astype(np.float64)


def _dark_lines(img, mask, eye_d: float, levels: float = 12.0) -> np.ndarray:
    """``mask`` pixels in long dark lines: ``levels`` (Lab L) darker than their 21-pixel median, in
    8-connected pieces at least a quarter of the eye-corner distance long."""
    import cv2

    L = cv2.cvtColor(img, cv2.COLOR_RGB2LAB)[..., 0]
    dark = ((L.astype(np.float64) < cv2.medianBlur(L, 21).astype(np.float64) - levels) & mask).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    long_ = np.zeros(n, bool)
    long_[1:] = np.maximum(stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT]) >= 0.25 * eye_d
    return long_[lab]


def _streaks(img, photo, mask, eye_d: float) -> float:
    """Share of ``mask`` pixels in long dark lines that the photo has not (its lines found with the
    threshold scaled by its lightness spread over the style's, as keep_features brings the photo's
    lightness to the style's range; grown 3 px): the lines a style drew itself."""
    import cv2

    spread = lambda x: float(_lab(x)[..., 0][mask].std())
    lines = _dark_lines(photo, mask, eye_d, 12.0 * spread(photo) / max(spread(img), 1e-3))
    near = cv2.dilate(lines.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    return float((_dark_lines(img, mask, eye_d) & ~near)[mask].mean())


def test_learned_styles_keep_the_skin_colour_and_draw_no_streaks(astronaut_view):
    """A learned style on the face: the skin's mean colour (Lab a, b) within 4 of the photo's and its
    mean lightness within 6 (0-255 L: a pale style must not make a dark-skinned face pale), and
    on the skin below the eyes away from the features (regions.face_regions) at most 4 % of the
    pixels in long dark lines the photo has not, and at most half the network's own output's
    (``features=False``: the floor; its streaks beside the nose and down from the eyes), which
    also tints the skin."""
    import cv2

    from magic_mirror_addon.caricature_texture.learned import learned_styles, run_style_network
    from magic_mirror_addon.caricature_texture.regions import face_regions

    img, lm = astronaut_view
    r = face_regions(img.shape, lm)
    k = 2 * int(0.05 * r.eye_d) + 1   # off the oval's edge, where a 21-pixel median is half hair
    skin = cv2.erode((r.skin & ~r.features).astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    k = 2 * int(0.15 * r.eye_d) + 1   # off the face's outline, which a style may ink
    inner = cv2.erode(r.face.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    cheeks = skin & inner & (np.arange(img.shape[0])[:, None] > lm[[33, 263], 1].mean())   # below the eyes, beside the nose
    smooth = cv2.bilateralFilter(img, d=9, sigmaColor=30, sigmaSpace=7)
    ref = _lab(smooth)
    for name, (_, _, path) in learned_styles().items():
        ours, raw = st.stylize(img, name, landmarks=lm), run_style_network(img, path, lm, features=False)
        tint = {k: float(np.linalg.norm(_lab(x)[skin][:, 1:].mean(0) - ref[skin][:, 1:].mean(0)))
                for k, x in (("ours", ours), ("raw", raw))}
        streak = {k: _streaks(x, smooth, cheeks, r.eye_d) for k, x in (("ours", ours), ("raw", raw))}
        print(name, "skin tint", {k: round(v, 1) for k, v in tint.items()}, "streak share", {k: round(v, 3) for k, v in streak.items()})
        light = {k: float(_lab(x)[skin][:, 0].mean() - ref[skin][:, 0].mean()) for k, x in (("ours", ours), ("raw", raw))}
        print(name, "skin lightness against the photo's", {k: round(v, 1) for k, v in light.items()})
        assert tint["ours"] <= 4.0 and abs(light["ours"]) <= 6.0, (name, tint, light)
        assert streak["ours"] <= 0.04 and streak["ours"] <= 0.5 * streak["raw"], (name, streak)


def test_cartoon_inks_the_features_only_and_toon_and_cartoon_keep_the_hair_flat(astronaut_view):
    """Cartoon with the view's landmarks: no ink on the skin away from the features (without them
    its ink ridges drew the nose-to-mouth folds and the shading beside the nose), ink still on the
    eyes, brows and mouth; Cartoon and Toon give the hair one tone (its lightness spread a
    fraction of what the tone steps made of it: the scalp's stripes)."""
    import cv2

    from magic_mirror_addon.caricature_texture.regions import face_regions

    img, lm = astronaut_view
    r = face_regions(img.shape, lm)
    L = lambda m, **kw: _lab(st.stylize(img, "cartoon", landmarks=m, **kw))[..., 0]
    ink = {k: L(m, line_strength=0.0) - L(m) > 25 for k, m in (("ours", lm), ("none", None))}   # the lines alone
    away = r.skin & ~(cv2.dilate(r.features.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0)   # off the lines' soft edges
    print("cartoon ink on the skin away from the features", {k: round(float(v[away].mean()), 4) for k, v in ink.items()},
          "on the features", round(float(ink["ours"][r.features].mean()), 3))
    assert ink["ours"][away].mean() < min(0.005, 0.05 * ink["none"][away].mean())
    assert ink["ours"][r.features & r.face].mean() > 0.05
    hair = r.hair & (r.hair_weight > 0.99) & r.hair_band
    for name in ("cartoon", "toon"):
        spread = {k: float(_lab(st.stylize(img, name, landmarks=m))[..., 0][hair].std()) for k, m in (("ours", lm), ("none", None))}
        print(name, "hair lightness spread", {k: round(v, 1) for k, v in spread.items()})
        assert spread["ours"] < 0.3 * spread["none"], (name, spread)


def test_pencil_draws_dark_and_light_skin_alike_on_paper(astronaut_view):
    """Pencil Sketch tones relative to the face's own median: the astronaut and the same view with
    a fifth of its light (a dark-skinned face, same shading in stops) both get light paper skin
    (median tone >= 200 of 255, within 6 levels of each other), graphite that follows the photo's
    shading (the skin's tone correlates with its lightness: not inverted) and dark lines on the
    features. Printed beside cv2.pencilSketch's (the old style's filter) on the same views."""
    import cv2

    from magic_mirror_addon.caricature_texture.regions import face_regions

    img, lm = astronaut_view
    dark_img = np.clip(255 * (0.2 * (img / 255.0) ** 2.2) ** (1 / 2.2), 0, 255).astype(np.uint8)
    r = face_regions(img.shape, lm)
    skin = r.skin & ~r.features
    def figures(out, src):
        g, L = out[..., 0].astype(np.float64), _lab(src)[..., 0]
        med = float(np.median(g[skin]))
        return {"skin": round(med, 1), "corr": round(float(np.corrcoef(g[skin], L[skin])[0, 1]), 2),
                "lines": round(float((g[r.features & r.face] < med - 60).mean()), 3)}
    old = lambda x: cv2.pencilSketch(cv2.cvtColor(x, cv2.COLOR_RGB2BGR), sigma_s=30, sigma_r=0.08, shade_factor=0.04)[0][..., None]
    ours = {k: figures(st.stylize(x, "pencil", landmarks=lm), x) for k, x in (("light", img), ("dark", dark_img))}
    floor = {k: figures(old(x), x) for k, x in (("light", img), ("dark", dark_img))}
    print("pencil", ours, "cv2.pencilSketch", floor)
    for k in ("light", "dark"):
        assert ours[k]["skin"] >= 200 and ours[k]["corr"] > 0.5 and ours[k]["lines"] > 0.03, (k, ours[k])
    assert abs(ours["light"]["skin"] - ours["dark"]["skin"]) <= 6, ours


def test_learned_styles_keep_their_strokes_and_calm_the_hair(astronaut_view):
    """A learned style keeps its own strokes and palette on the skin (only the skin's mean colour
    and lightness are the photo's): its mean delta-E from the photo over the skin (``bench
    texture``'s style_distance) at least 9.5 and at least 0.2x the network's alone
    (``features=False``; measured 10.6-12.6, 0.27-0.51x, since the skin's colour play is
    soft-limited (SKIN_HUE_SPREAD; 13.7-25.0 with the palettes' blotches); the photo's own colours
    per pixel gave 7.2-9.5: every style looked like the photo), and on the hair (her fringe too) its
    stroke-sized stripes (hair_stripes) no stronger than the photo's strands and at most 0.5x the
    network's (measured 0.5-1.4 against the photo's 6.9, 0.10-0.14x; before 3.4-9.0, 0.69-0.78x:
    the stripes on the astronaut's scalp)."""
    from magic_mirror_addon.caricature_texture.learned import learned_styles, run_style_network
    from magic_mirror_addon.caricature_texture.regions import face_regions
    from magic_mirror_dev.bench.texture import hair_stripes, style_distance

    img, lm = astronaut_view
    r = face_regions(img.shape, lm)
    floor = hair_stripes(img, r)
    for name, (_, _, path) in learned_styles().items():
        ours, raw = st.stylize(img, name, landmarks=lm), run_style_network(img, path, lm, features=False)
        dist = {k: style_distance(x, img, r) for k, x in (("ours", ours), ("raw", raw))}
        hair = {k: hair_stripes(x, r) for k, x in (("ours", ours), ("raw", raw))}
        print(name, "distance from the photo", {k: round(v, 1) for k, v in dist.items()},
              "hair stripes", {k: round(v, 2) for k, v in hair.items()}, "photo", round(floor, 2))
        assert dist["ours"] >= 9.5 and dist["ours"] >= 0.2 * dist["raw"], (name, dist)
        assert hair["ours"] <= floor and hair["ours"] <= 0.5 * hair["raw"], (name, hair, floor)


def test_cartoon_draws_the_mouth_in_lines_and_no_under_eye_patch(landmarker, astronaut_view):
    """Cartoon's mouth: lines, not blobs (the share of the mouth in dark blobs, bench texture's
    mouth_dark_blobs, within 0.03 of the photo's; measured 0.000 against the photo's 0.000, and
    0.116 when its ink filled the teeth's gaps); and on the astronaut with dark circles (the skin
    under her eyes at 0.75x its light, as Obama's) the under-eye skin is not one dark patch: the
    share of it 10 L darker than the skin's median at most half the photo's (measured 0.011
    against 0.271; 0.231 when the skin's shadow floor left out the skin round the eyes); nor on
    her own view without dark circles (at most half the photo's: measured 0.017 against 0.227;
    0.332 when the under-eye skin's floor was the skin's SKIN_SHADOW step, not its median's)."""
    from magic_mirror_addon.caricature_texture.regions import face_regions
    from magic_mirror_dev.bench.texture import _dark_circles, mouth_dark_blobs, under_eye_dark_share

    img, lm = astronaut_view
    r = face_regions(img.shape, lm)
    mouth = {k: mouth_dark_blobs(x, r) for k, x in (("cartoon", st.stylize(img, "cartoon", landmarks=lm)), ("photo", img))}
    circles = _dark_circles(img, r)
    lc = landmarker.detect(circles, refine=True)[0].landmarks[:, :2]
    rc = face_regions(circles.shape, lc)
    under = {k: under_eye_dark_share(x, rc) for k, x in (("cartoon", st.stylize(circles, "cartoon", landmarks=lc)), ("photo", circles))}
    plain = {k: under_eye_dark_share(x, r) for k, x in (("cartoon", st.stylize(img, "cartoon", landmarks=lm)), ("photo", img))}
    print("mouth dark blobs", {k: round(v, 3) for k, v in mouth.items()}, "under-eye dark share", {k: round(v, 3) for k, v in under.items()},
          "without dark circles", {k: round(v, 3) for k, v in plain.items()})
    assert mouth["cartoon"] <= mouth["photo"] + 0.03, mouth
    assert under["photo"] > 0.1 and under["cartoon"] <= 0.5 * under["photo"], under
    assert plain["photo"] > 0.1 and plain["cartoon"] <= 0.5 * plain["photo"], plain


def test_learned_styles_paint_no_hue_blotches_and_no_third_hue_on_the_brows(astronaut_view):
    """A learned style's skin has brush texture, not patches of another hue: its hue blotches
    (``bench texture``'s skin_hue_blotches, mean CIE ab from the skin's median colour) at most
    1.5x the photo's (measured 1.8-4.5 against the photo's 3.8; the palettes' play gave 4.2-17.4,
    Warm Paint's yellow and blue cheeks 17.4); and the brows keep the photo's hue, the style's or a
    mix (feature_third_hue at most 1.0 CIE ab; measured 0.06-0.56, before 0.94-2.74: the style's
    play about its skin mean laid on the photo's brows drew them blue-grey in sepia)."""
    from magic_mirror_addon.caricature_texture.learned import learned_styles, run_style_network
    from magic_mirror_addon.caricature_texture.regions import face_regions
    from magic_mirror_dev.bench.texture import feature_third_hue, skin_hue_blotches

    img, lm = astronaut_view
    r = face_regions(img.shape, lm)
    floor = skin_hue_blotches(img, r)
    for name, (_, _, path) in learned_styles().items():
        ours, raw = st.stylize(img, name, landmarks=lm), run_style_network(img, path, lm, features=False)
        hue, third = skin_hue_blotches(ours, r), feature_third_hue(ours, img, raw, r)
        print(name, "skin hue blotches", round(hue, 2), "photo", round(floor, 2), "raw", round(skin_hue_blotches(raw, r), 2),
              "brows' third hue", round(third, 2))
        assert hue <= 1.5 * floor, (name, hue, floor)
        assert third <= 1.0, (name, third)
