"""Scoring a run folder against a dataset's truth: scores.json with DESIGN.md's names.

Every metric is {name, value, unit, params}, SI units; a metric a run cannot produce is
absent, never zero. Alignment of the run to the truth goes through the camera centres
(matched by frame name): Sim(3) for the shape, SE(3) for metric methods.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.runner import observed_hash

from .metrics import panorama as pano_metrics
from .metrics.surface import point_to_mesh, sample_mesh, wall_area
from .metrics.trajectory import Similarity, ate_rmse, path_length, rpe_per_metre
from .truth import ScoreError, Truth, load_truth

log = logging.getLogger(__name__)

DEFAULTS = {
    "coverage_tolerance_sizes": 0.05,  # a truth wall point is covered within 5 % of the size
    "rpe_segment_fraction": 0.1,  # RPE over a tenth of the path (at most 1 m)
    # Contrast normalisation window for panorama matching, and the neighbourhood (patches)
    # of the displacement field's median filter: on the copper preset a panorama built
    # from the true poses and surface measures 0.10 mm median displacement with these,
    # 0.34 mm with a 2 mm window and no filter (docs/results-001.md).
    "local_normalisation_mm": 1.0,
    "displacement_median_patches": 3,
}


@dataclass
class Metric:
    name: str
    value: float
    unit: str
    params: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "value": self.value, "unit": self.unit, "params": self.params}


def _read(path: Path, what: str) -> Any:
    if not path.is_file():
        raise ScoreError(f"{path}: missing (expected {what})")
    return json.loads(path.read_text())


def frame_index(name: str) -> int:
    return int(Path(name).stem)


# --------------------------------------------------------------------------- trajectory


def run_poses(run: Path) -> tuple[list[str], np.ndarray]:
    """Registered frame names and their world_from_cam poses from the run's sparse model."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(run / "sparse"))
    images = sorted((rec.images[i] for i in rec.reg_image_ids()), key=lambda im: im.name)
    poses = np.array(
        [np.vstack([im.cam_from_world().inverse().matrix(), [0, 0, 0, 1]]) for im in images]
    )
    return [im.name for im in images], poses.reshape(-1, 4, 4)


def trajectory_metrics(truth: Truth, names: list[str], est: np.ndarray, n_frames: int):
    idx = np.array([frame_index(n) for n in names])
    if len(idx) and idx.max() >= len(truth.poses):
        raise ScoreError("the run's frames are not frames of this dataset's video")
    metrics = [
        Metric(
            "trajectory.registered_fraction",
            len(names) / max(n_frames, 1),
            "1",
            {"registered": len(names), "frames": n_frames},
        )
    ]
    if len(names) < 3:
        return metrics, None
    gt = truth.poses[idx]
    sim_err, sim = ate_rmse(est[:, :3, 3], gt[:, :3, 3], with_scale=True)
    se_err, _ = ate_rmse(est[:, :3, 3], gt[:, :3, 3], with_scale=False)
    length = float(path_length(gt[:, :3, 3])[-1])
    segment = min(1.0, DEFAULTS["rpe_segment_fraction"] * length)
    metrics += [
        Metric("trajectory.ate_rmse_sim3", sim_err, "m", {"alignment": "sim3", "frames": len(idx)}),
        Metric("trajectory.ate_rmse_se3", se_err, "m", {"alignment": "se3", "frames": len(idx)}),
        Metric(
            "trajectory.rpe_per_m", rpe_per_metre(est, gt, segment), "m/m", {"segment_m": segment}
        ),
        Metric(
            "trajectory.scale_error",
            abs(sim.scale - 1.0),
            "1",
            {"sim3_scale": sim.scale, "path_length_m": length},
        ),
    ]
    return metrics, sim


# --------------------------------------------------------------------------- fit


