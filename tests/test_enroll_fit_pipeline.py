"""End-to-end enrollment on small Blender renders made by the project (tools/blender_render.py via
magic_mirror_dev/subjects.py; cached in models/cache/enroll_tests/, rendered when absent), and the bad
inputs: no face, corrupt file, duplicate, different person, single photo, failure and
cancel leave no folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from magic_mirror_addon.enroll import EnrollmentCancelled, EnrollmentError, load_enrollment, run_enrollment
from magic_mirror_addon.paths import CACHE_DIR

SIZE = 384
VIEWS_A = [(0.0, 0.0), (-30.0, 0.0), (30.0, 0.0)]


@pytest.fixture(scope="session")
def head():
    from magic_mirror_addon.head import load_head
    return load_head()


@pytest.fixture(scope="session")
def renders(head, landmarker):
    """Subject A from 3 views, subject B (a clearly different identity) from the front."""
    from magic_mirror_dev.subjects import render_subject

    cache = CACHE_DIR / "enroll_tests"
    gt_a, paths_a, _ = render_subject(head, 7, size=SIZE, samples=8, views=VIEWS_A, cache_dir=cache,
                                      texture_size=512, landmarker=landmarker)
    gt_b, paths_b, _ = render_subject(head, 8, size=SIZE, samples=8, views=[(15.0, 0.0)], cache_dir=cache,
                                      sigma=3.0, texture_size=512, landmarker=landmarker)
    return {"a": paths_a, "gt_a": gt_a, "b": paths_b[0]}


@pytest.fixture(scope="session")
def bad_files(tmp_path_factory):
    from PIL import Image
    from skimage import data

    d = tmp_path_factory.mktemp("bad")
    noface = d / "no_face.png"
    Image.fromarray(data.astronaut()[330:512, 300:512]).save(noface)   # suit and flag, no face
    corrupt = d / "corrupt.jpg"
    corrupt.write_bytes(b"\xff\xd8\xff\xe0 this is not really a JPEG")
    return noface, corrupt


def _entry(report, name):
    return next(v for v in report["views"] if v["source"] == name)


def test_end_to_end_three_views_with_bad_inputs(tmp_path, head, landmarker, renders, bad_files):
    noface, corrupt = bad_files
    dup = tmp_path / "copy_of_front.png"
    shutil.copy(renders["a"][0], dup)
    progress = []
    out = tmp_path / "subject"
    e = run_enrollment(renders["a"] + [noface, corrupt, dup], out, head=head, landmarker=landmarker,
                       texture_size=256, on_progress=lambda f, m: progress.append((f, m)))
    V = len(head.vertices)
    # folder and shapes (contract in the team notes)
    assert sorted(p.name for p in out.iterdir()) == ["albedo_texture.png", "enrollment.npz", "photo_texture.png",
                                                     "report.json", "views"]
    # the used views as fitted, for restyling (caricature texture) without the original files
    assert [p.name for p in e.view_paths] == ["view_00.png", "view_01.png", "view_02.png"]
    d = np.load(out / "enrollment.npz")
    assert d["neutral"].shape == (V, 3) and d["neutral"].dtype == np.float32
    assert d["expression_deltas"].shape == (46, V, 3)
    assert list(d["expression_names"]) == list(head.expression_names)
    assert d["identity"].shape == (len(head.identity_sigma),)
    assert d["camera_K"].shape == (3, 3, 3) and d["camera_R"].shape == (3, 3, 3) and d["camera_t"].shape == (3, 3)
    assert d["image_sizes"].tolist() == [[SIZE, SIZE]] * 3
    assert d["sh"].shape == (3, 9, 3)
    loaded = load_enrollment(out)
    assert np.array_equal(loaded.neutral, e.neutral) and len(loaded.cameras) == 3
    # progress goes 0 -> 1, monotonically
    fr = [f for f, _ in progress]
    assert fr[0] == 0.0 and fr[-1] == 1.0 and all(b >= a for a, b in zip(fr, fr[1:]))
    # report: every input named, used or rejected and why, NME, timings
    rep = json.loads((out / "report.json").read_text())
    assert len(rep["views"]) == 6
    for p in renders["a"]:
        v = _entry(rep, p.name)
        assert v["status"] == "used" and 0 < v["reprojection_nme_percent"] < 5
        # the guard holds for the final shape, the lid fit included: never 2 % worse than the coarse fit
        assert v["reprojection_nme_percent"] <= 1.02 * v["coarse_reprojection_nme_percent"] + 0.002, v
    assert 0.0 <= rep["eye_opening_error_px"]["lid_fit_share"] <= 1.0
    assert _entry(rep, "no_face.png")["status"] == "rejected" and "no face" in _entry(rep, "no_face.png")["reason"]
    assert _entry(rep, "corrupt.jpg")["status"] == "rejected" and "unreadable" in _entry(rep, "corrupt.jpg")["reason"]
    d_entry = _entry(rep, "copy_of_front.png")
    assert d_entry["status"] == "rejected" and "duplicate" in d_entry["reason"]
    assert any("same photo" in w for w in rep["warnings"])
    for step in ("detect", "coarse_fit", "refine", "blendshapes", "texture", "write", "total"):
        assert rep["timings_s"][step] >= 0
    assert rep["refined"] and rep["refinement"]["points"] > 100
    # geometry: the reconstruction beats the mean head on this subject (face region, similarity-aligned)
    from magic_mirror_dev.subjects import surface_error_mm
    err = surface_error_mm(head, e.neutral, renders["gt_a"])
    base = surface_error_mm(head, head.vertices, renders["gt_a"])
    assert err < 0.8 * base, (err, base)    # measured 1.29 vs 2.00 mm
    # cameras: yaw order of the three renders recovered (front, subject's right, left)
    from magic_mirror_addon.enroll.fit import camera_yaw_pitch
    yaws = [camera_yaw_pitch(c)[0] for c in e.cameras]
    assert abs(yaws[0]) < 8 and yaws[1] < -20 and yaws[2] > 20


def test_different_person_is_left_out_and_an_expressive_view_kept(tmp_path, head, landmarker, renders, expressive):
    exp = tmp_path / "open_mouth.png"
    shutil.copy(expressive, exp)
    out = tmp_path / "s"
    e = run_enrollment(renders["a"] + [renders["b"], exp], out, head=head, landmarker=landmarker, texture_size=128,
                       refine=False)
    b = _entry(e.report, renders["b"].name)
    assert b["status"] == "rejected" and "different person" in b["reason"], e.report["views"]
    assert all(_entry(e.report, p.name)["status"] == "used" for p in renders["a"])
    x = _entry(e.report, "open_mouth.png")
    assert x["status"] == "used" and any("mouth open" in w for w in x["warnings"]), x
    assert e.report["views_used"] == 4
    assert b["identity_residual_percent"] > 2 * max(_entry(e.report, p.name)["identity_residual_percent"]
                                                    for p in renders["a"])


def test_single_photo_works_and_warns_depth_is_guessed(tmp_path, head, landmarker, renders):
    e = run_enrollment([renders["a"][0]], tmp_path / "one", head=head, landmarker=landmarker, texture_size=128)
    assert any("depth" in w and "guessed" in w for w in e.report["warnings"])
    assert not e.report["refined"]
    assert e.neutral.shape == head.vertices.shape


def test_failing_run_leaves_no_folder_and_names_the_files(tmp_path, head, landmarker, bad_files):
    noface, corrupt = bad_files
    out = tmp_path / "never"
    with pytest.raises(EnrollmentError) as exc:
        run_enrollment([noface, corrupt], out, head=head, landmarker=landmarker)
    msg = str(exc.value)
    assert "no_face.png" in msg and "corrupt.jpg" in msg and "neutral face" in msg
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cancel_leaves_nothing_and_existing_folder_is_kept(tmp_path, head, landmarker, renders):
    out = tmp_path / "cancelled"
    calls = {"n": 0}

    def cancel_after_fit():
        calls["n"] += 1
        return calls["n"] >= 3

    with pytest.raises(EnrollmentCancelled):
        run_enrollment(renders["a"], out, head=head, landmarker=landmarker, should_cancel=cancel_after_fit)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    # an existing non-empty folder is never overwritten without overwrite=True
    keep = tmp_path / "existing"
    keep.mkdir()
    (keep / "mine.txt").write_text("user data")
    with pytest.raises(EnrollmentError, match="overwrite"):
        run_enrollment(renders["a"][:1], keep, head=head, landmarker=landmarker)
    assert (keep / "mine.txt").read_text() == "user data"


@pytest.fixture(scope="session")
def expressive(head, landmarker):
    """Subject A from the front with the jaw open."""
    from magic_mirror_dev.subjects import render_subject

    _, paths, _ = render_subject(head, 7, size=SIZE, samples=8, views=[(0.0, 0.0)], cache_dir=CACHE_DIR / "enroll_tests",
                                 texture_size=512, landmarker=landmarker, expression={"jawOpen": 0.8})
    return paths[0]


def test_expressive_photo_warns(head, landmarker, renders, expressive):
    from magic_mirror_addon.enroll.views import load_photo_views

    views = load_photo_views([renders["a"][0], expressive], landmarker)
    assert views[0].used and not any("mouth open" in w for w in views[0].warnings), views[0].openness
    assert views[1].used and any("mouth open" in w for w in views[1].warnings), views[1].openness


def test_video_views_spread_yaw_and_skip_blurred_frames(tmp_path, head, landmarker, renders):
    """A 'video' of the renders (left, front, blurred front, right): 3 views are picked, one per
    head direction, none of the blurred frames."""
    import cv2

    from magic_mirror_addon.enroll.views import choose_video_views
    from magic_mirror_addon.face import read_image

    a = [read_image(p) for p in renders["a"]]
    blurred = cv2.GaussianBlur(a[0], (0, 0), 4.0)
    frames = [a[1]] * 4 + [a[0]] * 4 + [blurred] * 3 + [a[2]] * 4
    path = tmp_path / "turn.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (SIZE, SIZE))
    for f in frames:
        w.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    w.release()
    views = choose_video_views(path, head, landmarker, 3)
    picked = sorted(v.frame for v in views)
    assert len(picked) == 3 and not set(picked) & {8, 9, 10}, picked
    groups = {0 if f < 4 else 1 if f < 8 else 2 for f in picked}
    assert groups == {0, 1, 2}, picked
    assert all(v.used and v.landmarks is not None for v in views)


def test_exif_focal_lengths_make_focal_groups(tmp_path):
    from PIL import Image

    from magic_mirror_addon.enroll.views import View, exif_focal35, observations

    paths = []
    for name, f35 in (("a.jpg", 28), ("b.jpg", 28), ("c.jpg", 50), ("d.jpg", None)):
        im = Image.fromarray(np.full((60, 80, 3), 128, np.uint8))
        exif = Image.Exif()
        if f35:
            exif.get_ifd(0x8769)[0xA405] = f35
        im.save(tmp_path / name, exif=exif)
        paths.append(tmp_path / name)
    assert [exif_focal35(p) for p in paths] == [28.0, 28.0, 50.0, None]
    from magic_mirror_addon.enroll.views import _exif_focal35_raw    # the reader used without Pillow
    assert [_exif_focal35_raw(p) for p in paths] == [28, 28, 50, None]
    views = []
    for p in paths:
        v = View(source=p.name, path=p, rgb=np.zeros((60, 80, 3), np.uint8), landmarks=np.random.rand(468, 2) * 50)
        v.focal35 = exif_focal35(p)
        views.append(v)
    obs = observations(views)
    assert [o.focal_group for o in obs] == [0, 0, 1, 2]
    assert obs[0].phi_known and not obs[3].phi_known
    # 35 mm-equivalent focal -> pixels through the diagonal (43.27 mm on film, 100 px here)
    assert obs[2].phi0 * obs[2].diagonal == pytest.approx(50 / 43.27 * 100.0)


def test_cli_enroll_prints_summary(tmp_path, renders, capsys):
    from magic_mirror_addon.cli import main

    out = tmp_path / "cli_subject"
    rc = main(["enroll", *map(str, renders["a"]), "-o", str(out), "--texture-size", "128", "--no-refine"])
    text = capsys.readouterr()
    assert rc == 0 and (out / "report.json").is_file()
    assert "NME" in text.out and "used" in text.out
    # a second run into the same folder refuses without --overwrite, and works with it
    assert main(["enroll", str(renders["a"][0]), "-o", str(out)]) == 1
    assert "overwrite" in capsys.readouterr().err


def test_several_faces_use_the_largest_with_a_warning(tmp_path, landmarker, renders):
    import cv2
    from PIL import Image

    from magic_mirror_addon.enroll.views import load_photo_views
    from magic_mirror_addon.face import read_image

    a, b = read_image(renders["a"][0]), read_image(renders["b"])
    small = cv2.resize(b, None, fx=0.6, fy=0.6, interpolation=cv2.INTER_AREA)
    canvas = np.full((SIZE, SIZE + small.shape[1], 3), 128, np.uint8)
    canvas[:, :SIZE] = a
    canvas[60:60 + small.shape[0], SIZE:] = small
    path = tmp_path / "two_people.png"
    Image.fromarray(canvas).save(path)
    (v,) = load_photo_views([path], landmarker)
    assert v.used and v.n_faces == 2 and any("2 faces" in w and "largest" in w for w in v.warnings)
    assert v.landmarks[:, 0].max() < SIZE        # the landmarks are those of the big face on the left
