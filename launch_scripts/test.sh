#!/usr/bin/env bash
# The whole test suite: set up (fast when nothing changed), then pytest.
#
#   bash launch_scripts/test.sh [pytest arguments ...]
#   bash launch_scripts/test.sh tests/system -x     # paths given: only those
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$REPO/launch_scripts/setup_env.sh"
# shellcheck source=/dev/null
source "$REPO/launch_scripts/env.sh"
# The Rerun web-viewer screenshot test needs Debian's chromium; without root it skips, saying why.
bash "$REPO/launch_scripts/install_browser.sh" || true
cd "$REPO"
for arg in "$@"; do
    case "$arg" in tests|tests/*) exec python -m pytest "$@" ;; esac
done
exec python -m pytest tests "$@"