def fit_metrics(truth: Truth, run: Path, sim: Similarity) -> list[Metric]:
    fit_json = run / "fit.json"
    if not fit_json.is_file():
        return []
    fit = json.loads(fit_json.read_text())
    out = []
    measured_secs = fit.get("measured_sections", [])
    if measured_secs:
        centres = sim.apply(np.array([m["centre"] for m in measured_secs]))
        s = truth.project_to_centreline(centres)
        # In the run's own metres: the size a user reads off the model.
        measured = np.array([m["size_m"] for m in measured_secs])
        true = np.interp(s, truth.centreline["s"], truth.sizes())
        err = np.abs(measured - true) / true
        out.append(
            Metric(
                "fit.diameter_error",
                float(np.median(err)),
                "1",
                {
                    "sections": len(err),
                    "p95": float(np.percentile(err, 95)),
                    "max": float(err.max()),
                    "measured_m": float(np.median(measured)),
                    "note": "free-size fits of the final model's slices, in the run's metres",
                },
            )
        )
    secs = fit.get("sections", [])
    if secs:
        centres = sim.apply(np.array([x["centre"] for x in secs]))
        axes = np.array([sim.apply_rotation(np.array(x["axis"])) for x in secs])
        tangents = truth.tangent_at(truth.project_to_centreline(centres))
        ang = np.arccos(np.clip(np.abs((axes * tangents).sum(1)), 0, 1))
        out.append(
            Metric(
                "fit.axis_angle_error",
                float(np.median(ang)),
                "rad",
                {"sections": len(ang), "max": float(ang.max())},
            )
        )
    return out


# --------------------------------------------------------------------------- surface


def traversed_range(truth: Truth) -> tuple[float, float]:
    s = truth.project_to_centreline(truth.poses[:, :3, 3])
    return float(s.min()), float(s.max())


def traversed_wall(truth: Truth) -> tuple[tuple[float, float], float, float]:
    """The traversed s range, the true wall area in it, and the coverage tolerance."""
    s_range = traversed_range(truth)
    area = wall_area(np.array(truth.centreline["s"]), truth.perimeters(), *s_range)
    return s_range, area, DEFAULTS["coverage_tolerance_sizes"] * float(np.median(truth.sizes()))


def truth_wall_points(truth: Truth, s0: float, s1: float, spacing: float) -> np.ndarray:
    vertices, triangles = truth.surface()
    pts = sample_mesh(vertices, triangles, spacing)
    s = truth.project_to_centreline(pts)
    return pts[(s >= s0) & (s <= s1)]


def mesh_metrics(truth: Truth, run: Path, sim: Similarity, s_range, tau: float):
    mesh_json, mesh_ply = run / "mesh.json", run / "mesh.ply"
    if not mesh_json.is_file():
        return [], None
    area = json.loads(mesh_json.read_text()).get("area_m2", 0.0)
    metrics = [Metric("surface.mesh_area", area, "m^2", {"frame": "run (metric)"})]
    if not mesh_ply.is_file() or area <= 0:
        return metrics, area
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(mesh_ply))
    verts = sim.apply(np.asarray(mesh.vertices))
    tris = np.asarray(mesh.triangles)
    wall = truth_wall_points(truth, *s_range, spacing=tau / 2)
    covered = point_to_mesh(wall, verts, tris) < tau
    top = np.cos(truth.theta_of(wall)) > 0
    by_side = {"top_half": float(covered[top].mean()), "bottom_half": float(covered[~top].mean())}
    metrics.append(
        Metric(
            "surface.mesh_coverage",
            float(covered.mean()),
            "1",
            {"tau_m": tau, "alignment": "sim3", **by_side},
        )
    )
    return metrics, area


# --------------------------------------------------------------------------- panorama


