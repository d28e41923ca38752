"""The caricature translator: the bundled model, its numpy inference against the torch modules it was
trained as, smoothing, strengths, identity consistency, the CLI and retraining on a folder of OBJs."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from magic_mirror_addon.head import load_head
from magic_mirror_addon.translate import (TRANSLATOR_FILE, TranslatorError, load_translator, smooth_latents,
                                          translate_sequence)
from magic_mirror_addon.translate.data_format import write_obj

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def head():
    return load_head()


@pytest.fixture(scope="module")
def translator():
    return load_translator()


VAE_FILE = ROOT / "models" / "bench_data" / "vae_cyclegan_translator.npz"


@pytest.fixture(scope="module")
def vae():
    """The paper's VAE-CycleGAN (the previous bundled model, kept as the bench's comparison)."""
    return load_translator(VAE_FILE)


def faces(head, n_ids: int, n_exp: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Regular heads from the identity space (seeds unlike the training set's) with sparse expressions."""
    rng = np.random.default_rng(seed)
    V, ids = [], []
    for i in range(n_ids):
        c = head.sample_identity(rng)
        for j in range(n_exp):
            w = np.zeros(46, np.float32)
            if j:
                k = rng.choice(46, 2, replace=False)
                w[k] = rng.uniform(0.4, 1.0, 2)
            V.append(head.shape(c, w)), ids.append(i)
    return np.stack(V).astype(np.float32), np.array(ids)


def test_bundled_file_loads_and_matches_its_checksum(translator, head):
    card = (TRANSLATOR_FILE.parent / "README.md").read_text()
    m = re.search(r"sha256 `([0-9a-f]{64})`", card)
    assert m, "the model card states the file's sha256"
    assert hashlib.sha256(TRANSLATOR_FILE.read_bytes()).hexdigest() == m.group(1)
    assert TRANSLATOR_FILE.stat().st_size < 20e6
    with np.load(TRANSLATOR_FILE, allow_pickle=False) as z:  # plain arrays, no pickle
        assert all(z[k].dtype != object for k in z.files)
    assert translator.meta["levels"] == [0.5, 1.0, 1.5, 2.0] and translator.latent_x == len(head.identity_basis)


def test_numpy_inference_equals_torch(vae, head):
    translator = vae
    torch = pytest.importorskip("torch")
    from magic_mirror_dev.train.export import torch_modules

    with np.load(VAE_FILE, allow_pickle=False) as z:
        vx, g, vy = torch_modules({k: z[k] for k in z.files})
    V, _ = faces(head, 3, 2, seed=101)
    z = translator.encode_regular(V)
    zc = translator.latent_to_caricature(z)
    C = translator.caricature(V)  # D_Y(G(E_X(x))) + x - D_X(E_X(x)), the whole shipped path
    with torch.no_grad():
        u = torch.from_numpy(V.reshape(len(V), -1) * 1000.0 - translator.x_mean).reshape(len(V), -1, 3)
        zt = vx.encode(u)[0]
        zct = g(zt)
        y = vy.decode(zct).reshape(len(V), -1) + torch.from_numpy(translator.y_mean)
        x = vx.decode(zt).reshape(len(V), -1) + torch.from_numpy(translator.x_mean)
        Ct = ((y - x) / 1000.0).reshape(C.shape).numpy() + V
    assert np.abs(z - zt.numpy()).max() < 1e-3
    assert np.abs(C - Ct).max() < 1e-4  # metres: 0.1 mm
    assert z.shape == (6, 200) and zc.shape == (6, 350) and C.shape == V.shape


