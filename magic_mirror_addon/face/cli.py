"""``landmarks IMAGE_OR_VIDEO... --json OUT.json [--overlay DIR] [--refine] [--threads N]``.

Writes ``{"inputs": [{"path": P, "frames": [{"index": i, "faces": [{"bbox": [x0, y0, x1, y1],
"score": s, "presence": p, "landmarks": [[x, y, z], ... 468]}]}]}]}``. A picture is one frame
(index 0) with all its faces, largest first; a video lists every frame in order with the face the
tracker follows (none or one). An input that cannot be read is reported on stderr, kept in the
JSON with ``"error"`` and no frames, the other inputs are still processed, and the exit code is 1.

The JSON is streamed to ``OUT.json.part`` and renamed when complete, so long videos do not fill
memory and an interrupted run never leaves a truncated OUT.json behind.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TextIO

from .draw import draw_faces, write_png
from .landmarker import Face, FaceLandmarker
from .media import MediaError, iter_video_frames, media_kind, read_image
from .tracker import FaceTracker


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "landmarks",
        help="detect faces and their 468 MediaPipe landmarks in pictures and videos",
        description="Detect faces and 468 landmarks (x, y in pixels, z in the same scale). Pictures: "
        "all faces, largest first. Videos: every frame, tracking one face.",
    )
    p.add_argument("inputs", nargs="+", type=Path, metavar="IMAGE_OR_VIDEO")
    p.add_argument("--json", type=Path, required=True, metavar="OUT.json", help="where to write the landmarks")
    p.add_argument(
        "--overlay",
        type=Path,
        metavar="DIR",
        help="also write PNGs with the landmarks drawn: DIR/<name>_landmarks.png for a picture, "
        "DIR/<name>_landmarks/frame_000000.png ... for a video",
    )
    p.add_argument("--refine", action="store_true", help="one extra landmark pass per face (steadier; slower)")
    p.add_argument("--threads", type=int, default=None, help="OpenCV threads (default: OpenCV's choice)")
    p.set_defaults(func=run)


class JsonStream:
    """Writes the landmarks JSON incrementally, one frame per line."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.part = path, path.with_name(path.name + ".part")
        self.file: TextIO = self.part.open("w", encoding="utf-8")
        self.file.write('{"inputs": [')
        self._inputs = self._frames = 0

    def begin_input(self, path: str) -> None:
        self.file.write(("," if self._inputs else "") + f'\n{{"path": {json.dumps(path)}, "frames": [')
        self._inputs += 1
        self._frames = 0

    def frame(self, index: int, faces: list[Face]) -> None:
        record = {"index": index, "faces": [f.to_json() for f in faces]}
        self.file.write(("," if self._frames else "") + "\n  " + json.dumps(record, separators=(",", ":")))
        self._frames += 1

    def end_input(self, error: str | None = None) -> None:
        self.file.write("]" + (f', "error": {json.dumps(error)}' if error else "") + "}")

    def close(self) -> None:
        self.file.write("\n]}\n")
        self.file.close()
        self.part.replace(self.path)

    def abort(self) -> None:
        self.file.close()
        self.part.unlink(missing_ok=True)


class OverlayNamer:
    """Unique overlay paths in DIR: ``<stem>_landmarks[_2].png`` / ``<stem>_landmarks[_2]/``.

    The ``_landmarks`` suffix (and the check against the inputs) means an overlay can never
    overwrite one of the user's files, even with ``--overlay`` pointing at the inputs' folder."""

    def __init__(self, folder: Path, inputs: list[Path]):
        self.folder = folder
        self.taken = {p.resolve() for p in inputs}

    def _unique(self, stem: str, suffix: str) -> Path:
        n = 1
        while True:
            path = self.folder / f"{stem}_landmarks{'' if n == 1 else f'_{n}'}{suffix}"
            if path.resolve() not in self.taken:
                self.taken.add(path.resolve())
                return path
            n += 1

    def image(self, source: Path) -> Path:
        self.folder.mkdir(parents=True, exist_ok=True)
        return self._unique(source.stem, ".png")

    def video(self, source: Path) -> Path:
        folder = self._unique(source.stem, "")
        folder.mkdir(parents=True, exist_ok=True)
        return folder


def process_image(
    path: Path, landmarker: FaceLandmarker, out: JsonStream, overlays: OverlayNamer | None, refine: bool
) -> str:
    rgb = read_image(path)
    faces = landmarker.detect(rgb, refine=refine)
    out.begin_input(str(path))
    out.frame(0, faces)
    out.end_input()
    if overlays is not None:
        write_png(overlays.image(path), draw_faces(rgb, faces))
    h, w = rgb.shape[:2]
    return f"picture {w}x{h}, {len(faces)} face(s)"


def process_video(
    path: Path, landmarker: FaceLandmarker, out: JsonStream, overlays: OverlayNamer | None, refine: bool
) -> str:
    frames = iter_video_frames(path)
    first = next(frames)  # raises MediaError before anything is written for this input
    tracker = FaceTracker(landmarker, refine=refine)
    folder = overlays.video(path) if overlays is not None else None
    out.begin_input(str(path))
    index, rgb = 0, first
    while rgb is not None:
        face = tracker.update(rgb)
        faces = [] if face is None else [face]
        out.frame(index, faces)
        if folder is not None:
            write_png(folder / f"frame_{index:06d}.png", draw_faces(rgb, faces))
        index += 1
        rgb = next(frames, None)
    out.end_input()
    s = tracker.stats
    found = s.frames - s.lost
    return f"video, {s.frames} frames, face on {found} (detector on {s.detections}, {s.scene_cuts} scene cut(s))"


def process(
    path: Path, landmarker: FaceLandmarker, out: JsonStream, overlays: OverlayNamer | None, refine: bool
) -> str:
    """One input, image or video by content; returns a one-line summary."""
    if media_kind(path) == "video":
        return process_video(path, landmarker, out, overlays, refine)
    return process_image(path, landmarker, out, overlays, refine)


def run(args: argparse.Namespace) -> int:
    from .. import checks

    checks.integer("--threads", args.threads, 1, 256)
    checks.writable_output("--json", args.json, inputs=args.inputs)
    checks.writable_output("--overlay", args.overlay, folder=True)
    landmarker = FaceLandmarker(threads=args.threads)  # ModelFileError: reported by cli.main
    overlays = OverlayNamer(args.overlay, args.inputs) if args.overlay else None
    out = JsonStream(args.json)
    failed = 0
    try:
        for path in args.inputs:
            try:
                print(f"{path}: {process(path, landmarker, out, overlays, args.refine)}")
            except MediaError as exc:
                failed += 1
                print(f"error: {exc}", file=sys.stderr)
                out.begin_input(str(path))
                out.end_input(error=str(exc))
    except BaseException:
        out.abort()
        raise
    out.close()
    print(f"wrote {args.json}" + (f" and overlays in {args.overlay}" if overlays else ""))
    if failed:
        print(f"error: {failed} of {len(args.inputs)} input(s) could not be read (see above)", file=sys.stderr)
    return 1 if failed else 0
