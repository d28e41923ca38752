"""The caricature texture's fusion (caricature_texture/graphcut.py, fuse.py; texture/poisson.py, fill.py, atlas.py) on small
real cases: the graph cut against brute force, the Poisson solve on known fields, fusing identical
views, a seam that moves to where two views agree, and a view set from one side filled from the
mirror side. Views are made with the engine's own rasterizer from a known texture (no mocks)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from magic_mirror_addon.camera import orbit_camera
from magic_mirror_addon.caricature_texture import graphcut as gc
from magic_mirror_addon.texture.atlas import mirror_texel_coords, texel_graph
from magic_mirror_addon.caricature_texture.fuse import fuse_views, view_directions
from magic_mirror_addon.texture.fill import TextureGeometry, face_texels
from magic_mirror_addon.texture.photo import UVViews, project_views, unwrap_views, uv_raster
from magic_mirror_addon.texture.poisson import poisson_integrate
from magic_mirror_addon.texture.raster import rasterize  # noqa: F401

from texture_helpers import cameras_for, render_view, symmetric_texture


def grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    idx = np.arange(h * w).reshape(h, w)
    edges = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1)])
    return idx, edges


@pytest.fixture(scope="module")
def head():
    from magic_mirror_addon.head import load_head

    return load_head()


# --------------------------------------------------------------------------------- graph cut ----

@pytest.mark.parametrize("n_labels", [2, 3])
def test_graph_cut_matches_brute_force(n_labels):
    """On 3 x 4 (two labels) or 3 x 3 texels (three) every labelling is enumerated: two labels give
    the global optimum (one cut); with three, alpha-expansion reached it on these cases."""
    rng = np.random.default_rng(n_labels)
    h, w = (3, 4) if n_labels == 2 else (3, 3)
    _, edges = grid(h, w)
    n = h * w
    for _ in range(4):
        data = rng.uniform(0, 2.4, (n, n_labels))
        data[rng.random((n, n_labels)) < 0.15] = gc.FORBIDDEN  # some views do not see some texels
        data[np.arange(n), rng.integers(0, n_labels, n)] = rng.uniform(0, 2.4, n)  # at least one allowed
        colors = rng.uniform(0, 1, (n_labels, n, 3)).astype(np.float32)
        labels = gc.alpha_expansion(data, edges, colors)
        energy = gc.labelling_energy(labels, data, edges, colors)
        best = min(gc.labelling_energy(np.array(c), data, edges, colors)
                   for c in itertools.product(range(n_labels), repeat=n))
        assert energy <= best + 1e-9
        assert (data[np.arange(n), labels] < gc.FORBIDDEN).all()


def test_data_term_is_eq_viewsimilarity():
    """2 - ||n - d|| x 1.2: 0 for a surface facing the camera (n = -d), 2.4 facing away."""
    d = np.array([[0.0, 1.0, 0.0]], np.float32)  # camera looking along +Y (Blender: at the face)
    normals = np.array([[0, -1, 0], [0, 1, 0], [1, 0, 0]], np.float32)
    cost = gc.view_similarity_cost(normals, d, np.ones((1, 3), bool))[:, 0]
    np.testing.assert_allclose(cost, [0.0, 2.4, 1.2 * (2 - np.sqrt(2))], atol=1e-6)


def test_seam_moves_to_where_views_agree():
    """Two views, the data term crossing over in the middle (column 30); their colours differ
    everywhere except columns 40-44. The view-similarity-only labelling cuts at 30 (a visible
    jump); the graph cut moves the seam into the band where the views agree."""
    h, w = 8, 60
    idx, edges = grid(h, w)
    col = np.tile(np.arange(w), h).astype(np.float64)
    data = np.stack([0.01 * col, 0.01 * (w - 1 - col)], 1)
    red, blue = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    colors = np.zeros((2, h * w, 3), np.float32)
    colors[0] = red
    colors[1] = np.where(((col >= 40) & (col <= 44))[:, None], red, blue)
    best_view = np.argmin(data, 1)
    labels = gc.alpha_expansion(data, edges, colors)
    for lab in (best_view, labels):
        assert (lab.reshape(h, w)[:, :5] == 0).all() and (lab.reshape(h, w)[:, -5:] == 1).all()

    def seam_columns(lab):
        g = lab.reshape(h, w)
        return np.unique(np.nonzero(g[:, 1:] != g[:, :-1])[1])

    assert set(seam_columns(best_view)) <= set(range(28, 32))
    assert set(seam_columns(labels)) <= set(range(40, 45))
    jump = lambda lab: gc.matching_cost(colors, edges, lab[edges[:, 0]], lab[edges[:, 1]]).sum()
    assert jump(labels) < 1e-6 < jump(best_view)


# ----------------------------------------------------------------------------------- Poisson ----

def _smooth_field(h, w):
    yy, xx = np.mgrid[0:h, 0:w] / max(h, w)
    return np.stack([100 + 60 * np.sin(3 * xx) * np.cos(2 * yy), 80 + 50 * xx * yy, 120 + 40 * np.cos(4 * yy)], -1)


def test_poisson_reproduces_a_smooth_field():
    """Sources that agree give back the field exactly; two sources offset by +-20 with a label
    boundary in the middle give the field up to a smooth offset: the 40-level jump of the
    composite is gone and the gradients are the field's."""
    h, w = 24, 40
    idx, edges = grid(h, w)
    field = _smooth_field(h, w).reshape(-1, 3)
    labels = (np.tile(np.arange(w), h) >= w // 2).astype(np.int64)
    same = poisson_integrate(np.stack([field, field]), np.ones((2, h * w), bool), labels, edges, screen=1e-3)
    np.testing.assert_allclose(same, field, atol=1e-6)

    sources = np.stack([field + 20.0, field - 20.0])
    out = poisson_integrate(sources, np.ones((2, h * w), bool), labels, edges, screen=1e-4)
    offset = (out - field).reshape(h, w, 3)
    composite = sources[labels, np.arange(h * w)].reshape(h, w, 3)
    boundary = (slice(None), slice(w // 2 - 1, w // 2 + 1))
    assert np.abs(np.diff(composite[boundary], axis=1)).max() > 39
    assert np.abs(np.diff(offset, axis=1)).max() < 1.5  # no jump, only a gentle ramp
    assert np.abs(np.diff(offset, axis=0)).max() < 1.5
    assert np.abs(offset).max() <= 20.0 + 1e-6


# -------------------------------------------------------------------------------- atlas data ----

def test_chart_seams_and_mirror(head):
    """The face-chart atlas has seams between its charts; every texel's mirror texel lies on a
    triangle, and mirroring twice returns (about) to the texel."""
    g = texel_graph(head.triangles, head.uv, head.triangle_uv, 256)
    assert len(g.seams) > 100 and (g.seams[:, 0] != g.seams[:, 1]).all()
    coords = mirror_texel_coords(head.vertices, head.triangles, head.uv, head.triangle_uv, head.mirror, 256)
    assert np.isfinite(coords).all(1).mean() > 0.99
    r = uv_raster(head.uv, head.triangle_uv, 256)
    col, row = r.texels % 256, r.texels // 256
    m = np.rint(coords).astype(np.int64)
    node = g.node[m[:, 1] * 256 + m[:, 0]]
    ok = node >= 0
    back = coords[node[ok]]
    dist = np.hypot(back[:, 0] - col[ok], back[:, 1] - row[ok])
    assert np.median(dist) < 1.0


# ---------------------------------------------------------------------------------- fusion ----

def test_identical_views_reproduce_the_view(head):
    """Five views that carry the same texture fuse back to that texture wherever a view sees it."""
    s = 256
    tex, r = symmetric_texture(head, s)
    covered = np.zeros(s * s, bool)
    covered[r.texels] = True
    quality = np.repeat(covered.reshape(1, s, s).astype(np.float32), 5, 0)
    views = UVViews(np.repeat(tex[None], 5, 0), quality, quality, np.ones((5, 3), np.float32))
    cams = cameras_for(head, [0, -30, 30, -15, 15])
    geo = TextureGeometry.from_head(head)
    out = fuse_views(views, view_directions(cams), geo)
    assert len(np.unique(out.labels[covered.reshape(s, s)])) >= 3  # the labelling really switches views
    diff = np.abs(out.texture.astype(int) - tex.astype(int))[covered.reshape(s, s)]
    assert diff.max() <= 1


def test_one_side_views_are_mirror_filled(head):
    """Views from the subject's left only: the right half of the face is filled from the left
    (mirror texels) and matches the symmetric truth far better than the skin-tone fill alone."""
    s = 256
    tex, r = symmetric_texture(head, s)
    cams = cameras_for(head, [45, 60])
    images = [render_view(head, head.vertices, tex, c) for c in cams]
    proj = project_views(head.vertices, head.triangles, head.uv, head.triangle_uv, cams, s)
    views = unwrap_views(proj, images, balance_exposure=False)
    dirs = view_directions(cams)
    with_mirror = fuse_views(views, dirs, TextureGeometry.from_head(head))
    plain = TextureGeometry.from_head(head)
    plain.mirror = None
    without = fuse_views(views, dirs, plain)
    face = face_texels(plain, s)
    unseen_face = face & ~with_mirror.seen & (with_mirror.labels >= 0)
    assert unseen_face.sum() > 0.2 * face.sum()  # a good part of the face is unseen
    err = lambda t: np.abs(t.astype(float) - tex.astype(float))[unseen_face].mean()
    assert err(with_mirror.texture) < 0.5 * err(without.texture)
    assert (with_mirror.labels[unseen_face] == len(cams)).mean() > 0.8  # filled from the mirror side


def test_two_grid_poisson_matches_the_direct_solve(head):
    """The Poisson correction solved from the half-size solution by conjugate gradients gives the
    texture of the direct sparse LU solve (within a fraction of a colour level on average)."""
    s = 256
    tex, _ = symmetric_texture(head, s)
    cams = cameras_for(head, [0, -35, 35])
    images = [render_view(head, head.vertices, tex, c) for c in cams]
    images[1] = np.clip(images[1].astype(int) + 40, 0, 255).astype(np.uint8)  # a view that disagrees: seams
    proj = project_views(head.vertices, head.triangles, head.uv, head.triangle_uv, cams, s)
    views = unwrap_views(proj, images, balance_exposure=False)
    geo = TextureGeometry.from_head(head)
    direct = fuse_views(views, view_directions(cams), geo, poisson_size=s, coarse_size=None)
    two_grid = fuse_views(views, view_directions(cams), geo, poisson_size=s, coarse_size=s // 2)
    plain = fuse_views(views, view_directions(cams), geo, poisson_size=s, poisson=False)
    cov = direct.labels >= 0
    d = np.abs(direct.texture.astype(float) - two_grid.texture.astype(float))[cov]
    moved = np.abs(direct.texture.astype(float) - plain.texture.astype(float))[cov]
    assert moved.mean() > 2.0  # the correction is real
    assert d.mean() < 0.1 * moved.mean() and d.mean() < 0.5


def test_one_sided_lit_views_mirror_within_1_5x_of_the_seen_half(head):
    """A one-sided set (camera 35 and 55 degrees to the subject's left) under a light from that
    side: the mirrored half of the face (fill label "mirror") matches the symmetric truth within
    1.5x of the seen half's error (the Poisson integration carries the lighting across the
    midline: no seam)."""
    from magic_mirror_addon.texture.photo import surface_samples, uv_raster

    s = 256
    tex, r = symmetric_texture(head, s)
    _, normals = surface_samples(uv_raster(head.uv, head.triangle_uv, s), head.vertices, head.triangles)
    light = np.array([0.7, -0.6, 0.4])
    light /= np.linalg.norm(light)
    shade = np.ones(s * s, np.float32)
    shade[r.texels] = 0.55 + 0.45 * np.clip(normals @ light, 0, 1)
    lit = np.clip(tex * shade.reshape(s, s, 1), 0, 255).astype(np.uint8)
    cams = cameras_for(head, [35, 55])
    images = [render_view(head, head.vertices, lit, c) for c in cams]
    proj = project_views(head.vertices, head.triangles, head.uv, head.triangle_uv, cams, s)
    views = unwrap_views(proj, images, balance_exposure=False)
    geo = TextureGeometry.from_head(head)
    fused = fuse_views(views, view_directions(cams), geo)
    face = face_texels(geo, s)
    seen, mirrored = face & fused.seen, face & (fused.labels == len(cams))
    assert mirrored.sum() > 0.2 * face.sum()
    err = lambda m: np.linalg.norm(fused.texture.astype(float) - tex.astype(float), axis=2)[m].mean()
    print(f"seen half {err(seen):.1f}, mirrored half {err(mirrored):.1f} (RGB error)")
    assert err(mirrored) <= 1.5 * err(seen), (err(mirrored), err(seen))
