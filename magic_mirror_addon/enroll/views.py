"""Enrollment inputs: photos or a video -> checked views with landmarks (bad input handled here).

Each input becomes a :class:`View` that is either used or rejected with a reason the report names:
unreadable file, no face, duplicate of another photo; warnings for several faces (the largest is
used) and for an expressive face (landmark openness measures). Views of a video are picked by
:func:`choose_video_views`: spread evenly over the yaw range the video covers (a quick per-frame PnP
pose), sharp (variance of the Laplacian on a face crop of fixed size), with a neutral expression.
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


VIEW_MIN_SEPARATION_DEG = 4.0    # two video views closer than this in yaw are near-duplicates
PARTIAL_DECODE = 0.9             # fewer decoded frames than this share of the container's count: warn


@dataclass
class VideoCandidate:
    frame: int
    yaw: float
    pitch: float
    sharpness: float
    openness: dict
    segment: int                      # frames of one segment were followed without a loss or cut


def spread_over_yaw(yaw: np.ndarray, sharp: np.ndarray, k: int,
                    min_separation: float = VIEW_MIN_SEPARATION_DEG) -> list[int]:
    """Indices of up to ``k`` candidates spread evenly over the yaw range they cover: the targets
    are ``k`` evenly spaced yaws from the smallest to the largest, each taken by the candidate that
    best trades closeness to it against sharpness; two picks are never within ``min_separation``
    degrees of each other (no near-duplicate frames), so a narrow turn gives fewer views."""
    if len(yaw) == 0 or k <= 0:
        return []
    lo, hi = float(yaw.min()), float(yaw.max())
    n = int(min(k, len(yaw), 1 + np.floor((hi - lo) / min_separation)))
    rel = sharp / max(float(sharp.max()), 1e-12)
    if n <= 1:
        # one view: the most frontal of the sharp ones
        return [int(np.argmin(np.abs(yaw) / max(min_separation, 1e-6) - 2.0 * rel))]
    targets = np.linspace(lo, hi, n)
    spacing = (hi - lo) / (n - 1)
    chosen: list[int] = []
    # the frontal-most target first, so a front view is never lost to a neighbour's pick
    for t in sorted(targets, key=abs):
        cost = np.abs(yaw - t) / spacing - 0.5 * rel
        for c in chosen:
            cost[np.abs(yaw - yaw[c]) < min_separation] = np.inf
        cost[np.abs(yaw - t) > 0.5 * spacing + 1e-9] = np.inf
        if np.isfinite(cost).any():
            chosen.append(int(np.argmin(cost)))
    return sorted(chosen, key=lambda i: yaw[i])


def choose_video_views(path: Path, head, landmarker, k: int, *, max_frames: int = 600,
                       should_cancel: Callable[[], bool] | None = None,
                       on_step: Callable[[int], None] | None = None,
                       notes: list[str] | None = None) -> list[View]:
    """Pick ``k`` frames of a video of a head turn.

    Every frame is decoded; landmarks are tracked on every ``stride``-th one (``stride`` keeps
    their number at ``max_frames`` or below, so a long video is seen whole). Candidates are the
    sharp (>= 40 % of the median sharpness) frames with a neutral face; :func:`spread_over_yaw`
    spreads the picks over the yaw range. Each view records its tracking segment in
    ``extra["video_segment"]``: frames followed without a loss or cut are one person. ``notes``
    receives why fewer than ``k`` views came back, and a warning when the file decoded only in
    part."""
    from ..face import FaceTracker, iter_video_frames
    from ..face.media import video_info

    notes = notes if notes is not None else []
    try:
        _, n_container = video_info(path)
    except Exception:
        n_container = 0
    stride = max(1, int(np.ceil(n_container / max_frames))) if n_container else 1
    tracker = FaceTracker(landmarker)
    cands: list[VideoCandidate] = []
    n_decoded, segment, last_events = 0, 0, 0
    for i, rgb in enumerate(iter_video_frames(path)):
        n_decoded += 1
        if should_cancel is not None and i % 10 == 0 and should_cancel():
            raise EnrollmentCancelled("enrollment cancelled")
        if i % stride:
            continue
        face = tracker.update(rgb)
        s = tracker.stats
        events = s.lost + s.scene_cuts + s.switches
        if events != last_events:
            segment, last_events = segment + 1, events
        if on_step:
            on_step(i)
        if face is None:
            continue
        lm = np.asarray(face.landmarks, np.float64)[:, :2]
        yaw, pitch = quick_pose(head, lm, rgb.shape[1], rgb.shape[0])
        cands.append(VideoCandidate(i, yaw, pitch, sharpness(rgb, np.asarray(face.bbox)), openness(lm), segment))
    if n_container and n_decoded < PARTIAL_DECODE * n_container:
        notes.append(f"only {n_decoded} of the {n_container} frames of {path.name} could be decoded (a damaged file, "
                     "or a codec OpenCV reads only in part): the views come from the decoded part; re-encode the "
                     "video (for example to H.264 MP4) to use all of it")
    if not cands:
        return []
    sharp = np.array([c.sharpness for c in cands])
    neutral = np.array([not expression_warnings(c.openness) for c in cands])
    ok = (sharp >= 0.4 * np.median(sharp)) & neutral
    if ok.sum() < min(k, len(cands)):
        ok = sharp >= 0.4 * np.median(sharp)
    idx = np.flatnonzero(ok)
    yaw = np.array([cands[i].yaw for i in idx])
    picks = spread_over_yaw(yaw, sharp[idx], k)
    frames = sorted(cands[idx[p]].frame for p in picks)
    if len(frames) < k:
        why = (f"only {len(idx)} frame(s) show a sharp face" if len(idx) < k else
               f"the head turn covers only {yaw.max() - yaw.min():.0f} degrees of yaw ({yaw.min():+.0f} to "
               f"{yaw.max():+.0f}), room for {len(frames)} distinct view(s) at least "
               f"{VIEW_MIN_SEPARATION_DEG:.0f} degrees apart")
        notes.append(f"{path.name}: {len(frames)} of the {k} views asked for: {why}; film a slow head turn from "
                     "about 40 degrees left to 40 degrees right")
    by_frame = {c.frame: c for c in cands}
    # second pass: fetch the chosen frames and detect them as stills (refined landmarks)
    views = []
    want = set(frames)
    for i, rgb in enumerate(iter_video_frames(path)):
        if i in want:
            v = View(source=f"{path.name} frame {i}", path=path, frame=i, rgb=rgb)
            v.content_hash = hashlib.sha1(np.ascontiguousarray(rgb).tobytes()).hexdigest()
            v.extra["video_segment"] = by_frame[i].segment
            _detect(v, landmarker)
            views.append(v)
        if i >= frames[-1]:
            break
    return views


def view_masks(images: Iterable[np.ndarray], landmarks=None, person: bool = True,
               eye_grow: float | None = None) -> list[np.ndarray]:
    """Per view (H, W) bool, the pixels that belong on the head's texture: the person (selfie
    segmentation, with ``person``) minus the detected eyes (the iris and sclera belong on the
    eyeballs, not on the lids), grown by ``eye_grow`` x the eye-corner distance (None:
    eyes.EYE_MASK_GROW). ``landmarks``: one (468, 2) array per view, or None."""
    from . import eyes as eyes_mod

    grow = eyes_mod.EYE_MASK_GROW if eye_grow is None else eye_grow
    masks = []
    for k, img in enumerate(images):
        h, w = img.shape[:2]
        m = np.ones((h, w), bool)
        if person:
            from ..texture.segment import person_mask
            m &= person_mask(img)
        if landmarks is not None and k < len(landmarks):
            lm = np.asarray(landmarks[k])
            m &= ~eyes_mod.eye_masks(lm, w, h, grow * eye_corner_distance(lm))
        masks.append(m)
    return masks
