"""A view's face parts from its 468 landmarks (the face oval, skin, lips, brows, eyes, hair and the
bands where a drawn face has ink), for the styles that treat them apart (stylize.py, learned.py)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def _poly_mask(shape, landmarks: np.ndarray, ids, grow: float = 0.0) -> np.ndarray:
    m = np.zeros(shape[:2], np.uint8)
    cv2.fillPoly(m, [np.rint(np.asarray(landmarks)[list(ids), :2] * 16).astype(np.int32)], 1, shift=4)
    if grow > 0:
        r = int(round(grow))
        if r <= 3:
            m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
        else:   # a large disc: the distance transform is far cheaper than the dilation
            return cv2.distanceTransform((m == 0).astype(np.uint8), cv2.DIST_L2, 3) <= r
    return m > 0


@dataclass(frozen=True)
class FaceRegions:
    """Masks (H, W) bool of a view's face parts, from its 468 landmarks (``face_regions``)."""
    face: np.ndarray    # inside the face oval
    skin: np.ndarray    # the face less brows, lips, mouth and eyes
    lips: np.ndarray
    mouth: np.ndarray
    brows: np.ndarray
    eyes: np.ndarray
    hair: np.ndarray    # outside the oval, above the eyes, within 1.3 eye distances of it: hair or scalp
    hair_weight: np.ndarray  # (H, W) float: 1 above the brows, fading to 0 at the eye line (the sides of the head)
    features: np.ndarray   # where a drawn face has ink: lids, brows, lips, nostril wings, jaw
    hair_band: np.ndarray  # the hair next to the oval's upper half (its colour is the hair's)
    eye_d: float        # eye-corner distance, pixels
    lines: np.ndarray | None = None   # thin bands along the contours an illustrator draws (``line_bands``)


def face_regions(shape, landmarks: np.ndarray) -> FaceRegions:
    """The face's parts in a view (``shape`` (H, W, ...)): the oval, lips, mouth, brows and eyes
    as the landmark polygons; the skin what is left of the oval; the hair the pixels outside the
    oval above the eye line and within 1.3 eye-corner distances of it; the feature mask the bands where an illustrator inks a face (the eye
    contours and brows grown, the lips, the nostril wings, the jaw below the nose), so that a
    style's ink lines can be kept there and nowhere else (shading beside the nose and the
    nose-to-mouth folds are shading, not lines)."""
    from ..head import landmark_groups as lg

    lm = np.asarray(landmarks, np.float64)[:, :2]
    h, w = shape[:2]
    eye_d = max(float(np.linalg.norm(lm[33] - lm[263])), 1.0)
    face = _poly_mask(shape, lm, lg.FACE_OVAL)
    lips = _poly_mask(shape, lm, lg.LIPS_OUTER) & ~_poly_mask(shape, lm, lg.LIPS_INNER)
    mouth = _poly_mask(shape, lm, lg.LIPS_INNER)
    brows = np.zeros((h, w), bool)
    for b in (lg.LEFT_EYEBROW, lg.RIGHT_EYEBROW):   # lower edge outer -> inner, then the upper edge
        brows |= _poly_mask(shape, lm, b[:5] + b[5:][::-1], 0.01 * eye_d)
    eyes = _poly_mask(shape, lm, lg.LEFT_EYE, 0.02 * eye_d) | _poly_mask(shape, lm, lg.RIGHT_EYE, 0.02 * eye_d)
    skin = face & ~lips & ~mouth & ~brows & ~eyes
    yy = np.arange(h, dtype=np.float64)[:, None]
    eye_y = float(lm[[33, 263, 133, 362], 1].mean())
    up = np.broadcast_to(yy < eye_y, (h, w))
    hair = ~face & up & _poly_mask(shape, lm, lg.FACE_OVAL, 1.3 * eye_d)   # the head, not the picture's top
    near = _poly_mask(shape, lm, lg.FACE_OVAL, 0.35 * eye_d)
    hair_band = near & hair & np.broadcast_to(yy < float(lm[[10, 109, 338], 1].max()) + 0.1 * eye_d, (h, w))
    feats = (_poly_mask(shape, lm, lg.LEFT_EYE, 0.08 * eye_d) | _poly_mask(shape, lm, lg.RIGHT_EYE, 0.08 * eye_d)
             | _poly_mask(shape, lm, lg.LEFT_EYEBROW[:5] + lg.LEFT_EYEBROW[5:][::-1], 0.08 * eye_d)
             | _poly_mask(shape, lm, lg.RIGHT_EYEBROW[:5] + lg.RIGHT_EYEBROW[5:][::-1], 0.08 * eye_d)
             | _poly_mask(shape, lm, lg.LIPS_OUTER, 0.06 * eye_d)
             | _poly_mask(shape, lm, NOSTRILS, 0.05 * eye_d))
    jaw = np.zeros((h, w), np.uint8)
    nose_y = float(lm[2, 1])
    oval = lm[list(lg.FACE_OVAL)]
    cv2.polylines(jaw, [np.rint(oval * 16).astype(np.int32)], True, 1, max(1, int(round(0.08 * eye_d))), cv2.LINE_8, shift=4)
    feats |= (jaw > 0) & np.broadcast_to(yy > nose_y, (h, w))
    brow_y = float(lm[[105, 334, 66, 296], 1].mean())
    weight = np.broadcast_to(np.clip((eye_y - yy) / max(eye_y - brow_y, 1.0), 0.0, 1.0), (h, w)).astype(np.float32)
    return FaceRegions(face, skin, lips, mouth, brows, eyes, hair, weight, feats, hair_band, eye_d,
                       line_bands(shape, lm, eye_d) & feats)