def panorama_metrics(truth: Truth, run: Path, s_range, truth_area: float) -> tuple[list, float]:
    from pipeline.fileio import read_image

    pano_png, pano_json = run / "panorama.png", run / "panorama.json"
    if not pano_png.is_file():
        return [], None
    info = json.loads(pano_json.read_text())
    rgba = read_image(pano_png)
    covered = rgba[..., 3] > 0
    px, width = info["px_per_m"], info["width_px"]
    cell = (info["perimeter_m"] / width) / px
    area = float(covered.sum() * cell)
    metrics = [Metric("surface.panorama_area", area, "m^2", {"px_per_m": px})]
    atlas_info = truth.atlas_info
    atlas = pano_metrics.resample_to(truth.atlas(), atlas_info["px_per_m"], px, width)
    sigma = DEFAULTS["local_normalisation_mm"] * 1e-3 * px
    a_norm = pano_metrics.normalise_local(pano_metrics.grey(atlas), sigma)
    p_norm = pano_metrics.normalise_local(pano_metrics.grey(rgba), sigma, covered)
    row, col, peak = pano_metrics.global_shift(p_norm, a_norm)
    # Coverage of the traversed wall, on the atlas grid at the panorama's pitch.
    on_atlas = pano_metrics.placed_on_atlas(covered, (row, col), a_norm.shape)
    t0 = int((s_range[0] - atlas_info["s_start_m"]) * px)
    t1 = int(math.ceil((s_range[1] - atlas_info["s_start_m"]) * px))
    traversed = on_atlas[max(t0, 0) : t1]
    top = np.cos(2 * np.pi * (np.arange(width) + 0.5) / width) > 0  # atlas columns by θ
    by_side = {
        "top_half": float(traversed[:, top].mean()),
        "bottom_half": float(traversed[:, ~top].mean()),
    }
    shift = {
        "s_m": row / px + atlas_info["s_start_m"] - info["s_start_m"],
        "theta_fraction": col / width,
        "peak_ncc": peak,
    }
    metrics.append(
        Metric(
            "surface.panorama_coverage",
            float(traversed.mean()),
            "1",
            {"alignment": "global (s, θ) shift", **shift, **by_side},
        )
    )
    aligned = pano_metrics.aligned_atlas(a_norm, (row, col), p_norm.shape)
    polarity = 1.0 if peak >= 0 else -1.0
    metrics.append(
        Metric(
            "panorama.ncc",
            abs(pano_metrics.ncc(p_norm, aligned, covered)),
            "1",
            {
                "local_normalisation_m": DEFAULTS["local_normalisation_mm"] * 1e-3,
                # -1: the picture's contrast is the albedo's inverted (metal walls)
                "polarity": polarity,
            },
        )
    )
    k = DEFAULTS["displacement_median_patches"]
    disp = pano_metrics.patch_displacements(
        p_norm, covered, aligned, patch=48, stride=32, polarity=polarity
    )
    disp = pano_metrics.median_filtered(disp, 32, width, k)
    if len(disp.d_row):
        m_per_row, m_per_col = 1 / px, info["perimeter_m"] / width
        mag = np.hypot(disp.d_row * m_per_row, disp.d_col * m_per_col)
        params = {
            "patches": len(mag),
            "patch_px": 48,
            "stride_px": 32,
            "median_filter_patches": k,
            "best_global_shift_removed": True,
        }
        metrics += [
            Metric("panorama.displacement_median", float(np.median(mag)), "m", dict(params)),
            Metric("panorama.displacement_p95", float(np.percentile(mag, 95)), "m", dict(params)),
        ]
        metrics += defect_metrics(truth, disp, (row, col), px, width, mag)
        write_heatmap(run / HEATMAP, disp, mag, p_norm.shape, 32)
    return metrics, area


HEATMAP = "panorama_displacement.png"  # the displacement field on the unwrapped wall


