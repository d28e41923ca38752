"""``bench STAGE ...``: the benchmarks, which live in the development package ``magic_mirror_dev``.

The extension ships without them; from a project checkout this command finds ``magic_mirror_dev``
beside the engine and hands the stage and its options to ``magic_mirror_dev.bench.run_stage``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .paths import ROOT_DIR


def _dev_bench():
    """``magic_mirror_dev.bench``, or None when this is the installed extension (no checkout)."""
    try:
        return importlib.import_module("magic_mirror_dev.bench")
    except ImportError:
        if (ROOT_DIR / "magic_mirror_dev" / "__init__.py").is_file() and str(ROOT_DIR) not in sys.path:
            sys.path.insert(0, str(ROOT_DIR))
            return importlib.import_module("magic_mirror_dev.bench")
        return None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure a stage and print its figures (project checkout only)",
                       description="STAGE is a module of magic_mirror_dev/bench/; "
                                   "`bench STAGE --help` lists its options")
    p.add_argument("stage", help="landmarks, head, enroll, enroll_assets, ... (magic_mirror_dev/bench/*.py)")
    p.add_argument("options", nargs=argparse.REMAINDER, help="--json FILE, --frames N and the stage's own options")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    bench = _dev_bench()
    if bench is None:
        print("bench needs the project checkout (magic_mirror_dev/ is not part of the installed extension): "
              "clone the repository and run `./mm bench STAGE` there", file=sys.stderr)
        return 2
    return bench.run_stage(args.stage, list(args.options))
