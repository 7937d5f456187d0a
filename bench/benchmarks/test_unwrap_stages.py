"""Unwrap + stitch as a run does them (issue 15: ≥ 50 frames/s on copper-15mm): the two
stages' `main` on a finished videoscope-unwrap run's frames, model and fit, frame reading
and panorama writing included (test_unwrap_throughput.py times the kernels alone). The `tiny`
run is the benchmarks' shared one (conftest.py); others are timed with
BOREBENCH_UNWRAP_RUNS="RUN[,RUN…]" (e.g. a copper-15mm run). The stages write into a
temporary folder; the run is left as it is."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from pipeline import stitch, unwrap


def _cases() -> list[str]:
    extra = os.environ.get("BOREBENCH_UNWRAP_RUNS", "")
    return ["tiny", *(c for c in extra.split(",") if c)]


def unwrap_and_stitch(run: Path, out: Path) -> int:
    """Both stages with their method's presets on `run`'s inputs, into `out`: strips made."""
    mask = run / "frames_mask.png"
    inputs = {
        "images": run / "sfm" / "images",
        "mask": mask if mask.is_file() else None,
        "sparse": run / "sparse",
        "fit": run / "fit.json",
    }
    unwrap.main(unwrap.confs["paper"], inputs, out)
    stitch.main(stitch.confs["weighted"], {**inputs, "unwrap": out / "unwrap.json"}, out)
    return len(json.loads((out / "unwrap.json").read_text())["strips"])


@pytest.mark.parametrize("case", _cases())
def test_unwrap_and_stitch_as_run(benchmark, request, tmp_path, per_second, case):
    run = request.getfixturevalue("tiny_run")[1] if case == "tiny" else Path(case)
    strips = benchmark.pedantic(unwrap_and_stitch, args=(run, tmp_path), rounds=1, iterations=1)
    assert strips > 0 and (tmp_path / "panorama.png").is_file()
    benchmark.extra_info.update(case=case, strips=strips)
    per_second("frames_per_s", strips)
