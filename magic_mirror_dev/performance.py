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

from magic_mirror_addon.camera import Camera, intrinsics, orbit_camera
from magic_mirror_addon.paths import ROOT_DIR

LENS_MM, SENSOR_MM, DISTANCE = 85.0, 36.0, 0.60  # the face fills about half the frame
MAX_YAW, MAX_PITCH, MAX_ROLL = 40.0, 12.0, 8.0  # degrees reached by the scripted head turns

# (expression names, centre, half-width, amplitude) over normalized time u in [0, 1]
EVENTS: tuple[tuple[tuple[str, ...], float, float, float], ...] = (
    (("eyeBlinkLeft", "eyeBlinkRight"), 0.08, 0.025, 1.0),
    (("jawOpen",), 0.18, 0.06, 0.7),
    (("mouthSmileLeft", "mouthSmileRight"), 0.30, 0.07, 0.8),
    (("eyeBlinkLeft", "eyeBlinkRight"), 0.40, 0.025, 1.0),
    (("browInnerUpLeft", "browInnerUpRight", "browOuterUpLeft", "browOuterUpRight"), 0.48, 0.06, 0.8),
    (("browDownLeft", "browDownRight"), 0.60, 0.05, 0.7),
    (("mouthPucker",), 0.70, 0.05, 0.8),
    (("eyeBlinkLeft",), 0.76, 0.025, 1.0),
    (("mouthSmileLeft",), 0.62, 0.05, 0.5),
    (("eyeWideLeft", "eyeWideRight"), 0.25, 0.05, 0.5),
)
SPEECH = (0.80, 0.98)  # speech-like lips: jaw, funnel, lower lip, press alternate at ~4 Hz of u*F/fps


@dataclass
class Performance:
    weights: np.ndarray  # (F, 46) float32 in [0, 1], head-model expression order
    yaw_pitch_roll: np.ndarray  # (F, 3) degrees
    shift: np.ndarray  # (F, 3) metres, head translation in head (Blender) axes
    fps: float
    names: list[str]


def _bump(u: np.ndarray, centre: float, half: float) -> np.ndarray:
    x = np.clip((u - centre) / half, -1.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * x))  # smooth raised cosine, 0 outside [centre +- half]


def scripted_performance(n_frames: int = 48, fps: float = 24.0, names: list[str] | None = None,
                         pose: bool = True) -> Performance:
    """The scripted sequence: blinks, jaw, smiles, brows, pucker, wide eyes, speech-like lips, and head
    turns up to 40 degrees of yaw (plus some pitch, roll and a small drift)."""
    if names is None:
        from magic_mirror_addon.head import load_head

        names = list(load_head().expression_names)
    u = np.linspace(0.0, 1.0, n_frames)
    w = np.zeros((n_frames, len(names)), np.float64)
    for keys, centre, half, amp in EVENTS:
        for k in keys:
            w[:, names.index(k)] = np.maximum(w[:, names.index(k)], amp * _bump(u, centre, half))
    inside = (u >= SPEECH[0]) & (u <= SPEECH[1])
    phase = 2 * np.pi * (u - SPEECH[0]) / (SPEECH[1] - SPEECH[0]) * 3.0
    env = _bump(u, sum(SPEECH) / 2, (SPEECH[1] - SPEECH[0]) / 2) * inside
    for k, amp, off in (("jawOpen", 0.35, 0.0), ("mouthFunnel", 0.4, 1.6), ("mouthLowerDownLeft", 0.3, 3.1),
                        ("mouthLowerDownRight", 0.3, 3.1), ("mouthPressLeft", 0.3, 4.4), ("mouthPressRight", 0.3, 4.4)):
        w[:, names.index(k)] = np.maximum(w[:, names.index(k)], amp * env * 0.5 * (1 + np.sin(phase + off)))
    ypr = np.zeros((n_frames, 3))
    shift = np.zeros((n_frames, 3))
    if pose:
        ypr[:, 0] = MAX_YAW * np.sin(2 * np.pi * u)
        ypr[:, 1] = MAX_PITCH * np.sin(2 * np.pi * 1.5 * u + 0.5)
        ypr[:, 2] = MAX_ROLL * np.sin(2 * np.pi * 0.7 * u + 1.0)
        shift[:, 0] = 0.01 * np.sin(2 * np.pi * 0.5 * u)
        shift[:, 2] = 0.008 * np.sin(2 * np.pi * 0.8 * u)
    return Performance(np.clip(w, 0, 1).astype(np.float32), ypr, shift, float(fps), list(names))


