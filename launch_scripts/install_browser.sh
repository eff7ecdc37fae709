#!/usr/bin/env bash
# Idempotent: install Debian's chromium (headless screenshots of the Rerun web viewer).
#
#   bash launch_scripts/install_browser.sh
#
# Does nothing when /usr/bin/chromium exists. Otherwise installs it with apt-get when running
# as root (as on developer machines and in CI). Without root or apt-get it says so and exits 1;
# the screenshot test then skips with that reason.
set -euo pipefail
if [ -x /usr/bin/chromium ]; then
    exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    echo "install_browser: chromium missing and no root apt-get; install Debian's chromium package" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
echo "install_browser: installing chromium with apt-get" >&2
apt-get update -qq
apt-get install -y -qq --no-install-recommends chromium >/dev/null
[ -x /usr/bin/chromium ]
