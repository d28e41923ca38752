"""A scripted facial performance (weights of the 46 expressions and a head pose per frame) and the
fixed camera that films it: the embedded demo's footage and the synthetic truth of the track and
bake benchmarks. Plain numpy; rendering it is Blender's job (operators/headless.py for the demo,
magic_mirror_dev/performance.py for benchmarks and tests).

    perf = scripted_performance(n_frames=72, fps=24.0)   # blinks, jaw, smiles, brows, speech, turns
    K, R, t = camera_poses(perf, face_pivot(neutral, head), size=320)   # x_cam = R x_head + t
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera import intrinsics, orbit_camera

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
    gaze: np.ndarray | None = None  # (F, 2, 2) degrees: per eye (subject's right, left) yaw (+: toward the
    # subject's left, +X) and pitch (+: up) of the eyeball in head axes; None: both look straight ahead


def _bump(u: np.ndarray, centre: float, half: float) -> np.ndarray:
    x = np.clip((u - centre) / half, -1.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * x))  # smooth raised cosine, 0 outside [centre +- half]


def _names(names: list[str] | None) -> list[str]:
    if names is None:
        from magic_mirror_addon.head import load_head

        names = list(load_head().expression_names)
    return names


def _event_weights(u: np.ndarray, names: list[str], events) -> np.ndarray:
    """(F, len(names)) weights: each (units, centre, half width, amplitude) event a smooth bump in time."""
    w = np.zeros((len(u), len(names)), np.float64)
    for keys, centre, half, amp in events:
        for k in keys:
            j = names.index(k)
            w[:, j] = np.maximum(w[:, j], amp * _bump(u, centre, half))
    return w


def scripted_performance(n_frames: int = 48, fps: float = 24.0, names: list[str] | None = None,
                         pose: bool = True) -> Performance:
    """The scripted sequence: blinks, jaw, smiles, brows, pucker, wide eyes, speech-like lips, and head
    turns up to 40 degrees of yaw (plus some pitch, roll and a small drift)."""
    names = _names(names)
    u = np.linspace(0.0, 1.0, n_frames)
    w = _event_weights(u, names, EVENTS)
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


# the strong performance (bench track's truth): every performed unit reaches 0.6-1 on its own, more
# than once at different amplitudes (so slope and correlation are measured per unit), head yaw +-30
STRONG_EVENTS: tuple[tuple[tuple[str, ...], float, float, float], ...] = (
    (("eyeBlinkLeft", "eyeBlinkRight"), 0.03, 0.018, 1.0),
    (("jawOpen",), 0.09, 0.035, 1.0),
    (("eyeBlinkLeft",), 0.15, 0.018, 1.0),
    (("mouthSmileLeft", "mouthSmileRight"), 0.21, 0.04, 1.0),
    (("browInnerUpLeft", "browInnerUpRight", "browOuterUpLeft", "browOuterUpRight"), 0.29, 0.035, 1.0),
    (("eyeSquintLeft", "eyeSquintRight"), 0.36, 0.03, 1.0),
    (("mouthPucker",), 0.43, 0.035, 1.0),
    (("browDownLeft", "browDownRight"), 0.50, 0.035, 1.0),
    (("eyeBlinkRight",), 0.56, 0.018, 0.7),
    (("mouthFunnel",), 0.62, 0.035, 1.0),
    (("eyeWideLeft", "eyeWideRight"), 0.68, 0.03, 1.0),
    (("jawOpen",), 0.74, 0.03, 0.5),
    (("mouthSmileLeft",), 0.80, 0.03, 0.7),
    (("eyeBlinkLeft", "eyeBlinkRight"), 0.85, 0.018, 0.6),
    (("browInnerUpLeft", "browInnerUpRight"), 0.90, 0.03, 0.7),
    (("mouthPucker",), 0.96, 0.025, 0.6),
)
STRONG_YAW, STRONG_PITCH = 30.0, 10.0


def strong_performance(n_frames: int = 120, fps: float = 30.0, names: list[str] | None = None) -> Performance:
    """Strong, separated units (STRONG_EVENTS: blinks, squints, wide eyes, brow raises and frowns,
    jaw, smiles, pucker, funnel, each up to 1), head yaw +-30 and pitch +-10 degrees: the truth that
    shows whether the tracker carries the whole amplitude over."""
    names = _names(names)
    u = np.linspace(0.0, 1.0, n_frames)
    w = _event_weights(u, names, STRONG_EVENTS)
    ypr = np.zeros((n_frames, 3))
    ypr[:, 0] = STRONG_YAW * np.sin(2 * np.pi * 1.5 * u)
    ypr[:, 1] = STRONG_PITCH * np.sin(2 * np.pi * 1.1 * u + 0.5)
    ypr[:, 2] = 0.5 * MAX_ROLL * np.sin(2 * np.pi * 0.7 * u + 1.0)
    shift = np.zeros((n_frames, 3))
    shift[:, 0] = 0.01 * np.sin(2 * np.pi * 0.5 * u)
    return Performance(np.clip(w, 0, 1).astype(np.float32), ypr, shift, float(fps), list(names))


def gaze_performance(n_frames: int = 60, fps: float = 30.0, names: list[str] | None = None) -> Performance:
    """Gaze truth (bench track's ``gaze`` section): the eyes look around (yaw up to +-25, pitch +9 to
    -11 degrees, both eyes together, a little convergence) while the head turns (yaw +-20, pitch +-8);
    the lids follow the pitch as the head's eyesLookUp / eyesLookDown keys (at 1: the head's own look
    angles, ``head.complete``), no other expression."""
    from .head import load_head
    from .head.complete import place_eyeballs

    names = _names(names)
    u = np.linspace(0.0, 1.0, n_frames)
    yaw = GAZE_YAW * np.sin(2 * np.pi * 2.0 * u)
    pitch = GAZE_PITCH * np.sin(2 * np.pi * 1.3 * u + 1.0) - 1.0
    look = place_eyeballs(load_head())
    w = np.zeros((n_frames, len(names)), np.float32)
    if "eyesLookUp" in names and "eyesLookDown" in names:
        w[:, names.index("eyesLookUp")] = np.clip(np.radians(pitch) / look.look_up_rad, 0, 1)
        w[:, names.index("eyesLookDown")] = np.clip(-np.radians(pitch) / look.look_down_rad, 0, 1)
    gaze = np.zeros((n_frames, 2, 2))
    gaze[:, :, 0] = yaw[:, None] + np.array([2.0, -2.0])  # converging: the right eye a little left, the left right
    gaze[:, :, 1] = pitch[:, None]
    ypr = np.zeros((n_frames, 3))
    ypr[:, 0] = 20.0 * np.sin(2 * np.pi * 0.7 * u + 0.3)
    ypr[:, 1] = 8.0 * np.sin(2 * np.pi * 0.9 * u + 2.0)
    return Performance(w, ypr, np.zeros((n_frames, 3)), float(fps), list(names), gaze)


GAZE_YAW, GAZE_PITCH = 25.0, 10.0


def gaze_rotation(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """(3, 3) eyeball rotation in head axes that turns its rest gaze (-Y) to yaw (+: toward +X) and
    pitch (+: up): Rz(yaw) Rx(-pitch), Blender's XYZ Euler (-pitch, 0, yaw)."""
    y, p = np.radians([yaw_deg, pitch_deg])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(p), np.sin(p)], [0, -np.sin(p), np.cos(p)]])
    return Rz @ Rx


def gaze_direction(yaw_deg, pitch_deg) -> np.ndarray:
    """(..., 3) unit gaze vectors in head axes (the rest gaze is -Y)."""
    y, p = np.radians(yaw_deg), np.radians(pitch_deg)
    return np.stack([np.sin(y) * np.cos(p), -np.cos(y) * np.cos(p), np.sin(p)], -1)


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
