#!/usr/bin/env bash
# The main job on the small default scene: set up, then render `tiny`, reconstruct it with
# the videoscope-unwrap method and score the result against the truth, into out/tiny.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/borebench run tiny -o out/tiny --overwrite "$@"
