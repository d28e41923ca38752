"""Point Cache 2 (``.pc2``) files: one vertex array per frame, the format Blender's Mesh Cache
modifier reads (also 3ds Max, Maya, Houdini). Written streamed: a long take never sits in memory.

Layout (little endian): ``b"POINTCACHE2\\0"``, int32 version (1), int32 points, float32 start frame,
float32 sample rate (frames per sample), int32 samples; then samples x points x 3 float32.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

MAGIC = b"POINTCACHE2\x00"
_HEADER = struct.Struct("<12siiffi")


class PC2Writer:
    """Append frames of (V, 3) or (N, V, 3) float32 vertices; ``close()`` writes the frame count.

    Writes to ``path + ".part"`` and renames on close, so a cancelled bake leaves no half file
    (``abort()`` removes the part file)."""

    def __init__(self, path: Path | str, n_points: int, start_frame: float = 1.0, sample_rate: float = 1.0):
        self.path = Path(path)
        self.n_points = int(n_points)
        self.start_frame = float(start_frame)
        self.sample_rate = float(sample_rate)
        self.samples = 0
        self._part = self.path.with_name(self.path.name + ".part")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self._part, "wb")
        self._f.write(_HEADER.pack(MAGIC, 1, self.n_points, self.start_frame, self.sample_rate, 0))

    def write(self, frames: np.ndarray) -> None:
        a = np.asarray(frames, dtype="<f4")
        if a.ndim == 2:
            a = a[None]
        if a.shape[1:] != (self.n_points, 3):
            raise ValueError(f"PC2 frames must be (N, {self.n_points}, 3), got {a.shape}")
        self._f.write(np.ascontiguousarray(a).tobytes())
        self.samples += len(a)

    def close(self) -> Path:
        self._f.seek(0)
        self._f.write(_HEADER.pack(MAGIC, 1, self.n_points, self.start_frame, self.sample_rate, self.samples))
        self._f.close()
        os.replace(self._part, self.path)
        return self.path

    def abort(self) -> None:
        if not self._f.closed:
            self._f.close()
        self._part.unlink(missing_ok=True)

    def __enter__(self) -> "PC2Writer":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def read_pc2(path: Path | str, mmap: bool = True) -> tuple[np.ndarray, float, float]:
    """(samples (S, V, 3) float32, start frame, sample rate); memory-mapped by default."""
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise ValueError(f"{path} is not a PC2 file (too short)")
    magic, version, points, start, rate, samples = _HEADER.unpack(head)
    if magic != MAGIC:
        raise ValueError(f"{path} is not a PC2 file (bad magic)")
    shape = (samples, points, 3)
    if mmap:
        data = np.memmap(path, dtype="<f4", mode="r", offset=_HEADER.size, shape=shape)
    else:
        data = np.fromfile(path, dtype="<f4", offset=_HEADER.size).reshape(shape)
    return data, start, rate
