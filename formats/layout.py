"""Names of the files and folders of a dataset and of a run (DESIGN.md), in one place."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DatasetLayout:
    metadata: str = "metadata.json"
    observed: str = "observed"
    truth: str = "truth"
    # in observed/
    video: str = "video.mp4"
    camera: str = "camera.json"  # also in truth/: the camera the frames were rendered with
    inspection: str = "inspection.json"
    laser: str = "laser.json"  # also in truth/: the actual geometry
    steps: str = "steps.json"  # a stepping robot's positions, one per frame
    calibration: str = "calibration"  # clips filmed before the inspection (laser/, checkerboard/)
    # in truth/
    trajectory: str = "trajectory.tum"
    model: str = "model"
    surface: str = "surface.ply"
    water: str = "water.ply"
    atlas: str = "atlas.png"
    atlas_grid: str = "atlas.json"
    centreline: str = "centreline.json"
    defects: str = "defects.json"
    exposure: str = "exposure.json"
    depth: str = "depth"
    stripes: str = "stripes"  # per frame NNNNNN.npz: the lit curve in 3D and in the image


@dataclass(frozen=True)
class RunLayout:
    """The files of a run folder that stages hand over and the bench reads."""

    run: str = "run.json"
    camera: str = "camera.json"  # the camera the stages use: nominal, or calibrated from a clip
    calibration: str = "calibration.json"  # how camera.json was obtained (source, RMS, frames)
    frames: str = "frames"
    frames_record: str = "frames.json"
    frames_mask: str = "frames_mask.png"
    stabilised: str = "stabilised"  # the frames after stabilisation (or linked, when off)
    stabilisation: str = "stabilisation.json"  # each frame's warp, original -> stabilised
    sfm: str = "sfm"
    sfm_record: str = "sfm.json"
    sparse: str = "sparse"  # the final COLMAP model, metres where the method scales
    fit: str = "fit.json"
    panorama: str = "panorama.png"
    panorama_grid: str = "panorama.json"
    mesh: str = "mesh.ply"
    mesh_record: str = "mesh.json"
    dense: str = "dense.ply"
    profiles: str = "profiles.npz"
    laser: str = "laser.json"  # the laser geometry the method triangulated with (calibrated)
    profile_defects: str = "profile_defects.json"
    # written by the bench
    scores: str = "scores.json"
    displacement_heatmap: str = "panorama_displacement.png"
    geometry_heatmap: str = "geometry_heatmap.png"


DATASET = DatasetLayout()
RUN = RunLayout()
