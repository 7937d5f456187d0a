"""The one scorer: every metric of a reconstruction's outputs against a dataset's truth.

`score(truth, outputs)` holds the only sequence of metrics, for runs and other tools'
files alike (bench/outputs.py loads both). Metrics are catalogue entries (bench/catalogue.py)
in SI units; a metric the outputs cannot give is absent, never zero. The outputs meet the
truth through the Sim(3) of their camera centres (matched by frame), refined by ICP for
the geometry. Nothing here writes files: the caller writes scores.json and the heatmaps
from what `score` returns.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formats.threads import hold_libraries
from sim.camera_models import CameraModel

from . import catalogue
from .catalogue import Metric
from .geometry import (
    ICP_TARGET_SAMPLES,
    SCORE_SAMPLES,
    GeometryResult,
    Surface,
    geometry_scores,
    icp_refine,
    keep_if_closer,
    mesh_surface,
    signed_deviation,
)
from .metrics import calibration as cal_metrics
from .metrics import panorama as pano_metrics
from .metrics import profile, visibility
from .metrics.surface import (
    distance_stats,
    mesh_area,
    point_to_mesh,
    sample_triangles,
    triangle_normals,
)
from .metrics.trajectory import (
    Similarity,
    ate_rmse,
    path_length,
    rpe_per_metre,
    sim3_from_poses,
)
from .outputs import Outputs, Panorama, Profiles, Reconstruction, Trajectory
from .truth import ScoreError, Truth

log = logging.getLogger(__name__)

# Contrast normalisation window for panorama matching, and the neighbourhood (patches)
# of the displacement field's median filter: on the copper preset a panorama built from
# the true poses and surface measures 0.10 mm median displacement with these, 0.34 mm
# with a 2 mm window and no filter (docs/results-001.md).
LOCAL_NORMALISATION_M = 1e-3
DISPLACEMENT_MEDIAN_PATCHES = 3
PATCH_PX, STRIDE_PX = 48, 32
# A found run belongs to a hole or slot when its centre lies within the defect's extent
# widened by this (a few scan lines and half a 0.5 mm robot step).
PROFILE_DEFECT_MARGIN_M = 0.5e-3
# Cells of the traversed wall checked for having been seen by a frame, about: blocks of
# a few panorama pixels (four wall samples each), so the check costs seconds.
SEEN_CELLS = 40_000


@dataclass
class Scored:
    """The metrics, and what the heatmaps are drawn from."""

    metrics: list[Metric]
    geometry: GeometryResult | None = None
    displacement: tuple[Any, np.ndarray, tuple[int, int]] | None = None  # field, mm, shape
    s_range: tuple[float, float] = (0.0, 0.0)
    tau: float = 0.0


# --------------------------------------------------------------------------- trajectory


def trajectory_metrics(
    truth: Truth, traj: Trajectory, metric: bool = True
) -> tuple[list[Metric], Similarity | None]:
    """trajectory.*, and the Sim(3) that brings the outputs onto the truth for everything
    else: from the camera centres and orientations (`sim3_from_poses`). The ATE keeps the
    field's definition (Umeyama on the centres, as evo computes it). Figures that assume
    metric scale (SE(3) ATE, RPE per metre, scale error) only where the outputs claim it."""
    idx = traj.frames
    if len(idx) and idx.max() >= len(truth.poses):
        raise ScoreError("the trajectory's frames are not frames of this dataset's video")
    metrics = [
        Metric(
            "trajectory.registered_fraction",
            len(idx) / max(traj.given, 1),
            {"registered": len(idx), "frames": traj.given},
        )
    ]
    if len(idx) < 3:
        return metrics, None
    est, gt = traj.poses, truth.poses[idx]
    sim_err, centres = ate_rmse(est[:, :3, 3], gt[:, :3, 3], with_scale=True)
    align = sim3_from_poses(est, gt, lever=float(np.median(truth.sizes())) / 2)
    posed = float(np.sqrt(np.mean(np.sum((align.apply(est[:, :3, 3]) - gt[:, :3, 3]) ** 2, 1))))
    params = {
        "alignment": "sim3 of the centres",
        "frames": len(idx),
        "matrix": centres.matrix().tolist(),
        "scoring_alignment": "sim3 of the centres and orientations (sim3_from_poses)",
        "scoring_matrix": align.matrix().tolist(),
        "ate_rmse_scoring_alignment_m": posed,
    }
    metrics.append(Metric("trajectory.ate_rmse_sim3", sim_err, params))
    if not metric:
        log.info("trajectory without metric scale: no SE(3) ATE, RPE per metre or scale error")
        return metrics, align
    se_err, rigid = ate_rmse(est[:, :3, 3], gt[:, :3, 3], with_scale=False)
    length = float(path_length(gt[:, :3, 3])[-1])
    segment = min(1.0, catalogue.RPE_SEGMENT_FRACTION * length)
    se_params = {"alignment": "se3", "frames": len(idx), "matrix": rigid.matrix().tolist()}
    metrics += [
        Metric("trajectory.ate_rmse_se3", se_err, se_params),
        Metric("trajectory.rpe_per_m", rpe_per_metre(est, gt, segment), {"segment_m": segment}),
        Metric(
            "trajectory.scale_error",
            abs(centres.scale - 1.0),
            {"sim3_scale": centres.scale, "path_length_m": length},
        ),
    ]
    return metrics, align


# --------------------------------------------------------------------------- fit


def fit_metrics(truth: Truth, fit: dict[str, Any], sim: Similarity) -> list[Metric]:
    out = []
    measured_secs = fit.get("measured_sections", [])
    if measured_secs:
        centres = sim.apply(np.array([m["centre"] for m in measured_secs]))
        s = truth.project_to_centreline(centres)
        # In the run's own metres: the size a user reads off the model.
        measured = np.array([m["size_m"] for m in measured_secs])
        true = np.interp(s, truth.centreline["s"], truth.sizes())
        err = np.abs(measured - true) / true
        params = {
            "sections": len(err),
            "p95": float(np.percentile(err, 95)),
            "max": float(err.max()),
            "measured_m": float(np.median(measured)),
            "note": "free-size fits of the final model's slices, in the run's metres",
        }
        out.append(Metric("fit.diameter_error", float(np.median(err)), params))
    secs = fit.get("sections", [])
    if secs:
        centres = sim.apply(np.array([x["centre"] for x in secs]))
        axes = np.array([sim.apply_rotation(np.array(x["axis"])) for x in secs])
        tangents = truth.tangent_at(truth.project_to_centreline(centres))
        ang = np.arccos(np.clip(np.abs((axes * tangents).sum(1)), 0, 1))
        params = {"sections": len(ang), "max": float(ang.max())}
        out.append(Metric("fit.axis_angle_error", float(np.median(ang)), params))
    return out


# --------------------------------------------------------------------------- surface


def traversed_range(truth: Truth, by_laser: bool = False) -> tuple[float, float]:
    """The wall the probe measured: between its first and last camera, or for a laser
    profiler's outputs, between the first and last ring it lit (ahead of the camera)."""
    points = truth.lit_points() if by_laser else np.zeros((0, 3))
    if not len(points):
        points = truth.poses[:, :3, 3]
    s = truth.project_to_centreline(points)
    return float(s.min()), float(s.max())


