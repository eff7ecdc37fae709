#!/usr/bin/env bash
# The issue's full flood: 10 s of speed commands at 10 kHz and simulator parameter sets at
# 100/s into a running twin (logger on); prints the figures. The suite runs the same test for 2 s.
#
#   bash launch_scripts/flood.sh [SECONDS]
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$REPO"
VIBSEP_FLOOD_S="${1:-10}" exec bash launch_scripts/test.sh tests/system/test_twin_flood.py -q -s \
    -p no:warnings
