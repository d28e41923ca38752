"""Where the translator's training shapes live and how they are read (numpy only).

A data folder holds one npz per domain: ``x.npz`` (regular faces), ``y1.npz`` (caricatures),
``y2.npz`` (caricature identities x expressions), each with ``vertices`` (N, 3260, 3) metres, or
``deltas`` (N, 3260, 3) about the head template, and for X and Y2 ``identity`` (N,) int labels.
A user's own caricatures are a folder of OBJ files in the head template's topology.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..paths import CACHE_DIR
from .errors import TranslatorDataError

DEFAULT_DATA_DIR = CACHE_DIR / "translator_data"  # git-ignored: `synthesize-caricature-data -o` it
DOMAINS = ("x", "y1", "y2")


def _find(data_dir: Path, name: str) -> Path | None:
    for cand in (name, name.upper()):
        if (data_dir / f"{cand}.npz").is_file():
            return data_dir / f"{cand}.npz"
    return None


def _complete(data_dir: Path) -> set[str] | None:
    """Names (lower case) the folder's manifest.json lists as written; None without a manifest."""
    import json

    m = Path(data_dir) / "manifest.json"
    if not m.is_file():
        return None
    try:
        files = json.loads(m.read_text()).get("files", {})
    except (OSError, ValueError):
        return set()
    return {Path(str(k)).stem.lower() for k in files}


def find_domain_files(data_dir: Path, need_y: bool = True) -> dict[str, Path]:
    """Domain name -> file; ``x_heldout`` / ``y1_heldout`` too where present (held out of training).
    Where the folder has a manifest.json (a data set being written), only the files it lists count."""
    data_dir = Path(data_dir)
    done = _complete(data_dir)
    found = {d: p for d in DOMAINS + ("x_heldout", "y1_heldout")
             if (p := _find(data_dir, d)) is not None and (done is None or d in done)}
    if "x" not in found or (need_y and not ({"y1", "y2"} & set(found))):
        raise TranslatorDataError(f"{data_dir} needs x.npz and y1.npz and/or y2.npz (see "
                                  "magic_mirror_addon/translate/data_format.py): make the data set first, "
                                  "or pass --quick for a small synthetic one")
    return found


def read_domain(path: Path, template: np.ndarray, labelled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(N, V, 3) float16 millimetres about the template and (N,) identity labels (-1: none) of a domain
    file: ``vertices`` (N, V, 3) metres or ``deltas`` about the template, optional ``identity``; or the
    caricature-identity layout ``neutral`` (I, V, 3), ``deltas`` (I, E, V, 3) expression deltas about each
    neutral, ``valid`` (I, E + 1) and ``identity`` (I,)."""
    tmpl = np.asarray(template, np.float32)
    with np.load(path, allow_pickle=False) as z:
        files = set(z.files)
        if "neutral" in files:
            neutral = z["neutral"].astype(np.float32)
            deltas = z["deltas"]
            valid = z["valid"] if "valid" in files else np.ones((len(neutral), deltas.shape[1] + 1), bool)
            ident = z["identity"].astype(np.int64) if "identity" in files else np.arange(len(neutral))
            n = int(valid.sum())
            u = np.empty((n, tmpl.shape[0], 3), np.float16)
            ids = np.empty(n, np.int64)
            k = 0
            for i in range(len(neutral)):
                base = (neutral[i] - tmpl) * 1000.0
                for e in np.nonzero(valid[i])[0]:
                    u[k] = base if e == 0 else base + deltas[i, e - 1].astype(np.float32) * 1000.0
                    ids[k] = ident[i]
                    k += 1
        else:
            if "vertices" in files:
                u = ((z["vertices"].astype(np.float32) - tmpl) * 1000.0).astype(np.float16)
            else:
                u = (z["deltas"].astype(np.float32) * 1000.0).astype(np.float16)
            ids = z["identity"].astype(np.int64) if "identity" in files else np.full(len(u), -1, np.int64)
    if not labelled:
        ids = np.full(len(u), -1, np.int64)
    return u, ids


def complete_domains(data_dir: Path) -> set[str]:
    """The domains of a folder whose files are written (listed in its manifest.json, or present)."""
    data_dir = Path(data_dir)
    done = _complete(data_dir)
    return {d for d in DOMAINS + ("x_heldout", "y1_heldout")
            if _find(data_dir, d) is not None and (done is None or d in done)}


def read_obj_vertices(path: Path) -> np.ndarray:
    v = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if line.startswith("v "):
                v.append([float(t) for t in line.split()[1:4]])
    return np.asarray(v, np.float32)


def write_obj(path: Path, vertices: np.ndarray, polygons: np.ndarray) -> None:
    with open(path, "w", encoding="utf-8") as f:
        for p in vertices:
            f.write(f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}\n")
        for q in polygons:
            q = [i for i in q if i >= 0]
            f.write("f " + " ".join(str(i + 1) for i in q) + "\n")


def read_obj_folder(folder: Path, head) -> np.ndarray:
    """(N, V, 3) vertices of every OBJ in ``folder`` (template topology, metres, Blender axes)."""
    folder = Path(folder)
    files = sorted(folder.glob("*.obj"))
    if not files:
        raise TranslatorDataError(f"{folder} has no .obj files: export your caricature meshes (the template "
                                  "head's topology, e.g. from Blender with 'Keep Vertex Order') into it")
    out = []
    for p in files:
        try:
            v = read_obj_vertices(p)
        except (OSError, ValueError) as exc:
            raise TranslatorDataError(f"{p} cannot be read ({exc}): re-export it as OBJ") from exc
        if v.shape != (head.n_vertices, 3):
            raise TranslatorDataError(f"{p} has {len(v)} vertices, the template head has {head.n_vertices}: "
                                      "export it from a mesh made from the template head, keeping vertex order")
        out.append(v)
    return np.stack(out)
