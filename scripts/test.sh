#!/usr/bin/env bash
# The whole check, from a fresh clone: set-up, lint, type-check, tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The report's browser test needs Chromium (Debian's package); install it where it is missing.
if ! command -v chromium >/dev/null && ! command -v chromium-browser >/dev/null; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && apt-get install -y -qq chromium >/dev/null
  else
    sudo apt-get update -qq && sudo apt-get install -y -qq chromium >/dev/null
  fi
fi
. .venv/bin/activate
ruff check .
ruff format --check .
mypy
# Two processes, a test file each at a time (its module fixtures are built once).
python -m pytest -q -n "${TEST_WORKERS:-2}" --dist loadfile --durations=20 "$@"
