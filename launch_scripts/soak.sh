#!/usr/bin/env bash
# Soak run of the full twin: memory and CPU of every node each 10 s, then the checks of
# launch_scripts/soak.py (nothing lost, real time, pose count, RSS growth). Exit 0 when all pass.
#
#   bash launch_scripts/soak.sh [--duration 600] [--out DIR]
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$REPO/launch_scripts/setup_env.sh"
# shellcheck source=/dev/null
source "$REPO/launch_scripts/env.sh"
exec python "$REPO/launch_scripts/soak.py" "$@"
