"""Fetch the registry model files into ``models/cache`` (git-ignored) and verify them.

The MediaPipe models come from ``pip download --no-deps mediapipe==0.10.14`` (never installed: it
drags in jax and a second OpenCV). Idempotent: verified files are not downloaded again.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from .paths import CACHE_DIR, MEDIAPIPE_MODELS, MEDIAPIPE_VERSION, ModelFileError, md5_of


def pip_download(requirement: str, dest: Path) -> Path:
    """Download one wheel without its dependencies; returns the wheel's path."""
    dest.mkdir(parents=True, exist_ok=True)
    name = requirement.split("==")[0].replace("-", "_").lower()
    existing = sorted(p for p in dest.glob("*.whl") if p.name.lower().startswith(name + "-"))
    if existing:
        return existing[0]
    cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary", ":all:", "-q", "-d", str(dest), requirement]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise ModelFileError(f"could not download {requirement} from PyPI:\n{result.stderr.strip()}")
    found = sorted(p for p in dest.glob("*.whl") if p.name.lower().startswith(name + "-"))
    if not found:
        raise ModelFileError(f"pip download {requirement} produced no wheel in {dest}")
    return found[0]


def ensure_mediapipe_models(verbose: bool = True) -> dict[str, Path]:
    out_dir = CACHE_DIR / "mediapipe"
    out_dir.mkdir(parents=True, exist_ok=True)
    wanted = {n: out_dir / n for n in MEDIAPIPE_MODELS}
    if all(p.is_file() and md5_of(p) == MEDIAPIPE_MODELS[n][1] for n, p in wanted.items()):
        return wanted
    with tempfile.TemporaryDirectory() as tmp:
        wheel = pip_download(f"mediapipe=={MEDIAPIPE_VERSION}", Path(tmp))
        if verbose:
            print(f"[setup] extracting MediaPipe models from {wheel.name}", file=sys.stderr)
        with zipfile.ZipFile(wheel) as zf:
            for name, (member, md5) in MEDIAPIPE_MODELS.items():
                data = zf.read(member)
                tmp_path = wanted[name].with_suffix(".part")
                tmp_path.write_bytes(data)
                if md5_of(tmp_path) != md5:
                    tmp_path.unlink()
                    raise ModelFileError(f"{member} in {wheel.name} has the wrong md5 (expected {md5})")
                tmp_path.replace(wanted[name])
    return wanted


def main() -> int:
    try:
        ensure_mediapipe_models()
    except ModelFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
