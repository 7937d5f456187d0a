"""The difficulty section of the report (bench.report.difficulties): a sweep whose matrix
has factors gets, per factor, registered fraction, ATE and panorama coverage against the
levels, medians over seeds, and the breaking point where registration falls below 90 %."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from bench.report import (
    BREAKING_REGISTERED,
    breaking_points,
    difficulties,
    difficulty_series,
    factor_level,
    metric_values,
)
from bench.sweep import Job

MATRIX = {"factors": [{"field": "wall.richness", "levels": [1.0, 0.3, 0.1]}]}
# registered fraction per level and seed: healthy, then one bad seed, then broken
REGISTERED = {"1.0": (1.0, 1.0, 0.95), "0.3": (1.0, 0.5, 0.95), "0.1": (0.2, None, 0.4)}


def sweep() -> tuple[list[dict], list[dict]]:
    jobs, metrics = [], []
    for level, fractions in REGISTERED.items():
        for seed, fraction in enumerate(fractions):
            job = Job("tiny", "videoscope-unwrap", seed, changes=(("wall.richness", float(level)),))
            status = "failed" if fraction is None else "complete"
            jobs.append(
                {"key": job.key, "scene": job.label, "method": job.method, "status": status}
            )
            if fraction is not None:
                metrics.append(
                    {"key": job.key, "name": "trajectory.registered_fraction", "value": fraction}
                )
                metrics.append(
                    {"key": job.key, "name": "trajectory.ate_rmse_sim3", "value": 1e-4 / fraction}
                )
    return jobs, metrics


def test_a_job_label_gives_back_its_factor_and_level():
    job = Job("tiny", "m", 1, changes=(("motion.offset", "3 mm"),))
    assert job.label == "tiny@motion.offset=3 mm"
    assert factor_level(job.label) == ("tiny", "motion.offset", "3 mm")
    assert factor_level("tiny") is None
    assert factor_level("scenes/a@b.toml") is None  # an @ in a path is not a level


def test_series_are_medians_over_seeds_and_a_failed_job_registered_nothing():
    jobs, metrics = sweep()
    values = metric_values(metrics)
    levels = ["1.0", "0.3", "0.1"]
    series = difficulty_series(
        jobs, values, "wall.richness", levels, "trajectory.registered_fraction"
    )
    ((label, points),) = series.items()
    assert label == "tiny / videoscope-unwrap"
    assert [p.x for p in points] == [0, 1, 2]
    assert [p.y for p in points] == [1.0, 0.95, 0.2]  # the failed seed counts as 0
    ate = difficulty_series(jobs, values, "wall.richness", levels, "trajectory.ate_rmse_sim3")
    assert [p.y for p in ate[label]] == pytest.approx(
        [0.1, 0.1053, 0.375], rel=1e-3
    )  # mm, the failed seed has none
    assert breaking_points(series) == {label: 2.0}
    assert BREAKING_REGISTERED == 0.9


def test_the_section_says_where_each_method_breaks_and_draws_four_plots():
    jobs, metrics = sweep()
    (factor,) = difficulties(MATRIX, jobs, metrics)
    assert factor.field == "wall.richness"
    assert "tiny / videoscope-unwrap at 0.1" in factor.caption
    assert [p.name for p in factor.plots] == [
        "trajectory.registered_fraction",
        "trajectory.ate_rmse_sim3",
        "surface.panorama_coverage",
        "surface.panorama_coverage_seen",
    ]
    svg = ET.fromstring(str(factor.plots[0].svg))
    titles = [t.text for t in svg.iter("{http://www.w3.org/2000/svg}title")]
    assert any("wall.richness = 0.1" in (t or "") for t in titles)
    assert difficulties({}, jobs, metrics) == []  # no factors, no section
