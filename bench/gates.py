"""Regression gates on benchmark results: absolute thresholds and changes against a baseline.

A gates file (TOML, see bench/gates.toml) holds `[[absolute]]` rules (min and/or max on a
metric's value) and `[[relative]]` rules (how much a metric may grow or shrink compared with a
baseline run of the same scene, method and seed). `evaluate` turns result rows into one
`Outcome` per job and applicable rule; `write_junit` hands them to CI.

Rows are dicts with keys scene, method, seed, status ('complete' or 'failed'), name, value
(float or None) and unit, one per metric of a job (a job is one scene, method and seed).
"""

from __future__ import annotations

import json
import logging
import math
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

from formats.errors import BoreBenchError
from formats.files import atomic_path, write_json

from . import catalogue

log = logging.getLogger(__name__)

BASELINE_SCHEMA = 1
WILDCARD = "*"
_ABSOLUTE_KEYS = frozenset({"scene", "method", "metric", "min", "max"})
_RELATIVE_KEYS = frozenset({"scene", "method", "metric", "max_increase", "max_decrease"})
_BASELINE_KEYS = ("scene", "method", "seed", "name", "value", "unit")
# Relative limits are computed (base * (1 + x)), so a value exactly on a decimal boundary such
# as 0.33 against 0.3 with 10 % can land an ulp beyond it; the limit is inclusive, so allow that.
_ROUNDING = 1e-12

Job = tuple[str, str, Any]  # (scene, method, seed)


class GateError(BoreBenchError):
    """Bad gates or baseline input; the message is one line naming the file and the field."""


@dataclass(frozen=True)
class AbsoluteRule:
    """Thresholds on a metric's value for the jobs whose scene and method match."""

    metric: str
    min: float | None = None
    max: float | None = None
    scene: str = WILDCARD
    method: str = WILDCARD

    def __post_init__(self) -> None:
        if self.min is None and self.max is None:
            raise ValueError(f"absolute rule on {self.metric}: neither min nor max")


@dataclass(frozen=True)
class RelativeRule:
    """Allowed fractional change of a metric against the baseline run of the same job."""

    metric: str
    max_increase: float | None = None
    max_decrease: float | None = None
    scene: str = WILDCARD
    method: str = WILDCARD

    def __post_init__(self) -> None:
        if self.max_increase is None and self.max_decrease is None:
            raise ValueError(
                f"relative rule on {self.metric}: neither max_increase nor max_decrease"
            )


@dataclass(frozen=True)
class Outcome:
    """One rule checked on one job. `reference` is the baseline value (None for absolute)."""

    rule: str
    scene: str
    method: str
    seed: Any
    metric: str
    value: float | None
    reference: float | None
    passed: bool
    reason: str


def is_known_metric(name: str) -> bool:
    """Whether `name` is a catalogue metric (or an alias of one)."""
    return catalogue.is_known(name)


# --- gates file ------------------------------------------------------------------------------


def _threshold(value: Any, where: str) -> float:
    # bool is an int subclass; `min = true` is a typo, not a threshold of 1.
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GateError(f"{where}: not a number ({value!r})")
    if not math.isfinite(value):
        raise GateError(f"{where}: not a finite number ({value!r})")
    return float(value)


def _pattern(table: Mapping[str, Any], key: str, where: str) -> str:
    value = table.get(key, WILDCARD)
    if not isinstance(value, str) or not value:
        raise GateError(f"{where}.{key}: expected a non-empty string, got {value!r}")
    return value


def _metric(table: Mapping[str, Any], where: str) -> str:
    if "metric" not in table:
        raise GateError(f"{where}.metric: missing")
    metric = table["metric"]
    if not isinstance(metric, str):
        raise GateError(f"{where}.metric: expected a string, got {metric!r}")
    if not is_known_metric(metric):
        raise GateError(f"{where}.metric: unknown metric {metric!r} (see docs/metrics.md)")
    return catalogue.canonical(metric)


def _tables(data: Mapping[str, Any], key: str, source: str) -> list[Mapping[str, Any]]:
    tables = data.get(key, [])
    if not isinstance(tables, list):
        raise GateError(f"{source}: {key}: expected an array of tables ([[{key}]])")
    for i, table in enumerate(tables):
        if not isinstance(table, dict):
            raise GateError(f"{source}: {key}[{i}]: expected a table, got {table!r}")
    return tables


