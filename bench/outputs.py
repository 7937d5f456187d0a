"""What a reconstruction produced, loaded into one value, whoever made it.

`load_run` reads a BoreBench run folder, `load_files` another tool's files (a TUM file or
COLMAP model, a PLY cloud or mesh, a panorama PNG with its grid json); both give an
`Outputs`, which the one scorer (bench/score.py) scores. The same content gives the same
scores whichever way it came in.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formats.errors import InputError
from formats.files import read_json_object
from formats.grid import SThetaGrid, read_grid
from formats.images import read_png
from formats.layout import DATASET, RUN
from formats.names import frame_index, number_in_name
from formats.observed import observed_hash
from formats.ply import read_ply
from formats.tum import read_tum

from .truth import ScoreError, Truth


@dataclass(frozen=True)
class Trajectory:
    """Poses of the frames a method registered."""

    frames: np.ndarray  # video frame indices, ascending
    poses: np.ndarray  # (N, 4, 4) world_from_cam
    given: int  # how many frames the method was given


@dataclass(frozen=True)
class Reconstruction:
    """A reconstructed surface: a mesh, a point cloud or SfM points."""

    vertices: np.ndarray
    triangles: np.ndarray | None
    kind: str  # "mesh", "point cloud" or "sparse points"
    source: str  # where it came from (a file name)


@dataclass(frozen=True)
class Panorama:
    rgba: np.ndarray  # (H, W, 4) uint8, alpha > 0 where covered
    grid: SThetaGrid
    source: str


PROFILE_KEYS = (
    "frame",
    "usable",
    "reason",
    "offsets",
    "pixels",
    "phi",
    "points_cam",
    "points_world",
)
# Per frame, where the profiler reports them: its ring diameters, ovalities, centres.
PROFILE_OPTIONAL = ("diameter", "ovality", "centre_world")


@dataclass(frozen=True)
class Profiles:
    """A laser profiler's cross-sections (profiles.npz) and the laser it triangulated with."""

    arrays: dict[str, np.ndarray]  # PROFILE_KEYS; points of frame k at offsets[k]:offsets[k+1]
    laser: Any | None  # formats.laser.Laser: the calibrated (or nominal) geometry used
    source: str
    defects: dict | None = None  # profile_defects.json: departures along each ring

    @property
    def frames(self) -> np.ndarray:
        return self.arrays["frame"]

    def ring(self, k: int, key: str) -> np.ndarray:
        """Frame k's rows of a per-point array."""
        o = self.arrays["offsets"]
        return self.arrays[key][o[k] : o[k + 1]]


@dataclass(frozen=True)
class Outputs:
    """Everything a reconstruction gives to be scored; what it lacks is None."""

    label: str  # the run folder, or the files scored
    method: str
    status: str
    metric: bool  # the outputs claim metric scale (the method scaled them)
    trajectory: Trajectory | None = None
    surface: Reconstruction | None = None
    fit: dict[str, Any] | None = None  # a run's fit.json
    panorama: Panorama | None = None
    profiles: Profiles | None = None  # a laser profiler's rings
    cost: dict[str, Any] | None = None  # a run's run.json
    camera: dict[str, Any] | None = None  # the camera the method used (a run's camera.json)
    calibration: dict[str, Any] | None = None  # how it was obtained (calibration.json)


# --------------------------------------------------------------------------- pieces


def _trajectory_from_model(path: Path, n_video: int, given: int | None) -> Trajectory:
    """Registered images of a COLMAP model; an image's name gives its frame."""
    from pipeline.colmap_model import read_model, registered_images, world_from_cam

    try:
        rec = read_model(path)
    except InputError as exc:
        raise ScoreError(f"{exc}; expected cameras, images and points3D .bin or .txt") from None
    poses: dict[int, np.ndarray] = {}
    for image in registered_images(rec):
        index = number_in_name(image.name)
        if index is None:
            raise ScoreError(
                f"{path}: image {image.name!r} has no frame number in its name "
                "(expected e.g. 000123.png for frame 123)"
            )
        if index >= n_video:
            raise ScoreError(
                f"{path}: image {image.name!r} is frame {index}, but the video has {n_video} frames"
            )
        if index in poses:
            raise ScoreError(f"{path}: two images are frame {index} ({image.name!r})")
        poses[index] = world_from_cam(image)
    order = sorted(poses)
    stack = np.array([poses[i] for i in order]).reshape(-1, 4, 4)
    return Trajectory(np.array(order, int), stack, n_video if given is None else given)


