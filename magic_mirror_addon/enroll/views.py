"""Enrollment inputs: photos or a video -> checked views with landmarks (bad input handled here).

Each input becomes a :class:`View` that is either used or rejected with a reason the report names:
unreadable file, no face, duplicate of another photo; warnings for several faces (the largest is
used) and for an expressive face (landmark openness measures). Views of a video are picked by
:func:`choose_video_views`: spread of yaw/pitch (farthest-point sampling on a quick per-frame PnP
pose), sharpness (variance of the Laplacian on a face crop of fixed size) and a neutral expression.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from ..errors import EnrollmentCancelled
from ..face.metrics import eye_corner_distance
from .fit import DEFAULT_PHI, ViewObservation, base_landmark_weights, camera_yaw_pitch, \
    init_pose, landmark_basis, make_camera

# landmark openness measures (MediaPipe FaceMesh indices)
MOUTH_INNER = (13, 14)
FACE_HEIGHT = (168, 152)         # nose bridge - chin: not foreshortened by yaw (mouth width is)
EYE_R = (159, 145, 33, 133)      # upper lid, lower lid, corners (subject's right eye)
EYE_L = (386, 374, 362, 263)
MOUTH_OPEN_MAX = 0.13            # inner-lip gap / face height; neutral renders 0.03-0.11 (yaw <= 30), speaking/smiling photos 0.16
EYES_CLOSED_MIN = 0.12           # lid gap / eye width; open eyes measure 0.22-0.47
DUPLICATE_NME = 0.25             # % of the eye-corner distance: landmarks this close = the same photo


@dataclass
class View:
    source: str                       # file name (or "video.mp4 frame 120")
    path: Path
    frame: int | None = None
    rgb: np.ndarray | None = None
    landmarks: np.ndarray | None = None   # (468, 2) px
    bbox: np.ndarray | None = None
    n_faces: int = 0
    focal35: float | None = None      # EXIF FocalLengthIn35mmFilm, mm
    content_hash: str | None = None
    openness: dict = field(default_factory=dict)
    sharpness: float | None = None
    used: bool = True
    reason: str | None = None         # why rejected
    warnings: list[str] = field(default_factory=list)
    extra: dict = field(default_factory=dict)  # e.g. identity_residual_percent, for the report

    def reject(self, reason: str) -> None:
        self.used, self.reason = False, reason
        self.rgb = None

    @property
    def size(self) -> tuple[int, int] | None:
        return None if self.rgb is None else (int(self.rgb.shape[1]), int(self.rgb.shape[0]))


def exif_focal35(path: Path) -> float | None:
    """EXIF FocalLengthIn35mmFilm (tag 0xA405 in the Exif IFD), mm, or None. Pillow when present,
    else a minimal JPEG/TIFF EXIF reader (Blender's Python has no Pillow)."""
    try:
        from PIL import Image
    except ImportError:
        value = _exif_focal35_raw(Path(path))
    else:
        try:
            with Image.open(path) as im:
                exif = im.getexif()
                value = exif.get_ifd(0x8769).get(0xA405) or exif.get(0xA405)
        except Exception:
            value = None
    try:
        value = float(value) if value else None
    except (TypeError, ValueError):
        return None
    return value if value and 5.0 <= value <= 600.0 else None


def _exif_focal35_raw(path: Path) -> int | None:
    """Tag 0xA405 from a JPEG's APP1 Exif segment (TIFF IFD0 -> Exif IFD), without Pillow."""
    import struct

    try:
        data = path.read_bytes()[: 1 << 20]
        if data[:2] != b"\xff\xd8":
            return None
        i = 2
        while i + 4 <= len(data) and data[i] == 0xFF:
            marker, size = data[i + 1], struct.unpack(">H", data[i + 2:i + 4])[0]
            if marker == 0xE1 and data[i + 4:i + 10] == b"Exif\x00\x00":
                t = data[i + 10:i + 2 + size]
                e = "<" if t[:2] == b"II" else ">"

                def entries(off):
                    n = struct.unpack(e + "H", t[off:off + 2])[0]
                    for k in range(n):
                        tag, typ, cnt, val = struct.unpack(e + "HHI4s", t[off + 2 + 12 * k: off + 14 + 12 * k])
                        yield tag, typ, val

                ifd0 = struct.unpack(e + "I", t[4:8])[0]
                for tag, typ, val in entries(ifd0):
                    if tag == 0x8769:
                        for tag2, typ2, val2 in entries(struct.unpack(e + "I", val)[0]):
                            if tag2 == 0xA405:
                                return struct.unpack(e + ("H" if typ2 == 3 else "I"), val2[:2 if typ2 == 3 else 4])[0]
                return None
            i += 2 + size
    except (OSError, struct.error, IndexError):
        return None
    return None


def openness(lm: np.ndarray) -> dict:
    """Mouth and eye openness ratios from 468 landmarks (scale free)."""
    d = lambda a, b: float(np.linalg.norm(lm[a, :2] - lm[b, :2]))
    mouth = d(*MOUTH_INNER) / max(d(*FACE_HEIGHT), 1e-9)
    eyes = 0.5 * (d(EYE_R[0], EYE_R[1]) / max(d(EYE_R[2], EYE_R[3]), 1e-9)
                  + d(EYE_L[0], EYE_L[1]) / max(d(EYE_L[2], EYE_L[3]), 1e-9))
    return {"mouth": round(mouth, 4), "eyes": round(eyes, 4)}


def expression_warnings(op: dict) -> list[str]:
    w = []
    if op["mouth"] > MOUTH_OPEN_MAX:
        w.append(f"mouth open (openness {op['mouth']:.2f} > {MOUTH_OPEN_MAX}): use a photo with a neutral, closed mouth")
    if op["eyes"] < EYES_CLOSED_MIN:
        w.append(f"eyes (nearly) closed (openness {op['eyes']:.2f} < {EYES_CLOSED_MIN}): use a photo with open eyes")
    return w


def sharpness(rgb: np.ndarray, bbox: np.ndarray, size: int = 160) -> float:
    """Variance of the Laplacian on the face crop resampled to ``size`` px (comparable across sizes)."""
    x0, y0, x1, y1 = [int(round(v)) for v in bbox]
    h, w = rgb.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return 0.0
    crop = cv2.cvtColor(np.ascontiguousarray(rgb[y0:y1, x0:x1]), cv2.COLOR_RGB2GRAY)
    crop = cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)
    return float(cv2.Laplacian(crop, cv2.CV_64F).var())