def write_heatmap(path: Path, disp, mag: np.ndarray, shape, stride: int, full_mm: float = 1.0):
    """The displacement magnitude of each matched patch as a colour map over the panorama's
    (s, θ) grid, one cell per patch: black where no patch matched, brightest at full_mm."""
    from pipeline.fileio import write_image

    from .heatmaps import heat_rgb

    grid = np.full((int(np.ceil(shape[0] / stride)), int(np.ceil(shape[1] / stride))), np.nan)
    grid[(disp.rows // stride).astype(int), (disp.cols // stride).astype(int)] = mag * 1e3
    write_image(path, heat_rgb(grid, full_mm))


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
        if len(dist) and dist.min() < 48:
            errs.append({"type": d["type"], "s_m": d["s"], "error_m": float(mag[np.argmin(dist)])})
    if not errs:
        return []
    worst = max(e["error_m"] for e in errs)
    return [Metric("panorama.defect_error_max", worst, "m", {"defects": errs})]


# --------------------------------------------------------------------------- all


# --------------------------------------------------------------------------- geometry


def run_surface(run: Path, tau: float):
    """What a run reconstructed, best first: its mesh, its dense cloud, else the points
    of its sparse model (a method without dense stage is scored on what it has)."""
    import pycolmap

    from .external import read_ply
    from .geometry import Surface, mesh_surface

    for name in ("mesh.ply", "dense.ply"):
        if (run / name).is_file():
            vertices, triangles = read_ply(run / name)
            if triangles is not None:
                return mesh_surface(vertices, triangles, tau), name
            return Surface(vertices), name
    if (run / "sparse").is_dir():
        rec = pycolmap.Reconstruction(str(run / "sparse"))
        pts = np.array([p.xyz for p in rec.points3D.values()]).reshape(-1, 3)
        if len(pts):
            return Surface(pts, kind="sparse points"), "sparse"
    return None, None


def geometry_metrics(truth: Truth, run: Path, sim: Similarity, s_range) -> list[Metric]:
    """geometry.* (Sim(3) from the trajectory, ICP at τ) and the heatmap on the wall."""
    from .geometry import geometry_scores, write_heatmap

    tau = truth.tolerance()
    surface, source = run_surface(run, tau)
    if surface is None:
        return []
    wall = truth_wall_points(truth, *s_range, spacing=tau / 2)
    result = geometry_scores(truth, surface, wall, sim, tau)
    write_heatmap(run / "geometry_heatmap.png", truth, result, s_range, tau)
    return [
        Metric(m["name"], m["value"], m["unit"], {**m["params"], "source": source})
        for m in result.metrics
    ]


def cost_metrics(run_json: dict) -> list[Metric]:
    resumed = set(run_json.get("resumed_stages", []))
    out = [
        # A stage skipped on resume reports the time it took when it ran.
        Metric(f"cost.{k}_s", v, "s", {"resumed": True} if k in resumed else {})
        for k, v in run_json.get("timings_s", {}).items()
        if k != "total"
    ]
    if "total" in run_json.get("timings_s", {}):
        out.append(Metric("cost.total_s", run_json["timings_s"]["total"], "s"))
    if "peak_rss_bytes" in run_json:
        out.append(Metric("cost.peak_rss_bytes", run_json["peak_rss_bytes"], "B"))
    return out


def with_floor(truth: Truth, run: Path, found: list[Metric], s_range, truth_area: float) -> None:
    """Add to the displacement metrics the value the truth-pose panorama scores (params
    `truth_pose_floor_m`), or why it could not be made."""
    from .floor import FloorUnavailable, truth_pose_panorama

    targets = [m for m in found if m.name.startswith("panorama.displacement")]
    try:
        floor_run = truth_pose_panorama(truth, run)
    except FloorUnavailable as exc:
        for m in targets:
            m.params["truth_pose_floor"] = f"unavailable: {exc}"
        return
    floor = {m.name: m.value for m in panorama_metrics(truth, floor_run, s_range, truth_area)[0]}
    for m in targets:
        if m.name in floor:
            m.params["truth_pose_floor_m"] = floor[m.name]


def score_run(dataset: Path, run: Path, floor: bool = False) -> dict[str, Any]:
    """All metrics of a run folder against a dataset; returns the scores.json content.
    With `floor`, the displacement metrics also carry their truth-pose floor."""
    dataset, run = Path(dataset), Path(run)
    truth = load_truth(dataset)
    run_json = _read(run / "run.json", "a run folder's run.json")
    want = observed_hash(dataset / "observed")
    if run_json.get("input", {}).get("observed_hash") != want:
        raise ScoreError(f"{run}: this run was made from another dataset than {dataset}")
    metrics: list[Metric] = []
    sfm = json.loads((run / "sfm.json").read_text()) if (run / "sfm.json").is_file() else {}
    sim = None
    if (run / "sparse").is_dir():
        names, est = run_poses(run)
        traj, sim = trajectory_metrics(truth, names, est, sfm.get("frames", len(names)))
        metrics += traj
    s_range, truth_area, tau = traversed_wall(truth)
    metrics.append(Metric("surface.truth_area", truth_area, "m^2", {"s_range_m": list(s_range)}))
    mesh_area = pano_area = None
    if sim is not None:
        metrics += fit_metrics(truth, run, sim)
        found, mesh_area = mesh_metrics(truth, run, sim, s_range, tau)
        metrics += found
        metrics += geometry_metrics(truth, run, sim, s_range)
    found, pano_area = panorama_metrics(truth, run, s_range, truth_area)
    if floor and found:
        with_floor(truth, run, found, s_range, truth_area)
    metrics += found
    if mesh_area and pano_area:
        metrics.append(
            Metric(
                "surface.panorama_mesh_ratio",
                pano_area / mesh_area,
                "1",
                {"paper": "001 reports 1.87 (copper) and 1.05 (box section)"},
            )
        )
    metrics += cost_metrics(run_json)
    return {
        "dataset": str(dataset),
        "run": str(run),
        "method": run_json.get("method"),
        "status": run_json.get("status"),
        "metrics": [m.to_json() for m in metrics],
    }


def write_scores(path: Path, scores: dict[str, Any]) -> None:
    from pipeline.fileio import write_json

    write_json(path, scores)