def mesh_coverage_tolerance(truth: Truth) -> float:
    return catalogue.MESH_COVERAGE_TOLERANCE_SIZES * float(np.median(truth.sizes()))


# The traversed wall, one definition for every area and every recall: the truth surface
# (inner wall, defects and their side faces) whose projection on the centreline
# (`Truth.project_to_centreline`) lies in the traversed range. Before, the area came from
# the centreline's perimeters and the recall from nearest-sample filtering (2.6 % apart).


def truth_wall_points(
    truth: Truth, s0: float, s1: float, spacing: float, most: int | None = None
) -> np.ndarray:
    """Points every `spacing` (area-weighted; at most `most`, then evenly sparser) on the
    traversed wall [s0, s1]: sampled on the triangles that reach into the range only,
    then cut at the range exactly."""
    return truth_wall_samples(truth, s0, s1, spacing, most)[0]


def truth_wall_samples(
    truth: Truth, s0: float, s1: float, spacing: float, most: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """truth_wall_points and the truth's normal at each (its triangle's)."""
    vertices, triangles = truth.surface()
    tri_s, reach = truth.triangle_s()
    near = triangles[(tri_s >= s0 - reach) & (tri_s <= s1 + reach)]
    pts, tri = sample_triangles(vertices, near, spacing, most=most)
    s = truth.project_to_centreline(pts)
    keep = (s >= s0) & (s <= s1)
    return pts[keep], triangle_normals(vertices, near[tri[keep]])


def traversed_area(truth: Truth, s0: float, s1: float) -> float:
    """Area of the traversed wall: the truth triangles whose centroid projects into [s0, s1]
    (triangles are far smaller than the range, so the cut's raggedness is negligible)."""
    vertices, triangles = truth.surface()
    s, _ = truth.triangle_s()
    tri = vertices[triangles[(s >= s0) & (s <= s1)]]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return float(0.5 * np.linalg.norm(cross, axis=1).sum())


def mesh_metrics(
    truth: Truth, recon: Reconstruction, sim: Similarity | None, s_range
) -> list[Metric]:
    """surface.mesh_area and surface.mesh_coverage (the traversed wall within τ_cov of the
    mesh), both in the truth's frame after the scoring Sim(3), whatever made the mesh: a
    run's own metres differ from it by the scale error squared (1.2 % on `tiny`); that
    area is kept in the params."""
    aligned = recon.vertices if sim is None else sim.apply(recon.vertices)
    area = mesh_area(aligned, recon.triangles)
    frame = "sim3 from the trajectory" if sim is not None else "none (as given)"
    own = {"area_as_given_m2": mesh_area(recon.vertices, recon.triangles)}
    metrics = [Metric("surface.mesh_area", area, {"frame": frame, **own})]
    if area <= 0:
        return metrics
    tau = mesh_coverage_tolerance(truth)
    wall = truth_wall_points(truth, *s_range, spacing=tau / 2, most=SCORE_SAMPLES)
    covered = point_to_mesh(wall, aligned, recon.triangles) < tau
    top = np.cos(truth.theta_of(wall)) > 0
    params = {
        "tau_m": tau,
        "alignment": frame,
        "top_half": float(covered[top].mean()),
        "bottom_half": float(covered[~top].mean()),
    }
    metrics.append(Metric("surface.mesh_coverage", float(covered.mean()), params))
    return metrics


def reach(truth: Truth, points: np.ndarray, tau: float) -> tuple[float, float]:
    """The stretch of pipe (s) that aligned reconstruction points lie along, widened by 2τ:
    ICP's target. Cropped to the traversed wall instead, the target pulls a
    reconstruction that reaches beyond it (a forward-looking camera sees ahead of its last
    pose) back along the unobserved axis: on `tiny`, ICP slid the mesh 1.7 mm and rolled
    it 10° to put more of it over the cropped wall."""
    step = max(1, len(points) // 20_000)
    s = truth.project_to_centreline(points[::step])
    lo, hi = np.percentile(s, [0.5, 99.5]) if len(s) else (0.0, 0.0)
    first, last = float(truth.centreline["s"][0]), float(truth.centreline["s"][-1])
    return max(first, float(lo) - 2 * tau), min(last, float(hi) + 2 * tau)


def geometry_metrics(
    truth: Truth, recon: Reconstruction, sim: Similarity | None, metric: bool, s_range
) -> tuple[list[Metric], GeometryResult]:
    """geometry.*: the reconstruction aligned by `sim` (None: as given), ICP at τ."""
    tau = truth.tolerance()
    if recon.triangles is not None:
        # Sampled at τ/2 in metres: in its own units, τ/2 over its scale where it has none.
        own_tau = tau if metric or sim is None else tau / sim.scale
        surface = mesh_surface(recon.vertices, recon.triangles, own_tau)
    else:
        surface = Surface(recon.vertices, kind=recon.kind)
    wall = truth_wall_points(truth, *s_range, spacing=tau / 2, most=SCORE_SAMPLES)
    moved = surface.points if sim is None else sim.apply(surface.points)
    stretch = reach(truth, moved, tau)
    target = truth_wall_samples(truth, *stretch, spacing=tau / 2, most=ICP_TARGET_SAMPLES)
    result = geometry_scores(truth, surface, wall, sim, tau, target=target)
    for m in result.metrics:
        m.params["source"] = recon.source
    return result.metrics, result


# --------------------------------------------------------------------------- panorama


def seen_wall_fraction(
    truth: Truth, s_range, px_per_m: float, width: int, row0: int, shape: tuple[int, int]
) -> np.ndarray | None:
    """How much of each cell of the traversed wall's grid (rows from atlas row `row0`, at
    `px_per_m`, `width` columns) some video frame imaged (bench.metrics.visibility), in
    blocks of about SEEN_CELLS in all; None without the true camera."""
    if truth.camera is None or not len(truth.poses) or not shape[0] * shape[1]:
        return None
    c = truth.camera
    camera = CameraModel(c["model"], c["width"], c["height"], tuple(c["params"]), truth.max_theta)
    block = max(1, math.ceil(math.sqrt(shape[0] * shape[1] / SEEN_CELLS)))
    points, _ = truth_wall_samples(truth, *s_range, spacing=block / px_per_m / 2)
    poses = truth.poses[visibility.frames_to_check(len(truth.poses))]
    seen = visibility.seen_points(points, poses, camera, visibility.mesh_caster(*truth.surface()))
    s = truth.project_to_centreline(points)
    rows = np.floor((s - truth.atlas_info["s_start_m"]) * px_per_m).astype(int) - row0
    cols = np.floor(truth.fraction_of(points) * width).astype(int) % width
    return visibility.block_fraction(rows, cols, seen, shape, block)


def submerged_wall(truth: Truth, px_per_m: float, width: int, shape: tuple[int, int]):
    """Which cells of the atlas grid (at `px_per_m`, `width` columns, `shape`) lie under
    standing water: the camera sees the water's surface there, not the wall the atlas
    paints, so no panorama can match the atlas in them. None without water."""
    if truth.water() is None or not shape[0] * shape[1]:
        return None
    block = max(1, math.ceil(math.sqrt(shape[0] * shape[1] / SEEN_CELLS)))
    s0 = truth.atlas_info["s_start_m"]
    points, _ = truth_wall_samples(truth, s0, s0 + shape[0] / px_per_m, block / px_per_m / 2)
    # Straight up (gravity is −Z) from a wall point under water, the water's surface.
    up = np.broadcast_to([0.0, 0.0, 1.0], points.shape)
    wet = np.isfinite(visibility.mesh_caster(*truth.water())(points, up))
    rows = np.floor((truth.project_to_centreline(points) - s0) * px_per_m).astype(int)
    cols = np.floor(truth.fraction_of(points) * width).astype(int) % width
    sampled = visibility.block_fraction(rows, cols, np.zeros(len(wet)), shape, block) < 0.5
    return sampled & (visibility.block_fraction(rows, cols, wet, shape, block) > 0.5)


def panorama_metrics(
    truth: Truth, pano: Panorama, s_range, scale: float = 1.0
) -> tuple[list[Metric], Any]:
    """surface.panorama_area (in the truth's frame: the run's own area × the scoring
    Sim(3)'s `scale` squared, as the mesh's) and _coverage, panorama.ncc, displacement
    and defect error; and the displacement field (field, magnitudes in m, panorama
    shape) or None."""
    rgba, grid = pano.rgba, pano.grid
    covered = rgba[..., 3] > 0
    px, width = grid.px_per_m, grid.width_px
    own = float(covered.sum() * grid.cell_area_m2)
    area_params = {"px_per_m": px, "area_as_given_m2": own, "scale": scale}
    metrics = [Metric("surface.panorama_area", own * scale**2, area_params)]
    atlas_info = truth.atlas_info
    atlas = pano_metrics.resample_to(truth.atlas(), atlas_info["px_per_m"], px, width)
    sigma = LOCAL_NORMALISATION_M * px
    a_norm = pano_metrics.normalise_local(pano_metrics.grey(atlas), sigma)
    wet = submerged_wall(truth, px, width, a_norm.shape)
    if wet is not None:  # compared on the dry wall only
        a_norm = np.where(wet, 0.0, a_norm)
    p_norm = pano_metrics.normalise_local(pano_metrics.grey(rgba), sigma, covered)
    row, col, peak = pano_metrics.global_shift(p_norm, a_norm)
    # Coverage of the traversed wall, on the atlas grid at the panorama's pitch.
    on_atlas = pano_metrics.placed_on_atlas(covered, (row, col), a_norm.shape)
    t0 = int((s_range[0] - atlas_info["s_start_m"]) * px)
    t1 = int(math.ceil((s_range[1] - atlas_info["s_start_m"]) * px))
    traversed = on_atlas[max(t0, 0) : t1]
    top = np.cos(2 * np.pi * (np.arange(width) + 0.5) / width) > 0  # atlas columns by θ
    params = {
        "alignment": "global (s, θ) shift",
        "s_m": row / px + atlas_info["s_start_m"] - grid.s_start_m,
        "theta_fraction": col / width,
        "peak_ncc": peak,
        "top_half": float(traversed[:, top].mean()),
        "bottom_half": float(traversed[:, ~top].mean()),
    }
    metrics.append(Metric("surface.panorama_coverage", float(traversed.mean()), params))
    seen = seen_wall_fraction(truth, s_range, px, width, max(t0, 0), traversed.shape)
    if seen is not None:
        checked = len(visibility.frames_to_check(len(truth.poses)))
        params = {"seen_share": float(seen.mean()), "frames_checked": checked}
        share = visibility.covered_share_of_seen(traversed, seen)
        metrics.append(Metric("surface.panorama_coverage_seen", share, params))
    aligned = pano_metrics.aligned_atlas(a_norm, (row, col), p_norm.shape)
    polarity = 1.0 if peak >= 0 else -1.0
    params = {
        "local_normalisation_m": LOCAL_NORMALISATION_M,
        # -1: the picture's contrast is the albedo's inverted (metal walls)
        "polarity": polarity,
    }
    dry = covered
    if wet is not None:
        dry = covered & ~pano_metrics.aligned_atlas(wet, (row, col), p_norm.shape)
        params["submerged_share_excluded"] = float(1 - dry.sum() / max(covered.sum(), 1))
    metrics.append(Metric("panorama.ncc", abs(pano_metrics.ncc(p_norm, aligned, dry)), params))
    disp = pano_metrics.patch_displacements(
        p_norm, dry, aligned, patch=PATCH_PX, stride=STRIDE_PX, polarity=polarity
    )
    disp = pano_metrics.median_filtered(disp, STRIDE_PX, width, DISPLACEMENT_MEDIAN_PATCHES)
    if not len(disp.d_row):
        return metrics, None
    m_per_row, m_per_col = 1 / px, grid.perimeter_m / width
    mag = np.hypot(disp.d_row * m_per_row, disp.d_col * m_per_col)
    params = {
        "patches": len(mag),
        "patch_px": PATCH_PX,
        "stride_px": STRIDE_PX,
        "median_filter_patches": DISPLACEMENT_MEDIAN_PATCHES,
        "best_global_shift_removed": True,
    }
    metrics += [
        Metric("panorama.displacement_median", float(np.median(mag)), dict(params)),
        Metric("panorama.displacement_p95", float(np.percentile(mag, 95)), dict(params)),
    ]
    metrics += defect_metrics(truth, disp, (row, col), px, width, mag)
    return metrics, (disp, mag, p_norm.shape)


def defect_metrics(truth: Truth, disp, shift, px: float, width: int, mag: np.ndarray):
    """Displacement at each truth defect: that of the nearest matched patch."""
    atlas_info = truth.atlas_info
    errs = []
    for d in truth.defects:
        r_at = (d["s"] - atlas_info["s_start_m"]) * px - shift[0]
        c_at = (d["perimeter_fraction"] * width - shift[1]) % width
        dist = np.hypot(
            disp.rows - r_at, np.minimum(np.abs(disp.cols - c_at), width - np.abs(disp.cols - c_at))
        )
        if len(dist) and dist.min() < PATCH_PX:
            errs.append({"type": d["type"], "s_m": d["s"], "error_m": float(mag[np.argmin(dist)])})
    if not errs:
        return []
    worst = max(e["error_m"] for e in errs)
    return [Metric("panorama.defect_error_max", worst, {"defects": errs})]


def with_floor(metrics: list[Metric], floor: list[Metric] | str) -> None:
    """The displacement metrics' truth-pose floor (params `truth_pose_floor_m`), from the
    floor panorama's own metrics, or why there is none."""
    values = {m.name: m.value for m in floor} if not isinstance(floor, str) else {}
    for m in metrics:
        if m.name.startswith("panorama.displacement"):
            if isinstance(floor, str):
                m.params["truth_pose_floor"] = f"unavailable: {floor}"
            elif m.name in values:
                m.params["truth_pose_floor_m"] = values[m.name]


# --------------------------------------------------------------------------- laser profiles


def profile_metrics(truth: Truth, prof: Profiles, traj: Trajectory | None) -> list[Metric]:
    """profile.*: usable rings, stripe extraction against the truth projection, ring
    diameter and ovality, the laser's calibration against the truth's, and GOM-style
    deviations of the placed rings."""
    usable = prof.arrays["usable"].astype(bool)
    reasons = Counter(str(r) for r, u in zip(prof.arrays["reason"], usable, strict=True) if not u)
    metrics = [
        Metric(
            "profile.usable_fraction",
            float(usable.mean()) if len(usable) else 0.0,
            {"frames": len(usable), "usable": int(usable.sum()), "reasons": dict(reasons)},
        )
    ]
    align = None
    if traj is not None and len(traj.frames) and usable.any():
        lever = float(np.median(truth.sizes())) / 2
        align = sim3_from_poses(traj.poses, truth.poses[traj.frames], lever, with_scale=False)
    metrics += ring_metrics(truth, prof, np.flatnonzero(usable), align)
    if prof.laser is not None and truth.laser is not None:
        metrics += calibration_metrics(prof.laser, truth.laser)
    if align is not None:
        metrics += deviation_metrics(truth, prof, align)
        if prof.defects is not None:
            metrics += through_defect_metrics(truth, prof.defects, align)
    return metrics


def through_defect_metrics(truth: Truth, defects: dict, align: Similarity) -> list[Metric]:
    """profile.defects_found and profile.defect_size_error_max: each machined hole and slot
    of the wall the rings lit, found where a ring's stripe went missing over it."""
    s0, s1 = traversed_range(truth, by_laser=True)
    expected = []
    for d in truth.defects:
        if d["type"] in ("hole", "slot") and s0 <= d["s"] <= s1:
            along, around = profile.footprint(d["type"], d)
            u = d["perimeter_position_m"]
            size = {k: d[k] for k in ("diameter", "length", "width", "orientation") if k in d}
            expected.append(
                {"type": d["type"], "s": d["s"], "u": u, "along": along, "around": around, **size}
            )
    if not expected:
        return []
    runs = [r for f in defects.get("frames", []) for r in f["defects"] if r["kind"] == "missing"]
    centres = align.apply(np.array([r["centre"] for r in runs]).reshape(-1, 3))
    found_s = truth.project_to_centreline(centres) if len(runs) else np.zeros(0)
    perimeter = float(np.median(truth.perimeters()))
    found_u = truth.theta_of(centres) / (2 * math.pi) * perimeter if len(runs) else np.zeros(0)
    extent = np.array([r["extent_m"] for r in runs])
    rows = profile.match_defects(
        expected, found_s, found_u, extent, perimeter, PROFILE_DEFECT_MARGIN_M
    )
    found = [r for r in rows if r["found"]]
    params = {"defects": rows, "margin_m": PROFILE_DEFECT_MARGIN_M, "missing_runs": len(runs)}
    out = [Metric("profile.defects_found", len(found) / len(rows), params)]
    if found:
        worst = max(r["size_error"] for r in found)
        out.append(Metric("profile.defect_size_error_max", worst, {"found": len(found)}))
    return out


def ring_metrics(truth: Truth, prof: Profiles, usable: np.ndarray, align) -> list[Metric]:
    """Extraction error (px) against the frame's truth stripe, and the rings' diameter and
    ovality: as the method reports them (profiles.npz `diameter`, `ovality`) against the
    pipe's at the ring, else by one fit of its points against the same fit of the truth's
    lit curve."""
    pixel_err, same_fit = [], {"diameter": [], "ovality": []}
    for k in usable:
        stripe = truth.stripe(int(prof.frames[k]))
        if stripe is None:
            continue
        found = prof.ring(k, "pixels")
        pixel_err.append(profile.extraction_errors(found, stripe["pixels"], stripe["visible"]))
        lit = stripe["points"][np.isfinite(stripe["points"]).all(1)]
        points = prof.ring(k, "points_cam")
        if len(lit) >= 10 and len(points) >= 10:
            true_size, size = profile.ring_size(lit), profile.ring_size(points)
            for key in same_fit:
                same_fit[key].append(size[key] - true_size[key])
    out = []
    if pixel_err:
        err = np.concatenate(pixel_err)
        err = err[np.isfinite(err)]
        params = {"pixels": len(err), "frames": len(pixel_err), "against": "truth/stripes"}
        out += [
            Metric("profile.extraction_error_median", float(np.median(err)), params),
            Metric("profile.extraction_error_p95", float(np.percentile(err, 95)), dict(params)),
        ]
    reported = reported_size_errors(truth, prof, usable, align)
    for key, errs in same_fit.items():
        if key in reported:
            errs, how = reported[key], "as reported, against the pipe's at the ring"
        else:
            how = "one fit of the points against the same fit of the truth's lit curve"
        if len(errs):
            e = np.abs(errs)
            params = {
                "rings": len(e),
                "p95": float(np.percentile(e, 95)),
                "mean_signed": float(np.mean(errs)),
                "measured": how,
            }
            if same_fit[key]:
                params["same_fit_median"] = float(np.median(np.abs(same_fit[key])))
            out.append(Metric(f"profile.{key}_error", float(np.median(e)), params))
    return out


def reported_size_errors(truth: Truth, prof: Profiles, usable: np.ndarray, align) -> dict:
    """The method's own ring diameters and ovalities minus the true section's (mean
    diameter at the ring's s; the scene's ovality), where profiles.npz has them."""
    a = prof.arrays
    if align is None or "diameter" not in a or "centre_world" not in a:
        return {}
    centres = a["centre_world"][usable]
    ok = np.isfinite(centres).all(1) & np.isfinite(a["diameter"][usable])
    if not ok.any():
        return {}
    s = truth.project_to_centreline(align.apply(centres[ok]))
    true_d = np.interp(s, truth.centreline["s"], truth.sizes())
    out = {"diameter": a["diameter"][usable][ok] - true_d}
    if "ovality" in a:
        out["ovality"] = a["ovality"][usable][ok] - truth.ovality
    return out


def calibration_metrics(found, true) -> list[Metric]:
    """How far the laser geometry the method used is from the one rendered."""
    out = [
        Metric("profile.calibration_baseline_error", abs(found.baseline_m - true.baseline_m)),
        Metric(
            "profile.calibration_tilt_error",
            profile.axis_angle(found.axis, true.axis),
            {"found_axis": found.axis.tolist(), "true_axis": true.axis.tolist()},
        ),
        Metric(
            "profile.calibration_opening_error",
            abs(math.radians(found.opening_angle_deg - true.opening_angle_deg)),
        ),
    ]
    if true.opening_angle_deg != 180.0:  # a plane's apex can slide within it: no offset
        offset = float(np.hypot(*np.subtract(found.offset_m, true.offset_m)))
        out.append(Metric("profile.calibration_offset_error", offset))
    return out


def deviation_metrics(truth: Truth, prof: Profiles, align: Similarity) -> list[Metric]:
    """GOM-style statistics of the placed rings' signed distances from the true wall,
    after the rigid motion of the poses (`align`) and a best fit (ICP at τ) as GOM
    Inspect does."""
    usable = prof.arrays["usable"].astype(bool)
    points = np.concatenate([prof.ring(k, "points_world") for k in np.flatnonzero(usable)])
    points = align.apply(points[np.isfinite(points).all(1)])
    tau = truth.tolerance()
    s_range = traversed_range(truth, by_laser=True)
    wall = truth_wall_samples(truth, *s_range, spacing=tau / 2, most=ICP_TARGET_SAMPLES)
    move, info = icp_refine(points, *wall, tau)
    dev = signed_deviation(points, truth)
    moved = signed_deviation(points @ move[:3, :3].T + move[:3, 3], truth)
    if not keep_if_closer(move, info, dev, moved, tau):
        dev = moved
    params = {
        "points": len(dev),
        "alignment": "rigid from the poses (centres and orientations) + ICP at τ (best fit)",
        "tau_m": tau,
        "pose_rotation": align.rotation.tolist(),
        "pose_translation_m": align.translation.tolist(),
        **info,
    }
    stats = distance_stats(dev)
    return [
        Metric(
            "profile.error_mean",
            float(np.abs(dev).mean()),
            {**params, "mean_signed_m": stats["mean"]},
        ),
        Metric("profile.error_sigma", stats["sigma"], dict(params)),
        Metric("profile.deviation_max", stats["max"], dict(params)),
        Metric("profile.deviation_min", stats["min"], dict(params)),
    ]


# --------------------------------------------------------------------------- camera


def camera_metrics(
    truth: Truth, camera: dict[str, Any], calibration: dict[str, Any] | None
) -> list[Metric]:
    """calibration.*: the camera the method used (its camera.json) against the one the
    frames were rendered with; the nominal camera's worst displacement beside it."""
    true = truth.camera
    if true is None:
        return []
    source = (calibration or {}).get("source", "unknown")
    params = {"source": source, "against": "truth/camera.json"}
    out = []
    focal = cal_metrics.focal_error(camera, true)
    if focal is not None:
        out.append(Metric("calibration.focal_error", focal, dict(params)))
    pp = cal_metrics.principal_point_error(camera, true)
    if pp is not None:
        out.append(Metric("calibration.principal_point_error", pp, dict(params)))
    try:
        worst, how = cal_metrics.max_displacement_px(camera, true)
    except ValueError as exc:
        raise ScoreError(f"the method's camera.json: {exc}") from None
    if not math.isnan(worst):
        out.append(Metric("calibration.max_displacement_px", worst, {**params, **how}))
    if source == "checkerboard" and "reprojection_rms_px" in calibration:
        frames = {"frames_used": len(calibration.get("frames_used", []))}
        rms = calibration["reprojection_rms_px"]
        out.append(Metric("calibration.reprojection_rms_px", rms, {**params, **frames}))
    nominal = truth.nominal_camera
    if nominal is not None and (nominal["width"], nominal["height"]) == (
        true["width"],
        true["height"],
    ):
        worst, how = cal_metrics.max_displacement_px(nominal, true)
        if not math.isnan(worst):
            how["camera"] = "observed/camera.json"
            out.append(Metric("calibration.nominal_max_displacement_px", worst, how))
    return out


# --------------------------------------------------------------------------- cost


def cost_metrics(record: dict[str, Any]) -> list[Metric]:
    resumed = set(record.get("resumed_stages", []))
    timings = record.get("timings_s", {})
    out = [
        # A stage skipped on resume reports the time it took when it ran.
        Metric(f"cost.{k}_s", v, {"resumed": True} if k in resumed else {})
        for k, v in timings.items()
        if k != "total"
    ]
    if "total" in timings:
        out.append(Metric("cost.total_s", timings["total"]))
    if "peak_rss_bytes" in record:
        out.append(Metric("cost.peak_rss_bytes", record["peak_rss_bytes"]))
    return out


# --------------------------------------------------------------------------- all


def score(truth: Truth, outputs: Outputs, floor: Panorama | str | None = None) -> Scored:
    """Every metric the outputs can give. `floor`: the truth-pose panorama of the same
    frames (or why it could not be made), whose displacement goes into the params."""
    metrics: list[Metric] = []
    sim, aligned = None, outputs.trajectory is None  # nothing to align by: as given
    if outputs.trajectory is not None:
        found, sim = trajectory_metrics(truth, outputs.trajectory, outputs.metric)
        metrics += found
        aligned = sim is not None
        if sim is None:
            log.warning("%s: fewer than 3 poses, no alignment to the truth", outputs.label)
    s_range = traversed_range(truth, by_laser=outputs.profiles is not None)
    metrics.append(
        Metric(
            "surface.truth_area",
            traversed_area(truth, *s_range),
            {"s_range_m": list(s_range), "definition": "truth triangles projecting into s_range"},
        )
    )
    scored = Scored(metrics, s_range=s_range, tau=truth.tolerance())
    recon = outputs.surface
    if aligned and outputs.fit is not None and sim is not None:
        metrics += fit_metrics(truth, outputs.fit, sim)
    if aligned and recon is not None:
        if recon.kind == "mesh":
            metrics += mesh_metrics(truth, recon, sim, s_range)
        found, scored.geometry = geometry_metrics(truth, recon, sim, outputs.metric, s_range)
        metrics += found
    if outputs.panorama is not None:
        scale = 1.0 if sim is None else sim.scale
        found, scored.displacement = panorama_metrics(truth, outputs.panorama, s_range, scale)
        if floor is not None:
            floor_found = (
                floor if isinstance(floor, str) else panorama_metrics(truth, floor, s_range)[0]
            )
            with_floor(found, floor_found)
        metrics += found
    areas = {m.name: m.value for m in metrics}
    if areas.get("surface.mesh_area") and areas.get("surface.panorama_area"):
        ratio = areas["surface.panorama_area"] / areas["surface.mesh_area"]
        metrics.append(Metric("surface.panorama_mesh_ratio", ratio))
    if outputs.profiles is not None:
        metrics += profile_metrics(truth, outputs.profiles, outputs.trajectory)
    if outputs.camera is not None:
        metrics += camera_metrics(truth, outputs.camera, outputs.calibration)
    if outputs.cost is not None:
        metrics += cost_metrics(outputs.cost)
    return scored


def scores_json(dataset, outputs: Outputs, scored: Scored) -> dict[str, Any]:
    """scores.json's content (DESIGN.md)."""
    return {
        "dataset": str(dataset),
        "run": outputs.label,
        "method": outputs.method,
        "status": outputs.status,
        "metrics": [m.to_json() for m in scored.metrics],
    }


# --------------------------------------------------------------------------- entry points


def score_run(
    dataset, run, floor: bool = False, allow_failed: bool = False
) -> tuple[dict[str, Any], Scored, Truth]:
    """A run folder against its dataset: (scores.json content, the score, the truth). With
    `floor`, the displacement metrics also carry their truth-pose floor. A run whose
    run.json is not "complete" (failed, or still running / cut off) is refused unless
    `allow_failed`: its outputs are partial, and its scores would look like a result."""
    from .floor import FloorUnavailable, truth_pose_panorama
    from .outputs import load_run
    from .truth import load_truth

    hold_libraries("cv2", "open3d")
    outputs = load_run(dataset, run)
    if outputs.status != "complete" and not allow_failed:
        reason = outputs.cost.get("reason") or "no reason recorded"
        raise ScoreError(
            f"{Path(run) / 'run.json'}: status is {outputs.status!r} ({reason}), not "
            "'complete'; its outputs are partial (score them anyway: --allow-failed)"
        )
    truth = load_truth(dataset)
    floor_pano: Panorama | str | None = None
    if floor and outputs.panorama is not None:
        try:
            floor_pano = truth_pose_panorama(truth, run)
        except FloorUnavailable as exc:
            floor_pano = str(exc)
    scored = score(truth, outputs, floor_pano)
    return scores_json(dataset, outputs, scored), scored, truth


def score_files(dataset, **files: Any) -> tuple[dict[str, Any], Scored, Truth]:
    """Another tool's files (bench.outputs.load_files's arguments) against a dataset."""
    from .outputs import load_files
    from .truth import load_truth

    hold_libraries("cv2", "open3d")
    truth = load_truth(dataset)
    outputs = load_files(dataset, truth, **files)
    scored = score(truth, outputs)
    log.info("scored %s: %d metrics", outputs.label, len(scored.metrics))
    return scores_json(dataset, outputs, scored), scored, truth