def _band(shape, lm: np.ndarray, ids, width: float, closed: bool = True) -> np.ndarray:
    m = np.zeros(shape[:2], np.uint8)
    cv2.polylines(m, [np.rint(lm[list(ids)] * 16).astype(np.int32)], closed, 1, max(1, int(round(width))), cv2.LINE_8, shift=4)
    return m > 0


def line_bands(shape, lm: np.ndarray, eye_d: float) -> np.ndarray:
    """Where a drawn face has its lines, as thin bands along the landmark contours: the eye
    contours (0.05 eye distances wide: the lids, not the skin under them), the brows (grown 0.03),
    the lips' outline (0.04) and the mouth's opening (0.03: the teeth's outline, not the gaps
    between them), the nostril wings (grown 0.04). Ink thresholded inside the wider ``features``
    bands drew Obama's under-eye skin and the gaps between the astronaut's teeth as black blobs."""
    from ..head import landmark_groups as lg

    m = _band(shape, lm, lg.LEFT_EYE, 0.05 * eye_d) | _band(shape, lm, lg.RIGHT_EYE, 0.05 * eye_d)
    for b in (lg.LEFT_EYEBROW, lg.RIGHT_EYEBROW):
        m |= _poly_mask(shape, lm, b[:5] + b[5:][::-1], 0.03 * eye_d)
    m |= _band(shape, lm, lg.LIPS_OUTER, 0.04 * eye_d) | _band(shape, lm, lg.LIPS_INNER, 0.03 * eye_d)
    m |= _poly_mask(shape, lm, NOSTRILS, 0.04 * eye_d)
    jaw = np.zeros(shape[:2], np.uint8)
    cv2.polylines(jaw, [np.rint(lm[list(lg.FACE_OVAL)] * 16).astype(np.int32)], True, 1,
                  max(1, int(round(0.08 * eye_d))), cv2.LINE_8, shift=4)
    yy = np.arange(shape[0], dtype=np.float64)[:, None]
    return m | ((jaw > 0) & np.broadcast_to(yy > float(lm[2, 1]), shape[:2]))


NOSTRILS = (129, 64, 98, 97, 2, 326, 327, 294, 358, 279, 4, 49)  # the nostril wings and the tip, a loop (not the nose's sides)


HAIR_COLOUR_DISTANCE = 40.0  # Lab (OpenCV 0-255 units, lightness at half weight): a hair-region pixel this close to the hair's colour is hair


def flat_hair(out_lab: np.ndarray, lab: np.ndarray, r: FaceRegions) -> np.ndarray:
    """The hair and scalp one flat tone (float Lab ``out_lab`` changed in place and returned): the
    median colour of ``lab`` (the smoothed view) in the hair next to the forehead, over the pixels
    of the hair region within HAIR_COLOUR_DISTANCE of it (lightness at half weight: the hair's shading
    is mostly lightness; so the background beside the head keeps
    its own look), blended in over a soft edge. Quantized lightness draws the strands and the
    hair's shading as stripes across the scalp (the tiger stripes of issue 18); a drawn head has
    its hair as one shape."""
    band = r.hair_band
    if band.sum() < 16:
        return out_lab
    colour = np.median(lab[band], 0)
    d = (lab - colour[None, None, :]) * np.float32([0.5, 1.0, 1.0])   # hair's shading is mostly lightness
    near = np.linalg.norm(d, axis=2) < HAIR_COLOUR_DISTANCE
    k = max(3, int(round(0.1 * r.eye_d)) | 1)
    hair = cv2.morphologyEx((r.hair & near).astype(np.uint8), cv2.MORPH_CLOSE, np.ones((k, k), np.uint8)) > 0
    soft = cv2.GaussianBlur((hair & r.hair).astype(np.float32), (0, 0), max(1.0, 0.04 * r.eye_d))
    soft = (soft * r.hair_weight)[..., None]
    out_lab[:] = out_lab * (1 - soft) + colour[None, None, :] * soft
    return out_lab


def hair_map(lab: np.ndarray, r: FaceRegions) -> np.ndarray:
    """(H, W) float in [0, 1]: where the hair is, above the brows (``hair_weight``): the hair
    region, and the pixels of the oval above the brows within HAIR_COLOUR_DISTANCE of the hair's
    colour (``lab``: the smoothed photo in OpenCV Lab; the colour as ``flat_hair`` takes it) and
    at most 0.6x as far from it as from the skin's median colour, so a fringe over the forehead
    counts as hair and the forehead does not; soft-edged."""
    band, skin = r.hair_band, r.skin & ~r.features
    hair = r.hair.copy()
    if band.sum() >= 16 and skin.sum() >= 16:
        dist = lambda c: np.linalg.norm((lab - c[None, None, :]) * np.float32([0.5, 1.0, 1.0]), axis=2)
        d_hair, d_skin = dist(np.median(lab[band], 0)), dist(np.median(lab[skin], 0))
        # in the oval only what is clearly nearer the hair's colour than the skin's
        hair |= r.face & ~r.features & (r.hair_weight > 0.99) & (d_hair < HAIR_COLOUR_DISTANCE) & (d_hair < 0.6 * d_skin)
    soft = cv2.GaussianBlur(hair.astype(np.float32), (0, 0), max(1.0, 0.05 * r.eye_d))
    return soft * r.hair_weight
