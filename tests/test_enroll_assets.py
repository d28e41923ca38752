"""Engine tests of the enrollment assets: Laplacian deformation, deformation transfer, SH lighting,
the rasterizer and the multi-view photo bake. Pure numpy meshes (no bpy); the photo tests render
their views by analytic ray tracing of spheres, independent of the rasterizer under test."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scipy.sparse as sp

from magic_mirror_addon.camera import orbit_camera
from magic_mirror_addon.enroll.blendshapes import deformation_gradients, transfer_expressions
from magic_mirror_addon.mesh import (
    LaplacianDeformer,
    connected_components,
    cotangent_laplacian,
    face_normals,
    gradient_operator,
    vertex_normals,
)
from magic_mirror_addon.texture.photo import bake_photo_texture, push_pull_fill
from magic_mirror_addon.texture.raster import rasterize
from magic_mirror_addon.texture.sh import fit_sh_lighting, sh_basis, shade


# ----------------------------------------------------------------------------------------------
# Test meshes
def uv_sphere(n: int = 24, m: int = 48, radius: float = 0.1, center=(0.0, 0.0, 0.0),
              uv_rect=(0.0, 0.0, 1.0, 1.0)):
    """Latitude-longitude sphere, outward (counter-clockwise) triangles, UVs (seam and poles
    duplicated) mapped into uv_rect = (u0, v0, u1, v1). Returns vertices, triangles, uv, triangle_uv."""
    theta = np.linspace(0.0, np.pi, n + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, m + 1)
    ring = [[0.0, 0.0, radius]]
    for t in theta[1:-1]:
        for p in phi[:-1]:
            ring.append([radius * np.sin(t) * np.cos(p), radius * np.sin(t) * np.sin(p), radius * np.cos(t)])
    ring.append([0.0, 0.0, -radius])
    vertices = np.asarray(ring) + np.asarray(center)
    u0, v0, u1, v1 = uv_rect
    uu, vv = np.meshgrid(phi / (2 * np.pi), 1.0 - theta / np.pi)
    uv = np.stack([u0 + (u1 - u0) * uu.ravel(), v0 + (v1 - v0) * vv.ravel()], axis=1)

    def vid(i, j):
        return 0 if i == 0 else len(vertices) - 1 if i == n else 1 + (i - 1) * m + (j % m)

    tri, tuv = [], []
    for i in range(n):
        for j in range(m):
            a, b, c, d = (i, j), (i, j + 1), (i + 1, j), (i + 1, j + 1)
            for q in ((a, c, b), (b, c, d)):
                ids = [vid(*x) for x in q]
                if len(set(ids)) == 3:
                    tri.append(ids)
                    tuv.append([x[0] * (m + 1) + x[1] for x in q])
    return vertices.astype(np.float32), np.asarray(tri), uv.astype(np.float32), np.asarray(tuv)


def bumpy_sphere_with_cap_expressions(n=20, m=40):
    """A sphere (radius 0.1) plus a separate small sphere, and three 'expressions': a local bump,
    a twist of the upper cap, the small sphere translated (plus the bump)."""
    v1, t1, _, _ = uv_sphere(n, m, 0.1)
    v2, t2, _, _ = uv_sphere(8, 16, 0.02, center=(0.0, -0.15, 0.0))
    v = np.concatenate([v1, v2]).astype(np.float64)
    tri = np.concatenate([t1, t2 + len(v1)])
    big = np.arange(len(v)) < len(v1)
    deltas = np.zeros((3, len(v), 3))
    bump = np.exp(-((v[:, 1] + 0.1) ** 2 + v[:, 0] ** 2 + v[:, 2] ** 2) / 0.03 ** 2) * big
    bump[bump < 1e-3] = 0.0  # compact support: the back of the sphere stays exactly still
    deltas[0, :, 1] = -0.01 * bump
    angle = 0.3 * np.clip((v[:, 2] - 0.05) / 0.05, 0.0, 1.0) * big
    x, y = v[:, 0], v[:, 1]
    deltas[1, :, 0] = x * np.cos(angle) - y * np.sin(angle) - x
    deltas[1, :, 1] = x * np.sin(angle) + y * np.cos(angle) - y
    deltas[2, ~big, 2] = 0.01
    deltas[2, :, 1] += -0.005 * bump
    return v, tri, deltas


# ----------------------------------------------------------------------------------------------
# mesh / Laplacian
def test_cotangent_laplacian_is_the_dirichlet_form_of_the_gradient_operator():
    v, tri, _, _ = uv_sphere(16, 32)
    lap = cotangent_laplacian(v, tri)
    grad, area = gradient_operator(v, tri)
    dirichlet = grad.T @ sp.diags(np.repeat(area, 3)) @ grad
    assert abs(lap - dirichlet).max() < 1e-10 * abs(lap).max()
    assert abs(lap - lap.T).max() == 0
    assert np.abs(np.asarray(lap.sum(axis=1))).max() < 1e-10  # constants are in the null space
    assert np.isclose(area.sum(), 4 * np.pi * 0.1 ** 2, rtol=0.02)
    # The Jacobian of the identity map is the projector onto each triangle's plane.
    jac = (grad @ v.astype(np.float64)).reshape(-1, 3, 3)
    n = face_normals(v, tri)
    assert np.abs(jac - (np.eye(3) - n[:, :, None] * n[:, None, :])).max() < 1e-9
    # Outward normals on a sphere; scale invariance of the (dimensionless) Laplacian.
    assert (np.einsum("vd,vd->v", vertex_normals(v, tri), v) > 0).all()
    assert abs(cotangent_laplacian(3.0 * v, tri) - lap).max() < 1e-5 * abs(lap).max()  # float32 input


def test_laplacian_deformer_rest_shape_handles_and_smoothness():
    v, tri, _, _ = uv_sphere(20, 40)
    v = v.astype(np.float64)
    top, bottom = np.flatnonzero(v[:, 2] > 0.08), np.flatnonzero(v[:, 2] < -0.08)
    handles = np.concatenate([top, bottom])
    deformer = LaplacianDeformer(v, tri, handles, handle_weight=1e4)
    # Handles at rest: the rest shape comes back.
    assert np.abs(deformer.solve(v[handles]) - v).max() < 1e-9
    # Translating every handle translates the whole mesh (L x is translation invariant).
    shift = np.array([0.01, -0.02, 0.03])
    assert np.abs(deformer.solve(v[handles] + shift) - (v + shift)).max() < 1e-8
    # Lift the top cap by 2 cm with the bottom fixed: handles reached, the rest stretches smoothly.
    target = v[handles].copy()
    target[: len(top), 2] += 0.02
    x = deformer.solve(target)
    assert np.abs(x[handles] - target).max() < 1e-4
    d = x - v
    free = np.setdiff1d(np.arange(len(v)), handles)
    assert d[free, 2].min() > -0.002 and d[free, 2].max() < 0.022
    # Equator vertices move about half way, all by nearly the same amount (symmetry + smoothness).
    equator = np.flatnonzero(np.abs(v[:, 2]) < 0.005)
    assert 0.005 < d[equator, 2].mean() < 0.015 and d[equator, 2].std() < 1e-4
    # It is the minimiser: perturbing the free vertices raises the energy.
    lap = deformer.laplacian
    w = np.full(len(handles), 1e4)

    def energy(xx):
        return (np.sum((lap @ (xx - v)) ** 2) + np.sum(w[:, None] * (xx[handles] - target) ** 2))

    rng = np.random.default_rng(0)
    e0 = energy(x)
    for _ in range(3):
        y = x.copy()
        y[free] += 1e-4 * rng.standard_normal((len(free), 3))
        assert energy(y) > e0
    # float32 in, float32 out; wrong shapes are refused.
    assert LaplacianDeformer(v.astype(np.float32), tri, handles).solve(v[handles]).dtype == np.float32
    with pytest.raises(ValueError):
        deformer.solve(target[:-1])
    with pytest.raises(ValueError):
        LaplacianDeformer(v, tri, [len(v)])


# ----------------------------------------------------------------------------------------------
# deformation transfer
def test_deformation_transfer_onto_the_source_reproduces_its_deltas():
    v, tri, deltas = bumpy_sphere_with_cap_expressions()
    assert connected_components(tri, len(v))[0] == 2
    out = transfer_expressions(v, deltas, v, tri)
    assert out.shape == deltas.shape and out.dtype == np.float32
    # Includes the rigid translation of the separate small sphere (expression 2).
    assert np.abs(out - deltas).max() < 1e-6  # metres; the deltas are ~1 cm
    # Deformation gradients: identity for the rest, rotation for the twisted cap.
    s = deformation_gradients(v, v + deltas[1], tri)
    top = v[tri].mean(1)[:, 2] > 0.099
    assert np.allclose(s[~top & (v[tri].mean(1)[:, 2] < 0.0)], np.eye(3), atol=1e-9)
    r = s[top]
    assert np.allclose(r @ r.transpose(0, 2, 1), np.eye(3), atol=1e-2)


@pytest.mark.parametrize("localized,delta_prior", [(True, 0.01), (True, 0.0), (False, 0.0)])
def test_deformation_transfer_onto_a_scaled_and_a_reshaped_neutral(localized, delta_prior):
    v, tri, deltas = bumpy_sphere_with_cap_expressions()
    kw = dict(localized=localized, delta_prior=delta_prior)
    out = transfer_expressions(v, deltas, 1.3 * v, tri, **kw)
    assert np.abs(out - 1.3 * deltas).max() < 1e-6  # uniform scale: scaled copies
    # A different "identity": the sphere stretched 20% wide and squashed 10% in height.
    target = v * np.array([1.2, 1.0, 0.9])
    out = transfer_expressions(v, deltas, target, tri, **kw)
    static = np.abs(deltas).max(axis=(0, 2)) == 0
    assert static.sum() > 100 and np.all(out[:, static] == 0)  # unmoved vertices stay exactly put
    for e in range(3):
        moved = np.linalg.norm(deltas[e], axis=1) > 1e-3
        cos = np.sum(out[e][moved] * deltas[e][moved], 1) / (
            np.linalg.norm(out[e][moved], axis=1) * np.linalg.norm(deltas[e][moved], axis=1))
        ratio = np.linalg.norm(out[e][moved]) / np.linalg.norm(deltas[e][moved])
        assert np.median(cos) > 0.95 and 0.8 < ratio < 1.25, (e, np.median(cos), ratio)
    # Where the source bump leaves the sphere alone, the transferred bump is zero too (exactly,
    # when localized; the global solve spreads a little of its residual there).
    untouched = (np.abs(deltas[0]).max(1) == 0) & ~static
    leak = np.abs(out[0][untouched]).max() / np.abs(deltas[0]).max()
    assert leak == 0 if localized else leak < 0.05
    # The twist transfers as a twist: the cap's top vertices rotate about z, z unchanged.
    assert np.abs(out[1][:, 2]).max() < 0.1 * np.abs(out[1]).max()
    # The rigidly translated small sphere follows (through the pull toward the source delta).
    small = np.arange(len(v)) >= len(v) - len(uv_sphere(8, 16)[0])
    assert np.allclose(out[2][small, 2], 0.01, atol=2e-3)


def test_deformation_transfer_checks_its_inputs():
    v, tri, deltas = bumpy_sphere_with_cap_expressions()
    with pytest.raises(ValueError):
        transfer_expressions(v, deltas[:, :-1], v, tri)
    with pytest.raises(ValueError):
        transfer_expressions(v, deltas, v[:-1], tri)
    assert transfer_expressions(v, deltas[:0], v, tri).shape == (0, len(v), 3)


# ----------------------------------------------------------------------------------------------
# SH lighting (eq:rendering)
def _fibonacci_sphere(n):
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5 ** 0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def test_sh_basis_is_orthonormal_and_fit_recovers_known_lighting():
    n = _fibonacci_sphere(4000)
    b = sh_basis(n)
    assert b.shape == (4000, 9)
    gram = b.T @ b * (4 * np.pi / len(n))
    assert np.abs(gram - np.eye(9)).max() < 2e-3
    assert np.allclose(sh_basis(3 * n), b)  # normals are normalised
    rng = np.random.default_rng(1)
    sh = rng.normal(size=(9, 3)) * 0.3
    sh[0] += 2.0
    albedo = rng.uniform(0.2, 0.9, size=(len(n), 3))
    observed = shade(albedo, n, sh)
    assert np.allclose(fit_sh_lighting(observed, albedo, n), sh, atol=1e-5)
    # The paper's form: grey albedo rho_i (N,) and one coefficient vector.
    rho = albedo[:, 0]
    assert np.allclose(shade(rho, n, sh[:, 0])[:, 1], rho * (b @ sh[:, 0]))
    # A face seen from the front: a hemisphere of normals, noise; still close.
    front = n[n[:, 1] < 0.2]
    obs = shade(0.6, front, sh) + rng.normal(scale=0.01, size=(len(front), 3))
    fit = fit_sh_lighting(obs, 0.6, front)
    assert np.abs(shade(0.6, front, fit) - shade(0.6, front, sh)).max() < 0.05
    weights = np.ones(len(front))
    weights[:10] = 0.0
    obs[:10] = 1e3  # outliers given zero weight do not matter
    assert np.abs(fit_sh_lighting(obs, 0.6, front, weights=weights) - fit).max() < 0.05
    with pytest.raises(ValueError):
        fit_sh_lighting(observed[:, :2], albedo, n)


# ----------------------------------------------------------------------------------------------
# rasterizer
def test_rasterizer_covers_triangles_and_keeps_the_nearest():
    # Two overlapping triangles, the second nearer on its left half only (they intersect).
    corners = np.array([[[10, 10], [90, 10], [10, 90]], [[20, 20], [95, 25], [25, 95]]], float)
    depth = np.array([[1.0, 1.0, 1.0], [0.5, 2.0, 0.5]])
    r = rasterize(corners, 100, 100, depth=depth, perspective=False)
    area = (r.triangle >= 0).sum()
    assert abs((r.triangle == 0).sum() + (r.triangle == 1).sum() - area) == 0
    assert r.triangle[15, 15] == 0 and r.triangle[30, 30] == 1  # near corner of triangle 1 wins
    assert np.isclose(r.depth[15, 15], 1.0)
    solo = rasterize(corners[:1], 100, 100)
    assert abs((solo.triangle == 0).sum() - 0.5 * 81 * 81) < 81 + 2  # pixel centres inside
    assert np.allclose(solo.barycentric[10, 10], [1, 0, 0], atol=1e-6)
    depth_only = rasterize(corners, 100, 100, depth=depth, perspective=False, barycentrics=False, ids=False)
    assert np.array_equal(depth_only.depth, r.depth)
    # Back-face culling: reversed winding (positive area on screen, y down) is dropped.
    flipped = corners[:, [0, 2, 1]]
    assert (rasterize(flipped, 100, 100, depth=depth, cull_back_faces=True).triangle >= 0).sum() == area
    assert (rasterize(corners, 100, 100, depth=depth, cull_back_faces=True).triangle >= 0).sum() == 0


# ----------------------------------------------------------------------------------------------
# photo texture
def _atlas(size):
    """Known texture: left half a smooth colour field with a coarse checker (the big sphere),
    right half pure red (the occluder)."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    checker = ((xx // (size // 16) + yy // (size // 16)) % 2) * 60
    tex = np.stack([60 + 120 * xx / size + checker, 40 + 160 * yy / size, 200 - checker * 2], -1)
    tex[:, size // 2:] = [230, 20, 20]
    return np.clip(tex, 0, 255).astype(np.uint8)


def _ray_trace(spheres, tex, cam):
    """Analytic render of textured spheres [(center, radius, uv_rect)] with the lat-long mapping of
    uv_sphere, nearest hit, nearest-texel lookup. Black background."""
    h, w = cam.height, cam.width
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    rays_cam = np.stack([(xs - cam.K[0, 2]) / cam.K[0, 0], (ys - cam.K[1, 2]) / cam.K[1, 1], np.ones_like(xs)], -1)
    rays = rays_cam.reshape(-1, 3) @ cam.R  # camera -> world directions
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    origin = cam.center
    best_t = np.full(len(rays), np.inf)
    color = np.zeros((len(rays), 3), np.uint8)
    s = tex.shape[0]
    for center, radius, (u0, v0, u1, v1) in spheres:
        oc = origin - np.asarray(center)
        bq = rays @ oc
        disc = bq ** 2 - (oc @ oc - radius ** 2)
        t = np.where(disc > 0, -bq - np.sqrt(np.maximum(disc, 0)), np.inf)
        hit = (t > 0) & (t < best_t)
        p = origin + t[hit, None] * rays[hit] - np.asarray(center)
        theta = np.arccos(np.clip(p[:, 2] / radius, -1, 1))
        phi = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * np.pi)
        u = u0 + (u1 - u0) * phi / (2 * np.pi)
        v = v0 + (v1 - v0) * (1 - theta / np.pi)
        col = np.clip((u * s).astype(int), 0, s - 1)
        row = np.clip(((1 - v) * s).astype(int), 0, s - 1)
        color[hit] = tex[row, col]
        best_t[hit] = t[hit]
    return color.reshape(h, w, 3)


