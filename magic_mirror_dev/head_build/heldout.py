"""Renders held back from the embedding fit (other views, expressions, sampled identities), shared by
``bench head`` and the tests; the fit set itself is in ``tools/rebuild_head.py``."""

from __future__ import annotations

import numpy as np

from magic_mirror_addon.head.embedding import nme
from magic_mirror_addon.head.landmark_groups import REPORT_GROUPS, inner_mask
from .renders import RenderSpec, detect, render_specs

# yaw/pitch pairs none of which is a fit view (fit: yaw in {-20..20 step 10} x pitch {-10, 0, 10})
HELDOUT_VIEWS = ((5, 5), (-5, -5), (15, 5), (-15, -5), (25, 0), (-25, 0), (0, 15), (0, -15), (15, -15), (-15, 15))
HELDOUT_EXPRESSIONS = (
    (("jawOpen", 0.3),), (("jawOpen", 0.7),),
    (("mouthSmileLeft", 1.0),), (("mouthSmileRight", 0.5), ("mouthSmileLeft", 0.5)),
    (("mouthFrownLeft", 1.0), ("mouthFrownRight", 1.0)), (("browDownLeft", 1.0), ("browDownRight", 1.0)),
    (("eyeBlinkLeft", 1.0),), (("eyeSquintLeft", 1.0), ("eyeSquintRight", 1.0)),
    (("cheekPuff", 1.0),), (("mouthLeft", 1.0),), (("jawLeft", 1.0),),
    (("noseSneerLeft", 1.0), ("noseSneerRight", 1.0)),
    (("mouthUpperUpLeft", 1.0), ("mouthUpperUpRight", 1.0)),
    (("mouthLowerDownLeft", 1.0), ("mouthLowerDownRight", 1.0)),
    (("mouthPressLeft", 1.0), ("mouthPressRight", 1.0)), (("mouthShrugUpper", 1.0), ("mouthShrugLower", 1.0)),
    (("browOuterUpLeft", 1.0), ("browOuterUpRight", 1.0)), (("mouthDimpleLeft", 1.0), ("mouthDimpleRight", 1.0)),
    (("eyesLookUp", 1.0),), (("eyesLookDown", 1.0),),
)
HELDOUT_EXPRESSION_YAW = 10  # not a fit yaw for expressions (fit: -15, 0, 15)
HELDOUT_IDENTITY_SEEDS = tuple(range(1, 9))
HELDOUT_IDENTITY_YAWS = (0, 15)


def heldout_specs() -> dict[str, list[RenderSpec]]:
    return {
        "views": [RenderSpec(y, p) for y, p in HELDOUT_VIEWS],
        "expressions": [RenderSpec(HELDOUT_EXPRESSION_YAW, 0, e) for e in HELDOUT_EXPRESSIONS],
        "identities": [RenderSpec(y, 0, identity_seed=s) for s in HELDOUT_IDENTITY_SEEDS for y in HELDOUT_IDENTITY_YAWS],
    }


def evaluate(head, specs: list[RenderSpec], log=print) -> list[dict]:
    """Per render: spec, per-landmark NME (fraction) vs the detector of the view-corrected landmarks
    (``nme``: what fitting uses, ``head.landmarks_for_view``) and of the fixed embedding (``nme_fixed``)."""
    out = []
    for r in detect(render_specs(head, specs, log=log)):
        if r.landmarks is None:
            out.append({"spec": r.spec, "nme": None, "nme_fixed": None})
            continue
        fixed = r.camera.project(head.landmarks(r.vertices))
        view = r.camera.project(head.landmarks_for_view(r.vertices, r.camera.R, r.camera.t))
        out.append({"spec": r.spec, "nme": nme(view, r.landmarks), "nme_fixed": nme(fixed, r.landmarks)})
    return out


def summarize(results: list[dict], key: str = "nme") -> dict[str, float]:
    """Mean NME in % over renders: all landmarks, without the oval, and per landmark group
    (``key``: "nme" view-corrected, "nme_fixed" the fixed embedding)."""
    errs = np.stack([r[key] for r in results if r[key] is not None])
    s = {"all": 100 * errs.mean(), "inner": 100 * errs[:, inner_mask()].mean()}
    for g, idx in REPORT_GROUPS.items():
        s[g] = 100 * errs[:, list(idx)].mean()
    s["n"] = len(errs)
    s["missed"] = sum(r[key] is None for r in results)
    return s
