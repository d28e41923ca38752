"""``bench translate``'s likeness section: is the caricature of the person, and clean, at strength 0.5-2?

People: the neutrals of held-out regular identities (X_heldout's stream of the data synthesis:
identity i here is X_heldout's identity i, never trained on) and the synthetic enrollment subjects
(magic_mirror_dev/subjects.py ground truth), plus every enrollment found in the repository's cache
(models/cache/bench_translate/*/, out/demo/*/). Per method and strength (metrics.likeness, on the
face after a rigid fit on the skull): likeness_top1, exaggeration_gain, specific_cos; clean_pct (no
new self-intersection outside the lid and lip seams and at most 5 flipped triangles against the
input); region_mm (mean displacement of each region).

Methods beside ours: the 3D-Baseline and the vertex CycleGAN (their strength s blends input and
output linearly, as they have no strength of their own), EDFM (``v + s w (v - m)``: k = 1 + s, so
EDFM k = 2 at strength 1) and the identity map (the floors), and the previous VAE-CycleGAN
translator where its file is present (models/bench_data/vae_cyclegan_translator.npz).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from magic_mirror_addon.mesh.intersect import normal_flips
from magic_mirror_addon.paths import MODELS_DIR, ROOT_DIR
from magic_mirror_addon.translate import metrics
from magic_mirror_addon.translate.regions import region_masks
from magic_mirror_dev.train.data import MAX_FLIPS, head_ops, make_x_identity
from . import Row

STRENGTHS = (0.5, 1.0, 1.5, 2.0)
REGIONS = ("nose", "chin_jaw", "forehead", "ears", "eyes", "mouth", "scalp", "neck", "face")
CACHE = MODELS_DIR / "cache" / "bench_translate"
PREVIOUS = MODELS_DIR / "bench_data" / "vae_cyclegan_translator.npz"
SUBJECT_SEEDS = tuple(range(1, 9))
SEED = 0


def heldout_neutrals(n: int, seed: int = SEED, log=print) -> np.ndarray:
    """(n, V, 3) the neutrals of X_heldout identities 0..n-1 (cached; about 0.5 s each to make)."""
    path = CACHE / f"likeness_neutrals_seed{seed}.npz"
    have = np.zeros((0, 3260, 3), np.float32)
    if path.is_file():
        with np.load(path) as z:
            have = z["vertices"]
    if len(have) < n:
        t0 = time.time()
        new = [make_x_identity(seed, "X_heldout", i, 1)["vertices"][0] for i in range(len(have), n)]
        have = np.concatenate([have, np.stack(new)]).astype(np.float32)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + ".partial.npz")
        np.savez(tmp, vertices=have)
        tmp.replace(path)
        log(f"made {len(new)} held-out neutrals in {time.time() - t0:.0f} s ({path.name})")
    return have[:n]


def people(head, log=print, exclude: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """name -> neutral (V, 3): the synthetic enrollment subjects and the enrollments in the cache
    (less the folders named in ``exclude``: the real people, reported on their own)."""
    from magic_mirror_dev.subjects import subject_shape

    out = {f"subject{s}": subject_shape(head, s)[1].astype(np.float32) for s in SUBJECT_SEEDS}
    found = sorted(CACHE.glob("*/enrollment.npz")) + sorted((ROOT_DIR / "out" / "demo").glob("**/enrollment.npz"))
    if found:
        from magic_mirror_addon.enroll.pipeline import load_enrollment

        for p in found:
            if p.parent.name in exclude:
                continue
            try:
                out[p.parent.name] = np.asarray(load_enrollment(p.parent).neutral, np.float32)
            except Exception as exc:  # noqa: BLE001 - a stale cache entry is skipped, and said
                log(f"skip {p}: {exc}")
    return out


_BEFORE: dict = {}
NEAR_OLD_M = 0.01  # a crossing within 1 cm of one the input already has is that one, moved


def clean(ops, V: np.ndarray, C: np.ndarray) -> bool:
    """No new crossing (edge, triangle) pair outside the seams and <= MAX_FLIPS flipped triangles.
    Where the input already cuts through itself (a synthetic subject's nostril into its lip), a
    crossing of the output within NEAR_OLD_M of the input's crossings is not new."""
    if not np.all(np.isfinite(C)):
        return False
    if normal_flips(C, V, ops.check_triangles) > MAX_FLIPS:
        return False
    key = hash(np.ascontiguousarray(V).tobytes())
    if key not in _BEFORE:  # the input's own crossings, once per input
        ev, tv = ops.checker.intersecting(V)
        near = np.zeros(len(V), bool)
        if len(tv):
            from scipy.spatial import cKDTree

            hit = np.unique(ops.head.triangles[tv].ravel())
            near = cKDTree(V[hit]).query(V, distance_upper_bound=NEAR_OLD_M)[0] < NEAR_OLD_M
        _BEFORE[key] = (set(zip(ev.tolist(), tv.tolist())), near)
    before, near = _BEFORE[key]
    ec, tc = ops.checker.intersecting(C)
    keep = ~near[ops.head.triangles[tc]].any(1) if len(tc) else np.zeros(0, bool)
    ec, tc = ec[keep], tc[keep]
    return all(p in before for p in zip(ec.tolist(), tc.tolist()))


def methods(ours, baseline=None, vertex_cyclegan=None, log=print) -> dict[str, callable]:
    """suffix -> fn(V (N, V, 3), strength) for every method compared."""
    ops = head_ops()
    w = ops.face_w[None, :, None].astype(np.float32)
    m = ops.mean.astype(np.float32)[None]

    def blend(fn):  # strength s moves the input s times along the method's own displacement (fn computed once)
        memo: dict = {}

        def apply(V, s):
            key = (V.__array_interface__["data"][0], V.shape)
            if key not in memo:
                memo[key] = fn(V)
            return V + s * (memo[key] - V)
        return apply

    out = {"": lambda V, s: ours.translate(V, s)}
    if baseline is not None:
        out["_3d_baseline"] = blend(baseline)
    if vertex_cyclegan is not None:
        out["_vertex_cyclegan"] = blend(vertex_cyclegan)
    if PREVIOUS.is_file() and getattr(ours, "source", "") != str(PREVIOUS):
        from magic_mirror_addon.translate.network import read_translator

        prev = read_translator(PREVIOUS)
        out["_vae_cyclegan"] = lambda V, s: prev.translate(V, s)
    out["_edfm"] = lambda V, s: V + s * w * (V - m)
    out["_identity"] = lambda V, s: V.copy()
    return out


def run_likeness(head, fns: dict, n: int, clean_n: int, log=print, real: dict[str, np.ndarray] | None = None,
                 exclude: tuple[str, ...] = ()) -> tuple[list[Row], dict]:
    """Rows of every figure per method and strength, and {(suffix, s): figures} for the summary table.
    ``real``: name -> neutral of people enrolled from real photos or footage, reported as ``*_real``
    (retrieved among everyone, as the other people are)."""
    ops = head_ops()
    X = heldout_neutrals(n, log=log)
    ppl = people(head, log, exclude)
    names = list(ppl)
    real = dict(real or {})
    rnames = list(real)
    V = np.concatenate([X] + [np.stack([d[k] for k in ks]) for d, ks in ((ppl, names), (real, rnames)) if ks])
    is_p = np.arange(len(X), len(X) + len(names))
    is_r = np.arange(len(X) + len(names), len(V))
    face, skull = head.groups["face"], head.groups["scalp"]
    masks = {k: v for k, v in region_masks(head).items() if k in REGIONS}
    table: dict = {}
    rows: list[Row] = []
    for key, fn in fns.items():
        t0 = time.time()
        for s in STRENGTHS:
            C = np.concatenate([fn(V[i:i + 50], s) for i in range(0, len(V), 50)]).astype(np.float32)
            f = metrics.likeness(V, C, ops.mean, face, skull, subset=np.arange(len(X)))
            fp = metrics.likeness(V, C, ops.mean, face, skull, subset=is_p) if len(is_p) else {}
            k = min(clean_n, len(X))
            f["clean_pct"] = 100.0 * np.mean([clean(ops, V[i], C[i]) for i in range(k)])
            if len(is_p):
                f["clean_pct_people"] = 100.0 * np.mean([clean(ops, V[i], C[i]) for i in is_p])
            f.update({f"{k2}_people": v for k2, v in fp.items()})
            if len(is_r):
                fr = metrics.likeness(V, C, ops.mean, face, skull, subset=is_r)
                f.update({f"{k2}_real": v for k2, v in fr.items()})
                f["clean_pct_real"] = 100.0 * np.mean([clean(ops, V[i], C[i]) for i in is_r])
            f["region_mm"] = metrics.region_displacement_mm(V[: len(X)], C[: len(X)], masks)
            table[(key, s)] = f
        log(f"likeness{key or ' (ours)'}: {time.time() - t0:.0f} s")
    floors = [k for k in ("_edfm", "_identity") if k in fns]
    for key in fns:
        for s in STRENGTHS:
            f = table[(key, s)]
            for name in ("likeness_top1", "exaggeration_gain", "specific_cos", "clean_pct", "likeness_top1_people",
                         "exaggeration_gain_people", "specific_cos_people", "clean_pct_people", "likeness_top1_real",
                         "exaggeration_gain_real", "specific_cos_real", "clean_pct_real"):
                if name not in f:
                    continue
                ref = ""
                if key == "":
                    ref = ", ".join(f"{fl[1:]} {table[(fl, s)][name]:.3f}" for fl in floors if name in table[(fl, s)])
                    ref += f" ({len(X)} held-out identities" + (f", {len(is_p)} people" if "people" in name else "") + (
                        f", {len(is_r)} real people of the development media" if "real" in name else "") + ")"
                rows.append(Row(f"{name}{key}_s{s:g}", round(float(f[name]), 3), "%" if "pct" in name else "", ref))
            for r, v in f["region_mm"].items():
                ref = ""
                if key == "":
                    ref = ", ".join(f"{fl[1:]} {table[(fl, s)]['region_mm'][r]:.2f}" for fl in floors)
                rows.append(Row(f"region_mm_{r}{key}_s{s:g}", round(v, 2), "mm", ref))
    return rows, {"table": table, "n": len(X), "people": names, "real": rnames, "clean_n": min(clean_n, len(X))}


def print_summary(info: dict) -> None:
    """One line per method and strength: the likeness figures side by side."""
    t = info["table"]
    keys = sorted({k for k, _ in t}, key=lambda k: (k != "", k))
    print(f"\nlikeness ({info['n']} held-out identities, clean on {info['clean_n']}; people: "
          f"{', '.join(info['people']) or 'none'}; real people (_r, enrolled from the development media, "
          f"../shared/media): {', '.join(info.get('real', [])) or 'none'})")
    print(f"  {'method':<18}{'s':>4}{'top1':>7}{'gain':>7}{'cos':>7}{'clean%':>8}{'top1_p':>8}{'gain_p':>8}"
          f"{'clean_p':>8}{'top1_r':>8}{'gain_r':>8}{'cos_r':>8}{'clean_r':>8}  " + " ".join(f"{r[:8]:>8}" for r in REGIONS))
    for k in keys:
        for s in STRENGTHS:
            f = t[(k, s)]
            print(f"  {(k[1:] or 'ours'):<18}{s:>4g}{f['likeness_top1']:>7.2f}{f['exaggeration_gain']:>7.2f}"
                  f"{f['specific_cos']:>7.2f}{f['clean_pct']:>8.1f}{f.get('likeness_top1_people', float('nan')):>8.2f}"
                  f"{f.get('exaggeration_gain_people', float('nan')):>8.2f}{f.get('clean_pct_people', float('nan')):>8.1f}"
                  f"{f.get('likeness_top1_real', float('nan')):>8.2f}{f.get('exaggeration_gain_real', float('nan')):>8.2f}"
                  f"{f.get('specific_cos_real', float('nan')):>8.2f}{f.get('clean_pct_real', float('nan')):>8.1f}  "
                  + " ".join(f"{f['region_mm'][r]:>8.2f}" for r in REGIONS))
