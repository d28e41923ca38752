"""``train-translator``: build the caricature translator. ``--method paired`` (default): the paired latent
translator that models/translator/ bundles (paired.py, numpy + scipy, about 10 CPU minutes);
``--method vae-cyclegan``: the paper's VAE-CycleGAN (train_translator.py, torch)."""

from __future__ import annotations

import json
import sys
from pathlib import Path


VAE_ONLY = ("data", "caricatures", "init", "retrain_gan")


def _train(args) -> int:
    if args.method == "paired":
        used = [f"--{k.replace('_', '-')}" for k in VAE_ONLY if getattr(args, k)] + (["--resume"] if args.resume else [])
        if used:
            print(f"error: {', '.join(used)} belong to the VAE-CycleGAN: add --method vae-cyclegan", file=sys.stderr)
            return 1
        from .paired import build

        n = 40 if args.quick else args.identities
        path = build(Path(args.out), n, args.seed, log=lambda m: print(m, flush=True))
        print(json.dumps({"translator": str(path)}))
        return 0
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
    t = sub.add_parser("train-translator", help="build the caricature translator (paired; or the VAE-CycleGAN, torch)")
    t.add_argument("--method", choices=("paired", "vae-cyclegan"), default="paired",
                   help="paired: the bundled paired latent translator (pairs synthesized here); vae-cyclegan: the "
                        "paper's networks (torch)")
    t.add_argument("--identities", type=int, default=500, help="paired: training identities (pairs)")
    t.add_argument("--data", help="data folder with x.npz, y1.npz, y2.npz (translate/data_format.py)")
    t.add_argument("--minutes", type=float, default=60.0, help="vae-cyclegan: time budget of the whole run")
    t.add_argument("--out", default="out/translator", help="run folder: checkpoint, translator.npz, report")
    t.add_argument("--resume", action="store_true", help="continue from the run folder's checkpoint")
    t.add_argument("--quick", action="store_true", help="a small synthetic data set (smoke runs; paired: 40 identities)")
    t.add_argument("--caricatures", help="a folder of your own caricature OBJs (template topology) as domain Y")
    t.add_argument("--init", help="start from a run's checkpoint.pt (its VAE_X is kept)")
    t.add_argument("--retrain-gan", metavar="CHECKPOINT", help="keep a run's VAEs (its checkpoint.pt) and train "
                                                                "only the CycleGAN again, for --minutes")
    t.add_argument("--seed", type=int, default=0)
    t.set_defaults(func=_train)