def _detect(view: View, landmarker) -> None:
    faces = landmarker.detect(view.rgb, refine=True)
    view.n_faces = len(faces)
    if not faces:
        view.reject("no face found")
        return
    if len(faces) > 1:
        view.warnings.append(f"{len(faces)} faces found; using the largest")
    face = faces[0]
    view.landmarks = np.asarray(face.landmarks, np.float64)[:, :2].copy()
    view.bbox = np.asarray(face.bbox, np.float64)
    view.openness = openness(view.landmarks)
    view.warnings += expression_warnings(view.openness)
    view.sharpness = sharpness(view.rgb, view.bbox)


def load_photo_views(paths: Iterable[Path], landmarker, on_step: Callable[[int, int], None] | None = None) -> list[View]:
    """Read and detect every photo; rejects unreadable files, photos without a face and duplicates."""
    from ..face import MediaError, read_image

    paths = [Path(p) for p in paths]
    views: list[View] = []
    for i, p in enumerate(paths):
        v = View(source=p.name, path=p)
        views.append(v)
        try:
            v.rgb = read_image(p)
        except (MediaError, OSError, ValueError) as e:
            v.reject(f"unreadable: {e}")
            continue
        v.content_hash = hashlib.sha1(np.ascontiguousarray(v.rgb).tobytes()).hexdigest()
        v.focal35 = exif_focal35(p)
        _detect(v, landmarker)
        if on_step:
            on_step(i + 1, len(paths))
    mark_duplicates(views)
    return views


def mark_duplicates(views: list[View]) -> None:
    """Reject the second copy of the same photo: same decoded pixels, or same size and landmarks
    within DUPLICATE_NME % (a re-saved / re-encoded copy)."""
    kept: list[View] = []
    for v in views:
        if not v.used:
            continue
        for k in kept:
            same = v.content_hash is not None and v.content_hash == k.content_hash
            if not same and v.size == k.size and v.landmarks is not None:
                s = eye_corner_distance(k.landmarks)
                same = 100.0 * np.linalg.norm(v.landmarks - k.landmarks, axis=1).mean() / s < DUPLICATE_NME
            if same:
                v.reject(f"duplicate of {k.source}")
                v.warnings.append(f"{v.source} is the same photo as {k.source}; it was used once")
                break
        else:
            kept.append(v)


def observations(views: list[View]) -> list[ViewObservation]:
    """Fit inputs of the used views; photos whose EXIF 35 mm focal lengths differ get their own
    focal group (f = f35 / 43.27 mm * image diagonal), the others share one."""
    used = [v for v in views if v.used]
    groups: dict = {}
    obs = []
    for v in used:
        key = round(v.focal35, 1) if v.focal35 else None
        g = groups.setdefault(key, len(groups))
        w, h = v.size
        phi = v.focal35 / 43.27 if v.focal35 else DEFAULT_PHI
        obs.append(ViewObservation(v.landmarks, w, h, v.rgb, g, phi, v.focal35 is not None))
    return obs


