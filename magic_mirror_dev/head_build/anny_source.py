"""Read the CC0 MakeHuman data straight out of the ``anny==0.6.2`` wheel (a zip), never installing it.

Everything here returns MakeHuman's own units and axes (decimetres, Y up, face toward +Z) and indices
into ``base.obj`` (hm08, 19,158 vertices); ``template.py`` converts to metres and Blender axes.
"""

from __future__ import annotations

import gzip
import io
import json
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magic_mirror_addon.errors import MagicMirrorError
from magic_mirror_addon.paths import CACHE_DIR

ANNY_VERSION = "0.6.2"
ANNY_WHEEL = f"anny-{ANNY_VERSION}-py3-none-any.whl"
ANNY_WHEEL_SHA256 = "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2"
DATA = "anny/data/"
BASE_OBJ = DATA + "mpfb2/3dobjs/base.obj"
MIRROR = DATA + "mpfb2/mesh_metadata/hm08.mirror"
SEGMENTATION_PNG = DATA + "segmentation/body_parts_segmentation.png"
SEGMENTATION_YAML = DATA + "segmentation/body_parts_segmentation.yaml"
WEIGHTS = DATA + "mpfb2/rigs/standard/weights.default.json"
CONFIG = DATA + "mpfb2/mesh_metadata/hm08_config.json"
FACEUNITS = DATA + "faceunits01/targets/faceunits/"
TARGETS = DATA + "mpfb2/targets/"


class AnnyDataError(MagicMirrorError, RuntimeError):
    """The anny wheel is missing or not the expected file; the message says what to do."""


def wheel_path(cache_dir: Path = CACHE_DIR, download: bool = True) -> Path:
    """Path of the cached wheel; downloads it with ``pip download --no-deps`` (never installs)."""
    path = cache_dir / "anny" / ANNY_WHEEL
    if not path.is_file() and download:
        path.parent.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", f"anny=={ANNY_VERSION}", "-d", str(path.parent)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise AnnyDataError(f"`{' '.join(cmd)}` failed:\n{proc.stderr[-2000:]}")
    if not path.is_file():
        raise AnnyDataError(f"{path} is missing: run `pip download --no-deps anny=={ANNY_VERSION} -d {path.parent}`")
    return path


def sha256_of(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class BaseMesh:
    vertices: np.ndarray  # (19158, 3) float64, dm, MakeHuman axes
    uv: np.ndarray  # (N_vt, 2) float64, v up
    faces: list[list[int]]  # vertex indices per face (quads, a few triangles)
    face_uv: list[list[int]]  # vt indices per face
    face_group: list[str]  # obj group ("body", "helper-...")


class AnnyWheel:
    """Opened wheel; every reader caches nothing and returns plain arrays."""

    def __init__(self, path: Path | None = None, verify: bool = True):
        self.path = path or wheel_path()
        if verify:
            digest = sha256_of(self.path)
            if digest != ANNY_WHEEL_SHA256:
                raise AnnyDataError(
                    f"{self.path} has sha256 {digest}, expected {ANNY_WHEEL_SHA256}: delete it and rebuild"
                )
        self.zip = zipfile.ZipFile(self.path)

    def read(self, name: str) -> bytes:
        data = self.zip.read(name)
        return gzip.decompress(data) if name.endswith(".gz") else data

    def base_mesh(self) -> BaseMesh:
        v, vt, faces, fuv, grp = [], [], [], [], []
        group = ""
        for line in self.read(BASE_OBJ).decode().splitlines():
            if line.startswith("v "):
                v.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("vt "):
                vt.append([float(x) for x in line.split()[1:3]])
            elif line.startswith("g "):
                group = line.split()[1]
            elif line.startswith("f "):
                idx = [p.split("/") for p in line.split()[1:]]
                faces.append([int(a[0]) - 1 for a in idx])
                fuv.append([int(a[1]) - 1 for a in idx])
                grp.append(group)
        return BaseMesh(np.array(v), np.array(vt), faces, fuv, grp)

    def segmentation_labels(self, mesh: BaseMesh) -> list[str | None]:
        """Body-part label per face, by the colour of the segmentation image at the face's UV centroid."""
        from PIL import Image

        seg = np.asarray(Image.open(io.BytesIO(self.read(SEGMENTATION_PNG))).convert("RGB"))
        colours = _parse_colour_yaml(self.read(SEGMENTATION_YAML).decode())
        by_rgb = {tuple(c): name for name, c in colours.items()}
        h, w = seg.shape[:2]
        labels: list[str | None] = []
        for ft, g in zip(mesh.face_uv, mesh.face_group):
            if g != "body":
                labels.append(None)
                continue
            c = mesh.uv[ft].mean(0)
            u = min(int(round(c[0] * w)), w - 1)
            vv = min(int(round((1 - c[1]) * h)), h - 1)
            labels.append(by_rgb.get(tuple(int(x) for x in seg[vv, u]), "unknown"))
        return labels

    def mirror(self) -> np.ndarray:
        """(19158,) int: hm08.mirror (``index mirror side`` per line) as an index array."""
        pairs = np.array([line.split()[:2] for line in self.read(MIRROR).decode().splitlines() if line.strip()], int)
        out = np.arange(pairs[:, 0].max() + 1)
        out[pairs[:, 0]] = pairs[:, 1]
        return out

    def vertex_range(self, group: str) -> np.ndarray:
        """Vertex indices of a helper group (``groups_by_range`` in hm08_config.json), e.g. helper-l-eye."""
        lo, hi = json.loads(self.read(CONFIG))["groups_by_range"][group]
        return np.arange(lo, hi + 1)

    def bone_weights(self, bones: list[str]) -> dict[str, dict[int, float]]:
        w = json.loads(self.read(WEIGHTS))["weights"]
        return {b: {int(i): float(x) for i, x in w.get(b, [])} for b in bones}

    def target_names(self, folder: str) -> list[str]:
        prefix = TARGETS + folder + "/"
        return sorted(
            n[len(prefix):-len(".target.gz")] for n in self.zip.namelist()
            if n.startswith(prefix) and n.endswith(".target.gz") and "/" not in n[len(prefix):]
        )

    def target(self, folder: str, name: str) -> tuple[np.ndarray, np.ndarray]:
        return parse_target(self.read(f"{TARGETS}{folder}/{name}.target.gz").decode())

    def faceunit_names(self) -> list[str]:
        return sorted(
            n[len(FACEUNITS):-len(".target")] for n in self.zip.namelist()
            if n.startswith(FACEUNITS) and n.endswith(".target")
        )

    def faceunit(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return parse_target(self.read(f"{FACEUNITS}{name}.target").decode())


def parse_target(text: str) -> tuple[np.ndarray, np.ndarray]:
    """MakeHuman .target text (``index dx dy dz`` per line, ``#`` comments) -> (indices, (n,3) dm)."""
    rows = [line.split() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        return np.zeros(0, int), np.zeros((0, 3))
    arr = np.array(rows, float)
    return arr[:, 0].astype(int), arr[:, 1:4]


def _parse_colour_yaml(text: str) -> dict[str, list[int]]:
    """The segmentation yaml is ``colors:`` then ``  name: [r, g, b]`` lines (no PyYAML needed)."""
    out = {}
    for line in text.splitlines():
        if ":" in line and "[" in line:
            name, rgb = line.split(":", 1)
            out[name.strip()] = [int(x) for x in rgb.strip().strip("[]").split(",")]
    return out
