"""Refusing what is wrong: footage of someone else, footage without a face, a failed run over an
existing take; and retargeting (the performer's identity fitted from the footage). The template
head's Blender-rendered clip (track_helpers), run through the real landmark model."""

from __future__ import annotations

import numpy as np
import pytest

from track_helpers import enrollment_folder as _enrollment_folder
from track_helpers import performance as _performance


@pytest.fixture(scope="module")
def performance():
    return _performance()


@pytest.fixture(scope="module")
def tracked(performance):
    from magic_mirror_addon.face import FaceLandmarker
    from magic_mirror_addon.track import template_model, track_video

    rendered, truth = performance
    return list(track_video(rendered.video, template_model(), K=truth["K"], landmarker=FaceLandmarker(threads=1)))


def _stranger(head, scale: float = 2.5):
    """A model of someone else: the template moved 2.5 prior deviations along a fixed identity
    direction (a long, wide face), the template's expressions on it."""
    from magic_mirror_addon.track import make_model

    rng = np.random.default_rng(5)
    alpha = rng.normal(size=len(head.identity_sigma)) * head.identity_sigma * scale
    return make_model(head.shape(identity=alpha), head.expression_deltas, head, source="stranger")


def test_someone_else_is_refused_and_the_right_person_is_not(performance, tracked):
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import TrackError, make_model, resolve_frames, template_model
    from magic_mirror_addon.track.identity import OTHER_PERSON_GAP, check_footage

    rendered, truth = performance
    head = load_head()
    assert check_footage(tracked, template_model(head), truth["K"], "clip") is None  # no one enrolled: anyone's
    enrolled = make_model(head.vertices, head.expression_deltas, head, source="the template, as if enrolled")
    fit = check_footage(tracked, enrolled, truth["K"], "clip")  # the template's own clip: accepted
    assert fit is not None and fit.gap < OTHER_PERSON_GAP
    stranger = _stranger(head)
    as_stranger = resolve_frames(tracked, stranger, truth["K"])
    with pytest.raises(TrackError, match="--retarget") as err:
        check_footage(as_stranger, stranger, truth["K"], "clip")
    assert "frames" in str(err.value)
    assert check_footage(as_stranger, stranger, truth["K"], "clip", retarget=True) is None


def test_retarget_fits_the_performer_and_recovers_the_weights(performance, tracked):
    """The stranger's head is driven by the template's clip: the performer's identity is fitted from
    the footage, and the re-solved weights follow the performance as well as tracking the template
    with itself does."""
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import resolve_frames
    from magic_mirror_addon.track.identity import face_landmarks, performer_model, pick_frames

    rendered, truth = performance
    head = load_head()
    model, fit = performer_model(head, truth["K"], pick_frames(face_landmarks(tracked)))
    assert fit.nme_after <= fit.nme_before
    res = resolve_frames(tracked, model, truth["K"])
    W = np.stack([r.weights for r in res])
    W0 = np.stack([r.weights for r in tracked])
    jaw = head.expression_names.index("jawOpen")
    assert np.corrcoef(W[:, jaw], truth["weights"][:, jaw])[0, 1] > 0.8
    assert np.abs(W - truth["weights"]).mean() < np.abs(W0 - truth["weights"]).mean() + 0.02


def test_a_video_without_a_face_exits_1_and_an_existing_take_is_kept(tmp_path):
    from magic_mirror_addon.cli import main
    from magic_mirror_addon.performance import write_mp4

    rng = np.random.default_rng(0)
    noise = write_mp4(tmp_path / "noise.mp4", [rng.integers(0, 255, (160, 160, 3), np.uint8) for _ in range(12)], 30.0)
    take = tmp_path / "take.npz"
    take.write_bytes(b"an earlier take")
    assert main(["track", str(noise), "-o", str(take)]) == 1
    assert take.read_bytes() == b"an earlier take"
    assert not (tmp_path / "report.json").exists()


def test_the_cli_refuses_someone_elses_footage_keeps_the_take_and_retargets_it(tmp_path, performance):
    """`track CLIP --subject STRANGER` on the template's clip: exit 1 with an error that counts the
    frames and names --retarget, the earlier take and report untouched; with --retarget the take is
    written."""
    from magic_mirror_addon.cli import main
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import load_take

    rendered, truth = performance
    head = load_head()
    rng = np.random.default_rng(5)
    stranger = _enrollment_folder(tmp_path / "stranger",
                                  head.shape(identity=rng.normal(size=len(head.identity_sigma)) * head.identity_sigma * 2.5),
                                  head)
    take = tmp_path / "take.npz"
    take.write_bytes(b"an earlier take")
    (tmp_path / "report.json").write_text("an earlier report")
    focal = str(float(truth["K"][0, 0]))
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["track", str(rendered.video), "--subject", str(stranger), "-o", str(take), "--focal", focal])
    assert rc == 1
    assert "error:" in err.getvalue() and "--retarget" in err.getvalue() and "frames" in err.getvalue(), err.getvalue()
    assert take.read_bytes() == b"an earlier take"
    assert (tmp_path / "report.json").read_text() == "an earlier report"
    out = tmp_path / "retarget" / "take.npz"
    assert main(["track", str(rendered.video), "--subject", str(stranger), "--retarget", "-o", str(out),
                 "--focal", focal]) == 0
    got = load_take(out)
    assert got.n_frames == len(truth["weights"]) and got.valid.all()


def test_retarget_reads_the_brows_against_the_footages_own_neutral_frame(performance, tracked):
    """--retarget's first pass is on the template head (no texture: no brows from the image); the
    performer's brows are then read against the footage's own most neutral frame: the clip's brow
    raise (frame 7) and frown (frame 9) come back."""
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import resolve_frames
    from magic_mirror_addon.track.brows import brow_units
    from magic_mirror_addon.track.identity import face_landmarks, neutral_frame, performer_model, pick_frames, retarget_brows

    rendered, truth = performance
    head = load_head()
    names = list(head.expression_names)
    model, _ = performer_model(head, truth["K"], pick_frames(face_landmarks(tracked)))
    resolved = resolve_frames(tracked, model, truth["K"])
    k = neutral_frame(resolved)
    assert k is not None and truth["weights"][k].sum() < 0.1  # a neutral frame of the clip
    brows = [j for ks in brow_units(names).values() for j in ks]
    assert np.abs(np.stack([r.weights for r in resolved])[:, brows]).max() == 0  # no texture, no brows
    W = np.stack([r.weights for r in retarget_brows(rendered.video, resolved, model, truth["K"])])
    raise_at = int(np.argmax(truth["weights"][:, names.index("browInnerUpLeft")]))
    frown_at = int(np.argmax(truth["weights"][:, names.index("browDownLeft")]))
    # this clip's raise and frown last one frame each, and the reader's two sides take turns
    # (brows.py), so each is read on the side whose turn it is: measured inner raise 0.45 (left),
    # browDown 0.54 (left)
    side_max = lambda unit, f: max(W[f, names.index(f"{unit}{side}")] for side in ("Left", "Right"))  # noqa: E731
    assert side_max("browInnerUp", raise_at) > 0.25 and side_max("browOuterUp", raise_at) > 0.25, W[raise_at, brows]
    assert side_max("browDown", frown_at) > 0.25, W[frown_at, brows]
    assert np.abs(W[:, [j for j in range(len(names)) if j not in brows]]
                  - np.stack([r.weights for r in resolved])[:, [j for j in range(len(names)) if j not in brows]]).max() == 0
