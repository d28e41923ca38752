"""``python -m magic_mirror_addon rebuild-head``: rebuild models/head/ from the anny wheel.

Runs ``tools/rebuild_head.py`` in a subprocess (its renders run Blender in a further subprocess,
so the engine never imports bpy). Needs the project checkout (tools/ is not in the extension); a
command of the checkout's tools, so it lives here at the top, beside the dispatcher, and not in
the ``head`` stage package.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

from .paths import ROOT_DIR

TOOL = ROOT_DIR / "tools" / "rebuild_head.py"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rebuild-head", help="rebuild the head template (models/head/) from the anny==0.6.2 wheel")
    p.add_argument("--skip-embedding", action="store_true",
                   help="geometry, UVs, identity and expressions only; keep the committed landmark embedding")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not TOOL.is_file():
        print(f"{TOOL} is missing: rebuild-head runs from the project checkout, not the installed extension",
              file=sys.stderr)
        return 2
    cmd = [sys.executable, str(TOOL)] + (["--skip-embedding"] if args.skip_embedding else [])
    return subprocess.call(cmd, cwd=str(ROOT_DIR))
