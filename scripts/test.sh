#!/usr/bin/env bash
# Install everything the tests need (venv, Python deps, mosquitto) and run the suite.
# Usage: bash scripts/test.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -e '.[test]'
# The MQTT tests start their own mosquitto on a free loopback port; without the binary they
# fail under CI=true and are skipped elsewhere (tests/helpers/mqtt.py).
have_mosquitto() { command -v mosquitto >/dev/null 2>&1 || [ -x /usr/sbin/mosquitto ]; }
if ! have_mosquitto; then
  echo "installing mosquitto (Debian package) for the MQTT tests..."
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq >/dev/null
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq mosquitto mosquitto-clients >/dev/null
  have_mosquitto || { echo "mosquitto is still missing after apt-get install" >&2; exit 1; }
fi
export PATH="$PWD/.venv/bin:$PATH"
export MAVLINK20=1
# Static checks first (fast): lint, types of the pure packages, the import layering and cycles.
echo "ruff:"; .venv/bin/ruff check --no-cache .
echo "mypy (uavworld, protocol):"; .venv/bin/mypy --no-incremental
echo "import-linter:"
if ! li_out="$(.venv/bin/lint-imports --no-cache 2>&1)"; then
  echo "$li_out" >&2; echo "import-linter: contracts broken" >&2; exit 1
fi
echo "$li_out" | sed -n '/^Contracts/,$p'
exec .venv/bin/python -m pytest -q -p no:cacheprovider "$@"
