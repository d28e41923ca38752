"""Benchmarks: ``python -m magic_mirror_addon bench STAGE [--json FILE] [--frames N] [--only A,B] [stage options]``.

A stage registers by existing: any module ``magic_mirror_dev/bench/<stage>.py`` (name not starting
with ``_``) is a stage. It defines ``run(args) -> list[Row]``, where a Row is (json_key, value, unit,
reference_text), and optionally ``add_arguments(parser)`` for its own options. Figures are medians;
every figure is printed next to a reference measured in the same run or a target.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
from dataclasses import dataclass
from pathlib import Path


def stages() -> list[str]:
    """Stage names: the modules of this package (a new ``<stage>.py`` here is a new stage)."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


@dataclass
class Row:
    key: str
    value: float | int | str | None
    unit: str = ""
    reference: str = ""  # e.g. "target <= 6 ms" or "mediapipe 4.1 ms (same frames)"


def print_table(title: str, rows: list[Row], file=sys.stdout) -> None:
    print(f"\n{title}", file=file)
    width = max([len(r.key) for r in rows] + [10])
    for r in rows:
        value = f"{r.value:.3f}" if isinstance(r.value, float) else str(r.value)
        print(f"  {r.key:<{width}}  {value:>10} {r.unit:<8} {r.reference}", file=file)


def run_stage(stage: str, argv: list[str]) -> int:
    """Run one stage with its own options (``argv``: what followed STAGE on the command line)."""
    if stage not in stages():
        print(f"unknown bench stage {stage!r}; stages: {', '.join(stages())}", file=sys.stderr)
        return 2
    module = importlib.import_module(f"{__name__}.{stage}")
    parser = argparse.ArgumentParser(prog=f"python -m magic_mirror_addon bench {stage}",
                                     description=(module.__doc__ or "").strip().splitlines()[0] if module.__doc__ else None)
    parser.add_argument("--json", type=Path, help="write the figures as one flat JSON object")
    parser.add_argument("--frames", type=int, default=None, help="frames or runs to time (stage default if omitted)")
    parser.add_argument("--only", help="comma-separated sections of the stage (stages that have sections)")
    if hasattr(module, "add_arguments"):
        module.add_arguments(parser)
    args = parser.parse_args(argv)
    args.stage = stage
    rows: list[Row] = module.run(args)
    print_table(f"bench {stage}", rows)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({r.key: r.value for r in rows}, indent=2) + "\n")
        print(f"\nwrote {args.json}")
    return 0