def head_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Head rotation in head (Blender) axes: yaw about +Z (up; positive turns the face toward +X,
    the subject's left), pitch about +X (positive looks up), roll about -Y (the face axis)."""
    y, p, r = np.radians([yaw, pitch, roll])
    cz, sz, cx, sx, cy, sy = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return Rz @ Rx @ Ry


def face_pivot(vertices: np.ndarray, head) -> np.ndarray:
    """The head turns about a point 9 cm behind and 2 cm below the eyes (about the neck's top)."""
    lm = head.landmarks(vertices)
    return lm[[33, 133, 263, 362]].mean(0) + np.array([0.0, 0.09, -0.02])


def camera_poses(perf: Performance, pivot: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, R (F, 3, 3), t (F, 3)): the head pose in the fixed camera for every frame."""
    f = LENS_MM / SENSOR_MM * size
    cam0 = orbit_camera(0.0, 0.0, DISTANCE, pivot, f, size, size)
    Rs, ts = [], []
    for ypr, d in zip(perf.yaw_pitch_roll, perf.shift):
        Rp = head_rotation(*ypr)
        Rs.append(cam0.R @ Rp)
        ts.append(cam0.R @ (pivot - Rp @ pivot + d) + cam0.t)
    return intrinsics(f, size, size), np.stack(Rs), np.stack(ts)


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


def _eyeballs(head, shapes: np.ndarray) -> dict:
    try:
        from magic_mirror_dev.head_build import renders as hr
        cav = np.stack([v[hr.mouth_loop(head)].mean(0) + hr.MOUTH_CAVITY_OFFSET for v in shapes])
        out = {"cavity_centers": cav}
        if "eyeball_centers" in head.extras:
            out.update(eyeball_centers=np.stack([hr.eyeball_centers(head, v) for v in shapes]),
                       eyeball_radius=head.extras["eyeball_radius"])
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
    h.update(f"{perf.fps} {size} {samples} {LENS_MM} {_look_version()}".encode())
    if subject is not None:
        h.update((Path(subject) / "enrollment.npz").read_bytes())
    for a in shape or ():
        h.update(np.ascontiguousarray(a).tobytes())
    return (cache_dir or CACHE_DIR / "performances") / h.hexdigest()[:16]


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
    shapes = neutral[None] + np.tensordot(perf.weights, deltas, axes=1).astype(np.float32)
    pivot = face_pivot(neutral, head)
    K, R, t = camera_poses(perf, pivot, size)
    cams = [Camera(K, R[i], t[i], size, size) for i in range(len(R))]
    names = [f"frame_{i:06d}.png" for i in range(len(cams))]
    paths = render_views(shapes, head.triangles, cams, out_dir, uv=head.uv, triangle_uv=head.triangle_uv,
                         texture=texture, samples=samples, threads=threads, names=names, read=False,
                         **_eyeballs(head, shapes))
    movie = None
    if video:
        movie = write_mp4(out_dir / "performance.mp4", paths, perf.fps)
    truth = out_dir / "truth.npz"
    np.savez_compressed(truth, weights=perf.weights, rotation=R.astype(np.float32), translation=t.astype(np.float32),
                        K=K, image_size=np.array([size, size]), fps=np.float64(perf.fps), vertices=shapes,
                        yaw_pitch_roll=perf.yaw_pitch_roll, expression_names=np.array(perf.names),
                        subject=np.array(str(subject) if subject else "template"))
    return RenderedPerformance(out_dir, paths, movie, truth)


def write_mp4(path: Path, frames: list[Path] | list[np.ndarray], fps: float) -> Path:
    """Frames (PNG paths or RGB arrays) -> an MP4 (OpenCV's mp4v encoder; visually near-lossless at
    these sizes, so a tracker sees the render)."""
    import cv2

    first = frames[0] if isinstance(frames[0], np.ndarray) else cv2.imread(str(frames[0]))[:, :, ::-1]
    h, w = first.shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    if not writer.isOpened():
        raise RuntimeError(f"cannot write {path} with OpenCV's mp4v encoder")
    try:
        for f in frames:
            rgb = f if isinstance(f, np.ndarray) else cv2.imread(str(f))[:, :, ::-1]
            writer.write(np.ascontiguousarray(rgb[:, :, ::-1]))
    finally:
        writer.release()
    return path


def load_truth(path: Path | str) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
