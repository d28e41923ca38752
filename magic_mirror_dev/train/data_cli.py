"""``synthesize-caricature-data -o DIR --seed S``: the translator's training data (data.py)."""

from __future__ import annotations

import argparse
import sys

from magic_mirror_addon.translate.data_format import DEFAULT_DATA_DIR
from .data import DataSpec, DataSynthesisError, synthesize


def add_parser(sub) -> None:
    p = sub.add_parser("synthesize-caricature-data",
                       help="synthesize the translator's training data (regular X, caricature Y1 and Y2)")
    p.add_argument("-o", "--output", default=str(DEFAULT_DATA_DIR),
                   help="output folder (X.npz, Y1.npz, Y2.npz, held-out sets; default: the folder train-translator "
                        "--method vae-cyclegan and bench translate read)")
    p.add_argument("--seed", type=int, default=0)
    d = DataSpec()
    p.add_argument("--x-identities", type=int, default=d.x_identities)
    p.add_argument("--x-expressions", type=int, default=d.x_expressions)
    p.add_argument("--y1", type=int, default=d.y1_shapes, help="caricature shapes in Y1")
    p.add_argument("--y2", type=int, default=d.y2_identities, help="caricature identities in Y2 (x 47 expressions)")
    p.add_argument("--heldout-x", type=int, default=d.heldout_x_identities)
    p.add_argument("--heldout-y1", type=int, default=d.heldout_y1_shapes)
    p.add_argument("--heldout-y2", type=int, default=d.heldout_y2_identities)
    p.add_argument("--only", help="comma-separated sets to write (X,Y1,Y2,X_heldout,Y1_heldout,Y2_heldout); "
                   "the manifest keeps the others (same options required)")
    p.add_argument("--workers", type=int, default=1, help="processes (the data does not depend on it)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    spec = DataSpec(args.seed, args.x_identities, args.x_expressions, args.y1, args.y2, args.heldout_x,
                    args.heldout_y1, args.heldout_y2)
    try:
        only = set(args.only.split(",")) if args.only else None
        m = synthesize(args.output, spec, workers=args.workers, log=lambda s: print(s, flush=True), only=only)
    except DataSynthesisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print({k: v["shapes"] for k, v in m["files"].items()})
    return 0
