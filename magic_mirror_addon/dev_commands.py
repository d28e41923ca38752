"""``train-translator`` and ``synthesize-caricature-data``: development commands of ``magic_mirror_dev.train``.

The extension ships inference only. From a project checkout, this finds ``magic_mirror_dev`` beside
the engine and lets it add its commands with their full options; in the installed extension the
commands still exist, and say that they are development commands.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .paths import ROOT_DIR

COMMANDS = {"train-translator": "train the caricature translator (development checkout, torch)",
            "synthesize-caricature-data": "synthesize the translator's training data (development checkout)"}


def dev_train():
    """``magic_mirror_dev.train``, or None when this is the installed extension (no checkout)."""
    try:
        return importlib.import_module("magic_mirror_dev.train")
    except ImportError:
        if (ROOT_DIR / "magic_mirror_dev" / "train" / "__init__.py").is_file() and str(ROOT_DIR) not in sys.path:
            sys.path.insert(0, str(ROOT_DIR))
            return importlib.import_module("magic_mirror_dev.train")
        return None


def _missing(args: argparse.Namespace) -> int:
    print(f"error: `{args.command}` is a development command: it needs the project checkout "
          "(magic_mirror_dev/train/ is not part of the installed extension); clone the repository and run "
          f"`./mm cli {args.command} ...` there", file=sys.stderr)
    return 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    dev = dev_train()
    if dev is not None:
        dev.add_parser(sub)
        return
    for name, text in COMMANDS.items():
        # every option is taken as is (no "-" prefix), so any command line reaches the message
        p = sub.add_parser(name, help=text, add_help=False, prefix_chars="\0")
        p.add_argument("options", nargs="*")
        p.set_defaults(func=_missing)
