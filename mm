#!/usr/bin/env bash
# Magic Mirror project entry point. Every command creates or reuses .venv/ first (tools/bootstrap.sh).
#   ./mm demo            run the main job end to end on the embedded default (writes out/demo/)
#   ./mm test [ARGS]     run the whole test suite (pytest ARGS)
#   ./mm bench STAGE     benchmarks (BRIEF section 5)
#   ./mm build           build the installable Blender extension zip into dist/
#   ./mm setup           only create the environment and fetch the model files
#   ./mm cli ARGS        python -m magic_mirror_addon ARGS
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$root"
"$root/tools/bootstrap.sh"
py="$root/.venv/bin/python"
cmd="${1:-help}"; shift || true
case "$cmd" in
  demo)  exec "$py" -m magic_mirror_addon demo "$@" ;;
  test)  exec "$py" -m pytest -q "$@" ;;
  bench) exec "$py" -m magic_mirror_addon bench "$@" ;;
  build) exec "$py" tools/build_extension.py "$@" ;;
  setup) exit 0 ;;
  cli)   exec "$py" -m magic_mirror_addon "$@" ;;
  *) sed -n '2,9p' "$0"; exit 2 ;;
esac
