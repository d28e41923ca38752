"""Photo texture: every view projected into the head's UV atlas.

For each texel of the atlas we know (from a cached UV rasterization) its triangle and barycentrics,
hence its 3D point and normal on the person's mesh. Each view contributes where the point is
visible (z-buffer rendered from that camera by ``raster.rasterize``) and faces the camera, with the
weight ``view_weight * cos(normal, view ray)^power * feather``, the feather going to 0 near the
view's silhouettes and occlusion edges so that view changes do not show as seams. Colours are the
weighted mean (the "most parallel view ray" selection of Ichim et al. 2015, softened). Texels no
view sees, and the gutter between UV charts, are filled smoothly by a push-pull pyramid
(Gortler et al. 1996) pulled toward the median skin colour far from any observation.

Texel convention: texel (row i, column j) of an S x S texture is UV ((j + 0.5) / S, 1 - (i + 0.5) / S),
i.e. row 0 is the top of the image (v = 1), as a PNG loaded into Blender.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from ..camera import Camera
from ..mesh.geometry import vertex_normals
from .raster import rasterize
from ..threads import bounded


@dataclass
class PhotoTexture:
    texture: np.ndarray  # (S, S, 3) uint8 RGB
    coverage: np.ndarray  # (S, S) float32 in [0, 1]: best view's cos * feather (0: filled, unseen)
    per_view_weight: np.ndarray | None  # (N, S, S) float16, normalised weights of each view (sum 1 where seen)
    view_gains: np.ndarray | None = None  # (N, 3) RGB gain applied to each view (exposure balance)


@dataclass
class UVRaster:
    """Which triangle covers each texel and where (texels with a triangle only, flattened)."""
    size: int
    texels: np.ndarray  # (M,) int64 flat texel indices (row * S + col) covered by a triangle
    triangle: np.ndarray  # (M,) int32
    barycentric: np.ndarray  # (M, 3) float32


_UV_CACHE: "OrderedDict[tuple, UVRaster]" = OrderedDict()


def uv_raster(uv: np.ndarray, triangle_uv: np.ndarray, size: int) -> UVRaster:
    """Rasterize the UV atlas at ``size`` (cached per (uv, triangle_uv, size))."""
    uv = np.ascontiguousarray(uv, np.float32)
    triangle_uv = np.ascontiguousarray(triangle_uv, np.int32)
    key = (hashlib.blake2b(uv.tobytes() + triangle_uv.tobytes(), digest_size=16).hexdigest(), int(size))
    hit = _UV_CACHE.get(key)
    if hit is not None:
        _UV_CACHE.move_to_end(key)
        return hit
    corners = uv[triangle_uv].astype(np.float64)  # (T, 3, 2)
    px = np.stack([corners[..., 0] * size - 0.5, (1.0 - corners[..., 1]) * size - 0.5], axis=-1)
    r = rasterize(px, size, size, depth=None, barycentrics=True)
    flat = r.triangle.ravel()
    texels = np.flatnonzero(flat >= 0)
    out = UVRaster(size=int(size), texels=texels, triangle=flat[texels].copy(),
                   barycentric=r.barycentric.reshape(-1, 3)[texels].copy())
    _UV_CACHE[key] = out
    while len(_UV_CACHE) > 4:
        _UV_CACHE.popitem(last=False)
    return out


def surface_samples(raster: UVRaster, vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) float32 3D points and unit normals (interpolated vertex normals) of the covered texels."""
    v = np.asarray(vertices, np.float32)
    tri = np.asarray(triangles)[raster.triangle]
    b = raster.barycentric
    vn = vertex_normals(v, triangles)
    points = b[:, 0:1] * v[tri[:, 0]] + b[:, 1:2] * v[tri[:, 1]] + b[:, 2:3] * v[tri[:, 2]]
    normals = b[:, 0:1] * vn[tri[:, 0]] + b[:, 1:2] * vn[tri[:, 1]] + b[:, 2:3] * vn[tri[:, 2]]
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    return points, normals