def _check_keys(table: Mapping[str, Any], allowed: frozenset[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise GateError(
            f"{where}.{unknown[0]}: unknown key (allowed: {', '.join(sorted(allowed))})"
        )


def parse_gates(
    data: Mapping[str, Any], source: str
) -> tuple[list[AbsoluteRule], list[RelativeRule]]:
    """Validate parsed gates TOML; `source` (the file name) prefixes every error."""
    unknown = sorted(set(data) - {"absolute", "relative"})
    if unknown:
        raise GateError(f"{source}: {unknown[0]}: unknown section (allowed: absolute, relative)")

    absolute = []
    for i, table in enumerate(_tables(data, "absolute", source)):
        where = f"{source}: absolute[{i}]"
        _check_keys(table, _ABSOLUTE_KEYS, where)
        metric = _metric(table, where)
        bounds = {k: _threshold(table[k], f"{where}.{k}") for k in ("min", "max") if k in table}
        if not bounds:
            raise GateError(f"{where}: neither min nor max")
        if "min" in bounds and "max" in bounds and bounds["min"] > bounds["max"]:
            # Such a rule could never pass; it is a typo, better caught at load time.
            raise GateError(f"{where}.min: {bounds['min']} is above max {bounds['max']}")
        absolute.append(
            AbsoluteRule(
                metric=metric,
                scene=_pattern(table, "scene", where),
                method=_pattern(table, "method", where),
                **bounds,
            )
        )

    relative = []
    for i, table in enumerate(_tables(data, "relative", source)):
        where = f"{source}: relative[{i}]"
        _check_keys(table, _RELATIVE_KEYS, where)
        metric = _metric(table, where)
        limits = {
            k: _threshold(table[k], f"{where}.{k}")
            for k in ("max_increase", "max_decrease")
            if k in table
        }
        if not limits:
            raise GateError(f"{where}: neither max_increase nor max_decrease")
        for k, v in limits.items():
            # A negative allowance would demand an improvement on every run: not a regression gate.
            if v < 0:
                raise GateError(f"{where}.{k}: must not be negative ({v})")
        relative.append(
            RelativeRule(
                metric=metric,
                scene=_pattern(table, "scene", where),
                method=_pattern(table, "method", where),
                **limits,
            )
        )
    return absolute, relative


def read_toml(path: Path) -> dict[str, Any]:
    """Parsed TOML, or GateError naming the file and tomllib's message."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise GateError(f"{path}: missing (expected a gates TOML file)") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise GateError(f"{path}: invalid TOML: {exc}") from None


def load_gates(path: Path) -> tuple[list[AbsoluteRule], list[RelativeRule]]:
    """The absolute and relative rules of a gates file, in file order."""
    absolute, relative = parse_gates(read_toml(path), str(path))
    log.debug("%s: %d absolute and %d relative rules", path, len(absolute), len(relative))
    return absolute, relative


# --- evaluation ------------------------------------------------------------------------------


def _applies(rule: AbsoluteRule | RelativeRule, scene: str, method: str) -> bool:
    return fnmatchcase(scene, rule.scene) and fnmatchcase(method, rule.method)


def _number(value: Any) -> float | None:
    return None if value is None else float(value)


def _fmt(value: float) -> str:
    return f"{value:.6g}"


def group_jobs(rows: Iterable[Mapping[str, Any]]) -> dict[Job, tuple[str, dict[str, float | None]]]:
    """Rows grouped by job: (status, {metric name: value}); a job with any failed row failed."""
    jobs: dict[Job, tuple[str, dict[str, float | None]]] = {}
    for row in rows:
        job = (row["scene"], row["method"], row["seed"])
        status = row.get("status", "complete")
        if status not in ("complete", "failed"):
            raise ValueError(f"job {job}: unknown status {status!r}")
        old_status, values = jobs.get(job, ("complete", {}))
        if status == "failed":
            old_status = "failed"
        name = _canonical(row.get("name"))
        if name is not None:  # a failed job may come as a single row without a metric
            value = _number(row.get("value"))
            if name in values and values[name] != value:
                log.warning("job %s: metric %s given twice; the last value counts", job, name)
            values[name] = value
        jobs[job] = (old_status, values)
    return jobs


def _canonical(name: str | None) -> str | None:
    """A row's metric under its catalogue name (older histories hold aliases); names the
    catalogue does not know are kept as they are."""
    return catalogue.canonical(name) if name is not None and is_known_metric(name) else name


def _sorted_jobs(jobs: Mapping[Job, Any]) -> list[Job]:
    # Seeds are usually ints but need not be; str keeps the ordering total.
    return sorted(jobs, key=lambda j: (j[0], j[1], str(j[2])))


def check_absolute(rule: AbsoluteRule, value: float | None) -> tuple[bool, str]:
    """(passed, reason) of one absolute rule on one value."""
    if value is None:
        return False, "missing"
    if math.isnan(value):
        return False, "value is NaN"
    if rule.min is not None and value < rule.min:
        return False, f"{_fmt(value)} below min {_fmt(rule.min)}"
    if rule.max is not None and value > rule.max:
        return False, f"{_fmt(value)} above max {_fmt(rule.max)}"
    bounds = [f"{k} {_fmt(v)}" for k, v in (("min", rule.min), ("max", rule.max)) if v is not None]
    return True, "within " + " and ".join(bounds)


def check_relative(
    rule: RelativeRule, value: float | None, reference: float | None, spread: float = 0.0
) -> tuple[bool, str]:
    """(passed, reason) of one relative rule on a value and its baseline value.

    The allowance is a fraction of |reference|, so a baseline of 0 allows no change at all in
    the gated direction (a fraction of nothing is nothing) — or, where larger, the metric's
    measured run-to-run `spread` (its range over repeats, `borebench repeat`): a change
    within what the method does by itself is not a regression.
    """
    if reference is None or math.isnan(reference):
        return True, "no baseline"
    if value is None:
        return False, "missing"
    if math.isnan(value):
        return False, "value is NaN"
    scale = abs(reference)
    change = f"{_fmt(value)} vs baseline {_fmt(reference)}"
    if scale > 0:
        change += f" ({(value - reference) / scale:+.1%})"
    noise = f" and the run-to-run spread {_fmt(spread)}" if spread > 0 else ""
    if rule.max_increase is not None:
        limit = reference + max(scale * rule.max_increase, spread)
        if value > limit + _ROUNDING * abs(limit):
            return False, f"{change}: increase beyond max_increase {rule.max_increase:.4g}{noise}"
    if rule.max_decrease is not None:
        limit = reference - max(scale * rule.max_decrease, spread)
        if value < limit - _ROUNDING * abs(limit):
            return False, f"{change}: decrease beyond max_decrease {rule.max_decrease:.4g}{noise}"
    return True, change + (f" (spread {_fmt(spread)})" if spread > 0 else "")


def evaluate(
    rows: Iterable[Mapping[str, Any]],
    absolute: Sequence[AbsoluteRule],
    relative: Sequence[RelativeRule],
    baseline_rows: Iterable[Mapping[str, Any]] | None = None,
    spreads: Mapping[tuple[str, str, str], float] | None = None,
) -> list[Outcome]:
    """One Outcome per job and applicable rule; relative rules only when a baseline is given,
    each allowed at least the metric's run-to-run spread where `spreads` ((scene, method,
    metric) → range over repeats) has it.

    Order: jobs by scene, method, seed; within a job absolute rules, then relative ones, each in
    file order. Rule labels (`absolute[2]`) are the rule's index in its list.
    """
    jobs = group_jobs(rows)
    baseline: dict[tuple[str, str, Any, str], float | None] | None = None
    if baseline_rows is not None:
        baseline = {
            (r["scene"], r["method"], r["seed"], _canonical(r["name"])): _number(r.get("value"))
            for r in baseline_rows
        }

    outcomes = []
    for job in _sorted_jobs(jobs):
        scene, method, seed = job
        status, values = jobs[job]
        failed = status == "failed"
        rules = (*absolute, *(relative if baseline is not None else ()))
        if failed and not any(_applies(r, scene, method) for r in rules):
            # No rule covers it, but a job that failed never passes a gate.
            outcomes.append(
                Outcome("status", scene, method, seed, "status", None, None, False, "job failed")
            )
            continue

        for i, rule in enumerate(absolute):
            if not _applies(rule, scene, method):
                continue
            passed, reason = (
                (False, "job failed") if failed else check_absolute(rule, values.get(rule.metric))
            )
            outcomes.append(
                Outcome(
                    f"absolute[{i}]",
                    scene,
                    method,
                    seed,
                    rule.metric,
                    values.get(rule.metric),
                    None,
                    passed,
                    reason,
                )
            )

        if baseline is None:
            continue  # no baseline at all: nothing to compare against, so no relative outcomes
        for i, rule in enumerate(relative):
            if not _applies(rule, scene, method):
                continue
            ref = baseline.get((scene, method, seed, rule.metric))
            if failed:
                passed, reason = False, "job failed"
            else:
                noise = (spreads or {}).get((scene, method, rule.metric), 0.0)
                passed, reason = check_relative(rule, values.get(rule.metric), ref, noise)
            outcomes.append(
                Outcome(
                    f"relative[{i}]",
                    scene,
                    method,
                    seed,
                    rule.metric,
                    values.get(rule.metric),
                    ref,
                    passed,
                    reason,
                )
            )

    n_failed = sum(not o.passed for o in outcomes)
    log.info("gates: %d checks, %d failed, on %d jobs", len(outcomes), n_failed, len(jobs))
    return outcomes


def outcome_table_rows(outcomes: Iterable[Outcome]) -> list[list[str]]:
    """Strings for a table: scene, method, seed, metric, value, reference, verdict, reason."""

    def cell(v: float | None) -> str:
        return "-" if v is None else _fmt(v)

    return [
        [
            o.scene,
            o.method,
            str(o.seed),
            o.metric,
            cell(o.value),
            cell(o.reference),
            "PASS" if o.passed else "FAIL",
            o.reason,
        ]
        for o in outcomes
    ]


# --- JUnit -----------------------------------------------------------------------------------


def junit_tree(outcomes: Sequence[Outcome], suite: str = "borebench-gates") -> ET.ElementTree:
    """JUnit XML: one testcase per outcome, a <failure> carrying the reason for each failed one."""
    failures = sum(not o.passed for o in outcomes)
    counts = {"tests": str(len(outcomes)), "failures": str(failures), "errors": "0"}
    root = ET.Element("testsuites", name=suite, **counts)
    testsuite = ET.SubElement(root, "testsuite", name=suite, skipped="0", **counts)
    for o in outcomes:
        case = ET.SubElement(
            testsuite,
            "testcase",
            classname=f"{o.scene}.{o.method}",
            name=f"{o.rule} {o.metric} {o.seed}",
        )
        if not o.passed:
            failure = ET.SubElement(case, "failure", message=o.reason, type="gate")
            failure.text = (
                f"{o.metric} = {'-' if o.value is None else _fmt(o.value)}"
                f" (reference {'-' if o.reference is None else _fmt(o.reference)}): {o.reason}"
            )
    ET.indent(root)
    return ET.ElementTree(root)


def write_junit(outcomes: Sequence[Outcome], path: Path, suite: str = "borebench-gates") -> Path:
    """Write the outcomes as JUnit XML atomically (a CI reader never sees half a file)."""
    path = Path(path)
    tree = junit_tree(list(outcomes), suite)
    with atomic_path(path) as tmp:
        tree.write(tmp, encoding="utf-8", xml_declaration=True)
    return path


# --- baseline --------------------------------------------------------------------------------


def baseline_metrics(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The metric rows of complete jobs, reduced to the baseline's keys, in a stable order."""
    rows = list(rows)
    jobs = group_jobs(rows)
    out = []
    for row in rows:
        if row.get("name") is None:
            continue
        if jobs[(row["scene"], row["method"], row["seed"])][0] != "complete":
            continue  # a failed job's partial metrics would be a misleading reference
        entry = {k: row.get(k) for k in _BASELINE_KEYS}
        value = _number(entry["value"])
        # JSON has no NaN or infinity; a non-finite reference is as good as none.
        entry["value"] = value if value is not None and math.isfinite(value) else None
        out.append(entry)
    return sorted(out, key=lambda r: (r["scene"], r["method"], str(r["seed"]), r["name"]))


