#!/usr/bin/env bash
# Run the live twin: simulator, motor drive and, when installed, the MCAP logger and the
# Rerun recorder, as one supervised group. Ctrl-C or --duration stops it (exit 0).
#
#   bash launch_scripts/twin.sh [--duration S] [--namespace NS] [--rtf F] [--speed RAD_S]
#                               [--out DIR] [--no-log] [--no-rerun] [--no-clock] [--no-sensors]
#                               [--fleet N] [--one-process | --shared | --process-per-node]
#                               [--network] [--no-monitor] [--follow NS]
#                               [--respawn] [--strict]
# Several twins in one DDS domain: one /clock per domain, so pass --no-clock to all but one
# (--fleet N does that itself: only NS_1 publishes /clock). --follow NS: a twin beside machine NS
# (drive follows NS's shaft speed, monitor/deviation compares the figures).
# Layout: by default each whole twin (simulator, motor, logger, visualizer, monitor, diagnosis)
# is one process: its nodes' messages stay inside it, DDS still carries every topic to outside
# subscribers. It trades isolation for CPU: a node that dies (or hangs, or stalls the one
# executor) stops the twin's process, and with --respawn the whole process restarts (the
# simulator from rest, the drive's commands restored, the bag continued).
# --process-per-node: each node in a process of its own (costliest; a dying node takes only
# itself down, --respawn restarts only it). --shared: each twin's logger, visualizer, monitor and
# diagnosis in one process, the simulator and motor in one each. --one-process: the default.
# --respawn: a node that dies is restarted (backoff 0.2 s doubling to 30 s), not the end of the run.
# --fleet N estimates the CPU the twins need (vibsep_ros.supervisor.budget) and warns when they
# will not fit; --strict then refuses to start (exit 2, one line).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$REPO/launch_scripts/setup_env.sh"
# shellcheck source=/dev/null
source "$REPO/launch_scripts/env.sh"
# The twin's Fast DDS profile (participant lease and announcement period, writers' heartbeat
# period: how soon a peer finds the twin again after a cut link; doc/operations.md), unless the
# user chose a profile file of their own (either variable, or Fast DDS's file in the working
# directory).
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}${FASTDDS_DEFAULT_PROFILES_FILE:-}" ] \
    && [ ! -e DEFAULT_FASTRTPS_PROFILES.xml ] && [ ! -e DEFAULT_FASTDDS_PROFILES.xml ]; then
    export FASTRTPS_DEFAULT_PROFILES_FILE="$REPO/ros_ws/src/vibsep_ros/config/fastdds_twin.xml"
    export FASTDDS_DEFAULT_PROFILES_FILE="$FASTRTPS_DEFAULT_PROFILES_FILE"  # Fast DDS 3's name
fi
exec python -m vibsep_ros.supervisor.main "$@"
