"""``bake`` and ``export`` on the command line: headless Blender (the bpy module) in a subprocess
running ``operators/headless.py``, so the engine never imports bpy. These commands write Blender
data, so they live here at the top, beside the dispatcher, and not in a stage package (the engine's
bake is ``bake.pipeline.bake_take``, which the Blender layer's Bake operator calls).

    python -m magic_mirror_addon bake --subject subjects/anna --take take.npz -o anna.blend \\
        [--render anna.mp4] [--strength 1.2] [--gltf anna.glb] [--abc anna.abc]
    python -m magic_mirror_addon bake ... --package DIR   (a self-contained folder: DIR/<name>.blend + caches)
    python -m magic_mirror_addon export anna.blend [--gltf F.glb] [--abc F.abc] [--csv F.csv]

Arguments, inputs and outputs are checked here before Blender starts (checks.py); Blender's own
user folder for the run is a temporary folder removed afterwards, even on error or Ctrl-C, and
the outputs are staged under temporary names (``.NAME.mm-tmp-TOKEN``) that the headless step
renames into place together at the end (atomic.py), so a failed run leaves the old ones as they were.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

from . import checks
from .atomic import TMP_TAG, temp_dir
from .errors import MagicMirrorError
from .paths import ROOT_DIR

HEADLESS = ROOT_DIR / "operators" / "headless.py"


class BakeCommandError(MagicMirrorError):
    """The headless Blender step failed; the message says why."""


def run_headless(args: list[str], echo: bool = True, outputs: list[Path | None] = ()) -> dict:
    """Run operators/headless.py with ``args`` in this interpreter (which has bpy) -> its JSON.

    Blender's user folder is a temporary one removed afterwards; on failure or Ctrl-C the
    temporaries the run staged beside ``outputs`` (its token in their names) are removed too.
    Blender's own console output is shown only with MM_DEBUG=1; its reports (Info/Warning/Error)
    always are."""
    token = uuid.uuid4().hex[:10]
    debug = bool(os.environ.get("MM_DEBUG"))
    proc = None
    with temp_dir("mm-headless-blender-") as user:
        env = dict(os.environ, MM_HEADLESS_USER=str(user), MM_OUTPUT_TOKEN=token)
        try:
            proc = subprocess.run([sys.executable, str(HEADLESS), *args], stdout=subprocess.PIPE,
                                  stderr=None if debug else subprocess.PIPE, text=True, env=env)
        finally:
            if proc is None or proc.returncode != 0:
                _remove_staged(outputs, token)
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    if echo:
        for ln in lines[:-1]:
            if ln.startswith(("Info:", "Warning:")):
                print(ln, file=sys.stderr)
    try:
        result = json.loads(lines[-1]) if lines else {}
    except json.JSONDecodeError:
        result = {}
    if proc.returncode == 130:
        raise KeyboardInterrupt
    if proc.returncode != 0 or "error" in result:
        raise BakeCommandError(result.get("error") or f"headless Blender failed (exit code {proc.returncode}); "
                               "run again with MM_DEBUG=1 to see its messages")
    return result


def _remove_staged(outputs, token: str) -> None:
    """Remove what a killed run staged; an old file it had moved aside mid-commit goes back."""
    from .atomic import _remove

    for folder in {Path(p).absolute().parent for p in outputs if p is not None}:
        if not folder.is_dir():
            continue
        for leftover in sorted(folder.glob(f".*{TMP_TAG}*{token}*")):
            name = leftover.name
            old_tag = f"{TMP_TAG}old-{token}"
            if name.endswith(old_tag) and not (folder / name[1:-len(old_tag)]).exists():
                os.rename(leftover, folder / name[1:-len(old_tag)])  # the user's old file, back in place
            else:
                _remove(leftover)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bake", help="a tracked take -> a .blend with the animated caricature (headless Blender)")
    p.add_argument("--subject", type=Path, required=True, help="enrollment folder (enroll -o SUBJECT_DIR)")
    p.add_argument("--take", type=Path, required=True, help="TAKE.npz written by track")
    p.add_argument("-o", "--output", type=Path, required=True, help="the .blend to write")
    p.add_argument("--strength", type=float, default=None, help="exaggeration 0..2 (default 1)")
    p.add_argument("--render", type=Path, default=None, help="also render the animation to this MP4")
    p.add_argument("--gltf", type=Path, default=None, help="also export the caricature as glTF (.glb)")
    p.add_argument("--abc", type=Path, default=None, help="also export the caricature as Alembic (.abc)")
    p.add_argument("--package", type=Path, default=None, metavar="DIR",
                   help="also write a self-contained folder (the .blend, its caches, textures packed) to move, "
                        "share or send to a render farm")
    p.add_argument("--name", default=None, help="object names (default: the subject folder's name)")
    p.set_defaults(func=run)
    e = sub.add_parser("export", help="export the caricature of a baked .blend: glTF, Alembic, ARKit CSV")
    e.add_argument("blend", type=Path)
    e.add_argument("--gltf", type=Path, default=None)
    e.add_argument("--abc", type=Path, default=None)
    e.add_argument("--csv", type=Path, default=None)
    e.set_defaults(func=run_export)


def _check(path: Path, what: str) -> None:
    if not path.exists():
        raise BakeCommandError(f"{path} does not exist: give the {what}")


def check_bake_args(args: argparse.Namespace) -> None:
    """Everything bake needs, checked before Blender starts: the numbers, the subject and the take
    (read whole: a truncated or wrong file is refused here), and every output writable and distinct."""
    from .enroll import load_enrollment
    from .track.take import load_take

    checks.number("--strength", args.strength, 0, 2)
    _check(args.subject / "enrollment.npz", "enrollment folder (run enroll first)")
    _check(args.take, "take (run track first)")
    load_enrollment(args.subject)  # EnrollmentError / TrackError: one clear line
    take = load_take(args.take)
    if take.n_frames < 1:
        raise checks.ArgumentError(f"{args.take} holds no frames: track the video again")
    inputs = [args.take, args.subject / "enrollment.npz"]
    if args.output.suffix.lower() != ".blend":
        raise checks.ArgumentError(f"-o {args.output}: give a file name ending in .blend")
    checks.writable_output("-o", args.output, inputs=inputs)
    if args.gltf is not None and args.gltf.suffix.lower() != ".glb":
        raise checks.ArgumentError(f"--gltf {args.gltf}: give a file name ending in .glb")
    if args.abc is not None and args.abc.suffix.lower() != ".abc":
        raise checks.ArgumentError(f"--abc {args.abc}: give a file name ending in .abc")
    for flag in ("render", "gltf", "abc"):
        checks.writable_output(f"--{flag}", getattr(args, flag), inputs=inputs)
    checks.writable_output("--package", args.package, folder=True, inputs=inputs)
    if args.package is not None and args.package.is_dir() and any(args.package.iterdir()):
        raise checks.ArgumentError(f"--package {args.package} is a folder that is not empty: give a new or empty one")
    checks.distinct_outputs(**{"-o": args.output, "--render": args.render, "--gltf": args.gltf, "--abc": args.abc,
                               "--package": args.package})


def run(args: argparse.Namespace) -> int:
    check_bake_args(args)
    cmd = ["bake", str(args.subject.resolve()), str(args.take.resolve()), str(args.output.resolve())]
    for flag, value in (("--strength", args.strength), ("--render", args.render), ("--gltf", args.gltf),
                        ("--abc", args.abc), ("--package", args.package), ("--name", args.name)):
        if value is not None:
            cmd += [flag, str(value.resolve() if isinstance(value, Path) else value)]
    made = run_headless(cmd, outputs=[args.output, args.render, args.gltf, args.abc, args.package])
    print(json.dumps(made, indent=1))
    return 0


def run_export(args: argparse.Namespace) -> int:
    checks.blend_file("BLEND", args.blend)
    if not (args.gltf or args.abc or args.csv):
        raise checks.ArgumentError("nothing to export: give --gltf F.glb, --abc F.abc and/or --csv F.csv")
    if args.gltf is not None and args.gltf.suffix.lower() != ".glb":
        raise checks.ArgumentError(f"--gltf {args.gltf}: give a file name ending in .glb")
    if args.abc is not None and args.abc.suffix.lower() != ".abc":
        raise checks.ArgumentError(f"--abc {args.abc}: give a file name ending in .abc")
    for flag in ("gltf", "abc", "csv"):
        checks.writable_output(f"--{flag}", getattr(args, flag), inputs=[args.blend])
    checks.distinct_outputs(**{"BLEND": args.blend, "--gltf": args.gltf, "--abc": args.abc, "--csv": args.csv})
    cmd = ["export", str(args.blend.resolve())]
    for flag, value in (("--gltf", args.gltf), ("--abc", args.abc), ("--csv", args.csv)):
        if value is not None:
            cmd += [flag, str(value.resolve())]
    made = run_headless(cmd, outputs=[args.gltf, args.abc, args.csv])
    print(json.dumps(made, indent=1))
    return 0
