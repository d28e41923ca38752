"""``bake`` and ``export`` on the command line: headless Blender (the bpy module) in a subprocess
running ``operators/headless.py``, so the engine never imports bpy. These commands write Blender
data, so they live here at the top, beside the dispatcher, and not in a stage package (the engine's
bake is ``bake.pipeline.bake_take``, which the Blender layer's Bake operator calls).

    python -m magic_mirror_addon bake --subject subjects/anna --take take.npz -o anna.blend \\
        [--render anna.mp4] [--strength 1.2] [--gltf anna.glb] [--abc anna.abc]
    python -m magic_mirror_addon export anna.blend [--gltf F.glb] [--abc F.abc] [--csv F.csv]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from .errors import MagicMirrorError
from .paths import ROOT_DIR

HEADLESS = ROOT_DIR / "operators" / "headless.py"


class BakeCommandError(MagicMirrorError):
    """The headless Blender step failed; the message says why."""


def run_headless(args: list[str], echo: bool = True) -> dict:
    """Run operators/headless.py with ``args`` in this interpreter (which has bpy) -> its JSON."""
    proc = subprocess.run([sys.executable, str(HEADLESS), *args], stdout=subprocess.PIPE, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    if echo:
        for ln in lines[:-1]:
            if ln.startswith(("Info:", "Warning:", "Error:")):
                print(ln, file=sys.stderr)
    try:
        result = json.loads(lines[-1]) if lines else {}
    except json.JSONDecodeError:
        result = {}
    if proc.returncode != 0 or "error" in result:
        raise BakeCommandError(result.get("error") or f"headless Blender failed (exit code {proc.returncode}); "
                               "see the messages above")
    return result


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bake", help="a tracked take -> a .blend with the animated caricature (headless Blender)")
    p.add_argument("--subject", type=Path, required=True, help="enrollment folder (enroll -o SUBJECT_DIR)")
    p.add_argument("--take", type=Path, required=True, help="TAKE.npz written by track")
    p.add_argument("-o", "--output", type=Path, required=True, help="the .blend to write")
    p.add_argument("--strength", type=float, default=None, help="exaggeration 0..2 (default 1)")
    p.add_argument("--render", type=Path, default=None, help="also render the animation to this MP4")
    p.add_argument("--gltf", type=Path, default=None, help="also export the caricature as glTF (.glb)")
    p.add_argument("--abc", type=Path, default=None, help="also export the caricature as Alembic (.abc)")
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


def run(args: argparse.Namespace) -> int:
    _check(args.subject / "enrollment.npz", "enrollment folder (run enroll first)")
    _check(args.take, "take (run track first)")
    cmd = ["bake", str(args.subject.resolve()), str(args.take.resolve()), str(args.output.resolve())]
    for flag, value in (("--strength", args.strength), ("--render", args.render), ("--gltf", args.gltf),
                        ("--abc", args.abc), ("--name", args.name)):
        if value is not None:
            cmd += [flag, str(value.resolve() if isinstance(value, Path) else value)]
    made = run_headless(cmd)
    print(json.dumps(made, indent=1))
    return 0


def run_export(args: argparse.Namespace) -> int:
    _check(args.blend, ".blend written by bake")
    cmd = ["export", str(args.blend.resolve())]
    for flag, value in (("--gltf", args.gltf), ("--abc", args.abc), ("--csv", args.csv)):
        if value is not None:
            cmd += [flag, str(value.resolve())]
    made = run_headless(cmd)
    print(json.dumps(made, indent=1))
    return 0
