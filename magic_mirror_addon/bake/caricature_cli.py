"""``caricature --subject SUBJECT_DIR [--take TAKE.npz] -o CARI.npz``: the bake without Blender
(``pipeline.bake_take``): the subject's caricature neutral and 46 expressions and, with a take,
every frame's exact caricature, written to one .npz."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..translate.errors import TranslatorError
from ..translate.smoothing import SMOOTH_MU


def _regions(text: str | None) -> dict[str, float] | None:
    if not text:
        return None
    out = {}
    for part in text.split(","):
        name, _, val = part.partition("=")
        try:
            out[name.strip()] = float(val)
        except ValueError as exc:
            raise TranslatorError(f"--regions wants NAME=S,NAME=S (e.g. nose=1.5,ears=0.5), got {part!r}") from exc
    return out


def read_take_weights(path: Path) -> tuple[np.ndarray, float, np.ndarray]:
    """(F, 46) weights, fps, (F,) time of a TAKE.npz (track/take.py format)."""
    from ..checks import ArgumentError, load_npz

    try:
        z = load_npz(path, ("weights",), "a take (TAKE.npz with weights (F, 46))", "run `track` first")
    except ArgumentError as exc:
        raise TranslatorError(str(exc)) from exc
    w = np.asarray(z["weights"], np.float32)
    fps = float(z["fps"]) if "fps" in z else 30.0
    t = np.asarray(z["time"], np.float64) if "time" in z else np.arange(len(w)) / fps
    if not np.isfinite(w).all() or not np.isfinite(fps) or fps <= 0:
        raise TranslatorError(f"{path} is a damaged take (non-finite weights or frame rate): track the video again")
    if w.ndim != 2 or w.shape[1] != 46:
        raise TranslatorError(f"{path}: weights have shape {w.shape}, expected (F, 46)")
    return w, fps, t


def make_caricature(subject: Path, out: Path, take: Path | None = None, strength: float = 1.0,
                    region_strengths: dict | None = None, mu: float = SMOOTH_MU,
                    translator_path: Path | None = None) -> dict:
    """Write CARI.npz: the subject's caricature neutral (V,3), its 46 expression deltas (46,V,3) and,
    with a take, every frame's caricature vertices (F,V,3) translated as a smoothed stream."""
    from ..enroll import load_enrollment
    from ..translate.network import file_sha256, load_translator
    from .pipeline import BakeSettings, bake_take

    enr = load_enrollment(subject)
    w, fps, t = read_take_weights(take) if take is not None else (None, None, None)  # refused before any work
    tr = load_translator(translator_path)
    frames = None
    if take is not None:
        frames = np.empty((len(w), len(enr.neutral), 3), np.float32)
    done = 0

    def keep(wc: np.ndarray, exact: np.ndarray) -> None:
        nonlocal done
        frames[done:done + len(exact)] = exact
        done += len(exact)
        print(f"\rframes {done}/{len(w)}", end="", file=sys.stderr, flush=True)

    baked = bake_take(enr, w, BakeSettings(strength, region_strengths, mu, translator=translator_path), on_frames=keep)
    if take is not None:
        print(file=sys.stderr)
    caric = baked.rig
    arrays = {"neutral": caric.neutral, "expression_deltas": caric.deltas,
              "expression_names": np.array(enr.expression_names), "strength": np.float32(strength),
              "region_strengths": np.array(json.dumps(region_strengths or {})),
              "translator_sha256": np.array(file_sha256(tr.source)), "subject": np.array(str(subject))}
    info = {"neutral_displacement_mm": float(np.linalg.norm(caric.neutral - enr.neutral, axis=1).mean() * 1000)}
    if take is not None:
        arrays.update(frames=frames, fps=np.float32(fps), time=t, smooth_mu=np.float32(mu))
        info["frames"] = len(w)
    from ..atomic import atomic_path

    with atomic_path(Path(out)) as tmp:  # a failed or cancelled run leaves an existing CARI.npz as it was
        np.savez_compressed(tmp, **arrays)
    return info


def check_caricature_args(args) -> None:
    """Refuse bad values, missing inputs and unwritable outputs before any work."""
    from .. import checks

    checks.number("--strength", args.strength, 0, 2)
    checks.number("--mu", args.mu, 0, 1e6)
    for name, value in (_regions(args.regions) or {}).items():
        checks.number(f"--regions {name}", value, 0, 2)
    if not (Path(args.subject) / "enrollment.npz").is_file():
        raise checks.ArgumentError(f"--subject {args.subject} is not an enrollment folder (no enrollment.npz): "
                                   "run `enroll` first")
    checks.existing_file("--take", args.take, "TAKE.npz written by track")
    checks.existing_file("--translator", args.translator, "translator.npz")
    checks.writable_output("-o", Path(args.output), inputs=[args.take, Path(args.subject) / "enrollment.npz"])


def _caricature(args) -> int:
    # a TranslatorError (a MagicMirrorError) reaches cli.main: one "error:" line, exit status 1
    check_caricature_args(args)
    info = make_caricature(Path(args.subject), Path(args.output), Path(args.take) if args.take else None,
                           args.strength, _regions(args.regions), args.mu,
                           Path(args.translator) if args.translator else None)
    print(json.dumps({"output": args.output, **info}))
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("caricature", help="a subject's caricature head, 46 expressions and take frames")
    p.add_argument("--subject", required=True, help="enrollment folder (enrollment.npz)")
    p.add_argument("--take", help="TAKE.npz of the tracker: every frame's caricature too")
    p.add_argument("-o", "--output", required=True, help="CARI.npz to write")
    p.add_argument("--strength", type=float, default=1.0, help="0: the regular face, 1: the translator, up to 2")
    p.add_argument("--regions", help="per-region strengths, e.g. nose=1.5,ears=0.5 (nose, chin_jaw, forehead, "
                                     "ears, eyes, mouth or a head vertex group)")
    p.add_argument("--mu", type=float, default=SMOOTH_MU, help="temporal smoothing weight (0: off)")
    p.add_argument("--translator", help="translator.npz (default: the bundled one)")
    p.set_defaults(func=_caricature)
