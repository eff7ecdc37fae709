# Source this file (bash) to get the vibsep environment: the venv, rclpy from the ROS wheels
# without re-execution, the colcon-built vibsep_ros package, local-only DDS discovery.
#
#   source launch_scripts/env.sh
#
# launch_scripts/setup_env.sh writes the file it sources.
_vibsep_env="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/.venv/vibsep_env.sh"
if [ -f "$_vibsep_env" ]; then
    # shellcheck source=/dev/null
    source "$_vibsep_env"
    unset _vibsep_env
else
    echo "env.sh: $_vibsep_env is missing; run bash launch_scripts/setup_env.sh first" >&2
    unset _vibsep_env
    return 1 2>/dev/null || exit 1
fi
