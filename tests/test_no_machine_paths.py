"""No committed file names a path of one machine (a development box's work folder, a home folder, an
absolute temp-folder default): defaults point into the repository (``models/cache/`` for what is
downloaded or generated), so the checkout and the extension work wherever they are unpacked."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# a path that starts at the root of one machine's file system (not a URL's or a relative path's tail)
MACHINE_PATH = re.compile(r"(?<![\w.:/-])/(?:work|root|tmp|Users/[A-Za-z][\w.-]*|home/[a-z_][\w.-]*)/")


def tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout (the installed extension): nothing tracked to check")
    files = []
    for name in out.decode().split("\0"):
        path = ROOT / name
        if not name or not path.is_file() or path.is_symlink():
            continue
        head = path.read_bytes()[:4096]
        if b"\0" in head:  # binary (npz, png, onnx...)
            continue
        files.append(path)
    return files


def machine_paths(text: str) -> list[str]:
    return [m.group(0) for m in MACHINE_PATH.finditer(text)]


def rooted(*parts: str) -> str:
    """"/a/b/...": the examples below are built, so this file names no machine path of its own."""
    return "/" + "/".join(parts)


def test_the_pattern_finds_machine_paths_and_passes_others():
    assert machine_paths(f'DEFAULT = Path("{rooted("work", "coord", "translator_data")}")') == [rooted("work", "")]
    text = f"see {rooted('home', 'anna', 'media')} and {rooted('root', '.cache')} and '{rooted('tmp', 'run')}'"
    assert machine_paths(text) == [rooted("home", "anna", ""), rooted("root", ""), rooted("tmp", "")]
    assert machine_paths("models/cache/translator_data, https://example.org/work/x, frame/work/, ../tmp/x") == []


def test_no_tracked_file_names_a_machine_path():
    files = tracked_text_files()
    assert any(p.name == "README.md" for p in files)
    found = []
    for path in files:
        text = path.read_text(errors="replace")
        for number, line in enumerate(text.splitlines(), 1):
            for hit in machine_paths(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {hit} in {line.strip()[:120]}")
    assert not found, "machine paths (point defaults into models/cache/ instead):\n" + "\n".join(found)
