"""``report.json`` of a take: per-frame reprojection NME, lost and flagged frames, speed."""

from __future__ import annotations

import numpy as np

from .take import Take


def take_report(take: Take, results: list, info, seconds: float) -> dict:
    nme = [None if not np.isfinite(r.residual) else round(100.0 * float(r.residual), 3) for r in results]
    good = np.array([x for x, r in zip(nme, results) if x is not None and r.valid], float)
    return {
        "source": take.source,
        "frames": take.n_frames,
        "fps": take.fps,
        "valid_frames": int(take.valid.sum()),
        "lost_frames": [int(r.index) for r in results if not r.valid],
        "flagged_frames": [int(r.index) for r in results if r.flagged],
        "events": {str(r.index): r.event for r in results if r.event},
        "reprojection_nme_pct": nme,
        "reprojection_nme_pct_median": round(float(np.median(good)), 3) if len(good) else None,
        "scene_cuts": int(info.cuts),
        "intrinsics": info.intrinsics_source,
        "focal_px": round(float(info.K[0, 0]), 2),
        "frames_per_second": round(take.n_frames / max(seconds, 1e-9), 1),
        "solve_ms_median": round(float(np.median(info.solve_ms)), 3) if info.solve_ms else None,
        "stopped_early": info.stopped_early or None,
        "gaze": info.gaze_note or "read from the iris",
    }
