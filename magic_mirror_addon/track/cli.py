"""``track VIDEO --subject SUBJECT_DIR -o TAKE.npz [--csv ARKIT.csv] [--start S --end E] [--retarget]``.

Without ``--retarget`` the footage must show the enrolled person: another person's face is
refused (exit 1, nothing written). With it, the performer's own identity is fitted from the
footage and the take drives the subject's head with the performer's expressions and head motion.
A failed run (no face, someone else, a video that stops early) never replaces an existing take.

Also ``track --csv RECORDING.csv --subject SUBJECT_DIR -o TAKE.npz`` (no video): a Live Link Face
CSV read back into a take for the enrolled head.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .errors import TrackError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="footage of the enrolled person -> a take (pose + 46 weights per frame)")
    p.add_argument("video", nargs="?", type=Path, help="the footage (omit it to read --csv into a take)")
    p.add_argument("--subject", type=Path, help="enrollment folder (default: the template head)")
    p.add_argument("-o", "--output", type=Path, required=True, help="TAKE.npz to write (report.json beside it)")
    p.add_argument("--csv", type=Path, help="with VIDEO: also write this ARKit CSV (Live Link Face layout); "
                                           "without VIDEO: read it")
    p.add_argument("--start", type=float, default=None, help="start time in seconds")
    p.add_argument("--end", type=float, default=None, help="end time in seconds")
    p.add_argument("--flow", action="store_true", help="add the texture-to-frame optical flow term (E_flow; "
                                                     "needs an enrolled --subject, about 3x slower)")
    p.add_argument("--focal", type=float, default=None, help="focal length in pixels (default: from the "
                                                           "enrollment if same image size, else estimated)")
    p.add_argument("--fps", type=float, default=None, help="reading --csv: its frame rate (default: from the "
                                                         "timecodes, else 60)")
    p.add_argument("--retarget", action="store_true", help="the performer is someone else: fit their identity from "
                                                         "the footage and drive --subject's head with their "
                                                         "expressions and head motion")
    p.add_argument("--threads", type=int, default=1, help="OpenCV threads")
    p.set_defaults(func=run)


def _model(subject: Path | None):
    from .model import subject_model, template_model

    return subject_model(subject) if subject else template_model()


def check_args(args: argparse.Namespace) -> None:
    """Refuse bad values and unwritable outputs before any work (checks.py: one rule for all commands)."""
    from .. import checks

    if args.video is None and not args.csv:
        raise TrackError("give a VIDEO to track, or --csv RECORDING.csv to read a Live Link Face CSV")
    checks.number("--start", args.start, 0)
    checks.number("--end", args.end, 0, lo_open=True)
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise checks.ArgumentError(f"--end {args.end} is not after --start {args.start}: give an end after the start")
    checks.number("--focal", args.focal, 0, 1e6, lo_open=True)
    checks.number("--fps", args.fps, 0, 1000, lo_open=True)
    checks.integer("--threads", args.threads, 1, 256)
    if args.video is not None:
        checks.existing_file("VIDEO", args.video, "footage of the enrolled person (a video file)")
        checks.writable_output("--csv", args.csv, inputs=[args.video])
    else:
        checks.existing_file("--csv", args.csv, "Live Link Face CSV recording")
    if args.subject is not None and not (Path(args.subject) / "enrollment.npz").is_file():
        raise checks.ArgumentError(f"--subject {args.subject} is not an enrollment folder (no enrollment.npz): "
                                   "run `enroll` first, or leave --subject out for the template head")
    checks.writable_output("-o", args.output, inputs=[args.video, args.csv if args.video is None else None])
    checks.writable_output("report.json", args.output.parent / "report.json", inputs=[args.video])
    checks.distinct_outputs(**{"-o": args.output, "--csv": args.csv if args.video is not None else None,
                               "report.json": args.output.parent / "report.json"})


def run(args: argparse.Namespace) -> int:
    from ..atomic import atomic_path
    from ..head import load_head
    from .arkit_csv import read_arkit_csv, write_arkit_csv
    from .take import save_take

    check_args(args)
    head = load_head()
    try:
        if args.video is None:
            take = read_arkit_csv(args.csv, head.expression_to_arkit, head.arkit_names, fps=args.fps,
                                  expression_names=head.expression_names)
            with atomic_path(args.output) as tmp:
                save_take(take, tmp)
            print(f"read {take.n_frames} frames of {args.csv} at {take.fps:g} fps -> {args.output}")
            return 0
        return _track(args, head)
    except TrackError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


def _track(args, head) -> int:
    from ..atomic import Outputs
    from ..face import FaceLandmarker
    from .arkit_csv import write_arkit_csv
    from .identity import check_footage, retarget
    from .model import template_model
    from .pipeline import TrackInfo, track_video
    from .report import take_report
    from .take import save_take, take_from_frames

    # retargeting reads the footage with the template first, then with the performer's fitted shape
    model = template_model(head) if args.retarget else _model(args.subject)
    info = TrackInfo()
    lm = FaceLandmarker(threads=args.threads)
    results, error = [], None
    t0 = time.perf_counter()
    try:
        gen = track_video(args.video, model, start=args.start, end=args.end, landmarker=lm, info=info,
                          flow=args.flow, focal=args.focal)
        for r in gen:
            results.append(r)
            if len(results) % 25 == 0:
                print(f"\rtracked {len(results)} frames", end="", file=sys.stderr, flush=True)
    except TrackError as e:
        error = e
    # Ctrl-C (KeyboardInterrupt) reaches cli.main: exit 130, nothing written, the old take kept
    seconds = time.perf_counter() - t0
    print("", file=sys.stderr)
    if not results:
        raise error or TrackError(f"{args.video}: no frame could be tracked")
    identity = check_footage(results, model, info.K, str(args.video), retarget=args.retarget)
    if args.retarget:
        results, identity = retarget(args.video, results, head, info.K)
    take = take_from_frames(results, info.fps, info.K, info.image_size, str(args.video), head.expression_names)
    report = take_report(take, results, info, seconds)
    report["identity_gap"] = round(identity.gap, 3) if identity is not None else None
    report["retarget"] = bool(args.retarget)
    output, csv = args.output, args.csv
    if error is not None:  # a failed run keeps what it read beside the take, never over it (nor the CSV)
        report["error"] = str(error)
        output = args.output.with_name(args.output.stem + ".partial.npz")
        csv = args.csv.with_name(args.csv.stem + ".partial.csv") if args.csv else None
    report_path = output.parent / (output.stem + ".report.json" if error is not None else "report.json")
    with Outputs() as outs:  # take + report + CSV appear together or not at all
        save_take(take, outs.add(output))
        outs.add(report_path).write_text(json.dumps(report, indent=1) + "\n")
        if csv:
            write_arkit_csv(take, outs.add(csv), head.expression_to_arkit, head.arkit_names)
        outs.commit()
    print(f"{take.n_frames} frames -> {output}: {report['valid_frames']} valid, {len(report['lost_frames'])} "
          f"without the person, {len(report['flagged_frames'])} flagged; reprojection NME median "
          f"{report['reprojection_nme_pct_median']} %; intrinsics {info.intrinsics_source} "
          f"(focal {info.K[0, 0]:.1f} px); {report['frames_per_second']} frames/s")
    if info.gaze_note:
        print(f"note: {info.gaze_note}", file=sys.stderr)
    if error is not None:
        print(f"error: {error}; the {take.n_frames} frames read are in {output}, {args.output} is untouched",
              file=sys.stderr)
        return 1
    return 0
