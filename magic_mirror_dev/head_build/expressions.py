"""The 52 ARKit-named Face Units and the 46 expressions of the rig (Basis + 46 shape keys).

The 46 keep ARKit's names (animators know them; they read well as Blender shape-key names) and its
left/right split (Left = the subject's left, +X). They differ from the 52 in four documented ways:

* ``tongueOut`` is dropped: the tongue is not part of the head surface and landmarks cannot see it.
* The eight per-eye gaze units become four both-eye keys: ``eyesLookUp`` / ``eyesLookDown`` (the
  lids follow the gaze by 2.6-3.7 mm) keep their lid motion; ``eyeLookIn*`` / ``eyeLookOut*`` move the
  lids by at most 1 mm and the 468 landmarks have no iris, so horizontal gaze cannot be tracked and is
  not a key (exported as 0).
* ``browInnerUp`` (one unit for both brows) is split into ``browInnerUpLeft`` / ``browInnerUpRight``
  with a smooth left/right weight across the midline, so that a one-sided inner-brow raise (FACS AU1
  on one side) is expressible; the two halves sum exactly to the unit.
* ``mouthClose`` is ``jawOpen + mouthClose``: ARKit's mouthClose is a corrective that only means
  something with the jaw open (alone it pushes the lips through each other); the key shows lips held
  together over an open jaw. The span is unchanged and it exports to both units.

Everything else is one ARKit unit each.
"""

from __future__ import annotations

import numpy as np

ARKIT_NAMES = (
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft",
    "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight",
    "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
    "jawForward", "jawLeft", "jawOpen", "jawRight",
    "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthFunnel", "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft",
    "mouthPressRight", "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper",
    "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft",
    "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight", "noseSneerLeft", "noseSneerRight",
    "tongueOut",
)

SPLIT_WIDTH_M = 0.008  # half-width of the smooth left/right blend across the midline (tanh scale)

# name -> {ARKit unit: weight}; "split" entries take one side of the unit (see module docstring).
EXPRESSIONS: dict[str, dict[str, float]] = {
    # eyes (8)
    "eyeBlinkLeft": {"eyeBlinkLeft": 1.0},
    "eyeBlinkRight": {"eyeBlinkRight": 1.0},
    "eyeSquintLeft": {"eyeSquintLeft": 1.0},
    "eyeSquintRight": {"eyeSquintRight": 1.0},
    "eyeWideLeft": {"eyeWideLeft": 1.0},
    "eyeWideRight": {"eyeWideRight": 1.0},
    "eyesLookUp": {"eyeLookUpLeft": 1.0, "eyeLookUpRight": 1.0},
    "eyesLookDown": {"eyeLookDownLeft": 1.0, "eyeLookDownRight": 1.0},
    # brows (6)
    "browDownLeft": {"browDownLeft": 1.0},
    "browDownRight": {"browDownRight": 1.0},
    "browInnerUpLeft": {"browInnerUp": 0.5},  # split: the left half of the unit
    "browInnerUpRight": {"browInnerUp": 0.5},  # split: the right half of the unit
    "browOuterUpLeft": {"browOuterUpLeft": 1.0},
    "browOuterUpRight": {"browOuterUpRight": 1.0},
    # cheeks and nose (5)
    "cheekPuff": {"cheekPuff": 1.0},
    "cheekSquintLeft": {"cheekSquintLeft": 1.0},
    "cheekSquintRight": {"cheekSquintRight": 1.0},
    "noseSneerLeft": {"noseSneerLeft": 1.0},
    "noseSneerRight": {"noseSneerRight": 1.0},
    # jaw (4)
    "jawOpen": {"jawOpen": 1.0},
    "jawForward": {"jawForward": 1.0},
    "jawLeft": {"jawLeft": 1.0},
    "jawRight": {"jawRight": 1.0},
    # mouth (23)
    "mouthClose": {"jawOpen": 1.0, "mouthClose": 1.0},  # lips held together over an open jaw
    "mouthFunnel": {"mouthFunnel": 1.0},
    "mouthPucker": {"mouthPucker": 1.0},
    "mouthLeft": {"mouthLeft": 1.0},
    "mouthRight": {"mouthRight": 1.0},
    "mouthSmileLeft": {"mouthSmileLeft": 1.0},
    "mouthSmileRight": {"mouthSmileRight": 1.0},
    "mouthFrownLeft": {"mouthFrownLeft": 1.0},
    "mouthFrownRight": {"mouthFrownRight": 1.0},
    "mouthDimpleLeft": {"mouthDimpleLeft": 1.0},
    "mouthDimpleRight": {"mouthDimpleRight": 1.0},
    "mouthStretchLeft": {"mouthStretchLeft": 1.0},
    "mouthStretchRight": {"mouthStretchRight": 1.0},
    "mouthRollLower": {"mouthRollLower": 1.0},
    "mouthRollUpper": {"mouthRollUpper": 1.0},
    "mouthShrugLower": {"mouthShrugLower": 1.0},
    "mouthShrugUpper": {"mouthShrugUpper": 1.0},
    "mouthPressLeft": {"mouthPressLeft": 1.0},
    "mouthPressRight": {"mouthPressRight": 1.0},
    "mouthLowerDownLeft": {"mouthLowerDownLeft": 1.0},
    "mouthLowerDownRight": {"mouthLowerDownRight": 1.0},
    "mouthUpperUpLeft": {"mouthUpperUpLeft": 1.0},
    "mouthUpperUpRight": {"mouthUpperUpRight": 1.0},
}
EXPRESSION_NAMES = tuple(EXPRESSIONS)
assert len(EXPRESSION_NAMES) == 46

SPLITS = {"browInnerUpLeft": +1.0, "browInnerUpRight": -1.0}  # side of the midline kept


def side_weight(x: np.ndarray, side: float) -> np.ndarray:
    """Smooth weight of one side (+1 = subject's left, +X); the two sides sum to 1 everywhere."""
    return 0.5 * (1.0 + np.tanh(side * np.asarray(x) / SPLIT_WIDTH_M))


def expression_to_arkit() -> np.ndarray:
    """(46, 52): ARKit weights = expression weights @ this matrix (the export to ARKit naming)."""
    m = np.zeros((len(EXPRESSION_NAMES), len(ARKIT_NAMES)), np.float32)
    for i, name in enumerate(EXPRESSION_NAMES):
        for unit, w in EXPRESSIONS[name].items():
            m[i, ARKIT_NAMES.index(unit)] = w
    return m


def build_expression_deltas(arkit_deltas: np.ndarray, neutral: np.ndarray) -> np.ndarray:
    """(52, V, 3) unit deltas -> (46, V, 3) expression deltas, following EXPRESSIONS and SPLITS."""
    out = np.zeros((len(EXPRESSION_NAMES),) + arkit_deltas.shape[1:], np.float64)
    for i, name in enumerate(EXPRESSION_NAMES):
        if name in SPLITS:
            (unit,) = EXPRESSIONS[name]
            w = side_weight(neutral[:, 0], SPLITS[name])
            out[i] = arkit_deltas[ARKIT_NAMES.index(unit)] * w[:, None]
        else:
            for unit, w in EXPRESSIONS[name].items():
                out[i] += w * arkit_deltas[ARKIT_NAMES.index(unit)]
    return out
