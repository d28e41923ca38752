"""Gaze from the iris: each eyeball's rotation in head axes from the iris model's iris centre.

The eyeball is a sphere fixed in the skull (centre c, radius r: ``head.complete.place_eyeballs`` on
the subject's neutral, as the enrollment and the Blender eyeballs place it). The iris centre the
iris model finds is the centre of the iris disc, which sits IRIS_DEPTH x r in front of the eyeball
centre along the gaze. With the head pose (R, t) of the frame, the ray through the detected iris
centre meets that sphere about R c + t; the unit vector from the centre to the meeting point is the
gaze, turned back into head axes by R^T (yaw about +Z, +: toward the subject's left, +X; pitch +:
up; the rest gaze is -Y, as ``performance.gaze_direction``).

Measured on bench track's gaze render (``--only gaze``): taking the ray through the iris centre moved
by the eye's corner misfit (detected minus projected corners) was worse (12.5 vs 11.2 degrees), so
the ray goes through the detected centre; the two eyes' gazes are averaged (the eyes turn together),
each weighed by how dark its iris disc is against the eye's white (face/iris.py: iris_darkness: the
iris model puts an iris hidden under a lid corner on the white), and a take's pitch is read against
its own rest (take_gaze).
The pose follows the lids when they follow a vertical gaze, so the projected eyeball centre moves
with the iris and the pitch is lost; the eyeball centres are moved by where the image shows the
eyes' surroundings beyond the pose (track/brows.py: each brow patch's translation less its running
median, ``BrowReader.eye_offsets``), which brings the pitch back (docs/method.md section 5).

ARKit's eight eyeLook units are the gaze angles over GAZE_FULL_DEG (``arkit_gaze``); the head
model's eyesLookUp / eyesLookDown for a pitch are the pitch over its own look angles (``look_weights``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# where the iris model's iris centre sits, as a share of the eyeball radius in front of its centre:
# the rim of an iris cap of angular radius ~24 degrees (the bench's eyeballs; a human iris is about
# 11.7 mm across on a 12 mm eyeball, asin(5.85 / 12) = 29 degrees: 0.87)
IRIS_DEPTH = 0.915
# the iris model on each eye every GAZE_EVERY frames, the eyes taking turns (GatedIris's gaze_every: the
# gaze moves while the lids stay still); in between an eye's iris centre rides on its corners
GAZE_EVERY = 2
GAZE_OPEN = 0.6  # an eye whose lid aperture is under this share of its widest keeps its last gaze (iris hidden)
# (yaw, pitch): the share of the eyeball's turn the tracked gaze shows, measured on the template head's
# gaze render (bench track --only gaze, tracked with itself): yaw slope 0.77-0.89 (0.85 used: mean error
# 8.6 -> 8.3 degrees there, 11.2 -> 10.6 on the held-out synthetic subject). The pitch reads 0.3-0.5 of
# the turn (the head pose absorbs the lids' motion when they follow the gaze); its 0.7 was chosen with the take's rest (take_gaze) on held-out subjects 1 and 2: their take
# errors 8.25 / 7.50 -> 8.00 / 7.13 degrees (0.85: 8.09 / 7.33, 0.6: 8.49 / 7.02); without the rest a
# pitch gain amplified the eyeball's vertical misplacement (subject 1: 20-29 degrees at 1 / 0.8 .. 1 / 0.4)
GAZE_GAIN = (0.85, 0.7)
# an eye's weight in the gaze from its iris darkness d (face/iris.py: the iris disc over the eye's white):
# 1 at d <= IRIS_DARK, 0 at d >= IRIS_PALE, linear between. Chosen on held-out subjects 1 and 2's gaze
# clips (track_heldout.heldout_gaze_clip, not the bench's): subject 1's irises hide under the nasal lid
# corners when an eye looks inward (the iris model then puts its iris on the white, d 0.7-1; shown,
# 0.3-0.55), and its gaze error went 18.6 -> 12.4 degrees (floor 17.5), subject 2's 8.5 -> 8.8 (its
# irises pale to 0.5-0.66 at large turns); 0.45 / 0.65: 13.0 / 8.8, 0.55 / 0.75: 14.3 / 8.6. Real
# footage's irises: 0.21-0.32 (lp_d6's first 120 frames)
IRIS_DARK, IRIS_PALE = 0.5, 0.6
GAZE_FULL_DEG = 30.0  # an eyeLook unit at 1 (ARKit does not publish it; rigs use 25-45 degrees)
ARKIT_GAZE = ("eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
              "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight")


@dataclass
class EyeGeometry:
    centers: np.ndarray  # (2, 3) head axes: subject's right eye (MediaPipe's eye 0, mesh 33/133), left
    radius: np.ndarray  # (2,)
    look_up_rad: float  # the head's eyesLookUp / eyesLookDown angles at weight 1
    look_down_rad: float


def eye_geometry(model) -> EyeGeometry:
    """The subject's eyeballs as Blender's (operators/eyes.py) place them: on its neutral, moved back
    behind the neutral's lids (Blender also checks the eye keys' lids: 8 s against 0.8 s, for at most
    0.5 mm more on bench track's synthetic subjects and none on the template head)."""
    from ..head.complete import eyeballs_behind_lids, place_eyeballs

    neutral = np.asarray(model.neutral, np.float64)
    e = eyeballs_behind_lids(model.head, neutral, place_eyeballs(model.head, neutral))
    return EyeGeometry(np.asarray(e.centers, np.float64), np.asarray(e.radius, np.float64), float(e.look_up_rad),
                       float(e.look_down_rad))


