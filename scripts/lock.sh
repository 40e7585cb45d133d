#!/usr/bin/env bash
# Refresh constraints.txt, the lock of every package version that scripts/setup.sh installs.
# Usage: scripts/lock.sh   (then run `make test` on the new lock before committing it)
# It resolves the project's requirements afresh in a throw-away venv (no lock applied) and writes
# the versions that resolved, so that every later fresh machine installs exactly these.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
TORCH_PIN="$(sed -n 's/^TORCH_PIN="\(.*\)".*/\1/p' scripts/setup.sh)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$PYTHON" -m venv "$tmp/venv"
PIP="$tmp/venv/bin/python -m pip"
$PIP install -q --upgrade pip
$PIP install -q "$TORCH_PIN"
$PIP install -q -e ".[test]"
{
  echo "# The package versions the test suite passed with: scripts/setup.sh installs with this file"
  echo "# as pip constraints. Refresh: bash scripts/lock.sh, then make test. Resolved on"
  echo "# $(date -u +%Y-%m-%d) with $("$tmp/venv/bin/python" -V) on $(uname -m)."
  # a local version label (torch's +cpu) is left to the pin in setup.sh
  $PIP freeze --exclude-editable | sed 's/^\(torch==[^+]*\)+.*/\1/' | LC_ALL=C sort -f
} > constraints.txt.tmp
mv constraints.txt.tmp constraints.txt
echo "lock: wrote constraints.txt ($(grep -vc '^#' constraints.txt) packages)"
