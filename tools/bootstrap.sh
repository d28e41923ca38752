#!/usr/bin/env bash
# Create or reuse the project environments and fetch the registry model files.
#   .venv/        everything in requirements.txt (bpy 5.0.1): the whole test suite, the CLI, the build
#   .venv-bpy42/  the same without torch, with the newest Blender 4.2 LTS bpy (BPY_LTS below): the
#                 Blender tests run on it too, since the manifest promises Blender 4.2 and later
#                 (MM_LTS=0 skips it)
# Idempotent: a stamp holding the hash of what was installed skips pip when nothing changed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
BPY_LTS="4.2.23"  # newest bpy 4.2.x on PyPI (pip index versions bpy)
PY="${MM_PYTHON:-python3.11}"
if ! command -v "$PY" >/dev/null 2>&1; then PY=python3; fi
if ! "$PY" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null; then
  echo "error: Magic Mirror needs Python 3.11 (bpy 4.2 and 5.0 are built for it); set MM_PYTHON to a python3.11" >&2
  exit 1
fi

# make_venv DIR REQUIREMENTS_TEXT: create DIR and install the requirements unless its stamp matches
make_venv() {
  local venv="$1" reqs="$2"
  local stamp="$venv/.mm-stamp" want
  want="$(printf '%s\n' "$reqs" | cat - constraints.txt | sha256sum | cut -d' ' -f1)"
  if [ ! -x "$venv/bin/python" ]; then
    echo "[setup] creating $venv" >&2
    "$PY" -m venv "$venv"
  fi
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "[setup] installing requirements into $(basename "$venv") (first run takes a few minutes)" >&2
    local file
    file="$(mktemp)"
    printf '%s\n' "$reqs" > "$file"
    # (this machine's pip config names local indexes that may not exist: drop pip's notes about them)
    "$venv/bin/python" -m pip install -q -r "$file" -c constraints.txt 2>&1 \
      | { grep -v "is ignored: it is neither a file nor a directory" || true; } >&2
    rm -f "$file"
    echo "$want" > "$stamp"
  fi
}

make_venv "$root/.venv" "$(cat requirements.txt)"
if [ "${MM_LTS:-1}" != "0" ]; then
  make_venv "$root/.venv-bpy42" "$(grep -v -E '^(bpy|torch)==' requirements.txt; echo "bpy==$BPY_LTS")"
fi
"$root/.venv/bin/python" -m magic_mirror_addon.setup_models >&2
