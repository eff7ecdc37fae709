#!/usr/bin/env bash
# Benchmarks of the live twin: CPU and overruns at real time, command latency, fastest RTF.
#
#   bash launch_scripts/bench/bench_ros.sh [--window S] [--quick]
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
bash "$REPO/launch_scripts/setup_env.sh"
# shellcheck source=/dev/null
source "$REPO/launch_scripts/env.sh"
exec python "$REPO/launch_scripts/bench/bench_ros.py" "$@"
