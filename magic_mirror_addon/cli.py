"""Command line: ``python -m magic_mirror_addon COMMAND ...``.

Each stage owns its sub-command in its own module, which exposes ``add_parser(subparsers)``; the
parser it adds sets ``func`` (called with the parsed args, returns an exit code). The commands
that run the Blender layer or the checkout's tools and development package (``headless``: bake,
export; ``rebuild_head``; ``bench``; ``demo``) are modules beside this one, not in a stage
package: a stage never reaches the layers above it. The engine's
errors (``MagicMirrorError``: bad input, a missing or corrupt model file, an unwritable folder) are
caught here, once, and printed as ``error: <what to do>`` with exit code 1; Ctrl-C exits with 130.
An ``OSError`` that escapes a stage (a folder made read-only mid-run, a full disk) is reported the
same way, naming the file: the user never sees a traceback. Each command checks its arguments and
outputs first (``checks.py``) and writes all-or-nothing (``atomic.py``).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import Cancelled, MagicMirrorError

# command modules, in the order `--help` lists them
COMMAND_MODULES = [
    "magic_mirror_addon.face.cli",  # landmarks
    "magic_mirror_addon.enroll.cli",  # enroll PHOTO... -o SUBJECT_DIR
    "magic_mirror_addon.rebuild_head",  # rebuild-head (tools/rebuild_head.py)
    "magic_mirror_addon.track.cli",  # track VIDEO --subject SUBJECT_DIR -o TAKE.npz
    "magic_mirror_addon.caricature_texture.cli",  # texture --subject SUBJECT_DIR --style NAME -o TEXTURE.png
    "magic_mirror_addon.dev_commands",  # synthesize-caricature-data, train-translator (magic_mirror_dev.train)
    "magic_mirror_addon.bake.caricature_cli",  # caricature --subject SUBJECT_DIR [--take TAKE.npz] -o CARI.npz
    "magic_mirror_addon.headless",  # bake --subject --take -o SCENE.blend; export SCENE.blend (headless Blender)
    "magic_mirror_addon.bench",  # bench STAGE
    "magic_mirror_addon.demo",  # demo
]


class Parser(argparse.ArgumentParser):
    """argparse with the one rule: a bad argument is one ``error:`` line and exit code 1 (argparse's own is 2)."""

    def error(self, message: str):
        self.exit(1, f"error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="python -m magic_mirror_addon",
        description="Magic Mirror: photos and footage of a person to an animated 3D caricature.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (KeyboardInterrupt, Cancelled):
        print("\ncancelled", file=sys.stderr)
        return 130
    except MagicMirrorError as err:
        if sys.stderr.isatty():
            print(file=sys.stderr)  # end a progress line
        print(f"error: {err}", file=sys.stderr)
        return 1
    except OSError as err:  # e.g. the disk filled up or a folder became read-only during the run
        if sys.stderr.isatty():
            print(file=sys.stderr)
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}: check that the path exists, that you may write there "
              "and that the disk has room, then run again (nothing was replaced)", file=sys.stderr)
        return 1
