"""Build the installable Magic Mirror extension zips into dist/ (``./mm build``).

    ./mm build                          # every platform in the manifest, one zip each
    ./mm build --platforms linux-x64    # just one (what the tests install)

Steps: download the wheels Blender lacks for each platform (pip, cached in build/wheels/ so the
second build needs no network), stage exactly the files the extension needs in
build/stage/magic_mirror/ (root __init__.py, manifest, magic_mirror_addon/, operators/, models/
with the two MediaPipe model files, wheels/), write the platform and wheel lists into the staged
manifest (the committed one stays clean), then let Blender's own tool (bl_pkg's blender_ext.py,
shipped in the bpy wheel) validate and build one zip per platform, and validate each zip.
Install a zip in Blender with Edit > Preferences > Get Extensions > Install from Disk.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from magic_mirror_addon import paths

EXTENSION_ID = "magic_mirror"
DIST_DIR = ROOT / "dist"
WHEEL_CACHE = ROOT / "build" / "wheels"
STAGE_DIR = ROOT / "build" / "stage" / EXTENSION_ID

# The wheels Blender's own Python lacks (it ships numpy 1.26 and little else). Pillow is bundled
# because the engine reads EXIF and writes enrollment images with it; threadpoolctl because the
# engine bounds the BLAS/OpenMP thread pools around its solves (magic_mirror_addon/threads.py). What ships is exactly what
# the tests ran: the versions installed in the building Python (.venv, resolved under numpy<2, so
# they work with Blender's numpy 1.26); the pins below are used only where a package is missing.
WHEELS = {
    "opencv-contrib-python-headless": "4.11.0.86",
    "scipy": "1.17.1",
    "xatlas": "0.0.11",
    "PyMaxflow": "1.3.2",
    "Pillow": "13.0.0",
    "threadpoolctl": "3.8.0",
}


def wheel_pins() -> dict[str, str]:
    """Package -> version to bundle (the installed version, else the fallback pin)."""
    pins = {}
    for name, fallback in WHEELS.items():
        try:
            pins[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pins[name] = fallback
    return pins


# Blender platform -> pip --platform tags, most preferred first. Blender 4.2+ needs glibc 2.28 on
# Linux; on macOS OpenCV 4.11's wheels need macOS 13, so that is this extension's minimum there.
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-x64": ["macosx_13_0_x86_64"],
    "macos-arm64": ["macosx_13_0_arm64"],
    # Blender 4.4+ runs on Windows on ARM, but OpenCV 4.11 has no win_arm64 wheel: the build tries
    # it and skips it with a warning, so the day a wheel exists only the pin needs to move.
    "windows-arm64": ["win_arm64"],
}

# What the extension ships, relative to the repository root (directories are copied whole, minus
# caches and byte code). Tests, tools, docs, the development package magic_mirror_dev/ (benchmarks,
# the MediaPipe oracle, synthetic renders, the head rebuild, the translator's training in
# magic_mirror_dev/train/), .venv, dist/ and build/ never go in.
PACKAGE_PATHS = ["__init__.py", "magic_mirror_addon", "operators", "models"]
DEV_ONLY = ("magic_mirror_dev", "tests", "tools", "docs")
# models/cache holds downloads (the two model files are added below); models/bench_data holds models
# only the benchmarks use (the comparisons of `bench translate`)
SKIP_DIRS = {"__pycache__", "cache", "bench_data"}
SKIP_SUFFIXES = (".pyc", ".pyo", ".blend1")


class BuildError(RuntimeError):
    pass


def log(message: str) -> None:
    print(f"[build] {message}", file=sys.stderr, flush=True)


def blender_ext_script() -> Path:
    """Blender's extension command line tool inside the installed bpy wheel (no import of bpy)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise BuildError("bpy is not installed in this Python: run `./mm setup` first")
    found = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError(f"blender_ext.py not found under {Path(spec.origin).parent}")
    return found[-1]


def blender_valid_tags() -> Path:
    """The tag list Blender itself validates extension tags against."""
    script = blender_ext_script()
    scripts = script.parents[3]
    return scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py"


