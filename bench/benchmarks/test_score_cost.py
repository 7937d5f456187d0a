"""What scoring costs: `borebench score DATASET RUN` end to end (imports, alignment, ICP,
distances, heatmaps, scores.json), as a user runs it (issue 14: ≤ 10 s on `tiny`, ≤ 60 s
on `copper-15mm`). The `tiny` dataset and run are made here; another dataset and run can
be timed with BOREBENCH_SCORE_CASES="DATASET:RUN[,DATASET:RUN…]" (e.g. a copper-15mm
render and its videoscope-unwrap run)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

BOREBENCH = str(Path(sys.executable).with_name("borebench"))


def _cases() -> list[str]:
    extra = os.environ.get("BOREBENCH_SCORE_CASES", "")
    return ["tiny", *(c for c in extra.split(",") if c)]


@pytest.mark.parametrize("case", _cases())
def test_score_cost(benchmark, request, case):
    if case == "tiny":
        dataset, run = request.getfixturevalue("tiny_run")
    else:
        dataset, run = (Path(p) for p in case.split(":", 1))
    args = [BOREBENCH, "score", str(dataset), str(run)]
    benchmark.extra_info["case"] = case
    benchmark.pedantic(
        lambda: subprocess.run(args, check=True, capture_output=True), rounds=1, iterations=1
    )
