#!/usr/bin/env bash
# The main job on the small default scene: set up, then render `tiny` into out/tiny.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/borebench render tiny -o out/tiny --overwrite "$@"