@dataclass
class ViewSamples:
    """One view seen from the texels: the texels it sees, where they land, how much to trust them."""
    index: np.ndarray  # (K,) int64 indices into the covered texels (UVRaster.texels) this view sees
    x: np.ndarray  # (K,) float32 pixel x
    y: np.ndarray  # (K,) float32 pixel y
    weight: np.ndarray  # (K,) float32 > 0: cos^power * feather
    quality: np.ndarray  # (K,) float32 cos * feather in (0, 1]


def depth_buffer(vertices: np.ndarray, triangles: np.ndarray, camera: Camera, scale: float = 1.0,
                 cull_back_faces: bool = True) -> np.ndarray:
    """(h, w) float32 camera depth of the nearest surface (inf: background) at ``scale`` x the
    camera's resolution. Back faces are culled by default (the mesh's front faces hide them on a
    closed surface; for our open head, only the inside of the neck / mouth would be seen)."""
    v = np.asarray(vertices, np.float64)
    pc = camera.to_camera(v)
    z = pc[:, 2]
    pix = (pc @ np.asarray(camera.K, np.float64).T)
    pix = pix[:, :2] / np.where(np.abs(z) > 1e-12, z, 1e-12)[:, None]
    w, h = max(1, int(round(camera.width * scale))), max(1, int(round(camera.height * scale)))
    pix = (pix + 0.5) * scale - 0.5
    tri = np.asarray(triangles)
    r = rasterize(pix[tri], w, h, depth=z[tri], barycentrics=False, ids=False, cull_back_faces=cull_back_faces)
    return r.depth


def fill_depth_cracks(zb: np.ndarray) -> np.ndarray:
    """The depth buffer with its pinholes closed: a background pixel with 6 or more covered
    neighbours (of 8) is a crack between two triangles (a pixel centre no triangle claims), not
    the edge of the head; it gets the nearest depth around it. Left open, every such pixel reads
    as a silhouette, its texels go unseen and the fill puts a dark fleck there."""
    finite = np.isfinite(zb)
    count = cv2.filter2D(finite.astype(np.float32), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT)
    holes = ~finite & (count >= 6.0)
    if not holes.any():
        return zb
    far = float(zb[finite].max()) * 2.0 + 1.0
    near = cv2.erode(np.where(finite, zb, far).astype(np.float32), np.ones((3, 3), np.uint8))
    out = zb.copy()
    out[holes] = near[holes]
    return out