def ray_sphere(ray: np.ndarray, center: np.ndarray, radius: float) -> np.ndarray:
    """The nearer point where the ray from the camera centre along ``ray`` meets the sphere; where it
    misses, the sphere's point nearest the ray (the iris at the silhouette)."""
    v = ray / np.linalg.norm(ray)
    b = float(v @ center)
    disc = b * b - (float(center @ center) - radius * radius)
    if disc >= 0.0:
        return (b - np.sqrt(disc)) * v
    closest = b * v
    d = closest - center
    return center + radius * d / max(np.linalg.norm(d), 1e-12)


def gaze_angles(iris_px: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, eyes: EyeGeometry,
                iris_depth: float = IRIS_DEPTH, offsets: np.ndarray | None = None) -> np.ndarray:
    """(2, 2) radians (yaw, pitch) per eye (subject's right, left) in head axes, from the detected
    iris centres ``iris_px`` (2, 2) px and the pose (x_cam = R x_head + t); ``offsets`` (2, 3) head
    metres: where the image shows each eye's surroundings beyond where the pose puts them
    (track/brows.py's patch translations), the eyeball centres moved by them."""
    Kinv = np.linalg.inv(K)
    out = np.zeros((2, 2))
    for k in (0, 1):
        u = np.asarray(iris_px[k], np.float64)
        c = eyes.centers[k] if offsets is None else eyes.centers[k] + offsets[k]
        C = R @ c + t
        X = ray_sphere(Kinv @ np.array([u[0], u[1], 1.0]), C, iris_depth * float(eyes.radius[k]))
        g = R.T @ (X - C)
        g /= max(np.linalg.norm(g), 1e-12)
        out[k] = np.arctan2(g[0], -g[1]), np.arcsin(np.clip(g[2], -1.0, 1.0))
    return out


def iris_weights(darkness: np.ndarray | None) -> np.ndarray:
    """(2,) each eye's weight in the gaze from its iris darkness (IRIS_DARK / IRIS_PALE); an eye not
    judged (None, nan) weighs 1."""
    if darkness is None:
        return np.ones(2)
    d = np.asarray(darkness, np.float64)
    w = np.clip((IRIS_PALE - d) / (IRIS_PALE - IRIS_DARK), 0.0, 1.0)
    return np.where(np.isfinite(d), w, 1.0)


def look_weights(gaze: np.ndarray, eyes: EyeGeometry) -> tuple[float, float]:
    """(eyesLookUp, eyesLookDown) of the head model for a (2, 2) gaze: the mean pitch over the head's
    own look angles, in [0, 1]."""
    pitch = float(np.mean(gaze[:, 1]))
    up = np.clip(pitch / max(eyes.look_up_rad, 1e-6), 0.0, 1.0) if pitch > 0 else 0.0
    down = np.clip(-pitch / max(eyes.look_down_rad, 1e-6), 0.0, 1.0) if pitch < 0 else 0.0
    return float(up), float(down)


def arkit_gaze(gaze: np.ndarray, full_deg: float = GAZE_FULL_DEG) -> dict[str, np.ndarray]:
    """ARKit's eyeLook{Down,In,Out,Up}{Left,Right} in [0, 1] from gaze (F, 2, 2) radians (eye 0 the
    subject's right, 1 the left; yaw +: toward the subject's left). The left eye looks out toward
    +X, the right eye toward -X; both look in toward the nose."""
    g = np.degrees(np.asarray(gaze, np.float64)) / full_deg
    yaw_r, pitch_r, yaw_l, pitch_l = g[:, 0, 0], g[:, 0, 1], g[:, 1, 0], g[:, 1, 1]

    def pos(x):
        return np.clip(x, 0.0, 1.0).astype(np.float32)

    return {"eyeLookDownLeft": pos(-pitch_l), "eyeLookInLeft": pos(-yaw_l), "eyeLookOutLeft": pos(yaw_l),
            "eyeLookUpLeft": pos(pitch_l), "eyeLookDownRight": pos(-pitch_r), "eyeLookInRight": pos(yaw_r),
            "eyeLookOutRight": pos(-yaw_r), "eyeLookUpRight": pos(pitch_r)}


