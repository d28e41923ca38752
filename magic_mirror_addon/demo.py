"""``demo``: the whole workflow end to end on media that may be redistributed.

The person is the public-domain astronaut portrait that ships inside scikit-image; the footage is
rendered here from her enrolled head performing a scripted sequence (``performance.py``: blinks,
jaw, smiles, brows, pucker, speech-like lips, head turns). Nothing is downloaded and nothing from
the development media is used. Steps, each timed (``[demo] ...`` lines), results under ``out/demo/``
(or ``-o``):

1. ``landmarks``: faces and 468 landmarks of the photo (``landmarks.json``, ``overlay/``);
2. ``enroll``: her head from that one photo (``astronaut/``; one view, so depth is guessed);
3. footage: headless Blender renders the head performing the script (``footage/frame_*.png``,
   ``footage.mp4``; the scripted truth in ``performance_truth.npz``);
4. ``track``: the footage back into a take (``take.npz``, ``take.csv``, ``take_report.json``);
5. the caricature texture of the enrollment in the face-aware Toon style
   (``astronaut/caricature_toon.png``), when the
   texture stage is installed;
6. ``bake`` (headless Blender, the add-on's own operators): "Astronaut Head" tracked,
   "Astronaut Caricature" baked (rig + corrective), saved as ``demo.blend`` with its ``.pc2``
   cache beside it, and the preview ``preview/preview_*.png`` + ``preview/preview.mp4`` (made by
   Blender): input frame | tracked head | textured caricature;
7. ``eyes``: the landmark detector on every preview panel, the share of eye-contour pixels darker
   than 0.55x the face median (``report.json``; target >= 0.25 in every open-eyed face).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .paths import ROOT_DIR

NAME = "Astronaut"
FRAMES, FPS, SIZE = 48, 24.0, 320  # 2 seconds of footage at 320 x 320
STYLE = "toon"  # the demo caricature's texture: the face-aware style


def astronaut_path(out_dir: Path) -> Path:
    """Write scikit-image's astronaut to ``out_dir`` as a PNG (RGB) and return its path."""
    import cv2
    from skimage import data

    path = out_dir / "astronaut.png"
    if not path.exists():
        cv2.imwrite(str(path), cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    return path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the whole workflow on the embedded default (the astronaut photo): "
                                    "enroll, footage, track, texture, bake, preview")
    p.add_argument("-o", "--out", type=Path, default=ROOT_DIR / "out" / "demo", help="output folder (default out/demo)")
    p.add_argument("--frames", type=int, default=FRAMES, help=f"frames of footage (default {FRAMES})")
    p.set_defaults(func=run)


def performance_take(enrollment_dir: Path, n_frames: int, fps: float, size: int):
    """The scripted performance as a take (the truth the footage is rendered from)."""
    from .enroll import load_enrollment
    from .head import load_head
    from .performance import camera_poses, face_pivot, scripted_performance
    from .track.take import Take

    head = load_head()
    e = load_enrollment(enrollment_dir)
    perf = scripted_performance(n_frames=n_frames, fps=fps, names=list(head.expression_names))
    K, R, t = camera_poses(perf, face_pivot(e.neutral, head), size)
    n = len(R)
    return Take(fps=float(fps), time=np.arange(n) / fps, rotation=R, translation=t, weights=perf.weights,
                valid=np.ones(n, bool), flagged=np.zeros(n, bool), residual=np.zeros(n),
                landmarks=np.full((n, 468, 2), np.nan, np.float32), K=K, image_size=np.array([size, size]),
                source="scripted performance", frame_index=np.arange(n), expression_names=list(head.expression_names))


def _headless(args: list[str]) -> dict:
    from .headless import run_headless

    return run_headless(args)


def _caricature_texture(enrollment: Path) -> str:
    """Make the enrollment's caricature texture if the texture stage is installed -> what happened."""
    try:
        from .caricature_texture.pipeline import make_caricature_texture
    except ImportError:
        return "skipped (the caricature texture stage is not installed: the caricature uses the photo)"
    from .caricature_texture.pipeline import style_texture_path

    path = style_texture_path(enrollment, STYLE)
    make_caricature_texture(enrollment, style=STYLE, size=1024, output=path)
    return str(path)


PANELS = ("input", "head", "caricature")
EYE_DARK_TARGET = 0.25
OPEN_EYE = 0.18  # eye contour height / width: below it the eyes are (half) closed: a blink frame


BLINK = 0.5  # frames whose scripted eyeBlink weight reaches this are blinks


