"""Install a trained translator into models/translator/ and write its model card (README.md).

    .venv/bin/python tools/translator_card.py RUN_DIR [--npz translator_latest.npz] [--data DATA_DIR] [--note TEXT]

Copies RUN_DIR/translator.npz (or the named file) to models/translator/translator.npz and writes the card
from RUN_DIR/report.json, the file's metadata and the data set's manifest.json.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DEST = ROOT / "models" / "translator"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("run", type=Path)
    ap.add_argument("--npz", default="translator.npz")
    ap.add_argument("--data", type=Path, default=ROOT / "models" / "cache" / "translator_data")
    ap.add_argument("--note", default="")
    ap.add_argument("--command", default="OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE "
                    "LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4 "
                    ".venv/bin/python -m magic_mirror_addon train-translator --data DATA_DIR --minutes 60 --out out/translator")
    a = ap.parse_args()
    src = a.run / a.npz
    DEST.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, DEST / "translator.npz")
    data = (DEST / "translator.npz").read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    with np.load(DEST / "translator.npz", allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
    rep_path = a.run / "report.json"
    rep = json.loads(rep_path.read_text()) if rep_path.is_file() and a.npz == "translator.npz" else {}
    man_path = a.data / "manifest.json"
    man = json.loads(man_path.read_text()) if man_path.is_file() else {}
    if (a.run / "loss_curves.png").is_file() and rep:
        shutil.copyfile(a.run / "loss_curves.png", ROOT / "docs" / "translator_loss_curves.png")
    lines = [
        "# Caricature translator: `translator.npz`",
        "",
        "The VAE-CycleGAN of the paper's \"3D Style Translation\" (design: `docs/translator.md`), trained on this",
        "project's synthesized shapes on a 2-core CPU. Inference: `magic_mirror_addon/translate/network.py`",
        "(numpy; `load_translator()`). Plain arrays (npz, no pickle): the mesh hierarchy, the VAE_X encoder and",
        "decoder, G and the VAE_Y decoder (`magic_mirror_dev/train/export.py` lists the keys).",
        "",
        f"- `translator.npz`: {len(data) / 1e6:.2f} MB, sha256 `{sha}`",
        f"- which model: {meta.get('note', '')}{' - ' + a.note if a.note else ''}",
        f"- training minutes per phase: {json.dumps(meta.get('minutes', {}))}; steps (batch 16): {json.dumps(meta.get('steps', {}))}",
        "",
        "## Data",
        "Synthesized by `python -m magic_mirror_addon synthesize-caricature-data -o DATA_DIR --seed 0` (regular",
        "domain X: identities from the head's identity space with free-form detail x sparse expression mixes;",
        "caricatures Y1: exaggerations of varied styles; Y2: caricature identities x 47 expressions by",
        "deformation transfer). Derived from the CC0 head model only; licence CC0 like it.",
    ]
    for name, f in sorted(man.get("files", {}).items()):
        lines.append(f"- {name}: {f}")
    lines += ["", "## Losses", "L_rec (L1) + 1e-5 L_KL + 5 L_exp + 1 L_id for both VAEs; 3 L_adv + 10 L_cyc + 5 L_ang + 1 L_pair",
              "+ 2 L_dexp for the CycleGAN, its discriminators blind to the 46 expressions (millimetre units;",
              "table in docs/translator.md)."]
    if rep:
        lines += ["", "## Metrics (report.json of the run; held-out shapes)", "", "| metric | value |", "|---|---|"]
        for k, v in rep.items():
            if k in ("final_losses",):
                continue
            lines.append(f"| {k} | {json.dumps(v)} |")
        lines += ["", "Final losses (mean of the last 20 records per phase):", "", "```", json.dumps(rep.get("final_losses", {}), indent=1), "```",
                  "", "![loss curves](../../docs/translator_loss_curves.png)"]
    lines += ["", "## Rebuild", "```", *a.command.split(" && "), "python tools/translator_card.py out/translator", "```",
              "On another machine the figures differ (the schedule is a time budget, not a step count)."]
    (DEST / "README.md").write_text("\n".join(lines) + "\n")
    print(f"installed {DEST / 'translator.npz'} sha256 {sha}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
