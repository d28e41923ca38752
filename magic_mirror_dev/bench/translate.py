"""``bench translate``: the caricature translator against the paper's two comparisons.

Data: the held-out sets of ``synthesize-caricature-data`` (X_heldout: identities never trained on,
each with 50 expressions; Y1_heldout: caricatures never trained on) and the training sets X / Y1
(for the comparisons' fits and the feature space), from ``--data`` (default: the folder the
translator was trained from). Real people: enrollments of the photos under ``--media`` (cached in
models/cache/bench_translate/), each with the same 50 expression mixes of its own 46 shape keys.

Figures (``_3d_baseline`` / ``_vertex_cyclegan``: the same for the comparisons):
* theta_error: mean |Theta(input) - Theta(caricature)| in degrees (the paper's L_ang descriptor,
  translate/theta.py), on the held-out synthetic shapes; ``_real`` on the enrolled people;
* identity_ratio: one person's spread of the caricature's identity code over their 50 expressions
  divided by the spread between people (translate/metrics.py: identity code = identity
  coefficients of a joint identity + expression fit, the same code for every method);
* domain_distance: Frechet distance (mm^2) between the translated held-out X and held-out Y1 in a
  PCA space fitted on the training Y1, beside the untranslated X (``_identity``) and Y1's two
  held-out halves (``_y_halves``); ``domain_distance_id*``: the same on the identity codes (the
  expression explained away, so that a translator that keeps the input's expressions is not
  charged for X's and Y1's different expression statistics), per-vertex RMS mm;
* jitter_unsmoothed / jitter_smoothed: mean second difference of the caricature vertices (mm /
  frame^2) over sequences whose expression weights carry tracking-like noise, without and with the
  latent smoothing; ``jitter_input`` for the input;
* translate_ms: one frame through translate() (numpy), median (``--only speed``: this alone);
* vae_x_rec_mm / vae_y_rec_mm beside pca_x_rec_mm / pca_y_rec_mm: mean per-vertex reconstruction
  error on held-out shapes of each VAE and of a PCA with the same latent size.

The 3D-Baseline (paper: "3D-Baseline"): the 468 landmarks of a regular face are translated to the
caricature domain by the optimal-transport map between Gaussians fitted to the training X and Y1
landmarks (in a PCA of the landmarks), then the head follows by Laplacian deformation with the
landmark vertices as handles and the back of the head fixed (one prefactorized solve).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import scipy.linalg

from magic_mirror_addon.head import load_head
from magic_mirror_addon.mesh.laplacian import LaplacianDeformer
from magic_mirror_addon.paths import MODELS_DIR
from magic_mirror_addon.translate import metrics
from magic_mirror_dev.train.data import head_ops, sparse_expression
from . import Row

DEFAULT_DATA = MODELS_DIR / "cache" / "translator_data"  # git-ignored (synthesize-caricature-data -o)
_ROOT = Path(__file__).resolve().parents[2]
# the development media sit in ../shared/media beside the checkout (a worktree is one level deeper)
DEFAULT_MEDIA = next((p for p in (_ROOT.parent / "shared" / "media", _ROOT.parent.parent / "shared" / "media")
                      if p.is_dir()), _ROOT.parent / "shared" / "media")
CACHE = MODELS_DIR / "cache" / "bench_translate"
# real people of the development media: photos, or one video (views picked from it by the enroll step)
PEOPLE = {"astronaut": ("skimage_astronaut.png",),
          "mvfnet": ("mvfnet_left.jpg", "mvfnet_front.jpg", "mvfnet_right.jpg"),
          "obama": ("fr_obama.jpg",), "obama2": ("fr_obama2.jpg",),
          **{f"lp_{d}": (f"lp_{d}.mp4",) for d in ("d0", "d3", "d6", "d18", "d19")}}
SAME_PERSON = {"obama2": "obama"}
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv")
N_EXPR_REAL = 50
JITTER_FRAMES = 60
JITTER_NOISE = 0.03  # std of the per-frame weight noise (tracking-like)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder of synthesize-caricature-data")
    p.add_argument("--translator", type=Path, default=None, help="translator npz (default: the bundled one)")
    p.add_argument("--vertex-cyclegan", type=Path, default=None, help="vertex-space CycleGAN npz (default: bundled bench data)")
    p.add_argument("--media", type=Path, default=DEFAULT_MEDIA, help="folder with the real photos (read only)")
    p.add_argument("--no-real", action="store_true", help="skip the enrollments of real photos")
    p.add_argument("--max-identities", type=int, default=20, help="held-out identities used")
    p.add_argument("--quick", action="store_true", help="a small data set made here in minutes "
                   "(models/cache/bench_translate/quick_data) and 30 identities for the likeness")
    p.add_argument("--likeness-identities", type=int, default=None,
                   help="held-out neutrals for the likeness figures (default 120; --quick 30)")
    p.add_argument("--clean-identities", type=int, default=None,
                   help="of those, how many get the self-intersection check (default all)")


# --------------------------------------------------------------------------------------------
# the 3D-Baseline


class LandmarkBaseline:
    """Landmark-only caricature translation, then Laplacian deformation (the paper's 3D-Baseline)."""

    def __init__(self, head, x_train: np.ndarray, y_train: np.ndarray, dim: int = 40, handle_weight: float = 1e3,
                 fixed_weight: float = 1e5):
        from magic_mirror_addon.translate.theta import landmark_matrix

        self.head = head
        self.m = landmark_matrix(head)
        lx = self._landmarks(x_train).reshape(len(x_train), -1)
        ly = self._landmarks(y_train).reshape(len(y_train), -1)
        self.mu_x, self.mu_y = lx.mean(0), ly.mean(0)
        both = np.concatenate([lx - self.mu_x, ly - self.mu_y])
        _, _, vt = np.linalg.svd(both.T @ both)  # 1404 x 1404: cheaper than the SVD of all rows
        self.p = vt[:dim]  # (dim, 1404)
        cx = np.cov((lx - self.mu_x) @ self.p.T, rowvar=False)
        cy = np.cov((ly - self.mu_y) @ self.p.T, rowvar=False)
        cx_half = np.real(scipy.linalg.sqrtm(cx))
        cx_ihalf = np.linalg.inv(cx_half)
        # Monge map between N(mu_x, cx) and N(mu_y, cy): A = cx^-1/2 (cx^1/2 cy cx^1/2)^1/2 cx^-1/2
        self.a = cx_ihalf @ np.real(scipy.linalg.sqrtm(cx_half @ cy @ cx_half)) @ cx_ihalf
        # handles: the vertex carrying most of each landmark; fixed: the back of the head and neck
        tri = head.triangles[head.landmark_triangles]
        self.handle = tri[np.arange(len(tri)), np.argmax(head.landmark_barycentrics, 1)]
        self.hv = np.unique(self.handle)
        fixed = np.flatnonzero(head_ops().face_w == 0)
        fixed = np.setdiff1d(fixed, self.hv)
        self.fixed = fixed
        idx = np.concatenate([self.hv, fixed])
        w = np.concatenate([np.full(len(self.hv), handle_weight), np.full(len(fixed), fixed_weight)])
        self.deformer = LaplacianDeformer(head.vertices.astype(np.float64), head.triangles, idx, w)

    def _landmarks(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, np.float64)
        return np.stack([self.m @ x for x in v])

    def translate(self, V: np.ndarray) -> np.ndarray:
        V = np.asarray(V, np.float64)
        lm = self._landmarks(V).reshape(len(V), -1)
        u = lm - self.mu_x
        c = u @ self.p.T
        t = self.mu_y + (c @ self.a.T) @ self.p + (u - (c @ self.p))  # out-of-span part passes through
        disp = (t - lm).reshape(len(V), -1, 3)
        out = np.empty_like(V)
        tmpl = self.head.vertices.astype(np.float64)
        counts = np.bincount(self.handle, minlength=len(tmpl))[self.hv][:, None]
        for i in range(len(V)):
            acc = np.zeros((len(tmpl), 3))
            np.add.at(acc, self.handle, disp[i])
            target_h = tmpl[self.hv] + acc[self.hv] / counts
            target = np.concatenate([target_h, tmpl[self.fixed]])
            out[i] = V[i] + (self.deformer.solve(target) - tmpl)
        return out.astype(np.float32)


# --------------------------------------------------------------------------------------------
# data


QUICK_SPEC = dict(x_identities=40, x_expressions=10, y1_shapes=400, y2_identities=12, heldout_x_identities=12,
                  heldout_y1_shapes=200, heldout_y2_identities=0)


def quick_data(log=print) -> Path:
    """A small data set of ``synthesize-caricature-data``'s recipe (about 8 CPU minutes, made once)."""
    from magic_mirror_dev.train.data import DataSpec, synthesize

    folder = CACHE / "quick_data"
    if not (folder / "Y2.npz").is_file() or not (folder / "X_heldout.npz").is_file():
        log(f"making the quick data set in {folder} (about 8 CPU minutes, once)")
        synthesize(folder, DataSpec(seed=0, **QUICK_SPEC), log=log)
    return folder


def _load(path: Path) -> dict:
    if not path.is_file():
        raise SystemExit(f"{path} is missing: run `./mm cli synthesize-caricature-data -o {path.parent}` (the full "
                         "set: about 3 CPU hours; the default folder is models/cache/translator_data) or "
                         "`./mm bench translate --quick` (a small set, about 8 CPU minutes), or pass --data")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def enrolled_people(media: Path, log=print) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (neutral (V,3), deltas (46,V,3)) of each real person (enrolled once, cached)."""
    from magic_mirror_addon.enroll.pipeline import load_enrollment, run_enrollment

    out = {}
    for name, files in PEOPLE.items():
        photos = [media / f for f in files]
        if not all(p.is_file() for p in photos):
            log(f"skip {name}: photos not found under {media}")
            continue
        folder = CACHE / name
        if not (folder / "enrollment.npz").is_file():
            video = photos[0] if photos[0].suffix.lower() in VIDEO_SUFFIXES else None
            log(f"enrolling {name} ({'a video' if video else f'{len(photos)} photo(s)'}) into {folder}")
            run_enrollment([] if video else photos, folder, video=video, overwrite=True, texture_size=256)
        e = load_enrollment(folder)
        out[name] = (np.asarray(e.neutral, np.float32), np.asarray(e.expression_deltas, np.float32))
    return out


def expression_frames(neutral: np.ndarray, deltas: np.ndarray, n: int, seed: int) -> np.ndarray:
    """(n, V, 3): the neutral and n - 1 sparse expression mixes of the person's own shape keys."""
    rng = np.random.default_rng(seed)
    names = load_head().expression_names
    w = np.stack([np.zeros(len(deltas), np.float32)] + [sparse_expression(rng, len(deltas), names=names)
                                                         for _ in range(n - 1)])
    return (neutral[None] + np.tensordot(w, deltas, 1)).astype(np.float32)


def jitter_sequence(neutral: np.ndarray, deltas: np.ndarray, frames: int, seed: int) -> np.ndarray:
    """(F, V, 3): slow expression curves (a smile, a jaw open, a brow raise) with per-frame weight
    noise of JITTER_NOISE, as a tracker delivers them."""
    rng = np.random.default_rng(seed)
    names = load_head().expression_names
    t = np.arange(frames) / 24.0
    w = np.zeros((frames, len(deltas)), np.float32)
    for name, f, ph in (("mouthSmileLeft", 0.3, 0.0), ("mouthSmileRight", 0.3, 0.2), ("jawOpen", 0.45, 1.0),
                        ("browInnerUpLeft", 0.25, 2.0), ("browInnerUpRight", 0.25, 2.0)):
        w[:, names.index(name)] = 0.4 * (1 - np.cos(2 * np.pi * f * t + ph)) / 2
    w = np.clip(w + rng.normal(0, JITTER_NOISE, w.shape) * (w > 0.02), 0, 1)
    return (neutral[None] + np.tensordot(w, deltas, 1)).astype(np.float32)


def matched_caricatures(path: Path, n_id: int, seed: int = 7) -> np.ndarray | None:
    """(n_id * N_EXPR_REAL, V, 3): the last ``n_id`` caricature identities of Y2 (its neutrals and their
    46 transferred expressions), each with N_EXPR_REAL expression mixes drawn as X's are: real
    caricatures with the structure of the translated held-out set (few people, many expressions),
    so that a Frechet distance computed from this few people has a reference of its own."""
    if not path.is_file():
        return None
    with np.load(path) as z:
        if "neutral" not in z.files or "deltas" not in z.files:
            return None
        neutral = z["neutral"][-n_id:].astype(np.float32)
        deltas = z["deltas"][-n_id:].astype(np.float32)
        valid = z["valid"][-n_id:] if "valid" in z.files else np.ones((n_id, 47), bool)
    out = []
    for i in range(len(neutral)):
        d = deltas[i] * valid[i, 1:, None, None]  # an expression whose transfer was rejected is left out
        out.append(expression_frames(neutral[i], d, N_EXPR_REAL, seed=seed + i))
    return np.concatenate(out)


def _person_rig(ops, neutral: np.ndarray) -> np.ndarray:
    from magic_mirror_addon.enroll.blendshapes import transfer_expressions

    return transfer_expressions(ops.mean, ops.source_deltas, neutral, ops.head.triangles)


# --------------------------------------------------------------------------------------------


def _pca_rec_mm(train: np.ndarray, test: np.ndarray, k: int) -> float:
    x = train.reshape(len(train), -1).astype(np.float64)
    mean = x.mean(0)
    b = metrics.pca_basis(x - mean, k)
    t = test.reshape(len(test), -1).astype(np.float64) - mean
    rec = (t @ b.T) @ b
    return float(np.linalg.norm((rec - t).reshape(len(test), -1, 3), axis=2).mean() * 1000)


def _code_pca(codes: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    mean = codes.mean(0)
    return mean, metrics.pca_basis(codes - mean, k)


def _rec_mm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=2).mean() * 1000)