def view_samples(points: np.ndarray, normals: np.ndarray, vertices: np.ndarray, triangles: np.ndarray,
                 camera: Camera, *, power: float = 3.0, depth_tolerance: float | None = None,
                 feather_fraction: float = 0.04, zbuffer_size: int = 512) -> ViewSamples:
    """Visibility (z-buffer), view-angle weight and edge feather of every texel point for one camera.

    depth_tolerance: metres a point may lie behind the z-buffer and still count as visible
    (default 1% of the mesh's bounding-box diagonal, plus the depth change across 2 pixels at the
    point's slope). feather_fraction: width of the feather at silhouettes / occlusion edges as a
    fraction of the projected mesh's bounding-box diagonal. zbuffer_size: longest side of the
    depth buffer (the camera's resolution if smaller); visibility needs no more than the texture's
    detail, and a 512 buffer costs a quarter of a 1024 one.
    """
    zbuffer_scale = min(1.0, float(zbuffer_size) / max(camera.width, camera.height))
    v = np.asarray(vertices, np.float64)
    diag = float(np.linalg.norm(v.max(0) - v.min(0)))
    tol0 = 0.01 * diag if depth_tolerance is None else float(depth_tolerance)
    K = np.asarray(camera.K, np.float32)
    R = np.asarray(camera.R, np.float32)
    center = camera.center.astype(np.float32)
    # Cheap rejections first, on all texels: facing the camera (cos > 0).
    ray = center[None, :] - points
    facing = np.einsum("md,md->m", normals, ray) > 0
    idx = np.flatnonzero(facing)
    pts = points[idx]
    pc = (pts - center) @ R.T  # = R p + t
    z = pc[:, 2]
    front = z > 1e-9
    zs = np.where(front, z, 1.0)
    x = (K[0, 0] * pc[:, 0] + K[0, 1] * pc[:, 1]) / zs + K[0, 2]
    y = K[1, 1] * pc[:, 1] / zs + K[1, 2]
    ok = front & (x >= -0.5) & (x <= camera.width - 0.5) & (y >= -0.5) & (y <= camera.height - 0.5)
    idx, x, y, z, pts = idx[ok], x[ok], y[ok], z[ok], pts[ok]
    r = center[None, :] - pts
    cos = np.einsum("md,md->m", normals[idx], r) / np.maximum(np.linalg.norm(r, axis=1), 1e-30)

    zb = fill_depth_cracks(depth_buffer(v, triangles, camera, zbuffer_scale))
    h, w = zb.shape
    finite = np.isfinite(zb)
    far = float(zb[finite].max() * 2.0 + 1.0) if finite.any() else 1.0
    zf = np.where(finite, zb, far).astype(np.float32)
    # Conservative depth: the nearest surface within a 3x3 neighbourhood, so a point next to an
    # occluding edge counts as hidden (never take the nose's colour onto the cheek).
    z_near = cv2.erode(zf, np.ones((3, 3), np.uint8))
    # Feather: distance (pixels) to silhouettes and depth discontinuities.
    jump = (cv2.dilate(zf, np.ones((3, 3), np.uint8)) - z_near) > 2.0 * tol0
    edge_free = np.where(jump | ~finite, 0, 255).astype(np.uint8)
    dist = cv2.distanceTransform(edge_free, cv2.DIST_L2, 3)
    if finite.any():
        rows = np.flatnonzero(finite.any(1))
        cols = np.flatnonzero(finite.any(0))
        extent = float(np.hypot(cols[-1] - cols[0], rows[-1] - rows[0])) + 1.0
    else:
        extent = float(np.hypot(w, h))
    feather_px = max(1.0, feather_fraction * extent)

    ix = np.clip(np.rint((x + 0.5) * zbuffer_scale - 0.5), 0, w - 1).astype(np.int64)
    iy = np.clip(np.rint((y + 0.5) * zbuffer_scale - 0.5), 0, h - 1).astype(np.int64)
    pixel_m = z / (float(K[0, 0]) * zbuffer_scale)  # metres per z-buffer pixel at the point's depth
    tol = tol0 + 2.0 * pixel_m / np.maximum(cos, 0.1)
    feather = np.clip(dist[iy, ix] / feather_px, 0.0, 1.0)
    cos = np.clip(cos, 0.0, 1.0)
    keep = (z <= z_near[iy, ix] + tol) & (feather > 0) & (cos > 0)
    cos, feather = cos[keep], feather[keep]
    return ViewSamples(index=idx[keep], x=x[keep].astype(np.float32), y=y[keep].astype(np.float32),
                       weight=(cos ** power * feather).astype(np.float32),
                       quality=(cos * feather).astype(np.float32))


def _sample_image(image: np.ndarray, x: np.ndarray, y: np.ndarray, texel_to_pixel: float) -> np.ndarray:
    """Bilinear colours at (x, y), from a pyramid level that matches the texel footprint
    (a texel covering several pixels would alias otherwise)."""
    img = np.asarray(image)
    scale = 1.0
    while texel_to_pixel / scale > 2.0 and min(img.shape[:2]) > 16:
        img = cv2.pyrDown(img)
        scale *= 2.0
    n = len(x)
    side = int(np.ceil(np.sqrt(max(n, 1))))  # remap wants a 2D map under 32767 per side
    pad = side * side - n
    mx = np.concatenate([(x + 0.5) / scale - 0.5, np.full(pad, -10, np.float32)]).astype(np.float32).reshape(side, side)
    my = np.concatenate([(y + 0.5) / scale - 0.5, np.full(pad, -10, np.float32)]).astype(np.float32).reshape(side, side)
    out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(-1, img.shape[2] if img.ndim == 3 else 1)[:n].astype(np.float32)


