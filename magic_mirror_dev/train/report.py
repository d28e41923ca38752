"""Training report of the translator: loss curves (PNG) and held-out metrics (report.json)."""

from __future__ import annotations

import json
import time

import numpy as np


def plot_curves(history: dict, path, width: int = 900, panel_h: int = 150) -> None:
    """One panel per loss (log scale), one row of panels per phase, drawn with OpenCV."""
    import cv2

    rows = []
    for ph in ("vae_x", "vae_y", "gan"):
        if ph not in history or not history[ph]:
            continue
        keys = history[ph + "_keys"]
        a = np.asarray(history[ph], np.float64)
        for j, k in enumerate(keys):
            y = a[:, 2 + j]
            if not np.isfinite(y).all() or np.all(y == 0):
                continue
            img = np.full((panel_h, width, 3), 255, np.uint8)
            ly = np.log10(np.maximum(np.abs(y), 1e-8))
            lo, hi = ly.min(), ly.max() + 1e-9
            xs = 60 + (a[:, 0] - a[0, 0]) / max(a[-1, 0] - a[0, 0], 1) * (width - 80)
            ys = panel_h - 20 - (ly - lo) / (hi - lo) * (panel_h - 40)
            cv2.polylines(img, [np.stack([xs, ys], 1).astype(np.int32)], False, (180, 60, 20), 1, cv2.LINE_AA)
            cv2.putText(img, f"{ph} {k}: {y[0]:.4g} -> {y[-1]:.4g} (log scale, steps {int(a[0, 0])}-{int(a[-1, 0])})",
                        (60, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
            cv2.putText(img, f"{10 ** hi:.3g}", (2, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (80, 80, 80), 1)
            cv2.putText(img, f"{10 ** lo:.3g}", (2, panel_h - 20), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (80, 80, 80), 1)
            rows.append(img)
    if not rows:
        rows = [np.full((panel_h, width, 3), 255, np.uint8)]
        cv2.putText(rows[0], "no steps recorded", (60, 70), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1)
    cv2.imwrite(str(path), np.concatenate(rows, 0))


def pca_error(train: np.ndarray, test: np.ndarray, k: int, rng, max_rows: int = 6000) -> float:
    """Mean per-vertex error (mm) of a k-component PCA fitted on ``train`` (N, V, 3) mm, on ``test``."""
    idx = rng.choice(len(train), min(len(train), max_rows), replace=False)
    from .train_translator import randomized_pca

    a = train[idx].reshape(len(idx), -1).astype(np.float32)
    m = a.mean(0)
    _, vt = randomized_pca(a - m, k, rng)
    t = test.reshape(len(test), -1).astype(np.float32) - m
    r = (t @ vt.T) @ vt - t
    return float(np.linalg.norm(r.reshape(len(test), -1, 3), axis=2).mean())


def identity_ratio(C: np.ndarray, ids: np.ndarray) -> float:
    """Mean distance (per vertex) between shapes of the same identity over that between different
    identities (lower: the identity is kept more consistently across expressions)."""
    f = C.reshape(len(C), -1).astype(np.float64)
    d = np.sqrt(((f[:, None] - f[None]) ** 2).sum(-1))
    same = ids[:, None] == ids[None]
    off = ~np.eye(len(C), dtype=bool)
    return float(d[same & off].mean() / d[~same].mean())


def write_report(tr) -> dict:
    import torch

    from magic_mirror_addon.translate.network import read_translator
    from magic_mirror_addon.translate.theta import theta
    from .train_translator import LATENT_X, LATENT_Y

    rng = np.random.default_rng(7)
    out = tr.out
    plot_curves(tr.prog.history, out / "loss_curves.png")
    rep: dict = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                 "minutes": {k: round(v / 60, 2) for k, v in tr.prog.elapsed.items() if not k.startswith("_limit")},
                 "final_losses": {}}
    for ph in ("vae_x", "vae_y", "gan"):
        if tr.prog.history.get(ph):
            last = np.asarray(tr.prog.history[ph][-20:])[:, 2:].mean(0)
            rep["final_losses"][ph] = dict(zip(tr.prog.history[ph + "_keys"], np.round(last, 5).tolist()))
            rep.setdefault("steps", {})[ph] = int(tr.prog.history[ph][-1][0])
    # reconstruction of held-out shapes vs a PCA of the same latent size
    with torch.no_grad():
        for name, vae, mean, k in (("x", tr.vae_x, tr.mx, LATENT_X), ("y", tr.vae_y, tr.my, LATENT_Y)):
            doms = [tr.data[n] for n in (("x",) if name == "x" else ("y1", "y2")) if n in tr.data]
            test = np.concatenate([d.u[d.held] for d in doms])[:400].astype(np.float32)
            train = np.concatenate([d.u[~d.held] for d in doms])
            if not len(test):
                continue
            u = torch.from_numpy(test - mean.reshape(1, -1, 3))
            rec = torch.cat([vae.decode(vae.encode(u[s:s + 128])[0]) for s in range(0, len(u), 128)]).numpy()
            rep[f"vae_{name}_rec_mm"] = round(float(np.linalg.norm(rec - u.numpy(), axis=2).mean()), 4)
            rep[f"pca{k}_{name}_rec_mm"] = round(pca_error(train, test, k, rng), 4)
            rep[f"mean_shape_{name}_rec_mm"] = round(float(np.linalg.norm(u.numpy(), axis=2).mean()), 4)
    # translation of held-out regular shapes
    t = read_translator(out / "translator.npz")
    x = tr.data["x"]
    hi = np.nonzero(x.held)[0]
    if len(hi):
        sel = hi[:200]
        V = (x.u[sel].astype(np.float32) + tr.template_mm) / 1000.0
        C = t.caricature(V)
        th_in, th_out = theta(V, tr.head), theta(C, tr.head)
        rep["theta_error_deg"] = round(float(np.degrees(np.abs(th_out - th_in)).mean()), 3)
        rep["caricature_displacement_mm"] = round(float(np.linalg.norm(C - V, axis=2).mean() * 1000), 3)
        ids = x.ids[sel]
        if len(np.unique(ids)) > 1:
            from magic_mirror_addon.translate.metrics import identity_code, identity_ratio as code_ratio

            rep["identity_ratio_input"] = round(code_ratio(identity_code(V, tr.head), ids), 4)
            rep["identity_ratio"] = round(code_ratio(identity_code(C, tr.head), ids), 4)
            rep["vertex_distance_ratio"] = round(identity_ratio(C, ids), 4)
        t0 = time.perf_counter()
        for i in range(20):
            t.caricature(V[i % len(V)])
        rep["translate_ms"] = round((time.perf_counter() - t0) / 20 * 1000, 2)
    (out / "report.json").write_text(json.dumps(rep, indent=1))
    print(json.dumps(rep, indent=1), flush=True)
    return rep