def _trajectory_from_tum(path: Path, times: np.ndarray, given: int | None) -> Trajectory:
    """Each line matched to the nearest frame time within half a frame interval."""
    try:
        stamps, poses, lines = read_tum(path)
    except InputError as exc:
        raise ScoreError(str(exc)) from None
    interval = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    frames: dict[int, tuple[int, np.ndarray]] = {}
    for t, pose, number in zip(stamps, poses, lines, strict=True):
        i = int(np.argmin(np.abs(times - t)))
        if abs(times[i] - t) > interval / 2:
            raise ScoreError(
                f"{path}: line {number}: timestamp {t:.6g} s is no frame's time "
                f"(frames at {times[0]:.6g} … {times[-1]:.6g} s, every {interval:.6g} s)"
            )
        if i in frames:
            raise ScoreError(
                f"{path}: line {number}: timestamp {t:.6g} s is frame {i} again "
                f"(line {frames[i][0]})"
            )
        frames[i] = (number, pose)
    order = sorted(frames)
    stack = np.array([frames[i][1] for i in order])
    return Trajectory(np.array(order, int), stack, len(times) if given is None else given)


def model_folder(path: Path) -> Path:
    """A COLMAP model folder: `path`, or its only model subfolder (sparse/ → sparse/0)."""
    names = ("cameras.bin", "cameras.txt")
    if any((path / n).is_file() for n in names):
        return path
    subs = [
        p for p in sorted(path.iterdir()) if p.is_dir() and any((p / n).is_file() for n in names)
    ]
    return subs[0] if len(subs) == 1 else path


def read_trajectory(path: Path, times: np.ndarray, given: int | None = None) -> Trajectory:
    """A TUM file or a COLMAP model folder → the frames it registered and their poses."""
    path = Path(path)
    if path.is_dir():
        return _trajectory_from_model(model_folder(path), len(times), given)
    if not path.is_file():
        raise ScoreError(f"{path}: missing (expected a TUM trajectory or a COLMAP model folder)")
    return _trajectory_from_tum(path, times, given)


def read_surface(path: Path, source: str | None = None) -> Reconstruction:
    try:
        vertices, triangles = read_ply(path)
    except InputError as exc:
        raise ScoreError(str(exc)) from None
    kind = "point cloud" if triangles is None else "mesh"
    return Reconstruction(vertices, triangles, kind, source or Path(path).name)


def read_panorama(png: Path, grid_json: Path | None = None) -> Panorama:
    """A panorama PNG (RGBA: alpha = covered; all of an RGB or grey picture is) and its
    (s, θ) grid json (default: beside it, same stem)."""
    png = Path(png)
    if not png.is_file():
        raise ScoreError(f"{png}: missing (expected a panorama PNG)")
    grid_json = Path(grid_json) if grid_json is not None else png.with_suffix(".json")
    try:
        grid, _ = read_grid(grid_json, "the panorama's grid json (px_per_m, perimeter_m, …)")
        image = read_png(png)
    except InputError as exc:
        raise ScoreError(str(exc)) from None
    if image.dtype != np.uint8:
        raise ScoreError(f"{png}: a {image.dtype} image (expected an 8-bit panorama)")
    if image.shape[1] != grid.width_px:
        raise ScoreError(
            f"{png}: {image.shape[1]} px wide, but {grid_json} says width_px "
            f"{grid.width_px} (one column per perimeter step)"
        )
    if image.ndim == 2:
        image = np.dstack([image] * 3)
    if image.shape[2] == 3:
        image = np.dstack([image, np.full(image.shape[:2], 255, np.uint8)])
    return Panorama(image, grid, png.name)


def read_profiles(path: Path, laser_json: Path | None = None) -> Profiles:
    """profiles.npz (PROFILE_KEYS) and, where there is one, the laser.json beside it."""
    from formats.laser import read_laser

    path = Path(path)
    try:
        with np.load(path) as data:
            missing = [k for k in PROFILE_KEYS if k not in data]
            if missing:
                raise ScoreError(f"{path}: no {', '.join(missing)} (expected {PROFILE_KEYS})")
            arrays = {k: data[k] for k in (*PROFILE_KEYS, *PROFILE_OPTIONAL) if k in data}
    except (OSError, ValueError) as exc:
        raise ScoreError(f"{path}: not a profiles .npz file ({exc})") from None
    n_frames, n_points = len(arrays["frame"]), len(arrays["points_cam"])
    offsets = arrays["offsets"]
    if len(offsets) != n_frames + 1 or offsets[0] != 0 or offsets[-1] != n_points:
        raise ScoreError(
            f"{path}: field 'offsets' must have frames + 1 = {n_frames + 1} entries from 0 to "
            f"the {n_points} points"
        )
    laser_json = Path(laser_json) if laser_json is not None else path.parent / RUN.laser
    try:
        laser = read_laser(laser_json) if laser_json.is_file() else None
    except InputError as exc:
        raise ScoreError(str(exc)) from None
    defects_json = path.parent / RUN.profile_defects
    defects = (
        read_json_object(defects_json, "a profiler's defects") if defects_json.is_file() else None
    )
    return Profiles(arrays, laser, path.name, defects)