def _footprint(raster: UVRaster, samples: ViewSamples) -> float:
    """Photo pixels per texel step among the well-seen texels of one view: the geometric mean of
    the median steps along texel rows and columns (the UV map may stretch one way more)."""
    good = samples.quality > 0.3
    if good.sum() < 16:
        return 1.0
    size = raster.size
    key = raster.texels[samples.index[good]]  # increasing: texels and index are sorted
    x, y = samples.x[good], samples.y[good]
    steps = []
    for offset in (1, size):  # right-hand neighbour, neighbour below
        j = np.searchsorted(key, key + offset)
        j = np.minimum(j, len(key) - 1)
        hit = key[j] == key + offset
        if offset == 1:
            hit &= (key % size) != size - 1
        if hit.sum() < 8:
            return 1.0
        steps.append(np.median(np.hypot(x[j[hit]] - x[hit], y[j[hit]] - y[hit])))
    return float(np.sqrt(steps[0] * steps[1]))


def push_pull_fill(color: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Smooth fill of (H, W, C) float32 ``color`` where ``weight`` (H, W) in [0, 1] is low
    (Gortler et al. 1996 pull-push): pull weighted averages down a pyramid, then push the coarse
    result up, keeping each level's own data in proportion to its weight."""
    c = np.asarray(color, np.float32)
    if c.ndim == 2:
        c = c[..., None]
    w = np.clip(np.asarray(weight, np.float32), 0.0, 1.0)
    levels = [(c * w[..., None], w)]
    while min(levels[-1][1].shape) > 1:
        pc, pw = levels[-1]
        h, wd = pw.shape
        if h % 2 or wd % 2:  # edge-replicate to even sizes so that 2x2 blocks tile the level
            pc = cv2.copyMakeBorder(pc, 0, h % 2, 0, wd % 2, cv2.BORDER_REPLICATE).reshape(h + h % 2, wd + wd % 2, -1)
            pw = cv2.copyMakeBorder(pw, 0, h % 2, 0, wd % 2, cv2.BORDER_REPLICATE)
        size = (pw.shape[1] // 2, pw.shape[0] // 2)
        # INTER_AREA at exactly half size is the 2x2 block mean (C++, much faster than numpy).
        sc = cv2.resize(pc, size, interpolation=cv2.INTER_AREA).reshape(size[1], size[0], -1)
        sw = cv2.resize(pw, size, interpolation=cv2.INTER_AREA)
        nw = np.minimum(4.0 * sw, 1.0)  # a coarse texel with one full fine texel is fully trusted
        col = sc / np.maximum(sw, 1e-12)[..., None]
        levels.append((col * nw[..., None], nw))
    pc, pw = levels[-1]
    filled = pc / np.maximum(pw, 1e-12)[..., None]
    for pc, pw in reversed(levels[:-1]):
        h, wd = pw.shape
        up = cv2.resize(filled, (wd, h), interpolation=cv2.INTER_LINEAR).reshape(h, wd, -1)
        own = pc / np.maximum(pw, 1e-12)[..., None]
        filled = pw[..., None] * own + (1.0 - pw[..., None]) * up
    return filled if np.asarray(color).ndim == 3 else filled[..., 0]


def exposure_gains(samples, sigma_noise: float = 10.0, sigma_gain: float = 0.5) -> np.ndarray:
    """(N, 3) per-view RGB gains that make overlapping views agree (Brown & Lowe 2007, "Automatic
    panoramic image stitching", gain compensation): per channel, minimise
    ``sum_{k<l} N_kl (g_k I_kl - g_l I_lk)^2 / sigma_noise^2 + sum_k N_k (1 - g_k)^2 / sigma_gain^2``
    with I_kl the weighted mean colour of view k over its overlap with view l and N_kl the overlap's
    weight (texels weighted by the smaller of the two views' weights). Brown & Lowe's sigma_gain
    of 0.1 assumes gains within ~10%; phone photos taken one by one differ more, so the prior here
    is weaker (0.5) and mostly fixes the overall brightness (mean gain ~1).
    ``samples``: per view None or (texel index (sorted), weight, quality, colours (K, 3)).
    """
    n = len(samples)
    gains = np.ones((n, 3), np.float32)
    live = [k for k, e in enumerate(samples) if e is not None and e[0].size]
    if len(live) < 2:
        return gains
    a = np.zeros((3, n, n))
    b = np.zeros((3, n))
    total = np.zeros(n)
    for i, k in enumerate(live):
        for l in live[i + 1:]:
            ik, wk, _, ck = samples[k]
            il, wl, _, cl = samples[l]
            _, pk, pl = np.intersect1d(ik, il, assume_unique=True, return_indices=True)
            if pk.size < 50:
                continue
            w = np.minimum(wk[pk], wl[pl]).astype(np.float64)
            n_kl = w.sum()
            if n_kl <= 0:
                continue
            i_kl = (w[:, None] * ck[pk]).sum(0) / n_kl
            i_lk = (w[:, None] * cl[pl]).sum(0) / n_kl
            s2 = sigma_noise ** 2
            a[:, k, k] += n_kl * i_kl ** 2 / s2
            a[:, l, l] += n_kl * i_lk ** 2 / s2
            a[:, k, l] -= n_kl * i_kl * i_lk / s2
            a[:, l, k] -= n_kl * i_kl * i_lk / s2
            total[k] += n_kl
            total[l] += n_kl
    if not total.any():
        return gains
    for c in range(3):
        prior = np.where(total > 0, total, 1.0) / sigma_gain ** 2
        gains[:, c] = np.linalg.solve(a[c] + np.diag(prior), prior + b[c])
    gains[[k for k in range(n) if k not in live]] = 1.0
    return np.clip(gains, 0.25, 4.0).astype(np.float32)


def _check_masks(view_masks, views) -> list:
    if view_masks is None:
        return [None] * len(views)
    if len(view_masks) != len(views):
        raise ValueError(f"view_masks must have one entry per view ({len(views)}); got {len(view_masks)}")
    out = []
    for m, (_, camera) in zip(view_masks, views):
        if m is not None:
            m = np.asarray(m, bool)
            if m.shape != (camera.height, camera.width):
                raise ValueError(f"a view mask of shape {m.shape} does not match its view's {camera.height}x{camera.width}")
        out.append(m)
    return out


def _project_views(raster, points, normals, vertices, triangles, views, view_weights, power, view_masks=None):
    """Per view None (weight 0) or (texel index, weight, quality, colours) of the texels it sees
    (and that land on a True pixel of its mask, when it has one)."""
    samples: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None] = []
    masks = _check_masks(view_masks, views)
    for (image, camera), view_weight, mask in zip(views, view_weights, masks):
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"views must be RGB uint8 (H, W, 3) images; got {img.dtype} {img.shape}")
        if (img.shape[1], img.shape[0]) != (camera.width, camera.height):
            raise ValueError(f"image size {img.shape[1]}x{img.shape[0]} differs from its camera's "
                             f"{camera.width}x{camera.height}")
        if view_weight <= 0:
            samples.append(None)
            continue
        s = view_samples(points, normals, vertices, triangles, camera, power=power)
        if mask is not None and s.index.size:
            ix = np.clip(np.rint(s.x).astype(np.int64), 0, camera.width - 1)
            iy = np.clip(np.rint(s.y).astype(np.int64), 0, camera.height - 1)
            k = mask[iy, ix]
            s = ViewSamples(s.index[k], s.x[k], s.y[k], s.weight[k], s.quality[k])
        colors = _sample_image(img, s.x, s.y, _footprint(raster, s)) if s.index.size else np.zeros((0, 3), np.float32)
        samples.append((s.index, s.weight * float(view_weight), s.quality, colors))
    return samples


