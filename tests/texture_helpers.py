"""Small real inputs for the texture tests: views of a head rendered with the engine's own
rasterizer from a known texture, and an enrollment folder in the documented format made of them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from magic_mirror_addon.camera import orbit_camera
from magic_mirror_addon.texture.photo import uv_raster
from magic_mirror_addon.texture.raster import rasterize


def render_view(head, vertices, texture, camera):
    """The mesh with ``texture`` seen by ``camera`` (engine rasterizer, nearest texel), grey background."""
    pc = camera.to_camera(vertices.astype(np.float64))
    pix = pc @ camera.K.T
    pix = pix[:, :2] / pix[:, 2:3]
    r = rasterize(pix[head.triangles], camera.width, camera.height, depth=pc[:, 2][head.triangles],
                  barycentrics=True, cull_back_faces=True)
    img = np.full((camera.height, camera.width, 3), 128, np.uint8)
    hit = r.triangle >= 0
    t = r.triangle[hit]
    uv = np.einsum("mk,mkc->mc", r.barycentric[hit], head.uv[head.triangle_uv[t]])
    s = texture.shape[0]
    col = np.clip((uv[:, 0] * s).astype(int), 0, s - 1)
    row = np.clip(((1 - uv[:, 1]) * s).astype(int), 0, s - 1)
    img[hit] = texture[row, col]
    return img


def symmetric_texture(head, size):
    """A texture that is a function of |x| and z of the template's surface (left/right symmetric)."""
    from magic_mirror_addon.texture.photo import surface_samples

    r = uv_raster(head.uv, head.triangle_uv, size)
    p, _ = surface_samples(r, head.vertices, head.triangles)
    x, z = np.abs(p[:, 0]) * 100, p[:, 2] * 100  # cm
    c = np.stack([128 + 90 * np.sin(x * 1.3), 128 + 90 * np.cos(z * 1.1), 128 + 60 * np.sin(x + z)], 1)
    tex = np.full((size * size, 3), 128, np.uint8)
    tex[r.texels] = np.clip(c, 0, 255).astype(np.uint8)
    return tex.reshape(size, size, 3), r


def cameras_for(head, yaws, size=320):
    pivot = head.landmarks(head.vertices)[[33, 263]].mean(0) + np.array([0.0, 0.09, -0.02])
    return [orbit_camera(y, 0.0, 0.6, pivot, 1.4 * size, size, size) for y in yaws]


def make_enrollment(folder: Path, head, yaws=(0.0, -30.0, 30.0), size: int = 256) -> Path:
    """An enrollment folder (enrollment.npz, views/, photo and albedo textures, report.json) of the
    template head seen from ``yaws`` with the symmetric texture."""
    import cv2

    folder = Path(folder)
    (folder / "views").mkdir(parents=True)
    tex, _ = symmetric_texture(head, 256)
    cams = cameras_for(head, yaws, size)
    for k, c in enumerate(cams):
        cv2.imwrite(str(folder / "views" / f"view_{k:02d}.png"), cv2.cvtColor(render_view(head, head.vertices, tex, c),
                                                                            cv2.COLOR_RGB2BGR))
    n = len(cams)
    np.savez_compressed(
        folder / "enrollment.npz", neutral=head.vertices.astype(np.float32),
        expression_deltas=head.expression_deltas.astype(np.float32), expression_names=np.array(head.expression_names),
        identity=np.zeros(len(head.identity_sigma), np.float32),
        camera_K=np.stack([c.K for c in cams]), camera_R=np.stack([c.R for c in cams]),
        camera_t=np.stack([c.t for c in cams]), image_sizes=np.array([[size, size]] * n, np.int32),
        sh=np.zeros((n, 9, 3), np.float32))
    cv2.imwrite(str(folder / "photo_texture.png"), cv2.cvtColor(tex, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(folder / "albedo_texture.png"), cv2.cvtColor(tex, cv2.COLOR_RGB2BGR))
    (folder / "report.json").write_text(json.dumps({"views": [], "warnings": []}) + "\n")
    return folder
