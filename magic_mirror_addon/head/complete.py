"""What a head needs besides its skin to look complete: two eyeballs behind the eye holes and a
dark mouth interior (a "mouth bag") behind the mouth hole. Pure geometry on the template's
topology, for any head of it (template, enrolled person, caricature); the Blender layer
(operators/eyes.py) only writes these arrays into objects.

Eyeballs: hm08's eyeballs (``eyeball_centers``, ``eyeball_radius`` of the head file) carried onto
another shape by the similarity (Umeyama) that maps a band of the template around each eye onto
the shape's, just outside the lids (the lids are refitted per person, enroll/eyes.py, and must
not drag the eyeball with them; the band also carries a caricature's eye size).

Gaze: the eyeballs turn about their centre's X axis with the ``eyesLookUp`` / ``eyesLookDown``
keys; the angle at weight 1 is how far the template's lid margin turns about the eyeball centre
under that key (the lids ride on the eyeball), measured from the expression deltas.

Mouth bag: rings behind the mouth hole's rim, shrinking into a closed pouch ~35 mm deep; each bag
vertex follows the expression deltas of its rim vertex, fading with depth, so that the bag stays
attached to the lips for every key (jawOpen opens it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import HeadModel

LID_RINGS = 14  # the lids: the vertices this many edges or fewer from an eye hole (the enrollment refits them)
EYE_BAND_RINGS = 5  # the eyeball placement fits the band of this many rings just outside the lids
# mouth bag rings: (depth behind the rim's centroid m, width factor, half height m, delta fraction)
BAG_RINGS = ((0.006, 0.95, 0.007, 0.85), (0.016, 0.85, 0.013, 0.6), (0.026, 0.7, 0.014, 0.4),
             (0.034, 0.45, 0.010, 0.25))
BAG_CAP_DEPTH = 0.037
BAG_CAP_FRACTION = 0.2


@dataclass
class Eyeballs:
    centers: np.ndarray   # (2, 3) float64: subject's right (-X), left (+X), head coordinates
    radius: np.ndarray    # (2,) float64
    look_up_rad: float    # rotation about +X (negative: looks up) at eyesLookUp = 1, as a positive angle
    look_down_rad: float  # at eyesLookDown = 1


@dataclass
class MouthBag:
    vertices: np.ndarray  # (B, 3) float32, for the head's neutral (Basis)
    faces: list[list[int]]  # quads (ring to ring) and the triangles of the cap
    deltas: dict[str, np.ndarray]  # key name -> (B, 3) float32 offsets following the head's key


def hole_loops(head: HeadModel) -> list[np.ndarray]:
    """The eye and mouth holes of the head (boundary loops, in order; not the neck opening)."""
    from ..mesh.geometry import boundary_loops

    return [lp for lp in boundary_loops(head.polygons) if len(lp) < 40]


def mouth_loop(head: HeadModel) -> np.ndarray:
    """The mouth hole's boundary loop."""
    mouth = [lp for lp in hole_loops(head) if abs(head.vertices[lp, 0].mean()) < 0.01 and head.vertices[lp, 1].min() < -0.05]
    if len(mouth) != 1:
        raise ValueError("cannot find the mouth hole of the head")
    return mouth[0]


def eye_loops(head: HeadModel) -> list[np.ndarray]:
    """The two eye holes' boundary loops: [subject's right (-X), left (+X)]."""
    loops = [lp for lp in hole_loops(head) if abs(head.vertices[lp, 0].mean()) > 0.01]
    return sorted(loops, key=lambda lp: head.vertices[lp, 0].mean())


def _loops(head: HeadModel):
    return eye_loops(head), mouth_loop(head)


def ring_distance(head: HeadModel, seeds: np.ndarray, max_rings: int) -> np.ndarray:
    """(V,) edge hops from ``seeds`` (max_rings + 1 beyond ``max_rings``)."""
    from scipy.sparse import coo_matrix

    tri = head.triangles
    n = head.n_vertices
    i = np.r_[tri[:, 0], tri[:, 1], tri[:, 2]]
    j = np.r_[tri[:, 1], tri[:, 2], tri[:, 0]]
    A = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    dist = np.full(n, max_rings + 1)
    front = np.zeros(n, bool)
    front[seeds] = True
    dist[front] = 0
    reached = front.copy()
    for k in range(1, max_rings + 1):
        front = (A @ front.astype(np.float64) > 0) & ~reached
        dist[front] = k
        reached |= front
    return dist


