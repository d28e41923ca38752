"""``bench head``: how well the embedded landmarks agree with the detector.

Renders of the template (Cycles, cached in models/cache/head_renders/; the first run renders ~46
views, a few minutes on 2 cores) that the embedding fit never saw: other views, other expressions
(at a yaw the expression fit did not use) and sampled identities. For each, the NME of the projected
embedded landmarks against the face front-end's landmarks (refined), normalised by the detected
33-263 distance. ``embedding_nme_pct`` is the figure fitting uses: the embedding with its landmark
correction (view-dependent offsets and the shrink toward the mean face: head.landmarks_for_view,
magic_mirror_addon/head/view_correction.py, fitted on the rebuild's fit renders only);
``embedding_nme_fixed_*`` is the fixed embedding alone. Reference: a fixed embedding fitted on
frontal views alone (2.13 / 2.58 / 3.02 % on held-out views / expressions / identities) and the target (<= 1.5 %).
"""

from __future__ import annotations

import argparse

import numpy as np

from magic_mirror_addon.head import load_head
from ..head_build.heldout import evaluate, heldout_specs, summarize
from . import Row

TARGET = 1.5
PROTOTYPE = {"views": 2.13, "expressions": 2.58, "identities": 3.02}


def run(args: argparse.Namespace) -> list[Row]:
    head = load_head()
    sets = heldout_specs()
    results = {name: evaluate(head, specs) for name, specs in sets.items()}
    every = [r for res in results.values() for r in res]
    total = summarize(every)
    fixed = summarize(every, "nme_fixed")
    rows = [Row("embedding_nme_pct", round(total["all"], 3), "%",
                f"target <= {TARGET}; {total['n']} held-out renders; with the landmark correction"),
            Row("embedding_nme_fixed_pct", round(fixed["all"], 3), "%", "the fixed embedding alone (head.landmarks)"),
            Row("embedding_nme_inner_pct", round(total["inner"], 3), "%", "without the 36 face-oval points"),
            Row("embedding_nme_fixed_inner_pct", round(fixed["inner"], 3), "%", "fixed embedding, without the oval")]
    near = [r for r in every if abs(r["spec"].yaw) <= 15 and abs(r["spec"].pitch) <= 5]
    s = summarize(near)
    rows.append(Row("embedding_nme_near_frontal_pct", round(s["all"], 3), "%",
                    f"|yaw| <= 15, |pitch| <= 5, n={s['n']} (~1.5 % is the detector's own floor there)"))
    for name, res in results.items():
        s, sf = summarize(res), summarize(res, "nme_fixed")
        rows.append(Row(f"embedding_nme_{name}_pct", round(s["all"], 3), "%",
                        f"n={s['n']}, missed {s['missed']}; fixed {sf['all']:.3f} %; frontal-only {PROTOTYPE[name]} %"))
        rows.append(Row(f"embedding_nme_fixed_{name}_pct", round(sf["all"], 3), "%", "fixed embedding"))
    for g in ("lips_outer", "lips_inner", "eyes", "brows", "nose", "oval"):
        rows.append(Row(f"embedding_nme_group_{g}_pct", round(total[g], 3), "%",
                        f"all held-out renders; fixed {fixed[g]:.3f} %"))
    for r in results["expressions"]:
        if r["nme"] is not None:
            label = r["spec"].label.split(" ", 2)[-1].replace("+", "_").replace("@", "")
            rows.append(Row(f"embedding_nme_expr_{label}_pct", round(100 * float(np.mean(r["nme"])), 3), "%",
                            f"yaw {r['spec'].yaw:+.0f}; fixed {100 * float(np.mean(r['nme_fixed'])):.3f} %"))
    for r in results["views"]:
        if r["nme"] is not None:
            rows.append(Row(f"embedding_nme_view_yaw{r['spec'].yaw:+.0f}_pitch{r['spec'].pitch:+.0f}_pct",
                            round(100 * float(np.mean(r["nme"])), 3), "%",
                            f"neutral; fixed {100 * float(np.mean(r['nme_fixed'])):.3f} %"))
    return rows
