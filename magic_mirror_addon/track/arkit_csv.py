"""ARKit CSV in the Live Link Face layout, written from a take and read back into one.

Columns: ``Timecode, BlendShapeCount``, the 52 ARKit blendshapes in Live Link Face's order
(capitalised names), then ``HeadYaw, HeadPitch, HeadRoll`` and the six eye angles (radians: the
take's gaze, yaw +: toward the subject's left, pitch +: up; roll 0). The 46 expression weights
become the 52 ARKit values through the head model's ``expression_to_arkit``, the eyeLook units
from the gaze where the take has one;
reading goes back with the bounded least-squares inverse of that matrix (weights in [0, 1]). A
Live Link Face recording from an iPhone can so be applied to an enrolled head without any video.
Timecode is ``HH:MM:SS:FF.mmm`` (frame number within the second, then the sub-frame fraction).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from .errors import TrackError
from .take import Take

LLF_BLENDSHAPES = [
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft", "EyeSquintLeft",
    "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight", "EyeLookOutRight", "EyeLookUpRight",
    "EyeSquintRight", "EyeWideRight", "JawForward", "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel",
    "MouthPucker", "MouthRight", "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft",
    "MouthFrownRight", "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft", "MouthPressRight",
    "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft", "MouthUpperUpRight", "BrowDownLeft",
    "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft",
    "CheekSquintRight", "NoseSneerLeft", "NoseSneerRight", "TongueOut",
]
HEAD_COLUMNS = ["HeadYaw", "HeadPitch", "HeadRoll"]
EYE_COLUMNS = ["LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll"]
HEADER = ["Timecode", "BlendShapeCount"] + LLF_BLENDSHAPES + HEAD_COLUMNS + EYE_COLUMNS
# head frame used for the angles: the camera looking at the face (OpenCV camera axes: x right,
# y down, z forward) and the head's own axes (Blender: x to the subject's left, y back, z up)
_FRONTAL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # R of a head facing the camera


def _llf_index(arkit_names: list[str]) -> list[int]:
    """Column of each of the head model's ARKit names in LLF_BLENDSHAPES."""
    lower = [n.lower() for n in LLF_BLENDSHAPES]
    return [lower.index(n.lower()) for n in arkit_names]


def head_angles(R: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) radians of a head->camera rotation relative to facing the camera:
    yaw turns the face toward the subject's left, pitch up, roll about the face axis."""
    from scipy.spatial.transform import Rotation

    rel = _FRONTAL.T @ np.asarray(R)  # head rotation in head axes (identity when facing the camera)
    yaw, pitch, roll = Rotation.from_matrix(rel).as_euler("ZXY")
    return float(yaw), float(pitch), float(-roll)


def rotation_from_angles(yaw: float, pitch: float, roll: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return _FRONTAL @ Rotation.from_euler("ZXY", [yaw, pitch, -roll]).as_matrix()


def timecode(seconds: float, fps: float) -> str:
    frames_total = seconds * fps
    whole = int(math.floor(frames_total + 1e-6))
    sub = max(frames_total - whole, 0.0)
    fpi = max(int(round(fps)), 1)
    s, ff = divmod(whole, fpi)
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h:02d}:{m:02d}:{s:02d}:{ff:02d}.{int(round(sub * 1000)) % 1000:03d}"


def parse_timecode(text: str, fps: float) -> float:
    parts = text.strip().split(":")
    if len(parts) != 4:
        raise ValueError(text)
    h, m, s = (int(p) for p in parts[:3])
    ff = float(parts[3])
    return h * 3600 + m * 60 + s + ff / fps


def write_arkit_csv(take: Take, path: Path | str, expression_to_arkit: np.ndarray, arkit_names: list[str]) -> Path:
    """The take as a Live Link Face CSV (weights via ``expression_to_arkit`` (46, 52))."""
    path = Path(path)
    a52 = np.clip(np.asarray(take.weights, np.float64) @ expression_to_arkit, 0.0, 1.0)
    gaze = np.asarray(take.gaze, np.float64)
    if gaze.any():  # a tracked gaze: the eight eyeLook units from it (track/eyes.py: arkit_gaze)
        from .eyes import arkit_gaze

        lower = [n.lower() for n in arkit_names]
        for name, v in arkit_gaze(gaze).items():
            if name.lower() in lower:
                a52[:, lower.index(name.lower())] = v
    cols = _llf_index(arkit_names)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(HEADER)
        for f in range(take.n_frames):
            row = np.zeros(len(LLF_BLENDSHAPES))
            row[cols] = a52[f]
            angles = head_angles(take.rotation[f])
            out.writerow([timecode(float(take.time[f]), take.fps), len(LLF_BLENDSHAPES) + 9]
                         + [f"{x:.6f}" for x in row] + [f"{x:.6f}" for x in angles]
                         + [f"{x:.6f}" for x in (gaze[f, 1, 0], gaze[f, 1, 1], 0.0, gaze[f, 0, 0], gaze[f, 0, 1], 0.0)])
    return path


