#!/usr/bin/env bash
# Set up and run the tool on the bundled example drive.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/anomon-forensics inspect tests/fixtures/example.mcap --align "$@"
