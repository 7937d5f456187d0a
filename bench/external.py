"""Scoring reconstructions made by other tools (COLMAP, ORB-SLAM, a photogrammetry suite…)
on our datasets: a trajectory, a point cloud or mesh, a panorama, each optional.

The scores dict has score_run's schema and metric names. A trajectory (TUM file or COLMAP
model) gives the trajectory.* metrics and the Sim(3) that takes it onto the truth; a cloud
or mesh (PLY) is moved by that Sim(3) when a trajectory was given, else scored as given,
and gives the geometry.* metrics as a run's surface gets them (bench/geometry.py: ICP at τ,
then accuracy, completeness, precision/recall/F-score at τ); a
panorama PNG with its panorama.json gives the panorama metrics of score_run.
"""

from __future__ import annotations

import json
import logging
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import pipeline  # noqa: F401  (OpenCV before pycolmap: see pipeline/__init__.py)

from .metrics.surface import mesh_area
from .metrics.trajectory import Similarity
from .score import (
    Metric,
    panorama_metrics,
    trajectory_metrics,
    traversed_wall,
    truth_wall_points,
)
from .truth import ScoreError, Truth, load_truth, quat_to_matrix

log = logging.getLogger(__name__)

PANORAMA_FIELDS = ("px_per_m", "perimeter_m", "width_px", "s_start_m")


class ExternalError(ScoreError):
    """An external reconstruction that cannot be read or scored; one line naming the file."""


# --------------------------------------------------------------------------- inputs


def _need(path: Path, what: str, folder: bool = False) -> Path:
    path = Path(path)
    ok = path.is_dir() if folder else path.is_file()
    if not ok:
        raise ExternalError(f"{path}: missing (expected {what})")
    return path


def frame_times(dataset: Path, truth: Truth) -> np.ndarray:
    """The time of each video frame: the truth's own (mid-exposure) times."""
    if len(truth.times):
        return np.asarray(truth.times, float)
    meta = json.loads((Path(dataset) / "metadata.json").read_text())
    return np.arange(int(meta["frames"])) / float(meta["frame_rate_hz"])


def frame_name(index: int) -> str:
    """The name score.trajectory_metrics reads a frame index from."""
    return f"{index:06d}.png"


def read_tum_frames(path: Path, times: np.ndarray) -> tuple[list[int], np.ndarray]:
    """Frame indices and world_from_cam poses of a TUM file ("t tx ty tz qx qy qz qw" per
    line), each line matched to the nearest frame time within half a frame interval."""
    path = _need(path, "a TUM trajectory 't tx ty tz qx qy qz qw' per line")
    interval = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ExternalError(f"{path}: not a readable TUM text file ({exc})") from None
    frames: dict[int, tuple[int, np.ndarray]] = {}
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = text.replace(",", " ").split()
        if len(fields) != 8:
            raise ExternalError(
                f"{path}: line {number} has {len(fields)} fields, expected 8 "
                "'timestamp tx ty tz qx qy qz qw'"
            )
        try:
            values = np.array([float(f) for f in fields])
        except ValueError:
            raise ExternalError(
                f"{path}: line {number} holds a field that is not a number"
            ) from None
        if not np.all(np.isfinite(values)):
            raise ExternalError(f"{path}: line {number} holds a non-finite number")
        q = values[4:8]
        if np.linalg.norm(q) < 1e-9:
            raise ExternalError(f"{path}: line {number} has a zero quaternion")
        t = values[0]
        i = int(np.argmin(np.abs(times - t)))
        if abs(times[i] - t) > interval / 2:
            raise ExternalError(
                f"{path}: line {number}: timestamp {t:.6g} s is no frame's time "
                f"(frames at {times[0]:.6g} … {times[-1]:.6g} s, every {interval:.6g} s)"
            )
        if i in frames:
            raise ExternalError(
                f"{path}: line {number}: timestamp {t:.6g} s is frame {i} again "
                f"(line {frames[i][0]})"
            )
        pose = np.eye(4)
        pose[:3, :3] = quat_to_matrix((q / np.linalg.norm(q))[None])[0]
        pose[:3, 3] = values[1:4]
        frames[i] = (number, pose)
    if not frames:
        raise ExternalError(f"{path}: no poses (expected 't tx ty tz qx qy qz qw' lines)")
    order = sorted(frames)
    return order, np.array([frames[i][1] for i in order])


