"""The runner: one loop that runs a method's steps into a run folder.

For each step it resolves the declared inputs (observed files or earlier stages'
outputs), skips the stage if it finished before with the same key (conf, inputs, code),
times it and runs the checks that follow it. `run.json` is written at the start (status
"running") and again at the end ("complete" or "failed" with the reason), with the full
conf, its hash, the hash of the observed input, per-stage timings, peak memory and
versions. An interrupted run resumes where it stopped.
"""

from __future__ import annotations

import importlib
import json
import logging
import resource
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from formats.errors import InputError
from formats.files import read_json_object, write_json
from formats.layout import DATASET, RUN
from formats.observed import observed_dir, observed_hash, read_camera, read_inspection
from formats.threads import hold_libraries
from formats.versions import versions
from formats.video import check_video

from .methods import METHODS, Method, MinRegistered
from .stage import (
    Produced,
    RunFailed,
    StageConf,
    check_module,
    code_identity,
    conf_hash,
    is_done,
    mark_done,
    resolve_inputs,
    stage_key,
    timed,
    with_changes,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlannedStep:
    name: str
    module: ModuleType
    preset: str
    conf: StageConf
    checks: tuple[MinRegistered, ...]


@dataclass
class RunResult:
    path: Path
    status: str
    reason: str | None
    timings: dict[str, float]


def stage_module(stage: str) -> ModuleType:
    """The stage module `pipeline.<stage>` (or a dotted module path of one elsewhere),
    checked to declare what a stage declares."""
    name = stage if "." in stage else f"{__package__}.{stage}"
    return check_module(importlib.import_module(name))


def method_of(name: str) -> Method:
    if name not in METHODS:
        raise InputError(f"unknown method {name!r} (methods: {', '.join(sorted(METHODS))})")
    return METHODS[name]


def plan(method: str, changes: dict[str, dict[str, Any]] | None = None) -> list[PlannedStep]:
    """The method's steps with their confs, `changes` (step → key → value) applied and
    type-checked; each stage's inputs must be made by an earlier step."""
    steps, made = [], set()
    for step in method_of(method).steps:
        module = stage_module(step.stage)
        if module.NAME in {s.name for s in steps}:
            raise TypeError(f"method {method}: two steps named {module.NAME}")
        for key, where in module.INPUTS.items():
            if isinstance(where, Produced) and not where.optional and where.name not in made:
                raise TypeError(f"method {method}: {module.NAME}'s input {key} is made by no step")
        conf = module.confs[step.preset]
        steps.append(PlannedStep(module.NAME, module, step.preset, conf, step.checks))
        made |= set(module.OUTPUTS)
    unknown = sorted(set(changes or {}) - {s.name for s in steps})
    if unknown:
        raise InputError(f"method {method}: no stage {unknown[0]!r} to change")
    return [
        PlannedStep(
            s.name,
            s.module,
            s.preset,
            with_changes(s.module, s.conf, changes[s.name], f"method {method}"),
            s.checks,
        )
        if s.name in (changes or {})
        else s
        for s in steps
    ]


def parse_changes(items: list[str]) -> dict[str, dict[str, Any]]:
    """--set STAGE.KEY=VALUE items (VALUE as JSON, else text) as `plan`'s changes (which
    type-checks them)."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        target, eq, text = item.partition("=")
        stage, dot, key = target.partition(".")
        if not (eq and dot and stage and key):
            raise InputError(f"--set {item!r}: expected STAGE.KEY=VALUE, e.g. frames.per_second=10")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out.setdefault(stage, {})[key] = value
    return out


def method_record(method: str, steps: list[PlannedStep]) -> dict[str, Any]:
    """What run.json says of the method: its source, each step and its full conf."""
    return {
        "source": method_of(method).source,
        "steps": [
            {
                "name": s.name,
                "stage": s.module.__name__.rpartition(".")[2],
                "preset": s.preset,
                "checks": [c.to_json() for c in s.checks],
            }
            for s in steps
        ],
        "stages": {s.name: s.conf.model_dump(mode="json") for s in steps},
    }


def run_stage(
    module: ModuleType, conf: StageConf, inputs: dict[str, Path | None], out: Path
) -> bool:
    """Run one stage into `out` unless it finished before with the same key; whether it
    was skipped."""
    key = stage_key(module.NAME, conf, inputs)
    if is_done(out, module.NAME, key):
        log.info("%s: done already", module.NAME)
        return True
    result = module.main(conf, inputs, out)
    if not Path(result).exists():
        raise RuntimeError(f"stage {module.NAME} returned {result}, which it did not write")
    mark_done(out, module.NAME, key)
    return False


def peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def dense_record(out: Path) -> dict[str, Any] | None:
    """Which dense path ran (DESIGN: recorded in run.json), where a method has one."""
    import pycolmap

    mesh_json = out / RUN.mesh_record
    if not (out / "dense").is_dir() or not mesh_json.is_file():
        return None
    return {
        "path": read_json_object(mesh_json, "mesh.json").get("path"),
        "pycolmap_has_cuda": pycolmap.has_cuda,
    }


def check_observed(source: Path) -> Path:
    """The observed folder of a dataset or of real footage, its files checked (bad input
    fails here, in one line, before anything is written)."""
    observed = observed_dir(source)
    width, height = check_video(observed / DATASET.video)
    camera = read_camera(observed / DATASET.camera)
    if (camera.width, camera.height) != (width, height):
        raise InputError(
            f"{observed / DATASET.camera}: fields 'width', 'height' are "
            f"{camera.width}×{camera.height}, but {observed / DATASET.video} is "
            f"{width}×{height} (the camera must be the one that filmed it)"
        )
    read_inspection(observed / DATASET.inspection)
    return observed


def reconstruct(
    source: Path, method: str, out: Path, changes: dict[str, dict[str, Any]] | None = None
) -> RunResult:
    """Run `method` on a dataset (or a folder of observed files) into the run folder `out`."""
    observed = check_observed(source)
    steps = plan(method, changes)
    hold_libraries("cv2", "open3d")  # pycolmap: its stages' options
    conf = method_record(method, steps)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {
        "method": method,
        "conf": conf,
        "conf_hash": conf_hash(conf),
        "input": {"observed": str(observed.resolve()), "observed_hash": observed_hash(observed)},
        "versions": versions("pycolmap", "open3d", "opencv"),
        "code": code_identity()["source"],
        "status": "running",
        "timings_s": {},
        "resumed_stages": [],
    }
    old: dict[str, Any] = {}
    if (out / RUN.run).is_file():
        old = read_json_object(out / RUN.run, "a run.json")
        if old.get("input", {}).get("observed_hash") != record["input"]["observed_hash"]:
            raise InputError(f"{out}: holds a run of another input; use another run folder")
    write_json(out / RUN.run, record)
    timings, old_timings = record["timings_s"], old.get("timings_s", {})
    try:
        for step in steps:
            inputs = resolve_inputs(step.module, observed, out)
            with timed(timings, step.name):
                skipped = run_stage(step.module, step.conf, inputs, out)
            if skipped and step.name in old_timings:
                # A stage skipped on resume keeps the time it took when it ran.
                timings[step.name] = old_timings[step.name]
                record["resumed_stages"].append(step.name)
            for check in step.checks:
                check(out)
        record["dense"] = dense_record(out)
        record.update(status="complete", reason=None)
    except (RunFailed, InputError) as exc:
        record.update(status="failed", reason=str(exc))
        log.info("run failed: %s", exc)
    except BaseException as exc:
        # A bug, Ctrl-C, a killed worker's exception: run.json still ends as failed (never
        # "running", which reads as a run in progress), then the exception goes on.
        record.update(status="failed", reason=f"interrupted: {type(exc).__name__}: {exc}")
        _finish(out, record, timings)
        raise
    _finish(out, record, timings)
    return RunResult(out, record["status"], record.get("reason"), timings)


def _finish(out: Path, record: dict[str, Any], timings: dict[str, float]) -> None:
    timings["total"] = sum(v for k, v in timings.items() if k != "total")
    record["peak_rss_bytes"] = peak_rss_bytes()
    write_json(out / RUN.run, record)
