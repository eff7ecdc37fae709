#!/usr/bin/env bash
# Benchmarks of the vibsep core: real-time factors (fixed-step, adaptive, naive sympy+solve_ivp,
# MuJoCo), cost per evaluation and per step, sweep throughput, and their ratios.
#
#   launch_scripts/bench.sh [--quick]
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -x "$repo/.venv/bin/python" ]; then
    bash "$repo/launch_scripts/setup_env.sh"
fi
# shellcheck source=/dev/null
source "$repo/launch_scripts/env.sh"
exec python "$repo/launch_scripts/bench.py" "$@"
