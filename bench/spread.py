"""Run-to-run spread: one method repeated on one dataset, and how far each metric moves.

Two uninterrupted runs of a method on the same dataset need not agree (threads finishing in
another order inside pycolmap's extraction, matching and bundle adjustment), so a gate
cannot tell a regression from noise without knowing how much a metric moves by itself.
`repeat_method` runs the method N times into fresh run folders, scores each and writes
`spread.json`; `borebench gate --spread` widens every relative rule's allowance to that
spread (a regression is a change beyond it).
"""

from __future__ import annotations

import logging
import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from formats.errors import InputError
from formats.files import read_json_object, write_json

log = logging.getLogger(__name__)

SPREAD_FILE = "spread.json"


def metric_spread(scores: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each metric's values over the repeats (scores.json contents) and their spread:
    mean, sample standard deviation, min, max, range (max − min). A metric missing from
    some repeats keeps the values it has (`n` says how many)."""
    values: dict[str, list[float]] = {}
    for s in scores:
        for m in s["metrics"]:
            v = m.get("value")
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
                values.setdefault(m["name"], []).append(float(v))
    out = {}
    for name, vs in values.items():
        a = np.asarray(vs)
        out[name] = {
            "n": len(a),
            "values": vs,
            "mean": float(a.mean()),
            "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
            "min": float(a.min()),
            "max": float(a.max()),
            "range": float(a.max() - a.min()),
        }
    return out


def repeat_method(
    dataset: Path, method: str, times: int, out: Path, set_items: list[str] | None = None
) -> Path:
    """Run `method` on `dataset` `times` times into OUT/run-1 … run-N (each from scratch,
    each in its own `borebench reconstruct` process, so its cost and peak memory are its
    own; a repeat already complete and scored is kept, so an interrupted call resumes),
    score each, and write OUT/spread.json. A failed repeat is listed, not scored.
    `set_items`: STAGE.KEY=VALUE changes, as `reconstruct --set` takes them."""
    from pipeline.runner import parse_changes, plan

    from .score import score_run

    if times < 2:
        raise InputError(f"--times {times}: a spread needs at least 2 repeats")
    changes = parse_changes(set_items or [])
    plan(method, changes)  # a bad method or change: refused before the first run
    dataset, out = Path(dataset), Path(out)
    scene = read_json_object(dataset / "metadata.json", "a dataset's metadata.json").get("name")
    out.mkdir(parents=True, exist_ok=True)
    scores, failed = [], []
    for k in range(1, times + 1):
        run = out / f"run-{k}"
        done = run / "scores.json"
        if done.is_file():
            scores.append(read_json_object(done, "scores.json"))
            continue
        shutil.rmtree(run, ignore_errors=True)  # a repeat never resumes another's stages
        args = [sys.executable, "-m", "bench.cli", "reconstruct", str(dataset), "--method"]
        args += [method, "-o", str(run), *(f"--set={item}" for item in set_items or [])]
        done_ok = subprocess.run(args, capture_output=True, text=True)
        record = run / "run.json"
        status = read_json_object(record, "run.json") if record.is_file() else {}
        if done_ok.returncode != 0 or status.get("status") != "complete":
            reason = status.get("reason") or (done_ok.stderr.strip().splitlines() or ["?"])[-1]
            failed.append({"repeat": k, "reason": reason})
            log.warning("repeat %d failed: %s", k, reason)
            continue
        content, _, _ = score_run(dataset, run)
        write_json(done, content)
        scores.append(content)
    path = out / SPREAD_FILE
    write_json(
        path,
        {
            "dataset": str(dataset),
            "scene": scene,
            "method": method,
            "repeats": times,
            "scored": len(scores),
            "failed": failed,
            "changes": changes or {},
            "metrics": metric_spread(scores),
        },
    )
    return path


def read_spreads(paths: list[Path]) -> dict[tuple[str, str, str], float]:
    """(scene, method, metric) → the metric's range over the repeats, from spread.json
    files (`repeat_method`)."""
    out: dict[tuple[str, str, str], float] = {}
    for path in paths:
        data = read_json_object(path, "a spread.json (borebench repeat)")
        scene, method, metrics = data.get("scene"), data.get("method"), data.get("metrics")
        if (
            not isinstance(scene, str)
            or not isinstance(method, str)
            or not isinstance(metrics, dict)
        ):
            raise InputError(f"{path}: expected fields 'scene', 'method' and 'metrics'")
        for name, stats in metrics.items():
            out[(scene, method, name)] = float(stats["range"])
    return out
