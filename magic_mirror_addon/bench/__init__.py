"""``bench STAGE [--json FILE]``: prints a table of figures and writes them as one flat JSON object.

Each stage is a module ``magic_mirror_addon.bench.<stage>`` with ``run(args) -> list[Row]`` where a
Row is (json_key, value, unit, reference_text). Figures are medians; every figure is printed next to
a reference measured in the same run or a target.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

STAGES = ["landmarks", "enroll", "head", "enroll_assets", "track"]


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


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure a stage and print its figures (BRIEF section 5)")
    p.add_argument("stage", choices=STAGES)
    p.add_argument("--json", type=Path, help="write the figures as one flat JSON object")
    p.add_argument("--frames", type=int, default=None, help="frames to time (stage default if omitted)")
    p.add_argument("--only", help="comma-separated sections of the stage (stages that have sections)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(f"magic_mirror_addon.bench.{args.stage}")
    rows: list[Row] = module.run(args)
    print_table(f"bench {args.stage}", rows)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({r.key: r.value for r in rows}, indent=2) + "\n")
        print(f"\nwrote {args.json}")
    return 0
