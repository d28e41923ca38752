"""Synthetic enrollment subjects rendered by Blender, with their ground truth, and the surface error.

Subjects: identity weights sampled from the head's identity space (c_k ~ N(0, identity_sigma_k^2),
i.e. MakeHuman slider sigma 0.3), plus a smooth free-form perturbation along the normals that the
identity space cannot express (1.6 mm RMS over the face region), textured with the scikit-image
astronaut mapped onto the face through the 468 landmarks, rendered by Blender
(tools/blender_render.py, Cycles on the CPU) from 5 views at 1024x1024. Renders are cached under
models/cache/enroll_bench/ (keyed by everything that changes them).

Surface error: mean distance from the ground-truth face-region vertices to the reconstructed
surface after a similarity alignment (Umeyama on the corresponding face vertices, same topology).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from magic_mirror_addon.camera import orbit_camera
from magic_mirror_addon.mesh.rig import evaluate_rig
from magic_mirror_addon.paths import CACHE_DIR, ROOT_DIR

VIEWS_5 = [(0.0, 0.0), (-30.0, 0.0), (30.0, 0.0), (-15.0, 10.0), (15.0, -8.0)]  # (yaw, pitch) deg
VIEWS_3 = [0, 1, 2]
VIEWS_1 = [0]
SIGMA = 1.0  # x identity_sigma, which already is MakeHuman slider sigma 0.3 (magic_mirror_dev/head_build/identity.py)
PERTURB_RMS = 0.0016
LENS_MM, SENSOR_MM, DISTANCE = 50.0, 36.0, 0.60
RENDER_VERSION = 3  # 2: eyeballs and mouth cavity as in the head's own renders; 3: no seam at the photo's edge
N_SUBJECTS = 3


# ----------------------------------------------------------------------------------- subjects ----

def face_pivot(head) -> np.ndarray:
    """Orbit pivot: 9 cm behind and 2 cm below the eyes (about the neck's turning axis)."""
    lm = head.landmarks(head.vertices)
    eyes = lm[[33, 133, 263, 362]].mean(0)
    return eyes + np.array([0.0, 0.09, -0.02])


# sealed subjects: no perturbation up to the first ring count from a hole, full from the second: the
# eyes' lids and the band the eyeballs are placed from (head/complete.py), and the lips
SEAL_RINGS_EYES = (14, 22)
SEAL_RINGS_MOUTH = (3, 10)


def hole_fade(head) -> np.ndarray:
    """(V,) 0 on the lids and lips next to the eye and mouth holes, rising smoothly to 1 beyond."""
    from magic_mirror_addon.head.complete import ring_distance, eye_loops, mouth_loop

    out = np.ones(head.n_vertices)
    for seeds, (r0, r1) in ((np.concatenate(eye_loops(head)), SEAL_RINGS_EYES), (mouth_loop(head), SEAL_RINGS_MOUTH)):
        x = np.clip((ring_distance(head, seeds, r1).astype(np.float64) - r0) / (r1 - r0), 0.0, 1.0)
        out = np.minimum(out, x * x * (3 - 2 * x))
    return out


def smooth_perturbation(head, vertices: np.ndarray, rng: np.random.Generator, rms: float = PERTURB_RMS,
                        n_bumps: int = 14, sealed: bool = False) -> np.ndarray:
    """Displacement (V, 3) along the normals: a sum of Gaussian bumps (width 1.5-3 cm) centred on
    face vertices, scaled to ``rms`` over the face region. ``sealed`` fades it out on the lids and
    lips (``hole_fade``): along the normals it pulls the two lips apart and the closed lids off the
    eyeball, so a blink would show the eyeball and the mouth corner a dark gap (the tracking bench's
    truth must look like a person)."""
    from magic_mirror_addon.mesh.geometry import vertex_normals

    face = np.flatnonzero(head.groups["face"])
    normals = vertex_normals(vertices.astype(np.float64), head.triangles)
    centres = vertices[rng.choice(face, n_bumps, replace=False)].astype(np.float64)
    widths = rng.uniform(0.015, 0.03, n_bumps)
    amps = rng.normal(size=n_bumps)
    d2 = ((vertices[:, None, :] - centres[None]) ** 2).sum(-1)
    h = (amps[None] * np.exp(-d2 / (2 * widths[None] ** 2))).sum(1)
    if sealed:
        h *= hole_fade(head)
    h *= rms / np.sqrt(np.mean(h[face] ** 2))
    return (h[:, None] * normals).astype(np.float32)


def subject_shape(head, seed: int, sigma: float = SIGMA, perturb_rms: float = PERTURB_RMS,
                  sealed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(identity (K,), ground-truth vertices (V, 3)) of synthetic subject ``seed`` (``sealed``: see
    ``smooth_perturbation``)."""
    rng = np.random.default_rng(1000 + seed)
    alpha = rng.normal(size=len(head.identity_sigma)) * sigma * head.identity_sigma
    v = head.shape(identity=alpha).astype(np.float32)
    if perturb_rms > 0:
        v = v + smooth_perturbation(head, v, rng, perturb_rms, sealed=sealed)
    return alpha, v


def astronaut_texture(head, size: int = 1024, landmarker=None) -> np.ndarray:
    """The scikit-image astronaut mapped into the head's UV atlas through the 468 landmarks
    (piecewise affine between the landmarks' UVs and the landmarks detected on the photo); the
    rest of the atlas is her median skin colour."""
    from skimage import data
    from skimage.transform import PiecewiseAffineTransform, warp

    from magic_mirror_addon.face import FaceLandmarker

    photo = data.astronaut()
    lm = (landmarker or FaceLandmarker()).detect(photo, refine=True)[0].landmarks[:, :2].astype(np.float64)
    tri_uv = head.triangle_uv[head.landmark_triangles]
    uv = np.einsum("lk,lkc->lc", head.landmark_barycentrics, head.uv[tri_uv])
    tex_px = np.stack([uv[:, 0] * size - 0.5, (1 - uv[:, 1]) * size - 0.5], 1)
    t = PiecewiseAffineTransform()
    t.estimate(tex_px, lm)
    out = warp(photo.astype(np.float64), t, output_shape=(size, size), order=1, cval=0.0, preserve_range=True)
    cover = warp(np.ones(photo.shape[:2]), t, output_shape=(size, size), order=1, cval=0.0, preserve_range=True)
    x0, y0 = lm.min(0).astype(int)
    x1, y1 = lm.max(0).astype(int)
    skin = np.median(photo[(y0 + y1) // 2 - 20:(y0 + y1) // 2 + 20, x0 + 10:x0 + 40].reshape(-1, 3), axis=0)
    inside = cover > 0.5   # normalise the bilinear edge (no dark seam where the photo ends)
    out[inside] /= cover[inside][:, None]
    out[~inside] = skin
    return np.clip(out, 0, 255).astype(np.uint8)


def bench_cameras(head, size: int, views=VIEWS_5):
    f = LENS_MM / SENSOR_MM * size
    pivot = face_pivot(head)
    return [orbit_camera(y, p, DISTANCE, pivot, f, size, size) for y, p in views]


def render_subject(head, seed: int, size: int = 1024, samples: int = 16, views=VIEWS_5,
                   cache_dir: Path | None = None, sigma: float = SIGMA, perturb_rms: float = PERTURB_RMS,
                   texture_size: int = 1024, landmarker=None, expression: dict | None = None,
                   sealed: bool = False) -> tuple[np.ndarray, list[Path], list]:
    """Render (or fetch from the cache) subject ``seed``, optionally with an expression
    ({name: weight} of head.expression_names); returns (gt neutral vertices, png paths, cameras)."""
    sys.path.insert(0, str(ROOT_DIR / "tools"))
    from blender_render import render_views

    alpha, verts = subject_shape(head, seed, sigma, perturb_rms, sealed)
    shown = verts
    if expression:
        w = np.zeros(len(head.expression_names), np.float32)
        for name, value in expression.items():
            w[head.expression_names.index(name)] = value
        shown = evaluate_rig(verts, head.expression_deltas, w).astype(np.float32)
    cams = bench_cameras(head, size, views)
    params = [RENDER_VERSION, seed, size, samples, views, sigma, perturb_rms, texture_size]
    if expression:
        params.append(sorted(expression.items()))
    key = hashlib.sha1(json.dumps(params).encode()
                       + np.ascontiguousarray(shown).tobytes()).hexdigest()[:16]
    out = (cache_dir or CACHE_DIR / "enroll_bench") / f"subject{seed}_{size}_{key}"
    names = [f"view{i}_yaw{int(y):+d}_pitch{int(p):+d}.png" for i, (y, p) in enumerate(views)]
    paths = [out / n for n in names]
    if not all(p.is_file() for p in paths):
        tmp = Path(tempfile.mkdtemp(prefix=out.name + ".tmp", dir=out.parent if out.parent.exists() else None))
        try:
            from .head_build import renders as head_renders  # the head's own recipe: mouth cavity, eyeballs

            tex = astronaut_texture(head, texture_size, landmarker)
            extra = {}
            try:
                cav = shown[head_renders.mouth_loop(head)].mean(0) + head_renders.MOUTH_CAVITY_OFFSET
                extra["cavity_centers"] = np.repeat(cav[None], len(cams), 0)
                eyes = head_renders.eyeball_centers(head, shown)
                if eyes is not None:
                    extra.update(eyeball_centers=np.repeat(eyes[None], len(cams), 0),
                                 eyeball_radius=head.extras["eyeball_radius"])
            except (ValueError, KeyError, AttributeError):
                pass  # an older head file without hole data: render without them
            render_views(shown, head.triangles, cams, tmp, uv=head.uv, triangle_uv=head.triangle_uv, texture=tex,
                         samples=samples, threads=2, names=names, read=False, **extra)
            np.savez(tmp / "subject.npz", vertices=verts, identity=alpha)
            (tmp / "job.npz").unlink(missing_ok=True)
            out.parent.mkdir(parents=True, exist_ok=True)
            if out.exists():
                shutil.rmtree(out)
            shutil.move(str(tmp), str(out))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return verts, paths, cams


# ------------------------------------------------------------------------------------- metric ----

def enrolled_subject(head, seed: int, sigma: float, log=print) -> tuple[np.ndarray, Path]:
    """(true neutral vertices, enrollment folder) of sealed synthetic subject ``seed``: rendered from
    its 5 neutral views and enrolled from them, both cached (the tracking benches' subjects)."""
    from magic_mirror_addon.enroll import run_enrollment

    verts, paths, _ = render_subject(head, seed, sigma=sigma, sealed=True)
    out = CACHE_DIR / "track_bench" / f"enroll_subject{seed}_{paths[0].parent.name}"
    if not (out / "enrollment.npz").is_file():
        log(f"enrolling synthetic subject {seed} from its 5 views into {out}")
        run_enrollment(list(paths), out, overwrite=True)
    return verts, out


def surface_error_mm(head, recon: np.ndarray, gt: np.ndarray) -> float:
    """Mean distance (mm) from the ground-truth face vertices to the reconstructed surface after a
    similarity alignment (Umeyama on the face vertices)."""
    from scipy.spatial import cKDTree

    from magic_mirror_addon.mesh.align import umeyama

    face = head.groups["face"]
    s, R, t = umeyama(recon[face].astype(np.float64), gt[face].astype(np.float64))
    aligned = s * recon.astype(np.float64) @ R.T + t
    # dense samples of the reconstruction's face triangles (point-to-surface within ~0.1 mm)
    tri = head.triangles[face[head.triangles].any(1)]
    b = np.array([[i, j, 6 - i - j] for i in range(7) for j in range(7 - i)], float) / 6.0
    pts = np.einsum("sk,tkc->tsc", b, aligned[tri]).reshape(-1, 3)
    d, _ = cKDTree(pts).query(gt[face].astype(np.float64))
    return float(1000.0 * d.mean())
