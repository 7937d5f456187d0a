"""The metric catalogue: every metric BoreBench reports, with its unit, how it is shown,
which direction is better, what it means and the tolerance or window it uses.

Gates, the report, the command line's tables and docs/metrics.md all read this one list,
and `Metric` refuses a name that is not in it. Names are stable (DESIGN.md): gates, the
results history and other tools key on them. An alias is another name for a catalogue
metric's number, accepted where names are read (gates, history queries) and never
written.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Literal

from formats.errors import BoreBenchError

Better = Literal["lower", "higher", "zero", "none"]

# SI unit → (factor, unit shown to people).
DISPLAY: dict[str, tuple[float, str]] = {
    "m": (1e3, "mm"),
    "m^2": (1e6, "mm²"),
    "rad": (180 / math.pi, "deg"),
    "B": (1e-6, "MB"),
    "m/m": (1e3, "mm/m"),
    "s": (1.0, "s"),
    "px": (1.0, "px"),
    "1": (1.0, ""),
}

# Tolerances and windows, named once (the scorer reads them from here).
GEOMETRY_TAU = "τ: the scene's `tolerance` (default 1 % of the pipe's size)"
MESH_COVERAGE_TOLERANCE_SIZES = 0.05
MESH_COVERAGE_TAU = "τ_cov = 5 % of the pipe's size, after the trajectory's Sim(3), no ICP"
RPE_SEGMENT_FRACTION = 0.1
RPE_WINDOW = "segments of a tenth of the path travelled (at most 1 m)"
DISPLACEMENT_WINDOW = (
    "48 px patches every 32 px, 1 mm contrast normalisation, median of 3 × 3 patches, "
    "best global (s, θ) shift removed"
)
ALIGNED = "after the Sim(3) of the camera poses (centres and orientations) and ICP at τ"
UNREFINED = "after the Sim(3) of the camera poses (centres and orientations), no ICP"
CAMERA_GRID = (
    "256 samples along the longer image side; fisheyes within the largest circle about the "
    "principal point that fits the image (below 90°)"
)
PROFILE_ALIGNED = "rigid motion of the poses (centres and orientations), then ICP at τ (best fit)"


class UnknownMetric(BoreBenchError):
    """A metric name the catalogue does not hold."""


@dataclass(frozen=True)
class MetricInfo:
    name: str
    unit: str  # SI, as in scores.json
    better: Better
    meaning: str
    window: str | None = None  # the tolerance, window or alignment the value depends on
    label: str | None = None  # short header: the metric is a column of the report's table
    trend: bool = False  # plotted over the history in the report
    aliases: tuple[str, ...] = ()

    @property
    def display_unit(self) -> str:
        return DISPLAY[self.unit][1]


def _m(name: str, unit: str, better: Better, meaning: str, **kw: Any) -> MetricInfo:
    return MetricInfo(name, unit, better, meaning, **kw)


METRICS: tuple[MetricInfo, ...] = (
    # trajectory
    _m(
        "trajectory.registered_fraction",
        "1",
        "higher",
        "Frames with a pose, over the frames the method was given.",
        label="registered fraction",
    ),
    _m(
        "trajectory.ate_rmse_sim3",
        "m",
        "lower",
        "RMS distance of the camera centres from the truth after the best similarity.",
        window="Sim(3) of the camera centres (Umeyama)",
        label="ATE sim3",
        trend=True,
    ),
    _m(
        "trajectory.ate_rmse_se3",
        "m",
        "lower",
        "RMS distance of the camera centres from the truth after the best rigid motion; "
        "only for outputs that claim metric scale.",
        window="SE(3) of the camera centres",
    ),
    _m(
        "trajectory.rpe_per_m",
        "m/m",
        "lower",
        "RMS relative translation error per metre travelled; only for outputs that claim "
        "metric scale.",
        window=RPE_WINDOW,
    ),
    _m(
        "trajectory.scale_error",
        "1",
        "lower",
        "How far the scale of the Sim(3) that aligns the trajectory to the truth is from 1; "
        "only for outputs that claim metric scale.",
    ),
    # fit
    _m(
        "fit.diameter_error",
        "1",
        "lower",
        "Median relative error of the size of free-size section fits of the final model.",
        label="fit diameter error",
    ),
    _m(
        "fit.axis_angle_error",
        "rad",
        "lower",
        "Median angle between fitted section axes and the true centreline.",
        window="after the trajectory's Sim(3)",
    ),
    # surface
    _m(
        "surface.truth_area",
        "m^2",
        "none",
        "Area of the traversed true wall: the truth surface whose projection on the "
        "centreline lies between the first and the last camera (for a laser profiler, "
        "ring); the same wall every coverage and recall is measured on.",
    ),
    _m(
        "surface.mesh_area",
        "m^2",
        "higher",
        "Area of the reconstructed mesh in the truth's frame (after the scoring Sim(3)), "
        "whatever made it; its area as given is in the params.",
    ),
    _m(
        "surface.mesh_coverage",
        "1",
        "higher",
        "Share of the traversed true wall within τ_cov of the mesh.",
        window=MESH_COVERAGE_TAU,
        label="mesh coverage",
    ),
    _m(
        "surface.panorama_area",
        "m^2",
        "higher",
        "Wall area the panorama covers, in the truth's frame (its own area × the scoring "
        "Sim(3)'s scale squared).",
        label="panorama area",
    ),
    _m(
        "surface.panorama_coverage",
        "1",
        "higher",
        "Share of the traversed true wall the panorama covers, once registered to the atlas.",
        window="global (s, θ) shift onto the truth atlas",
        label="panorama coverage",
        trend=True,
    ),
    _m(
        "surface.panorama_coverage_seen",
        "1",
        "higher",
        "Share of the traversed true wall some video frame imaged (true poses and camera, "
        "image circle and the wall's own occlusion) that the panorama covers: what a method "
        "lost, apart from the wall no frame saw (seen_share).",
        window="global (s, θ) shift onto the truth atlas",
        label="panorama coverage of the seen wall",
    ),
    _m(
        "surface.panorama_mesh_ratio",
        "1",
        "none",
        "Panorama area over mesh area (001 reports 1.87 on copper, 1.05 on its box section).",
    ),
    # panorama
    _m(
        "panorama.displacement_median",
        "m",
        "lower",
        "Median residual displacement of panorama patches against the truth atlas.",
        window=DISPLACEMENT_WINDOW,
        label="displacement median",
        trend=True,
    ),
    _m(
        "panorama.displacement_p95",
        "m",
        "lower",
        "95th percentile of the residual displacement of panorama patches.",
        window=DISPLACEMENT_WINDOW,
        label="displacement p95",
    ),
    _m(
        "panorama.ncc",
        "1",
        "higher",
        "|Normalised cross-correlation| of the panorama with the registered atlas.",
        window="1 mm contrast normalisation",
    ),
    _m(
        "panorama.defect_error_max",
        "m",
        "lower",
        "Largest displacement at a true defect (that of the nearest matched patch).",
        window=DISPLACEMENT_WINDOW,
    ),
    # geometry (Tanks and Temples, GOM)
    *(
        _m(
            f"geometry.accuracy_{stat}",
            "m",
            "lower",
            f"{text} distance from the reconstruction to the true surface.",
            window=ALIGNED,
        )
        for stat, text in (
            ("mean", "Mean"),
            ("median", "Median"),
            ("sigma", "Standard deviation of the"),
            ("p95", "95th percentile of the"),
        )
    ),
    _m(
        "geometry.deviation_mean",
        "m",
        "zero",
        "Mean signed deviation from the true surface, + outside the wall (GOM).",
        window=ALIGNED,
    ),
    _m(
        "geometry.deviation_max",
        "m",
        "zero",
        "Largest signed deviation (furthest outside the wall).",
        window=ALIGNED,
    ),
    _m(
        "geometry.deviation_min",
        "m",
        "zero",
        "Smallest signed deviation (furthest inside the wall).",
        window=ALIGNED,
    ),
    _m(
        "geometry.deviation_sigma",
        "m",
        "lower",
        "Standard deviation of the signed deviation.",
        window=ALIGNED,
    ),
    _m(
        "geometry.completeness_mean",
        "m",
        "lower",
        "Mean distance from the traversed true wall to the reconstruction.",
        window=ALIGNED,
    ),
    _m(
        "geometry.completeness_median",
        "m",
        "lower",
        "Median distance from the traversed true wall to the reconstruction.",
        window=ALIGNED,
    ),
    _m(
        "geometry.precision",
        "1",
        "higher",
        "Share of the reconstruction within τ of the true surface.",
        window=f"{GEOMETRY_TAU}, {ALIGNED}",
    ),
    _m(
        "geometry.recall",
        "1",
        "higher",
        "Share of the traversed true wall within τ of the reconstruction (completeness at τ).",
        window=f"{GEOMETRY_TAU}, {ALIGNED}",
        aliases=("geometry.completeness",),
    ),
    _m(
        "geometry.fscore",
        "1",
        "higher",
        "Harmonic mean of precision and recall at τ.",
        window=f"{GEOMETRY_TAU}, {ALIGNED}",
    ),
    # the same before ICP: how much the refinement moved
    *(
        _m(
            f"geometry_unrefined.{stat}",
            unit,
            better,
            f"{text}, before ICP (as the camera poses align the reconstruction).",
            window=UNREFINED if "τ" not in text else f"{GEOMETRY_TAU}, {UNREFINED}",
        )
        for stat, unit, better, text in (
            ("accuracy_mean", "m", "lower", "Mean distance to the true surface"),
            ("accuracy_median", "m", "lower", "Median distance to the true surface"),
            ("completeness_median", "m", "lower", "Median distance of the wall to it"),
            ("precision", "1", "higher", "Share of the reconstruction within τ"),
            ("recall", "1", "higher", "Share of the traversed wall within τ"),
            ("fscore", "1", "higher", "F-score at τ"),
        )
    ),
    # laser profiles
    _m(
        "profile.usable_fraction",
        "1",
        "higher",
        "Frames whose laser ring the method extracted and triangulated (002: a usable ring).",
        label="usable rings",
    ),
    _m(
        "profile.extraction_error_median",
        "px",
        "lower",
        "Median distance of the extracted stripe pixels from the truth stripe's projection.",
        window="visible stretches of truth/stripes, per usable frame",
    ),
    _m(
        "profile.extraction_error_p95",
        "px",
        "lower",
        "95th percentile of the extracted stripe pixels' distance from the truth projection.",
        window="visible stretches of truth/stripes, per usable frame",
    ),
    _m(
        "profile.error_mean",
        "m",
        "lower",
        "Mean absolute distance of the placed rings' points from the true wall (the signed "
        "mean, GOM's 'mean distance', is in params).",
        window=PROFILE_ALIGNED,
        label="profile error",
        trend=True,
    ),
    _m(
        "profile.error_sigma",
        "m",
        "lower",
        "Standard deviation of the placed rings' signed distances from the true wall (GOM's "
        "sigma).",
        window=PROFILE_ALIGNED,
    ),
    _m(
        "profile.deviation_max",
        "m",
        "zero",
        "Largest signed distance of a ring point from the true wall, + outside it (GOM max).",
        window=PROFILE_ALIGNED,
    ),
    _m(
        "profile.deviation_min",
        "m",
        "zero",
        "Smallest signed distance of a ring point from the true wall, − inside it (GOM min).",
        window=PROFILE_ALIGNED,
    ),
    _m(
        "profile.diameter_error",
        "m",
        "lower",
        "Median absolute error of the rings' diameters as the profiler reports them, "
        "against the true section's mean diameter at the ring (without reported diameters: "
        "a least-squares circle of the points against the same fit of the truth's lit curve).",
        label="ring diameter error",
    ),
    _m(
        "profile.ovality_error",
        "1",
        "lower",
        "Median absolute error of the rings' ovality, (Dmax − Dmin) / Dmean, as reported "
        "against the scene's (without reported ovalities: a conic fit of the points against "
        "the same fit of the truth's lit curve).",
    ),
    _m(
        "profile.defects_found",
        "1",
        "higher",
        "Share of the machined holes and slots of the lit wall found: a ring's stripe missing "
        "over the defect's extent.",
        window="the defect's extent widened by 0.5 mm, after the profile alignment",
    ),
    _m(
        "profile.defect_size_error_max",
        "m",
        "lower",
        "Largest error of a found hole's or slot's size around the wall: per defect, the "
        "median |arc of missing stripe − the true outline's extent around at that ring's s| "
        "over the rings crossing where that extent changes by at most 1.5 per unit of s (a "
        "circle's chord at 80 % of its diameter; a slot around keeps clear of its round "
        "ends); a ring across a 45° slot sees width / sin 45°, not its whole span.",
    ),
    _m(
        "profile.calibration_baseline_error",
        "m",
        "lower",
        "Error of the laser's baseline (apex ahead of the lens) the method triangulated with.",
    ),
    _m(
        "profile.calibration_tilt_error",
        "rad",
        "lower",
        "Angle between the laser axis the method used and the true one (pitch and yaw).",
    ),
    _m(
        "profile.calibration_opening_error",
        "rad",
        "lower",
        "Error of the laser cone's opening angle α the method used.",
    ),
    _m(
        "profile.calibration_offset_error",
        "m",
        "lower",
        "Error of the laser apex's offset from the optical axis (cones only: a plane's apex "
        "can slide within it).",
    ),
    # camera calibration
    _m(
        "calibration.focal_error",
        "1",
        "lower",
        "Relative error of the focal length of the camera the method used (camera.json: "
        "nominal, or calibrated from the checkerboard clip), the larger of fx and fy.",
        window="against truth/camera.json",
    ),
    _m(
        "calibration.principal_point_error",
        "px",
        "lower",
        "Distance of the used camera's principal point from the true one.",
        window="against truth/camera.json",
    ),
    _m(
        "calibration.max_displacement_px",
        "px",
        "lower",
        "Worst pixel displacement of the used camera against the true one: a dense pixel "
        "grid of the valid image unprojected with the true camera, projected with the used "
        "one (the median is in params).",
        window=CAMERA_GRID,
    ),
    _m(
        "calibration.reprojection_rms_px",
        "px",
        "lower",
        "RMS reprojection error of the checkerboard corners after calibration (runs that "
        "calibrated from a clip only).",
        window="the board's inner corners in the clip frames used",
    ),
    _m(
        "calibration.nominal_max_displacement_px",
        "px",
        "none",
        "The same worst displacement for the nominal camera (observed/camera.json): what "
        "calibrating started from.",
        window=CAMERA_GRID,
    ),
    # cost
    _m(
        "cost.total_s",
        "s",
        "lower",
        "Wall time of the whole method (a resumed stage counts the time it took when it ran).",
        label="total time",
        trend=True,
    ),
    _m("cost.peak_rss_bytes", "B", "lower", "Peak resident memory of the method's process."),
)

CATALOGUE: dict[str, MetricInfo] = {m.name: m for m in METRICS}
ALIASES: dict[str, str] = {a: m.name for m in METRICS for a in m.aliases}
# Stage timings are named after a method's stages (cost.sfm_s, cost.unwrap_s, …).
STAGE_COST = re.compile(r"cost\.([a-z][a-z0-9_]*)_s")


def stage_cost_info(name: str) -> MetricInfo:
    stage = STAGE_COST.fullmatch(name).group(1)
    return MetricInfo(name, "s", "lower", f"Wall time of the method's {stage} stage.")


def canonical(name: str) -> str:
    """The catalogue name of `name` (an alias gives its metric's name); UnknownMetric if
    the catalogue holds neither."""
    if name in CATALOGUE or STAGE_COST.fullmatch(name):
        return name
    if name in ALIASES:
        return ALIASES[name]
    raise UnknownMetric(f"unknown metric {name!r} (see docs/metrics.md)")


def is_known(name: str) -> bool:
    try:
        canonical(name)
    except UnknownMetric:
        return False
    return True


def info(name: str) -> MetricInfo:
    name = canonical(name)
    return CATALOGUE[name] if name in CATALOGUE else stage_cost_info(name)


def columns() -> list[MetricInfo]:
    """The metrics shown as columns of the report's table, in catalogue order."""
    return [m for m in METRICS if m.label]


def trends() -> list[str]:
    return [m.name for m in METRICS if m.trend]


def display(value: float | None, unit: str) -> tuple[str, str]:
    """(value, unit) as people read them: millimetres, mm², degrees, MB; "—" for none."""
    factor, shown = DISPLAY.get(unit, (1.0, unit))
    if value is None:
        return "—", shown
    return f"{value * factor:.4g}", shown


@dataclass
class Metric:
    """One score: a catalogue name, its value in SI units and the parameters it used."""

    name: str
    value: float
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.name != canonical(self.name):
            raise UnknownMetric(f"{self.name!r} is an alias; write {canonical(self.name)!r}")
        self.value = float(self.value)

    @property
    def unit(self) -> str:
        return info(self.name).unit

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "value": self.value, "unit": self.unit, "params": self.params}


def markdown() -> str:
    """docs/metrics.md: the catalogue as a page (a test keeps the file in step)."""
    lines = [
        "# Metrics",
        "",
        "Generated from `bench/catalogue.py` (`python -m bench.catalogue > docs/metrics.md`);",
        "a test keeps this page in step. Values in `scores.json` are SI; tables and the",
        "report show the display unit. Better: which direction is an improvement (`zero`:",
        "closer to zero; `none`: a fact, not a score).",
        "",
        "| metric | unit | shown in | better | meaning | tolerance, window or alignment |",
        "|---|---|---|---|---|---|",
    ]
    for m in METRICS:
        aliases = f" Alias: `{'`, `'.join(m.aliases)}` (the same number)." if m.aliases else ""
        shown = m.display_unit or "—"
        lines.append(
            f"| `{m.name}` | {m.unit} | {shown} | {m.better} | {m.meaning}{aliases} | "
            f"{m.window or ''} |"
        )
    lines.append(
        "| `cost.<stage>_s` | s | s | lower | Wall time of each stage of the method "
        "(`cost.sfm_s`, `cost.unwrap_s`, …). | |"
    )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
