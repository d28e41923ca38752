"""docs/translator_caricatures.png: people with several expressions, beside their caricatures at
strengths 0.5, 1 and 1.5 (the bundled translator).

Rows are (person, expression); columns the input and the three strengths, each seen from the front
and from 40 degrees. People: held-out synthetic identities of the translator's data set and, where
they are cached, the enrollments of real photos that ``bench translate`` made. The shading is a
small numpy/OpenCV rasterizer (painter's order, smooth normals, 2x supersampled), so the sheet needs
no Blender.

    .venv/bin/python -m magic_mirror_dev.translator_sheet [--data DIR] [--out docs/translator_caricatures.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from magic_mirror_addon.head import load_head
from magic_mirror_addon.mesh.geometry import vertex_normals
from magic_mirror_addon.mesh.rig import evaluate_rig
from magic_mirror_addon.paths import CACHE_DIR

ROOT = Path(__file__).resolve().parent.parent
STRENGTHS = (0.5, 1.0, 1.5)
EXPRESSIONS = {
    "neutral": {},
    "smile": {"mouthSmileLeft": 0.8, "mouthSmileRight": 0.8, "cheekSquintLeft": 0.3, "cheekSquintRight": 0.3},
    "surprise": {"jawOpen": 0.5, "browInnerUpLeft": 0.8, "browInnerUpRight": 0.8, "eyeWideLeft": 0.6,
                 "eyeWideRight": 0.6},
}
SKIN = np.array([178, 194, 231], float)  # BGR


def render(vertices: np.ndarray, triangles: np.ndarray, yaw_deg: float = 0.0, size: int = 192) -> np.ndarray:
    """(size, size, 3) BGR uint8 shaded view of a head (camera looking along +Y, Z up)."""
    ss = 2
    n = size * ss
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    rot = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    v = np.asarray(vertices, np.float64) @ rot.T
    vn = vertex_normals(v, triangles).astype(np.float64)
    p = v[triangles]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    visible = fn[:, 1] < 0
    order = np.argsort(p[:, :, 1].mean(1))[::-1]
    order = order[visible[order]]
    light = np.array([-0.35, -0.8, 0.5])
    light /= np.linalg.norm(light)
    nt = vn[triangles].mean(1)
    nt /= np.linalg.norm(nt, axis=1, keepdims=True) + 1e-12
    shade = 0.25 + 0.75 * np.clip(nt @ light, 0, 1)
    img = np.full((n, n, 3), 255, np.uint8)
    scale = n / 0.30
    xy = np.stack([(p[:, :, 0] + 0.15) * scale, (0.135 - p[:, :, 2]) * scale], -1)
    pts = np.round(xy * 16).astype(np.int32)
    for t in order:
        col = tuple(float(x) for x in np.clip(SKIN * shade[t], 0, 255))
        cv2.fillConvexPoly(img, pts[t], col, lineType=cv2.LINE_AA, shift=4)
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)


def weights(head, mix: dict[str, float]) -> np.ndarray:
    w = np.zeros(len(head.expression_names), np.float32)
    for k, x in mix.items():
        w[head.expression_names.index(k)] = x
    return w


def people(data: Path, n_synthetic: int = 3) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(label, neutral, 46 deltas) of held-out synthetic identities and cached real enrollments."""
    from magic_mirror_dev.train.data import head_ops
    from magic_mirror_dev.bench.translate import CACHE, PEOPLE, _person_rig

    out = []
    ops = head_ops()
    with np.load(data / "X_heldout.npz") as z:
        v, ident = z["vertices"], z["identity"]
    for i in range(n_synthetic):
        neutral = v[ident == i][0]
        out.append((f"held-out synthetic {i}", neutral, _person_rig(ops, neutral)))
    for name in PEOPLE:
        f = CACHE / name / "enrollment.npz"
        if f.is_file() and name != "obama2":
            with np.load(f) as z:
                out.append((f"photo: {name}", z["neutral"].astype(np.float32), z["expression_deltas"].astype(np.float32)))
    return out


def sheet(data: Path, translator=None, size: int = 160) -> np.ndarray:
    from magic_mirror_addon.translate import load_translator

    head = load_head()
    tr = translator or load_translator()
    rows = []
    label_w = 190
    for label, neutral, deltas in people(data):
        for ename, mix in EXPRESSIONS.items():
            x = evaluate_rig(neutral, deltas, weights(head, mix))
            shapes = [x] + [tr.translate(x, strength=s) for s in STRENGTHS]
            tiles = [np.concatenate([render(v, head.triangles, 0, size), render(v, head.triangles, 40, size)], 1)
                     for v in shapes]
            row = np.concatenate(tiles, 1)
            lab = np.full((size, label_w, 3), 255, np.uint8)
            cv2.putText(lab, label, (6, size // 2 - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
            cv2.putText(lab, ename, (6, size // 2 + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (90, 90, 90), 1, cv2.LINE_AA)
            rows.append(np.concatenate([lab, row], 1))
    head_row = np.full((28, rows[0].shape[1], 3), 255, np.uint8)
    for k, title in enumerate(["input"] + [f"caricature, strength {s:g}" for s in STRENGTHS]):
        cv2.putText(head_row, title, (label_w + k * 2 * size + 8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return np.concatenate([head_row] + rows, 0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=CACHE_DIR / "translator_data")
    p.add_argument("--translator", type=Path, default=None)
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "translator_caricatures.png")
    a = p.parse_args(argv)
    from magic_mirror_addon.translate import load_translator

    img = sheet(a.data, load_translator(a.translator))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(a.out), img)
    print(f"wrote {a.out} ({img.shape[1]}x{img.shape[0]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
