#!/usr/bin/env bash
# Set up, then run the main job on a built-in example: simulate a drive with a controller fault
# and a system fault (and a nominal one), analyse them with the shipped monitors, write the
# report to ./demo/report/index.html.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/anomon-forensics demo --out demo "$@"