@dataclass
class UVViews:
    """Every view unwrapped into the UV atlas (for fusing per-view textures, e.g. stylized views)."""
    images: np.ndarray  # (N, S, S, 3) uint8 colours of each view in the atlas, 0 where it sees nothing
    weights: np.ndarray  # (N, S, S) float32 view-angle weight cos^power * feather (0: not seen)
    quality: np.ndarray  # (N, S, S) float32 cos * feather (0: not seen)
    gains: np.ndarray  # (N, 3) exposure gains applied to the colours


@bounded
def project_views_to_uv(vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray,
                        views: Sequence[tuple[np.ndarray, Camera]], size: int = 1024, *, power: float = 3.0,
                        balance_exposure: bool = True, view_masks: Sequence[np.ndarray | None] | None = None) -> UVViews:
    """Each view's colours in the UV atlas with the same visibility and weights as
    :func:`bake_photo_texture` (which is their weighted mean, filled). For texture fusion that
    chooses between views (the caricature texture's graph-cut labelling) instead of averaging.
    ``view_masks``: as in :func:`bake_photo_texture`."""
    tri = np.asarray(triangles)
    raster = uv_raster(uv, triangle_uv, size)
    points, normals = surface_samples(raster, vertices, tri)
    samples = _project_views(raster, points, normals, vertices, tri, views, np.ones(len(views)), power, view_masks)
    gains = exposure_gains(samples) if balance_exposure else np.ones((len(views), 3), np.float32)
    n, s2 = len(views), size * size
    images = np.zeros((n, s2, 3), np.uint8)
    weights = np.zeros((n, s2), np.float32)
    quality = np.zeros((n, s2), np.float32)
    for k, entry in enumerate(samples):
        if entry is None or entry[0].size == 0:
            continue
        index, wk, qk, colors = entry
        texels = raster.texels[index]
        images[k, texels] = np.clip(np.rint(colors * gains[k]), 0, 255).astype(np.uint8)
        weights[k, texels] = wk
        quality[k, texels] = qk
    return UVViews(images.reshape(n, size, size, 3), weights.reshape(n, size, size),
                   quality.reshape(n, size, size), gains)