def eye_region(head: HeadModel, side: int) -> np.ndarray:
    """Vertex ids the eyeball placement fits for one eye (side 0 = subject's right, -X): the band of
    EYE_BAND_RINGS rings around the eye just outside the lids (socket rim, brow, cheek, nose side),
    which the lid fit leaves in place."""
    loops, _ = _loops(head)
    d = ring_distance(head, loops[side], LID_RINGS + EYE_BAND_RINGS)
    return np.flatnonzero((d > LID_RINGS) & (d <= LID_RINGS + EYE_BAND_RINGS))


def gaze_angles(head: HeadModel) -> tuple[float, float]:
    """(look up, look down) radians: the largest turn of the lid-margin vertices about the eyeball
    centre's X axis under eyesLookUp / eyesLookDown (both eyes; the template's own key)."""
    loops, _ = _loops(head)
    centers = head.extras["eyeball_centers"].astype(np.float64)
    out = []
    for name in ("eyesLookUp", "eyesLookDown"):
        d = head.expression_deltas[head.expression_names.index(name)].astype(np.float64)
        best = 0.0
        for k, lp in enumerate(loops):
            a = head.vertices[lp].astype(np.float64) - centers[k]
            b = a + d[lp]
            ang = np.arctan2(b[:, 2], -b[:, 1]) - np.arctan2(a[:, 2], -a[:, 1])
            sign = 1.0 if name == "eyesLookUp" else -1.0
            best = max(best, float(np.max(sign * ang)))
        out.append(best)
    return out[0], out[1]


def place_eyeballs(head: HeadModel, vertices: np.ndarray | None = None) -> Eyeballs:
    """hm08's eyeballs carried onto ``vertices`` (template topology; None: the template itself) by
    the similarity that maps each eye's region of the template onto the shape's."""
    from ..mesh.align import umeyama

    if "eyeball_centers" not in head.extras or "eyeball_radius" not in head.extras:
        from .model import REBUILD_HINT, HeadModelError
        raise HeadModelError(f"the head model has no eyeballs (eyeball_centers): {REBUILD_HINT}")
    base_c = head.extras["eyeball_centers"].astype(np.float64)
    base_r = head.extras["eyeball_radius"].astype(np.float64)
    up, down = gaze_angles(head)
    if vertices is None:
        return Eyeballs(base_c.copy(), base_r.copy(), up, down)
    v = np.asarray(vertices, np.float64)
    if v.shape != head.vertices.shape:
        raise ValueError(f"vertices must have the template's shape {head.vertices.shape}; got {v.shape}")
    centers, radius = np.zeros((2, 3)), np.zeros(2)
    for side in range(2):
        ids = eye_region(head, side)
        s, R, t = umeyama(head.vertices[ids].astype(np.float64), v[ids])
        centers[side] = s * R @ base_c[side] + t
        radius[side] = s * base_r[side]
    return Eyeballs(centers, radius, up, down)


def mouth_bag(head: HeadModel, vertices: np.ndarray | None = None,
              key_deltas: dict[str, np.ndarray] | None = None) -> MouthBag:
    """The mouth interior for a shape (default the template neutral) whose keys are ``key_deltas``
    (name -> (V, 3) offsets from ``vertices``; default the template's 46 expressions)."""
    _, rim = _loops(head)
    v = np.asarray(head.vertices if vertices is None else vertices, np.float64)
    if key_deltas is None:
        key_deltas = {n: head.expression_deltas[i] for i, n in enumerate(head.expression_names)}
    p = v[rim]
    c = p.mean(0)
    half_w = max(float(np.abs(p[:, 0] - c[0]).max()), 1e-4)
    x = (p[:, 0] - c[0]) / half_w                            # -1 .. 1 across the mouth
    up = np.where(p[:, 2] >= c[2], 1.0, -1.0)
    n = len(rim)
    verts = [p]
    for depth, wf, hh, _ in BAG_RINGS:
        ring = np.empty_like(p)
        ring[:, 0] = c[0] + (p[:, 0] - c[0]) * wf
        ring[:, 1] = np.maximum(c[1] + depth, p[:, 1] + 0.5 * depth)  # behind its own rim vertex too
        ring[:, 2] = c[2] + up * hh * np.sqrt(np.clip(1.0 - x ** 2, 0.0, 1.0))
        verts.append(ring)
    cap = (c + np.array([0.0, BAG_CAP_DEPTH, 0.0]))[None]  # +Y: into the head
    bag = np.concatenate(verts + [cap]).astype(np.float32)
    faces: list[list[int]] = []
    for r in range(len(BAG_RINGS)):
        a0, b0 = r * n, (r + 1) * n
        for i in range(n):
            j = (i + 1) % n
            faces.append([a0 + i, b0 + i, b0 + j, a0 + j])
    last, ci = len(BAG_RINGS) * n, len(bag) - 1
    for i in range(n):
        faces.append([last + i, ci, last + (i + 1) % n])
    fractions = np.r_[np.ones(n), np.repeat([r[3] for r in BAG_RINGS], n)]
    deltas = {}
    for name, d in key_deltas.items():
        d = np.asarray(d, np.float64)[rim]
        bd = np.concatenate([np.tile(d, (len(BAG_RINGS) + 1, 1)) * fractions[:, None],
                             BAG_CAP_FRACTION * d.mean(0)[None]])
        deltas[name] = bd.astype(np.float32)
    return MouthBag(bag, faces, deltas)