def speed_rows(tr, X: np.ndarray, frames: int | None) -> list[Row]:
    """translate_ms: one frame at a time through translate(), the median wall clock and CPU time."""
    tr.translate(X[:1])
    times, cpu = [], []
    for i in range(frames or 50):
        t0, c0 = time.perf_counter(), time.process_time()
        tr.translate(X[i % len(X)][None])
        times.append((time.perf_counter() - t0) * 1000)
        cpu.append((time.process_time() - c0) * 1000)
    load = os.getloadavg()[0]
    return [Row("translate_ms", round(float(np.median(times)), 3), "ms",
                f"target <= 10 ms; paper ~40 ms (GTX 1070); wall clock at load {load:.1f} on {os.cpu_count()} cores"),
            Row("translate_cpu_ms", round(float(np.median(cpu)), 3), "ms", "CPU time of the same frames")]


def run(args: argparse.Namespace) -> list[Row]:
    from magic_mirror_addon.translate import load_translator

    log = print
    head = load_head()
    ops = head_ops()
    data = quick_data(log) if args.quick else Path(args.data)
    xh, yh = _load(data / "X_heldout.npz"), _load(data / "Y1_heldout.npz")
    xt, yt = _load(data / "X.npz"), _load(data / "Y1.npz")
    n_id = min(args.max_identities, int(xh["identity"].max()) + 1)
    keep = xh["identity"] < n_id
    X, person = xh["vertices"][keep], xh["identity"][keep]
    Yh = yh["vertices"]
    tr = load_translator(args.translator)
    if args.translator is not None:  # its VAE halves, written beside it by train-translator
        t = Path(args.translator)
        for extra in (t.with_name(t.stem + "_vae_extra.npz"), t.parent / "translator_vae_extra.npz"):
            if extra.is_file() and hasattr(tr, "load_extra"):
                tr.load_extra(extra)
                break
    methods: dict[str, callable] = {"": tr.translate}
    rows: list[Row] = []
    rng = np.random.default_rng(0)
    sub_x = xt["vertices"][rng.choice(len(xt["vertices"]), min(3000, len(xt["vertices"])), replace=False)]
    sub_y = yt["vertices"][rng.choice(len(yt["vertices"]), min(3000, len(yt["vertices"])), replace=False)]
    t0 = time.time()
    base = LandmarkBaseline(head, sub_x, sub_y)
    log(f"3D-Baseline fitted in {time.time() - t0:.1f} s")
    methods["_3d_baseline"] = base.translate
    try:
        from magic_mirror_addon.translate.vertex_cyclegan import load_vertex_cyclegan

        vc = load_vertex_cyclegan(args.vertex_cyclegan)
        methods["_vertex_cyclegan"] = vc.translate
    except Exception as exc:  # noqa: BLE001 - the comparison is optional; say why it is missing
        log(f"vertex-space CycleGAN not available: {exc}")
    sections = set(args.only.split(",")) if args.only else {"likeness", "domain"}
    if sections == {"speed"}:  # the timing alone, on the held-out shapes (the domain section also prints it)
        return speed_rows(tr, X, args.frames)
    people = {} if args.no_real else enrolled_people(args.media, log)
    if people:
        log(f"real people: {len(people)} enrollments of the development media in {args.media} (read only; "
            f"cached in {CACHE.relative_to(_ROOT)}): {', '.join(people)}")
    if "likeness" in sections:
        from . import _likeness

        n_like = args.likeness_identities or (30 if args.quick else 120)
        real = {k: v[0] for k, v in people.items() if k not in SAME_PERSON}  # one neutral per person
        like_rows, info = _likeness.run_likeness(
            head, _likeness.methods(tr, base.translate, methods.get("_vertex_cyclegan"), log), n_like,
            args.clean_identities or n_like, log, real=real, exclude=tuple(PEOPLE))
        _likeness.print_summary(info)
        if "domain" not in sections:
            return like_rows
    else:
        like_rows = []

    space = metrics.fit_feature_space(sub_y, dim=32)
    half = len(Yh) // 2
    # the same distance on identity codes (expression explained away), in a PCA of training Y1's codes
    code_space = metrics.FeatureSpace(*_code_pca(metrics.identity_code(sub_y[:1500], head), 16))
    yh_codes = metrics.identity_code(Yh, head)

    mm = 1000.0 / np.sqrt(head.n_vertices)  # code distance -> per-vertex RMS millimetres

    def code_distance(a_codes, b_codes):
        return round(metrics.frechet_distance(code_space.project(a_codes) * mm, code_space.project(b_codes) * mm), 2)

    outputs = {}
    for key, fn in methods.items():
        t0 = time.time()
        out = np.concatenate([fn(X[i:i + 100]) for i in range(0, len(X), 100)])
        outputs[key] = out
        log(f"translated {len(X)} held-out shapes{key or ' (ours)'} in {time.time() - t0:.1f} s")
        rows.append(Row(f"theta_error{key}", round(metrics.theta_error(X, out, head), 3), "deg",
                        f"{len(X)} held-out shapes of {n_id} identities; input vs caricature"))
        rows.append(Row(f"identity_ratio{key}", round(metrics.identity_ratio(metrics.identity_code(out, head), person), 4),
                        "", "within-person / between-person spread of the identity code (lower = more consistent)"))
        rows.append(Row(f"domain_distance{key}", round(metrics.domain_distance(space, out, Yh[half:]), 2), "mm^2",
                        "Frechet distance to held-out Y1 (PCA 32 fitted on training Y1)"))
        rows.append(Row(f"domain_distance_id{key}", code_distance(metrics.identity_code(out, head), yh_codes[half:]),
                        "mm^2", "the same on identity codes (expression explained away; PCA 16 of training Y1's codes)"))
    rows.append(Row("domain_distance_identity", round(metrics.domain_distance(space, X, Yh[half:]), 2), "mm^2",
                    "untranslated held-out X vs held-out Y1"))
    rows.append(Row("domain_distance_y_halves", round(metrics.domain_distance(space, Yh[:half], Yh[half:]), 2), "mm^2",
                    "held-out Y1: one half vs the other"))
    Ym = matched_caricatures(data / "Y2.npz", n_id)
    if Ym is not None:  # a set of real caricatures shaped like the translated one: n_id people x 50 mixes
        rows.append(Row("domain_distance_y_matched", round(metrics.domain_distance(space, Ym, Yh[half:]), 2), "mm^2",
                        f"{n_id} caricature identities of Y2 x {N_EXPR_REAL} expression mixes like X's, vs the same "
                        "held-out Y1 half: the distance a translation as good as the data can reach with this "
                        "few people"))
        rows.append(Row("domain_distance_id_y_matched", code_distance(metrics.identity_code(Ym, head), yh_codes[half:]),
                        "mm^2", "the same on identity codes"))
    rows.append(Row("domain_distance_id_identity", code_distance(metrics.identity_code(X, head), yh_codes[half:]), "mm^2",
                    "identity codes: untranslated held-out X vs held-out Y1"))
    rows.append(Row("domain_distance_id_y_halves", code_distance(yh_codes[:half], yh_codes[half:]), "mm^2",
                    "identity codes: held-out Y1 halves"))
    rows.append(Row("identity_ratio_input", round(metrics.identity_ratio(metrics.identity_code(X, head), person), 4),
                    "", "the same for the regular input"))
    zc = tr.latent_to_caricature(tr.encode_regular(X))
    rows.append(Row("identity_ratio_latent", round(metrics.identity_ratio(zc, person), 4), "",
                    "ours, on the caricature latent code G(E_X(x)) itself"))
    methods["_edfm"] = lambda V: (V + ops.face_w[None, :, None] * (V - ops.mean[None])).astype(np.float32)
    out = methods["_edfm"](X)
    rows.append(Row("domain_distance_edfm", round(metrics.domain_distance(space, out, Yh[half:]), 2), "mm^2",
                    "EDFM k = 2 (v + w (v - m)), the floor ours must beat"))
    rows.append(Row("theta_error_edfm", round(metrics.theta_error(X, out, head), 3), "deg", "EDFM k = 2"))
    rows.append(Row("identity_ratio_edfm", round(metrics.identity_ratio(metrics.identity_code(out, head), person), 4),
                    "", "EDFM k = 2"))

    # jitter: 5 held-out identities, noisy expression curves through their own rigs
    ju, js, ji = [], [], []
    for i in range(min(5, n_id)):
        neutral = X[person == i][0]
        seq = jitter_sequence(neutral, _person_rig(ops, neutral), JITTER_FRAMES, seed=100 + i)
        raw = np.concatenate(list(tr.translate_sequence([seq], mu=0.0)))
        smooth = np.concatenate(list(tr.translate_sequence([seq])))
        ji.append(metrics.jitter(seq))
        ju.append(metrics.jitter(raw))
        js.append(metrics.jitter(smooth))
    rows.append(Row("jitter_unsmoothed", round(float(np.mean(ju)), 4), "mm/f^2", f"input {np.mean(ji):.4f}"))
    rows.append(Row("jitter_smoothed", round(float(np.mean(js)), 4), "mm/f^2", "latent smoothing on (default mu)"))
    rows.append(Row("jitter_input", round(float(np.mean(ji)), 4), "mm/f^2", f"weight noise std {JITTER_NOISE}"))

    rows += speed_rows(tr, X, args.frames)

    # VAE reconstruction beside PCA of the same latent size
    rows.append(Row("pca_x_rec_mm", round(_pca_rec_mm(sub_x, X, tr.latent_x), 3), "mm",
                    f"PCA with {tr.latent_x} components fitted on training X"))
    rows.append(Row("pca_y_rec_mm", round(_pca_rec_mm(sub_y, Yh, tr.latent_y), 3), "mm",
                    f"PCA with {tr.latent_y} components fitted on training Y1"))
    try:
        rows.append(Row("vae_x_rec_mm", round(_rec_mm(tr.decode_regular(tr.encode_regular(X)), X), 3), "mm",
                        "VAE_X on held-out X"))
        rows.append(Row("vae_y_rec_mm", round(_rec_mm(tr.decode_caricature(tr.encode_caricature(Yh)), Yh), 3), "mm",
                        "VAE_Y on held-out Y1"))
    except Exception as exc:  # noqa: BLE001 - the VAE_X decoder / VAE_Y encoder are bench-only extras
        log(f"VAE reconstruction not measured here: {exc}")
    for k in ("vae_x_rec_mm", "vae_y_rec_mm"):
        if not any(r.key == k for r in rows) and k in getattr(tr, "meta", {}):
            rows.append(Row(k, tr.meta[k], "mm", "from the training report (model card)"))

    # real people
    if people:
        if len({SAME_PERSON.get(n, n) for n in people}) >= 2:
            frames, pid = [], []
            names = sorted({SAME_PERSON.get(n, n) for n in people})
            for k, (name, (neutral, deltas)) in enumerate(people.items()):
                frames.append(expression_frames(neutral, deltas, N_EXPR_REAL, seed=k))
                pid += [names.index(SAME_PERSON.get(name, name))] * N_EXPR_REAL
            R, pid = np.concatenate(frames), np.asarray(pid)
            for key, fn in methods.items():
                out = np.concatenate([fn(R[i:i + 100]) for i in range(0, len(R), 100)])
                rows.append(Row(f"theta_error_real{key}", round(metrics.theta_error(R, out, head), 3), "deg",
                                f"{len(people)} enrollments of the development media (photos, videos) x {N_EXPR_REAL} expressions"))
                rows.append(Row(f"identity_ratio_real{key}", round(metrics.identity_ratio(
                    metrics.identity_code(out, head), pid), 4), "", f"{len(names)} people"))
            rows.append(Row("identity_ratio_real_input", round(metrics.identity_ratio(metrics.identity_code(R, head), pid), 4),
                            "", "the regular input"))
    meta = {"data": str(data), "translator": str(args.translator or "bundled"), "identities": n_id}
    rows.append(Row("setup", json.dumps(meta), "", ""))
    return like_rows + rows
