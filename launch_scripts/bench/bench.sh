#!/usr/bin/env bash
# All benchmarks, printed as figures and ratios measured in this one run on this machine:
#   1. the core: real-time factors (fixed-step, adaptive, naive sympy+solve_ivp, MuJoCo), cost
#      per evaluation and per step, sweep throughput (launch_scripts/bench/bench.py);
#   2. the live twin: simulator (with and without the IMUs) and motor CPU at real time as ratios
#      against the bare physics, overruns, first pose after start, command latency, fastest
#      real-time factor, and a full twin.sh (logger, visualizer, monitor, diagnosis) per
#      process (launch_scripts/bench/bench_ros.py, picture in out/bench_ros.png);
#   2b. the cost floor: a full twin.sh (one process) and a twin.sh --process-per-node beside
#      bare rclpy processes moving the same messages at the same rates and batching (no
#      physics), the whole twin and each process as a ratio to its floor
#      (launch_scripts/bench/bench_floor.py);
#   3. the logger: throughput and CPU at the twin's rates, loss under a 10x burst
#      (launch_scripts/bench/bench_logger.py);
#   4. the fleet: the largest number of full twins (twin.sh --fleet N) holding real time
#      with 0 overruns and 0 lost messages, and the CPU per twin at each N
#      (launch_scripts/bench/bench_fleet.sh);
#   5. start-up: whole processes of `vibsep --help` and `vibsep simulate --duration 8` against
#      the bare interpreter and the numba floor (launch_scripts/bench/bench_startup.py).
#
#   bash launch_scripts/bench/bench.sh [--quick]
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
bash "$repo/launch_scripts/setup_env.sh"
# shellcheck source=/dev/null
source "$repo/launch_scripts/env.sh"
quick=()
logger_args=()
fleet_args=()
if [ "${1:-}" = "--quick" ]; then
    quick=(--quick)
    logger_args=(--window 5 --burst 5)
    fleet_args=(--window 10 --max-twins 3)
fi
cd "$repo"
echo "== core =="
python launch_scripts/bench/bench.py "${quick[@]}"
echo
echo "== live twin =="
python launch_scripts/bench/bench_ros.py "${quick[@]}"
echo
echo "== cost floor =="
python launch_scripts/bench/bench_floor.py "${quick[@]}"
python launch_scripts/bench/bench_floor.py --process-per-node "${quick[@]}"
echo
echo "== logger =="
python launch_scripts/bench/bench_logger.py "${logger_args[@]}"
echo
echo "== fleet =="
python launch_scripts/bench/bench_ros.py --fleet "${fleet_args[@]}"
echo
echo "== start-up =="
python launch_scripts/bench/bench_startup.py "${quick[@]}"
