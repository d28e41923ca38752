"""Synthetic performances: a textured head rendered by Blender performing a scripted sequence of the
46 expression weights and a head pose, with the ground truth saved beside the frames.

    from magic_mirror_dev.performance import scripted_performance, render_performance
    perf = scripted_performance(n_frames=48, fps=24.0)           # weights (F, 46), yaw/pitch/roll, shift
    out = render_performance(perf, "out/perf", subject=None)     # None: the template head + astronaut
    out.video, out.frames, out.truth                             # MP4, PNGs, truth.npz

The camera stays where it is (straight in front of the face, 85 mm lens on 36 mm film, 0.6 m) and
the head moves: rendering moves the camera the other way around the head (same image, the lights
turn with the head). truth.npz holds everything a tracker must recover, in the take's convention
(x_cam = R x_head + t, OpenCV camera axes): ``weights`` (F, 46), ``rotation`` (F, 3, 3),
``translation`` (F, 3), ``K`` (3, 3), ``image_size`` (w, h), ``fps``, ``vertices`` (F, V, 3) in head
coordinates (the neutral plus the weighted expression deltas), ``yaw_pitch_roll`` (F, 3) degrees.
Rendering: Cycles on the CPU with few samples and the denoiser (Eevee and Workbench need a GPU
context that headless bpy does not have here), through tools/blender_render.py.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magic_mirror_addon.camera import Camera
from magic_mirror_addon.mesh.rig import evaluate_rig
from magic_mirror_addon.performance import (  # noqa: F401  (re-exported)
    write_mp4,
    DISTANCE, EVENTS, LENS_MM, MAX_PITCH, MAX_ROLL, MAX_YAW, SENSOR_MM, SPEECH, Performance, camera_poses,
    face_pivot, head_rotation, scripted_performance)
from magic_mirror_addon.paths import ROOT_DIR


@dataclass
class RenderedPerformance:
    folder: Path
    frames: list[Path]
    video: Path | None
    truth: Path


def _subject(subject, head):
    """(neutral, deltas (46, V, 3), texture RGB) of an enrollment folder, or of the template head
    with the astronaut texture when ``subject`` is None."""
    if subject is None:
        from magic_mirror_dev.subjects import astronaut_texture

        return head.vertices.astype(np.float32), head.expression_deltas, astronaut_texture(head, 1024)
    from magic_mirror_addon.enroll import load_enrollment
    from magic_mirror_addon.face import read_image

    e = load_enrollment(subject)
    return e.neutral, e.expression_deltas, read_image(e.photo_texture_path)


def _eyeballs(head, shapes: np.ndarray, neutral: np.ndarray, gaze: np.ndarray | None = None,
              deltas: dict | None = None) -> dict:
    """The mouth cavity per frame and the eyeballs as the product places them on the neutral
    (head/complete.py: fixed in the skull, so the lids close over them; they do not follow the lid
    rim, which moves with a blink)."""
    try:
        from magic_mirror_addon.head.complete import place_eyeballs
        from magic_mirror_dev.head_build import renders as hr
        cav = np.stack([v[hr.mouth_loop(head)].mean(0) + hr.MOUTH_CAVITY_OFFSET for v in shapes])
        out = {"cavity_centers": cav}
        if "eyeball_centers" in head.extras:
            eyes = place_eyeballs(head, neutral)
            if gaze is not None:  # turning eyeballs: behind the lids as the product's (operators/eyes.py)
                from magic_mirror_addon.head.complete import eyeballs_behind_lids

                eyes = eyeballs_behind_lids(head, np.asarray(neutral, np.float64), eyes, deltas)
            out.update(eyeball_centers=np.repeat(eyes.centers[None], len(shapes), 0), eyeball_radius=eyes.radius)
            if gaze is not None:  # (F, 2, 2) yaw, pitch degrees: the eyeballs turn about their centres
                from magic_mirror_addon.performance import gaze_rotation

                out["eyeball_rotation"] = np.array([[gaze_rotation(*g) for g in f] for f in gaze])
        return out
    except (ImportError, ValueError, KeyError):
        return {}


def cached_performance(perf: Performance, subject: Path | str | None = None, size: int = 256, samples: int = 4,
                       cache_dir: Path | None = None, shape: tuple | None = None) -> RenderedPerformance:
    """:func:`render_performance` into a cache folder keyed by everything that defines the frames
    (the script, the subject's files, size, samples, the render tool's look); reused when complete."""
    import shutil
    import tempfile

    out = performance_dir(perf, subject, size, samples, cache_dir, shape)
    root = out.parent
    if (out / "truth.npz").is_file() and (out / "performance.mp4").is_file():
        frames = sorted(out.glob("frame_*.png"))
        return RenderedPerformance(out, frames, out / "performance.mp4", out / "truth.npz")
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=out.name + ".tmp", dir=root))
    try:
        render_performance(perf, tmp, subject, size, samples, shape=shape)
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return RenderedPerformance(out, sorted(out.glob("frame_*.png")), out / "performance.mp4", out / "truth.npz")


def performance_dir(perf: Performance, subject: Path | str | None = None, size: int = 256, samples: int = 4,
                    cache_dir: Path | None = None, shape: tuple | None = None) -> Path:
    """The cache folder of a performance render (a hash of everything that defines its frames)."""
    import hashlib

    from magic_mirror_addon.paths import CACHE_DIR

    h = hashlib.sha1()
    for a in (perf.weights, perf.yaw_pitch_roll, perf.shift):
        h.update(np.ascontiguousarray(a, np.float64).round(6).tobytes())
    if perf.gaze is not None:
        h.update(b"gaze" + np.ascontiguousarray(perf.gaze, np.float64).round(6).tobytes())
    h.update(f"{perf.fps} {size} {samples} {LENS_MM} {_look_version()} {TRUTH_VERSION}".encode())
    if subject is not None:
        h.update((Path(subject) / "enrollment.npz").read_bytes())
    for a in shape or ():
        h.update(np.ascontiguousarray(a).tobytes())
    return (cache_dir or CACHE_DIR / "performances") / h.hexdigest()[:16]


TRUTH_VERSION = "2"  # bump when what a performance render shows changes (2: eyeballs fixed in the skull)


def _look_version() -> str:
    import re

    tool = ROOT_DIR / "tools" / "blender_render.py"
    m = re.search(r'^LOOK_VERSION = "([^"]+)"', tool.read_text(), re.M) if tool.is_file() else None
    return m.group(1) if m else "none"


def render_performance(perf: Performance, out_dir: Path | str, subject: Path | str | None = None, size: int = 256,
                       samples: int = 4, threads: int = 2, video: bool = True, head=None,
                       shape: tuple | None = None) -> RenderedPerformance:
    """Render every frame of ``perf`` (PNG ``frame_000000.png``..., an MP4 ``performance.mp4`` at
    perf.fps when ``video``) and write ``truth.npz``. ``subject``: an enrollment folder (its neutral,
    expressions and photo texture) or None (the template head with the astronaut's face);
    ``shape`` = (neutral (V, 3), deltas (46, V, 3), texture RGB) overrides both (a synthetic subject)."""
    sys.path.insert(0, str(ROOT_DIR / "tools"))
    from blender_render import render_views

    from magic_mirror_addon.head import load_head

    head = head or load_head()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    neutral, deltas, texture = shape if shape is not None else _subject(subject, head)
    shapes = evaluate_rig(neutral, deltas, perf.weights).astype(np.float32)
    pivot = face_pivot(neutral, head)
    K, R, t = camera_poses(perf, pivot, size)
    cams = [Camera(K, R[i], t[i], size, size) for i in range(len(R))]
    names = [f"frame_{i:06d}.png" for i in range(len(cams))]
    paths = render_views(shapes, head.triangles, cams, out_dir, uv=head.uv, triangle_uv=head.triangle_uv,
                         texture=texture, samples=samples, threads=threads, names=names, read=False,
                         **_eyeballs(head, shapes, neutral, perf.gaze,
                                     dict(zip(perf.names, deltas))))
    movie = None
    if video:
        movie = write_mp4(out_dir / "performance.mp4", paths, perf.fps)
    truth = out_dir / "truth.npz"
    np.savez_compressed(truth, weights=perf.weights, rotation=R.astype(np.float32), translation=t.astype(np.float32),
                        K=K, image_size=np.array([size, size]), fps=np.float64(perf.fps), vertices=shapes,
                        yaw_pitch_roll=perf.yaw_pitch_roll, expression_names=np.array(perf.names),
                        subject=np.array(str(subject) if subject else "template"),
                        gaze=np.zeros((len(R), 2, 2)) if perf.gaze is None else np.asarray(perf.gaze, np.float64))
    return RenderedPerformance(out_dir, paths, movie, truth)


def load_truth(path: Path | str) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