def mask_samples(s: ViewSamples, mask: np.ndarray | None) -> ViewSamples:
    """Only the samples that land on a True pixel of ``mask`` (H, W) bool (None: all)."""
    if mask is None or s.index.size == 0:
        return s
    m = np.asarray(mask, bool)
    ix = np.clip(np.rint(s.x), 0, m.shape[1] - 1).astype(np.int64)
    iy = np.clip(np.rint(s.y), 0, m.shape[0] - 1).astype(np.int64)
    keep = m[iy, ix]
    return ViewSamples(s.index[keep], s.x[keep], s.y[keep], s.weight[keep], s.quality[keep])


@dataclass
class ViewProjection:
    """Where every view lands in the UV atlas (visibility, weights, pixel positions), computed once
    and reused for every set of per-view images of the same views (the photos, stylized views)."""
    raster: UVRaster
    normals: np.ndarray  # (M, 3) unit normals of the covered texels
    samples: list  # per view ViewSamples
    footprints: list  # per view photo pixels per texel step
    sizes: list  # per view (width, height) of its camera


def erode_samples(projection: ViewProjection, texels: int = 2) -> ViewProjection:
    """Each view's seen texels less the ``texels``-wide band along the edges of what it sees
    (silhouettes, occlusions, the masks): those texels sample pixels half on the face and half
    on hair, lashes or a nostril, and come out as dark flecks; the fusion fills them from the
    other views or from the smooth surroundings."""
    r = projection.raster
    n = r.size * r.size
    kernel = np.ones((2 * texels + 1, 2 * texels + 1), np.uint8)
    covered = np.zeros(n, np.uint8)
    covered[r.texels] = 1
    out = []
    for s in projection.samples:
        m = np.zeros(n, np.uint8)
        m[r.texels[s.index]] = 1
        # the atlas's own chart edges are not edges of the view: count uncovered texels as seen
        m = cv2.erode(np.maximum(m, 1 - covered).reshape(r.size, r.size), kernel).ravel()
        keep = m[r.texels[s.index]] > 0
        out.append(ViewSamples(s.index[keep], s.x[keep], s.y[keep], s.weight[keep], s.quality[keep]))
    return ViewProjection(r, projection.normals, out, projection.footprints, projection.sizes)