# ------------------------------------------------------------------ the eyeball mesh and texture ----

EYE_SEGMENTS, EYE_RINGS = 32, 24  # eyeball sphere: meridians, rings from the gaze pole to the back pole
PUPIL_DEG, IRIS_DEG = 11.0, 29.0   # angular radii from the gaze axis: a ~3 mm pupil, an iris ~12-14 mm wide
SCLERA_RGB = (232, 226, 218)       # sRGB
PUPIL_RGB = (8, 7, 7)


@dataclass
class EyeballMesh:
    vertices: np.ndarray   # (n, 3) float64 unit sphere, poles on the gaze axis: vertex 0 at -Y (the front)
    faces: list[list[int]]  # triangles at the poles, quads between rings, outward winding
    loop_uv: np.ndarray    # (sum of face sizes, 2) float32 UVs per face corner, in face order


def eyeball_mesh(segments: int = EYE_SEGMENTS, rings: int = EYE_RINGS) -> EyeballMesh:
    """A unit UV sphere whose poles lie on the gaze axis (-Y front, +Y back), with UVs
    u = meridian / segments and v = 1 - (angle from -Y) / pi. The rings are circles about the
    gaze axis, so ``eyeball_texture``'s rows (one angle each) are drawn without distortion: a
    round pupil and iris in every renderer, Workbench included (it reads image textures only)."""
    theta = np.pi * np.arange(1, rings) / rings
    phi = 2 * np.pi * np.arange(segments) / segments
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack([st * np.cos(phi)[None], np.broadcast_to(-ct, (rings - 1, segments)),
                     st * np.sin(phi)[None]], -1).reshape(-1, 3)
    verts = np.concatenate([[[0.0, -1.0, 0.0]], ring, [[0.0, 1.0, 0.0]]])
    back = len(verts) - 1
    vid = lambda k, j: 1 + (k - 1) * segments + (j % segments)  # ring k = 1 .. rings-1
    v_of = lambda k: 1.0 - k / rings
    faces, uv = [], []
    for j in range(segments):   # front fan: normal toward -Y
        faces.append([0, vid(1, j), vid(1, j + 1)])
        uv += [((j + 0.5) / segments, 1.0), (j / segments, v_of(1)), ((j + 1) / segments, v_of(1))]
    for k in range(1, rings - 1):
        for j in range(segments):
            faces.append([vid(k, j), vid(k + 1, j), vid(k + 1, j + 1), vid(k, j + 1)])
            uv += [(j / segments, v_of(k)), (j / segments, v_of(k + 1)), ((j + 1) / segments, v_of(k + 1)),
                   ((j + 1) / segments, v_of(k))]
    for j in range(segments):   # back fan
        faces.append([vid(rings - 1, j), back, vid(rings - 1, j + 1)])
        uv += [(j / segments, v_of(rings - 1)), ((j + 0.5) / segments, 0.0), ((j + 1) / segments, v_of(rings - 1))]
    return EyeballMesh(verts, faces, np.asarray(uv, np.float32))


