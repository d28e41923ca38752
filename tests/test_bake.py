"""The bake engine (no Blender): the caricature rig made by the bundled translator, the streamed
exact frames, the PC2 corrective file and its measure of the rig alone against the exact result."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from magic_mirror_addon.bake import pc2, rig


@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head

    return load_head()


@pytest.fixture(scope="module")
def translator():
    from magic_mirror_addon.translate import load_translator

    return load_translator()


@pytest.fixture(scope="module")
def person(head):
    """A sampled identity with the template's expressions (enough for the rig's algebra)."""
    neutral = head.shape(identity=head.sample_identity(np.random.default_rng(5))).astype(np.float32)
    return neutral, head.expression_deltas.astype(np.float32)


def test_pc2_file_layout_and_round_trip(tmp_path):
    frames = np.random.default_rng(0).normal(size=(5, 7, 3)).astype(np.float32)
    path = tmp_path / "x.pc2"
    with pc2.PC2Writer(path, 7, start_frame=3.0) as w:
        w.write(frames[:2])
        w.write(frames[2])
        w.write(frames[3:])
    raw = path.read_bytes()
    assert raw[:12] == b"POINTCACHE2\x00"
    assert struct.unpack("<iiffi", raw[12:32]) == (1, 7, 3.0, 1.0, 5)
    assert len(raw) == 32 + 5 * 7 * 3 * 4
    data, start, rate = pc2.read_pc2(path)
    assert (start, rate) == (3.0, 1.0)
    np.testing.assert_array_equal(data, frames)


def test_pc2_writer_leaves_nothing_when_it_fails(tmp_path):
    path = tmp_path / "x.pc2"
    with pytest.raises(ValueError):
        with pc2.PC2Writer(path, 7) as w:
            w.write(np.zeros((2, 7, 3)))
            w.write(np.zeros((2, 6, 3)))  # wrong vertex count
    assert list(tmp_path.iterdir()) == []


def test_rig_is_the_translated_neutral_and_expressions(translator, person, head):
    neutral, deltas = person
    caric = rig.make_rig(translator, neutral, deltas, head.expression_names)
    assert caric.neutral.shape == neutral.shape and caric.deltas.shape == deltas.shape
    jaw = head.expression_names.index("jawOpen")
    direct = translator.translate(np.stack([neutral, neutral + deltas[jaw]]))
    np.testing.assert_allclose(caric.neutral, direct[0], atol=1e-5)
    np.testing.assert_allclose(caric.neutral + caric.deltas[jaw], direct[1], atol=1e-5)
    # the rig at one expression's full weight is that expression's caricature
    w = np.zeros((1, len(deltas)), np.float32)
    w[0, jaw] = 1.0
    np.testing.assert_allclose(rig.rig_vertices(caric, w)[0], direct[1], atol=1e-5)
    # it is a caricature: not the person's own face
    assert np.linalg.norm(caric.neutral - neutral, axis=1).mean() > 1e-3


def _weights(n, head, seed=0):
    rng = np.random.default_rng(seed)
    w = np.zeros((n, len(head.expression_names)), np.float32)
    u = np.linspace(0, 1, n)
    w[:, head.expression_names.index("jawOpen")] = 0.5 * (1 - np.cos(2 * np.pi * u))
    w[:, head.expression_names.index("mouthSmileLeft")] = u
    return np.clip(w + 0.02 * rng.random(w.shape), 0, 1).astype(np.float32)


def test_streamed_frames_do_not_depend_on_the_chunk_size(translator, person, head):
    neutral, deltas = person
    w = _weights(40, head)
    a = np.concatenate([x for _, x in rig.caricature_frames(translator, neutral, deltas, rig.weight_chunks(w, 64))])
    b = np.concatenate([x for _, x in rig.caricature_frames(translator, neutral, deltas, rig.weight_chunks(w, 7))])
    assert a.shape == (40, len(neutral), 3)
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_corrective_holds_the_exact_frames_and_measures_the_rig(tmp_path, translator, person, head):
    neutral, deltas = person
    w = _weights(12, head, seed=1)
    caric = rig.make_rig(translator, neutral, deltas, head.expression_names)
    exact = np.concatenate([x for _, x in rig.caricature_frames(translator, neutral, deltas, rig.weight_chunks(w, 5))])
    frames = rig.caricature_frames(translator, neutral, deltas, rig.weight_chunks(w, 5))
    stats = rig.write_corrective(tmp_path / "c.pc2", caric, frames, start_frame=10)
    data, start, _ = pc2.read_pc2(stats.path)
    assert start == 10 and data.shape == exact.shape
    np.testing.assert_allclose(data, exact, atol=1e-6)
    dist = np.linalg.norm(exact - rig.rig_vertices(caric, w), axis=-1) * 1000
    assert stats.frames == 12
    assert stats.rig_vs_exact_mm == pytest.approx(dist.mean(), rel=1e-4)
    assert stats.rig_vs_exact_max_mm == pytest.approx(dist.max(), rel=1e-4)


def _enrollment_folder(folder, neutral, deltas, head):
    folder.mkdir()
    np.savez(folder / "enrollment.npz", neutral=neutral, expression_deltas=deltas,
             expression_names=np.array(head.expression_names), identity=np.zeros(87, np.float32),
             camera_K=np.zeros((0, 3, 3)), camera_R=np.zeros((0, 3, 3)), camera_t=np.zeros((0, 3)),
             image_sizes=np.zeros((0, 2), int), sh=np.zeros((0, 9, 3)))
    return folder


def test_bake_take_is_the_rig_the_exact_frames_and_the_corrective(tmp_path, translator, person, head):
    from magic_mirror_addon.bake.pipeline import BakeSettings, bake_take

    neutral, deltas = person
    subject = _enrollment_folder(tmp_path / "subject", neutral, deltas, head)
    w = _weights(70, head, seed=4)  # two chunks
    seen = []
    steps = []
    out = bake_take(subject, w, BakeSettings(strength=1.3, corrective=tmp_path / "c.pc2", start_frame=5),
                    on_progress=lambda f, m: steps.append(f), on_frames=lambda ww, x: seen.append(x))
    caric = rig.make_rig(translator, neutral, deltas, head.expression_names, 1.3)
    np.testing.assert_allclose(out.rig.neutral, caric.neutral, atol=1e-6)
    np.testing.assert_allclose(out.rig.deltas, caric.deltas, atol=1e-6)
    exact = np.concatenate([x for _, x in rig.caricature_frames(translator, neutral, deltas, rig.weight_chunks(w),
                                                                 strength=1.3)])
    data, start, _ = pc2.read_pc2(out.stats.path)
    assert start == 5 and out.stats.frames == 70 and len(seen) == 2
    np.testing.assert_allclose(data, exact, atol=1e-6)
    np.testing.assert_allclose(np.concatenate(seen), exact, atol=1e-6)
    np.testing.assert_array_equal(out.weights, w)
    assert steps == sorted(steps) and steps[-1] == pytest.approx(1.0)
    assert {"load_s", "rig_s", "frames_s", "total_s"} <= set(out.timings)
    # streamed chunks (as straight from the tracker) bake the same frames, measured only
    streamed = bake_take(out.enrollment, iter([w[:30], w[30:]]), BakeSettings(strength=1.3))
    assert streamed.weights is None and streamed.stats.path is None
    assert streamed.stats.rig_vs_exact_mm == pytest.approx(out.stats.rig_vs_exact_mm, rel=1e-4)


def test_bake_take_cancelled_leaves_no_corrective(tmp_path, person, head):
    from magic_mirror_addon.bake.pipeline import BakeSettings, bake_take
    from magic_mirror_addon.errors import Cancelled

    neutral, deltas = person
    subject = _enrollment_folder(tmp_path / "subject", neutral, deltas, head)
    asked = []
    with pytest.raises(Cancelled):
        bake_take(subject, _weights(140, head), BakeSettings(corrective=tmp_path / "c.pc2"),
                  should_cancel=lambda: asked.append(1) or len(asked) > 1)
    assert not (tmp_path / "c.pc2").exists() and list(tmp_path.glob("*.pc2*")) == []


def test_pose_in_camera_applies_the_tracked_pose():
    v = np.random.default_rng(2).normal(size=(2, 5, 3)).astype(np.float32)
    R = np.stack([np.eye(3), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])]).astype(np.float32)
    t = np.array([[0, 0, 1], [1, 2, 3]], np.float32)
    out = rig.pose_in_camera(v, R, t)
    np.testing.assert_allclose(out[1], v[1] @ R[1].T + t[1], atol=1e-6)


def test_prefetch_keeps_order_and_raises_the_producers_error():
    assert list(rig.prefetch(iter(range(50)), depth=2)) == list(range(50))

    def broken():
        yield 1
        raise ValueError("decode failed at frame 2")

    out = []
    with pytest.raises(ValueError, match="frame 2"):
        for x in rig.prefetch(broken()):
            out.append(x)
    assert out == [1]


def test_bake_command_says_what_is_missing(tmp_path):
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "bake", "--subject", str(tmp_path),
                             "--take", str(tmp_path / "take.npz"), "-o", str(tmp_path / "x.blend")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    assert "enrollment.npz does not exist" in result.stderr and "run enroll first" in result.stderr
    assert not (tmp_path / "x.blend").exists()
