#!/usr/bin/env bash
# Install Debian's Chromium for the browser tests when it is missing (the tests drive it with Playwright,
# which must not download a browser of its own). Needs root or sudo; a no-op when Chromium is there.
set -euo pipefail
if command -v chromium >/dev/null 2>&1 || [ -x /usr/bin/chromium ]; then
  exit 0
fi
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q chromium