def run_blender_ext(*args: str) -> str:
    cmd = [sys.executable, str(blender_ext_script()), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BuildError(f"blender_ext.py {args[0]} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def _wheel_matches(filename: str, name: str, version: str) -> bool:
    norm = re.sub(r"[-_.]+", "_", name).lower()
    parts = filename[:-4].split("-")
    return len(parts) >= 5 and re.sub(r"[-_.]+", "_", parts[0]).lower() == norm and parts[1] == version


def fetch_wheel(name: str, version: str, platform: str, cache: Path = WHEEL_CACHE) -> Path | None:
    """The cached wheel of ``name==version`` for a Blender platform (downloaded once), or None
    when PyPI has no CPython 3.11 wheel for it."""
    folder = cache / platform
    folder.mkdir(parents=True, exist_ok=True)

    def cached() -> Path | None:
        hits = sorted(p for p in folder.glob("*.whl") if _wheel_matches(p.name, name, version))
        return hits[0] if hits else None

    if (hit := cached()) is not None:
        return hit
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--quiet",
        "--disable-pip-version-check",
        "--no-deps",
        "--only-binary",
        ":all:",
        "--python-version",
        "3.11",
        "--implementation",
        "cp",
        "--dest",
        str(folder),
    ]
    for tag in PLATFORM_TAGS[platform]:
        cmd += ["--platform", tag]
    cmd.append(f"{name}=={version}")
    log(f"downloading {name}=={version} for {platform}")
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        # Not cached as "missing": pip says the same when the index cannot be reached.
        if "No matching distribution" in proc.stderr or "Could not find a version" in proc.stderr:
            return None
        raise BuildError(f"pip download {name}=={version} ({platform}) failed:\n{proc.stderr[-2000:]}")
    if (hit := cached()) is None:
        raise BuildError(f"pip download {name}=={version} ({platform}) left no matching wheel in {folder}")
    return hit


def collect_wheels(platforms: list[str], cache: Path = WHEEL_CACHE) -> dict[str, list[Path]]:
    """Wheels per platform; a platform missing any wheel is dropped with a warning."""
    result = {}
    for platform in platforms:
        wheels, missing = [], []
        for name, version in wheel_pins().items():
            wheel = fetch_wheel(name, version, platform, cache)
            if wheel is None:
                missing.append(f"{name}=={version}")
                break  # the platform is skipped: no need to download the rest
            else:
                wheels.append(wheel)
        if missing:
            log(
                f"WARNING: skipping {platform}: pip found no CPython 3.11 wheel of {', '.join(missing)} "
                "for it (or the package index cannot be reached)"
            )
            continue
        result[platform] = wheels
    return result


def _copy_tree(src: Path, dst: Path) -> None:
    for dirpath, dirnames, filenames in os.walk(src):
        dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS and not d.startswith("."))
        rel = Path(dirpath).relative_to(src)
        for filename in sorted(filenames):
            if filename.startswith(".") or filename.endswith(SKIP_SUFFIXES):
                continue
            (dst / rel).mkdir(parents=True, exist_ok=True)
            shutil.copy2(Path(dirpath) / filename, dst / rel / filename)


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)  # the wheels are large: a hard link when the cache shares the disk
    except OSError:
        shutil.copy2(src, dst)


def staged_manifest(platforms: list[str], wheels: list[str]) -> str:
    """The committed manifest with this build's ``platforms`` and ``wheels`` filled in."""
    text = (ROOT / "blender_manifest.toml").read_text(encoding="utf-8")
    lines = [f"platforms = {json.dumps(platforms)}", "wheels = ["]
    lines += [f'  "./wheels/{w}",' for w in wheels]
    lines.append("]")
    text, n = re.subn(r"(?m)^platforms\s*=.*$", "\n".join(lines), text, count=1)
    if n != 1:
        raise BuildError("blender_manifest.toml has no `platforms = [...]` line to fill in")
    return text + '\n[build]\npaths_exclude_pattern = ["__pycache__/", ".*", "*.pyc"]\n'


