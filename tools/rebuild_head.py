"""Rebuild models/head/ from the anny==0.6.2 wheel (CC0 data) and renders of the head.

    .venv/bin/python tools/rebuild_head.py            # everything (renders cached in models/cache/)
    .venv/bin/python tools/rebuild_head.py --skip-embedding   # geometry/UV/identity/expressions only,
                                                      # keeps the committed landmark embedding
    .venv/bin/python tools/rebuild_head.py --write-fit-landmarks  # the detector's landmarks on the fit
                                                      # renders of the committed head -> FIT_LANDMARKS
The wheel is fetched with ``pip download --no-deps`` into models/cache/anny/ (never installed).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from magic_mirror_addon.head import embedding as emb  # noqa: E402
from magic_mirror_dev.head_build import renders as rd  # noqa: E402
from magic_mirror_addon.head import view_correction as vc  # noqa: E402
from magic_mirror_dev.head_build.build import build_template, save_npz  # noqa: E402
from magic_mirror_addon.head.model import HEAD_DIR, HEAD_FILE, read_head  # noqa: E402

# Fit views (a fixed embedding is best fitted near-frontal; the view correction covers the rest): yaw |<=20|, pitch |<=10|
FIT_YAWS = (-20, -10, 0, 10, 20)
FIT_PITCHES = (-10, 0, 10)
# Expressions in the fit, so semantic points follow their features (lips on lips, lids on lids)
FIT_EXPRESSIONS = (
    (("jawOpen", 0.5),), (("jawOpen", 1.0),), (("mouthSmileLeft", 0.8), ("mouthSmileRight", 0.8)),
    (("eyeBlinkLeft", 1.0), ("eyeBlinkRight", 1.0)), (("mouthPucker", 1.0),), (("mouthFunnel", 1.0),),
    (("browInnerUpLeft", 1.0), ("browInnerUpRight", 1.0)), (("eyeWideLeft", 1.0), ("eyeWideRight", 1.0)),
    (("mouthStretchLeft", 1.0), ("mouthStretchRight", 1.0)), (("mouthRollLower", 1.0), ("mouthRollUpper", 1.0)),
)
FIT_EXPRESSION_YAWS = (-15, 0, 15)
# Sampled identities in the fit, so the embedding is not tuned to the mean face alone (the bench's
# held-out identities use other seeds: 1-8)
FIT_IDENTITY_SEEDS = (101, 102, 103, 104, 105, 106)
FIT_IDENTITY_YAWS = (-10, 0, 10)
EXPRESSION_VIEW_WEIGHT = 0.5  # all expression views together weigh about as much as the neutral ones
FIT_LANDMARKS = ROOT / "tests" / "fixtures" / "head" / "fit_landmarks.npz"  # tests/test_head_rebuild.py
REPORT = HEAD_DIR / "build_report.json"  # figures the README quotes (UV densities, identity size, fit NME)


def view_weight(spec: rd.RenderSpec) -> float:
    return EXPRESSION_VIEW_WEIGHT if spec.expression or spec.identity_seed is not None else 1.0


def fit_specs() -> list[rd.RenderSpec]:
    specs = [rd.RenderSpec(y, p) for y in FIT_YAWS for p in FIT_PITCHES]
    specs += [rd.RenderSpec(y, 0, e) for e in FIT_EXPRESSIONS for y in FIT_EXPRESSION_YAWS]
    specs += [rd.RenderSpec(y, 0, identity_seed=s) for s in FIT_IDENTITY_SEEDS for y in FIT_IDENTITY_YAWS]
    return specs


def solve(head, specs, log=print):
    rendered = rd.detect(rd.render_specs(head, specs, log=log))
    obs, weights = [], []
    for r in rendered:
        o = r.observation()
        if o is None:
            log(f"  no face found in {r.spec.label} ({r.path.name}); view skipped")
            continue
        obs.append(o)
        weights.append(view_weight(r.spec))
    rims = emb.rim_edges(head.triangles, rd.rim_loops(head))
    t0 = time.time()
    tri, bary = emb.solve_embedding(obs, head.triangles, rims, np.array(weights))
    log(f"  embedding solved on {len(obs)} views in {time.time() - t0:.1f} s")
    errs = np.stack([emb.nme(o.camera.project(emb.embedded_landmarks(o.vertices, head.triangles, tri, bary)), o.landmarks)
                     for o in obs])
    # the view-dependent correction of the same embedding, on the same renders (view_correction.py)
    corr, shrink = vc.fit_view_correction(obs, head.triangles, tri, bary, np.array(weights), head.vertices)
    mean_lm = emb.embedded_landmarks(head.vertices, head.triangles, tri, bary)
    errs_c = np.stack([emb.nme(o.camera.project(vc.shrunk(emb.embedded_landmarks(o.vertices, head.triangles, tri, bary),
                                                          mean_lm, shrink)
                                                + vc.view_offsets(corr, vc.view_direction(o.camera.R, o.camera.t))),
                               o.landmarks) for o in obs])
    log(f"  view correction: fit-view NME {100 * errs.mean():.3f} % -> {100 * errs_c.mean():.3f} %")
    return tri, bary, errs, (corr, shrink), errs_c


def write_fit_landmarks(head, path: Path = FIT_LANDMARKS, log=print) -> Path:
    """The detector's landmarks on the fit renders (rendered or reused from the cache) of ``head``:
    labels (N,), landmarks (N, 468, 2) float32 px, weights (N,), in fit_specs() order. The head
    rebuild test re-solves the landmark correction from them without rendering all the views."""
    specs = fit_specs()
    rendered = rd.detect(rd.render_specs(head, specs, log=log))
    missing = [r.spec.label for r in rendered if r.landmarks is None]
    if missing:
        raise SystemExit(f"no face found in {missing}")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, labels=np.array([r.spec.label for r in rendered]),
                        landmarks=np.stack([r.landmarks[:, :2] for r in rendered]).astype(np.float32),
                        weights=np.array([view_weight(s) for s in specs], np.float32),
                        look_version=np.array(rd.look_version()))
    log(f"wrote {path} ({len(rendered)} views)")
    return path


README = HEAD_DIR / "README.md"
MARK_BEGIN, MARK_END = "<!-- build-report: written by tools/rebuild_head.py -->", "<!-- /build-report -->"


def update_readme(report: dict, path: Path) -> None:
    """Rewrite the build-report section of models/head/README.md (checksum, UV and identity figures)."""
    if not README.is_file():
        return
    text = README.read_text()
    if MARK_BEGIN not in text or MARK_END not in text:
        return
    uv = report["uv"]
    lines = [MARK_BEGIN, "", f"- `head.npz`: {path.stat().st_size / 1e6:.2f} MB, sha256 `{report['sha256']}`",
             f"- identity: {report['identity']['components']} PCA components from {report['identity']['sliders']} sliders, "
             f"sigma {report['identity']['sigma_first']} ... {report['identity']['sigma_last']}"]
    if report.get("embedding"):
        e = report["embedding"]
        line = f"- embedding: fitted on {e['fit_views']} renders, NME over them {e['fit_nme_pct']} %"
        if "fit_nme_view_corrected_pct" in e:
            line += f" ({e['fit_nme_view_corrected_pct']} % with the view correction)"
        lines.append(line)
    lines += ["", "| atlas | face texels/mm @1024 | rest texels/mm @1024 | coverage | charts |", "|---|---|---|---|---|"]
    for name in ("hm08", "xatlas", "face-chart"):
        if name in uv:
            u = uv[name]
            lines.append(f"| {name} | {u['face_texels_per_mm_1024']} | {u['rest_texels_per_mm_1024']} | {u['coverage']} | {u['charts']} |")
    lines += ["", MARK_END]
    head, rest = text.split(MARK_BEGIN, 1)
    README.write_text(head + "\n".join(lines) + rest.split(MARK_END, 1)[1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skip-embedding", action="store_true", help="keep the committed landmark embedding")
    ap.add_argument("--out", type=Path, default=HEAD_FILE)
    ap.add_argument("--write-fit-landmarks", action="store_true",
                    help=f"only write the detected landmarks of the fit renders of --out to {FIT_LANDMARKS.relative_to(ROOT)}")
    args = ap.parse_args(argv)
    if args.write_fit_landmarks:
        write_fit_landmarks(read_head(args.out))
        return 0
    t0 = time.time()
    report: dict = {}
    if args.skip_embedding:
        old = read_head(args.out)
        data, report = build_template(with_report=True, embedding=(old.landmark_triangles, old.landmark_barycentrics))
        data.update(landmark_triangles=old.landmark_triangles, landmark_barycentrics=old.landmark_barycentrics,
                    landmark_weights=old.landmark_weights)
        if old.landmark_view_correction is not None:
            data["landmark_view_correction"] = old.landmark_view_correction
        if old.landmark_shape_shrink is not None:
            data["landmark_shape_shrink"] = old.landmark_shape_shrink
        previous = REPORT.read_text() if REPORT.is_file() else "{}"
        report["embedding"] = json.loads(previous).get("embedding", {})
    else:
        data = build_template()
        n = 468
        data.update(landmark_triangles=np.zeros(n, np.int32), landmark_barycentrics=np.full((n, 3), 1 / 3, np.float32),
                    landmark_weights=np.ones(n, np.float32))
        # render exactly what the committed file will hold, read back the way every user reads it (the
        # big delta arrays are float16; the same bits give the same render-cache keys in bench and tests)
        with tempfile.TemporaryDirectory() as tmp:
            save_npz(Path(tmp) / "head.npz", data)
            head = read_head(Path(tmp) / "head.npz")
        tri, bary, errs, corr, errs_c = solve(head, fit_specs())
        rms = np.sqrt(np.mean(errs**2, 0))
        print(f"  fit-view NME {100 * errs.mean():.2f} % (median view {100 * np.median(errs.mean(1)):.2f} %)")
        # the face group (and with it the face UV chart) follows the embedded oval
        data, report = build_template(with_report=True, embedding=(tri, bary))
        report["embedding"] = {"fit_views": len(errs), "fit_nme_pct": round(100 * float(errs.mean()), 3),
                               "fit_nme_view_corrected_pct": round(100 * float(errs_c.mean()), 3)}
        data.update(landmark_triangles=tri.astype(np.int32), landmark_barycentrics=bary.astype(np.float32),
                    landmark_weights=emb.stability_weights(rms), landmark_view_correction=corr[0],
                    landmark_shape_shrink=corr[1])
    print(f"template: {len(data['vertices'])} vertices, {len(data['polygons'])} quads, "
          f"{len(data['identity_sigma'])} identity components, {len(data['expression_names'])} expressions, "
          f"uv atlas {data['uv_atlas']}")
    print("uv:", json.dumps(report["uv"]))
    report["identity"] = {"components": int(len(data["identity_sigma"])), "sliders": int(len(data["identity_slider_names"])),
                          "sigma_first": round(float(data["identity_sigma"][0]), 4),
                          "sigma_last": round(float(data["identity_sigma"][-1]), 4)}
    save_npz(args.out, data)
    report["sha256"] = hashlib.sha256(args.out.read_bytes()).hexdigest()
    if args.out == HEAD_FILE:
        REPORT.write_text(json.dumps(report, indent=2) + "\n")
        update_readme(report, args.out)
        if not args.skip_embedding:
            write_fit_landmarks(read_head(args.out))
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB, sha256 {report['sha256'][:16]}...) "
          f"in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