def test_importing_the_translator_does_not_import_torch():
    code = ("import sys, numpy as np; from magic_mirror_addon.translate import load_translator; "
            "from magic_mirror_addon.head import load_head; t = load_translator(); "
            "t.translate(load_head().vertices); assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_strength_zero_returns_input_and_strength_picks_the_trained_level(translator, head):
    V, _ = faces(head, 2, 2, seed=7)
    assert np.array_equal(translator.translate(V, strength=0.0), V)
    C1 = translator.translate(V, 1.0)
    assert np.allclose(C1, translator.caricature(V), atol=1e-6)
    moved = [np.linalg.norm(translator.translate(V, s) - V, axis=2).mean() for s in (0.5, 1.0, 1.5, 2.0)]
    assert moved[0] > 1e-3 and all(b > a for a, b in zip(moved, moved[1:]))  # more strength, more caricature
    C2 = translator.translate(V, 2.0)  # the level-2 map, not 2x the level-1 displacement
    assert np.abs((C2 - V) - 2.0 * (C1 - V)).max() > 1e-3
    mid = translator.translate(V, 0.75)  # between two levels: their blend
    assert np.allclose(mid, 0.5 * translator.translate(V, 0.5) + 0.5 * C1, atol=1e-5)
    with pytest.raises(TranslatorError):
        translator.translate(V, strength=2.5)


def test_region_strengths_follow_the_vertex_groups(translator, head):
    V, _ = faces(head, 1, 1, seed=8)
    C = translator.translate(V, strength=0.0, region_strengths={"nose": 1.5})
    moved = np.linalg.norm(C[0] - V[0], axis=1)
    nose, far = head.groups["nose"], head.groups["ears"] | head.groups["neck"]
    assert moved[nose].mean() > 10 * max(moved[far].mean(), 1e-9)
    assert np.allclose(C[0][far], V[0][far], atol=1e-7)
    with pytest.raises(TranslatorError):
        translator.translate(V, region_strengths={"elbow": 1.0})


def test_smoothing_lowers_second_difference_and_keeps_a_constant():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 120)[:, None]
    clean = np.sin(2 * np.pi * t * np.linspace(0.5, 2, 350)[None]).astype(np.float32)
    noisy = clean + 0.2 * rng.standard_normal(clean.shape).astype(np.float32)
    sm = smooth_latents(noisy, mu=1.0)

    def d2(z):
        return np.abs(z[2:] - 2 * z[1:-1] + z[:-2]).mean()

    assert d2(sm) < 0.6 * d2(noisy)
    assert np.abs(sm - clean).mean() < np.abs(noisy - clean).mean()
    const = np.tile(rng.standard_normal(350).astype(np.float32), (50, 1))
    assert np.allclose(smooth_latents(const, mu=1.0), const, atol=1e-6)
    assert np.array_equal(smooth_latents(noisy, mu=0.0), noisy)


def test_sequence_streaming_matches_per_frame_without_smoothing(translator, head):
    V, _ = faces(head, 1, 5, seed=9)
    chunks = [V[:2], V[2], V[3:]]
    out = list(translate_sequence(translator, chunks, mu=0.0))
    assert [o.shape for o in out] == [(2, 3260, 3), (3260, 3), (2, 3260, 3)]
    assert np.allclose(np.concatenate([out[0], out[1][None], out[2]]), translator.translate(V), atol=1e-5)
    sm = np.concatenate([o.reshape(-1, 3260, 3) for o in translate_sequence(translator, chunks, mu=1.0)])
    assert np.allclose(sm[:2], out[0], atol=1e-5)  # the first two frames pass through


def test_same_persons_expressions_keep_one_identity(translator, head):
    """Caricatures of one person's expressions are closer to each other than to other people's."""
    V, ids = faces(head, 5, 4, seed=11)
    C = translator.caricature(V)
    f = C.reshape(len(C), -1)
    d = np.linalg.norm(f[:, None] - f[None], axis=2)
    same, off = ids[:, None] == ids[None], ~np.eye(len(C), dtype=bool)
    assert d[same & off].mean() < 0.8 * d[~same].mean()


def test_bad_input_says_what_to_do(translator, tmp_path):
    with pytest.raises(TranslatorError, match="topology"):
        translator.translate(np.zeros((10, 3), np.float32))
    bad = tmp_path / "t.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(TranslatorError, match="restore or rebuild"):
        load_translator(bad)


