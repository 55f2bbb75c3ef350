#!/usr/bin/env bash
# Installs everything the test suite needs on a fresh Debian machine: Debian packages (only those
# missing), the Python package with its dev extras, and the npm tools the tests call.
set -euo pipefail
cd "$(dirname "$0")/.."

DEB_PACKAGES=(mosquitto openssl cmake gcc g++ make gcc-arm-none-eabi libnewlib-arm-none-eabi nanopb libcmocka-dev chromium)
missing=()
for pkg in "${DEB_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

python3 -m pip install -q --disable-pip-version-check -e ".[dev]"

# buf (lint of the contract) and playwright-core (dashboard browser test) come from npm; versions
# are pinned in package.json / package-lock.json.
if [ -f package.json ]; then
  npm ci --silent --no-audit --no-fund
fi
