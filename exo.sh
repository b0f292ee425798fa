#!/usr/bin/env bash
# One entry for everything: bootstrap a venv (idempotent), set the ROS environment, run.
#   ./exo.sh session [options]   the simulated exoskeleton session (the main job)
#   ./exo.sh test [pytest args]  the whole test suite
#   ./exo.sh bench [options]     the benchmarks (bench/)
#   ./exo.sh <exe> [args]        any executable of the package (paper, bag, joint_drive, ...)
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${EXO_VENV:-$here/.venv}"
python="${EXO_PYTHON:-$(command -v python3.11 || command -v python3)}"

# The stamp changes whenever what the venv must contain changes.
want="$(cat "$here/setup.py" "$here/package.xml" | sha256sum | cut -d' ' -f1)"
if [ ! -x "$venv/bin/python" ]; then
  echo "exo.sh: creating venv $venv" >&2
  "$python" -m venv "$venv"
fi
if [ "$(cat "$venv/.exo-stamp" 2>/dev/null || true)" != "$want" ]; then
  echo "exo.sh: installing exo_pneumatic and its dependencies into $venv" >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    -e "$here[ros,plots,live,test]"
  echo "$want" > "$venv/.exo-stamp"
fi

# ament_index_python finds the message packages of the PyPI wheels under the venv prefix.
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$venv:"*) ;;
  *) export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export PYTHONUNBUFFERED=1

cmd="${1:-session}"
[ $# -gt 0 ] && shift
case "$cmd" in
  test) cd "$here" && exec "$venv/bin/python" -m pytest "$@" ;;
  bench) cd "$here" && exec "$venv/bin/python" bench/run.py "$@" ;;
  *) exec "$venv/bin/exo-pneumatic" "$cmd" "$@" ;;
esac
