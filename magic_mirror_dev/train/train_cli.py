"""``train-translator``: train the VAE-CycleGAN translator (train_translator.py, torch)."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _train(args) -> int:
    try:
        from .train_translator import main
    except ImportError as exc:
        print(f"error: training needs torch ({exc}): use the development environment (.venv)", file=sys.stderr)
        return 2
    try:
        path = main(Path(args.data) if args.data else None, Path(args.out), args.minutes, args.resume, args.quick,
                    Path(args.caricatures) if args.caricatures else None, Path(args.init) if args.init else None,
                    args.seed, Path(args.retrain_gan) if args.retrain_gan else None)
    except RuntimeError as exc:  # torch's (a TranslatorError reaches cli.main's handler)
        print(f"error: training stopped: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"translator": str(path)}))
    return 0


def add_parser(sub) -> None:
    t = sub.add_parser("train-translator", help="train the VAE-CycleGAN translator (needs torch)")
    t.add_argument("--data", help="data folder with x.npz, y1.npz, y2.npz (translate/data_format.py)")
    t.add_argument("--minutes", type=float, default=60.0, help="time budget of the whole run")
    t.add_argument("--out", default="out/translator", help="run folder: checkpoint, translator.npz, report")
    t.add_argument("--resume", action="store_true", help="continue from the run folder's checkpoint")
    t.add_argument("--quick", action="store_true", help="a small synthetic data set (smoke runs)")
    t.add_argument("--caricatures", help="a folder of your own caricature OBJs (template topology) as domain Y")
    t.add_argument("--init", help="start from a run's checkpoint.pt (its VAE_X is kept)")
    t.add_argument("--retrain-gan", metavar="CHECKPOINT", help="keep a run's VAEs (its checkpoint.pt) and train "
                                                                "only the CycleGAN again, for --minutes")
    t.add_argument("--seed", type=int, default=0)
    t.set_defaults(func=_train)
