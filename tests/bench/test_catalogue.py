"""The metric catalogue: one list of names, units, display, direction and meaning that
gates, report, CLI and docs/metrics.md read."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from bench import catalogue
from bench.catalogue import Metric, UnknownMetric

DOCS = Path(__file__).resolve().parents[2] / "docs" / "metrics.md"
# DESIGN.md's stable names: gates, history and other tools key on them.
STABLE = [
    "trajectory.registered_fraction",
    "trajectory.ate_rmse_sim3",
    "trajectory.ate_rmse_se3",
    "trajectory.rpe_per_m",
    "trajectory.scale_error",
    "geometry.accuracy_mean",
    "geometry.accuracy_median",
    "geometry.accuracy_sigma",
    "geometry.accuracy_p95",
    "geometry.completeness_mean",
    "geometry.precision",
    "geometry.recall",
    "geometry.fscore",
    "fit.diameter_error",
    "fit.axis_angle_error",
    "surface.truth_area",
    "surface.mesh_area",
    "surface.mesh_coverage",
    "surface.panorama_area",
    "surface.panorama_coverage",
    "panorama.displacement_median",
    "panorama.displacement_p95",
    "panorama.ncc",
    "panorama.defect_error_max",
    "profile.error_mean",
    "profile.error_sigma",
    "cost.total_s",
    "cost.peak_rss_bytes",
]


def test_docs_metrics_md_is_generated_from_the_catalogue():
    assert DOCS.read_text() == catalogue.markdown(), (
        "run: python -m bench.catalogue > docs/metrics.md"
    )


def test_every_stable_name_is_in_the_catalogue_with_an_si_unit():
    for name in STABLE:
        info = catalogue.info(name)
        assert info.unit in catalogue.DISPLAY and info.meaning and info.better, name


def test_an_alias_is_one_number_under_two_names():
    assert catalogue.canonical("geometry.completeness") == "geometry.recall"
    assert "geometry.completeness" in catalogue.info("geometry.recall").aliases
    assert "geometry.completeness" not in catalogue.CATALOGUE  # never written
    with pytest.raises(UnknownMetric, match="is an alias; write 'geometry.recall'"):
        Metric("geometry.completeness", 0.5)


def test_metric_refuses_unknown_names_and_takes_its_unit_from_the_catalogue():
    with pytest.raises(UnknownMetric, match="unknown metric 'panorama.foo'"):
        Metric("panorama.foo", 1.0)
    m = Metric("trajectory.ate_rmse_sim3", 1e-4, {"alignment": "sim3"})
    assert m.to_json() == {
        "name": "trajectory.ate_rmse_sim3",
        "value": 1e-4,
        "unit": "m",
        "params": {"alignment": "sim3"},
    }
    assert Metric("cost.unwrap_s", 2.0).unit == "s"  # a stage timing by its shape
    assert not catalogue.is_known("cost.unwrap")


def test_each_coverage_names_its_tolerance():
    assert "5 %" in catalogue.info("surface.mesh_coverage").window
    assert "1 %" in catalogue.info("geometry.recall").window
    assert catalogue.MESH_COVERAGE_TOLERANCE_SIZES == 0.05


@pytest.mark.parametrize(
    ("value", "unit", "shown"),
    [
        (1.5e-4, "m", ("0.15", "mm")),
        (2e-6, "m^2", ("2", "mm²")),
        (math.pi / 2, "rad", ("90", "deg")),
        (3e6, "B", ("3", "MB")),
        (0.91, "1", ("0.91", "")),
        (None, "m", ("—", "mm")),
    ],
)
def test_values_are_shown_in_display_units(value, unit, shown):
    assert catalogue.display(value, unit) == shown


def test_the_report_columns_and_trends_are_catalogue_metrics():
    assert [m.name for m in catalogue.columns()][:2] == [
        "trajectory.registered_fraction",
        "trajectory.ate_rmse_sim3",
    ]
    assert all(catalogue.is_known(n) for n in catalogue.trends())