def _model_folder(path: Path) -> Path:
    """A COLMAP model folder: `path`, or its only model subfolder (sparse/ → sparse/0)."""
    names = ("cameras.bin", "cameras.txt")
    if any((path / n).is_file() for n in names):
        return path
    subs = [
        p for p in sorted(path.iterdir()) if p.is_dir() and any((p / n).is_file() for n in names)
    ]
    return subs[0] if len(subs) == 1 else path


def image_frame_index(name: str) -> int | None:
    """The frame index an image name gives: the last number in its file stem."""
    numbers = re.findall(r"\d+", Path(name).stem)
    return int(numbers[-1]) if numbers else None


def read_colmap_frames(path: Path, n_frames: int) -> tuple[list[int], np.ndarray]:
    """Frame indices and world_from_cam poses of the registered images of a COLMAP model
    (binary or text); an image's name gives its frame (000123.png → 123)."""
    import pycolmap

    path = _need(path, "a COLMAP model folder (cameras, images, points3D .bin or .txt)", True)
    folder = _model_folder(path)
    try:
        rec = pycolmap.Reconstruction(str(folder))
    except (ValueError, RuntimeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ExternalError(
            f"{path}: not a COLMAP model pycolmap can read ({reason}); expected "
            "cameras, images and points3D .bin or .txt"
        ) from None
    poses: dict[int, np.ndarray] = {}
    for image_id in rec.reg_image_ids():
        image = rec.images[image_id]
        index = image_frame_index(image.name)
        if index is None:
            raise ExternalError(
                f"{folder}: image {image.name!r} has no frame number in its name "
                "(expected e.g. 000123.png for frame 123)"
            )
        if index >= n_frames:
            raise ExternalError(
                f"{folder}: image {image.name!r} is frame {index}, but the video has "
                f"{n_frames} frames"
            )
        if index in poses:
            raise ExternalError(f"{folder}: two images are frame {index} ({image.name!r})")
        poses[index] = np.vstack([image.cam_from_world().inverse().matrix(), [0, 0, 0, 1]])
    order = sorted(poses)
    return order, np.array([poses[i] for i in order]).reshape(-1, 4, 4)


def read_trajectory(path: Path, times: np.ndarray) -> tuple[list[int], np.ndarray]:
    """A TUM file or a COLMAP model folder → frame indices and world_from_cam poses."""
    path = Path(path)
    if path.is_dir():
        return read_colmap_frames(path, len(times))
    return read_tum_frames(path, times)


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertices and triangles (None for a point cloud) of a PLY file."""
    import open3d as o3d

    path = _need(path, "a PLY point cloud or mesh")
    with path.open("rb") as f:
        magic = f.read(3)
    if magic != b"ply":
        raise ExternalError(f"{path}: not a PLY file (expected a PLY point cloud or mesh)")
    mesh = o3d.io.read_triangle_mesh(str(path))
    if len(mesh.triangles) and len(mesh.vertices):
        return np.asarray(mesh.vertices, float), np.asarray(mesh.triangles)
    cloud = o3d.io.read_point_cloud(str(path))
    points = np.asarray(cloud.points, float)
    if not len(points):
        raise ExternalError(f"{path}: unreadable or empty PLY (expected vertices, maybe faces)")
    if not np.all(np.isfinite(points)):
        raise ExternalError(f"{path}: PLY vertices hold non-finite coordinates")
    return points, None


# --------------------------------------------------------------------------- metrics


def geometry_metrics(
    truth: Truth, path: Path, sim: Similarity | None, s_range
) -> tuple[list[Metric], float | None]:
    """geometry.* of a PLY cloud or mesh (and surface.mesh_area of a mesh); the mesh area.
    Scored as a run's surface is (bench/geometry.py): the trajectory's Sim(3), ICP at τ."""
    from .geometry import Surface, geometry_scores, mesh_surface

    tau = truth.tolerance()
    vertices, triangles = read_ply(path)
    metrics: list[Metric] = []
    area = None
    if triangles is not None:
        area = mesh_area(sim.apply(vertices) if sim is not None else vertices, triangles)
        alignment = "sim3 from the trajectory" if sim is not None else "none (as given)"
        metrics.append(Metric("surface.mesh_area", area, "m^2", {"alignment": alignment}))
        surface = mesh_surface(vertices, triangles, tau / (sim.scale if sim is not None else 1.0))
    else:
        surface = Surface(vertices)
    wall = truth_wall_points(truth, *s_range, spacing=tau / 2)
    result = geometry_scores(truth, surface, wall, sim, tau)
    metrics += [Metric(m["name"], m["value"], m["unit"], m["params"]) for m in result.metrics]
    return metrics, area


def _panorama_folder(png: Path, info_path: Path, folder: Path) -> None:
    """panorama.png (RGBA: alpha = covered, all of an RGB or grey picture) and
    panorama.json in `folder`, checked against each other."""
    from pipeline.fileio import InputError, read_image, write_image

    try:
        info = json.loads(info_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ExternalError(
            f"{info_path}: not valid JSON ({exc}); expected panorama.json"
        ) from None
    missing = [k for k in PANORAMA_FIELDS if not isinstance(info.get(k), int | float)]
    if missing:
        raise ExternalError(
            f"{info_path}: missing number(s) {', '.join(missing)} (expected a panorama.json "
            f"with {', '.join(PANORAMA_FIELDS)})"
        )
    try:
        image = read_image(png)
    except InputError:
        raise ExternalError(f"{png}: not a readable image (expected a panorama PNG)") from None
    if image.shape[1] != int(info["width_px"]):
        raise ExternalError(
            f"{png}: {image.shape[1]} px wide, but {info_path} says width_px "
            f"{info['width_px']} (one column per perimeter step)"
        )
    if image.ndim == 2:
        image = np.dstack([image] * 3)
    if image.shape[2] == 3:
        image = np.dstack([image, np.full(image.shape[:2], 255, np.uint8)])
        write_image(folder / "panorama.png", image)
    else:
        shutil.copyfile(png, folder / "panorama.png")
    (folder / "panorama.json").write_text(json.dumps(info))


def external_panorama_metrics(
    truth: Truth, png: Path, info_path: Path | None, s_range, truth_area: float
) -> tuple[list[Metric], float | None]:
    png = _need(png, "a panorama PNG")
    info_path = _need(
        info_path if info_path is not None else png.with_suffix(".json"),
        "the panorama's json (px_per_m, perimeter_m, width_px, s_start_m)",
    )
    with tempfile.TemporaryDirectory(prefix="borebench-pano-") as tmp:
        folder = Path(tmp)
        _panorama_folder(png, info_path, folder)
        return panorama_metrics(truth, folder, s_range, truth_area)


# --------------------------------------------------------------------------- all


def score_external(
    dataset: Path,
    trajectory: Path | None = None,
    cloud: Path | None = None,
    panorama: Path | None = None,
    panorama_json: Path | None = None,
    method: str = "external",
) -> dict[str, Any]:
    """Metrics of another tool's outputs against a dataset's truth; score_run's schema."""
    dataset = Path(dataset)
    if trajectory is None and cloud is None and panorama is None:
        raise ExternalError(f"{dataset}: nothing to score (give a trajectory, cloud or panorama)")
    truth = load_truth(dataset)
    times = frame_times(dataset, truth)
    metrics: list[Metric] = []
    sim = None
    if trajectory is not None:
        indices, poses = read_trajectory(Path(trajectory), times)
        names = [frame_name(i) for i in indices]
        found, sim = trajectory_metrics(truth, names, poses, len(times))
        metrics += found
        if sim is None:
            log.warning("%s: fewer than 3 poses, no alignment to the truth", trajectory)
    s_range, truth_area, tau = traversed_wall(truth)
    metrics.append(Metric("surface.truth_area", truth_area, "m^2", {"s_range_m": list(s_range)}))
    mesh_area_m2 = pano_area = None
    if cloud is not None:
        found, mesh_area_m2 = geometry_metrics(truth, Path(cloud), sim, s_range)
        metrics += found
    if panorama is not None:
        info = Path(panorama_json) if panorama_json is not None else None
        found, pano_area = external_panorama_metrics(
            truth, Path(panorama), info, s_range, truth_area
        )
        metrics += found
    if mesh_area_m2 and pano_area:
        metrics.append(Metric("surface.panorama_mesh_ratio", pano_area / mesh_area_m2, "1"))
    given = {"trajectory": trajectory, "cloud": cloud, "panorama": panorama}
    described = ", ".join(f"{k} {v}" for k, v in given.items() if v is not None)
    log.info("scored %s: %d metrics", described, len(metrics))
    return {
        "dataset": str(dataset),
        "run": f"external: {described}",
        "method": method,
        "status": "complete",
        "metrics": [m.to_json() for m in metrics],
    }
