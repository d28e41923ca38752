"""The paired latent translator: G fitted on (regular face, its caricature) pairs (numpy + scipy).

Every caricature the data synthesis makes has the regular face it was made from. Here each training
identity (a regular neutral as X's are made: prior identity + free-form detail) gets one caricature
style of the Y1 recipe (data.py ``sample_style``: scaled identity deviation, low-pass EDFM, Sela
curvature and local feature gradient scales, cranium stretch), and that style at every exaggeration
level s (``CaricatureStyle.scaled(s)``, s = 0.5, 1, 1.5, 2). The translator of level s is the
ridge regression (L_pair: squared error of the displacement, supervised) from the input's identity
code [z, 1] to the displacement ``y_s - x``: the caricature the domain makes of that person, averaged
over the domain's styles. The shared part (every style's bigger nose) and the person's own part
(their deviation exaggerated) are both in it. The displacement fields are low-passed on the mesh
(``S = (M + t L)^-1 M``) so that they stay smooth at strength 2, and each level is fitted on its own
targets, so strength 2 is the level-2 caricature, not an extrapolation.

The fit also uses each style on the mean head as a control variate (``fit_maps``), and fits the
levels from CLEAN_FROM on only on the targets that are clean caricatures (``check_pairs``).

``build(out, identities, seed)`` synthesizes and checks the pairs (cached in
models/cache/translator_pairs/), fits, and writes ``translator.npz``
(magic_mirror_addon/translate/paired.py reads it), ``report.json`` and the model card README.md.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from magic_mirror_addon.head import load_head
from magic_mirror_addon.paths import CACHE_DIR
from magic_mirror_addon.translate.paired import KIND
from .data import (FEATURE_NAMES, CaricatureStyle, _rng, exaggerate, free_form_detail, head_ops,
                   sample_clean_identity, sample_style, shape_ok)

LEVELS = (0.5, 1.0, 1.5, 2.0)
PAIR_DOMAIN = 21  # random stream of the pairs (data.py DOMAINS uses 1-13)
RIDGE = 2e-2  # ridge weight relative to the mean squared code (dimensionless)
# m^2, per level: low-pass of the person's displacement fields (1e-4: about 1 cm of heat smoothing)
SMOOTH_T = (1e-4, 1e-4, 2e-4, 2e-4)
CLEAN_FROM = 1.5  # levels from here on are fitted on the clean targets only (data.shape_ok)
SMOOTH_SHARED_T = 1e-4  # m^2: low-pass of the change shared by all
IDENTITY_GAIN = 0.05  # every pair's caricature of level s also scales the face's identity deviation by 1 + 0.05 s
CHUNK = 25
PAIRS_DIR = CACHE_DIR / "translator_pairs"  # git-ignored: the synthesized pairs, reused by a rebuild
REBUILD = "./mm cli train-translator --out models/translator"


def identity_encoder(head) -> np.ndarray:
    """(K, 3V) E_X: the identity rows of the pseudo-inverse of [identity basis; expression deltas],
    so that ``E_X (x - m)`` is the identity code of a joint least-squares fit (metrics.identity_code)."""
    b = head.identity_basis.reshape(len(head.identity_basis), -1).astype(np.float64)
    d = head.expression_deltas.reshape(len(head.expression_deltas), -1).astype(np.float64)
    pinv = np.linalg.pinv(np.concatenate([b, d]).T)  # (K + 46, 3V)
    return pinv[: len(b)]


def make_pair(seed: int, index: int, levels=LEVELS, head_path: str | None = None) -> dict:
    """One regular neutral (as X's) and its caricature in one random Y1 style at every level."""
    ops = head_ops(head_path)
    rng = _rng(seed, PAIR_DOMAIN, index)
    while True:
        coef, plain = sample_clean_identity(ops, rng, rng.uniform(0.8, 1.2))
        x = plain + free_form_detail(ops, plain, rng, rng.uniform(0.3, 1.0) * 1e-3)
        if shape_ok(ops, x, plain, intersections=False):
            break
    style = sample_style(rng)
    ys = np.stack([exaggerate(ops, coef, x, style.scaled(s)) for s in levels])
    return {"x": x.astype(np.float32), "y": ys.astype(np.float32), "style": style.vector()}


def style_from_vector(v: np.ndarray) -> CaricatureStyle:
    """The inverse of ``CaricatureStyle.vector`` (features at 1 are left out)."""
    v = [float(a) for a in v]
    feats = {n: f for n, f in zip(FEATURE_NAMES, v[5:]) if f != 1.0}
    return CaricatureStyle(v[0], v[1], v[2], feats or None, v[3], v[4])


def mean_head_caricatures(ops, styles: np.ndarray, levels=LEVELS) -> np.ndarray:
    """(N, L, V, 3) each pair's style applied to the mean head at every level: the change that style
    makes to everyone (the control variate of the fit, ``fit_maps``)."""
    coef = np.zeros(len(ops.head.identity_basis), np.float32)
    return np.stack([np.stack([exaggerate(ops, coef, ops.mean, style_from_vector(v).scaled(s)) for s in levels])
                     for v in styles]).astype(np.float32)


def mean_head_styles(path: Path, ops, styles: np.ndarray, log=print) -> np.ndarray:
    """``mean_head_caricatures`` of every pair, cached in ``path`` (extended when there are more pairs)."""
    have = np.zeros((0, len(LEVELS), ops.head.n_vertices, 3), np.float32)
    if path.is_file():
        with np.load(path) as z:
            if np.allclose(z["styles"][: len(styles)], styles[: len(z["styles"])]):
                have = z["y"]
    if len(have) < len(styles):
        t0 = time.time()
        new = [have]
        for i in range(len(have), len(styles), CHUNK):
            new.append(mean_head_caricatures(ops, styles[i:i + CHUNK]))
            log(f"styles on the mean head {min(i + CHUNK, len(styles))}/{len(styles)} ({time.time() - t0:.0f} s)")
        have = np.concatenate(new)
        tmp = path.with_name(path.stem + ".partial.npz")
        np.savez(tmp, y=have, styles=styles)
        tmp.replace(path)
    return have[: len(styles)]


def check_pairs(path: Path, ops, pairs: dict[str, np.ndarray], log=print) -> np.ndarray:
    """(N, L) bool: is each target a clean caricature of its regular face (data.shape_ok: no
    self-intersection outside the seams, <= 5 flips, no collapsed triangle)? Cached in ``path``."""
    x, y = pairs["x"], pairs["y"]
    have = np.zeros((0, y.shape[1]), bool)
    if path.is_file():
        with np.load(path) as z:
            if np.array_equal(z["x0"], x[0]):
                have = z["ok"][: len(x)]
    t0 = time.time()
    rows = [have]
    for i in range(len(have), len(x)):
        rows.append(np.array([[shape_ok(ops, y[i, k].astype(np.float64), x[i].astype(np.float64))
                               for k in range(y.shape[1])]]))
        if (i + 1) % 100 == 0:
            log(f"checked targets {i + 1}/{len(x)} ({time.time() - t0:.0f} s)")
    ok = np.concatenate(rows)
    if len(ok) > len(have):
        tmp = path.with_name(path.stem + ".partial.npz")
        np.savez(tmp, ok=ok, x0=x[0])
        tmp.replace(path)
    return ok


def synthesize_pairs(path: Path, n: int, seed: int, levels=LEVELS, log=print) -> dict[str, np.ndarray]:
    """``n`` pairs in ``path`` (npz), written every CHUNK pairs and resumed from what is there."""
    have: dict[str, list] = {"x": [], "y": [], "style": []}
    if path.is_file():
        with np.load(path) as z:
            if int(z["seed"]) == seed and np.allclose(z["levels"], levels):
                have = {k: list(z[k]) for k in have}
    t0 = time.time()
    start = len(have["x"])
    for i in range(start, n):
        p = make_pair(seed, i, levels)
        for k in have:
            have[k].append(p[k])
        if (i + 1) % CHUNK == 0 or i + 1 == n:
            tmp = path.with_name(path.stem + ".partial.npz")
            np.savez(tmp, seed=seed, levels=np.asarray(levels), **{k: np.stack(v) for k, v in have.items()})
            tmp.replace(path)
            rate = (time.time() - t0) / max(i + 1 - start, 1)
            log(f"pairs {i + 1}/{n} ({rate:.2f} s each, {rate * (n - i - 1) / 60:.1f} min left)")
    return {k: np.stack(v[:n]) for k, v in have.items()}


def lowpass_columns(ops, fields: np.ndarray, t: float) -> np.ndarray:
    """(C, V, 3) displacement fields -> the same smoothed by ``(M + t L)^-1 M`` (t in m^2)."""
    if t <= 0:
        return fields
    from magic_mirror_addon.mesh.laplacian import factorize_spd
    import scipy.sparse as sp

    f = factorize_spd(sp.diags(ops.mass) + t * ops.lap)
    c, v, _ = fields.shape
    rhs = (ops.mass[:, None, None] * fields.transpose(1, 0, 2)).reshape(v, -1)
    return f.solve(rhs).reshape(v, c, 3).transpose(1, 0, 2)


def fit_maps(x: np.ndarray, y: np.ndarray, encoder: np.ndarray, mean: np.ndarray, ridge: float = RIDGE,
             smooth_t=SMOOTH_T, ops=None, smooth_shared_t: float | None = None,
             y_mean_head: np.ndarray | None = None, identity_gain: float = 0.0, levels=LEVELS,
             ok: np.ndarray | None = None) -> np.ndarray:
    """(L, K + 1, 3V): per level the ridge map [z, 1] -> y_level - x (L_pair), low-passed on the mesh:
    the person's columns with ``smooth_t`` (one value, or one per level), the change shared by all (the last row) with
    ``smooth_shared_t`` (default the same).

    ``y_mean_head`` (N, L, V, 3): each pair's style on the mean head. Its change is subtracted from
    the pair's target and its average over all pairs added back: the expected target is the same,
    but the part of the random style that every face gets alike (how much this style grows the
    nose) no longer reaches the person's columns as noise (a control variate).

    ``identity_gain`` g: the target of level s gains ``g s w (x - m)`` (w the face mask of data.py):
    the style (a) of the data, scaled identity deviation, always on a little.

    ``ok`` (N, L) bool: the targets that are clean caricatures (data.shape_ok against the pair's
    regular face); each level is fitted on its clean targets only, as the data keeps only clean shapes."""
    n = len(x)
    if identity_gain:
        w = head_ops().face_w[None, :, None]
        dev = w * (np.asarray(x, np.float64) - np.asarray(mean, np.float64).reshape(1, -1, 3))
        y = y.astype(np.float64) + identity_gain * np.asarray(levels, np.float64)[None, :, None, None] * dev[:, None]
    if y_mean_head is not None:
        m = np.asarray(mean, np.float64).reshape(1, 1, -1, 3)
        common = y_mean_head.astype(np.float64) - m
        okw = ok[:, :, None, None].astype(np.float64)  # each level's average over the targets it is fitted on
        y = y.astype(np.float64) - common + (common * okw).sum(0, keepdims=True) / np.maximum(okw.sum(0), 1)
    z = (x.reshape(n, -1).astype(np.float64) - mean) @ encoder.T
    f_all = np.concatenate([z, np.ones((n, 1))], 1)
    ok = np.ones(y.shape[:2], bool) if ok is None else np.asarray(ok, bool)
    maps = []
    ts_person = np.broadcast_to(np.asarray(smooth_t, np.float64), (y.shape[1],))
    for lev in range(y.shape[1]):
        rows = np.flatnonzero(ok[:, lev])
        f = f_all[rows]
        reg = ridge * np.mean(z[rows] ** 2) * len(rows) * np.eye(f.shape[1])
        reg[-1, -1] = 0.0  # the shared change is not shrunk
        t = (y[rows, lev] - x[rows]).reshape(len(rows), -1).astype(np.float64)
        w = np.linalg.solve(f.T @ f + reg, f.T @ t)  # (K + 1, 3V)
        if ops is not None:
            w = w.reshape(len(w), -1, 3)
            ts = ts_person[lev] if smooth_shared_t is None else smooth_shared_t
            w = np.concatenate([lowpass_columns(ops, w[:-1], ts_person[lev]), lowpass_columns(ops, w[-1:], ts)])
            w = w.reshape(len(w), -1)
        maps.append(w)
    return np.stack(maps).astype(np.float32)


def write_translator(path: Path, encoder: np.ndarray, mean: np.ndarray, levels, maps: np.ndarray, meta: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, kind=np.array(KIND), meta=np.array(json.dumps(meta)), mean=mean.astype(np.float32),
             encoder=encoder.astype(np.float32), levels=np.asarray(levels, np.float32), maps=maps)
    tmp.replace(path)


def build(out: Path, identities: int = 500, seed: int = 0, ridge: float = RIDGE, smooth_t=SMOOTH_T,
          smooth_shared_t: float = SMOOTH_SHARED_T, log=print) -> Path:
    """Synthesize the pairs, fit every level, write ``out/translator.npz`` and ``out/report.json``."""
    t0 = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    head = load_head()
    ops = head_ops()
    PAIRS_DIR.mkdir(parents=True, exist_ok=True)
    pairs = synthesize_pairs(PAIRS_DIR / f"pairs_seed{seed}.npz", identities, seed, LEVELS, log)
    ym = mean_head_styles(PAIRS_DIR / f"mean_head_seed{seed}.npz", ops, pairs["style"], log)
    ok = check_pairs(PAIRS_DIR / f"pairs_ok_seed{seed}.npz", ops, pairs, log)
    fit_ok = ok | (np.asarray(LEVELS) < CLEAN_FROM)[None]
    t_pairs = time.time() - t0
    encoder = identity_encoder(head)
    mean = head.vertices.reshape(-1).astype(np.float64)
    held = max(1, len(pairs["x"]) // 10)  # the last tenth checks the fit
    maps = fit_maps(pairs["x"][:-held], pairs["y"][:-held], encoder, mean, ridge, smooth_t, ops, smooth_shared_t,
                    ym[:-held], IDENTITY_GAIN, LEVELS, fit_ok[:-held])
    xh, yh = pairs["x"][-held:], pairs["y"][-held:]
    zh = (xh.reshape(held, -1) - mean) @ encoder.T
    err = {}
    for i, s in enumerate(LEVELS):
        pred = xh + (zh @ maps[i][:-1] + maps[i][-1]).reshape(xh.shape)
        err[f"pair_err_mm_s{s:g}"] = round(float(np.linalg.norm(pred - yh[:, i], axis=2).mean() * 1000), 3)
        err[f"pair_disp_mm_s{s:g}"] = round(float(np.linalg.norm(yh[:, i] - xh, axis=2).mean() * 1000), 3)
    meta = {"n_vertices": head.n_vertices, "latent": int(encoder.shape[0]), "levels": list(LEVELS),
            "pairs": int(len(pairs["x"]) - held), "seed": seed, "ridge": ridge,
            "smooth_t_m2": np.broadcast_to(smooth_t, (len(LEVELS),)).tolist(),
            "smooth_shared_t_m2": smooth_shared_t, "control_variate": "each style on the mean head",
            "identity_gain": IDENTITY_GAIN,
            "clean_targets_pct": [round(float(v) * 100, 1) for v in ok.mean(0)], "clean_only_from_level": CLEAN_FROM,
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "minutes": {"pairs": round(t_pairs / 60, 2), "total": round((time.time() - t0) / 60, 2)}, **err}
    write_translator(out / "translator.npz", encoder, mean, LEVELS, maps, meta)
    (out / "report.json").write_text(json.dumps(meta, indent=1) + "\n")
    (out / "README.md").write_text(model_card(out / "translator.npz", meta))
    log(json.dumps(meta))
    return out / "translator.npz"


def model_card(path: Path, meta: dict) -> str:
    """The model card (README.md beside translator.npz): what it is, how it was made, its checksum."""
    import hashlib

    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    fit = "\n".join(f"| {s:g} | {meta[f'pair_disp_mm_s{s:g}']} | {meta[f'pair_err_mm_s{s:g}']} |" for s in meta["levels"])
    return f"""# Caricature translator: `translator.npz`

The paired latent translator (design and ablation: `docs/translator.md`). Inference:
`magic_mirror_addon/translate/paired.py` (numpy; `load_translator()`). Plain arrays (npz, no pickle):
`encoder` (E_X: identity code of a joint identity + expression fit, {meta['latent']} x 3V), `mean` (the
mean head), `levels` (trained strengths {meta['levels']}) and `maps` (one ridge map [z, 1] -> displacement
per level, low-passed on the mesh with t = {meta['smooth_t_m2']} m^2).

- `translator.npz`: {path.stat().st_size / 1e6:.2f} MB, sha256 `{sha}`
- built {meta['date']} by `{REBUILD}` in {meta['minutes']['total']} minutes ({meta['minutes']['pairs']} of
  them synthesizing and checking the pairs; from nothing, without models/cache/translator_pairs/, that
  part takes about 13 CPU minutes: 5.4 synthesizing, 6.8 checking, 0.3 the styles on the mean head),
  seed {meta['seed']}

## Data
{meta['pairs']} training identities (plus a tenth held out for the fit check), made as the regular
domain X is (prior identity + free-form detail; `magic_mirror_dev/train/data.py`), each with one
caricature style of the Y1 recipe (scaled identity deviation, low-pass EDFM, Sela curvature and
local feature gradient scales, cranium stretch) at every level: `CaricatureStyle.scaled(s)`.
Clean targets (data.shape_ok against the regular face) per level: {meta['clean_targets_pct']} %; the
levels from {meta['clean_only_from_level']} on are fitted on their clean targets only, the lower ones on all.
Derived from the CC0 head model only; licence CC0 like it.

## Fit (held-out pairs: mean per-vertex mm)
| level s | caricature displacement | error of the translator |
|---|---|---|
{fit}

The error is mostly the style the translator cannot know: each pair's style is drawn at random,
and the translator gives the domain's caricature of that person averaged over the styles.
At inference `paired.py` adds two steps that hold no weights: the fold-aware limiter (`limit_gaps`)
and the crossing guard (`guard_crossings`); `docs/translator.md` says what each does.
Figures on held-out people: `./mm bench translate` (README).
"""