def read_used_camera(path: Path) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The camera a reconstruction used (a COLMAP camera.json) and, where there is one,
    the calibration.json beside it."""
    from .truth import camera_dict

    path = Path(path)
    if not path.is_file():
        raise ScoreError(f"{path}: missing (expected a COLMAP camera.json)")
    try:
        camera = camera_dict(path)
        record = path.parent / RUN.calibration
        calibration = read_json_object(record, "calibration.json") if record.is_file() else None
    except InputError as exc:
        raise ScoreError(str(exc)) from None
    return camera, calibration


def frame_times(dataset: Path, truth: Truth) -> np.ndarray:
    """The time of each video frame: the truth's own (mid-exposure) times."""
    if len(truth.times):
        return np.asarray(truth.times, float)
    meta = read_json_object(Path(dataset) / DATASET.metadata, "the dataset's metadata.json")
    return np.arange(int(meta["frames"])) / float(meta["frame_rate_hz"])


# --------------------------------------------------------------------------- runs


def _run_surface(run: Path) -> Reconstruction | None:
    """What a run reconstructed, best first: its mesh, its dense cloud, else the points
    of its sparse model (a method without a dense stage is scored on what it has)."""
    from pipeline.colmap_model import model_points, read_model

    for name in (RUN.mesh, RUN.dense):
        if (run / name).is_file():
            return read_surface(run / name)
    if (run / RUN.sparse).is_dir():
        points = model_points(read_model(run / RUN.sparse))
        if len(points):
            return Reconstruction(points, None, "sparse points", RUN.sparse)
    return None


def _run_trajectory(run: Path) -> Trajectory | None:
    from pipeline.colmap_model import poses_by_name, read_model

    if not (run / RUN.sparse).is_dir():
        return None
    poses = poses_by_name(read_model(run / RUN.sparse))
    names = list(poses)
    sfm = run / RUN.sfm_record
    given = read_json_object(sfm, "sfm.json")["frames"] if sfm.is_file() else len(names)
    stack = np.array(list(poses.values())).reshape(-1, 4, 4)
    return Trajectory(np.array([frame_index(n) for n in names], int), stack, given)


def load_run(dataset: Path, run: Path) -> Outputs:
    """A run folder's outputs, checked to come from this dataset."""
    run = Path(run)
    try:
        record = read_json_object(run / RUN.run, "a run folder's run.json")
    except InputError as exc:
        raise ScoreError(str(exc)) from None
    if record.get("input", {}).get("observed_hash") != observed_hash(
        Path(dataset) / DATASET.observed
    ):
        raise ScoreError(f"{run}: this run was made from another dataset than {dataset}")
    # A method with a scale stage gives metres (the known size over the fitted one), and so
    # does a laser profiler (the laser's baseline).
    steps = record.get("conf", {}).get("stages", {})
    fit = run / RUN.fit
    pano = run / RUN.panorama
    profiles = run / RUN.profiles
    camera, calibration = (
        read_used_camera(run / RUN.camera) if (run / RUN.camera).is_file() else (None, None)
    )
    return Outputs(
        label=str(run),
        method=record.get("method", "unknown"),
        status=record.get("status", "unknown"),
        metric="scale" in steps or profiles.is_file(),
        trajectory=_run_trajectory(run),
        surface=_run_surface(run),
        fit=read_json_object(fit, "fit.json") if fit.is_file() else None,
        panorama=read_panorama(pano, run / RUN.panorama_grid) if pano.is_file() else None,
        profiles=read_profiles(profiles) if profiles.is_file() else None,
        cost=record,
        camera=camera,
        calibration=calibration,
    )


def load_files(
    dataset: Path,
    truth: Truth,
    trajectory: Path | None = None,
    cloud: Path | None = None,
    panorama: Path | None = None,
    panorama_json: Path | None = None,
    profiles: Path | None = None,
    camera: Path | None = None,
    given: int | None = None,
    metric: bool = False,
    method: str = "external",
) -> Outputs:
    """Another tool's outputs; each file optional, at least one given. `camera`: the
    camera.json it used (with the calibration.json beside it, if any); `given`: how many
    frames the tool was given (default: every frame of the video); `metric`: its outputs
    are in metres."""
    given_files = {
        "trajectory": trajectory,
        "cloud": cloud,
        "panorama": panorama,
        "profiles": profiles,
        "camera": camera,
    }
    if all(v is None for v in given_files.values()):
        raise ScoreError(
            f"{dataset}: nothing to score (give a trajectory, cloud, panorama, profiles or camera)"
        )
    used_camera, calibration = read_used_camera(camera) if camera is not None else (None, None)
    label = "external: " + ", ".join(f"{k} {v}" for k, v in given_files.items() if v is not None)
    times = frame_times(dataset, truth)
    return Outputs(
        label=label,
        method=method,
        status="complete",
        metric=metric,
        trajectory=None if trajectory is None else read_trajectory(trajectory, times, given),
        surface=None if cloud is None else read_surface(cloud),
        panorama=None if panorama is None else read_panorama(panorama, panorama_json),
        profiles=None if profiles is None else read_profiles(profiles),
        camera=used_camera,
        calibration=calibration,
    )
