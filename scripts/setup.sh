#!/usr/bin/env bash
# One-time set-up of a fresh machine: system libraries, a virtual environment, torch pinned, the package,
# every Python package at the version in constraints.txt (the lock the suite passed with;
# scripts/lock.sh refreshes it).
# Usage: scripts/setup.sh [--with-browser]   (the browser is Debian's chromium, for the UI tests)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
PYTHON="${PYTHON:-python3}"
TORCH_PIN="torch==2.13.0"   # the CPU build; an unpinned torch pulls a multi-GB CUDA build
LOCK=constraints.txt

want_browser=0
[ "${1:-}" = "--with-browser" ] && want_browser=1

apt_updated=0
apt_install() {
  if [ "$(id -u)" != "0" ] || ! command -v apt-get >/dev/null; then
    echo "setup: please install the system packages: $*" >&2
    return 0
  fi
  if [ "$apt_updated" = 0 ]; then apt-get update -qq; apt_updated=1; fi
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}

# open3d needs libusb-1.0 at import time.
if ! ldconfig -p | grep -q 'libusb-1.0.so.0'; then
  echo "setup: installing libusb-1.0 (needed by open3d)"
  apt_install libusb-1.0-0
fi
if [ "$want_browser" = 1 ] && [ ! -x /usr/bin/chromium ]; then
  echo "setup: installing Debian's chromium (for the browser tests)"
  apt_install chromium
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip"
$PIP install -q --upgrade pip
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
  echo "setup: installing $TORCH_PIN"
  $PIP install -q -c "$LOCK" "$TORCH_PIN"
fi
echo "setup: installing sfm-workbench and its dependencies (versions from $LOCK)"
$PIP install -q -c "$LOCK" -e ".[test]"
"$VENV/bin/rerun" analytics disable >/dev/null 2>&1 || true
touch "$VENV/.installed"
echo "setup: done ($VENV)"
