#!/usr/bin/env bash
# Fleet benchmark (issue 9): the largest number N of full twins (twin.sh --fleet N, each with its
# own namespace, logger and Rerun recorder; by default each whole twin in one process) holding
# RTF 1, 0 overruns and 0 lost messages; --shared: twin.sh --shared (each twin's logger,
# visualizer, monitor, diagnosis in one process); --process-per-node: six processes per twin.
#
#   bash launch_scripts/bench/bench_fleet.sh [--one-process | --shared | --process-per-node] [--window S]
#                                            [--min-twins N] [--max-twins N] [--quick]
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
bash "$REPO/launch_scripts/setup_env.sh"
# shellcheck source=/dev/null
source "$REPO/launch_scripts/env.sh"
exec python "$REPO/launch_scripts/bench/bench_ros.py" --fleet "$@"