def read_arkit_csv(path: Path | str, expression_to_arkit: np.ndarray, arkit_names: list[str], fps: float | None = None,
                   expression_names: list[str] | None = None, distance: float = 0.6) -> Take:
    """A Live Link Face CSV as a take: the 46 weights from the 52 ARKit values (bounded least
    squares through ``expression_to_arkit``), the head rotation from HeadYaw/Pitch/Roll, the head
    ``distance`` metres in front of a camera (the CSV has no translation). ``fps`` default: from
    the timecodes (frame field rolls over), else 60 (Live Link Face's rate)."""
    from scipy.optimize import lsq_linear

    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as e:
        raise TrackError(f"{path} cannot be read ({e}): pick a Live Link Face CSV") from e
    if not rows or not rows[0] or rows[0][0].strip() != "Timecode":
        raise TrackError(f"{path} is not a Live Link Face CSV (its first column is not 'Timecode')")
    header = [h.strip() for h in rows[0]]
    lower = [h.lower() for h in header]
    try:
        cols = [lower.index(n.lower()) for n in arkit_names if n.lower() != "tongueout" or "tongueout" in lower]
    except ValueError as e:
        raise TrackError(f"{path} lacks an ARKit column ({e}): export it from Live Link Face with blendshapes") from e
    names_present = [n for n in arkit_names if n.lower() != "tongueout" or "tongueout" in lower]
    sel = [arkit_names.index(n) for n in names_present]
    M = np.asarray(expression_to_arkit, np.float64)[:, sel]  # (46, k)
    data = [r for r in rows[1:] if r and r[0].strip()]
    if not data:
        raise TrackError(f"{path} has no data rows")
    times_tc = [r[0] for r in data]
    if fps is None:
        ff = []
        for tc in times_tc:
            try:
                ff.append(float(tc.split(":")[3]))
            except (IndexError, ValueError):
                pass
        fps = float(int(max(ff)) + 1) if ff and max(ff) >= 23 else 60.0
    A = np.array([[float(r[c]) for c in cols] for r in data], np.float64)
    weights = np.stack([lsq_linear(M.T, a, bounds=(0.0, 1.0), method="bvls").x for a in A]).astype(np.float32)
    times = []
    for k, tc in enumerate(times_tc):
        try:
            times.append(parse_timecode(tc, fps))
        except ValueError:
            times.append(k / fps)
    times = np.asarray(times) - times[0]
    hcols = [lower.index(h.lower()) if h.lower() in lower else None for h in HEAD_COLUMNS]
    R = np.stack([rotation_from_angles(*[float(r[c]) if c is not None else 0.0 for c in hcols]) for r in data])
    n = len(data)
    gaze = np.zeros((n, 2, 2))
    for eye, side in ((1, "Left"), (0, "Right")):  # the eye angles (radians; yaw +: toward the subject's left)
        for axis, what in ((0, "Yaw"), (1, "Pitch")):
            name = f"{side}Eye{what}".lower()
            if name in lower:
                gaze[:, eye, axis] = [_number(r, lower.index(name)) for r in data]
    return Take(fps=float(fps), time=times, rotation=R, translation=np.tile([0.0, 0.0, distance], (n, 1)),
                weights=weights, valid=np.ones(n, bool), flagged=np.zeros(n, bool), residual=np.full(n, np.nan),
                landmarks=np.full((n, 468, 2), np.nan, np.float32), K=np.eye(3), image_size=np.array([0, 0]),
                source=str(path), frame_index=np.round(times * fps).astype(np.int64),
                expression_names=list(expression_names or []), gaze=gaze.astype(np.float32))


def _number(row: list[str], col: int) -> float:
    """A CSV cell as a finite float (0 when missing or unreadable)."""
    try:
        x = float(row[col])
    except (IndexError, ValueError):
        return 0.0
    return x if math.isfinite(x) else 0.0