def project_views(vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray,
                  cameras: Sequence[Camera], size: int = 1024, *, power: float = 3.0,
                  view_masks: Sequence[np.ndarray | None] | None = None) -> ViewProjection:
    """Visibility and weights of every covered texel in every camera (see :func:`view_samples`);
    ``view_masks``: as in :func:`bake_photo_texture` (False pixels: unseen)."""
    tri = np.asarray(triangles)
    raster = uv_raster(uv, triangle_uv, size)
    points, normals = surface_samples(raster, vertices, tri)
    masks = _check_masks(view_masks, [(None, c) for c in cameras])
    samples, footprints = [], []
    for camera, mask in zip(cameras, masks):
        s = mask_samples(view_samples(points, normals, vertices, tri, camera, power=power), mask)
        samples.append(s)
        footprints.append(_footprint(raster, s))
    return ViewProjection(raster, normals, samples, footprints, [(c.width, c.height) for c in cameras])


def unwrap_views(projection: ViewProjection, images: Sequence[np.ndarray], *, balance_exposure: bool = True,
                 gains: np.ndarray | None = None) -> UVViews:
    """Per-view images (pixel-aligned with the projection's cameras: photos or stylized views) in
    the UV atlas. ``gains``: fixed (N, 3) exposure gains (default: solved from the overlaps when
    ``balance_exposure``, see :func:`exposure_gains`)."""
    if len(images) != len(projection.samples):
        raise ValueError(f"{len(images)} images for {len(projection.samples)} views")
    samples = []
    for img, s, fp, (w, h) in zip(images, projection.samples, projection.footprints, projection.sizes):
        img = np.asarray(img)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"views must be RGB uint8 (H, W, 3) images; got {img.dtype} {img.shape}")
        if (img.shape[1], img.shape[0]) != (w, h):
            raise ValueError(f"image size {img.shape[1]}x{img.shape[0]} differs from its camera's {w}x{h}")
        colors = _sample_image(img, s.x, s.y, fp) if s.index.size else np.zeros((0, 3), np.float32)
        samples.append((s.index, s.weight, s.quality, colors))
    n, size = len(samples), projection.raster.size
    if gains is None:
        gains = exposure_gains(samples) if balance_exposure else np.ones((n, 3), np.float32)
    s2 = size * size
    out = np.zeros((n, s2, 3), np.uint8)
    weights = np.zeros((n, s2), np.float32)
    quality = np.zeros((n, s2), np.float32)
    for k, (index, wk, qk, colors) in enumerate(samples):
        if index.size == 0:
            continue
        texels = projection.raster.texels[index]
        out[k, texels] = np.clip(np.rint(colors * gains[k]), 0, 255).astype(np.uint8)
        weights[k, texels] = wk
        quality[k, texels] = qk
    return UVViews(out.reshape(n, size, size, 3), weights.reshape(n, size, size),
                   quality.reshape(n, size, size), np.asarray(gains, np.float32))


