#!/usr/bin/env bash
# Create or reuse the project environment in .venv/ and fetch the registry model files.
# Idempotent: a stamp holding the hash of requirements.txt + constraints.txt skips pip when nothing changed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
PY="${MM_PYTHON:-python3.11}"
if ! command -v "$PY" >/dev/null 2>&1; then PY=python3; fi
if ! "$PY" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null; then
  echo "error: Magic Mirror needs Python 3.11 (bpy 5.0.1 is built for it); set MM_PYTHON to a python3.11" >&2
  exit 1
fi
venv="$root/.venv"
stamp="$venv/.mm-stamp"
want="$(cat requirements.txt constraints.txt | sha256sum | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating $venv" >&2
  "$PY" -m venv "$venv"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "[setup] installing requirements into .venv (first run takes a few minutes)" >&2
  # (this machine's pip config names local indexes that may not exist: drop pip's notes about them)
  "$venv/bin/python" -m pip install -q -r requirements.txt -c constraints.txt 2>&1 \
    | { grep -v "is ignored: it is neither a file nor a directory" || true; } >&2
  echo "$want" > "$stamp"
fi
"$venv/bin/python" -m magic_mirror_addon.setup_models >&2
