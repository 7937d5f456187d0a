#!/usr/bin/env bash
# The performance suite: every benchmark in bench/benchmarks, saved as JSON under
# .benchmarks/ and compared with the previous saved run (when there is one).
# Extra arguments go to pytest, e.g. -k kernels, or -m "not slow" to leave out the sweep.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
store=.benchmarks
compare=()
if compgen -G "$store/*/*.json" >/dev/null; then compare=(--benchmark-compare); fi
exec .venv/bin/python -m pytest bench/benchmarks --benchmark-enable --benchmark-autosave \
    --benchmark-storage="$store" "${compare[@]}" "$@"