def preview_eye_darkness(preview_dir: Path, photo: Path | None = None, landmarker=None,
                         blinking: np.ndarray | None = None) -> dict:
    """The eyes of the preview as a viewer sees them: the landmark detector run on each panel
    (input | head | caricature) of every ``preview_*.png``, and per face the share of eye-contour
    pixels darker than 0.55x the face's median (``enroll.eyes.eye_dark_share``). Per panel: the
    faces found, min / mean share over the open-eye frames (blinks left out: a closed lid is
    skin; ``blinking`` (F,) bool marks the script's blinks, the detector's contour opening the
    rest), frames below the target; beside it the same figure on the enrollment ``photo``."""
    import cv2

    from .enroll.eyes import eye_contour, eye_dark_share
    from .face import FaceLandmarker

    landmarker = landmarker or FaceLandmarker()
    shares: dict[str, list[float]] = {p: [] for p in PANELS}
    found = {p: 0 for p in PANELS}
    frames = sorted(Path(preview_dir).glob("preview_*.png"))
    skipped = 0
    for i, path in enumerate(frames):
        if blinking is not None and i < len(blinking) and blinking[i]:
            skipped += 1
            continue
        img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        w = img.shape[1] // len(PANELS)
        for k, name in enumerate(PANELS):
            panel = np.ascontiguousarray(img[:, k * w:(k + 1) * w])
            faces = landmarker.detect(panel, refine=True)
            if not faces:
                continue
            found[name] += 1
            lm = faces[0].landmarks[:, :2]
            opening = min(np.ptp(eye_contour(lm, s)[:, 1]) / max(np.ptp(eye_contour(lm, s)[:, 0]), 1e-6) for s in (0, 1))
            if opening >= OPEN_EYE:
                shares[name].append(eye_dark_share(panel, lm))
    out = {"frames": len(frames), "blink_frames_left_out": skipped, "target": EYE_DARK_TARGET}
    for name in PANELS:
        v = np.array([x for x in shares[name] if np.isfinite(x)])
        out[name] = {"faces": found[name], "open_eye_frames": int(len(v)),
                     "min": round(float(v.min()), 3) if len(v) else None,
                     "mean": round(float(v.mean()), 3) if len(v) else None,
                     "below_target": int((v < EYE_DARK_TARGET).sum())}
    if photo is not None:
        img = cv2.cvtColor(cv2.imread(str(photo)), cv2.COLOR_BGR2RGB)
        faces = landmarker.detect(img, refine=True)
        out["photo"] = round(eye_dark_share(img, faces[0].landmarks[:, :2]), 3) if faces else None
    return out


def run(args: argparse.Namespace) -> int:
    from .cli import main as cli_main
    from .errors import MagicMirrorError

    out: Path = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    def step(name: str, t0: float, what: str) -> None:
        timings[name] = time.perf_counter() - t0
        print(f"[demo] {name}: {what} ({timings[name]:.1f} s, {time.perf_counter() - t_all:.0f} s total)", flush=True)

    try:
        photo = astronaut_path(out)
        t0 = time.perf_counter()
        rc = cli_main(["landmarks", str(photo), "--json", str(out / "landmarks.json"), "--overlay", str(out / "overlay")])
        if rc != 0:
            return rc
        faces = json.loads((out / "landmarks.json").read_text())["inputs"][0]["frames"][0]["faces"]
        if not faces:
            print("error: the demo photo gave no face; the landmark models may be damaged: run ./mm setup", file=sys.stderr)
            return 1
        step("landmarks", t0, f"{len(faces)} face(s) in {photo.name}")

        t0 = time.perf_counter()
        enrollment = out / "astronaut"
        rc = cli_main(["enroll", str(photo), "-o", str(enrollment), "--overwrite"])
        if rc != 0:
            return rc
        step("enroll", t0, str(enrollment))

        t0 = time.perf_counter()
        from .track.take import save_take
        from .performance import write_mp4

        script = performance_take(enrollment, args.frames, FPS, SIZE)
        truth = save_take(script, out / "performance_truth.npz")
        names = list(script.expression_names)
        blinking = np.max([script.weights[:, names.index(n)] for n in ("eyeBlinkLeft", "eyeBlinkRight")], 0) >= BLINK
        footage = out / "footage"
        for old in footage.glob("frame_*.png"):
            old.unlink()
        made = _headless(["render-take", str(enrollment), str(truth), str(footage), "--name", NAME])
        frames = sorted(footage.glob("frame_*.png"))
        video = write_mp4(out / "footage.mp4", frames, FPS)
        step("footage", t0, f"{made['frames']} frames of the scripted performance rendered by Blender -> {video.name}")

        t0 = time.perf_counter()
        take = out / "take.npz"
        rc = cli_main(["track", str(video), "--subject", str(enrollment), "-o", str(take), "--csv", str(out / "take.csv")])
        if rc != 0:
            return rc
        step("track", t0, f"{take.name}, {(out / 'take.csv').name}")

        t0 = time.perf_counter()
        step("texture", t0, _caricature_texture(enrollment))

        t0 = time.perf_counter()
        blend = out / "demo.blend"
        made = _headless(["bake", str(enrollment), str(take), str(blend), "--name", NAME,
                          "--preview", str(out / "preview"), "--footage", str(footage)])
        step("bake", t0, f"{made['caricature']!r}: {made.get('frames')} frames, rig alone vs exact "
                         f"{made.get('rig_vs_exact_mm', float('nan')):.2f} mm; preview {made.get('preview_mp4')}")
        t0 = time.perf_counter()
        eyes = preview_eye_darkness(out / "preview", photo, blinking=blinking)
        step("eyes", t0, "eye-contour pixels darker than 0.55x the face median (target >= "
                         f"{EYE_DARK_TARGET}; the photo: {eyes.get('photo')}): " + ", ".join(
                             f"{p} min {eyes[p]['min']} mean {eyes[p]['mean']} ({eyes[p]['faces']} faces, "
                             f"{eyes[p]['open_eye_frames']} open-eyed)" for p in PANELS) + f"; {eyes['blink_frames_left_out']} blink frames left out")
    except (MagicMirrorError, RuntimeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    total = time.perf_counter() - t_all
    (out / "timings.json").write_text(json.dumps({**timings, "total": total}, indent=1))
    (out / "report.json").write_text(json.dumps({"eye_dark_share": eyes}, indent=1))
    print(f"[demo] done in {total:.0f} s: {blend} and {out / 'preview' / 'preview.mp4'}")
    return 0

