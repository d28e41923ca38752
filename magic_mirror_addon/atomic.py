"""All-or-nothing outputs: write under a temporary name beside the target, rename into place.

A rename within one folder is atomic on every platform we run on, so a reader sees the old file
or the new one, never half of one; a failed or cancelled run leaves the old file byte-identical.

``Outputs`` does this for several files at once (take + CSV + report; .blend + cache folder +
.glb + .abc): each target gets a temporary path; ``commit()`` moves the old files aside, renames
every new one into place and only then deletes the old ones, putting them all back if any rename
fails. Leaving the ``with`` block without ``commit()`` (an error, Ctrl-C) removes the temporaries.
Temporary names start with ``.`` and hold ``.mm-tmp-`` so a crash's leftovers are recognisable.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

TMP_TAG = ".mm-tmp-"


def temp_path(target: Path | str, token: str | None = None) -> Path:
    """A fresh temporary path beside ``target`` with the same suffix (exporters pick the format by it)."""
    target = Path(target)
    token = token or uuid.uuid4().hex[:8]
    return target.with_name(f".{target.stem}{TMP_TAG}{token}{target.suffix}")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


@contextmanager
def atomic_path(target: Path | str) -> Iterator[Path]:
    """``with atomic_path(out) as tmp: write(tmp)``: ``tmp`` replaces ``out`` only if the block ends
    normally (and wrote it); otherwise it is removed and ``out`` is untouched."""
    with Outputs() as outs:
        tmp = outs.add(target)
        yield tmp
        outs.commit()


class Outputs:
    """Several outputs committed together; see the module docstring."""

    def __init__(self, token: str | None = None):
        self.token = token or uuid.uuid4().hex[:8]
        self.targets: list[tuple[Path, Path]] = []  # (target, temporary)
        self.committed = False

    def add(self, target: Path | str, temporary: Path | str | None = None) -> Path:
        """Register ``target`` -> the temporary path to write it at (made beside it unless given)."""
        target = Path(target).absolute()
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(temporary) if temporary is not None else temp_path(target, self.token)
        self.targets.append((target, tmp))
        return tmp

    def commit(self) -> None:
        """Rename every written temporary into place (a missing one is an error: nothing moves)."""
        missing = [t for _, t in self.targets if not t.exists()]
        if missing:
            raise FileNotFoundError(f"{missing[0]} was not written")
        moved: list[tuple[Path, Path | None]] = []  # (target, its old file moved aside or None)
        try:
            for target, tmp in self.targets:
                old = None
                if target.exists() or target.is_symlink():
                    old = target.with_name(f".{target.name}{TMP_TAG}old-{self.token}")
                    os.rename(target, old)
                moved.append((target, old))
                os.rename(tmp, target)
        except BaseException:
            temporaries = dict(self.targets)
            for target, old in reversed(moved):  # put the old files back
                tmp = temporaries[target]
                if (target.exists() or target.is_symlink()) and not tmp.exists():  # the new one was moved in
                    os.rename(target, tmp)  # removed with the other temporaries
                if old is not None:
                    os.rename(old, target)
            raise
        for _, old in moved:
            if old is not None:
                _remove(old)
        self.committed = True

    def discard(self) -> None:
        for _, tmp in self.targets:
            _remove(tmp)

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, *exc) -> None:
        if not self.committed:
            self.discard()


@contextmanager
def temp_dir(prefix: str, dir: Path | str | None = None) -> Iterator[Path]:
    """A temporary folder removed when the block ends, normally or not (Ctrl-C included)."""
    path = Path(tempfile.mkdtemp(prefix=prefix, dir=None if dir is None else str(dir)))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def leftovers(folder: Path | str) -> list[Path]:
    """Temporaries a killed run left in ``folder`` (names holding ``.mm-tmp-``)."""
    return sorted(p for p in Path(folder).iterdir() if TMP_TAG in p.name) if Path(folder).is_dir() else []