def _enrollment(head, folder: Path, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    neutral = head.shape(head.sample_identity(rng))
    folder.mkdir()
    np.savez(folder / "enrollment.npz", neutral=neutral, expression_deltas=head.expression_deltas,
             expression_names=np.array(head.expression_names), identity=np.zeros(87, np.float32),
             camera_K=np.zeros((0, 3, 3)), camera_R=np.zeros((0, 3, 3)), camera_t=np.zeros((0, 3)),
             image_sizes=np.zeros((0, 2), int), sh=np.zeros((0, 9, 3)))
    return neutral


def test_caricature_cli_writes_neutral_expressions_and_take_frames(head, tmp_path):
    neutral = _enrollment(head, tmp_path / "subj")
    w = np.zeros((12, 46), np.float32)
    w[:, head.expression_names.index("jawOpen")] = np.linspace(0, 1, 12)
    np.savez(tmp_path / "take.npz", weights=w, fps=np.float32(24), time=np.arange(12) / 24.0)
    out = tmp_path / "cari.npz"
    r = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "caricature", "--subject", str(tmp_path / "subj"),
                        "--take", str(tmp_path / "take.npz"), "-o", str(out), "--strength", "1.2"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with np.load(out, allow_pickle=False) as z:
        assert z["neutral"].shape == (3260, 3) and z["expression_deltas"].shape == (46, 3260, 3)
        assert z["frames"].shape == (12, 3260, 3)
        t = load_translator()
        assert np.allclose(z["neutral"], t.translate(neutral, 1.2), atol=1e-5)
        # the jaw opens in the caricature too: frame 11 (jawOpen 1) moves the chin down from frame 0
        chin = head.groups["face"] & (head.vertices[:, 2] < np.percentile(head.vertices[head.groups["face"], 2], 10))
        assert (z["frames"][0][chin, 2] - z["frames"][11][chin, 2]).mean() > 0.003
    r = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "caricature", "--subject", str(tmp_path / "nope"),
                        "-o", str(out)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode != 0 and "enroll" in r.stderr


def test_retraining_on_a_folder_of_obj_caricatures(head, tmp_path):
    pytest.importorskip("torch")
    rng = np.random.default_rng(5)
    objs = tmp_path / "my_caricatures"
    objs.mkdir()
    shapes = []
    for i in range(6):
        v = head.shape(head.sample_identity(rng) * 2.2)
        v[head.groups["nose"]] += np.array([0, -0.01, 0], np.float32)  # a long-nosed style
        write_obj(objs / f"cari_{i}.obj", v, head.polygons)
        shapes.append(v)
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "train-translator", "--method", "vae-cyclegan",
                        "--caricatures", str(objs),
                        "--quick", "--minutes", "0.15", "--out", str(run)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    t = load_translator(run / "translator.npz")
    # domain Y is the user's meshes: the caricature mean is theirs (mm), not the bundled model's
    assert np.abs(t.y_mean / 1000.0 - np.mean(shapes, 0).reshape(-1)).max() < 1e-4
    C = t.translate(head.vertices)
    assert C.shape == (3260, 3) and np.isfinite(C).all()
    report = json.loads((run / "report.json").read_text())
    assert "vae_x_rec_mm" in report and "theta_error_deg" in report
    assert (run / "loss_curves.png").is_file()
    bad = tmp_path / "bad"
    bad.mkdir()
    write_obj(bad / "x.obj", head.vertices[:100], np.zeros((0, 4), int))
    r = subprocess.run([sys.executable, "-m", "magic_mirror_addon", "train-translator", "--method", "vae-cyclegan",
                        "--caricatures", str(bad),
                        "--quick", "--minutes", "0.05", "--out", str(tmp_path / "run2")], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode != 0 and "vertices" in r.stderr


def test_bench_vae_halves_reconstruct(vae, head):
    """The VAE-CycleGAN's VAE_X decoder and VAE_Y encoder (bench data) close the round trips."""
    from magic_mirror_addon.translate.network import EXTRA_FILE

    t = vae
    t.load_extra(EXTRA_FILE)
    V, _ = faces(head, 2, 2, seed=12)
    R = t.decode_regular(t.encode_regular(V))
    assert np.linalg.norm(R - V, axis=2).mean() < 2e-3  # metres, mean per vertex
    C = t.caricature(V)
    C2 = t.decode_caricature(t.encode_caricature(C))
    assert np.linalg.norm(C2 - C, axis=2).mean() < 2e-3


def test_opening_the_jaw_leaves_the_skull_of_the_caricature_in_place(translator, head):
    """An expression changes the caricature where it changes the face: with only jawOpen moving, the
    vertices no expression moves (scalp, ears, back of the head) stay far stiller than the jaw."""
    V, _ = faces(head, 2, 1, seed=21)
    jaw = head.expression_deltas[head.expression_names.index("jawOpen")]
    for v in V:
        a, b = translator.caricature(np.stack([v, v + 0.8 * jaw]))
        moved = np.linalg.norm(b - a, axis=1)
        still = np.linalg.norm(head.expression_deltas, axis=2).max(0) < 1e-6
        jaw_region = np.linalg.norm(jaw, axis=1) > 1e-3
        assert moved[jaw_region].mean() > 3e-3  # the caricature opens its jaw (mm-scale)
        assert moved[still].mean() < 0.1 * moved[jaw_region].mean()


def test_expression_difference_loss_is_zero_only_when_expressions_carry_over():
    torch = pytest.importorskip("torch")
    from magic_mirror_dev.train.train_translator import expression_difference_loss

    rng = np.random.default_rng(3)
    inp = torch.from_numpy(rng.normal(size=(8, 50, 3)).astype(np.float32))
    shift = torch.from_numpy(np.repeat(rng.normal(size=(2, 1, 50, 3)), 4, 1).reshape(8, 50, 3).astype(np.float32))
    assert float(expression_difference_loss(inp + shift, inp, 4)) < 1e-6  # one caricature identity per group
    flat = inp.clone()
    flat[1] = flat[0]  # one shape of the first group lost its expression
    assert float(expression_difference_loss(flat + shift, inp, 4)) > 0.05


def test_discriminator_features_ignore_the_expressions(head):
    pytest.importorskip("torch")
    import torch
    from magic_mirror_dev.train.train_nets import MeshDiscriminator

    rng = np.random.default_rng(4)
    n = head.n_vertices * 3
    basis = np.linalg.qr(rng.normal(size=(n, 64)))[0].T.astype(np.float32)
    basis[:8] = head.expression_deltas[:8].reshape(8, -1) / np.linalg.norm(head.expression_deltas[:8].reshape(8, -1), axis=1, keepdims=True)
    D = MeshDiscriminator(basis, np.ones(64, np.float32))
    D.ignore_expressions(head.expression_deltas)
    mix = torch.from_numpy(np.tensordot(rng.uniform(0, 1, (3, 46)), head.expression_deltas, 1).astype(np.float32) * 1000)
    ident = torch.from_numpy((head.shape(head.sample_identity(rng)) - head.vertices)[None].astype(np.float32) * 1000)
    assert float(D.features(mix).abs().max()) < 1e-3 * float(mix.abs().max())
    assert float(D.features(ident).norm()) > 0.1


def test_retrain_gan_keeps_the_vaes_and_trains_the_cyclegan_again(tmp_path):
    pytest.importorskip("torch")
    run = tmp_path / "run"
    base = [sys.executable, "-m", "magic_mirror_addon", "train-translator", "--method", "vae-cyclegan", "--quick"]
    r = subprocess.run(base + ["--minutes", "0.1", "--out", str(run)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    again = tmp_path / "again"
    r = subprocess.run(base + ["--minutes", "0.05", "--out", str(again), "--retrain-gan", str(run / "checkpoint.pt")],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "CycleGAN trains again" in r.stdout
    with np.load(run / "translator.npz") as a, np.load(again / "translator.npz") as b:
        for k in a.files:
            if k.startswith(("ex__", "dx__", "dy__")):
                assert np.array_equal(a[k], b[k]), k  # the VAEs are the first run's
        assert any(not np.array_equal(a[k], b[k]) for k in a.files if k.startswith("g__"))  # G trained on
