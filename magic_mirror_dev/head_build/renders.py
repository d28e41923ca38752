"""Renders of the head (cached under models/cache/head_renders/) and the detector's landmarks on them.

Blender runs in a subprocess through ``tools/blender_render.py`` (this module never imports bpy);
renders are keyed by a hash of everything that defines them (shape, camera, Cycles settings, the
render tool's LOOK_VERSION), so a rebuild reuses them and stays reproducible.
"""

from __future__ import annotations

import hashlib
import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magic_mirror_addon.camera import Camera, orbit_camera
from magic_mirror_addon.paths import CACHE_DIR, ROOT_DIR
from magic_mirror_addon.head.complete import eye_loops, mouth_loop  # noqa: F401  (re-exported for the head build and benches)
from magic_mirror_addon.head.complete import hole_loops as rim_loops  # noqa: F401
from magic_mirror_addon.head.embedding import Observation

RENDER_TOOL = ROOT_DIR / "tools" / "blender_render.py"
RENDER_CACHE = CACHE_DIR / "head_renders"
SIZE = 384  # the landmark model sees a 192 px crop: the face at ~220 px loses nothing
FOCAL_35MM = 50.0  # 50 mm lens on a 36 mm sensor
DISTANCE = 0.60  # metres from the template's origin (its orbit pivot)
SAMPLES = 16
THREADS = 2
SEED = 0
MOUTH_CAVITY_OFFSET = np.array([0.0, 0.045, -0.005])  # behind and below the mouth hole's centroid
EYEBALLS = True  # render hm08's eyeballs behind the eye holes: the detector sees eyes, not two dark holes


@dataclass(frozen=True)
class RenderSpec:
    yaw: float = 0.0
    pitch: float = 0.0
    expression: tuple[tuple[str, float], ...] = ()  # (expression name, weight) pairs
    identity_seed: int | None = None  # sample an identity with this seed
    identity_scale: float = 1.0
    size: int = SIZE
    samples: int = SAMPLES
    zoom: float = 1.0  # multiplies the focal length (1 = 50 mm lens)

    @property
    def label(self) -> str:
        parts = [f"yaw{self.yaw:+.0f} pitch{self.pitch:+.0f}"]
        if self.expression:
            parts.append("+".join(f"{n}@{w:g}" for n, w in self.expression))
        if self.identity_seed is not None:
            parts.append(f"id{self.identity_seed}x{self.identity_scale:g}")
        return " ".join(parts)

    @property
    def expression_label(self) -> str:
        return "+".join(n for n, _ in self.expression) if self.expression else "neutral"


def camera_for(spec: RenderSpec) -> Camera:
    focal = FOCAL_35MM / 36.0 * spec.size * spec.zoom
    return orbit_camera(spec.yaw, spec.pitch, DISTANCE, np.zeros(3), focal, spec.size, spec.size)


def shape_for(head, spec: RenderSpec) -> np.ndarray:
    w = np.zeros(len(head.expression_names), np.float32)
    for name, x in spec.expression:
        w[head.expression_names.index(name)] = x
    ident = None
    if spec.identity_seed is not None:
        ident = head.sample_identity(np.random.default_rng(spec.identity_seed), spec.identity_scale)
    return head.shape(identity=ident, expression=w)


def eyeball_centers(head, vertices: np.ndarray) -> np.ndarray | None:
    """(2, 3) eyeball centres for a shape: the neutral centres moved with their eye-hole rims."""
    if "eyeball_centers" not in head.extras:
        return None
    base = head.extras["eyeball_centers"].astype(np.float64)
    return np.stack([base[k] + (vertices[lp] - head.vertices[lp]).mean(0) for k, lp in enumerate(eye_loops(head))])


def look_version() -> str:
    """The render tool's LOOK_VERSION (part of every cache key), read without importing bpy."""
    import re

    if not RENDER_TOOL.is_file():
        return "none"
    m = re.search(r'^LOOK_VERSION = "([^"]+)"', RENDER_TOOL.read_text(), re.M)
    return m.group(1) if m else hashlib.sha1(RENDER_TOOL.read_bytes()).hexdigest()[:12]


def _render_tool():
    if not RENDER_TOOL.is_file():
        raise FileNotFoundError(f"{RENDER_TOOL} is missing: renders need the project checkout (tools/)")
    spec = importlib.util.spec_from_file_location("mm_blender_render", RENDER_TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _key(vertices: np.ndarray, cam: Camera, spec: RenderSpec, tool_hash: str) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(vertices, np.float32).tobytes())
    for a in (cam.K, cam.R, cam.t):
        h.update(np.ascontiguousarray(a, np.float64).round(9).tobytes())
    h.update(f"{cam.width}x{cam.height} s{spec.samples} seed{SEED} th{THREADS} {tool_hash} eyes{EYEBALLS}".encode())
    return h.hexdigest()[:20]


@dataclass
class Rendered:
    spec: RenderSpec
    camera: Camera
    vertices: np.ndarray
    path: Path
    landmarks: np.ndarray | None = None  # (468, 3) detected, None if no face found
    extra: dict = field(default_factory=dict)

    def observation(self) -> Observation | None:
        if self.landmarks is None:
            return None
        return Observation(self.camera, self.vertices, self.landmarks[:, :2], self.spec.label)


def render_specs(head, specs: list[RenderSpec], cache_dir: Path = RENDER_CACHE, threads: int = THREADS,
                 log=print) -> list[Rendered]:
    """Render (or reuse from the cache) every spec; returns them in order, without detections."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    tool_hash = look_version()
    mloop = mouth_loop(head)
    out, todo = [], []
    for spec in specs:
        cam = camera_for(spec)
        v = shape_for(head, spec)
        path = cache_dir / f"{_key(v, cam, spec, tool_hash)}.png"
        out.append(Rendered(spec, cam, v, path))
        if not path.is_file():
            todo.append(out[-1])
    if todo:
        log(f"rendering {len(todo)} of {len(specs)} views (Cycles CPU, {threads} threads) into {cache_dir}")
        tool = _render_tool()
        # group by sample count so one Blender process renders a batch
        for samples in sorted({r.spec.samples for r in todo}):
            batch = [r for r in todo if r.spec.samples == samples]
            cav = np.stack([r.vertices[mloop].mean(0) + MOUTH_CAVITY_OFFSET for r in batch])
            eyes = {}
            if EYEBALLS and "eyeball_centers" in head.extras:
                eyes = dict(eyeball_centers=np.stack([eyeball_centers(head, r.vertices) for r in batch]),
                            eyeball_radius=head.extras["eyeball_radius"])
            tool.render_views(np.stack([r.vertices for r in batch]), head.triangles, [r.camera for r in batch],
                              cache_dir, samples=samples, threads=threads, seed=SEED, cavity_centers=cav,
                              names=[r.path.name for r in batch], read=False, **eyes)
    return out


def detect(rendered: list[Rendered], landmarker=None, refine: bool = True) -> list[Rendered]:
    """Run the face front-end on each render (largest face, refined landmarks)."""
    from PIL import Image

    from magic_mirror_addon.face import FaceLandmarker

    lm = landmarker or FaceLandmarker(threads=1)
    for r in rendered:
        rgb = np.asarray(Image.open(r.path).convert("RGB"))
        faces = lm.detect(rgb, refine=refine)
        r.landmarks = faces[0].landmarks.astype(np.float64) if faces else None
    return rendered
