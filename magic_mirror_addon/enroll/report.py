"""``report.json`` of an enrollment and its one-screen text summary."""

from __future__ import annotations

import json
import time
from contextlib import contextmanager
from pathlib import Path

REPORT_VERSION = 1


class Timer:
    """Seconds per named step, in order."""

    def __init__(self):
        self.steps: dict[str, float] = {}
        self._t0 = time.perf_counter()

    @contextmanager
    def step(self, name: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            self.steps[name] = round(self.steps.get(name, 0.0) + time.perf_counter() - t, 3)

    def total(self) -> float:
        return round(time.perf_counter() - self._t0, 3)


def view_entry(view, nme: float | None = None, coarse_nme: float | None = None, camera=None) -> dict:
    e = {
        "file": str(view.path),
        "source": view.source,
        "frame": view.frame,
        "status": "used" if view.used else "rejected",
        "reason": view.reason,
        "image_size": list(view.size) if view.size else None,
        "faces_found": view.n_faces,
        "openness": view.openness or None,
        "exif_focal_35mm": view.focal35,
        "reprojection_nme_percent": None if nme is None else round(float(nme), 3),
        "coarse_reprojection_nme_percent": None if coarse_nme is None else round(float(coarse_nme), 3),
        "warnings": list(view.warnings),
        **view.extra,
    }
    if camera is not None:
        from .fit import camera_yaw_pitch
        yaw, pitch = camera_yaw_pitch(camera)
        e.update(focal_px=round(float(camera.K[0, 0]), 2), yaw_deg=round(yaw, 1), pitch_deg=round(pitch, 1))
    return e


def write_report(path: Path, report: dict) -> None:
    path.write_text(json.dumps(report, indent=2, default=_jsonable) + "\n")


def _jsonable(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def summary(report: dict) -> str:
    """Human-readable lines: per view status and NME, warnings, timings."""
    lines = []
    for v in report["views"]:
        if v["status"] == "used":
            nme = v.get("reprojection_nme_percent")
            pose = f" yaw {v['yaw_deg']:+.0f} pitch {v['pitch_deg']:+.0f}" if "yaw_deg" in v else ""
            lines.append(f"  used      {v['source']}: NME {nme:.2f} %{pose}")
        else:
            lines.append(f"  rejected  {v['source']}: {v['reason']}")
    for w in report.get("warnings", []):
        lines.append(f"  warning: {w}")
    t = report.get("timings_s", {})
    if t:
        lines.append("  timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in t.items()))
    return "\n".join(lines)
