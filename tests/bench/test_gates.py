"""Regression gates: rule loading, evaluation, JUnit output and baselines on synthetic rows."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from bench import gates
from bench.gates import AbsoluteRule, GateError, RelativeRule, evaluate

SHIPPED = Path(gates.__file__).with_name("gates.toml")


def row(name, value, scene="tiny", method="videoscope-unwrap", seed=0, status="complete"):
    return {
        "scene": scene,
        "method": method,
        "seed": seed,
        "status": status,
        "name": name,
        "value": value,
        "unit": "1",
    }


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "gates.toml"
    path.write_text(text)
    return path


def single(outcomes):
    assert len(outcomes) == 1, outcomes
    return outcomes[0]


# --- absolute rules --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "passed"),
    [(0.95, True), (0.9, True), (0.8999, False)],  # min is inclusive
)
def test_absolute_min(value, passed):
    rule = AbsoluteRule("trajectory.registered_fraction", min=0.9)
    o = single(evaluate([row("trajectory.registered_fraction", value)], [rule], []))
    assert o.passed is passed
    assert (o.rule, o.scene, o.method, o.seed) == ("absolute[0]", "tiny", "videoscope-unwrap", 0)
    assert o.value == value and o.reference is None
    if not passed:
        assert "below min 0.9" in o.reason


@pytest.mark.parametrize(("value", "passed"), [(0.0005, True), (0.001, True), (0.0011, False)])
def test_absolute_max(value, passed):
    rule = AbsoluteRule("trajectory.ate_rmse_sim3", max=0.001)
    o = single(evaluate([row("trajectory.ate_rmse_sim3", value)], [rule], []))
    assert o.passed is passed
    if not passed:
        assert "above max 0.001" in o.reason


def test_absolute_min_and_max_together():
    rule = AbsoluteRule("surface.panorama_mesh_ratio", min=0.9, max=1.1)
    rows = [row("surface.panorama_mesh_ratio", v, seed=i) for i, v in enumerate([0.8, 1.0, 1.2])]
    assert [o.passed for o in evaluate(rows, [rule], [])] == [False, True, False]


def test_scene_and_method_wildcards():
    rows = [
        row("fit.diameter_error", 0.05, scene="tiny", method="a"),
        row("fit.diameter_error", 0.05, scene="tiny", method="b"),
        row("fit.diameter_error", 0.05, scene="copper-15mm", method="a"),
    ]
    rules = [
        AbsoluteRule("fit.diameter_error", max=0.01),  # every job
        AbsoluteRule("fit.diameter_error", max=0.01, scene="tiny"),  # both tiny jobs
        AbsoluteRule("fit.diameter_error", max=0.01, method="a"),  # both method-a jobs
        AbsoluteRule("fit.diameter_error", max=0.01, scene="tiny", method="b"),  # one job
        AbsoluteRule("fit.diameter_error", max=0.01, scene="other"),  # none
    ]
    got = {(o.rule, o.scene, o.method) for o in evaluate(rows, rules, [])}
    assert got == {
        ("absolute[0]", "copper-15mm", "a"),
        ("absolute[0]", "tiny", "a"),
        ("absolute[0]", "tiny", "b"),
        ("absolute[1]", "tiny", "a"),
        ("absolute[1]", "tiny", "b"),
        ("absolute[2]", "copper-15mm", "a"),
        ("absolute[2]", "tiny", "a"),
        ("absolute[3]", "tiny", "b"),
    }


def test_missing_metric_fails():
    rules = [AbsoluteRule("surface.panorama_coverage", min=0.8)]
    rows = [
        row("trajectory.registered_fraction", 1.0),
        row("surface.panorama_coverage", None, seed=1),
    ]
    o0, o1 = evaluate(rows, rules, [])
    assert (o0.seed, o0.passed, o0.reason) == (0, False, "missing")  # absent
    assert (o1.seed, o1.passed, o1.reason) == (1, False, "missing")  # present without a value


def test_failed_job_fails_every_applicable_rule():
    rows = [row("trajectory.registered_fraction", 1.0, status="failed")]
    absolute = [
        AbsoluteRule("trajectory.registered_fraction", min=0.5),  # would pass on its value
        AbsoluteRule("surface.panorama_coverage", min=0.8),
        AbsoluteRule("surface.panorama_coverage", min=0.8, scene="other"),  # not applicable
    ]
    relative = [RelativeRule("trajectory.ate_rmse_sim3", max_increase=0.1)]
    outcomes = evaluate(rows, absolute, relative, baseline_rows=[])
    assert [(o.rule, o.passed, o.reason) for o in outcomes] == [
        ("absolute[0]", False, "job failed"),
        ("absolute[1]", False, "job failed"),
        ("relative[0]", False, "job failed"),
    ]


def test_failed_job_no_rule_covers_still_fails():
    """A scene with no absolute gate, no baseline: its failed job fails the gate."""
    rows = [
        row("trajectory.registered_fraction", 1.0, status="failed"),
        row("cost.total_s", 1.0, seed=1),
    ]
    rules = [AbsoluteRule("surface.panorama_coverage", min=0.8, scene="other")]
    relative = [RelativeRule("trajectory.ate_rmse_sim3", max_increase=0.1)]
    (o,) = evaluate(rows, rules, relative)  # no baseline: the relative rule does not apply
    assert (o.rule, o.seed, o.metric, o.passed, o.reason) == (
        "status",
        0,
        "status",
        False,
        "job failed",
    )


def test_one_failed_row_fails_the_whole_job():
    rows = [row("fit.diameter_error", 0.001), row("fit.axis_angle_error", 0.01, status="failed")]
    o = single(evaluate(rows, [AbsoluteRule("fit.diameter_error", max=0.01)], []))
    assert (o.passed, o.reason) == (False, "job failed")


# --- relative rules --------------------------------------------------------------------------

# Values exact in binary, so the boundary is exactly representable: 2 * (1 + 0.25) = 2.5.
INCREASE = RelativeRule("trajectory.ate_rmse_sim3", max_increase=0.25)
DECREASE = RelativeRule("surface.panorama_area", max_decrease=0.25)


@pytest.mark.parametrize(
    ("value", "passed"),
    [(1.0, True), (2.0, True), (2.5, True), (2.5000001, False), (4.0, False)],
)
def test_relative_max_increase_boundary(value, passed):
    rows = [row("trajectory.ate_rmse_sim3", value)]
    base = [row("trajectory.ate_rmse_sim3", 2.0)]
    o = single(evaluate(rows, [], [INCREASE], base))
    assert (o.rule, o.value, o.reference, o.passed) == ("relative[0]", value, 2.0, passed)
    if not passed:
        assert "increase beyond max_increase 0.25" in o.reason


@pytest.mark.parametrize(
    ("value", "passed"),
    [(3.0, True), (2.0, True), (1.5, True), (1.4999999, False), (0.5, False)],
)
def test_relative_max_decrease_boundary(value, passed):
    rows = [row("surface.panorama_area", value)]
    base = [row("surface.panorama_area", 2.0)]
    o = single(evaluate(rows, [], [DECREASE], base))
    assert (o.reference, o.passed) == (2.0, passed)
    if not passed:
        assert "max_decrease" in o.reason


@pytest.mark.parametrize(
    ("base", "value", "fraction"),
    [(0.3, 0.33, 0.1), (0.7, 0.77, 0.1), (0.0003, 0.000375, 0.25), (1.1, 1.21, 0.1)],
)
def test_relative_decimal_boundaries_are_inclusive(base, value, fraction):
    """A value on the limit as written in decimal passes whatever the float rounding does."""
    rule = RelativeRule("trajectory.ate_rmse_sim3", max_increase=fraction)
    rows = [row("trajectory.ate_rmse_sim3", value)]
    assert single(evaluate(rows, [], [rule], [row("trajectory.ate_rmse_sim3", base)])).passed
    over = [row("trajectory.ate_rmse_sim3", value * (1 + 1e-9))]
    assert not single(evaluate(over, [], [rule], [row("trajectory.ate_rmse_sim3", base)])).passed
    down = RelativeRule("surface.panorama_area", max_decrease=fraction)
    low = base * (1 - fraction)
    assert single(
        evaluate(
            [row("surface.panorama_area", low)], [], [down], [row("surface.panorama_area", base)]
        )
    ).passed


def test_relative_rule_with_both_limits():
    rule = RelativeRule("panorama.ncc", max_increase=0.5, max_decrease=0.25)
    base = [row("panorama.ncc", 4.0, seed=s) for s in range(4)]
    rows = [row("panorama.ncc", v, seed=s) for s, v in enumerate([2.9, 3.0, 6.0, 6.1])]
    assert [o.passed for o in evaluate(rows, [], [rule], base)] == [False, True, True, False]


def test_zero_baseline_compares_absolutely():
    base = [row("trajectory.ate_rmse_sim3", 0.0, seed=s) for s in range(3)]
    rows = [row("trajectory.ate_rmse_sim3", v, seed=s) for s, v in enumerate([0.0, 1e-12, -1.0])]
    outcomes = evaluate(rows, [], [INCREASE], base)
    assert [o.passed for o in outcomes] == [True, False, True]
    zero_area = [row("surface.panorama_area", 0.0)]
    below = single(evaluate([row("surface.panorama_area", -1e-12)], [], [DECREASE], zero_area))
    assert below.passed is False
    assert single(evaluate([row("surface.panorama_area", 0.0)], [], [DECREASE], zero_area)).passed


def test_relative_compares_the_same_scene_method_seed_and_metric():
    base = [
        row("trajectory.ate_rmse_sim3", 1.0, seed=0),
        row("trajectory.ate_rmse_sim3", 100.0, seed=1),  # another seed: must not be used
        row("trajectory.ate_rmse_sim3", 100.0, method="other"),
        row("trajectory.ate_rmse_se3", 100.0),  # another metric
    ]
    o = single(evaluate([row("trajectory.ate_rmse_sim3", 2.0)], [], [INCREASE], base))
    assert (o.reference, o.passed) == (1.0, False)


def test_no_baseline_entry_passes_but_missing_result_fails():
    rows = [row("trajectory.ate_rmse_sim3", 5.0, scene="new-scene"), row("fit.diameter_error", 0)]
    base = [row("trajectory.ate_rmse_sim3", 1.0)]  # only for tiny
    new, gone = evaluate(rows, [], [INCREASE], base)
    assert (new.scene, new.passed, new.reason, new.reference) == (
        "new-scene",
        True,
        "no baseline",
        None,
    )
    assert (gone.scene, gone.passed, gone.reason, gone.reference) == ("tiny", False, "missing", 1.0)


def test_baseline_none_skips_relative_rules():
    rows = [row("trajectory.ate_rmse_sim3", 5.0)]
    absolute = [AbsoluteRule("trajectory.ate_rmse_sim3", max=1.0)]
    assert [o.rule for o in evaluate(rows, absolute, [INCREASE])] == ["absolute[0]"]
    assert evaluate(rows, [], [INCREASE], None) == []
    assert len(evaluate(rows, [], [INCREASE], [])) == 1  # an empty baseline is still a baseline


# --- loading gates files ---------------------------------------------------------------------


def test_load_gates_reads_rules_and_defaults(tmp_path):
    path = write(
        tmp_path,
        """