def quick_pose(head, lm: np.ndarray, width: int, height: int) -> tuple[float, float]:
    """(yaw, pitch) degrees of a view from PnP on the mean head's landmarks (default focal)."""
    mean, _ = landmark_basis(head)
    obs = ViewObservation(lm, width, height)
    f = DEFAULT_PHI * obs.diagonal
    rvec, t = init_pose(mean, lm, f, obs, base_landmark_weights(head))
    return camera_yaw_pitch(make_camera(rvec, t, f, obs))


def choose_video_views(path: Path, head, landmarker, k: int, *, max_frames: int = 600,
                       should_cancel: Callable[[], bool] | None = None,
                       on_step: Callable[[int], None] | None = None) -> list[View]:
    """Pick ``k`` frames of a video: tracked landmarks per frame (every ``stride``-th frame for long
    videos), quick PnP pose, sharpness, openness; candidates = neutral and sharp (>= 40 % of the
    median sharpness); then farthest-point sampling in (yaw, pitch) starting from the most frontal,
    each pick's distance multiplied by its relative sharpness."""
    from ..face import FaceTracker, iter_video_frames

    tracker = FaceTracker(landmarker)
    cands = []
    n = 0
    for i, rgb in enumerate(iter_video_frames(path)):
        n += 1
        if should_cancel is not None and i % 10 == 0 and should_cancel():
            raise EnrollmentCancelled("enrollment cancelled")
        face = tracker.update(rgb)
        if face is None:
            continue
        lm = np.asarray(face.landmarks, np.float64)[:, :2]
        op = openness(lm)
        yaw, pitch = quick_pose(head, lm, rgb.shape[1], rgb.shape[0])
        cands.append((i, yaw, pitch, sharpness(rgb, np.asarray(face.bbox)), op))
        if on_step:
            on_step(i)
        if i + 1 >= max_frames:
            break
    if not cands:
        return []
    sharp = np.array([c[3] for c in cands])
    neutral = np.array([not expression_warnings(c[4]) for c in cands])
    ok = (sharp >= 0.4 * np.median(sharp)) & neutral
    if ok.sum() < min(k, len(cands)):
        ok = sharp >= 0.4 * np.median(sharp)
    idx = np.flatnonzero(ok)
    ang = np.array([[cands[i][1], cands[i][2]] for i in idx])
    rel = sharp[idx] / sharp[idx].max()
    chosen = [int(np.argmin(np.hypot(ang[:, 0], ang[:, 1]) - 5.0 * rel))]
    while len(chosen) < min(k, len(idx)):
        d = np.min(np.linalg.norm(ang[:, None] - ang[chosen][None], axis=2), axis=1) * (0.5 + 0.5 * rel)
        d[chosen] = -1
        if d.max() < 3.0:   # no view left that adds at least 3 degrees of spread
            break
        chosen.append(int(np.argmax(d)))
    frames = sorted(int(cands[idx[c]][0]) for c in chosen)
    # second pass: fetch the chosen frames and detect them as stills (refined landmarks)
    views = []
    want = set(frames)
    for i, rgb in enumerate(iter_video_frames(path)):
        if i in want:
            v = View(source=f"{path.name} frame {i}", path=path, frame=i, rgb=rgb)
            v.content_hash = hashlib.sha1(np.ascontiguousarray(rgb).tobytes()).hexdigest()
            _detect(v, landmarker)
            views.append(v)
        if i >= frames[-1]:
            break
    return views


def view_masks(images: Iterable[np.ndarray], landmarks=None, person: bool = True) -> list[np.ndarray]:
    """Per view (H, W) bool, the pixels that belong on the head's texture: the person (selfie
    segmentation, with ``person``) minus the detected eyes (the iris and sclera belong on the
    eyeballs, not on the lids). ``landmarks``: one (468, 2) array per view, or None."""
    from . import eyes as eyes_mod

    masks = []
    for k, img in enumerate(images):
        h, w = img.shape[:2]
        m = np.ones((h, w), bool)
        if person:
            from ..texture.segment import person_mask
            m &= person_mask(img)
        if landmarks is not None and k < len(landmarks):
            lm = np.asarray(landmarks[k])
            m &= ~eyes_mod.eye_masks(lm, w, h, eyes_mod.EYE_MASK_GROW * eye_corner_distance(lm))
        masks.append(m)
    return masks
