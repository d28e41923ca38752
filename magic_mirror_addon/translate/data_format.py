"""Where the translator's training shapes live and how they are read (numpy only).

A data folder holds one npz per domain: ``x.npz`` (regular faces), ``y1.npz`` (caricatures),
``y2.npz`` (caricature identities x expressions), each with ``vertices`` (N, 3260, 3) metres, or
``deltas`` (N, 3260, 3) about the head template, and for X and Y2 ``identity`` (N,) int labels.
A user's own caricatures are a folder of OBJ files in the head template's topology.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import TranslatorDataError

DEFAULT_DATA_DIR = Path("/work/coord/translator_data")
DOMAINS = ("x", "y1", "y2")


def find_domain_files(data_dir: Path) -> dict[str, Path]:
    data_dir = Path(data_dir)
    found = {d: data_dir / f"{d}.npz" for d in DOMAINS if (data_dir / f"{d}.npz").is_file()}
    if "x" not in found or not ({"y1", "y2"} & set(found)):
        raise TranslatorDataError(f"{data_dir} needs x.npz and y1.npz and/or y2.npz (see "
                                  "magic_mirror_addon/translate/data_format.py): make the data set first, "
                                  "or pass --quick for a small synthetic one")
    return found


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
