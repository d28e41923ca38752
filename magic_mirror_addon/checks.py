"""Argument and file checks every command runs before any work starts (one rule for all commands).

A bad value is refused with an ``ArgumentError`` (a ``MagicMirrorError``: ``cli.main`` prints it as
one ``error:`` line, exit code 1) that names the option, what it got, the range it takes and what
to do. Why here, once: NaN passes ``a <= x <= b`` checks written the obvious way (every comparison
with NaN is False), so ``--strength nan`` used to reach the engine and write an all-black texture.

``load_npz`` reads a whole ``.npz`` at once and turns every way it can be broken (missing, empty,
truncated, not a zip, a pickle, a video renamed, a member missing) into one ``MagicMirrorError``
that says what to do, instead of ``BadZipFile``, ``EOFError`` or ``KeyError`` reaching the user.
"""

from __future__ import annotations

import math
import os
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Iterable

import numpy as np

from .errors import MagicMirrorError


class ArgumentError(MagicMirrorError, ValueError):
    """A command-line value or file is unusable; the message says what to give instead."""


def number(option: str, value: float | None, lo: float | None = None, hi: float | None = None, *,
           lo_open: bool = False, allow_none: bool = True) -> float | None:
    """``value`` if it is a finite number within [lo, hi] (``lo_open``: lo itself excluded), else an
    ArgumentError naming ``option`` and the range. None passes when ``allow_none`` (the default)."""
    if value is None:
        if allow_none:
            return None
        raise ArgumentError(f"{option} is required: give a number")
    rng = _range_text(lo, hi, lo_open)
    if not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(float(value)):
        raise ArgumentError(f"{option} {value}: give a finite number{rng}")
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v == lo)) or hi is not None and v > hi:
        raise ArgumentError(f"{option} {value} is out of range: give a number{rng}")
    return value


def integer(option: str, value: int | None, lo: int | None = None, hi: int | None = None) -> int | None:
    """``value`` if it is an integer within [lo, hi] (None passes), else an ArgumentError."""
    if value is None:
        return None
    if lo is not None and value < lo or hi is not None and value > hi:
        raise ArgumentError(f"{option} {value} is out of range: give a whole number{_range_text(lo, hi, False)}")
    return value


def _range_text(lo, hi, lo_open) -> str:
    if lo is not None and hi is not None:
        return f" from {lo:g} to {hi:g}" if not lo_open else f" above {lo:g} and at most {hi:g}"
    if lo is not None:
        return f" above {lo:g}" if lo_open else f" of at least {lo:g}"
    if hi is not None:
        return f" of at most {hi:g}"
    return ""


def existing_file(option: str, path: Path | None, what: str) -> Path | None:
    """``path`` if it is a readable, non-empty file, else an ArgumentError saying what to give."""
    if path is None:
        return None
    path = Path(path)
    if not path.exists():
        raise ArgumentError(f"{option} {path} does not exist: give the {what}")
    if path.is_dir():
        raise ArgumentError(f"{option} {path} is a folder: give the {what}")
    if not os.access(path, os.R_OK):
        raise ArgumentError(f"{option} {path} cannot be read (permission denied): give a {what} you can read")
    if path.stat().st_size == 0:
        raise ArgumentError(f"{option} {path} is empty: give the {what}")
    return path


def writable_output(option: str, path: Path | None, *, folder: bool = False,
                    inputs: Iterable[Path | None] = ()) -> Path | None:
    """Refuse, before any work, an output that cannot be written: its nearest existing ancestor must
    be a folder this process may write into, an existing output must be replaceable (a file, or a
    folder when ``folder``), and it must not be one of the ``inputs`` (writing it would lose them)."""
    if path is None:
        return None
    path = Path(path)
    if path.exists():
        if folder and not path.is_dir():
            raise ArgumentError(f"{option} {path} exists and is not a folder: choose another output folder")
        if not folder and path.is_dir():
            raise ArgumentError(f"{option} {path} is a folder: give a file name")
    anc = path.absolute().parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir() or not os.access(anc, os.W_OK | os.X_OK):
        raise ArgumentError(f"{option} {path}: cannot write there ({anc} is not a folder you can write to): "
                            "choose another output path")
    try:  # the permission bits do not tell everything (root, read-only mounts, /proc): try it
        fd, probe = tempfile.mkstemp(prefix=".mm-tmp-probe-", dir=str(anc))
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ArgumentError(f"{option} {path}: cannot write there ({anc}: {exc.strerror or exc}): "
                            "choose another output path") from None
    if path.exists() and not os.access(path.parent, os.W_OK | os.X_OK):
        raise ArgumentError(f"{option} {path}: cannot replace it ({path.parent} is read-only): "
                            "choose another output path")
    for other in inputs:
        if other is not None and Path(other).exists() and path.exists() and Path(other).resolve() == path.resolve():
            raise ArgumentError(f"{option} {path} is also an input: choose another output path")
    return path


def distinct_outputs(**outputs: Path | None) -> None:
    """Two outputs of one command must not be the same file (the second would replace the first)."""
    seen: dict[Path, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        key = Path(path).absolute()
        if key in seen:
            raise ArgumentError(f"{option} and {seen[key]} are the same file {path}: give each its own path")
        seen[key] = option


NPZ_ERRORS = (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error)


def load_npz(path: Path | str, required: Iterable[str], what: str, fix: str) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` at ``path``, read now (a truncated member fails here, not later).

    ``what`` names the file for the user ("a take", "an enrollment"), ``fix`` says how to make a
    good one ("run `track VIDEO -o TAKE.npz`"). Raises ArgumentError for a missing, empty, truncated,
    non-zip or pickled file, and for one that lacks any of ``required``."""
    path = Path(path)
    if not path.is_file():
        raise ArgumentError(f"{path} does not exist: give {what} ({fix})")
    if path.stat().st_size == 0:
        raise ArgumentError(f"{path} is empty, not {what}: {fix}")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise ValueError("a single array, not an npz archive")
            data = {k: np.asarray(z[k]) for k in z.files}
    except NPZ_ERRORS as exc:
        reason = "it is truncated or damaged" if isinstance(exc, (EOFError, zipfile.BadZipFile, zlib.error)) \
            else f"it is not an npz archive ({type(exc).__name__})"
        raise ArgumentError(f"{path} cannot be read as {what} ({reason}): {fix}") from exc
    missing = [k for k in required if k not in data]
    if missing:
        raise ArgumentError(f"{path} is not {what} or is incomplete (lacks {', '.join(missing)}): {fix}")
    return data


def blend_file(option: str, path: Path) -> Path:
    """``path`` if it starts like a .blend (plain, gzip or zstd compressed), else an ArgumentError:
    Blender's own message for a wrong file is a traceback in headless mode."""
    existing_file(option, path, ".blend written by bake")
    with open(path, "rb") as f:
        head = f.read(12)
    if not (head.startswith(b"BLENDER") or head.startswith(b"\x1f\x8b") or head.startswith(b"\x28\xb5\x2f\xfd")):
        raise ArgumentError(f"{option} {path} is not a .blend file: give the .blend written by bake")
    return path