[[absolute]]
scene = "copper-15mm"
method = "videoscope-unwrap"
metric = "surface.panorama_coverage"
min = 0.99
[[absolute]]
metric = "cost.sfm_s"
max = 60
[[relative]]
metric = "trajectory.ate_rmse_sim3"
max_increase = 0.10
[[relative]]
metric = "surface.panorama_area"
max_decrease = 0.02
""",
    )
    absolute, relative = gates.load_gates(path)
    assert absolute == [
        AbsoluteRule(
            "surface.panorama_coverage", min=0.99, scene="copper-15mm", method="videoscope-unwrap"
        ),
        AbsoluteRule("cost.sfm_s", max=60.0, scene="*", method="*"),
    ]
    assert relative == [
        RelativeRule("trajectory.ate_rmse_sim3", max_increase=0.1),
        RelativeRule("surface.panorama_area", max_decrease=0.02),
    ]
    assert isinstance(absolute[1].max, float)  # TOML's integer 60 comes back as a float


@pytest.mark.parametrize(
    ("text", "field", "detail"),
    [
        (
            '[[absolute]]\nmetric = "fit.diameter_error"\nmax = 1\n'
            '[[absolute]]\nmetric = "fit.diameter_error"\nmax = 1\n'
            '[[absolute]]\nmetric = "panorama.foo"\nmax = 1\n',
            "absolute[2].metric",
            "unknown metric 'panorama.foo'",
        ),
        (
            '[[absolute]]\nmetric = "fit.diameter_error"\nmax = 1\nmaximum = 2\n',
            "absolute[0].maximum",
            "unknown key",
        ),
        (
            '[[relative]]\nmetric = "fit.diameter_error"\nmax_increase = 1\nmax = 2\n',
            "relative[0].max",
            "unknown key",
        ),
        ('[[absolute]]\nmetric = "fit.diameter_error"\n', "absolute[0]", "neither min nor max"),
        (
            '[[relative]]\nmetric = "fit.diameter_error"\n',
            "relative[0]",
            "neither max_increase nor max_decrease",
        ),
        ('[[absolute]]\nmetric = "fit.diameter_error"\nmax = "1"\n', "absolute[0].max", "number"),
        (
            '[[relative]]\nmetric = "fit.diameter_error"\nmax_decrease = true\n',
            "relative[0].max_decrease",
            "number",
        ),
        ("[[absolute]]\nmin = 1\n", "absolute[0].metric", "missing"),
        ('[[absolute]]\nmetric = "cost.total_s"\nmin = 2\nmax = 1\n', "absolute[0].min", "above"),
        (
            '[[relative]]\nmetric = "cost.total_s"\nmax_increase = -0.1\n',
            "relative[0].max_increase",
            "negative",
        ),
        ('[[absolute]]\nmetric = "cost.total_s"\nmax = 1\nscene = 3\n', "absolute[0].scene", ""),
        ('[[absolute_rules]]\nmetric = "cost.total_s"\n', "absolute_rules", "unknown section"),
    ],
)
def test_bad_gates_name_file_and_field(tmp_path, text, field, detail):
    path = write(tmp_path, text)
    with pytest.raises(GateError) as err:
        gates.load_gates(path)
    message = str(err.value)
    assert message.startswith(f"{path}: {field}"), message
    assert detail in message
    assert "\n" not in message


def test_bad_toml_names_file_and_tomllib_message(tmp_path):
    path = write(tmp_path, '[[absolute]]\nmetric = "fit.diameter_error\n')
    with pytest.raises(GateError) as err:
        gates.load_gates(path)
    message = str(err.value)
    assert message.startswith(f"{path}: invalid TOML:")
    assert "line 2" in message  # tomllib's own message, with its position


def test_missing_gates_file(tmp_path):
    with pytest.raises(GateError, match="missing"):
        gates.load_gates(tmp_path / "nope.toml")


def test_known_metrics():
    assert gates.is_known_metric("panorama.displacement_p95")
    assert gates.is_known_metric("cost.unwrap_s") and gates.is_known_metric("cost.total_s")
    assert not gates.is_known_metric("cost.unwrap")
    assert not gates.is_known_metric("panorama.foo")
    assert gates.is_known_metric("geometry.deviation_min")  # GOM-style, signed
    assert gates.is_known_metric("geometry.completeness")  # the alias of geometry.recall


def test_a_rule_on_an_alias_gates_the_metric_it_names(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text('[[absolute]]\nmetric = "geometry.completeness"\nmin = 0.9\n')
    absolute, _ = gates.load_gates(path)
    assert absolute[0].metric == "geometry.recall"
    # An older history wrote both names for one number: counted once, no double rows.
    rows = [
        {"scene": "s", "method": "m", "seed": 0, "name": n, "value": 0.8, "unit": "1"}
        for n in ("geometry.completeness", "geometry.recall")
    ]
    outcomes = evaluate(rows, absolute, [])
    assert len(outcomes) == 1 and not outcomes[0].passed and outcomes[0].value == 0.8


def test_shipped_gates_load_and_pass_a_healthy_tiny_run():
    absolute, relative = gates.load_gates(SHIPPED)
    assert {r.scene for r in absolute} == {
        "tiny",
        "copper-15mm",
        "brick-well",
        "tiny-laser",
        "stainless-80mm",
    }
    assert {(r.metric, r.max_increase, r.max_decrease) for r in relative} == {
        ("trajectory.ate_rmse_sim3", 0.10, None),
        ("surface.panorama_area", None, 0.02),
        ("panorama.displacement_median", 0.25, None),
    }
    healthy = {
        "trajectory.registered_fraction": 1.0,
        "trajectory.ate_rmse_sim3": 0.00012,
        "surface.panorama_coverage": 0.93,
        "panorama.displacement_median": 0.00017,
        "fit.diameter_error": 0.005,
    }
    outcomes = evaluate([row(k, v) for k, v in healthy.items()], absolute, relative)
    assert outcomes and all(o.passed for o in outcomes), gates.outcome_table_rows(outcomes)
    broken = evaluate([row(k, 0.0) for k in healthy], absolute, relative)
    assert {o.metric for o in broken if not o.passed} >= {
        "trajectory.registered_fraction",
        "surface.panorama_coverage",
    }


def test_shipped_laser_gates_pass_a_healthy_tiny_laser_run_and_catch_a_broken_one():
    absolute, relative = gates.load_gates(SHIPPED)
    healthy = {  # tiny-laser, laser-profile, as measured (docs/laser-profile.md)
        "profile.usable_fraction": 1.0,
        "profile.extraction_error_median": 0.25,
        "profile.diameter_error": 0.00002,
        "profile.calibration_tilt_error": 0.0038,
        "profile.error_mean": 0.00021,
    }
    rows = [row(k, v, "tiny-laser", "laser-profile") for k, v in healthy.items()]
    outcomes = evaluate(rows, absolute, relative)
    assert len(outcomes) == len(healthy) and all(o.passed for o in outcomes)
    broken = {**healthy, "profile.usable_fraction": 0.5, "profile.error_mean": 0.002}
    rows = [row(k, v, "tiny-laser", "laser-profile") for k, v in broken.items()]
    failed = {o.metric for o in evaluate(rows, absolute, relative) if not o.passed}
    assert failed == {"profile.usable_fraction", "profile.error_mean"}


# --- output ----------------------------------------------------------------------------------


def test_outcome_table_rows():
    rows = [row("trajectory.ate_rmse_sim3", 0.000123456789), row("fit.diameter_error", None)]
    absolute = [AbsoluteRule("trajectory.ate_rmse_sim3", max=0.001)]
    outcomes = evaluate(rows, absolute, [INCREASE], [row("trajectory.ate_rmse_sim3", 0.00009)])
    table = gates.outcome_table_rows(outcomes)
    assert table[0] == [
        "tiny",
        "videoscope-unwrap",
        "0",
        "trajectory.ate_rmse_sim3",
        "0.000123457",
        "-",
        "PASS",
        "within max 0.001",
    ]
    assert table[1][4:7] == ["0.000123457", "9e-05", "FAIL"]
    assert all(isinstance(c, str) for r in table for c in r)


def test_junit_parses_back_with_counts_and_failures(tmp_path):
    rows = [
        row("surface.panorama_coverage", 0.95),
        row("surface.panorama_coverage", 0.5, seed=1),
        row("surface.panorama_coverage", 0.9, scene="copper-15mm", status="failed"),
    ]
    outcomes = evaluate(rows, [AbsoluteRule("surface.panorama_coverage", min=0.8)], [])
    path = gates.write_junit(outcomes, tmp_path / "reports" / "gates.xml")
    assert path == tmp_path / "reports" / "gates.xml"
    assert [p.name for p in path.parent.iterdir()] == ["gates.xml"]  # no temp file left

    root = ET.parse(path).getroot()
    suite = root if root.tag == "testsuite" else root.find("testsuite")
    assert suite.get("name") == "borebench-gates"
    assert (suite.get("tests"), suite.get("failures")) == ("3", "2")
    cases = suite.findall("testcase")
    assert [(c.get("classname"), c.get("name")) for c in cases] == [
        ("copper-15mm.videoscope-unwrap", "absolute[0] surface.panorama_coverage 0"),
        ("tiny.videoscope-unwrap", "absolute[0] surface.panorama_coverage 0"),
        ("tiny.videoscope-unwrap", "absolute[0] surface.panorama_coverage 1"),
    ]
    failures = [c.find("failure") for c in cases]
    assert failures[1] is None
    assert failures[0].get("message") == "job failed"
    assert "below min 0.8" in failures[2].get("message")


def test_junit_custom_suite_and_empty(tmp_path):
    path = gates.write_junit([], tmp_path / "empty.xml", suite="nightly")
    root = ET.parse(path).getroot()
    suite = root if root.tag == "testsuite" else root.find("testsuite")
    assert (suite.get("name"), suite.get("tests"), suite.get("failures")) == ("nightly", "0", "0")


# --- baselines -------------------------------------------------------------------------------


def test_baseline_round_trip_keeps_only_complete_jobs(tmp_path):
    rows = [
        row("trajectory.ate_rmse_sim3", 0.0002, seed=1),
        row("trajectory.ate_rmse_sim3", 0.0001, seed=0),
        row("surface.panorama_area", None, seed=0),
        row("surface.panorama_area", float("nan"), seed=2),
        row("trajectory.ate_rmse_sim3", 0.5, scene="copper-15mm", status="failed"),
    ]
    path = gates.write_baseline(rows, tmp_path / "baseline.json")
    data = json.loads(path.read_text())
    assert data["schema"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["baseline.json"]

    back = gates.read_baseline(path)
    assert back == [
        {
            "scene": "tiny",
            "method": "videoscope-unwrap",
            "seed": 0,
            "name": n,
            "value": v,
            "unit": "1",
        }
        for n, v in [("surface.panorama_area", None), ("trajectory.ate_rmse_sim3", 0.0001)]
    ] + [
        {
            "scene": "tiny",
            "method": "videoscope-unwrap",
            "seed": 1,
            "name": "trajectory.ate_rmse_sim3",
            "value": 0.0002,
            "unit": "1",
        },
        {
            "scene": "tiny",
            "method": "videoscope-unwrap",
            "seed": 2,
            "name": "surface.panorama_area",
            "value": None,
            "unit": "1",
        },
    ]
    # A run gated against its own baseline passes every relative rule.
    complete = [r for r in rows if r["status"] == "complete" and r["value"] == r["value"]]
    outcomes = evaluate(complete, [], [INCREASE], back)
    assert outcomes and all(o.passed for o in outcomes)


@pytest.mark.parametrize(
    ("text", "detail"),
    [
        ('{"schema": 1, "metrics": [', "not valid JSON"),
        ("", "not valid JSON"),
        ('{"schema": 2, "metrics": []}', "schema"),
        ('{"metrics": []}', "schema"),
        ("[]", "expected a JSON object"),
        ('{"schema": 1, "metrics": {}}', "metrics"),
        ('{"schema": 1, "metrics": [{"scene": "a", "method": "b", "seed": 0}]}', "metrics[0].name"),
        (
            '{"schema": 1, "metrics": [{"scene": "a", "method": "b", "seed": 0, "name": "x",'
            ' "value": "1"}]}',
            "metrics[0].value",
        ),
    ],
)
def test_corrupted_baseline_names_the_file(tmp_path, text, detail):
    path = tmp_path / "baseline.json"
    path.write_text(text)
    with pytest.raises(GateError) as err:
        gates.read_baseline(path)
    assert str(err.value).startswith(f"{path}: ")
    assert detail in str(err.value)


def test_missing_baseline_file(tmp_path):
    with pytest.raises(GateError, match="missing"):
        gates.read_baseline(tmp_path / "baseline.json")


def test_a_change_within_the_run_to_run_spread_is_not_a_regression():
    """ATE 2.0 → 3.0 is beyond max_increase 0.25 (2.5), but not beyond a measured range of
    1.2 over repeats of that scene and method; a spread of another method does not count."""
    rows = [row("trajectory.ate_rmse_sim3", 3.0)]
    base = [row("trajectory.ate_rmse_sim3", 2.0)]
    key = (rows[0]["scene"], rows[0]["method"], "trajectory.ate_rmse_sim3")
    o = single(evaluate(rows, [], [INCREASE], base, {key: 1.2}))
    assert o.passed and "spread" in o.reason
    o = single(evaluate(rows, [], [INCREASE], base, {key: 0.9}))
    assert not o.passed and "run-to-run spread" in o.reason
    other = (rows[0]["scene"], "another-method", "trajectory.ate_rmse_sim3")
    assert not single(evaluate(rows, [], [INCREASE], base, {other: 5.0})).passed