def write_baseline(rows: Iterable[Mapping[str, Any]], path: Path) -> Path:
    """Save the complete jobs' metrics as a baseline file, atomically."""
    path = Path(path)
    data = {"schema": BASELINE_SCHEMA, "metrics": baseline_metrics(rows)}
    write_json(path, data, allow_nan=False)
    log.info("%s: baseline of %d metrics", path, len(data["metrics"]))
    return path


def parse_baseline(data: Any, source: str) -> list[dict[str, Any]]:
    """Validate parsed baseline JSON; `source` (the file name) prefixes every error."""
    if not isinstance(data, dict):
        raise GateError(f"{source}: expected a JSON object with schema and metrics")
    if data.get("schema") != BASELINE_SCHEMA:
        raise GateError(f"{source}: schema: expected {BASELINE_SCHEMA}, got {data.get('schema')!r}")
    metrics = data.get("metrics")
    if not isinstance(metrics, list):
        raise GateError(f"{source}: metrics: expected a list")
    for i, row in enumerate(metrics):
        if not isinstance(row, dict):
            raise GateError(f"{source}: metrics[{i}]: expected an object")
        for key in ("scene", "method", "seed", "name"):
            if key not in row:
                raise GateError(f"{source}: metrics[{i}].{key}: missing")
        value = row.get("value")
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise GateError(f"{source}: metrics[{i}].value: not a number ({value!r})")
    return metrics


def read_baseline(path: Path) -> list[dict[str, Any]]:
    """The metric rows of a baseline file written by write_baseline."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise GateError(f"{path}: missing (expected a baseline JSON file)") from None
    except UnicodeDecodeError as exc:
        raise GateError(f"{path}: not valid JSON ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GateError(f"{path}: not valid JSON ({exc})") from None
    return parse_baseline(data, str(path))