@bounded
def bake_photo_texture(vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray, triangle_uv: np.ndarray,
                       views: Sequence[tuple[np.ndarray, Camera]], size: int = 1024,
                       weights: Sequence[float] | None = None, *, power: float = 3.0,
                       keep_view_weights: bool = True, skin_color: np.ndarray | None = None,
                       fill_falloff: float = 1.0 / 16.0, balance_exposure: bool = True,
                       view_masks: Sequence[np.ndarray | None] | None = None) -> PhotoTexture:
    """Bake the views' photos into one S x S RGB texture of the mesh's UV atlas.

    vertices (V, 3) metres; triangles (T, 3); uv (U, 2); triangle_uv (T, 3) indices into uv;
    views: (rgb (H, W, 3) uint8, Camera) per view, any sizes; weights: optional per-view trust
    (e.g. lower for a blurry or expressive view). Returns PhotoTexture: texture (S, S, 3) uint8,
    coverage (S, S) float32 (best view's cos * feather; 0 where filled), per_view_weight
    (N, S, S) float16 normalised blend weights (None with keep_view_weights=False).
    skin_color: RGB the unseen far regions tend to (default: median of well-seen texels);
    fill_falloff: distance, as a fraction of S, over which the fill goes to skin_color.
    balance_exposure: scale each view's colours by an RGB gain so that views agree where they
    overlap (``exposure_gains``; photos of one person rarely share one exposure / white balance).
    view_masks: per view None or an (H, W) bool image: texels landing on a False pixel count as
    unseen by that view (the eyes' interior, which belongs on the eyeball, not on the lids).
    """
    tri = np.asarray(triangles)
    if len(views) == 0:
        raise ValueError("bake_photo_texture needs at least one view")
    if np.asarray(triangle_uv).shape != tri.shape:
        raise ValueError(f"triangle_uv {np.asarray(triangle_uv).shape} must match triangles {tri.shape}")
    vw = np.ones(len(views)) if weights is None else np.asarray(weights, np.float64)
    if vw.shape != (len(views),):
        raise ValueError(f"weights must have one entry per view ({len(views)}); got {vw.shape}")
    raster = uv_raster(uv, triangle_uv, size)
    points, normals = surface_samples(raster, vertices, tri)
    m = len(raster.texels)

    samples = _project_views(raster, points, normals, vertices, tri, views, vw, power, view_masks)
    gains = exposure_gains(samples) if balance_exposure else np.ones((len(views), 3), np.float32)
    acc = np.zeros((m, 3), np.float32)
    wsum = np.zeros(m, np.float32)
    best = np.zeros(m, np.float32)
    for k, entry in enumerate(samples):
        if entry is None or entry[0].size == 0:
            continue
        index, wk, quality, colors = entry
        acc[index] += wk[:, None] * np.minimum(colors * gains[k], 255.0)
        wsum[index] += wk
        best[index] = np.maximum(best[index], quality)

    seen = wsum > 0
    color = np.zeros((m, 3), np.float32)
    color[seen] = (acc[seen] / wsum[seen, None]).astype(np.float32)
    s2 = size * size
    img_color = np.zeros((s2, 3), np.float32)
    img_color[raster.texels] = color
    cov = np.zeros(s2, np.float32)
    cov[raster.texels] = np.where(seen, best, 0.0)
    img_color = img_color.reshape(size, size, 3)
    cov = cov.reshape(size, size)

    # Trust in the observation: ramps from 0 (unseen / grazing) to 1 (cos * feather >= 0.25).
    alpha = np.clip(cov / 0.25, 0.0, 1.0)
    alpha = alpha * alpha * (3.0 - 2.0 * alpha)  # smoothstep
    if skin_color is None:
        good = cov > 0.5
        if not good.any():
            good = cov > 0
        skin = np.median(img_color[good], axis=0) if good.any() else np.array([180.0, 140.0, 120.0], np.float32)
    else:
        skin = np.asarray(skin_color, np.float32)
    filled = push_pull_fill(img_color, alpha)
    # Far from every observation the fill tends to the skin colour (exp falloff with distance).
    unseen = np.where(cov > 0, 0, 255).astype(np.uint8)
    dist = cv2.distanceTransform(unseen, cv2.DIST_L2, 3)
    beta = (1.0 - np.exp(-dist / max(1.0, fill_falloff * size))).astype(np.float32)
    filled = (1.0 - beta[..., None]) * filled + beta[..., None] * skin[None, None, :]
    out = alpha[..., None] * img_color + (1.0 - alpha[..., None]) * filled
    texture = np.clip(np.rint(out), 0, 255).astype(np.uint8)

    pvw = None
    if keep_view_weights:
        pvw = np.zeros((len(views), s2), np.float16)
        norm = np.where(seen, wsum, 1.0)
        for k, entry in enumerate(samples):
            if entry is not None:
                index, wk = entry[0], entry[1]
                pvw[k, raster.texels[index]] = (wk / norm[index]).astype(np.float16)
        pvw = pvw.reshape(len(views), size, size)
    return PhotoTexture(texture=texture, coverage=cov, per_view_weight=pvw, view_gains=gains)