@pytest.fixture(scope="module")
def occluded_scene():
    size = 256
    tex = _atlas(size)
    big = ((0.0, 0.0, 0.0), 0.1, (0.0, 0.0, 0.5, 1.0))
    small = ((0.0, -0.2, 0.0), 0.03, (0.5, 0.0, 1.0, 1.0))
    v1, t1, uv1, tu1 = uv_sphere(32, 64, big[1], big[0], big[2])
    v2, t2, uv2, tu2 = uv_sphere(10, 20, small[1], small[0], small[2])
    vertices = np.concatenate([v1, v2])
    triangles = np.concatenate([t1, t2 + len(v1)])
    uv = np.concatenate([uv1, uv2])
    triangle_uv = np.concatenate([tu1, tu2 + len(uv1)])
    cams = [orbit_camera(yaw, pitch, 0.6, np.zeros(3), 700.0, 240, 200)
            for yaw, pitch in [(0, 0), (50, 0), (-50, 0), (0, 45)]]
    images = [_ray_trace([big, small], tex, c) for c in cams]
    return dict(tex=tex, size=size, mesh=(vertices, triangles, uv, triangle_uv), cams=cams, images=images,
                big_texels=np.s_[:, : size // 2])


def test_photo_bake_recovers_the_known_texture(occluded_scene):
    sc = occluded_scene
    vertices, triangles, uv, triangle_uv = sc["mesh"]
    result = bake_photo_texture(vertices, triangles, uv, triangle_uv, list(zip(sc["images"], sc["cams"])),
                                size=sc["size"])
    s = sc["size"]
    assert result.texture.shape == (s, s, 3) and result.texture.dtype == np.uint8
    assert result.coverage.shape == (s, s) and result.coverage.dtype == np.float32
    assert 0.0 <= result.coverage.min() and result.coverage.max() <= 1.0
    assert result.per_view_weight.shape == (4, s, s) and result.per_view_weight.dtype == np.float16
    seen = result.coverage > 0
    total = result.per_view_weight.astype(np.float32).sum(0)
    assert np.abs(total[seen] - 1).max() < 5e-3 and np.all(total[~seen] == 0)
    # Well-seen texels of the big sphere match the known texture. Resampling blurs the checker's
    # edges by about a texel, so the percentile is taken 2 texels away from them.
    truth = sc["tex"].astype(float)
    edge = np.zeros((s, s), bool)
    for axis in (0, 1):
        step = np.abs(np.diff(truth, axis=axis)).max(2) > 8
        edge |= np.pad(step, [(0, 1), (0, 0)] if axis == 0 else [(0, 0), (0, 1)])
    near_edge = cv2.dilate(edge.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    good = (result.coverage > 0.3) & ~near_edge
    good[:, s // 2 - 2:] = False  # the big sphere's half of the atlas, without its seam texels
    good[:, :2] = False
    err = np.abs(result.texture.astype(float) - truth)[good]
    assert good.sum() > 0.15 * s * s / 2
    assert np.median(err) < 2.0 and np.percentile(err, 95) < 6.0, (np.median(err), np.percentile(err, 95))


def test_photo_bake_does_not_take_colours_from_an_occluding_view(occluded_scene):
    sc = occluded_scene
    vertices, triangles, uv, triangle_uv = sc["mesh"]
    s = sc["size"]
    tex = sc["tex"]
    # The small red sphere hides the centre of the big one in the front view (view 0) only.
    # Front view alone: the hidden texels are not seen (filled), never red.
    front_only = bake_photo_texture(vertices, triangles, uv, triangle_uv, [(sc["images"][0], sc["cams"][0])], size=s)
    # Texels of the big sphere facing the front camera (lat-long: phi = 270 deg -> u = 0.375).
    u = (np.arange(s) + 0.5) / s
    v = 1 - (np.arange(s) + 0.5) / s
    phi = 2 * np.pi * u / 0.5
    theta = np.pi * (1 - v)
    P = np.stack(np.broadcast_arrays(np.sin(theta)[:, None] * np.cos(phi)[None, :],
                                     np.sin(theta)[:, None] * np.sin(phi)[None, :],
                                     np.cos(theta)[:, None]), -1) * 0.1
    behind = (np.hypot(P[..., 0], P[..., 2]) < 0.025) & (P[..., 1] < 0) & (u[None, :] < 0.5)
    assert behind.sum() > 20
    reds = lambda img: (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)
    assert not reds(front_only.texture)[behind].any()
    assert (front_only.coverage[behind] == 0).mean() > 0.9
    # With the side views the hidden texels get the right colours from them.
    both = bake_photo_texture(vertices, triangles, uv, triangle_uv, list(zip(sc["images"], sc["cams"])), size=s)
    assert not reds(both.texture)[behind].any()
    assert (both.coverage[behind] > 0).mean() > 0.9
    assert (both.per_view_weight[0][behind] == 0).all()
    err = np.abs(both.texture[behind].astype(float) - tex[behind])
    assert np.median(err) < 4.0
    # The occluder itself (right half of the atlas) is red where it is seen.
    occ_seen = both.coverage[:, s // 2:] > 0.3
    assert reds(both.texture[:, s // 2:])[occ_seen].mean() > 0.95


def test_photo_bake_fills_unseen_texels_smoothly(occluded_scene):
    sc = occluded_scene
    vertices, triangles, uv, triangle_uv = sc["mesh"]
    s = sc["size"]
    result = bake_photo_texture(vertices, triangles, uv, triangle_uv, [(sc["images"][0], sc["cams"][0])], size=s)
    unseen = result.coverage == 0
    assert unseen[:, : s // 2].mean() > 0.4  # one view sees well under half of the sphere
    tex = result.texture.astype(float)
    # No holes: nothing black, and the fill has no edges (small gradients inside unseen areas).
    assert tex[unseen].sum(1).min() > 60
    gy, gx = np.gradient(tex.mean(2))
    inner = unseen & np.roll(unseen, 3, 0) & np.roll(unseen, -3, 0) & np.roll(unseen, 3, 1) & np.roll(unseen, -3, 1)
    assert np.percentile(np.hypot(gx, gy)[inner], 99) < 4.0
    # Far from any observation it tends to the median colour of the seen texels.
    seen_median = np.median(tex[result.coverage > 0.5], axis=0)
    far = np.zeros_like(unseen)
    far[s // 4: 3 * s // 4, int(0.1 * s): int(0.15 * s)] = True  # the back of the sphere (phi 72-108 deg)
    far &= unseen
    assert np.abs(tex[far].mean(0) - seen_median).max() < 25


def test_push_pull_fill_keeps_data_and_interpolates_holes():
    img = np.zeros((64, 64, 3), np.float32)
    img[:, :32] = [100, 0, 0]
    img[:, 32:] = [0, 0, 100]
    w = np.ones((64, 64), np.float32)
    w[20:44, 20:44] = 0
    out = push_pull_fill(img, w)
    assert np.array_equal(out[w == 1], img[w == 1])
    mid = out[32, 20:44, 0]
    assert np.all(np.diff(mid) <= 1e-3) and mid[0] > mid[-1]  # red fades toward the blue side


def test_photo_bake_rejects_bad_views(occluded_scene):
    vertices, triangles, uv, triangle_uv = occluded_scene["mesh"]
    cam = occluded_scene["cams"][0]
    with pytest.raises(ValueError, match="at least one view"):
        bake_photo_texture(vertices, triangles, uv, triangle_uv, [], size=64)
    with pytest.raises(ValueError, match="RGB uint8"):
        bake_photo_texture(vertices, triangles, uv, triangle_uv, [(np.zeros((200, 240), np.uint8), cam)], size=64)
    with pytest.raises(ValueError, match="differs from its camera"):
        bake_photo_texture(vertices, triangles, uv, triangle_uv, [(np.zeros((100, 240, 3), np.uint8), cam)], size=64)


# ----------------------------------------------------------------------------------------------
# on the template head (models/head/head.npz)
@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head

    return load_head()


def test_deformation_transfer_on_the_template_head(head):
    src = head.vertices
    deltas = head.expression_deltas
    assert np.abs(transfer_expressions(src, deltas, src, head.triangles) - deltas).max() < 1e-6
    # A person: an identity sampled from the model's prior (1.5 sigma: clearly someone else).
    rng = np.random.default_rng(5)
    target = head.shape(identity=head.sample_identity(rng, scale=1.5))
    out = transfer_expressions(src, deltas, target, head.triangles)
    assert out.shape == deltas.shape and np.isfinite(out).all()
    for e, name in enumerate(head.expression_names):
        still = np.abs(deltas[e]).max(1) <= 1e-7
        assert np.all(out[e][still] == 0), name  # nothing moves that the template keeps still
        norm = np.linalg.norm(deltas[e], axis=1)
        main = norm > 0.3 * norm.max()
        got = out[e][main]
        cos = np.sum(got * deltas[e][main], 1) / (np.linalg.norm(got, axis=1) * norm[main] + 1e-12)
        ratio = np.linalg.norm(got, axis=1).mean() / norm[main].mean()
        assert np.median(cos) > 0.97 and 0.7 < ratio < 1.3, (name, np.median(cos), ratio)
    # jawOpen still opens the jaw by about as much on this person.
    jaw = head.expression_names.index("jawOpen")
    assert 0.8 < out[jaw][:, 2].min() / deltas[jaw][:, 2].min() < 1.25


def _render_uv_texture(vertices, triangles, uv, triangle_uv, texture, cam):
    """Render a UV-textured mesh with the z-buffer rasterizer (perspective-correct UVs, bilinear)."""
    pc = cam.to_camera(np.asarray(vertices, np.float64))
    z = pc[:, 2]
    px = pc @ cam.K.T
    px = px[:, :2] / z[:, None]
    r = rasterize(px[triangles], cam.width, cam.height, depth=z[triangles])
    hit = r.triangle >= 0
    t = r.triangle[hit]
    b = r.barycentric[hit].astype(np.float64) / z[triangles[t]]
    b /= b.sum(1, keepdims=True)
    u = np.einsum("nk,nkd->nd", b, uv[triangle_uv[t]])
    s = texture.shape[0]
    mx = (u[:, 0] * s - 0.5).astype(np.float32)[None]
    my = ((1 - u[:, 1]) * s - 0.5).astype(np.float32)[None]
    k = int(np.ceil(np.sqrt(mx.size)))
    pad = k * k - mx.size
    mx = np.pad(mx.ravel(), (0, pad)).reshape(k, k)
    my = np.pad(my.ravel(), (0, pad)).reshape(k, k)
    colors = cv2.remap(texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)[: hit.sum()]
    img = np.full((cam.height, cam.width, 3), 40, np.uint8)
    img[hit] = colors
    return img


def test_photo_bake_on_the_template_head(head):
    size = 512
    yy, xx = np.mgrid[0:size, 0:size]
    # Smooth ramps plus a ~25-texel wave: detail the bake must put back in the right place.
    smooth = np.stack([80 + 120 * xx / size, 60 + 150 * yy / size, 140 + 60 * np.sin(xx / 4.0) * np.cos(yy / 5.0)], -1)
    texture = np.clip(smooth, 0, 255).astype(np.uint8)
    v = head.vertices
    pivot = v[head.groups["face"]].mean(0)
    cams = [orbit_camera(yaw, 0.0, 0.6, pivot, 900.0, 400, 400) for yaw in (0, -40, 40)]
    images = [_render_uv_texture(v, head.triangles, head.uv, head.triangle_uv, texture, c) for c in cams]
    result = bake_photo_texture(v, head.triangles, head.uv, head.triangle_uv, list(zip(images, cams)), size=size)
    from magic_mirror_addon.texture.photo import uv_raster

    raster = uv_raster(head.uv, head.triangle_uv, size)
    face_texel = np.zeros(size * size, bool)
    face_texel[raster.texels] = head.groups["face"][head.triangles[raster.triangle]].all(1)
    face_texel = face_texel.reshape(size, size)
    good = face_texel & (result.coverage > 0.3)
    assert good.sum() > 0.6 * face_texel.sum()  # three views see most of the face well
    err = np.abs(result.texture.astype(float) - texture)[good]
    assert np.median(err) < 2.0 and np.percentile(err, 95) < 8.0, (np.median(err), np.percentile(err, 95))
    # The same photos with cameras 1 cm off (a bad calibration): clearly wrong colours.
    from magic_mirror_addon.camera import Camera

    off = [Camera(c.K, c.R, c.t + np.array([0.01, 0.0, 0.0]), c.width, c.height) for c in cams]
    wrong = bake_photo_texture(v, head.triangles, head.uv, head.triangle_uv, list(zip(images, off)), size=size)
    wave_err = np.abs(wrong.texture[..., 2].astype(float) - texture[..., 2])[good]
    assert np.median(wave_err) > 10 > np.median(np.abs(result.texture[..., 2].astype(float) - texture[..., 2])[good])
    # The back of the head is not seen from these views and is filled (no holes, no black).
    raster_mask = np.isin(np.arange(size * size), raster.texels).reshape(size, size)
    unseen = (result.coverage == 0) & raster_mask
    assert unseen.sum() > 0.1 * raster_mask.sum() and result.texture[unseen].sum(1).min() > 100


def test_photo_bake_balances_the_exposure_of_the_views(occluded_scene):
    sc = occluded_scene
    vertices, triangles, uv, triangle_uv = sc["mesh"]
    s = sc["size"]
    same = bake_photo_texture(vertices, triangles, uv, triangle_uv, list(zip(sc["images"], sc["cams"])), size=s)
    assert np.abs(same.view_gains - 1).max() < 0.03  # one exposure: nothing to correct
    # View 1 shot 30% darker (another exposure): its gain makes up for it relative to the others.
    images = list(sc["images"])
    images[1] = (images[1].astype(np.float32) * 0.7).astype(np.uint8)
    views = list(zip(images, sc["cams"]))
    balanced = bake_photo_texture(vertices, triangles, uv, triangle_uv, views, size=s)
    plain = bake_photo_texture(vertices, triangles, uv, triangle_uv, views, size=s, balance_exposure=False)
    others = np.delete(balanced.view_gains, 1, axis=0).mean(0)
    assert np.allclose(balanced.view_gains[1] / others, 1 / 0.7, rtol=0.06), balanced.view_gains
    assert np.allclose(plain.view_gains, 1)
    # Where view 1 dominates, the balanced texture keeps the true colours, the plain one is dark.
    region = (balanced.per_view_weight[1].astype(np.float32) > 0.6) & (balanced.coverage > 0.3)
    truth = sc["tex"].astype(float)
    err_bal = np.abs(balanced.texture[region].astype(float) - truth[region]).mean()
    err_plain = np.abs(plain.texture[region].astype(float) - truth[region]).mean()
    assert region.sum() > 500 and err_bal < 0.5 * err_plain, (err_bal, err_plain)


def test_views_unwrapped_into_the_atlas_agree_with_the_bake(occluded_scene):
    from magic_mirror_addon.texture.photo import project_views_to_uv

    sc = occluded_scene
    vertices, triangles, uv, triangle_uv = sc["mesh"]
    views = list(zip(sc["images"], sc["cams"]))
    unwrapped = project_views_to_uv(vertices, triangles, uv, triangle_uv, views, size=sc["size"])
    baked = bake_photo_texture(vertices, triangles, uv, triangle_uv, views, size=sc["size"])
    w = unwrapped.weights
    assert unwrapped.images.shape == (4, sc["size"], sc["size"], 3) and np.all(unwrapped.images[w == 0] == 0)
    total = w.sum(0)
    good = baked.coverage > 0.3
    mean = (w[..., None] * unwrapped.images.astype(np.float32)).sum(0)[good] / total[good, None]
    assert np.abs(mean - baked.texture[good]).max() <= 1.5  # the bake is their weighted mean
    assert np.allclose(w / np.where(total > 0, total, 1), baked.per_view_weight.astype(np.float32), atol=2e-3)
    # Each view alone is right where it sees the sphere well (the red occluder hides view 0's centre).
    truth = sc["tex"].astype(float)
    for k in range(4):
        seen = unwrapped.quality[k] > 0.5
        seen[:, sc["size"] // 2 - 2:] = False
        assert np.median(np.abs(unwrapped.images[k][seen].astype(float) - truth[seen])) < 3
