"""The caricature of a tracked performance, as an animator edits it: a rig plus a corrective.

Per frame k with tracked weights w_k (46) the regular mesh is x_k = neutral + sum_i w_ki d_i
(the enrollment's blendshapes, paper "Face Tracking"); the exact caricature is the translator's
D_Y(smoothed G(E_X(x_k))) (paper "Temporal Smoothing"). The rig approximates it linearly with the
caricature's own 47 shape keys: c_0 = T(neutral), c_i = T(neutral + d_i) - c_0, rig_k = c_0 +
sum_i w_ki c_i. The corrective is the exact result per frame (``pc2.py``), which Blender's Mesh
Cache modifier mixes over the rig: rig + f (exact - rig), so its factor f dials the exact result
(1) down to the rig alone (0), linearly, with no other change. ("Integrate" mode, which adds the
shape keys' deformation to the cache, transfers it in each face's tangent frame: measured up to
77 mm off on an opening jaw with a stand-in non-linear map, so it is not used; docs/bake.md.)

Everything is streamed in chunks of frames: memory does not grow with the take's length.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..mesh.rig import evaluate_rig
from ..threads import bounded
from .pc2 import PC2Writer

CHUNK = 64  # frames per translator call: large enough for fast matrix products, small in memory


@dataclass
class CaricatureRig:
    """The caricature's own blendshapes, made by translating the person's neutral and expressions."""

    neutral: np.ndarray  # (V, 3) float32: T(neutral)
    deltas: np.ndarray  # (46, V, 3) float32: T(neutral + d_i) - T(neutral)
    names: list[str]
    strength: float = 1.0
    region_strengths: dict[str, float] | None = field(default=None)


def regular_vertices(neutral: np.ndarray, deltas: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(N, V, 3) float32 regular meshes neutral + weights @ deltas for weights (N, 46)."""
    w = np.asarray(weights, np.float32).reshape(-1, len(deltas))
    return evaluate_rig(np.asarray(neutral, np.float32), np.asarray(deltas, np.float32), w)


@bounded
def make_rig(translator, neutral: np.ndarray, deltas: np.ndarray, names: list[str], strength: float = 1.0,
             region_strengths: dict[str, float] | None = None) -> CaricatureRig:
    """Translate the neutral and the 46 expressions (one batch of 47 meshes) into the caricature's
    Basis and expression deltas (each relative to the translated neutral)."""
    neutral = np.asarray(neutral, np.float32)
    deltas = np.asarray(deltas, np.float32)
    shapes = np.concatenate([neutral[None], neutral[None] + deltas])
    out = np.asarray(translator.translate(shapes, strength=strength, region_strengths=region_strengths), np.float32)
    return CaricatureRig(out[0].copy(), (out[1:] - out[0][None]).astype(np.float32), list(names),
                         float(strength), dict(region_strengths) if region_strengths else None)


def rig_vertices(rig: CaricatureRig, weights: np.ndarray) -> np.ndarray:
    """(N, V, 3) the rig's shape for weights (N, 46): what Blender's relative shape keys give."""
    return regular_vertices(rig.neutral, rig.deltas, weights)


def weight_chunks(weights: np.ndarray, size: int = CHUNK) -> Iterator[np.ndarray]:
    """(n, 46) slices of a (F, 46) weight array (or memmap), in order."""
    for s in range(0, len(weights), size):
        yield np.asarray(weights[s:s + size], np.float32)


def prefetch(items: Iterable, depth: int = 2) -> Iterator:
    """``items`` produced in a background thread, at most ``depth`` ahead (bounded memory): tracking
    the next chunk overlaps translating this one (OpenCV and numpy release the GIL, so two cores
    both work). An exception in the producer is raised here; closing this generator stops it."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def produce() -> None:
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        q.put((item, None), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put((done, None))
        except BaseException as exc:  # handed to the consumer
            q.put((done, exc))

    thread = threading.Thread(target=produce, name="magic-mirror-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item, exc = q.get()
            if item is done:
                if exc is not None:
                    raise exc
                return
            yield item
    finally:
        stop.set()
        thread.join(timeout=5)


@bounded
def caricature_frames(translator, neutral: np.ndarray, deltas: np.ndarray, chunks: Iterable[np.ndarray],
                      mu: float | None = None, strength: float = 1.0,
                      region_strengths: dict[str, float] | None = None) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(weights (n, 46), exact caricature vertices (n, V, 3)) per chunk of tracked weights, streamed
    through the translator with its latent temporal smoothing (``mu`` None: the translator's default)."""
    from ..translate import translate_sequence

    pending: list[np.ndarray] = []

    def regular() -> Iterator[np.ndarray]:
        for w in chunks:
            w = np.asarray(w, np.float32)
            pending.append(w)
            yield regular_vertices(neutral, deltas, w)

    kwargs = {"strength": strength, "region_strengths": region_strengths}
    if mu is not None:
        kwargs["mu"] = mu
    for out in translate_sequence(translator, regular(), **kwargs):
        out = np.asarray(out, np.float32)
        w = pending.pop(0)
        if len(out) != len(w):
            raise RuntimeError(f"translate_sequence returned {len(out)} frames for a chunk of {len(w)}")
        yield w, out


@dataclass
class CorrectiveStats:
    frames: int
    rig_vs_exact_mm: float  # mean vertex distance, rig alone vs the exact translator result
    rig_vs_exact_max_mm: float
    rig_vs_exact_p95_mm: float  # 95th percentile of the per-frame mean distance
    path: Path | None = None


def write_corrective(path: Path | str | None, rig: CaricatureRig, frames: Iterable[tuple[np.ndarray, np.ndarray]],
                     start_frame: float = 1.0, on_frame=None) -> CorrectiveStats:
    """Stream (weights, exact) chunks into a PC2 file of the exact vertices per frame (path None:
    measure only) and measure the rig alone against them. ``on_frame(n_done)`` after each chunk; an exception removes the partial file."""
    writer = PC2Writer(path, len(rig.neutral), start_frame) if path is not None else None
    per_frame: list[float] = []
    worst = 0.0
    try:
        for w, exact in frames:
            residual = exact - rig_vertices(rig, w)
            dist = np.linalg.norm(residual, axis=-1)  # (n, V) metres
            per_frame.extend((dist.mean(1) * 1000.0).tolist())
            worst = max(worst, float(dist.max()) * 1000.0)
            if writer is not None:
                writer.write(exact)
            if on_frame is not None:
                on_frame(len(per_frame))
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    out = writer.close() if writer is not None else None
    arr = np.asarray(per_frame) if per_frame else np.zeros(1)
    return CorrectiveStats(len(per_frame), float(arr.mean()), worst, float(np.percentile(arr, 95)), out)


def pose_in_camera(vertices: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Head-frame vertices (N, V, 3) posed as tracked: x_cam = R x + t (OpenCV camera axes)."""
    return (np.einsum("nij,nvj->nvi", np.asarray(rotation, np.float32), vertices)
            + np.asarray(translation, np.float32)[:, None, :]).astype(np.float32)