def stage(wheels_by_platform: dict[str, list[Path]], stage_dir: Path = STAGE_DIR) -> Path:
    """Copy exactly what the extension needs into ``stage_dir`` (emptied first)."""
    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    stage_dir.mkdir(parents=True)
    for rel in PACKAGE_PATHS:
        src = ROOT / rel
        if src.is_dir():
            _copy_tree(src, stage_dir / rel)
        elif src.is_file():
            shutil.copy2(src, stage_dir / rel)
        else:
            raise BuildError(f"{src} is missing")
    for name in paths.MEDIAPIPE_MODELS:  # verified (md5) or a clear error saying to run ./mm setup
        model = paths.mediapipe_model(name)
        _link(model, stage_dir / model.relative_to(ROOT))
    names = []
    for wheels in wheels_by_platform.values():
        for wheel in wheels:
            if wheel.name not in names:
                names.append(wheel.name)
                _link(wheel, stage_dir / "wheels" / wheel.name)
    leaked = [p for p in stage_dir.rglob("*") if p.relative_to(stage_dir).parts[0] in DEV_ONLY]
    if leaked:
        raise BuildError(f"development-only files staged: {leaked[:5]}")
    # training code (torch) lives in magic_mirror_dev/train/: none of it may ship
    training = [p for p in stage_dir.rglob("*.py")
                if re.search(r"^\s*(import|from)\s+torch\b", p.read_text(encoding="utf-8", errors="replace"), re.M)]
    if training:
        raise BuildError(f"training code (it imports torch) staged: {training[:5]}; it belongs in magic_mirror_dev/train/")
    manifest = staged_manifest(list(wheels_by_platform), names)
    (stage_dir / "blender_manifest.toml").write_text(manifest, encoding="utf-8")
    return stage_dir


def build(
    platforms: list[str] | None = None,
    output_dir: Path = DIST_DIR,
    cache: Path = WHEEL_CACHE,
    stage_dir: Path = STAGE_DIR,
) -> list[Path]:
    """Build one zip per platform into ``output_dir``; returns their paths."""
    platforms = platforms or list(PLATFORM_TAGS)
    unknown = [p for p in platforms if p not in PLATFORM_TAGS]
    if unknown:
        raise BuildError(f"unknown platform {', '.join(unknown)}; choose from {', '.join(PLATFORM_TAGS)}")
    wheels = collect_wheels(platforms, cache)
    if not wheels:
        raise BuildError("no platform has all its wheels: nothing to build")
    staged = stage(wheels, stage_dir)
    tags = str(blender_valid_tags())
    run_blender_ext("validate", "--valid-tags", tags, str(staged))
    output_dir.mkdir(parents=True, exist_ok=True)
    version = re.search(r'(?m)^version\s*=\s*"([^"]+)"', (ROOT / "blender_manifest.toml").read_text()).group(1)
    zips = [output_dir / f"{EXTENSION_ID}-{version}-{p.replace('-', '_')}.zip" for p in wheels]
    for z in zips:
        z.unlink(missing_ok=True)
    run_blender_ext(
        "build", "--source-dir", str(staged), "--output-dir", str(output_dir), "--split-platforms", "--valid-tags", tags
    )
    for z in zips:
        if not z.is_file():
            raise BuildError(f"Blender's build tool did not write {z}")
        run_blender_ext("validate", "--valid-tags", tags, str(z))
        log(f"{z.relative_to(ROOT) if z.is_relative_to(ROOT) else z}: {z.stat().st_size / 1e6:.1f} MB")
    return zips


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="./mm build", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--platforms",
        default=",".join(PLATFORM_TAGS),
        help=f"comma-separated Blender platforms (default: all: {','.join(PLATFORM_TAGS)})",
    )
    parser.add_argument("--output-dir", type=Path, default=DIST_DIR, help="where the zips go (default dist/)")
    args = parser.parse_args(argv)
    try:
        build([p.strip() for p in args.platforms.split(",") if p.strip()], args.output_dir.resolve())
    except (BuildError, paths.ModelFileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
