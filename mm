#!/usr/bin/env bash
# Magic Mirror project entry point. Every command creates or reuses .venv/ first (tools/bootstrap.sh).
#   ./mm demo            run the main job end to end on the embedded default (writes out/demo/)
#   ./mm test [ARGS]     the whole test suite on bpy 5.0.1 (.venv), then its Blender tests on bpy 4.2 LTS
#                        (.venv-bpy42, `-m blender`); pytest ARGS go to both runs
#   ./mm bench STAGE     benchmarks (magic_mirror_dev/bench/STAGE.py)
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
  test)
    rc=0
    "$py" -m pytest -q "$@" || rc=$?
    if [ -x "$root/.venv-bpy42/bin/python" ] && [ "${MM_LTS:-1}" != "0" ]; then
      echo "[test] the Blender tests again on bpy $("$root/.venv-bpy42/bin/python" -c 'import importlib.metadata as m; print(m.version("bpy"))')" >&2
      lts=0
      "$root/.venv-bpy42/bin/python" -m pytest -q -m blender "$@" || lts=$?
      [ "$lts" = 5 ] && lts=0  # no Blender test among the selected ones
      [ "$rc" = 0 ] && rc=$lts
    fi
    exit "$rc" ;;
  bench) exec "$py" -m magic_mirror_addon bench "$@" ;;
  build) exec "$py" tools/build_extension.py "$@" ;;
  setup) exit 0 ;;
  cli)   exec "$py" -m magic_mirror_addon "$@" ;;
  *) sed -n '2,9p' "$0"; exit 2 ;;
esac
