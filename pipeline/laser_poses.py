"""Stage: camera poses from a stepping robot's log (002: a KUKA arm, 0.5 mm steps).

The robot moves the probe along the first frame's optical axis and logs how far
(observed/steps.json, one position per video frame). The run frame is the first
camera's: world_from_cam of frame k is a translation by positions[k] along z. Written as
a COLMAP model in `sparse/` (metres), so the bench reads it as any run's trajectory.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pycolmap

from formats.errors import InputError
from formats.files import write_json
from formats.layout import DATASET, RUN
from formats.names import frame_name
from formats.observed import read_camera
from formats.steps import read_steps

from .stage import Observed, Produced, StageConf

log = logging.getLogger(__name__)

NAME = "laser_poses"
INPUTS = {
    "steps": Observed(DATASET.steps),
    "camera": Produced(RUN.camera),
    "rings": Produced("rings.npz"),
}
OUTPUTS = (RUN.sparse, "poses.json")


class Conf(StageConf):
    pass


confs = {"robot-steps": Conf()}


def step_poses(positions: np.ndarray) -> np.ndarray:
    """world_from_cam (F, 4, 4): the first camera's frame, moved along its z axis."""
    poses = np.tile(np.eye(4), (len(positions), 1, 1))
    poses[:, 2, 3] = positions
    return poses


def write_model(path: Path, camera, frames: np.ndarray, poses: np.ndarray) -> None:
    """A COLMAP model: one camera, a trivial rig, one image per frame (video names)."""
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(camera)
    for k, pose in zip(frames, poses, strict=True):
        image = pycolmap.Image(
            name=frame_name(int(k)), camera_id=camera.camera_id, image_id=int(k) + 1
        )
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(np.linalg.inv(pose)[:3, :4]))
    path.mkdir(parents=True, exist_ok=True)
    rec.write(str(path))


def main(conf: Conf, inputs: dict[str, Path], out_dir: Path) -> Path:
    out_dir = Path(out_dir)
    steps = read_steps(inputs["steps"])
    with np.load(inputs["rings"]) as data:
        frames = data["frame"]
    if len(steps.positions_m) < int(frames.max()) + 1:
        raise InputError(
            f"{inputs['steps']}: field 'positions_m' has {len(steps.positions_m)} positions "
            f"for {int(frames.max()) + 1} video frames"
        )
    poses = step_poses(steps.positions_m[frames])
    write_model(out_dir / RUN.sparse, read_camera(inputs["camera"]), frames, poses)
    write_json(
        out_dir / OUTPUTS[1],
        {"source": "robot steps", "frames": len(frames), "travel_m": float(np.ptp(poses[:, 2, 3]))},
    )
    log.info("laser_poses: %d poses over %.1f mm", len(frames), 1e3 * np.ptp(poses[:, 2, 3]))
    return out_dir / RUN.sparse