def gaze_error_deg(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(F, 2) angle in degrees between estimated and true gaze directions (both (F, 2, 2) radians)."""
    from ..performance import gaze_direction

    a = gaze_direction(np.degrees(est[..., 0]), np.degrees(est[..., 1]))
    b = gaze_direction(np.degrees(truth[..., 0]), np.degrees(truth[..., 1]))
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


class GazeTracker:
    """Per frame: the gaze (2, 2) radians from GatedIris's iris centres and the frame's solution. The
    weights are left as solved: eyesLookUp / eyesLookDown from the gaze's pitch gave a still clip
    (bench track's strong performance, eyeballs fixed) false look weights of up to 0.4 (its pitch
    reads 5 degrees off); the gaze drives the Blender eyeballs directly (operators/eyes.py)."""

    def __init__(self, model):
        self.eyes = eye_geometry(model)
        self.last = np.zeros((2, 2))

    def __call__(self, iris_centers: np.ndarray, sol, K: np.ndarray, openness: np.ndarray | None = None,
                 offsets: np.ndarray | None = None, darkness: np.ndarray | None = None) -> np.ndarray:
        """(2, 2) radians, the same for both eyes (they turn together): the open eyes' (``openness`` >=
        GAZE_OPEN) gazes weighted by how surely each shows its iris (``iris_weights`` of the iris
        model's ``darkness``, face/iris.py: an eye whose iris model put its iris on the white does
        not pull the other); with both eyes shut, the last gaze. Shrinking the gaze toward straight
        ahead where neither eye shows a dark iris was tried and lost on held-out subject 2, whose
        irises pale under the lids at large turns and still read right (8.8 -> 10.1 degrees)."""
        if not np.isfinite(iris_centers).all():
            return self.last.copy()
        g = gaze_angles(iris_centers, sol.R, sol.t, K, self.eyes, offsets=offsets) / np.asarray(GAZE_GAIN)
        seen = np.ones(2, bool) if openness is None else np.asarray(openness) >= GAZE_OPEN
        if not seen.any():
            return self.last.copy()
        c = iris_weights(darkness) * seen + 1e-3 * seen  # both eyes pale: their plain mean
        fused = (g * c[:, None]).sum(0) / c.sum()
        self.last = np.repeat(fused[None], 2, 0)
        return self.last.copy()


GAZE_MEDIAN_FRAMES = 5  # one-frame spikes of the iris model (a centre caught on a lid edge) are 1-2 frames long


def steady_gaze(gaze: np.ndarray, frames: int = GAZE_MEDIAN_FRAMES) -> np.ndarray:
    """(F, 2, 2) the take's gaze through a running median over ``frames`` frames. A median keeps a
    saccade's step where it is (a mean would smear it over the window) and drops the one- and
    two-frame jumps of a misread iris, which on the demo's one-photo enrollment turned still eyes
    by 18-27 degrees for a frame."""
    from scipy.ndimage import median_filter

    g = np.asarray(gaze, np.float64)
    if len(g) < 3:
        return g.astype(np.float32)
    return median_filter(g, size=(min(frames, len(g) | 1), 1, 1), mode="nearest").astype(np.float32)


# the take's own rest for the pitch (take_gaze): the median pitch of a take of at least REST_FRAMES
# frames, clipped to +-REST_MAX_DEG, is taken as its straight ahead. A 1 mm vertical error of the
# eyeball centre or the pose's translation is 4 degrees of pitch on a 13-14 mm eyeball; held-out
# subject 1's gaze clip read 8.6 degrees low, the template head's 5.0 (docs/method.md section 5).
REST_FRAMES = 30
REST_MAX_DEG = 10.0


def gaze_rest(gaze: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(2,) radians (yaw, pitch) a take's gaze is read relative to: its median pitch over the valid
    frames, clipped to REST_MAX_DEG (a longer look down or up stays one); 0 for a take shorter than
    REST_FRAMES, and 0 for the yaw (a per-take yaw rest made the template's gaze worse: the eyes'
    own geometry already gives the yaw, with the iris-visibility weights)."""
    g = np.asarray(gaze, np.float64)
    ok = np.ones(len(g), bool) if valid is None else np.asarray(valid, bool)
    if ok.sum() < REST_FRAMES:
        return np.zeros(2)
    m = float(np.median(g[ok][:, :, 1]))
    return np.array([0.0, float(np.clip(m, -np.radians(REST_MAX_DEG), np.radians(REST_MAX_DEG)))])


def take_gaze(gaze: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(F, 2, 2) what a take keys from its frames' gaze: steady_gaze less the take's rest (gaze_rest)."""
    g = steady_gaze(gaze).astype(np.float64)
    return (g - gaze_rest(g, valid)[None, None]).astype(np.float32)


def gaze_measurable(model) -> bool:
    """Whether the model's eyeballs are placed well enough to read a gaze from the iris (a ray onto
    the eyeball sphere): the template head (its own eyeballs), a performer fitted from many frames
    of the footage, or an enrollment from two or more views. A one-photo enrollment guesses its
    eyeballs' depth from the head prior, and on the demo (one photo, still eyes in the footage) the
    gaze read from it swung 5-27 degrees with the head turns and rolled the irises under the lids,
    so its eyes are left looking ahead."""
    return model.source == "template" or model.source.startswith("performer") or len(model.cameras) >= 2
