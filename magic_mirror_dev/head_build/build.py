"""Derive the head template from the anny wheel (everything except the landmark embedding).

``build_template()`` -> dict of arrays ready for ``models/head/head.npz``; deterministic.
The landmark embedding needs renders (bpy) and lives in ``tools/rebuild_head.py``.
"""

from __future__ import annotations

import numpy as np

from . import expressions as ex
from . import identity as idn
from .anny_source import ANNY_VERSION, AnnyWheel
from .groups import GROUP_NAMES, build_groups
from .targets import TargetReader
from .template import cut_head, eyeballs, head_mirror, triangulate
from .uv import face_chart_atlas, hm08_atlas, texel_density, uv_coverage, xatlas_atlas

# See models/head/README.md: the face chart gives the face the most texels in one seamless chart.
# It needs the face group, i.e. an embedding; the first build (no embedding yet) uses hm08.
UV_CHOICE = "face-chart"


def split_polygon_uv(polygon_uv: np.ndarray) -> np.ndarray:
    """Per-corner polygon indices -> per-corner triangle indices, with triangulate()'s split."""
    return triangulate(polygon_uv)[0]


def build_template(wheel: AnnyWheel | None = None, with_report: bool = False,
                   embedding: tuple[np.ndarray, np.ndarray] | None = None):
    """All template arrays; ``embedding`` = (landmark triangles, barycentrics) defines the face group."""
    wheel = wheel or AnnyWheel()
    mesh = wheel.base_mesh()
    cut = cut_head(mesh, wheel.segmentation_labels(mesh))
    reader = TargetReader(wheel, cut)
    polygons = cut.polygons
    triangles, owner = triangulate(polygons)
    mirror = head_mirror(wheel, cut)
    eye_c, eye_r = eyeballs(mesh, cut, wheel)

    arkit = np.stack([reader.faceunit(n) for n in ex.ARKIT_NAMES])
    expr = ex.build_expression_deltas(arkit, cut.vertices)
    oval = None
    if embedding is not None:
        from magic_mirror_addon.head.embedding import embedded_landmarks
        from magic_mirror_addon.head.landmark_groups import FACE_OVAL

        oval = embedded_landmarks(cut.vertices, triangles, *embedding)[list(FACE_OVAL)]
    groups = build_groups(reader, arkit, cut.vertices, mirror, oval)

    sliders = idn.build_sliders(reader)
    basis, sigma = idn.pca_basis(sliders)

    face_tri = groups["face"][triangles].all(1)
    atlases = {"hm08": hm08_atlas(cut.polygon_uv_hm08, cut.uv_hm08)}
    if oval is not None:
        atlases["face-chart"] = face_chart_atlas(cut.vertices, triangles, polygons, cut.polygon_uv_hm08,
                                                 cut.uv_hm08, groups["face"])
    report = {"uv": {}}
    if with_report:
        xa, _ = xatlas_atlas(cut.vertices, triangles)
        report["uv"]["xatlas"] = _uv_report(cut.vertices, triangles, xa.uv, xa.polygon_uv[:, :3], face_tri,
                                            _count_xatlas_charts(xa.polygon_uv[:, :3], len(xa.uv)))
    for name, a in atlases.items():
        report["uv"][name] = _uv_report(cut.vertices, triangles, a.uv, split_polygon_uv(a.polygon_uv), face_tri,
                                        len(set(_island_ids(a)[a.polygon_uv[a.polygon_uv >= 0]])))
    atlas = atlases.get(UV_CHOICE, atlases["hm08"])
    hm_tri_uv = split_polygon_uv(atlas.polygon_uv)
    data = {
        "vertices": cut.vertices.astype(np.float32),
        "polygons": polygons.astype(np.int32),
        "triangles": triangles,
        "triangle_polygon": owner,
        "uv": atlas.uv.astype(np.float32),
        "uv_atlas": np.array(atlas.name),
        "polygon_uv": atlas.polygon_uv.astype(np.int32),
        "triangle_uv": hm_tri_uv.astype(np.int32),
        "mirror": mirror,
        "base_index": cut.base_index.astype(np.int32),
        "group_names": np.array(GROUP_NAMES),
        "groups": np.stack([groups[g] for g in GROUP_NAMES]),
        "identity_basis": basis.astype(np.float32),
        "identity_sigma": sigma.astype(np.float32),
        "identity_names": np.array([f"pc{k:03d}" for k in range(len(sigma))]),
        "identity_slider_names": np.array([s.name for s in sliders]),
        "identity_slider_sigma": np.array([s.sigma for s in sliders], np.float32),
        "arkit_names": np.array(ex.ARKIT_NAMES),
        "arkit_deltas": arkit.astype(np.float32),
        "expression_names": np.array(ex.EXPRESSION_NAMES),
        "expression_deltas": expr.astype(np.float32),
        "expression_to_arkit": ex.expression_to_arkit(),
        "source": np.array(f"anny=={ANNY_VERSION}"),
        "eyeball_centers": eye_c.astype(np.float32),  # (2, 3): subject's right (-X), left (+X); renders only
        "eyeball_radius": eye_r.astype(np.float32),
    }
    return (data, report) if with_report else data


def _uv_report(vertices, triangles, uv, tri_uv, face_tri, charts: int) -> dict:
    return {"face_texels_per_mm_1024": round(texel_density(vertices, triangles, uv, tri_uv, face_tri), 3),
            "rest_texels_per_mm_1024": round(texel_density(vertices, triangles, uv, tri_uv, ~face_tri), 3),
            "coverage": round(uv_coverage(uv, tri_uv), 3), "charts": int(charts)}


def _island_ids(atlas) -> np.ndarray:
    from .uv import _islands

    return _islands(atlas.polygon_uv, len(atlas.uv))


def _count_xatlas_charts(tri_uv: np.ndarray, n_uv: int) -> int:
    from .uv import _islands

    puv = -np.ones((len(tri_uv), 4), np.int64)
    puv[:, :3] = tri_uv
    return len(set(_islands(puv, n_uv)[np.unique(tri_uv)]))


HALF_KEYS = ("identity_basis", "arkit_deltas", "expression_deltas")  # stored as float16 (<= 0.02 mm error)


def save_npz(path, data: dict[str, np.ndarray], half: tuple[str, ...] = HALF_KEYS) -> None:
    """Deterministic compressed npz (fixed zip timestamps and order): same arrays -> same bytes."""
    import io
    import zipfile
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        for key in sorted(data):
            arr = np.asarray(data[key])
            if key in half:
                arr = arr.astype(np.float16)
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(arr, order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, buf.getvalue(), compresslevel=9)
    tmp.replace(path)
