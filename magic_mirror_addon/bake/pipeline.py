"""The bake's engine entry point: an enrolled subject and a tracked take -> the caricature rig, its
exact frames and the timings (no Blender data: the Bake operator writes those).

    enrollment (neutral, 46 deltas) -> translate the 47 meshes -> CaricatureRig (rig.make_rig)
    take weights (F, 46), in chunks -> neutral + w . deltas -> translator with latent temporal
      smoothing (rig.caricature_frames) -> the exact caricature per frame
      -> the PC2 corrective file and how far the rig alone is from it (rig.write_corrective)

The Bake operator (operators/bake.py, in a worker thread), the ``caricature`` command
(caricature_cli.py) and ``bench bake`` (streaming straight from the tracker) all run this.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import Cancelled
from . import rig


@dataclass
class BakeSettings:
    strength: float = 1.0  # exaggeration: 0 the person's own face, 1 the translator, up to 2
    region_strengths: dict[str, float] | None = None  # per translate.REGIONS name (or head vertex group)
    mu: float | None = None  # latent temporal smoothing (None: the translator's default, SMOOTH_MU)
    corrective: Path | None = None  # the PC2 file of the exact frames to write (None: measure only)
    start_frame: float = 1.0  # the scene frame of the take's first frame (in the PC2 header)
    translator: Path | None = None  # translator.npz (None: the bundled one)


@dataclass
class BakeResult:
    enrollment: object  # the subject's enroll.Enrollment (its folder, iris colour: for the material and eyes)
    rig: rig.CaricatureRig  # the caricature's Basis and 46 expression shapes
    stats: rig.CorrectiveStats  # frames baked, rig alone vs exact, the PC2 file of the exact frames
    weights: np.ndarray | None = None  # (F, 46) the take's keys per frame (None when the take was streamed)
    timings: dict = field(default_factory=dict)  # seconds (wall and CPU) of each step


def _weights_of(take) -> np.ndarray | None:
    """(F, 46) weights of a Take, a TAKE.npz path or an array; None for a stream of chunks."""
    if take is None:
        return np.zeros((0, 46), np.float32)
    if isinstance(take, (str, Path)):
        from ..track.take import load_take

        take = load_take(take)
    if hasattr(take, "weights"):
        return np.asarray(take.weights, np.float32)
    if isinstance(take, np.ndarray):
        return np.asarray(take, np.float32).reshape(-1, take.shape[-1])
    return None


def bake_take(subject, take, settings: BakeSettings | None = None, *,
              on_progress: Callable[[float, str], None] | None = None,
              should_cancel: Callable[[], bool] | None = None,
              on_frames: Callable[[np.ndarray, np.ndarray], None] | None = None) -> BakeResult:
    """Bake ``take`` onto ``subject`` (module docstring).

    subject: an enrollment folder or a loaded ``enroll.Enrollment``. take: a ``track.Take``, a
    TAKE.npz path, (F, 46) weights, None (the rig alone), or an iterable of (n, 46) weight chunks
    (streamed: frames are translated as they arrive). ``on_frames(weights, exact)`` sees every
    chunk's weights and exact caricature vertices (n, V, 3); ``should_cancel()`` is asked before
    each chunk (True: ``Cancelled``, the partial corrective removed)."""
    from ..enroll import load_enrollment
    from ..translate import load_translator

    settings = settings or BakeSettings()
    timings: dict[str, float] = {}

    def progress(f: float, msg: str) -> None:
        if on_progress is not None:
            on_progress(f, msg)

    t0 = time.perf_counter()
    progress(0.0, "loading the translator")
    e = load_enrollment(subject) if isinstance(subject, (str, Path)) else subject
    translator = load_translator(settings.translator)
    weights = _weights_of(take)
    timings["load_s"] = time.perf_counter() - t0

    t = time.perf_counter()
    progress(0.0, "translating the neutral and the 46 expressions")
    caric = rig.make_rig(translator, e.neutral, e.expression_deltas, e.expression_names,
                         settings.strength, settings.region_strengths)
    timings["rig_s"] = time.perf_counter() - t
    progress(0.05, "translating the frames")
    total = len(weights) if weights is not None else None

    def chunks() -> Iterable[np.ndarray]:
        for w in (rig.weight_chunks(weights) if weights is not None else take):
            if should_cancel is not None and should_cancel():
                raise Cancelled("the bake was cancelled; nothing was changed")
            yield w

    def frames():
        for w, exact in rig.caricature_frames(translator, e.neutral, e.expression_deltas, chunks(), mu=settings.mu,
                                              strength=settings.strength, region_strengths=settings.region_strengths):
            if on_frames is not None:
                on_frames(w, exact)
            yield w, exact

    def on_frame(done: int) -> None:
        if total:
            progress(0.05 + 0.95 * done / total, f"translating frame {done}/{total}")
        else:
            progress(0.05, f"translating frame {done}")

    t, c = time.perf_counter(), time.process_time()
    stats = rig.write_corrective(settings.corrective, caric, frames(), settings.start_frame, on_frame)
    timings["frames_s"] = time.perf_counter() - t
    timings["frames_cpu_s"] = time.process_time() - c
    timings["total_s"] = time.perf_counter() - t0
    return BakeResult(e, caric, stats, weights, timings)
