"""``bench enroll_assets``: speed of the enrollment's asset steps on the template head.

Photo bake (5 views of 1024 x 1024 into a 1024 texture), deformation transfer of the 46
expressions onto a sampled identity (localized and global solves), Laplacian deformer factorization
and solve. Images are synthetic (the bake's cost does not depend on their content); cameras orbit
the head like the enrollment bench's views. Medians of ``--frames`` runs (default 3), one core.
"""

from __future__ import annotations

import time

import numpy as np

from . import Row


def _median_time(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def run(args) -> list[Row]:
    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_addon.enroll.blendshapes import transfer_expressions
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.mesh.laplacian import LaplacianDeformer
    from magic_mirror_addon.texture import photo

    runs = args.frames or 3
    head = load_head()
    rng = np.random.default_rng(0)
    neutral = head.shape(identity=head.sample_identity(rng))
    pivot = neutral[head.groups["face"]].mean(0)
    cams = [orbit_camera(yaw, pitch, 0.55, pivot, 1400.0, 1024, 1024)
            for yaw, pitch in [(0, 0), (-35, 0), (35, 0), (0, 20), (0, -15)]]
    images = [rng.integers(0, 256, (1024, 1024, 3), dtype=np.uint8) for _ in cams]
    views = list(zip(images, cams))
    rows: list[Row] = []

    photo._UV_CACHE.clear()
    start = time.perf_counter()
    photo.uv_raster(head.uv, head.triangle_uv, 1024)
    rows.append(Row("uv_raster_s_1024", time.perf_counter() - start, "s", "once per head model and size (cached)"))
    bake = _median_time(lambda: photo.bake_photo_texture(neutral, head.triangles, head.uv, head.triangle_uv, views,
                                                         size=1024), runs)
    rows.append(Row("bake_photo_texture_s_5views_1024", bake, "s", "brief: well under 3 s (5 x 1024^2 photos -> 1024)"))
    one = _median_time(lambda: photo.bake_photo_texture(neutral, head.triangles, head.uv, head.triangle_uv, views[:1],
                                                        size=1024), runs)
    rows.append(Row("bake_photo_texture_s_1view_1024", one, "s", "per-view cost ~ (5 views - 1 view) / 4"))

    for localized in (True, False):
        t = _median_time(lambda: transfer_expressions(head.vertices, head.expression_deltas, neutral, head.triangles,
                                                      localized=localized), runs)
        name = "localized" if localized else "global"
        ref = ("46 supports, one factorization each (default)" if localized
               else "one factorization, 46 x 3 back-substitutions")
        rows.append(Row(f"transfer_expressions_s_46_{name}", t, "s", ref))

    handles = np.flatnonzero(head.groups["face"])
    start = time.perf_counter()
    deformer = LaplacianDeformer(neutral, head.triangles, handles, handle_weight=10.0)
    rows.append(Row("laplacian_deformer_factorize_ms", 1000 * (time.perf_counter() - start), "ms",
                    f"{len(neutral)} vertices, {len(handles)} handles"))
    target = neutral[handles] + 0.001
    rows.append(Row("laplacian_deformer_solve_ms", 1000 * _median_time(lambda: deformer.solve(target), runs), "ms",
                    "one back-substitution, 3 columns"))
    rows.append(Row("head_vertices", int(len(neutral)), "", f"{len(head.triangles)} triangles"))
    return rows
