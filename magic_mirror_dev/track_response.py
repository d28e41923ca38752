"""The landmark detector's response to each of the 46 expressions, measured on Blender renders.

MediaPipe's landmarks do not follow the surface exactly when the face moves: on renders of the
head, a full blink closes the detected eyelids by about a fifth of the geometric lid gap. Tracking
with the geometric landmark motion therefore under-reads such expressions. For each expression k
we render sampled identities (not the template, which the benchmarks track) frontally, neutral and
at weight 1, run the detector on both, and take the detected displacement of every landmark, back
in head units (image x -> head X, image y -> head -Z at the face's depth; the depth component
stays the geometric one). The mean over the identities is the expression's landmark motion as the
detector sees it: ``models/track/detector_response.npz`` (``basis`` (468, 3, 46) float32 head
metres per unit weight, ``identities``, ``size``, ``samples``, ``look_version``).

Rebuild: ``.venv/bin/python -m magic_mirror_dev.track_response`` (renders with tools/blender_render.py,
about 2 x 47 frames at 256 x 256; cached under models/cache/performances).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from magic_mirror_addon.paths import MODELS_DIR

OUT = MODELS_DIR / "track" / "detector_response.npz"
IDENTITY_SEEDS = (11, 12)
SIZE, SAMPLES = 256, 4


def render_expressions(head, identity_seed: int, size: int = SIZE, samples: int = SAMPLES):
    """Neutral + the 46 expressions at weight 1, frontal, for a sampled identity (cached)."""
    import hashlib
    import shutil
    import tempfile

    from magic_mirror_addon.camera import Camera
    from magic_mirror_addon.paths import CACHE_DIR, ROOT_DIR

    from .performance import Performance, _eyeballs, _look_version, camera_poses, face_pivot
    from .subjects import astronaut_texture

    ident = head.sample_identity(np.random.default_rng(identity_seed), 1.0)
    neutral = head.shape(identity=ident)
    n = len(head.expression_names)
    W = np.concatenate([np.zeros((1, n)), np.eye(n)]).astype(np.float32)
    shapes = neutral[None] + np.tensordot(W, head.expression_deltas, axes=1).astype(np.float32)
    perf = Performance(W, np.zeros((n + 1, 3)), np.zeros((n + 1, 3)), 24.0, list(head.expression_names))
    K, R, t = camera_poses(perf, face_pivot(neutral, head), size)
    key = hashlib.sha1(shapes.tobytes() + f"{size} {samples} {_look_version()}".encode()).hexdigest()[:16]
    out = CACHE_DIR / "performances" / f"response_{key}"
    names = [f"frame_{i:06d}.png" for i in range(n + 1)]
    if not all((out / nm).is_file() for nm in names):
        sys.path.insert(0, str(ROOT_DIR / "tools"))
        from blender_render import render_views

        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=out.name + ".tmp", dir=out.parent))
        try:
            cams = [Camera(K, R[i], t[i], size, size) for i in range(n + 1)]
            render_views(shapes, head.triangles, cams, tmp, uv=head.uv, triangle_uv=head.triangle_uv,
                         texture=astronaut_texture(head, 1024), samples=samples, names=names, read=False,
                         **_eyeballs(head, shapes))
            if out.exists():
                shutil.rmtree(out)
            tmp.rename(out)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return [out / nm for nm in names], K, R[0], t[0], neutral


def measure(head, seeds=IDENTITY_SEEDS, landmarker=None, log=print) -> np.ndarray:
    """(468, 3, 46) the detected landmark motion per unit weight, mean over the identities."""
    from magic_mirror_addon.face import FaceLandmarker, read_image

    lm = landmarker or FaceLandmarker(threads=1)
    geo = np.einsum("lk,elkc->lce", head.landmark_barycentrics.astype(np.float64),
                    head.expression_deltas[:, head.triangles[head.landmark_triangles]].astype(np.float64))
    out = []
    for seed in seeds:
        paths, K, R, t, neutral = render_expressions(head, seed)
        det = []
        for p in paths:
            faces = lm.detect(read_image(p), refine=True)
            det.append(faces[0].landmarks[:, :2].astype(np.float64) if faces else None)
        if det[0] is None:
            raise RuntimeError(f"no face on the neutral render of identity {seed}")
        depth = (head.landmarks(neutral) @ R.T + t)[:, 2]  # per landmark camera depth
        scale = depth / K[0, 0]  # metres per pixel at each landmark
        B = geo.copy()
        for k in range(len(head.expression_names)):
            if det[k + 1] is None:
                log(f"identity {seed}: no face at {head.expression_names[k]}: geometric motion kept")
                continue
            d = (det[k + 1] - det[0]) * scale[:, None]  # image-plane metres
            # image x = head X, image y = head -Z for the frontal camera (R ~ CAMERA_R)
            cam = np.stack([d[:, 0], d[:, 1], np.zeros(len(d))], 1) @ R  # camera -> head axes
            B[:, 0, k] = cam[:, 0]
            B[:, 2, k] = cam[:, 2]
        out.append(B)
        log(f"identity {seed}: measured")
    return np.mean(out, axis=0).astype(np.float32)


def main() -> int:
    from magic_mirror_addon.head import load_head

    head = load_head()
    B = measure(head)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT, basis=B, identities=np.array(IDENTITY_SEEDS), size=np.int32(SIZE),
                        samples=np.int32(SAMPLES), look_version=np.array(__import__("magic_mirror_dev.performance",
                                                                                      fromlist=["x"])._look_version()))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