def _smoothstep(a: float, b: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def eyeball_texture(iris_rgb, width: int = 512, height: int = 256, seed: int = 3) -> np.ndarray:
    """(height, width, 3) uint8 sRGB image for ``eyeball_mesh``'s UVs (row 0 = v 1 = the gaze pole,
    the usual top-down image order): pupil, iris, sclera as bands of the angle from the gaze axis.
    The iris is ``iris_rgb`` (measured from the photos) with radial fibres (periodic in u), a
    lighter collarette round the pupil and a dark limbal ring at its edge, scaled so that its
    median is the measured colour (``enroll.eyes.iris_color`` reads the photos' median iris); the sclera darkens slightly toward its back."""
    from ..texture.color import linear_to_srgb, srgb_to_linear as to_linear

    ang = (np.arange(height) + 0.5) / height * 180.0          # degrees from the gaze axis, per row
    u = (np.arange(width) + 0.5) / width
    rng = np.random.default_rng(seed)
    fib = np.zeros(width)
    for f in (23, 37, 61, 97):   # periodic fibres: whole cycles around the iris
        fib += rng.uniform(0.5, 1.0) * np.sin(2 * np.pi * (f * u + rng.uniform()))
    fib = fib / np.abs(fib).max()
    r = np.clip((ang - PUPIL_DEG) / (IRIS_DEG - PUPIL_DEG), 0.0, 1.0)[:, None]   # 0 pupil edge .. 1 limbus
    shade = (1.0 + 0.18 * (1 - _smoothstep(0.2, 0.45, r)) - 0.6 * _smoothstep(0.65, 1.0, r)
             + 0.16 * fib[None] * (0.4 + 0.6 * r))
    band = (ang > PUPIL_DEG) & (ang < IRIS_DEG)
    shade = shade / np.median(shade[band])   # the typical iris texel is the measured colour
    iris = to_linear(np.asarray(iris_rgb, np.float64) / 255.0)[None, None] * shade[..., None]
    sclera = to_linear(np.asarray(SCLERA_RGB, np.float64) / 255.0) * (1.0 - 0.25 * _smoothstep(60, 150, ang))[:, None]
    pupil = to_linear(np.asarray(PUPIL_RGB, np.float64) / 255.0)
    a = ang[:, None, None]
    out = pupil + (iris - pupil) * _smoothstep(PUPIL_DEG - 0.6, PUPIL_DEG + 0.6, a)
    out = out + (sclera[:, None] - out) * _smoothstep(IRIS_DEG - 0.8, IRIS_DEG + 0.8, a)
    return np.clip(np.rint(linear_to_srgb(out) * 255), 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------ eyeballs behind the lids ----

LID_CLEARANCE = 0.0003  # m: an eyeball is pushed back until it stays this far behind the lid skin
EYE_KEYS = ("eyeBlinkLeft", "eyeBlinkRight", "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight",
            "eyesLookUp", "eyesLookDown")
KEY_WEIGHTS = (0.25, 0.5, 0.75, 1.0)  # the key values checked (the lids move along straight lines between)


def lid_triangles(head: HeadModel, side: int, rings: int = LID_RINGS) -> np.ndarray:
    """(T, 3) the skin triangles around one eye that a viewer sees in front of the eyeball: every
    vertex 1 to ``rings`` edges from the eye hole (the hole's own loop curls back into the socket
    behind the eyeball and is left out)."""
    loops, _ = _loops(head)
    d = ring_distance(head, loops[side], rings)
    tri = head.triangles
    dt = d[tri]
    return tri[(dt >= 1).all(1) & (dt <= rings).all(1)]


def eyeball_points(center, radius: float, rotation_x: float = 0.0) -> np.ndarray:
    """(n, 3) the vertices of ``eyeball_mesh`` placed at ``center`` with ``radius``, turned by
    ``rotation_x`` radians about X (the gaze drivers)."""
    c, s = np.cos(rotation_x), np.sin(rotation_x)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return np.asarray(center, np.float64) + radius * eyeball_mesh().vertices @ R.T


def eyeball_in_front_of_lids(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n,) depth in m by which each eyeball point lies in front of the lid skin (0 where it does
    not): a ray from the point straight back (+Y, into the head) that first meets the front face
    of a lid triangle (outward normal toward the ray's origin) starts outside the skin, so the
    point shows through the lid; the depth is the distance to that hit (Moller-Trumbore)."""
    V = np.asarray(vertices, np.float64)
    a, b, c = V[triangles[:, 0]], V[triangles[:, 1]], V[triangles[:, 2]]
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    d = np.array([0.0, 1.0, 0.0])
    pv = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pv)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    P = np.asarray(points, np.float64)
    out = np.zeros(len(P))
    for s0 in range(0, len(P), 256):   # (points x triangles) at once, in chunks
        tv = P[s0:s0 + 256, None] - a[None]
        u = np.einsum("pij,ij->pi", tv, pv) * inv
        qv = np.cross(tv, e1[None])
        v = qv[..., 1] * inv
        t = np.einsum("ij,pij->pi", e2, qv) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        tt = np.where(hit, t, np.inf)
        k = np.argmin(tt, axis=1)
        first = np.isfinite(tt[np.arange(len(k)), k])
        front = first & (n[k, 1] < 0)   # the skin's outside faces the point: it is in front of the skin
        out[s0:s0 + 256] = np.where(front, tt[np.arange(len(k)), k], 0.0)
    return out


def _eye_key_poses(key_deltas: dict[str, np.ndarray], eyes: Eyeballs, weights=KEY_WEIGHTS):
    """(vertex offset (V, 3) or 0, eyeball turn about X) for the neutral, each eye key at each of
    ``weights``, and full blinks with each gaze key."""
    poses = [(0.0, 0.0)]
    turn = {"eyesLookUp": -eyes.look_up_rad, "eyesLookDown": eyes.look_down_rad}
    for name in EYE_KEYS:
        if name in key_deltas:
            for w in weights:
                poses.append((w * np.asarray(key_deltas[name], np.float64), w * turn.get(name, 0.0)))
    for blink in ("eyeBlinkLeft", "eyeBlinkRight"):
        for gaze in ("eyesLookUp", "eyesLookDown"):
            if blink in key_deltas and gaze in key_deltas:
                poses.append((np.asarray(key_deltas[blink], np.float64) + key_deltas[gaze], turn[gaze]))
    return poses


def lid_penetration(head: HeadModel, vertices: np.ndarray, eyes: Eyeballs,
                    key_deltas: dict[str, np.ndarray] | None = None, weights=KEY_WEIGHTS) -> np.ndarray:
    """(2,) per eye, the largest depth (m) by which an eyeball vertex lies in front of the lid skin
    over the neutral and the eye keys (``_eye_key_poses``); 0 when the lids always cover it."""
    v = np.asarray(vertices, np.float64)
    out = np.zeros(2)
    for side in range(2):
        tri = lid_triangles(head, side)
        c, r = np.asarray(eyes.centers[side], np.float64), float(eyes.radius[side])
        for offset, turn in _eye_key_poses(key_deltas or {}, eyes, weights):
            pts = eyeball_points(c, r, turn)
            pts = pts[pts[:, 1] < c[1] + 0.3 * r]   # the back of the eyeball sits deep in the socket
            vv = v + offset
            # only triangles over the eyeball's silhouette (seen along Y) can cover it
            near = (np.linalg.norm(vv[tri][:, :, [0, 2]] - c[[0, 2]], axis=2) < 1.2 * r).any(1)
            out[side] = max(out[side], float(eyeball_in_front_of_lids(pts, vv, tri[near]).max()))
    return out


def eyeballs_behind_lids(head: HeadModel, vertices: np.ndarray, eyes: Eyeballs,
                         key_deltas: dict[str, np.ndarray] | None = None, iterations: int = 4) -> Eyeballs:
    """``eyes`` with each eyeball moved straight back (+Y) until none of its vertices lies in front
    of the lid skin for the neutral or any eye key (a lid fit or a caricature's exaggeration can
    bring a lid corner in front of an eyeball placed from the socket around it)."""
    centers = np.array(eyes.centers, np.float64)
    for _ in range(iterations):
        depth = lid_penetration(head, vertices, Eyeballs(centers, eyes.radius, eyes.look_up_rad, eyes.look_down_rad),
                                key_deltas)
        if (depth <= 0).all():
            break
        centers[:, 1] += np.where(depth > 0, depth + LID_CLEARANCE, 0.0)
    return Eyeballs(centers, np.array(eyes.radius, np.float64), eyes.look_up_rad, eyes.look_down_rad)


def srgb_to_linear(rgb) -> tuple[float, float, float]:
    """sRGB 0-255 -> linear 0-1 (Blender's colour sockets are linear)."""
    from ..texture.color import srgb_to_linear as to_linear

    return tuple(float(x) for x in to_linear(np.asarray(rgb, np.float64) / 255.0))

__all__ = ["Eyeballs", "MouthBag", "EyeballMesh", "eyeball_mesh", "eyeball_texture", "eyeballs_behind_lids",
           "lid_penetration", "lid_triangles", "eyeball_points", "eyeball_in_front_of_lids", "hole_loops", "mouth_loop", "eye_loops", "place_eyeballs", "gaze_angles", "mouth_bag", "eye_region", "srgb_to_linear"]
